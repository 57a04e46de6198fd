"""The product's α window keeps the chatter bound where α ≥ 0.85 α_s did not.

Issue 10's chatter line: mean |Δ²u| of the APSS ≤ 3 × the CPSS's on the same run. With
``alpha_min_ratio`` 0.85 (the default before) smib-normal-load with commissioning seed 0
gave 3.57: a one-sample spike (−0.044 pu, then +0.005) when the torque step returns at 6 s.
With the default 0.92 it is 2.16 (docs/apss.md, "Nine thesis scenarios"). The IAE stays
below no PSS's in both.
"""

from __future__ import annotations

import dataclasses

import pytest

from firmware_py.config import PoleShiftConfig
from sim_hil.scenarios import NAMED
from sim_hil.studies.runner import apss_config, run_smib

SC = NAMED["smib-normal-load"]  # its own seed: commissioning seed 0 of --seeds


@pytest.fixture(scope="module")
def references() -> tuple[float, float]:
    none = run_smib(SC, "none").metrics["iae_domega"]
    cpss = run_smib(SC, "cpss").metrics["chatter_d2"]
    return none, cpss


def _apss(alpha_min_ratio: float | None) -> tuple[float, float]:
    cfg = apss_config("speed")
    if alpha_min_ratio is not None:
        cfg = dataclasses.replace(
            cfg, pole_shift=dataclasses.replace(cfg.pole_shift, alpha_min_ratio=alpha_min_ratio)
        )
    m = run_smib(SC, "apss", cfg).metrics
    return m["iae_domega"], m["chatter_d2"]


def test_the_default_alpha_window_meets_the_chatter_bound(
    references: tuple[float, float],
) -> None:
    assert PoleShiftConfig().alpha_min_ratio == 0.92
    none_iae, cpss_d2 = references
    iae, d2 = _apss(None)
    assert d2 <= 3.0 * cpss_d2, d2 / cpss_d2
    assert iae <= none_iae


def test_the_previous_window_did_not(references: tuple[float, float]) -> None:
    """The same run with α ≥ 0.85 α_s: the bound is missed (so the test above can fail)."""
    none_iae, cpss_d2 = references
    iae, d2 = _apss(0.85)
    assert d2 > 3.0 * cpss_d2
    assert iae <= none_iae

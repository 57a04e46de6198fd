"""``pole_shift.hold_on_gate`` on the ΔP input: the output is held on the samples the
innovation gate refuses (docs/apss.md, "ΔP input").

smib-fault, commissioning seed 0 (the scenario's own seed), ΔP study configuration: with the
hold the APSS's speed IAE is 0.948 × no PSS's; without it 1.013 (during and after the fault
ΔP swings far outside anything the model explains, and the law computed from that regressor
pushes Vs against the decelerating power). The controller test checks the rule itself.
"""

from __future__ import annotations

import dataclasses

import pytest

from firmware_py.config import ControllerConfig, PoleShiftConfig
from firmware_py.controller import Controller, ControllerState, Status
from sim_hil.scenarios import NAMED
from sim_hil.studies.runner import apss_config, run_smib

SC = NAMED["smib-fault"]


def _dp(hold: bool) -> ControllerConfig:
    cfg = apss_config("dp")
    return dataclasses.replace(
        cfg, pole_shift=dataclasses.replace(cfg.pole_shift, hold_on_gate=hold)
    )


def test_the_dp_study_configuration_holds_on_gate() -> None:
    assert apss_config("dp").pole_shift.hold_on_gate
    assert not apss_config("speed").pole_shift.hold_on_gate
    assert not PoleShiftConfig().hold_on_gate  # the product default (speed input)


@pytest.fixture(scope="module")
def none_iae() -> float:
    return run_smib(SC, "none", input_signal="dp").metrics["iae_domega"]


def test_with_the_hold_the_fault_is_below_no_pss(none_iae: float) -> None:
    iae = run_smib(SC, "apss", _dp(True), input_signal="dp").metrics["iae_domega"]
    assert iae / none_iae < 0.97, iae / none_iae  # measured 0.948


def test_without_it_the_fault_is_above_no_pss(none_iae: float) -> None:
    iae = run_smib(SC, "apss", _dp(False), input_signal="dp").metrics["iae_domega"]
    assert iae / none_iae > 1.0, iae / none_iae  # measured 1.013


def test_a_gated_sample_holds_the_previous_output() -> None:
    """Train on a noisy oscillation, then feed an outlier: with the hold the output of the
    gated step is u(t−1) exactly; without, the law's output differs from it."""
    import math
    import random

    outs = {}
    for hold in (False, True):
        cfg = dataclasses.replace(
            ControllerConfig(),
            pole_shift=dataclasses.replace(PoleShiftConfig(), hold_on_gate=hold),
        )
        ctl = Controller(cfg)
        rng = random.Random(4)
        for k in range(400):
            y = 0.02 * math.sin(2 * math.pi * 1.5 * k / 20) * math.exp(-0.002 * k)
            r = ctl.step(y + 0.002 * rng.gauss(0, 1))
        assert r.state is ControllerState.ACTIVE
        prev = ctl.output
        r = ctl.step(5.0)  # far outside anything the model predicts
        assert r.flags & Status.IDENT_GATED, r.flags
        outs[hold] = (r.u, prev)
    u, prev = outs[True]
    assert u == prev
    u, prev = outs[False]
    assert u != prev

"""The supervisor against an identifier forced to a wrong model (issue 23, docs/apss.md
"Supervisor"; the forcing: :mod:`sim_hil.studies.forced_model`): from 1 s on, every period,
the identifier's state is overwritten (through its public ``restore``) with the model it
held at that moment but with the sign of b flipped (b1 alone, or all of b), or with its real
pole moved to z = 1, and a covariance 10⁻⁹ of its own so that the one update of the period
cannot undo it. The model then stays wrong for the whole run, the worst case for a
supervisor that is meant to act whatever the identifier believes.

- smib-weak-tie (open-loop ζ −0.04, a torque step at 1 s), all of b flipped: the APSS
  drives the oscillation up at the output limits, changing side every half-cycle, so the
  at-limit trigger never sees 20 periods in a row. Without the growth trigger G1 slips a pole
  at about 4 s in every seed (this test fails so on the code before it); with it the output
  is handed over within :data:`BOUND_PERIODS` of the step and the machine stays in step.
- Every forced model, on the weak tie and on the five machines with the APSS on all units:
  no machine loses synchronism, and every change of V_s stays within the rate limit.

A sign error in b costs the one-step prediction almost nothing at 20 Hz (b·u is a few
hundredths of y, measured 0.04-0.15 against swings of 0.5-6 rad/s), which is why the
supervisor judges what the output does to the oscillation, not the model's prediction error.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sim_hil.scenarios import LIBRARY, NAMED
from sim_hil.studies.forced_model import ForcedController, forced_run
from sim_hil.studies.results import RunResult, loss_of_synchronism
from sim_hil.studies.runner import apss_config

BOUND_PERIODS = 40
"""Hand-over within this many periods (2 s at 20 Hz) of the disturbance; measured 33-35."""


def _run_forced(name: str, kind: str, seed: int) -> tuple[RunResult, list[ForcedController]]:
    sc = dataclasses.replace(NAMED.get(name) or LIBRARY[name], seed=seed)
    return forced_run(sc, kind)


def _assert_bumpless(res: RunResult) -> None:
    cfg = apss_config("speed")
    for vs in res.unit_vs.values():
        assert float(np.max(np.abs(np.diff(vs)))) <= cfg.rate_limit * cfg.period_s + 1e-12


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_b_flipped_on_the_weak_tie_is_handed_over_and_g1_stays_in_step(seed: int) -> None:
    res, forced = _run_forced("smib-weak-tie", "b", seed)
    step_at = round(NAMED["smib-weak-tie"].plant_events[0].t / apss_config("speed").period_s)
    (ctl,) = forced
    assert ctl.handed_at is not None and ctl.handed_at - step_at <= BOUND_PERIODS
    assert ctl.counters["supervisor_growth"] >= 1
    assert loss_of_synchronism(res) == {}
    _assert_bumpless(res)


@pytest.mark.parametrize(
    ("name", "kind"),
    [
        ("smib-weak-tie", "b1"),
        ("smib-weak-tie", "pole1"),
        ("smib-normal-load", "b1"),
        ("smib-normal-load", "b"),
        ("mm-lib-vref-g2-on-all", "b"),
        ("mm-lib-vref-g2-on-all", "b1"),
        ("mm-g3-step", "b"),
    ],
)
def test_no_forced_model_loses_synchronism(name: str, kind: str) -> None:
    res, forced = _run_forced(name, kind, seed=1)
    assert forced  # the run's controllers were the forced ones
    assert loss_of_synchronism(res) == {}
    _assert_bumpless(res)


def test_the_wrong_models_and_bad_arguments() -> None:
    from sim_hil.studies.forced_model import main, wrong_model

    a = np.real(np.poly([0.9 * np.exp(0.3j), 0.9 * np.exp(-0.3j), 0.5]))[1:]
    arma = (*[float(v) for v in a], 0.3, 0.1, 0.05)
    assert wrong_model("b", arma)[1] == (-0.3, -0.1, -0.05)
    assert wrong_model("b1", arma)[1] == (-0.3, 0.1, 0.05)
    poles = np.roots([1.0, *wrong_model("pole1", arma)[0]])
    assert min(abs(p - 1.0) for p in poles) < 1e-9  # the real pole 0.5 moved to 1
    assert max(abs(p) for p in poles if abs(p.imag) > 0) == pytest.approx(0.9)
    assert main(["smib-weak-tie", "b2"]) == 2
    assert main(["smib-weak-tie", "b", "--seeds", "0"]) == 2

"""The supervisor against an identifier forced to a wrong model (issue 23, docs/apss.md
"Supervisor"): from 1 s on, every period, the identifier's state is overwritten (through its
public ``restore``) with the model it held at that moment but with the sign of b flipped
(b1 alone, or all of b), or with its real pole moved to z = 1, and a covariance 10⁻⁹ of its
own so that the one update of the period cannot undo it. The model then stays wrong for the
whole run, the worst case for a supervisor that is meant to act whatever the identifier
believes.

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
from typing import Any

import numpy as np
import pytest

import sim_hil.studies.runner as runner
import sim_hil.studies.runner_mm as runner_mm
from firmware_py.config import ControllerConfig
from firmware_py.controller import Controller, Status, StepResult
from firmware_py.identifier import weights_from_arma
from sim_hil.scenarios import LIBRARY, NAMED
from sim_hil.studies.dispatch import runner_for
from sim_hil.studies.results import RunResult, loss_of_synchronism
from sim_hil.studies.runner import apss_config

FORCE_FROM_S = 1.0
BOUND_PERIODS = 40
"""Hand-over within this many periods (2 s at 20 Hz) of the disturbance; measured 34-35."""


def _wrong(kind: str, arma: tuple[float, ...]) -> tuple[tuple[float, ...], tuple[float, ...]]:
    a, b = list(arma[:3]), list(arma[3:])
    if kind == "b1":
        b[0] = -b[0]
    elif kind == "b":
        b = [-x for x in b]
    else:  # "pole1": the real pole of a(z) moved to 1, the oscillatory pair kept
        r = np.roots([1.0, *a])
        r[int(np.argmin(np.abs(r.imag)))] = 1.0
        a = [float(v) for v in np.real(np.poly(r))[1:]]
    return (a[0], a[1], a[2]), (b[0], b[1], b[2])


class _Forced:
    """A Controller whose identifier is held at a wrong model from FORCE_FROM_S of the run
    on (the commissioning controllers, never restored, are left alone)."""

    def __init__(self, kind: str, config: ControllerConfig) -> None:
        self._c = Controller(config)
        self._kind = kind
        self._armed = False
        self._n = 0
        self._model: tuple[tuple[float, ...], tuple[float, ...]] | None = None
        self.handed_at: int | None = None

    def restore(self, snap: dict[str, Any]) -> None:
        self._c.restore(snap)
        self._armed = True

    def __getattr__(self, name: str) -> Any:
        return getattr(self._c, name)

    def step(self, y: float) -> StepResult:
        c = self._c
        if self._armed and self._n * c.config.period_s >= FORCE_FROM_S - 1e-9:
            ident = c.identifier
            if self._model is None:
                self._model = _wrong(self._kind, ident.arma())
            a, b = self._model
            snap = ident.snapshot()
            snap["theta"] = [
                float(v) for v in weights_from_arma((a[0], a[1], a[2]), (b[0], b[1], b[2]))
            ]
            snap["P"] = (np.asarray(snap["P"]) * 1e-9).tolist()
            ident.restore(snap)
        r = c.step(y)
        if self._armed and self.handed_at is None and r.flags & Status.SUPERVISOR:
            self.handed_at = self._n
        self._n += 1
        return r


def _run_forced(
    monkeypatch: pytest.MonkeyPatch, name: str, kind: str, seed: int
) -> tuple[RunResult, list[_Forced]]:
    made: list[_Forced] = []

    def factory(config: ControllerConfig) -> _Forced:
        made.append(_Forced(kind, config))
        return made[-1]

    monkeypatch.setattr(runner, "Controller", factory)
    monkeypatch.setattr(runner_mm, "Controller", factory)
    sc = dataclasses.replace(NAMED.get(name) or LIBRARY[name], seed=seed)
    res = runner_for(sc)(sc, "apss")
    return res, [f for f in made if f._armed]


def _assert_bumpless(res: RunResult) -> None:
    cfg = apss_config("speed")
    for vs in res.unit_vs.values():
        assert float(np.max(np.abs(np.diff(vs)))) <= cfg.rate_limit * cfg.period_s + 1e-12


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_b_flipped_on_the_weak_tie_is_handed_over_and_g1_stays_in_step(
    monkeypatch: pytest.MonkeyPatch, seed: int
) -> None:
    res, forced = _run_forced(monkeypatch, "smib-weak-tie", "b", seed)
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
def test_no_forced_model_loses_synchronism(
    monkeypatch: pytest.MonkeyPatch, name: str, kind: str
) -> None:
    res, forced = _run_forced(monkeypatch, name, kind, seed=1)
    assert forced  # the run's controllers were the forced ones
    assert loss_of_synchronism(res) == {}
    _assert_bumpless(res)

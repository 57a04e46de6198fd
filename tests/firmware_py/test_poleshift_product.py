"""The product pole-shift law: predictive criterion, controller-pole guard, α slew limit.

Tolerances: criterion values are compared with 1e-9 relative slack (the optimum is a root of
a cubic found to 1e-13 in α); F's roots are checked with numpy.roots at the chosen α, which is
accurate to ~1e-12 for the well-separated roots of these quadratics.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from firmware_py.config import ControllerConfig, IdentifierConfig, PoleShiftConfig
from firmware_py.controller import Controller, ControllerState, Status
from firmware_py.errors import ConfigError
from firmware_py.poleshift import PoleShiftController, PsFlag, sylvester_matrix
from firmware_py.shift import shift_polys3

Triple = tuple[float, float, float]
par = st.floats(-2.0, 2.0, allow_nan=False)
sig = st.floats(-1.0, 1.0, allow_nan=False)
signals = st.lists(st.floats(-1.0, 1.0, allow_nan=False), min_size=5, max_size=5)


def _coprime(a: Triple, b: Triple) -> bool:
    return bool(np.linalg.cond(sylvester_matrix(a, b)) < 1e4) and abs(b[0]) > 1e-3


def _w(a: Triple, b: Triple, alpha: float, modal: bool) -> np.ndarray:
    L, _, _ = shift_polys3(*a, modal, (0.1, 4.0), 0.05)
    lv = [sum(L[4 * j + d] * alpha**d for d in range(4)) for j in range(3)]
    return np.linalg.solve(sylvester_matrix(a, b), np.array([*lv, 0.0, 0.0]))


def _u_of(a: Triple, b: Triple, s5: list[float], alpha: float, modal: bool) -> float:
    y0, y1, y2, u1, u2 = s5
    X = np.array([-u1, -u2, -y0, -y1, -y2])
    return float(X @ _w(a, b, alpha, modal))


def _horizon_cost(a: Triple, b: Triple, s5: list[float], u: float, n1: int, n2: int) -> float:
    """Σ_{j=N1..N2} ŷ(t+j)² with u(t) = u held, by running the model (y_r = 0)."""
    y0, y1, y2, u1, u2 = s5
    ys = [y2, y1, y0]
    us = [u2, u1]
    J = 0.0
    for j in range(1, n2 + 1):
        us.append(u)
        yn = -a[0] * ys[-1] - a[1] * ys[-2] - a[2] * ys[-3]
        yn += b[0] * us[-1] + b[1] * us[-2] + b[2] * us[-3]
        ys.append(yn)
        if j >= n1:
            J += yn * yn
    return J


@settings(max_examples=200, deadline=None)
@given(par, par, par, sig, sig, sig, signals, st.floats(0.01, 2.0))
def test_horizon_one_is_the_thesis_criterion(
    a1: float, a2: float, a3: float, b1: float, b2: float, b3: float, s5: list[float], umax: float
) -> None:
    """N1 = N2 = 1 with u held is J = (ŷ(t+1) − y_r)², eq. 4.20: the same output."""
    a, b = (a1, a2, a3), (b1, b2, b3)
    assume(_coprime(a, b))
    thesis = PoleShiftController(PoleShiftConfig.thesis(alpha_min_ratio=0.5), -umax, umax)
    pred = PoleShiftController(
        PoleShiftConfig.thesis(alpha_min_ratio=0.5, criterion="predictive", horizon=1),
        -umax,
        umax,
    )
    rt, rp = thesis.compute(a, b, *s5), pred.compute(a, b, *s5)
    assert rp.u == pytest.approx(rt.u, rel=1e-9, abs=1e-12)
    assert rp.J == pytest.approx(rt.J, rel=1e-9, abs=1e-15)


@settings(max_examples=200, deadline=None)
@given(par, par, par, sig, sig, sig, signals, st.floats(0.01, 2.0), st.sampled_from([True, False]))
def test_predictive_exact_is_the_global_minimum_over_admissible_alpha(
    a1: float,
    a2: float,
    a3: float,
    b1: float,
    b2: float,
    b3: float,
    s5: list[float],
    umax: float,
    modal: bool,
) -> None:
    """A dense α grid never finds a feasible α with a stable F and a lower horizon cost."""
    a, b = (a1, a2, a3), (b1, b2, b3)
    assume(_coprime(a, b))
    cfg = PoleShiftConfig(
        alpha_min_ratio=0.5, alpha_slew=math.inf, shift="modal" if modal else "all"
    )
    ctl = PoleShiftController(cfg, -umax, umax, 0.05)
    r = ctl.compute(a, b, *s5)
    assume(not r.flags & (PsFlag.UNREACHABLE | PsFlag.NO_STABLE_F | PsFlag.ILL_CONDITIONED))
    best = math.inf
    for alpha in np.linspace(0.5 * r.alpha_bound, r.alpha_bound, 401):
        w = _w(a, b, alpha, modal)
        if max(abs(np.roots([1.0, w[0], w[1]]))) >= 1.0:
            continue
        u = _u_of(a, b, s5, alpha, modal)
        if -umax <= u <= umax:
            best = min(best, _horizon_cost(a, b, s5, u, cfg.horizon_start, cfg.horizon))
    assert math.isinf(best) or r.J <= best * (1 + 1e-9) + 1e-12


@settings(max_examples=300, deadline=None)
@given(par, par, par, sig, sig, sig, signals, st.floats(0.01, 2.0), st.floats(0.3, 1.0))
def test_guard_never_returns_an_unstable_controller(
    a1: float,
    a2: float,
    a3: float,
    b1: float,
    b2: float,
    b3: float,
    s5: list[float],
    umax: float,
    rf: float,
) -> None:
    a, b = (a1, a2, a3), (b1, b2, b3)
    assume(_coprime(a, b))
    cfg = PoleShiftConfig(alpha_min_ratio=-1.0, f_root_max=rf, alpha_slew=math.inf)
    ctl = PoleShiftController(cfg, -umax, umax, 0.05)
    r = ctl.compute(a, b, *s5)
    assert -umax <= r.u <= umax and math.isfinite(r.u)
    if r.flags & PsFlag.NO_STABLE_F:
        assert r.u == 0.0
        return
    if r.flags & (PsFlag.UNREACHABLE | PsFlag.ILL_CONDITIONED):
        return
    w = ctl.last_w
    assert max(abs(np.roots([1.0, w[0], w[1]]))) < rf + 1e-9


def test_thesis_law_needs_an_unstable_controller_that_the_guard_refuses() -> None:
    """The single machine's third-order speed model (20 Hz, a 1.85 Hz pair at 0.90, a real
    pole at 0.98, zeros −1.47 and 0.95): at α = 0.9 every pole moving needs F with a root at
    ~1.42-2.2; the thesis law uses it, the guard does not (it shifts only as far as F
    stays stable, or falls back)."""
    a = (-2.492, 2.2988, -0.8006)
    b = (-0.3896, -0.2017, 0.5471)
    w = _w(a, b, 0.9, modal=False)
    assert max(abs(np.roots([1.0, w[0], w[1]]))) > 1.4
    s5 = [0.05, 0.02, -0.01, 0.0, 0.0]
    guarded = PoleShiftController(
        PoleShiftConfig(shift="all", alpha_min_ratio=0.5, alpha_slew=math.inf), -0.1, 0.1
    )
    r = guarded.compute(a, b, *s5)
    if not r.flags & PsFlag.NO_STABLE_F:
        wg = guarded.last_w
        assert max(abs(np.roots([1.0, wg[0], wg[1]]))) < 1.0
    modal = PoleShiftController(PoleShiftConfig(alpha_slew=math.inf), -0.1, 0.1, 0.05)
    rm = modal.compute(a, b, *s5)
    assert not rm.flags & PsFlag.NO_STABLE_F
    wm = modal.last_w
    assert max(abs(np.roots([1.0, wm[0], wm[1]]))) < 0.5  # measured 0.31 at α = 0.9


def test_alpha_slew_limits_the_change_per_period() -> None:
    a = (-2.492, 2.2988, -0.8006)
    b = (-0.3896, -0.2017, 0.5471)
    ctl = PoleShiftController(PoleShiftConfig(alpha_slew=0.01), -0.1, 0.1, 0.05)
    rng = np.random.default_rng(3)
    prev = None
    for _ in range(200):
        s5 = list(rng.normal(0.0, 0.05, 5))
        r = ctl.compute(a, b, *s5)
        if prev is not None and math.isfinite(r.alpha):
            assert abs(r.alpha - prev) <= 0.01 + 1e-12
        prev = r.alpha


def test_no_stable_controller_falls_back_to_the_cpss() -> None:
    """When no α gives a stable F (a tiny guard radius), the controller uses the CPSS."""
    cfg = ControllerConfig(
        washout_s=0.0,
        warmup_samples=0,
        identifier=IdentifierConfig(
            a0=(-2.492, 2.2988, -0.8006), b0=(-0.3896, -0.2017, 0.5471), p0=1e-6
        ),
        pole_shift=PoleShiftConfig(f_root_max=1e-6),
    )
    ctl = Controller(cfg)
    seen = set()
    for k in range(20):
        r = ctl.step(0.05 * math.sin(0.6 * k))
        seen.add(r.state)
        if r.flags & Status.PS_NO_STABLE_F:
            assert r.state is ControllerState.DEGRADED and r.flags & Status.FALLBACK_CPSS
    assert ControllerState.DEGRADED in seen


def _run_unstable_no_stable_f(action: str) -> tuple[int, int]:
    """An unstable plant (a pair at |p| ≈ 1.08) whose pole-shift family has no stable F for
    some models: the ARMA acceptance found it (square-wave reference, seed 0)."""
    import dataclasses

    from sim_hil.models.arma import ArmaPlant
    from sim_hil.studies.arma import Reference, arma_study_controller_config

    base = arma_study_controller_config()
    cfg = dataclasses.replace(
        base, pole_shift=dataclasses.replace(base.pole_shift, no_stable_f=action)
    )
    ctl = Controller(cfg)
    plant = ArmaPlant((-0.935, 1.239, -0.681), (0.416, -0.179, -0.055), 0.02, 0)
    ref = Reference.parse("square:50")
    fallback = unguarded = 0
    y = 0.0
    for t in range(400):
        r = ctl.step(y, y_ref=ref.at(t + 1))
        assert math.isfinite(r.u)
        fallback += bool(r.flags & Status.PS_NO_STABLE_F) and r.state is ControllerState.DEGRADED
        unguarded += bool(r.flags & Status.PS_F_UNGUARDED) and r.state is ControllerState.ACTIVE
        y = plant.step(r.u)
    return fallback, unguarded


def test_no_stable_f_fallback_degrades_and_unguarded_keeps_the_apss() -> None:
    """pole_shift.no_stable_f: 'fallback' (the product) hands the output to the CPSS when no
    admissible α gives F within f_root_max; 'unguarded' keeps the unguarded optimum, flagged
    PS_F_UNGUARDED, and never degrades for it."""
    fallback, unguarded = _run_unstable_no_stable_f("fallback")
    assert fallback > 0 and unguarded == 0
    fallback, unguarded = _run_unstable_no_stable_f("unguarded")
    assert fallback == 0 and unguarded > 0


def test_no_stable_f_rejects_an_unknown_action() -> None:
    with pytest.raises(ConfigError, match="no_stable_f"):
        PoleShiftConfig(no_stable_f="ignore")

"""Opt-in control weighting of the pole-shift criterion (``effort_weight``, ``increment_weight``).

J(α) = (ŷ(t+1) − y_r)² + ρ_u u(α)² + ρ_Δ (u(α) − u(t−1))²: a convex quadratic in u, so the
exact optimiser's answer is the weighted target clamped to the reachable interval, and a dense
grid over α finds nothing better. With both weights 0 the controller is the thesis's (the
stored trace of ``test_step_reference.py`` pins that); here also bit-for-bit against the
default configuration.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from firmware_py.config import ControllerConfig, PoleShiftConfig, from_mapping
from firmware_py.controller import Controller
from firmware_py.errors import ConfigError
from firmware_py.poleshift import PoleShiftController, PsFlag, sylvester_matrix

Triple = tuple[float, float, float]
par = st.floats(-2.0, 2.0, allow_nan=False)
sig = st.floats(-1.0, 1.0, allow_nan=False)
signals = st.lists(st.floats(-1.0, 1.0, allow_nan=False), min_size=5, max_size=5)
weight = st.floats(0.0, 2.0, allow_nan=False)


def _thesis(**changes: float) -> PoleShiftConfig:
    """The thesis's one-step law with the previous default interval (α ≥ 0.5 α_s)."""
    return PoleShiftConfig.thesis(alpha_min_ratio=0.5, **changes)


def _coprime(a: Triple, b: Triple) -> bool:
    return bool(np.linalg.cond(sylvester_matrix(a, b)) < 1e4) and abs(b[0]) > 1e-3


def _weighted_j(
    a: Triple, b: Triple, s5: list[float], u: float, rho_u: float, rho_d: float
) -> float:
    y0, y1, y2, u1, u2 = s5
    c = b[1] * u1 + b[2] * u2 - a[0] * y0 - a[1] * y1 - a[2] * y2
    return (c + b[0] * u) ** 2 + rho_u * u * u + rho_d * (u - u1) ** 2


def test_zero_weights_are_the_default_bit_for_bit() -> None:
    rng = np.random.default_rng(3)
    plain = PoleShiftController(_thesis(), -0.1, 0.1)
    zero = PoleShiftController(_thesis(effort_weight=0.0, increment_weight=0.0), -0.1, 0.1)
    for _ in range(500):
        a = tuple(rng.uniform(-1.5, 1.5, 3))
        b = tuple(rng.uniform(-0.5, 0.5, 3))
        s5 = list(rng.uniform(-0.2, 0.2, 5))
        assert plain.compute_values(a, b, *s5) == zero.compute_values(a, b, *s5)


@settings(max_examples=200, deadline=None)
@given(par, par, par, sig, sig, sig, signals, st.floats(0.01, 2.0), weight, weight)
def test_weighted_exact_is_the_global_constrained_minimum(
    a1: float,
    a2: float,
    a3: float,
    b1: float,
    b2: float,
    b3: float,
    s5: list[float],
    umax: float,
    rho_u: float,
    rho_d: float,
) -> None:
    """A dense grid over α never finds a feasible point with a lower weighted criterion."""
    a, b = (a1, a2, a3), (b1, b2, b3)
    assume(_coprime(a, b))
    cfg = _thesis(effort_weight=rho_u, increment_weight=rho_d)
    ctl = PoleShiftController(cfg, -umax, umax)
    r = ctl.compute(a, b, *s5)
    assume(not r.flags & PsFlag.UNREACHABLE)
    assert -umax <= r.u <= umax
    y0, y1, y2, u1, u2 = s5
    X = np.array([-u1, -u2, -y0, -y1, -y2])
    M = sylvester_matrix(a, b)
    best = math.inf
    lo = cfg.alpha_min_ratio * r.alpha_bound
    for alpha in np.linspace(lo, r.alpha_bound, 801):
        L = np.array([a1 * (alpha - 1), a2 * (alpha**2 - 1), a3 * (alpha**3 - 1), 0, 0])
        u = float(X @ np.linalg.solve(M, L))
        if -umax <= u <= umax:
            best = min(best, _weighted_j(a, b, s5, u, rho_u, rho_d))
    got = _weighted_j(a, b, s5, r.u, rho_u, rho_d)
    assert got <= best * (1 + 1e-9) + 1e-12
    # the reported J stays the prediction part (ŷ(t+1) − y_r)² of eq. 4.20
    assert r.J == pytest.approx(_weighted_j(a, b, s5, r.u, 0.0, 0.0), rel=1e-9, abs=1e-15)


@settings(max_examples=200, deadline=None)
@given(par, par, par, sig, sig, sig, signals, weight, weight)
def test_weighted_exact_never_worse_than_weighted_newton(
    a1: float,
    a2: float,
    a3: float,
    b1: float,
    b2: float,
    b3: float,
    s5: list[float],
    rho_u: float,
    rho_d: float,
) -> None:
    a, b = (a1, a2, a3), (b1, b2, b3)
    assume(_coprime(a, b))
    cfg = _thesis(effort_weight=rho_u, increment_weight=rho_d)
    re = PoleShiftController(cfg, -1.0, 1.0).compute(a, b, *s5)
    newton = dataclasses.replace(cfg, optimizer="newton")
    rn = PoleShiftController(newton, -1.0, 1.0).compute(a, b, *s5)
    assume(not (re.flags | rn.flags) & PsFlag.UNREACHABLE)
    je = _weighted_j(a, b, s5, re.u, rho_u, rho_d)
    jn = _weighted_j(a, b, s5, rn.u, rho_u, rho_d)
    assert je <= jn * (1 + 1e-12) + 1e-15


def test_weights_move_the_target_as_the_closed_form_says() -> None:
    """Interior optimum: u* = (b1² u_mv + ρ_Δ u(t−1)) / (b1² + ρ_u + ρ_Δ)."""
    a, b = (-1.2, 0.5, -0.1), (0.3, 0.6, 0.05)
    s5 = [0.01, 0.005, -0.002, 0.004, -0.001]
    base = PoleShiftController(PoleShiftConfig.thesis(), -1.0, 1.0).compute(a, b, *s5)
    for rho_u, rho_d in ((0.05, 0.0), (0.0, 0.05), (0.02, 0.1)):
        cfg = PoleShiftConfig.thesis(effort_weight=rho_u, increment_weight=rho_d)
        r = PoleShiftController(cfg, -1.0, 1.0).compute(a, b, *s5)
        bb = b[0] ** 2
        want = (bb * base.u_mv + rho_d * s5[3]) / (bb + rho_u + rho_d)
        if base.u != base.u_mv:  # the unweighted optimum is on the reachable boundary
            assert abs(r.u) <= abs(base.u) + 1e-12 or abs(r.u - want) < 1e-9
        else:
            assert r.u == pytest.approx(want, abs=1e-9)
        assert r.u_mv == base.u_mv  # u_mv stays the thesis's minimum-variance control


def test_large_increment_weight_holds_the_previous_output() -> None:
    """ρ_Δ ≫ b1²: the target is u(t−1), reached when some α gives it."""
    a, b = (-1.2, 0.5, -0.1), (0.3, 0.6, 0.05)
    s5 = [0.01, 0.005, -0.002, 0.0, -0.001]  # u(t−1) = 0 is always reachable (α = 1)
    r = PoleShiftController(_thesis(increment_weight=1e9), -1.0, 1.0).compute(a, b, *s5)
    assert abs(r.u) < 1e-6


def test_controller_default_unchanged_and_weights_in_config() -> None:
    assert PoleShiftConfig().effort_weight == 0.0
    assert PoleShiftConfig().increment_weight == 0.0
    cfg = from_mapping(ControllerConfig, {"pole_shift": {"increment_weight": 0.2}})
    assert cfg.pole_shift.increment_weight == 0.2
    for bad in (-0.1, math.nan):
        with pytest.raises(ConfigError, match=r"pole_shift\.increment_weight"):
            from_mapping(ControllerConfig, {"pole_shift": {"increment_weight": bad}})
        with pytest.raises(ConfigError, match=r"pole_shift\.effort_weight"):
            from_mapping(ControllerConfig, {"pole_shift": {"effort_weight": bad}})


def test_controller_runs_with_weights_and_stays_in_limits() -> None:
    """A PSS-like closed loop with the weights: finite, within limits, APSS active."""
    from sim_hil.studies.quiet import PSS_A, PSS_B, quiet_controller_config

    base = quiet_controller_config()
    cfg = dataclasses.replace(
        base, pole_shift=dataclasses.replace(base.pole_shift, increment_weight=0.1)
    )
    ctl = Controller(cfg)
    rng = np.random.default_rng(0)
    y = [0.0, 0.0, 0.0]
    u = [0.0, 0.0, 0.0]
    for t in range(600):
        yn = (
            -PSS_A[0] * y[-1] - PSS_A[1] * y[-2] - PSS_A[2] * y[-3]
            + PSS_B[0] * u[-1] + PSS_B[1] * u[-2] + PSS_B[2] * u[-3]
            + 1e-3 * rng.standard_normal() + (0.05 if t == 300 else 0.0)
        )  # fmt: skip
        y.append(yn)
        r = ctl.step(yn)
        assert math.isfinite(r.u) and cfg.u_min <= r.u <= cfg.u_max
        u.append(r.u)
    assert r.state.value == "active"


def test_product_law_removes_the_voltage_step_chatter() -> None:
    """The single machine's V_ref steps (``benchmarks/apss_chatter.py``): with the thesis's law
    (one-step criterion, every pole shifted, α ≥ 0.5 α_s, no washout) the APSS output
    alternates sample to sample; the product's law (predictive criterion, modal shift,
    F guard, α slew limit, 3 s washout) does not. Measured (commissioning seeds 0-4),
    mean |Δ²u| in pu: thesis 0.034, 0.019, 0.013, 0.009, 0.017; product 1.0e-4, 7e-5, 6e-5,
    6e-5, 1.0e-4; the CPSS 3.6e-5. Bounds: the thesis law exceeds 0.01 for a seed of 0-2,
    the product law stays below 5e-4 (≈ 14× the CPSS) for each of them."""
    from sim_hil.scenarios import NAMED
    from sim_hil.studies import runner

    sc0 = NAMED["smib-voltage-step"]
    product = runner.apss_config("speed")
    thesis = dataclasses.replace(product, washout_s=0.0, pole_shift=_thesis())

    def d2(cfg: ControllerConfig, seed: int) -> float:
        res = runner.run_smib(dataclasses.replace(sc0, seed=seed), "apss", config=cfg)
        vs = np.asarray(res.vs[1:])  # Vs held over each period: the controller's outputs
        return float(np.mean(np.abs(np.diff(vs, 2))))

    assert max(d2(thesis, s) for s in range(3)) > 0.01
    assert max(d2(product, s) for s in range(3)) < 5e-4

"""Pole-shift control (eqs. 4.11-4.27): identity, optimum, limits and guards.

Tolerances: the identity A F + B G = A(α z⁻¹) holds to 1e-9 (coefficients of size ≤ ~10 and
M's condition number ≤ 1e4, so a backward-stable solve leaves ~1e-12); criterion comparisons
allow 1e-12 relative slack for rounding.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from firmware_py.config import PoleShiftConfig
from firmware_py.poleshift import (
    PoleShiftController,
    PsFlag,
    solve_fg,
    sylvester_matrix,
)
from firmware_py.poly import max_root_modulus, polyval3

Triple = tuple[float, float, float]
par = st.floats(-2.0, 2.0, allow_nan=False)
sig = st.floats(-1.0, 1.0, allow_nan=False)


def _coprime(a: Triple, b: Triple) -> bool:
    return bool(np.linalg.cond(sylvester_matrix(a, b)) < 1e4) and abs(b[0]) > 1e-3


def test_checked_example_from_notes() -> None:
    a, b = (-1.6, 0.9, -0.2), (0.05, 0.03, -0.01)
    F, G = solve_fg(a, b, 0.8)
    cl = np.polyadd(np.convolve([1.0, *a], F), np.convolve([0.0, *b], G))
    expected = [1.0, -1.28, 0.576, -0.1024, 0.0, 0.0]
    assert np.allclose(cl, expected, atol=1e-12)


@settings(max_examples=300, deadline=None)
@given(par, par, par, sig, sig, sig, st.floats(0.0, 1.0))
def test_identity_holds(
    a1: float, a2: float, a3: float, b1: float, b2: float, b3: float, frac: float
) -> None:
    a, b = (a1, a2, a3), (b1, b2, b3)
    assume(_coprime(a, b))
    rho = max_root_modulus(*a)
    alpha = frac * min(1.0 / rho if rho > 0 else 1.0, 10.0)
    F, G = solve_fg(a, b, alpha)
    lhs = np.polyadd(np.convolve([1.0, *a], F), np.convolve([0.0, *b], G))
    rhs = np.array([1.0, a1 * alpha, a2 * alpha**2, a3 * alpha**3, 0.0, 0.0])
    assert np.max(np.abs(lhs - rhs)) <= 1e-9


def _criterion(
    ctl: PoleShiftController, a: Triple, b: Triple, sig5: list[float], u: float, y_ref: float
) -> float:
    y0, y1, y2, u1, u2 = sig5
    c = b[1] * u1 + b[2] * u2 - a[0] * y0 - a[1] * y1 - a[2] * y2
    return (c + b[0] * u - y_ref) ** 2


signals = st.lists(st.floats(-1.0, 1.0, allow_nan=False), min_size=5, max_size=5)


@settings(max_examples=300, deadline=None)
@given(par, par, par, sig, sig, sig, signals, st.floats(0.01, 2.0), st.floats(-0.5, 0.5))
def test_exact_never_worse_than_newton_and_within_limits(
    a1: float,
    a2: float,
    a3: float,
    b1: float,
    b2: float,
    b3: float,
    s5: list[float],
    umax: float,
    y_ref: float,
) -> None:
    a, b = (a1, a2, a3), (b1, b2, b3)
    assume(_coprime(a, b))
    exact = PoleShiftController(PoleShiftConfig.thesis(alpha_min_ratio=0.5), -umax, umax)
    newton = PoleShiftController(
        PoleShiftConfig.thesis(alpha_min_ratio=0.5, optimizer="newton"), -umax, umax
    )
    re = exact.compute(a, b, *s5, y_ref=y_ref)
    rn = newton.compute(a, b, *s5, y_ref=y_ref)
    for r in (re, rn):
        assert -umax <= r.u <= umax
        assert math.isfinite(r.u) and math.isfinite(r.J)
        assert abs(r.alpha) <= r.alpha_bound + 1e-12
    assert re.J <= rn.J * (1 + 1e-12) + 1e-15


@settings(max_examples=200, deadline=None)
@given(par, par, par, sig, sig, sig, signals, st.floats(0.01, 2.0), st.sampled_from([-1.0, 0.5]))
def test_exact_is_the_global_constrained_minimum(
    a1: float,
    a2: float,
    a3: float,
    b1: float,
    b2: float,
    b3: float,
    s5: list[float],
    umax: float,
    ratio: float,
) -> None:
    """A dense grid over α never finds a feasible point with a lower criterion."""
    a, b = (a1, a2, a3), (b1, b2, b3)
    assume(_coprime(a, b))
    ctl = PoleShiftController(PoleShiftConfig.thesis(alpha_min_ratio=ratio), -umax, umax)
    r = ctl.compute(a, b, *s5)
    assume(not r.flags & PsFlag.UNREACHABLE)
    # rebuild u(α) independently from F, G at each grid α (eqs. 4.11-4.13)
    y0, y1, y2, u1, u2 = s5
    X = np.array([-u1, -u2, -y0, -y1, -y2])
    M = sylvester_matrix(a, b)
    best = math.inf
    lo = ctl.config.alpha_min_ratio * r.alpha_bound
    for alpha in np.linspace(lo, r.alpha_bound, 801):
        L = np.array([a1 * (alpha - 1), a2 * (alpha**2 - 1), a3 * (alpha**3 - 1), 0, 0])
        u = float(X @ np.linalg.solve(M, L))
        if -umax <= u <= umax:
            best = min(best, _criterion(ctl, a, b, s5, u, 0.0))
    assert r.J <= best * (1 + 1e-9) + 1e-12


def test_u_at_alpha_one_is_zero() -> None:
    """L(1) = 0, so u(1) = 0: the loop with α = 1 is the open loop (eq. 4.11)."""
    a, b = (-1.2, 0.5, -0.1), (0.3, 0.1, 0.05)
    F, G = solve_fg(a, b, 1.0)
    assert np.allclose(F, [1, 0, 0]) and np.allclose(G, 0)


def test_singular_model_gives_flag_and_zero() -> None:
    ctl = PoleShiftController(PoleShiftConfig(), -0.1, 0.1)
    r = ctl.compute((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.1, 0.0, 0.0, 0.0, 0.0)
    assert r.u == 0.0 and r.flags & PsFlag.ILL_CONDITIONED
    # common factor (z − 0.5) in A and B: resultant zero
    a = (-1.5, 0.5, 0.0)  # (z − 1)(z − 0.5) z
    b = (1.0, -0.5, 0.0)  # z (z − 0.5)
    r = ctl.compute(a, b, 0.1, 0.0, 0.0, 0.0, 0.0)
    assert r.u == 0.0 and r.flags & PsFlag.ILL_CONDITIONED


def test_b1_zero_uses_fallback_alpha() -> None:
    cfg = PoleShiftConfig.thesis(alpha_min_ratio=0.5)
    ctl = PoleShiftController(cfg, -0.1, 0.1)
    a, b = (-1.2, 0.5, -0.1), (0.0, 0.2, 0.1)
    r = ctl.compute(a, b, 0.05, 0.01, 0.0, 0.0, 0.0)
    assert r.flags & PsFlag.B1_SMALL
    assert r.alpha == pytest.approx(min(cfg.alpha_fallback, r.alpha_bound))
    assert math.isfinite(r.u) and -0.1 <= r.u <= 0.1


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_nonfinite_anywhere_gives_zero(bad: float) -> None:
    ctl = PoleShiftController(PoleShiftConfig(), -0.1, 0.1)
    r = ctl.compute((-1.2, 0.5, bad), (0.3, 0.1, 0.05), 0.1, 0.0, 0.0, 0.0, 0.0)
    assert r.u == 0.0 and r.flags & PsFlag.NONFINITE
    r = ctl.compute((-1.2, 0.5, -0.1), (0.3, 0.1, 0.05), bad, 0.0, 0.0, 0.0, 0.0)
    assert r.u == 0.0 and r.flags & PsFlag.NONFINITE


def test_limit_is_the_output_when_optimum_outside() -> None:
    """Section 3.2.6.2: an optimum beyond the limit yields the limit itself."""
    a, b = (-1.2, 0.5, -0.1), (0.3, 0.1, 0.05)
    wide = PoleShiftController(PoleShiftConfig.thesis(alpha_min_ratio=0.5), -10.0, 10.0).compute(
        a, b, 1.0, 0.5, 0.0, 0.0, 0.0
    )
    assert abs(wide.u) > 0.05
    narrow = PoleShiftController(PoleShiftConfig.thesis(alpha_min_ratio=0.5), -0.05, 0.05).compute(
        a, b, 1.0, 0.5, 0.0, 0.0, 0.0
    )
    assert narrow.u == pytest.approx(math.copysign(0.05, wide.u))
    assert narrow.flags & PsFlag.LIMITED


def test_cubic_form_matches_direct_solution() -> None:
    """u(α) from the cubic (eq. 4.15) equals Xᵀ M⁻¹ L(α) (eq. 4.13) at the chosen α."""
    a, b = (-2.5, 2.1, -0.55), (0.02, 0.015, 0.005)
    s5 = [0.01, 0.012, 0.009, 0.0, 0.001]
    ctl = PoleShiftController(PoleShiftConfig.thesis(alpha_min_ratio=0.5), -1.0, 1.0)
    r = ctl.compute(a, b, *s5)
    F, G = solve_fg(a, b, r.alpha)
    y0, y1, y2, u1, u2 = s5
    u_direct = -F[1] * u1 - F[2] * u2 - G[0] * y0 - G[1] * y1 - G[2] * y2
    assert r.u == pytest.approx(u_direct, rel=1e-9, abs=1e-12)
    assert polyval3 is not None

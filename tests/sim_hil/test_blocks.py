"""Block library: step responses against the analytic solutions (tolerance 1e-8 absolute)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from sim_hil.blocks import (
    clamp,
    clamp_array,
    lag_derivative,
    lead_lag_derivative,
    lead_lag_output,
    nonwindup_lag_derivative,
    nonwindup_lag_derivative_array,
    washout_derivative,
    washout_output,
)

TOL = 1e-8
T_EVAL = np.linspace(0.0, 3.0, 61)


def _integrate(deriv, x0: float, t_eval=T_EVAL):  # type: ignore[no-untyped-def]
    sol = solve_ivp(lambda t, x: [deriv(float(x[0]))], (0.0, float(t_eval[-1])), [x0],
                    t_eval=t_eval, rtol=1e-12, atol=1e-13, method="DOP853")
    return sol.y[0]


def test_lag_step_matches_exponential() -> None:
    K, T = 2.5, 0.4
    x = _integrate(lambda x: lag_derivative(x, 1.0, K, T), 0.0)
    np.testing.assert_allclose(x, K * (1.0 - np.exp(-T_EVAL / T)), atol=TOL)


def test_lead_lag_step_matches_analytic() -> None:
    TC, TB = 1.0, 0.5
    x = _integrate(lambda x: lead_lag_derivative(x, 1.0, TB), 0.0)
    y = np.array([lead_lag_output(float(xi), 1.0, TC, TB) for xi in x])
    np.testing.assert_allclose(y, 1.0 - (1.0 - TC / TB) * np.exp(-T_EVAL / TB), atol=TOL)


def test_lead_lag_with_zero_tb_is_unity() -> None:
    assert lead_lag_output(0.3, 1.7, 0.0, 0.0) == 1.7


def test_washout_step_decays_to_zero() -> None:
    T = 0.7
    x = _integrate(lambda x: washout_derivative(x, 1.0, T), 0.0)
    y = np.array([washout_output(float(xi), 1.0) for xi in x])
    np.testing.assert_allclose(y, np.exp(-T_EVAL / T), atol=TOL)


def test_linear_blocks_evaluate_arrays_elementwise() -> None:
    x = np.array([0.1, -0.4, 2.0])
    u = np.array([1.0, 0.5, -3.0])
    got = lag_derivative(x, u, 2.0, 0.5)
    want = np.array([lag_derivative(float(a), float(b), 2.0, 0.5)
                     for a, b in zip(x, u, strict=True)])
    np.testing.assert_allclose(got, want, rtol=0, atol=0)
    np.testing.assert_allclose(lead_lag_output(x, u, 1.0, 10.0),
                               [lead_lag_output(float(a), float(b), 1.0, 10.0)
                                for a, b in zip(x, u, strict=True)], rtol=0, atol=0)


def test_clamp_scalar_and_array() -> None:
    assert clamp(2.0, -1.0, 1.0) == 1.0
    assert clamp(-2.0, -1.0, 1.0) == -1.0
    assert clamp(0.25, -1.0, 1.0) == 0.25
    np.testing.assert_array_equal(clamp_array(np.array([-2.0, 0.5, 3.0]), -1.0, 1.0),
                                  [-1.0, 0.5, 1.0])


def test_nonwindup_lag_holds_at_limit_and_leaves_at_once() -> None:
    K, T, lo, hi = 10.0, 0.2, -1.0, 1.0
    # at the upper limit, pushed outward: held
    assert nonwindup_lag_derivative(hi, 5.0, K, T, lo, hi) == 0.0
    # at the upper limit, input reversed: leaves immediately with the lag's slope
    assert nonwindup_lag_derivative(hi, -0.5, K, T, lo, hi) == pytest.approx((-5.0 - hi) / T)
    assert nonwindup_lag_derivative(lo, -5.0, K, T, lo, hi) == 0.0
    # inside the limits it is the plain lag
    assert nonwindup_lag_derivative(0.2, 0.05, K, T, lo, hi) == pytest.approx((0.5 - 0.2) / T)


def test_nonwindup_lag_step_saturates_then_recovers_without_delay() -> None:
    """Drive into the limit for 1 s, then reverse: output leaves the limit at once."""
    K, T, lo, hi = 10.0, 0.1, -1.0, 1.0

    def u(t: float) -> float:
        return 1.0 if t < 1.0 else -0.05

    def deriv(t: float, x: np.ndarray) -> list[float]:
        return [nonwindup_lag_derivative(float(x[0]), u(t), K, T, lo, hi)]

    s1 = solve_ivp(deriv, (0.0, 1.0), [0.0], max_step=1e-3, rtol=1e-10, atol=1e-12)
    assert s1.y[0, -1] == pytest.approx(hi, abs=1e-6)  # state pinned at the limit, no windup
    t2 = np.linspace(1.0, 1.5, 11)
    s2 = solve_ivp(deriv, (1.0, 1.5), [s1.y[0, -1]], t_eval=t2, max_step=1e-3,
                   rtol=1e-10, atol=1e-12)
    want = -0.5 + (hi + 0.5) * np.exp(-(t2 - 1.0) / T)
    np.testing.assert_allclose(s2.y[0], want, atol=1e-5)


def test_nonwindup_array_matches_scalar() -> None:
    x = np.array([1.0, 1.0, -1.0, 0.0])
    u = np.array([5.0, -0.5, -5.0, 0.01])
    got = nonwindup_lag_derivative_array(x, u, 10.0, 0.2, -1.0, 1.0)
    want = [nonwindup_lag_derivative(float(a), float(b), 10.0, 0.2, -1.0, 1.0)
            for a, b in zip(x, u, strict=True)]
    np.testing.assert_allclose(got, want, rtol=1e-15)
    assert math.isfinite(float(got.sum()))

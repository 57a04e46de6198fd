"""ST1A exciter: validation, steady state and small-signal gain against analytic responses."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from firmware_py.errors import ConfigError
from sim_hil.models.exciter.st1a import ST1A, THESIS_ST1A, ST1AParams


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"TB": -1.0}, "exciter.TB"),
        ({"TR": -0.01}, "exciter.TR"),
        ({"VRMIN": 8.0}, "exciter.VRMIN"),
        ({"VAMIN": 1.0, "VAMAX": 0.0}, "exciter.VAMIN"),
        ({"TB": 0.0, "TC": 1.0}, "exciter.TB"),
        ({"TB1": 0.0, "TC1": 0.5}, "exciter.TB1"),
        ({"KA": 0.0}, "exciter.KA"),
        ({"KF": 0.1}, "exciter.KF"),  # TA = 0 with rate feedback: algebraic loop
        ({"KC": float("nan")}, "exciter.KC"),
    ],
)
def test_bad_parameters_name_the_field(changes: dict[str, float], field: str) -> None:
    with pytest.raises(ConfigError) as err:
        dataclasses.replace(THESIS_ST1A, **changes)
    assert err.value.field == field


def _simulate(exc: ST1A, x0: list[float], vt: float, vref: float, ifd: float,
              t_end: float, t_eval: np.ndarray) -> np.ndarray:
    def f(t: float, x: np.ndarray) -> list[float]:
        xs = [float(v) for v in x]
        _, v_i, y1, y2, va = exc.regulator(xs, vt, vref, 0.0, ifd)
        return list(exc.derivatives(xs, vt, v_i, y1, y2, va))

    sol = solve_ivp(f, (0.0, t_end), x0, t_eval=t_eval, rtol=1e-11, atol=1e-13,
                    method="DOP853")
    efd = []
    for k in range(sol.y.shape[1]):
        xs = [float(v) for v in sol.y[:, k]]
        efd.append(exc.ceiling(exc.regulator(xs, vt, vref, 0.0, ifd)[0], vt, ifd))
    return np.array(efd)


def test_steady_state_has_zero_derivatives() -> None:
    exc = ST1A()
    x, vref = exc.steady_state(efd=1.74, ifd=1.74, vt=1.0)
    v5, v_i, y1, y2, va = exc.regulator(x, 1.0, vref, 0.0, 1.74)
    assert exc.ceiling(v5, 1.0, 1.74) == pytest.approx(1.74, abs=1e-12)
    assert max(abs(d) for d in exc.derivatives(x, 1.0, v_i, y1, y2, va)) < 1e-12


def test_small_signal_gain_transient_and_steady() -> None:
    """A ΔV_REF step gives ΔE_FD(t) = K_A ΔV [1 − (1 − T_C/T_B) e^{−t/T_B}] with V_T held.

    Transient gain K_A T_C/T_B = 19 just after the step, steady gain K_A = 190.
    """
    p = THESIS_ST1A
    exc = ST1A(p)
    efd0, vt = 1.5, 1.0
    x0, vref0 = exc.steady_state(efd0, efd0, vt)
    dv = 1e-3
    t = np.linspace(0.0, 60.0, 121)
    efd = _simulate(exc, x0, vt, vref0 + dv, efd0, 60.0, t)
    want = efd0 + p.KA * dv * (1.0 - (1.0 - p.TC / p.TB) * np.exp(-t / p.TB))
    np.testing.assert_allclose(efd, want, atol=1e-8)
    assert (efd[0] - efd0) / dv == pytest.approx(p.KA * p.TC / p.TB, rel=1e-9)
    assert (efd[-1] - efd0) / dv == pytest.approx(p.KA, rel=0.01)  # 60 s = 6 T_B


def test_ceiling_scales_with_vt_and_kc() -> None:
    exc = ST1A()
    assert exc.ceiling(100.0, 0.5, 2.0) == pytest.approx(0.5 * 7.8 - 0.08 * 2.0)
    assert exc.ceiling(-100.0, 0.5, 2.0) == pytest.approx(0.5 * -6.7)


def test_steady_state_outside_ceiling_names_field() -> None:
    with pytest.raises(ConfigError) as err:
        ST1A().steady_state(efd=9.0, ifd=9.0, vt=1.0)
    assert err.value.field == "exciter.VRMAX"


def test_first_order_regulator_with_ta() -> None:
    """T_A > 0 and T_B = T_C = 0: E_FD = K_A/(1 + sT_A) ΔV_REF (no windup inside the limits)."""
    p = ST1AParams(TB=0.0, TC=0.0, TA=0.05, KA=50.0)
    exc = ST1A(p)
    x0, vref0 = exc.steady_state(1.0, 1.0, 1.0)
    t = np.linspace(0.0, 0.5, 26)
    efd = _simulate(exc, x0, 1.0, vref0 + 1e-3, 1.0, 0.5, t)
    np.testing.assert_allclose(efd, 1.0 + 50.0 * 1e-3 * (1.0 - np.exp(-t / 0.05)), atol=1e-9)

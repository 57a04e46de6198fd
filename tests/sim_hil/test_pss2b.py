"""PSS2B: validation, steady state, and step responses of both inputs against scipy.signal.

The reference is IEEE 421.5-2016's PSS2B block diagram written as one transfer function per
input (linear range, limits wide) and stepped by scipy.signal; the model is the plant's own
block code (:class:`sim_hil.models.pss.pss2b.PSS2B`) integrated by solve_ivp (Radau,
rtol 1e-11). Tolerance 1e-7 pu on an output of order 0.1-1 pu (the integration's error is
about 1e-10).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import signal
from scipy.integrate import solve_ivp

from firmware_py.errors import ConfigError
from sim_hil.models.pss.pss2b import PSS2B, PSS2BParams, for_machine


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"TW1": 0.0}, "pss2b.TW1"),
        ({"T7": 0.0}, "pss2b.T7"),
        ({"T9": -0.1}, "pss2b.T9"),
        ({"M": 2.5}, "pss2b.M"),
        ({"M": 5, "N": 3}, "pss2b.M"),  # 15 blocks > 10
        ({"T11": 0.0, "T10": 0.1}, "pss2b.T11"),
        ({"VSTMIN": 0.2}, "pss2b.VSTMIN"),
        ({"KS1": float("nan")}, "pss2b.KS1"),
    ],
)
def test_bad_parameters_name_the_field(changes: dict[str, float], field: str) -> None:
    with pytest.raises(ConfigError) as err:
        dataclasses.replace(PSS2BParams(), **changes)
    assert err.value.field == field


def test_ks2_belongs_to_the_machine() -> None:
    assert for_machine(PSS2BParams(T7=8.0), 4.0).KS2 == pytest.approx(1.0)
    with pytest.raises(ConfigError) as err:
        for_machine(PSS2BParams(), 0.0)
    assert err.value.field == "pss2b.H"


def test_steady_state_output_is_zero() -> None:
    pss = PSS2B(PSS2BParams())
    x = pss.steady_state()
    vs, dx = pss.evaluate(x, 0.0, 0.0)
    assert vs == 0.0
    assert max(abs(d) for d in dx) == 0.0


def _poly(tc: float) -> list[float]:
    return [tc, 1.0]


def _washout(tw: float) -> tuple[list[float], list[float]]:
    return ([tw, 0.0], [tw, 1.0]) if tw > 0.0 else ([1.0], [1.0])


def _mul(*polys: list[float]) -> np.ndarray:
    out = np.array([1.0])
    for p in polys:
        out = np.polymul(out, p)
    return out


def _reference(p: PSS2BParams, branch: str, amplitude: float, t: np.ndarray) -> np.ndarray:
    """Step of ``amplitude`` on input 1 (``speed``) or input 2 (``power``) of IEEE 421.5's
    PSS2B: V_ST = LL·KS1·(F·A + (KS3·F − 1)·B), F = [(1 + sT8)/(1 + sT9)^M]^N (unity when
    M, N or T9 is 0)."""
    bypass = p.M == 0 or p.N == 0 or p.T9 == 0.0  # IEEE 421.5: the filter is then unity
    f_num = np.array([1.0]) if bypass else _mul(*[_poly(p.T8)] * p.N)
    f_den = np.array([1.0]) if bypass else _mul(*[_poly(p.T9)] * (p.M * p.N))
    ll_num = _mul(_poly(p.T1), _poly(p.T3), _poly(p.T10))
    ll_den = _mul(_poly(p.T2), _poly(p.T4), _poly(p.T11))
    if branch == "speed":
        (n1, d1), (n2, d2) = _washout(p.TW1), _washout(p.TW2)
        num = _mul(n1, n2, f_num, ll_num) * p.KS1
        den = _mul(d1, d2, _poly(p.T6), f_den, ll_den)
    else:
        (n3, d3), (n4, d4) = _washout(p.TW3), _washout(p.TW4)
        # KS3·F − 1 = (KS3·f_num − f_den)/f_den
        ramp = np.polysub(p.KS3 * f_num, f_den)
        num = _mul(n3, n4, [p.KS2], ramp, ll_num) * p.KS1
        den = _mul(d3, d4, _poly(p.T7), f_den, ll_den)
    _, y = signal.step(signal.lti(num, den), T=t)
    return amplitude * np.asarray(y)


def _model(p: PSS2BParams, branch: str, amplitude: float, t: np.ndarray) -> np.ndarray:
    pss = PSS2B(p)
    u1, u2 = (amplitude, 0.0) if branch == "speed" else (0.0, amplitude)

    def rhs(_t: float, x: np.ndarray) -> list[float]:
        return pss.evaluate([float(v) for v in x], u1, u2)[1]

    sol = solve_ivp(
        rhs,
        (0.0, float(t[-1])),
        pss.steady_state(),
        t_eval=t,
        rtol=1e-11,
        atol=1e-14,
        method="Radau",
    )
    assert sol.success, sol.message
    return np.array(
        [pss.evaluate([float(v) for v in sol.y[:, k]], u1, u2)[0] for k in range(t.size)]
    )


WIDE = {"VSTMAX": 10.0, "VSTMIN": -10.0, "VSI1MAX": 10.0, "VSI1MIN": -10.0}

PARAMS = {
    "typical (M = 5, N = 1)": PSS2BParams(**WIDE, KS1=4.0, T1=0.2, T2=0.04, T3=0.1, T4=0.05),
    "T6, TW4, third lead-lag, M = 2, N = 2": PSS2BParams(
        **WIDE,
        KS1=2.0,
        T6=0.03,
        TW4=3.0,
        T8=0.3,
        T9=0.15,
        M=2,
        N=2,
        T10=0.3,
        T11=0.1,
        TW2=0.0,
        KS3=0.8,
    ),
    "ramp filter bypassed, KS3 = 0.7": PSS2BParams(**WIDE, M=0, KS1=3.0, KS3=0.7),
}


@pytest.mark.parametrize("branch", ["speed", "power"])
@pytest.mark.parametrize("name", list(PARAMS))
def test_step_matches_the_ieee_transfer_function(name: str, branch: str) -> None:
    p = for_machine(PARAMS[name], 3.5)
    t = np.linspace(0.0, 4.0, 401)
    amplitude = 0.01 if branch == "speed" else 0.2
    y = _model(p, branch, amplitude, t)
    ref = _reference(p, branch, amplitude, t)
    assert np.max(np.abs(ref)) > 1e-3  # the step moves the output
    np.testing.assert_allclose(y, ref, atol=1e-7)

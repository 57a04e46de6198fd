"""PSS1A: validation, steady state, and a step response against scipy.signal (linear range)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import signal
from scipy.integrate import solve_ivp

from firmware_py.errors import ConfigError
from sim_hil.models.pss.pss1a import PSS1A, THESIS_PSS1A, PSS1AParams


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"T5": 0.0}, "pss.T5"),
        ({"T6": -0.1}, "pss.T6"),
        ({"T2": 0.0}, "pss.T2"),  # T1 = 0.1 with T2 = 0
        ({"VSTMIN": 0.2}, "pss.VSTMIN"),
        ({"A1": -1.0}, "pss.A1"),
    ],
)
def test_bad_parameters_name_the_field(changes: dict[str, float], field: str) -> None:
    with pytest.raises(ConfigError) as err:
        dataclasses.replace(THESIS_PSS1A, **changes)
    assert err.value.field == field


def test_steady_state_output_is_zero() -> None:
    pss = PSS1A()
    x = pss.steady_state(0.37)
    vs, dx = pss.evaluate(x, 0.37)
    assert vs == 0.0
    assert max(abs(d) for d in dx) < 1e-15


def _step_response(params: PSS1AParams, amplitude: float, t: np.ndarray) -> np.ndarray:
    pss = PSS1A(params)
    x0 = pss.steady_state(0.0)
    sol = solve_ivp(lambda _t, x: list(pss.evaluate([float(v) for v in x], amplitude)[1]),
                    (0.0, float(t[-1])), x0, t_eval=t, rtol=1e-11, atol=1e-14,
                    method="Radau")
    return np.array([pss.evaluate([float(v) for v in sol.y[:, k]], amplitude)[0]
                     for k in range(t.size)])


def _reference(p: PSS1AParams, amplitude: float, t: np.ndarray) -> np.ndarray:
    s_num = np.polymul(np.polymul([p.KS * p.T5, 0.0], [p.T1, 1.0]), [p.T3, 1.0])
    s_den = np.polymul(np.polymul(np.polymul([p.T6, 1.0], [p.T5, 1.0]),
                                  np.polymul([p.T2, 1.0], [p.T4, 1.0])),
                       [p.A2, p.A1, 1.0] if p.A2 > 0 else ([p.A1, 1.0] if p.A1 > 0 else [1.0]))
    _, y = signal.step(signal.lti(s_num, s_den), T=t)
    return amplitude * np.asarray(y)


@pytest.mark.parametrize("params", [
    THESIS_PSS1A,
    dataclasses.replace(THESIS_PSS1A, A1=0.02, A2=0.0004, KS=0.5, T1=0.2, T2=0.05),
])
def test_step_matches_transfer_function(params: PSS1AParams) -> None:
    params = dataclasses.replace(params, VSTMAX=10.0, VSTMIN=-10.0)  # linear range
    t = np.linspace(0.0, 2.0, 401)
    amplitude = 0.5
    y = _step_response(params, amplitude, t)
    ref = _reference(params, amplitude, t)
    assert np.max(np.abs(ref)) < params.VSTMAX
    np.testing.assert_allclose(y, ref, atol=1e-7)


def test_output_is_limited() -> None:
    pss = PSS1A()
    x = pss.steady_state(0.0)
    x[1] = -100.0  # washout state far below its input: large positive output
    assert pss.evaluate(x, 0.0)[0] == THESIS_PSS1A.VSTMAX

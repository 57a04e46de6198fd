"""Eq. B.8 governor: step in dδ/dt against g(t) = [a + b(1 − e^{−t/T_g})] u."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from firmware_py.errors import ConfigError
from sim_hil.models.governor.thesis_governor import (
    THESIS_GOVERNOR,
    ThesisGovernor,
    ThesisGovernorParams,
)


def test_step_response() -> None:
    gov = ThesisGovernor()
    p = THESIS_GOVERNOR
    u = 0.3  # rad/s
    t = np.linspace(0.0, 2.0, 41)
    sol = solve_ivp(lambda _t, x: [gov.evaluate(float(x[0]), u)[1]], (0.0, 2.0), [0.0],
                    t_eval=t, rtol=1e-12, atol=1e-14)
    g = np.array([gov.evaluate(float(xg), u)[0] for xg in sol.y[0]])
    np.testing.assert_allclose(g, (p.a + p.b * (1.0 - np.exp(-t / p.Tg))) * u, atol=1e-10)


def test_synchronous_speed_gives_zero_torque() -> None:
    assert ThesisGovernor().evaluate(0.0, 0.0) == (0.0, 0.0)


def test_bad_time_constant_names_field() -> None:
    with pytest.raises(ConfigError) as err:
        ThesisGovernorParams(Tg=0.0)
    assert err.value.field == "governor.Tg"

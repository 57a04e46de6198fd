"""SMIB initialisation: zero derivatives at t = 0 and drift < 1e-6 over 10 s undisturbed."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from firmware_py.errors import ConfigError
from sim_hil.models.machine.seventh_order import THESIS_MACHINE
from sim_hil.models.operating_point import THESIS_OPERATING_POINTS, OperatingPoint
from sim_hil.models.pss.pss1a import THESIS_PSS1A
from sim_hil.models.smib import PssInput, SmibParams, SmibPlant

OPS = sorted(THESIS_OPERATING_POINTS)
PLANTS = {
    "no-pss": SmibParams(),
    "cpss-speed": SmibParams(pss=THESIS_PSS1A),
    "cpss-power": SmibParams(pss=THESIS_PSS1A, pss_input=PssInput.POWER),
}


@pytest.mark.parametrize("plant", sorted(PLANTS))
@pytest.mark.parametrize("name", OPS)
def test_initial_derivatives_are_zero_and_outputs_match(name: str, plant: str) -> None:
    op = THESIS_OPERATING_POINTS[name]
    p = SmibPlant(PLANTS[plant], op)
    assert np.max(np.abs(p.derivative(p.x))) < 1e-10
    out = p.outputs()
    assert out.Pe == pytest.approx(op.P, abs=1e-10)
    assert out.Qe == pytest.approx(op.Q, abs=1e-10)
    assert out.Vt == pytest.approx(op.Vt, abs=1e-10)
    assert out.domega == 0.0
    assert out.Vs == 0.0


@pytest.mark.parametrize("plant", sorted(PLANTS))
@pytest.mark.parametrize("name", OPS)
def test_equilibrium_drift_below_1e_6_over_10_s(name: str, plant: str) -> None:
    p = SmibPlant(PLANTS[plant], THESIS_OPERATING_POINTS[name])
    x0 = p.x
    drift = 0.0
    for _ in range(200):  # 10 s at the 20 Hz sampling period
        p.step(0.05)
        drift = max(drift, float(np.max(np.abs(p.x - x0))))
    assert p.t == pytest.approx(10.0, abs=1e-9)
    assert drift < 1e-6


def test_equilibrium_reports_the_solved_point() -> None:
    p = SmibPlant(SmibParams(), THESIS_OPERATING_POINTS["normal-load"])
    eq = p.equilibrium
    assert eq.V_inf == pytest.approx(0.9687, abs=1e-4)
    assert np.degrees(eq.delta) == pytest.approx(32.56, abs=0.01)
    assert eq.Efd == pytest.approx(1.7412, abs=1e-4)
    assert eq.Tm == pytest.approx(0.97 + 0.007 * (0.97**2 + 0.97**2 * np.tan(np.arccos(0.97))**2),
                                  abs=1e-9)  # P + r_a |I|^2


def test_operating_point_beyond_exciter_ceiling_names_field() -> None:
    with pytest.raises(ConfigError) as err:
        SmibPlant(SmibParams(), OperatingPoint(P=5.0, pf=0.8, Vt=1.0))
    assert err.value.field == "exciter.VRMAX"


def test_operating_point_without_power_flow_names_field() -> None:
    with pytest.raises(ConfigError) as err:
        SmibPlant(SmibParams(), OperatingPoint(P=1.5, pf=0.5, leading=True, Vt=None, V_inf=0.2))
    assert err.value.field == "operating_point.P"


def test_bad_machine_parameter_names_field() -> None:
    with pytest.raises(ConfigError) as err:
        dataclasses.replace(THESIS_MACHINE, xf=1.0)  # below x_md: negative leakage
    assert err.value.field == "machine.xf"

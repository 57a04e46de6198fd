"""Power flow of the single-machine operating points."""

from __future__ import annotations

import cmath

import pytest

from firmware_py.errors import ConfigError
from sim_hil.models.network.two_line import THESIS_NETWORK
from sim_hil.models.operating_point import (
    THESIS_OPERATING_POINTS,
    OperatingPoint,
    solve_power_flow,
)

Z = THESIS_NETWORK.z_equivalent


@pytest.mark.parametrize("name", sorted(THESIS_OPERATING_POINTS))
def test_vt_given_reproduces_p_q_vt(name: str) -> None:
    op = THESIS_OPERATING_POINTS[name]
    vt, i, v_inf = solve_power_flow(op, Z)
    s = vt * i.conjugate()
    assert abs(vt) == pytest.approx(op.Vt, abs=1e-12)
    assert s.real == pytest.approx(op.P, abs=1e-12)
    assert s.imag == pytest.approx(op.Q, abs=1e-12)
    assert (vt - Z * i) == pytest.approx(complex(v_inf, 0.0), abs=1e-12)  # V_inf on real axis
    assert 0.9 < v_inf < 1.1


def test_leading_power_factor_absorbs_vars() -> None:
    assert THESIS_OPERATING_POINTS["leading-pf"].Q < 0.0 < THESIS_OPERATING_POINTS["fault"].Q


def test_vinf_given_solves_for_vt() -> None:
    op = OperatingPoint(P=0.97, pf=0.97, Vt=None, V_inf=0.9687)
    vt, i, _ = solve_power_flow(op, Z)
    s = vt * i.conjugate()
    assert s.real == pytest.approx(0.97, abs=1e-12)
    assert abs(vt - Z * i) == pytest.approx(0.9687, abs=1e-12)
    assert abs(vt) == pytest.approx(1.0, abs=1e-3)
    assert cmath.phase(vt) > 0.0


def test_no_power_flow_solution_names_field() -> None:
    op = OperatingPoint(P=1.9, pf=0.8, leading=True, Vt=None, V_inf=0.3)
    with pytest.raises(ConfigError, match="no power-flow solution") as err:
        solve_power_flow(op, complex(0.05, 0.5))
    assert err.value.field == "operating_point.P"


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"P": -0.1, "pf": 0.9}, "operating_point.P"),
        ({"P": 0.5, "pf": 1.2}, "operating_point.pf"),
        ({"P": 0.5, "pf": 0.0}, "operating_point.pf"),
        ({"P": 0.5, "pf": 0.9, "Vt": None}, "operating_point.Vt"),
        ({"P": 0.5, "pf": 0.9, "Vt": 1.0, "V_inf": 1.0}, "operating_point.Vt"),
        ({"P": 0.5, "pf": 0.9, "Vt": -1.0}, "operating_point.Vt"),
    ],
)
def test_bad_operating_point_names_field(kwargs: dict[str, float], field: str) -> None:
    with pytest.raises(ConfigError) as err:
        OperatingPoint(**kwargs)  # type: ignore[arg-type]
    assert err.value.field == field

"""Five-machine plant: initialisation, equilibrium, events, inputs and bad data.

Its speed (≥ 10× real time) is a benchmark: benchmarks/plant_speed.py.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
import pytest

from firmware_py.errors import ConfigError, SimulationError
from sim_hil.models.machine.fifth_order import (
    THESIS_MACHINES,
    FifthOrderMachine,
    FifthOrderMachineParams,
)
from sim_hil.models.multimachine import (
    CPSS_LARGE,
    CPSS_SMALL,
    THESIS_MULTIMACHINE,
    MultiMachineOutputs,
    MultiMachineParams,
    MultiMachinePlant,
    NetworkTopology,
    UnitParams,
)
from sim_hil.models.network.five_machine import THESIS_SCHEDULE

DT = 0.05  # the controller's sampling period
PLANTS = {
    "no-pss": THESIS_MULTIMACHINE,
    "cpss-g1-g3": THESIS_MULTIMACHINE.with_cpss(G1=CPSS_LARGE, G2=CPSS_LARGE, G3=CPSS_SMALL),
    "cpss-all": THESIS_MULTIMACHINE.with_cpss(
        G1=CPSS_LARGE, G2=CPSS_LARGE, G3=CPSS_SMALL, G4=CPSS_LARGE, G5=CPSS_SMALL),
}


def run(plant: MultiMachinePlant, t_end: float,
        events: dict[float, Callable[[], None]] | None = None) -> list[MultiMachineOutputs]:
    """Step at 20 Hz to ``t_end``, calling ``events[t]()`` at the sample instants given."""
    events = events or {}
    out = []
    for k in range(round(t_end / DT)):
        t = round(k * DT, 9)
        if t in events:
            events[t]()
        out.append(plant.step(DT))
    return out


@pytest.fixture(scope="module")
def plant() -> MultiMachinePlant:
    return MultiMachinePlant()


@pytest.mark.parametrize("name", sorted(PLANTS))
def test_initial_derivatives_are_zero_and_outputs_match_the_network(name: str) -> None:
    p = MultiMachinePlant(PLANTS[name])
    assert np.max(np.abs(p.derivative(p.x))) < 1e-10
    out = p.outputs()
    for k, u in enumerate(p.equilibrium.units):
        o = out[u.name]
        assert o.Pe == pytest.approx(u.P, abs=1e-10)
        assert o.Qe == pytest.approx(u.Q, abs=1e-10)
        assert o.Vt == pytest.approx(THESIS_SCHEDULE.V[k], abs=1e-10)
        assert o.Te == pytest.approx(u.Tm, abs=1e-10)
        assert o.Efd == pytest.approx(u.Efd, abs=1e-10)
        assert o.domega == 0.0
        assert o.Vs == pytest.approx(0.0, abs=1e-12)
    assert p.equilibrium.units[2].P == pytest.approx(0.8095, abs=1e-3)  # not 1.8055
    # terminal bus voltages reproduce the schedule, load buses as in the module docstring
    v = p.bus_voltages()
    np.testing.assert_allclose(v[:5], THESIS_SCHEDULE.V, atol=1e-10)
    np.testing.assert_allclose(v[5:], [1.0135, 0.9869, 0.9842], atol=1e-4)


@pytest.mark.parametrize("name", sorted(PLANTS))
def test_equilibrium_drift_below_1e_6_over_10_s(name: str) -> None:
    p = MultiMachinePlant(PLANTS[name])
    x0 = p.x
    drift = 0.0
    for _ in range(200):
        p.step(DT)
        drift = max(drift, float(np.max(np.abs(p.x - x0))))
    assert p.t == pytest.approx(10.0, abs=1e-9)
    assert drift < 1e-6


def test_torque_step_on_g3_runs_15_s_and_settles_to_the_governor_droop() -> None:
    p = MultiMachinePlant()
    out = run(p, 15.0, {1.0: lambda: p.step_torque("G3", -0.10)})
    assert all(math.isfinite(o[u].delta) for o in out for u in p.names)
    d3 = [o["G3"].domega for o in out]
    assert min(d3) < -1e-4
    # steady state: every machine at the same Δω, the governors supply −ΔT_m:
    # Δω ≈ ΔT_m / (ω0 Σ(a + b)) (load power changes a little with the bus voltages)
    w0 = THESIS_MACHINES["G1"].omega0
    gain = sum(u.governor.a + u.governor.b for u in p.params.units) * w0
    expected = 0.10 / gain
    final = [out[-1][u].domega for u in p.names]
    assert max(final) - min(final) < 1e-5
    assert final[2] == pytest.approx(expected, rel=0.1)


def test_g3_step_and_return_comes_back_to_the_initial_point() -> None:
    """mm-g3-step without PSS (with the CPSS on G1/G2 a 0.27 Hz mode with ζ ≈ 0.01 makes the
    return take minutes, see test_five_machine_modes.py)."""
    p = MultiMachinePlant()
    y0 = p.outputs()
    out = run(p, 50.0, {1.0: lambda: p.step_torque("G3", -0.10),
                        10.0: lambda: p.step_torque("G3", 0.10)})
    for u in p.names:
        assert out[-1][u].Pe == pytest.approx(y0[u].Pe, abs=1e-3)
        assert out[-1][u].Vt == pytest.approx(y0[u].Vt, abs=1e-4)


def test_fault_clear_and_restore_runs_and_returns_to_the_initial_point() -> None:
    p = MultiMachinePlant()
    y0 = p.outputs()
    during: list[float] = []

    def fault() -> None:
        p.apply_fault()
        during.append(p.step(0.0 + DT / 10).machines["G3"].Vt)  # 5 ms into the fault

    out = run(p, 60.0, {1.0: fault, 1.05: p.open_line, 11.0: p.reclose_line})
    assert p.topology == NetworkTopology.NORMAL
    assert during[0] < 0.3  # G3 feeds bus 3, next to the fault
    assert all(math.isfinite(o[u].delta) for o in out for u in p.names)
    assert max(o["G3"].Efd for o in out) > 7.0  # exciter at its ceiling during the fault
    rel0 = y0["G3"].delta - y0["G1"].delta
    assert out[-1]["G3"].delta - out[-1]["G1"].delta == pytest.approx(rel0, abs=1e-4)
    for u in p.names:
        assert out[-1][u].Pe == pytest.approx(y0[u].Pe, abs=1e-4)


def test_line_open_steady_state_differs_and_reclose_checks_topology() -> None:
    p = MultiMachinePlant()
    with pytest.raises(SimulationError):
        p.reclose_line()
    p.open_line()
    with pytest.raises(SimulationError):
        p.apply_fault()
    assert np.max(np.abs(p.derivative(p.x))) > 1e-3  # the operating point moves


def test_external_vs_dict_and_sequence() -> None:
    a, b = MultiMachinePlant(), MultiMachinePlant()
    oa = a.step(DT, vs={"G2": 0.01})
    b.step(DT, vs=[0.0, 0.01, 0.0, 0.0, 0.0])
    assert oa["G2"].Vs == 0.01 and oa["G1"].Vs == 0.0
    np.testing.assert_array_equal(a.x, b.x)
    assert oa["G2"].Efd > a.equilibrium.units[1].Efd  # same sign as a V_ref increase
    with pytest.raises(ConfigError) as err:
        a.step(DT, vs={"G9": 0.01})
    assert err.value.field == "step.vs"
    with pytest.raises(ConfigError):
        a.step(DT, vs=[0.0, 0.0])
    with pytest.raises(ConfigError):
        a.step(DT, vs={"G1": float("nan")})
    with pytest.raises(ConfigError) as err:
        a.step_torque("G7", 0.1)
    assert err.value.field == "event.unit"


def test_fine_step_reference_for_the_fault_scenario() -> None:
    """Default 10 ms step against 1 ms: rotor angles within 5e-4 rad, Δω within 1e-5 pu."""
    def trajectory(h: float) -> np.ndarray:
        p = MultiMachinePlant(dataclasses.replace(PLANTS["cpss-g1-g3"], max_step=h))
        out = run(p, 3.0, {1.0: p.apply_fault, 1.05: p.open_line})
        return np.array([[o[u].delta - o["G1"].delta for u in p.names]
                         + [o[u].domega for u in p.names] for o in out])

    err = np.max(np.abs(trajectory(0.01) - trajectory(0.001)), axis=0)
    assert np.max(err[:5]) < 5e-4
    assert np.max(err[5:]) < 1e-5


def test_divergence_stops_with_a_named_state() -> None:
    p = MultiMachinePlant()
    x = p.x
    x[p.state_names.index("G4.v_c")] = math.inf
    p.set_state(x)
    with pytest.raises(SimulationError, match="diverged"):
        p.step(DT)


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"xdp": 0.2}, "machine.xd"),  # x'_d above x_d
        ({"xdpp": 0.05}, "machine.xdp"),  # x''_d above x'_d
        ({"Td0pp": 6.0}, "machine.Td0p"),
        ({"H": 0.0}, "machine.H"),
        ({"Tq0pp": -0.7}, "machine.Tq0pp"),
        ({"ra": -0.01}, "machine.ra"),
        ({"Kd": float("nan")}, "machine.Kd"),
        ({"c4_coupling": 1.0}, "machine.c4_coupling"),
    ],
)
def test_bad_machine_parameters_name_the_field(change: dict[str, float], field: str) -> None:
    with pytest.raises(ConfigError) as err:
        dataclasses.replace(THESIS_MACHINES["G1"], **change)
    assert err.value.field == field


def test_bad_plant_parameters_name_the_field() -> None:
    with pytest.raises(ConfigError) as err:
        MultiMachineParams(max_step=0.05)
    assert err.value.field == "plant.max_step"
    with pytest.raises(ConfigError) as err:
        MultiMachineParams(units=THESIS_MULTIMACHINE.units[:4])
    assert err.value.field == "plant.units"
    with pytest.raises(ConfigError) as err:
        THESIS_MULTIMACHINE.with_cpss(G6=CPSS_LARGE)
    assert err.value.field == "plant.units"
    with pytest.raises(ConfigError) as err:
        UnitParams(name="", machine=THESIS_MACHINES["G1"],
                   governor=THESIS_MULTIMACHINE.units[0].governor)
    assert err.value.field == "unit.name"


def test_operating_point_beyond_the_exciter_ceiling_names_the_field() -> None:
    sched = dataclasses.replace(THESIS_SCHEDULE, V=(1.075, 1.05, 1.5, 1.075, 1.025))
    with pytest.raises(ConfigError) as err:
        MultiMachinePlant(dataclasses.replace(THESIS_MULTIMACHINE, schedule=sched))
    assert err.value.field == "units.G3.exciter.VRMAX"


def test_machine_steady_state_reproduces_the_terminal_phasors() -> None:
    m = FifthOrderMachine([FifthOrderMachineParams(ra=0.003), THESIS_MACHINES["G3"]])
    V = np.array([1.05 * np.exp(0.2j), 0.98 * np.exp(-0.1j)])
    current = np.array([3.0 - 1.0j, 0.5 + 0.2j])
    ss = m.steady_state(V, current)
    alpha, beta = m.stator_coefficients()
    i = ss.i_d + 1j * ss.i_q
    v = ss.edpp + 1j * ss.eqpp + alpha * i + beta * np.conj(i)
    np.testing.assert_allclose(np.abs(v), np.abs(V), atol=1e-12)
    d = m.derivatives(np.zeros(2), ss.eqp, ss.eqpp, ss.edpp, ss.i_d, ss.i_q, ss.Efd, ss.Te, ss.Te)
    assert max(float(np.max(np.abs(k))) for k in d) < 1e-12
    # open circuit: T'_d0 de'_q/dt = E_FD − e'_q
    zero = np.zeros(2)
    d = m.derivatives(zero, zero, zero, zero, zero, zero, np.ones(2), zero, zero)
    np.testing.assert_allclose(d[2], 1.0 / m.Td0p)


def test_c4_coupling_option_keeps_the_equilibrium() -> None:
    """The optional ``+ a T''_d0 de'_q/dt`` term of eq. C.4 (default a = 0)."""
    units = tuple(dataclasses.replace(u, machine=dataclasses.replace(u.machine, c4_coupling=0.79))
                  for u in THESIS_MULTIMACHINE.units)
    p = MultiMachinePlant(dataclasses.replace(THESIS_MULTIMACHINE, units=units))
    np.testing.assert_allclose(p.x, MultiMachinePlant().x, atol=1e-12)
    m = p.machine
    zero, one = np.zeros(5), np.ones(5)
    d = m.derivatives(zero, zero, zero, zero, zero, zero, one, zero, zero)
    np.testing.assert_allclose(d[3], 0.79 * d[2])  # e''_q follows e'_q at once in part

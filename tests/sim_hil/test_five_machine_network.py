"""Five-machine network (Appendix C.5-C.6): load data, power flow, reductions and topologies."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest

from firmware_py.errors import ConfigError
from sim_hil.models.network.five_machine import (
    THESIS_LINES,
    THESIS_NETWORK,
    THESIS_SCHEDULE,
    FaultSpec,
    FiveMachineNetwork,
    FiveMachineNetworkParams,
    LineData,
    NetworkTopology,
    bus_admittance,
    fit_load_admittances,
    kron_reduce,
    solve_with_generator_voltages,
)

TOL_PQ = 0.01  # pu, the acceptance tolerance
Z_SOURCE = np.full(5, 0.001 + 0.03j)


def test_fit_gives_round_l2_l3_with_small_residuals() -> None:
    fit = fit_load_admittances()
    loads = dict(fit.loads)
    assert loads[6] == 7.5 - 5.0j
    assert loads[7] == pytest.approx(8.5 - 5.0j, abs=1e-3)
    assert loads[8] == pytest.approx(7.0 - 4.5j, abs=1e-3)
    assert "P3" not in fit.residuals  # G3's inconsistent P is left out
    assert max(abs(r) for r in fit.residuals.values()) < 0.005


@pytest.mark.parametrize("bus", [7, 8])
def test_l1_belongs_at_bus_6(bus: int) -> None:
    """With L1 anywhere else the same fit cannot reproduce the table (residual > 0.2 pu)."""
    fit = fit_load_admittances(known=((bus, 7.5 - 5.0j),))
    assert max(abs(r) for r in fit.residuals.values()) > 0.2


def test_network_solution_reproduces_the_table() -> None:
    sol = solve_with_generator_voltages(THESIS_NETWORK, THESIS_SCHEDULE.phasors)
    for k in (0, 1, 3, 4):  # G1, G2, G4, G5
        assert sol.S_gen[k].real == pytest.approx(THESIS_SCHEDULE.P[k], abs=TOL_PQ)
        assert sol.S_gen[k].imag == pytest.approx(THESIS_SCHEDULE.Q[k], abs=TOL_PQ)
    assert sol.S_gen[2].imag == pytest.approx(THESIS_SCHEDULE.Q[2], abs=TOL_PQ)
    # G3: the table's 1.8055 is a typo, the network gives about 0.81
    assert sol.S_gen[2].real == pytest.approx(0.8095, abs=1e-3)
    # power balance: generation = loads + series losses R|I|² of every line
    loads = sum(abs(sol.V[b - 1]) ** 2 * y.real for b, y in THESIS_NETWORK.loads)
    losses = sum(ln.R * abs((sol.V[ln.from_bus - 1] - sol.V[ln.to_bus - 1]) * ln.y_series) ** 2
                 for ln in THESIS_LINES)
    assert float(sol.S_gen.real.sum()) == pytest.approx(loads + losses, abs=1e-9)


def test_other_load_placements_do_not_reproduce_the_table() -> None:
    ys = [y for _, y in THESIS_NETWORK.loads]
    for perm in itertools.permutations((6, 7, 8)):
        params = dataclasses.replace(THESIS_NETWORK, loads=tuple(zip(perm, ys, strict=True)))
        sol = solve_with_generator_voltages(params, THESIS_SCHEDULE.phasors)
        err = max(max(abs(sol.S_gen[k].real - THESIS_SCHEDULE.P[k]),
                      abs(sol.S_gen[k].imag - THESIS_SCHEDULE.Q[k])) for k in (0, 1, 3, 4))
        assert (err < TOL_PQ) == (perm == (6, 7, 8))


def test_kron_reduction_matches_the_full_solution() -> None:
    Y = bus_admittance(THESIS_NETWORK)
    rng = np.random.default_rng(3)
    V_gen = np.asarray(1.0 + 0.1 * (rng.standard_normal(5) + 1j * rng.standard_normal(5)),
                       dtype=np.complex128)
    sol = solve_with_generator_voltages(THESIS_NETWORK, V_gen)
    np.testing.assert_allclose(kron_reduce(Y, 5) @ V_gen, sol.I_gen, atol=1e-12)
    np.testing.assert_allclose(Y @ sol.V, np.r_[sol.I_gen, np.zeros(3)], atol=1e-10)


def test_internal_admittance_gives_the_same_currents_behind_the_source() -> None:
    net = FiveMachineNetwork(THESIS_NETWORK, Z_SOURCE)
    V_gen = THESIS_SCHEDULE.phasors
    sol = net.power_flow(V_gen)
    E = V_gen + Z_SOURCE * sol.I_gen
    np.testing.assert_allclose(net.internal_admittance(NetworkTopology.NORMAL) @ E, sol.I_gen,
                               atol=1e-10)
    np.testing.assert_allclose(net.bus_voltages(E, NetworkTopology.NORMAL), sol.V, atol=1e-12)


def test_open_circuit_removes_one_3_6_branch() -> None:
    Y0 = bus_admittance(THESIS_NETWORK)
    Y1 = bus_admittance(THESIS_NETWORK, NetworkTopology.LINE_OPEN)
    ln = THESIS_LINES[THESIS_NETWORK.switched_line]
    diff = Y0 - Y1
    assert diff[2, 5] == pytest.approx(-ln.y_series)
    assert diff[2, 2] == pytest.approx(ln.y_series + 1j * ln.B_half)
    diff[[2, 2, 5, 5], [2, 5, 2, 5]] = 0.0
    assert np.max(np.abs(diff)) == 0.0


def test_bolted_fault_is_the_limit_of_a_small_fault_resistance() -> None:
    net = FiveMachineNetwork(THESIS_NETWORK, Z_SOURCE)
    bolted = net.internal_admittance(NetworkTopology.FAULTED, FaultSpec(0.5, 0.0))
    small = net.internal_admittance(NetworkTopology.FAULTED, FaultSpec(0.5, 1e-9))
    np.testing.assert_allclose(small, bolted, atol=1e-6)
    # a bolted mid-line fault grounds bus 3 and bus 6 through half the circuit each
    Yf = bus_admittance(THESIS_NETWORK, NetworkTopology.FAULTED)
    Yo = bus_admittance(THESIS_NETWORK, NetworkTopology.LINE_OPEN)
    ln = THESIS_LINES[THESIS_NETWORK.switched_line]
    assert (Yf - Yo)[2, 2] == pytest.approx(2.0 * ln.y_series + 0.5j * ln.B_half)
    assert (Yf - Yo)[2, 5] == 0.0


def test_a_very_high_fault_resistance_is_close_to_the_healthy_line() -> None:
    """Two π sections are not one π section: the charging moves partly to the fault node,
    so the match is to the size of that charging effect (|Y| ≈ 10, difference < 1e-3)."""
    net = FiveMachineNetwork(THESIS_NETWORK, Z_SOURCE)
    far = net.internal_admittance(NetworkTopology.FAULTED, FaultSpec(0.3, 1e9))
    np.testing.assert_allclose(far, net.internal_admittance(NetworkTopology.NORMAL), atol=1e-3)
    no_charging = tuple(dataclasses.replace(ln, B_half=0.0) for ln in THESIS_LINES)
    net0 = FiveMachineNetwork(dataclasses.replace(THESIS_NETWORK, lines=no_charging), Z_SOURCE)
    far0 = net0.internal_admittance(NetworkTopology.FAULTED, FaultSpec(0.3, 1e9))
    np.testing.assert_allclose(far0, net0.internal_admittance(NetworkTopology.NORMAL), atol=1e-7)


@pytest.mark.parametrize(
    ("make", "field"),
    [
        (lambda: LineData(3, 6, 0.01, -0.03, 0.03), "network.line.X"),
        (lambda: LineData(3, 6, -0.01, 0.03, 0.03), "network.line.R"),
        (lambda: LineData(3, 3, 0.01, 0.03, 0.03), "network.line.to_bus"),
        (lambda: LineData(3, 6, float("nan"), 0.03, 0.03), "network.line.R"),
        (lambda: FaultSpec(location=1.0), "fault.location"),
        (lambda: FaultSpec(resistance=-0.1), "fault.resistance"),
        (lambda: FiveMachineNetworkParams(switched_line=8), "network.switched_line"),
        (lambda: FiveMachineNetworkParams(loads=((9, 1.0 + 0j),)), "network.loads"),
        (lambda: dataclasses.replace(THESIS_SCHEDULE, V=(1.0, 1.0)), "schedule.P"),
        (lambda: dataclasses.replace(THESIS_SCHEDULE, V=(1.0, 1.0, 1.0, 1.0, 3.0)), "schedule.V"),
    ],
)
def test_bad_network_data_names_the_field(make: object, field: str) -> None:
    with pytest.raises(ConfigError) as err:
        make()  # type: ignore[operator]
    assert err.value.field == field

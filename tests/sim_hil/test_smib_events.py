"""SMIB events (torque step, V_ref step, fault and line opening) and divergence handling.

The plant's speed (≥ 50× real time) is a benchmark: benchmarks/plant_speed.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_py.errors import ConfigError, SimulationError
from sim_hil.models.network.two_line import LineTopology, TwoLineNetworkParams
from sim_hil.models.operating_point import THESIS_OPERATING_POINTS
from sim_hil.models.pss.pss1a import THESIS_PSS1A
from sim_hil.models.smib import SmibOutputs, SmibParams, SmibPlant

DT = 0.05  # the controller's sampling period


def run(plant: SmibPlant, t_end: float, events: dict[float, object] | None = None,
        vs: float = 0.0) -> list[SmibOutputs]:
    """Step at 20 Hz to ``t_end``, calling ``events[t]()`` at the sample instants given."""
    events = events or {}
    out = []
    for k in range(round(t_end / DT)):
        t = round(k * DT, 9)
        if t in events:
            events[t]()  # type: ignore[operator]
        out.append(plant.step(DT, vs))
    return out


def test_torque_step_settles_to_the_new_power() -> None:
    p = SmibPlant(SmibParams(), THESIS_OPERATING_POINTS["normal-load"])
    out = run(p, 15.0, {1.0: lambda: p.step_torque(0.05)})
    last = out[-1]
    assert last.Te == pytest.approx(p.Tm, abs=1e-5)  # governor torque back to 0 at ω = 0
    assert abs(last.domega) < 1e-7
    assert last.delta > p.equilibrium.delta
    peak = max(abs(o.domega) for o in out)
    assert 1e-4 < peak < 1e-2


def test_vref_step_raises_terminal_voltage() -> None:
    op = THESIS_OPERATING_POINTS["voltage-step"]
    p = SmibPlant(SmibParams(), op)
    out = run(p, 40.0, {1.0: lambda: p.step_vref(0.02)})
    # K_A = 190 through a 1 s / 10 s lag: the steady-state V_t rise is close to ΔV_ref
    assert 0.015 < out[-1].Vt - 1.05 < 0.02
    assert out[-1].Efd > p.equilibrium.Efd


def test_external_vs_enters_the_summing_junction() -> None:
    p = SmibPlant(SmibParams(), THESIS_OPERATING_POINTS["normal-load"])
    o = p.step(DT, vs=0.01)
    assert o.Vs == 0.01
    assert o.Efd > p.equilibrium.Efd  # same sign as a V_ref increase


def test_fault_then_opening_line_settles_on_one_line() -> None:
    p = SmibPlant(SmibParams(pss=THESIS_PSS1A), THESIS_OPERATING_POINTS["fault"])
    out = run(p, 12.0, {1.0: p.apply_fault, 1.05: p.open_line1})
    during = out[20]  # t = 1.05 s, end of the fault
    assert during.Vt < 0.6
    assert p.topology == LineTopology.LINE1_OPEN
    assert max(o.delta for o in out) > p.equilibrium.delta + 0.05
    last = out[-1]
    assert abs(last.domega) < 1e-5
    assert last.Vt == pytest.approx(1.0, abs=0.01)  # AVR holds V_t
    assert last.delta > p.equilibrium.delta  # weaker network, larger angle


def test_opening_line_conserves_machine_line2_loop_flux() -> None:
    p = SmibPlant(SmibParams(), THESIS_OPERATING_POINTS["fault"])
    p.apply_fault()
    p.step(DT)
    x = p.x
    m = p.machine
    x2 = p.params.network.x_line

    def loop_flux(x: np.ndarray, i1: tuple[float, float]) -> np.ndarray:
        i_d, i_q, *_ = m.currents(*(float(v) for v in x[2:7]))
        return np.array([x[2] - x2 * (i_d - i1[0]), x[3] - x2 * (i_q - i1[1])])

    before = loop_flux(x, (float(x[7]), float(x[8])))
    p.open_line1()
    after = loop_flux(p.x, (0.0, 0.0))
    np.testing.assert_allclose(after, before, atol=1e-12)
    np.testing.assert_array_equal(p.x[7:11], 0.0)
    np.testing.assert_array_equal(p.x[4:7], x[4:7])  # rotor fluxes unchanged


def test_reclosing_returns_to_the_initial_equilibrium() -> None:
    p = SmibPlant(SmibParams(), THESIS_OPERATING_POINTS["fault"])
    run(p, 20.0, {1.0: p.apply_fault, 1.05: p.open_line1, 6.0: p.reclose_line1})
    assert p.topology == LineTopology.NORMAL
    np.testing.assert_allclose(p.x, p.equilibrium.x, atol=1e-5)


def test_event_order_is_enforced() -> None:
    p = SmibPlant(SmibParams(), THESIS_OPERATING_POINTS["fault"])
    with pytest.raises(SimulationError):
        p.reclose_line1()
    p.open_line1()
    with pytest.raises(SimulationError):
        p.apply_fault()


def test_divergence_names_time_and_state() -> None:
    p = SmibPlant(SmibParams(), THESIS_OPERATING_POINTS["normal-load"])
    p.step(DT)
    x = p.x
    x[p.state_names.index("lam_f")] = math.nan
    p.set_state(x)
    with pytest.raises(SimulationError, match=r"t = 0\.05\d* s: state \w+ = nan"):
        p.step(DT)


def test_unstable_step_is_rejected() -> None:
    with pytest.raises(ConfigError) as err:
        SmibParams(max_step=0.01)
    assert err.value.field == "plant.max_step"
    # a high r/x network makes the circulating-current mode too fast for 2.5 ms
    with pytest.raises(ConfigError) as err:
        SmibPlant(SmibParams(network=TwoLineNetworkParams(r_line=0.5, x_line=0.06)),
                  THESIS_OPERATING_POINTS["normal-load"])
    assert err.value.field == "plant.max_step"


def test_fault_trajectory_matches_a_fine_step_reference() -> None:
    """Default 2.5 ms step against 0.25 ms: rotor angle within 5e-4 rad, Δω within 1e-5 pu."""
    def trajectory(h: float) -> np.ndarray:
        p = SmibPlant(SmibParams(max_step=h, pss=THESIS_PSS1A), THESIS_OPERATING_POINTS["fault"])
        out = run(p, 4.0, {1.0: p.apply_fault, 1.05: p.open_line1})
        return np.array([[o.delta, o.domega] for o in out])

    coarse, fine = trajectory(0.0025), trajectory(0.00025)
    err = np.max(np.abs(coarse - fine), axis=0)
    assert err[0] < 5e-4
    assert err[1] < 1e-5

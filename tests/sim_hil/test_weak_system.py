"""Weak-system cases: the single machine's configurable tie and governor, five-machine load
scaling and N-1 (issue 9, Build 1)."""

from __future__ import annotations

import numpy as np
import pytest

from firmware_py.errors import ConfigError
from sim_hil.hil.plant_adapter import SmibAdapter, multimachine_plant, operating_point
from sim_hil.models.governor.thesis_governor import THESIS_GOVERNOR
from sim_hil.models.multimachine import MultiMachinePlant
from sim_hil.models.multimachine_cases import case1_generation, five_machine_params
from sim_hil.models.multimachine_params import THESIS_MULTIMACHINE
from sim_hil.models.network.five_machine import THESIS_NETWORK as MM_NETWORK
from sim_hil.models.network.five_machine import line_name, without_line
from sim_hil.models.network.two_line import THESIS_NETWORK
from sim_hil.models.smib import CONSTANT_TORQUE
from sim_hil.scenarios import NAMED, scenario_from_mapping
from sim_hil.studies.modes import modes_report
from sim_hil.studies.runner_mm import reference_modes

BASE = {
    "name": "t",
    "system": "smib",
    "duration_s": 2.0,
    "events": [],
}


def smib(op: dict[str, object]) -> SmibAdapter:
    return SmibAdapter(operating_point(scenario_from_mapping({**BASE, "operating_point": op})))


def test_default_operating_point_is_the_thesis_plant() -> None:
    plant = smib({"P": 0.97, "pf": 0.97}).plant
    assert plant.params.network == THESIS_NETWORK
    assert plant.params.governor == THESIS_GOVERNOR


@pytest.mark.parametrize(
    "tie",
    [{"x_E": 0.06, "r_E": 0.05, "tie": "per_circuit"}, {"x_E": 0.03, "r_E": 0.025, "tie": "total"}],
)
def test_thesis_data_either_way_is_the_same_plant(tie: dict[str, object]) -> None:
    """B.5's r = 0.05, x = 0.06 per circuit is 0.025 + j0.03 with both in parallel."""
    plant = smib({"P": 0.97, "pf": 0.97, **tie}).plant
    ref = smib({"P": 0.97, "pf": 0.97}).plant
    assert plant.params.network == THESIS_NETWORK
    np.testing.assert_array_equal(plant.x, ref.x)


def test_per_circuit_and_total_differ_by_two() -> None:
    a = smib({"P": 0.8, "pf": 0.95, "x_E": 0.6, "r_E": 0.05, "tie": "per_circuit"}).plant
    b = smib({"P": 0.8, "pf": 0.95, "x_E": 0.3, "r_E": 0.025, "tie": "total"}).plant
    assert a.params.network == b.params.network
    assert a.params.network.z_equivalent == pytest.approx(complex(0.025, 0.3), abs=1e-15)


def test_governor_false_holds_the_mechanical_torque() -> None:
    plant = smib({"P": 0.8, "pf": 0.95, "governor": False}).plant
    assert plant.params.governor == CONSTANT_TORQUE
    plant.step_torque(0.05)
    out = [plant.step(0.05) for _ in range(20)]
    assert plant.x[plant.state_names.index("x_g")] == 0.0
    assert max(abs(o.domega) for o in out) > 0.0


@pytest.mark.parametrize(
    ("name", "zeta_none", "zeta_cpss"),
    [
        # linearised at the initial operating point (pss study modes); tolerance 0.002
        ("smib-weak-tie", -0.019, 0.074),
        ("smib-weak-light", 0.064, 0.121),
        ("smib-weak-fault", 0.075, 0.141),
    ],
)
def test_weak_cases_open_loop_modes(name: str, zeta_none: float, zeta_cpss: float) -> None:
    sc = NAMED[name]
    (none,) = modes_report(sc, "none")["modes"]
    (cpss,) = modes_report(sc, "cpss")["modes"]
    assert none["damping_ratio"] == pytest.approx(zeta_none, abs=0.002)
    assert cpss["damping_ratio"] == pytest.approx(zeta_cpss, abs=0.002)
    assert 0.9 < none["freq_hz"] < 1.2


def test_weak_tie_heavy_load_is_lightly_or_negatively_damped() -> None:
    """Issue 9's acceptance for smib-weak-tie: open-loop local mode ζ < 0.02."""
    (mode,) = modes_report(NAMED["smib-weak-tie"], "none")["modes"]
    assert mode["damping_ratio"] < 0.02


def test_post_fault_weak_tie_is_about_undamped() -> None:
    """smib-weak-fault leaves one circuit (0.05 + j0.8 pu) after the fault: at the same
    loading that tie's local mode is about undamped (the run's fitted ζ is 0.001)."""
    plant = SmibAdapter(operating_point(NAMED["smib-weak-fault"])).plant
    assert plant.params.network.x_line == pytest.approx(0.8)
    op = {"P": 0.7, "pf": 0.95, "x_E": 0.8, "r_E": 0.05, "tie": "total", "governor": False}
    (mode,) = modes_report(scenario_from_mapping({**BASE, "operating_point": op}), "none")["modes"]
    assert mode["damping_ratio"] < 0.02


def test_load_scaling_schedules_generation_and_solves() -> None:
    for s in (0.8, 1.2):
        plant = MultiMachinePlant(five_machine_params(s))
        P = [u.P for u in plant.equilibrium.units]
        # G2..G5 are PV buses at s times their case-1 power (Newton to 1e-10 pu)
        np.testing.assert_allclose(P[1:], [s * p for p in case1_generation()[1:]], atol=1e-9)
        assert P[0] == pytest.approx(s * case1_generation()[0], rel=0.1)  # the slack
        V = [u.V for u in plant.equilibrium.units]
        np.testing.assert_allclose(V, THESIS_MULTIMACHINE.schedule.V, atol=1e-12)


def test_case1_is_unchanged() -> None:
    assert five_machine_params(1.0, None) is THESIS_MULTIMACHINE
    sc = NAMED["mm-g3-step"]
    plant = multimachine_plant(sc, "none")
    assert plant.params == THESIS_MULTIMACHINE


def test_one_circuit_out_and_islanding_refused() -> None:
    net = without_line(MM_NETWORK, "3-6")
    assert len(net.lines) == len(MM_NETWORK.lines) - 1
    assert line_name(net.lines[net.switched_line]) == "3-6"
    for radial in ("6-7", "1-7", "2-6"):
        with pytest.raises(ConfigError, match="islands"):
            without_line(MM_NETWORK, radial)
    plant = MultiMachinePlant(five_machine_params(1.0, "3-6"))
    np.testing.assert_allclose(
        [u.P for u in plant.equilibrium.units][1:], case1_generation()[1:], atol=1e-9
    )


def test_scaled_case_modes_are_its_own() -> None:
    """The modal fits of a scaled case are named after that case's linearised modes."""
    base = {m.ref.name for m in reference_modes(NAMED["mm-g3-step"])}
    heavy = {m.ref.name for m in reference_modes(NAMED["mm-g3-step-heavy"])}
    assert base != heavy
    rep = modes_report(NAMED["mm-g3-step-n1"], "none")
    assert rep["operating_point"]["case"] == {"load_scale": 1.0, "line_out": "3-6"}
    assert len(rep["modes"]) == 4


def test_an_open_loop_unstable_plant_can_be_built() -> None:
    """The RK4 step check skips growing eigenvalues: before, smib-weak-tie (ζ < 0) was
    refused as 'RK4 ... unstable in topology NORMAL (amplification 1.000 > 1)'."""
    plant = SmibAdapter(operating_point(NAMED["smib-weak-tie"])).plant
    lam = np.linalg.eigvals(plant.linearise()[0])
    assert np.any((lam.real > 0.0) & (np.abs(lam.imag) > 1.0))  # the growing local mode

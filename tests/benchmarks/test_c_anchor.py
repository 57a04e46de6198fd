"""The C anchors of ``benchmarks/plant_speed.py`` (issue 13) compute what the Python plants
compute: ``benchmarks/anchors/smib_rk4.c`` against :class:`~sim_hil.models.smib.SmibPlant`
and ``benchmarks/anchors/multimachine_rk4.c`` against
:class:`~sim_hil.models.multimachine.MultiMachinePlant`.

The benchmark's ratio Python / C means something only if a C port does the same work, so
each port is checked here on the benchmark's own workload (and the single machine also on
the branches that workload does not reach). Tolerance: 1e-9 of each state's largest
magnitude over the run (for the right-hand side: 1e-9 relative, 1e-9 of the largest
derivative absolute). Achieved (gcc 12, x86-64, glibc, NumPy with OpenBLAS):

- single machine: bit-identical, every state at every 50 ms sample, in every test here (the
  port follows the Python arithmetic term by term, built without FMA contraction);
- five machines: not bit-identical (the port was written from the NumPy plant and keeps its
  order of the complex products; the plant's ``mm_rhs`` writes them out in its own order),
  8.6e-14 of the state's range at worst over the 15 s fault workload (1.1e-13 against the
  NumPy/LAPACK plant before it), 5e-14 relative on the right-hand side.

Each comparison sees a 1e-7 pu error in one torque reference (the ``sees_a_wrong`` tests).
"""

from __future__ import annotations

import ctypes
import importlib.util
import sys
from dataclasses import replace
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from sim_hil.blocks import FloatArray
from sim_hil.models.exciter.st1a import THESIS_ST1A
from sim_hil.models.multimachine import (
    CPSS_LARGE,
    CPSS_SMALL,
    THESIS_MULTIMACHINE,
    MultiMachinePlant,
)
from sim_hil.models.operating_point import THESIS_OPERATING_POINTS
from sim_hil.models.pss.pss1a import THESIS_PSS1A
from sim_hil.models.smib import PssInput, SmibParams, SmibPlant

ROOT = Path(__file__).resolve().parents[2]
DT = 0.05
RTOL = 1e-9
ST1A_OTHER_BRANCHES = replace(
    THESIS_ST1A, KA=50.0, TA=0.02, KF=0.05, TF=1.0, TC1=0.05, TB1=0.1, KLR=1.0, ILR=1.0
)
"""ST1A with the regulator lag, rate feedback, second lead-lag and field-current limiter."""


def _load_driver() -> ModuleType:
    path = ROOT / "benchmarks" / "anchors" / "c_anchor.py"
    spec = importlib.util.spec_from_file_location("c_anchor", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("c_anchor", module)
    spec.loader.exec_module(module)
    return module


c_anchor = _load_driver()

pytestmark = pytest.mark.skipif(
    c_anchor.compiler() is None, reason="no C compiler (cc or $CC): the C anchor cannot be built"
)


@pytest.fixture(scope="module")
def lib(tmp_path_factory: pytest.TempPathFactory) -> ctypes.CDLL:
    built: ctypes.CDLL = c_anchor.build("smib_rk4", tmp_path_factory.mktemp("c_anchor"))
    return built


@pytest.fixture(scope="module")
def mm_lib(tmp_path_factory: pytest.TempPathFactory) -> ctypes.CDLL:
    built: ctypes.CDLL = c_anchor.build("multimachine_rk4", tmp_path_factory.mktemp("c_anchor"))
    return built


def _worst(c: list[FloatArray], py: list[FloatArray]) -> float:
    """Largest ``|x_C − x_Py|`` over the samples, per state scaled by its largest |x_Py|."""
    a, b = np.array(c), np.array(py)
    scale = np.maximum(np.max(np.abs(b), axis=0), 1e-300)
    return float(np.max(np.abs(a - b) / scale))


def _torque_step_run(lib: ctypes.CDLL, seconds: float, perturb_tm: float = 0.0) -> float:
    """The ``smib()`` workload of plant_speed.py for ``seconds`` s, in Python and in C."""
    plant = SmibPlant(SmibParams(pss=THESIS_PSS1A), THESIS_OPERATING_POINTS["normal-load"])
    anchor = c_anchor.SmibAnchor(lib, plant)
    events = {1.0: 0.05, 6.0: -0.05}
    xc, xp = [], []
    for k in range(round(seconds / DT)):
        t = round(k * DT, 9)
        if t in events:
            plant.step_torque(events[t])
        plant.step(DT, 0.0)
        par = anchor.parameters()
        par[anchor.names.index("Tm")] += perturb_tm
        n, h = c_anchor.substeps(DT, plant.params.max_step)
        anchor.run(n, h, par)
        xc.append(anchor.x.copy())
        xp.append(plant.x)
    return _worst(xc, xp)


def test_the_benchmark_workload_agrees_with_the_python_plant(lib: ctypes.CDLL) -> None:
    """Thesis PSS1A (speed input), normal load, +0.05 pu torque at 1 s and back at 6 s, 12 s:
    the 23 states agree at every 50 ms sample (bit-identical here)."""
    assert _torque_step_run(lib, 12.0) <= RTOL


def test_the_comparison_sees_a_wrong_parameter(lib: ctypes.CDLL) -> None:
    """The check above is not blind: T_m wrong by 1e-7 pu in the C port (10⁻⁷ of its value)
    moves the states by far more than the tolerance within 2 s."""
    assert _torque_step_run(lib, 2.0, perturb_tm=1e-7) > 100 * RTOL


def test_fault_open_line_and_exciter_ceiling_agree(lib: ctypes.CDLL) -> None:
    """The fault case (thesis "fault" point): bolted fault on line 1 at 1 s (FAULTED network),
    line 1 opened at 1.05 s (LINE1_OPEN; the flux jump applied to the C state by the Python
    network model), 3 s; the E_FD ceiling binds during the fault (about 80 evaluations)."""
    plant = SmibPlant(SmibParams(pss=THESIS_PSS1A), THESIS_OPERATING_POINTS["fault"])
    anchor = c_anchor.SmibAnchor(lib, plant)
    xc, xp = [], []
    for k in range(round(3.0 / DT)):
        t = round(k * DT, 9)
        if t == 1.0:
            plant.apply_fault()
        if t == 1.05:
            x = anchor.x
            dld, dlq = plant.network.open_line1_flux_jump(
                x[7], x[8], plant.machine.xd_pp, plant.machine.xq_pp
            )
            x[2] += dld
            x[3] += dlq
            x[7:11] = 0.0
            plant.open_line1()
        plant.step(DT, 0.0)
        anchor.step(DT, 0.0)
        xc.append(anchor.x.copy())
        xp.append(plant.x)
    assert _worst(xc, xp) <= RTOL


@pytest.mark.parametrize(
    "params",
    [
        pytest.param(SmibParams(), id="no-cpss"),
        pytest.param(SmibParams(pss=THESIS_PSS1A, pss_input=PssInput.POWER), id="cpss-power"),
        pytest.param(SmibParams(pss=replace(THESIS_PSS1A, T6=0.0)), id="cpss-no-transducer"),
        pytest.param(SmibParams(pss=replace(THESIS_PSS1A, A1=0.02, A2=0.0)), id="cpss-a1"),
        pytest.param(SmibParams(pss=replace(THESIS_PSS1A, A1=0.02, A2=1e-4)), id="cpss-a2"),
        pytest.param(SmibParams(exciter=ST1A_OTHER_BRANCHES), id="st1a-ta-kf-klr-tb1"),
    ],
)
def test_branches_the_thesis_data_does_not_reach(lib: ctypes.CDLL, params: SmibParams) -> None:
    """Right-hand side at states off the equilibrium (±2 % and ±0.1 on each state, with a
    supplementary signal), for data that take the other branches of ST1A and PSS1A."""
    plant = SmibPlant(params, THESIS_OPERATING_POINTS["normal-load"])
    anchor = c_anchor.SmibAnchor(lib, plant)
    rng = np.random.default_rng(13)
    x0 = plant.x
    for _ in range(20):
        x = x0 * (1.0 + 0.02 * rng.standard_normal(x0.size)) + 0.1 * rng.standard_normal(x0.size)
        vs = float(rng.uniform(-0.1, 0.1))
        py = plant.derivative(x, vs=vs)
        c = anchor.derivative(x, vs=vs)
        np.testing.assert_allclose(c, py, rtol=RTOL, atol=RTOL * float(np.max(np.abs(py))))


def _five_machine_run(mm_lib: ctypes.CDLL, seconds: float, perturb_tm: float = 0.0) -> float:
    """The ``five_machine()`` workload of plant_speed.py for ``seconds`` s, Python and C."""
    plant = MultiMachinePlant(
        THESIS_MULTIMACHINE.with_cpss(G1=CPSS_LARGE, G2=CPSS_LARGE, G3=CPSS_SMALL)
    )
    anchor = c_anchor.MultiMachineAnchor(lib=mm_lib, plant=plant)
    events = {1.0: plant.apply_fault, 1.05: plant.open_line, 11.0: plant.reclose_line}
    # [n, n_states, Re Y, Im Y, unit blocks]: G3's T_m
    tm_g3 = 2 + 2 * plant.n**2 + 2 * len(anchor.unit_names) + anchor.unit_names.index("Tm")
    xc, xp = [], []
    for k in range(round(seconds / DT)):
        t = round(k * DT, 9)
        if t in events:
            events[t]()
        plant.step(DT)
        par = anchor.parameters()
        par[tm_g3] += perturb_tm
        n, h = c_anchor.substeps(DT, plant.params.max_step)
        anchor.run(n, h, par)
        xc.append(anchor.x.copy())
        xp.append(plant.x)
    return _worst(xc, xp)


def test_the_five_machine_workload_agrees_with_the_python_plant(mm_lib: ctypes.CDLL) -> None:
    """CPSS on G1-G3 (ΔP_e input), fault on the 3-6 circuit at 1 s, circuit opened at 1.05 s
    and reclosed at 11 s, 15 s: the 73 states agree at every 50 ms sample (~1e-13 here)."""
    assert _five_machine_run(mm_lib, 15.0) <= RTOL


def test_the_five_machine_comparison_sees_a_wrong_parameter(mm_lib: ctypes.CDLL) -> None:
    """G3's T_m wrong by 1e-7 pu in the C port moves the states beyond the tolerance in 2 s."""
    assert _five_machine_run(mm_lib, 2.0, perturb_tm=1e-7) > 100 * RTOL

"""The compiled five-machine plant (sim_hil.jit) against the interpreted one, and the
real-arithmetic network solution of ``mm_rhs`` against the complex NumPy/LAPACK one it
replaced.

Tolerances:
- compiled against interpreted: states and outputs equal to 1e-12 of each quantity's
  largest magnitude over the run; measured bit-identical (0.0) in every case, 2026-12-17
  (the same functions, IEEE double arithmetic without fast-math, the same libm);
- the network currents against ``np.linalg.solve`` of the complex formulation: 1e-12 of
  the largest current (measured ≤ 3e-15); the LU here and LAPACK's round in another order;
- a 15 s fault run against the code before this change (numpy): measured 5.4e-14 rad on the
  largest state difference (rotor angles of about 1 rad); pinned here by the C anchor test
  (tests/benchmarks), an independent port.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from firmware_py.errors import ConfigError, SimulationError
from sim_hil import jit
from sim_hil.models.multimachine import (
    CPSS_LARGE,
    CPSS_SMALL,
    THESIS_MULTIMACHINE,
    MultiMachineParams,
    MultiMachinePlant,
    lu_solve,
    mm_rk4,
)
from sim_hil.models.pss.pss1a import PSS1AParams
from sim_hil.models.pss.pss2b import PSS2BParams, for_machine
from sim_hil.models.smib import PssInput

needs_numba = pytest.mark.skipif(not jit.available(), reason=f"no compiled plant: {jit.why_not()}")
REL = 1e-12


def _fault(p: MultiMachinePlant, t: float) -> None:
    if t == 1.0:
        p.apply_fault()
    elif t == 1.1:
        p.open_line()
    elif t == 6.0:
        p.reclose_line()
    elif t == 7.0:
        p.step_torque("G3", -0.1)
        p.step_vref("G1", 0.01)


def _mixed() -> MultiMachineParams:
    """Speed input and T6 on G3, the C.4 coupling on every machine, no CPSS on G4/G5."""
    base = THESIS_MULTIMACHINE.with_cpss(
        G1=CPSS_LARGE, G2=CPSS_LARGE, G3=dataclasses.replace(CPSS_SMALL, T6=0.02)
    )
    units = tuple(
        dataclasses.replace(
            u,
            machine=dataclasses.replace(u.machine, c4_coupling=0.5),
            pss_input=PssInput.SPEED if u.name == "G3" else u.pss_input,
            pss=dataclasses.replace(u.pss, KS=-abs(u.pss.KS) * 0.02)
            if u.name == "G3" and u.pss is not None
            else u.pss,
        )
        for u in base.units
    )
    return dataclasses.replace(base, units=units)


CASES: dict[str, tuple[Callable[[], MultiMachineParams], Callable[..., None]]] = {
    "CPSS on G1-G3 (power), fault, line open, reclosed, steps": (
        lambda: THESIS_MULTIMACHINE.with_cpss(G1=CPSS_LARGE, G2=CPSS_LARGE, G3=CPSS_SMALL),
        _fault,
    ),
    "no CPSS, fault and steps": (lambda: THESIS_MULTIMACHINE, _fault),
    "speed input with T6, C.4 coupling": (_mixed, _fault),
    "PSS2B on G3 and G5 beside a PSS1A on G1, fault and steps": (
        lambda: THESIS_MULTIMACHINE.with_cpss(
            G1=CPSS_LARGE,
            G3=for_machine(PSS2BParams(KS1=5.0, T1=0.2, T2=0.04, T10=0.1, T11=0.05), 2.0),
            G5=for_machine(PSS2BParams(KS1=2.0, M=4, T8=0.4, T6=0.02, TW4=5.0), 4.0),
        ),
        _fault,
    ),
}


def _trace(params: MultiMachineParams, events: Callable[..., None], compiled: bool) -> np.ndarray:
    p = MultiMachinePlant(params, compiled=compiled)
    assert p.compiled is compiled
    rows = []
    for k in range(200):  # 10 s at 20 Hz, external signals that keep the exciters moving
        events(p, round(k * 0.05, 9))
        vs = [0.01 * np.sin(0.3 * k + j) for j in range(p.n)]
        o = p.step(0.05, vs)
        sig = [v for m in o.machines.values() for v in dataclasses.astuple(m)]
        rows.append([*p.x, *sig, o.t])
    return np.array(rows)


@needs_numba
@pytest.mark.parametrize("name", list(CASES))
def test_compiled_states_equal_the_interpreted(name: str) -> None:
    params, events = CASES[name]
    a = _trace(params(), events, compiled=False)
    b = _trace(params(), events, compiled=True)
    scale = np.maximum(np.max(np.abs(a), axis=0), 1e-300)
    assert np.all(np.abs(a - b) <= REL * scale), float(np.max(np.abs(a - b) / scale))


def _numpy_currents(p: MultiMachinePlant, x: np.ndarray) -> np.ndarray:
    """The network solution as the plant computed it before mm_rhs: complex NumPy, LAPACK."""
    n = p.n
    c = np.exp(1j * x[:n])
    Yr = p._Y * np.outer(c.conj(), c)
    e = x[4 * n : 5 * n] + 1j * x[3 * n : 4 * n]
    rhs = Yr @ e
    G = Yr * p.beta
    M = np.block([[-G.real, -G.imag], [-G.imag, G.real]]) + np.eye(2 * n)
    sol = np.linalg.solve(M, np.concatenate([rhs.real, rhs.imag]))
    return sol[:n] + 1j * sol[n:]


@pytest.mark.parametrize("compiled", [False, True])
@pytest.mark.parametrize("event", ["none", "apply_fault", "open_line"])
def test_network_currents_equal_the_complex_lapack_solution(compiled: bool, event: str) -> None:
    if compiled and not jit.available():
        pytest.skip(jit.why_not())
    p = MultiMachinePlant(THESIS_MULTIMACHINE.with_cpss(G1=CPSS_LARGE), compiled=compiled)
    if event != "none":
        getattr(p, event)()
    rng = np.random.default_rng(7)
    n = p.n
    for _ in range(20):
        x = p.x
        x[:n] += rng.uniform(-0.6, 0.6, n)  # rotor angles well away from the equilibrium
        x[2 * n : 5 * n] *= rng.uniform(0.8, 1.2, 3 * n)
        p.derivative(x)
        want = _numpy_currents(p, x)
        got = p._stator_currents()
        assert np.max(np.abs(got - want)) <= REL * np.max(np.abs(want)), (got, want)


def test_lu_solve_matches_numpy_and_reports_a_singular_matrix() -> None:
    rng = np.random.default_rng(3)
    for m in (1, 2, 5, 10):
        A = rng.normal(size=(m, m))
        b = rng.normal(size=m)
        Al, bl = A.tolist(), b.tolist()
        assert lu_solve(Al, bl, m)
        np.testing.assert_allclose(bl, np.linalg.solve(A, b), rtol=1e-10, atol=1e-12)
    # a zero pivot column: no finite answer, and no division by zero
    singular = [[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 0.0]]
    assert not lu_solve([row[:] for row in singular], [1.0, 2.0, 3.0], 3)
    # row swaps (partial pivoting): a zero leading entry is not a singular matrix
    b2 = [1.0, 2.0]
    assert lu_solve([[0.0, 1.0], [1.0, 0.0]], b2, 2) and b2 == [2.0, 1.0]


@pytest.mark.parametrize("compiled", [False, True])
def test_divergence_names_the_state_on_both_paths(compiled: bool) -> None:
    if compiled and not jit.available():
        pytest.skip(jit.why_not())
    p = MultiMachinePlant(compiled=compiled)
    x = p.x
    x[p.state_names.index("G3.omega")] = 1e305  # its products overflow within a step
    p.set_state(x)
    with pytest.raises(SimulationError, match="diverged"):
        p.step(0.05)
    x[0] = np.inf  # derivative() of a state that is not finite: the same error on both paths
    with pytest.raises(SimulationError, match=r"not finite.*G1\.delta"):
        p.derivative(x)


def test_a_singular_network_matrix_is_a_simulation_error(monkeypatch: pytest.MonkeyPatch) -> None:
    """mm_rk4 reports a zero pivot (lu_solve's False, tested above) and step() raises naming
    the time instead of returning NaN states. Interpreted, where lu_solve can be replaced;
    the compiled kernel is the same source."""
    import sim_hil.models.multimachine as mm

    p = MultiMachinePlant(compiled=False)
    p.step(0.05)
    monkeypatch.setattr(mm, "lu_solve", lambda A, b, n: False)
    with pytest.raises(SimulationError, match=r"singular near t = 0\.0500"):
        p.step(0.05)
    with pytest.raises(SimulationError, match="singular"):
        p.derivative(p.x)


def test_the_cache_key_covers_every_model_file() -> None:
    names = {Path(f).relative_to(Path(__file__).parents[2]).as_posix() for f in jit.sources(mm_rk4)}
    for f in (
        "sim_hil/blocks.py",
        "sim_hil/models/multimachine.py",
        "sim_hil/models/exciter/st1a.py",
        "sim_hil/models/governor/thesis_governor.py",
        "sim_hil/models/machine/fifth_order.py",
        "sim_hil/models/pss/pss1a.py",
    ):
        assert f in names, (f, sorted(names))


def test_records_are_the_dataclass_fields() -> None:
    table = jit.records([CPSS_LARGE, dataclasses.replace(CPSS_LARGE, KS=2.5)])
    assert table.dtype.names == tuple(f.name for f in dataclasses.fields(PSS1AParams))
    assert table[0]["T1"] == CPSS_LARGE.T1 and table[1]["KS"] == 2.5
    with pytest.raises(TypeError):
        jit.records([CPSS_LARGE, THESIS_MULTIMACHINE])
    with pytest.raises(ValueError):
        jit.records([])


def test_a_kernel_that_fails_to_build_falls_back_or_raises(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    def broken(*_: object) -> int:
        raise RuntimeError("LLVM said no")

    monkeypatch.setattr(jit, "njit", lambda fn: broken)
    with caplog.at_level("WARNING", logger="sim_hil.models.multimachine"):
        p = MultiMachinePlant()
    assert not p.compiled
    assert "LLVM said no" in caplog.text
    assert p.step(0.05).t == pytest.approx(0.05)
    with pytest.raises(ConfigError, match=r"plant\.compiled.*LLVM said no"):
        MultiMachinePlant(compiled=True)

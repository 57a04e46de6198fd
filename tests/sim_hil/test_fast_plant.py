"""The compiled single-machine plant (sim_hil.jit) against the interpreted one.

Tolerance: states and outputs equal to 1e-12 of each quantity's largest magnitude over the
run; measured bit-identical (0.0) in every case here (numba compiles the same functions
with IEEE double arithmetic, no fast-math, and the same libm), 2026-12-17.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from firmware_py.errors import ConfigError, SimulationError
from sim_hil import jit
from sim_hil.models.operating_point import THESIS_OPERATING_POINTS
from sim_hil.models.pss.pss1a import THESIS_PSS1A, PSS1AParams
from sim_hil.models.pss.pss2b import PSS2BParams
from sim_hil.models.smib import CONSTANT_TORQUE, PssInput, SmibParams, SmibPlant, smib_rk4

needs_numba = pytest.mark.skipif(not jit.available(), reason=f"no compiled plant: {jit.why_not()}")
REL = 1e-12


def _torque(p: SmibPlant, t: float) -> None:
    if t == 1.0:
        p.step_torque(0.05)
    elif t == 6.0:
        p.step_torque(-0.05)
        p.step_vref(0.02)


def _fault(p: SmibPlant, t: float) -> None:
    if t == 1.0:
        p.apply_fault()
    elif t == 1.05:
        p.open_line1()
    elif t == 8.0:
        p.reclose_line1()


CASES: dict[str, tuple[SmibParams, str, Callable[[SmibPlant, float], None]]] = {
    "PSS1A on speed, torque and V_ref steps": (
        SmibParams(pss=THESIS_PSS1A),
        "normal-load",
        _torque,
    ),
    "no PSS, fault, line open and reclosed": (SmibParams(), "fault", _fault),
    "PSS2B (both branches, ramp filter, T10/T11), torque and V_ref steps": (
        SmibParams(pss=PSS2BParams(KS1=8.0, T10=0.1, T11=0.05, T6=0.02, TW4=4.0)),
        "normal-load",
        _torque,
    ),
    "PSS2B without the ramp filter, fault": (SmibParams(pss=PSS2BParams(M=0)), "fault", _fault),
    "PSS1A on power with T6, fault": (
        SmibParams(pss=PSS1AParams(T6=0.02), pss_input=PssInput.POWER),
        "fault",
        _fault,
    ),
    "no governor torque, torque steps": (
        SmibParams(governor=CONSTANT_TORQUE),
        "normal-load",
        _torque,
    ),
}


def _trace(
    params: SmibParams, op: str, events: Callable[[SmibPlant, float], None], compiled: bool
) -> np.ndarray:
    point = THESIS_OPERATING_POINTS[op]
    p = SmibPlant(params, point, compiled=compiled)
    assert p.compiled is compiled
    rows = []
    for k in range(240):  # 12 s at 20 Hz, an external Vs that keeps the exciter moving
        events(p, round(k * 0.05, 9))
        o = p.step(0.05, 0.01 * np.sin(0.3 * k))
        rows.append([*p.x, o.Pe, o.Qe, o.Te, o.Vt, o.Efd, o.Ifd, o.Vs, o.domega, o.delta, o.t])
    return np.array(rows)


@needs_numba
@pytest.mark.parametrize("name", list(CASES))
def test_compiled_states_equal_the_interpreted(name: str) -> None:
    params, op, events = CASES[name]
    a = _trace(params, op, events, compiled=False)
    b = _trace(params, op, events, compiled=True)
    scale = np.maximum(np.max(np.abs(a), axis=0), 1e-300)
    assert np.all(np.abs(a - b) <= REL * scale), float(np.max(np.abs(a - b) / scale))


@needs_numba
def test_the_ceiling_binds_in_the_fault_case() -> None:
    """The fault case exercises the exciter's second pass (E_FD at its V_T-dependent ceiling),
    so the comparison above covers that branch. The ceiling is computed from the first
    pass's V_T, the output V_T is the second pass's (they differ by ~1e-4 here)."""
    p = SmibPlant(SmibParams(), THESIS_OPERATING_POINTS["fault"], compiled=False)
    p.apply_fault()
    out = p.step(0.05)
    ceiling = out.Vt * p.params.exciter.VRMAX - p.params.exciter.KC * out.Ifd
    assert out.Efd == pytest.approx(ceiling, rel=1e-3)
    assert out.Efd > 1.9 * p.equilibrium.Efd  # far above the pre-fault field voltage


@needs_numba
@pytest.mark.parametrize("compiled", [False, True])
def test_divergence_names_the_state_on_both_paths(compiled: bool) -> None:
    p = SmibPlant(SmibParams(), THESIS_OPERATING_POINTS["normal-load"], compiled=compiled)
    x = p.x
    x[1] = 1e305  # the speed: its products overflow within a step
    p.set_state(x)
    with pytest.raises(SimulationError, match="diverged"):
        p.step(0.05)


def test_the_cache_key_covers_every_model_file() -> None:
    """numba's own cache checks only smib.py; the key (sim_hil.jit.cache_dir) hashes the
    files of every function the kernel compiles, so an edit to the exciter recompiles."""
    names = {
        Path(f).relative_to(Path(__file__).parents[2]).as_posix() for f in jit.sources(smib_rk4)
    }
    for f in (
        "sim_hil/blocks.py",
        "sim_hil/models/smib.py",
        "sim_hil/models/exciter/st1a.py",
        "sim_hil/models/governor/thesis_governor.py",
        "sim_hil/models/machine/seventh_order.py",
        "sim_hil/models/network/two_line.py",
        "sim_hil/models/pss/pss1a.py",
    ):
        assert f in names, (f, sorted(names))


def test_compiled_true_without_numba_is_a_config_error() -> None:
    """FLN_APSS_JIT=0 (or no numba): compiled=True names the problem, the default runs
    interpreted. In a child process, since this one may have numba loaded."""
    code = (
        "from firmware_py.errors import ConfigError\n"
        "from sim_hil.models.operating_point import THESIS_OPERATING_POINTS as O\n"
        "from sim_hil.models.smib import SmibParams, SmibPlant\n"
        "assert not SmibPlant(SmibParams(), O['normal-load']).compiled\n"
        "try:\n"
        "    SmibPlant(SmibParams(), O['normal-load'], compiled=True)\n"
        "except ConfigError as e:\n"
        "    print(e)\n"
    )
    env = {**os.environ, jit.ENV: "0"}
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert "plant.compiled" in out.stdout and "FLN_APSS_JIT=0" in out.stdout, out.stdout


def test_a_kernel_that_fails_to_build_falls_back_or_raises(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    """The default (compiled=None) runs interpreted with a warning when the kernel fails to
    build (a broken numba or LLVM must not stop a study); compiled=True names the problem."""

    def broken(*_: object) -> int:
        raise RuntimeError("LLVM said no")

    monkeypatch.setattr(jit, "njit", lambda fn: broken)
    op = THESIS_OPERATING_POINTS["normal-load"]
    with caplog.at_level("WARNING", logger="sim_hil.models.smib"):
        p = SmibPlant(SmibParams(), op)
    assert not p.compiled
    assert "LLVM said no" in caplog.text
    assert p.step(0.05).t == pytest.approx(0.05)
    with pytest.raises(ConfigError, match=r"plant\.compiled.*LLVM said no"):
        SmibPlant(SmibParams(), op, compiled=True)

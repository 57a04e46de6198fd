"""ctypes driver of the C port of ``Controller.step`` (``controller_step.c`` beside this file).

The C anchor of ``benchmarks/step_time.py`` (issue 13): the order-3 APSS step in plain C99,
compiled here at run time (``cc -std=c99 -O2 -ffp-contract=off -shared -fPIC ... -lm``; no
-ffast-math), configured from a :class:`~firmware_py.config.ControllerConfig` through a flat
array of doubles whose layout the C file itself names (``cs_config_names``: dotted paths
into the configuration), so the C constants are never copied by hand. What the port covers and
leaves out is listed at the top of the C file; a configuration it does not cover is refused
(:class:`UnsupportedConfig`), and a step that meets a left-out branch sets
:data:`UNPORTED` in its flags.

Not a package module (``benchmarks/`` is a directory of scripts): load it by path, as
``benchmarks/step_time.py`` and ``tests/benchmarks/test_c_controller_anchor.py`` do.
"""

from __future__ import annotations

import ctypes
import enum
import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Any, NamedTuple

from firmware_py.config import ControllerConfig, OutputMode, WarmupOutput

C_SOURCE = Path(__file__).resolve().with_name("controller_step.c")
CFLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-shared", "-fPIC")
UNPORTED = 1 << 30
"""Flag bit of a C step that met a branch the port leaves out (its result is not Python's)."""
STATES = ("warmup", "active", "degraded", "failsafe")
"""ControllerState values by the C state code."""

# How a non-numeric setting is passed (the C side compares with these codes).
_CODES: dict[str, dict[Any, float]] = {
    "warmup_output": {WarmupOutput.ZERO: 0.0, WarmupOutput.CPSS: 1.0},
    "mode": {OutputMode.APSS: 0.0, OutputMode.CPSS: 1.0, OutputMode.OFF: 2.0},
    "pole_shift.optimizer": {"exact": 0.0, "newton": 1.0},
    "pole_shift.criterion": {"thesis": 0.0, "predictive": 1.0},
    "pole_shift.shift": {"all": 0.0, "modal": 1.0},
    "pole_shift.no_stable_f": {"fallback": 0.0, "unguarded": 1.0},
}
_INIT_ERRORS = {
    -1: "configuration array of the wrong length",
    -2: "identifier.order other than 3 (the port is the order-3 path)",
    -3: "pole_shift.optimizer 'newton' (not ported)",
    -5: "cpss.prewarp_hz at or above Nyquist",
}


class CompilerMissing(RuntimeError):
    """No C compiler (``$CC``, ``cc``, ``gcc`` or ``clang``) on this machine."""


class UnsupportedConfig(ValueError):
    """The configuration asks for a path the C port leaves out."""


class CStep(NamedTuple):
    """One C step: the fields of :class:`~firmware_py.controller.StepResult` it computes."""

    u: float
    flags: int
    state: str
    alpha: float
    lam: float
    error: float
    u_cpss: float
    y: float
    arma: tuple[float, float, float, float, float, float]
    updates: int


def find_compiler() -> str | None:
    """The C compiler to use: ``$CC`` if set, else the first of cc, gcc, clang on PATH."""
    env = os.environ.get("CC")
    if env:
        return env
    for name in ("cc", "gcc", "clang"):
        path = shutil.which(name)
        if path:
            return path
    return None


def compiler_version(cc: str) -> str:
    """The first line of ``cc --version`` (for the benchmark's output)."""
    try:
        out = subprocess.run([cc, "--version"], capture_output=True, text=True, check=False)
    except OSError:
        return cc
    return (out.stdout.splitlines() or [cc])[0]


_LIBS: dict[str, ctypes.CDLL] = {}


def load_library(cc: str | None = None) -> ctypes.CDLL:
    """Compile ``controller_step.c`` into a temporary directory and load it (once per
    process and compiler); raises :class:`CompilerMissing` without a compiler."""
    cc = cc or find_compiler()
    if cc is None:
        raise CompilerMissing("no C compiler ($CC, cc, gcc or clang) found")
    if cc in _LIBS:
        return _LIBS[cc]
    tmp = tempfile.mkdtemp(prefix="fln-apss-c-anchor-")
    try:
        so = Path(tmp) / "controller_step.so"
        cmd = [cc, *CFLAGS, str(C_SOURCE), "-o", str(so), "-lm"]
        res = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if res.returncode != 0:
            raise RuntimeError(f"{' '.join(cmd)} failed:\n{res.stderr}")
        lib = ctypes.CDLL(str(so))  # mapped: the file may go
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    dp = ctypes.POINTER(ctypes.c_double)
    lib.cs_config_names.restype = ctypes.c_char_p
    lib.cs_config_names.argtypes = []
    lib.cs_config_size.restype = ctypes.c_int
    lib.cs_out_size.restype = ctypes.c_int
    lib.cs_new.restype = ctypes.c_void_p
    lib.cs_new.argtypes = []
    lib.cs_free.restype = None
    lib.cs_free.argtypes = [ctypes.c_void_p]
    lib.cs_init.restype = ctypes.c_int
    lib.cs_init.argtypes = [ctypes.c_void_p, dp, ctypes.c_int]
    lib.cs_step.restype = ctypes.c_double
    lib.cs_step.argtypes = [ctypes.c_void_p, ctypes.c_double, ctypes.c_int, dp]
    lib.cs_step_timed.restype = ctypes.c_longlong
    lib.cs_step_timed.argtypes = [ctypes.c_void_p, ctypes.c_double, dp]
    _LIBS[cc] = lib
    return lib


def config_names(lib: ctypes.CDLL) -> list[str]:
    """The layout of the C configuration array: dotted paths into ControllerConfig."""
    raw: bytes = lib.cs_config_names()
    return [n for n in raw.decode().split(",") if n]


def config_vector(config: ControllerConfig, names: list[str]) -> list[float]:
    """The values of ``names`` (``a.b``, ``a.b[i]``) read from ``config``, as doubles."""
    out: list[float] = []
    for name in names:
        path, _, idx = name.partition("[")
        value: Any = config
        for part in path.split("."):
            value = getattr(value, part)
        if idx:
            value = value[int(idx.rstrip("]"))]
        if path in _CODES:
            out.append(_CODES[path][value])
        elif isinstance(value, bool):
            out.append(1.0 if value else 0.0)
        elif isinstance(value, int | float) and not isinstance(value, enum.Enum):
            out.append(float(value))
        else:
            raise TypeError(f"{name} = {value!r}: no numeric encoding for the C port")
    return out


class CController:
    """The C port of :class:`~firmware_py.controller.Controller` for ``config`` (order 3).

    :meth:`step` is ``Controller.step(x, valid)`` with y_r = 0; :meth:`step_timed` the same
    with valid = True, timed inside C (``clock_gettime`` around the step, not the ctypes
    call), for the benchmark.
    """

    def __init__(self, config: ControllerConfig, cc: str | None = None) -> None:
        self._lib = load_library(cc)
        lib = self._lib
        values = config_vector(config, config_names(lib))
        arr = (ctypes.c_double * len(values))(*values)
        self._state = ctypes.c_void_p(lib.cs_new())
        if not self._state.value:
            raise MemoryError("cs_new")
        rc = lib.cs_init(self._state, arr, len(values))
        if rc != 0:
            lib.cs_free(self._state)
            self._state = ctypes.c_void_p(None)
            raise UnsupportedConfig(_INIT_ERRORS.get(rc, f"cs_init returned {rc}"))
        self._out = (ctypes.c_double * lib.cs_out_size())()
        self._step = lib.cs_step
        self._timed = lib.cs_step_timed

    def __del__(self) -> None:
        state = getattr(self, "_state", None)
        if state is not None and state.value:
            self._lib.cs_free(state)
            state.value = None

    def step(self, x: float, valid: bool = True) -> CStep:
        """One step with measurement ``x``; the result as :class:`CStep`."""
        self._step(self._state, x, 1 if valid else 0, self._out)
        return self.last()

    def step_timed(self, x: float) -> int:
        """One step with a valid ``x``; returns its duration in ns (result: :meth:`last`,
        u also as :attr:`u`)."""
        ns: int = self._timed(self._state, x, self._out)
        return ns

    @property
    def u(self) -> float:
        """u of the last step."""
        return float(self._out[0])

    def last(self) -> CStep:
        """The result of the last step."""
        o = list(self._out)
        return CStep(
            u=o[0],
            flags=int(o[1]),
            state=STATES[int(o[2])],
            alpha=o[3],
            lam=o[4],
            error=o[5],
            u_cpss=o[6],
            y=o[7],
            arma=(o[8], o[9], o[10], o[11], o[12], o[13]),
            updates=int(o[14]),
        )

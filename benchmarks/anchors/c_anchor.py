"""Driver of the C anchors (issue 13): build the C ports at run time, load them with ctypes,
and fill their parameter arrays from constructed plant objects.

The C sources beside this file (``smib_rk4.c``, ``multimachine_rk4.c``) hold no plant data:
each exports the names of its parameters in array order (``smib_par_names()``,
``mm_unit_par_names()``), and :func:`smib_parameters` / :func:`multimachine_unit_parameters`
read every value from a constructed :class:`~sim_hil.models.smib.SmibPlant` /
:class:`~sim_hil.models.multimachine.MultiMachinePlant` at call time, so a C port cannot
drift from the Python data (a name missing on either side raises).

Used by ``benchmarks/plant_speed.py`` (the timing) and ``tests/benchmarks/test_c_anchor.py``
(the C port against the Python plant).
"""

from __future__ import annotations

import ctypes
import dataclasses
import math
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np

from firmware_py.errors import SimulationError
from sim_hil.blocks import FloatArray
from sim_hil.models.multimachine import MultiMachinePlant
from sim_hil.models.pss.pss1a import PSS1AParams
from sim_hil.models.smib import SmibPlant

HERE = Path(__file__).resolve().parent

CFLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-shared", "-fPIC")
"""No -ffast-math, no FMA contraction: IEEE double arithmetic in the Python source's order."""

_DOUBLE_P = ctypes.POINTER(ctypes.c_double)


def compiler() -> str | None:
    """The C compiler: ``$CC`` or ``cc`` on the path; ``None`` if there is none."""
    return shutil.which(os.environ.get("CC", "cc"))


def build(name: str, out_dir: Path) -> ctypes.CDLL:
    """Compile ``benchmarks/anchors/<name>.c`` into ``out_dir`` and load it.

    Raises
    ------
    RuntimeError
        If there is no C compiler or the compilation fails (with the compiler's message).
    """
    cc = compiler()
    if cc is None:
        raise RuntimeError("no C compiler (set CC or install cc)")
    out_dir.mkdir(parents=True, exist_ok=True)
    so = out_dir / f"{name}.so"
    cmd = [cc, *CFLAGS, "-o", str(so), str(HERE / f"{name}.c"), "-lm"]
    done = subprocess.run(cmd, capture_output=True, text=True, check=False, timeout=120)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed:\n{done.stderr}")
    return ctypes.CDLL(str(so))


def _ptr(a: FloatArray) -> ctypes._Pointer[ctypes.c_double]:
    return a.ctypes.data_as(_DOUBLE_P)


def substeps(dt: float, max_step: float) -> tuple[int, float]:
    """``(n, h)``: the RK4 steps that ``SmibPlant.step(dt)`` takes (its own formula)."""
    n = max(1, math.ceil(dt / max_step - 1e-9))
    return n, dt / n


def smib_parameters(plant: SmibPlant) -> dict[str, float]:
    """Every value ``SmibPlant._evaluate`` reads, by the C port's parameter names, now."""
    m = plant.machine
    mp = m.params
    out: dict[str, float] = {
        "n_states": float(len(plant.state_names)),
        "has_pss": float(plant.pss is not None),
        "pss_speed_input": float(plant._pss_speed_input),
        "pss_lagged": float(plant._pss_lagged),
        "omega0": mp.omega0,
        "ra": mp.ra,
        "rf": mp.rf,
        "rkd": mp.rkd,
        "rkq": mp.rkq,
        "xmd": mp.xmd,
        "H": mp.H,
        "Kd": mp.Kd,
        "ef_per_efd": m.ef_per_efd,
        "r_line": plant.network.params.r_line,
        "x_line": plant.network.params.x_line,
        "topology": float(int(plant.network.topology)),
        "fault_location": plant.network.fault.location,
        "fault_resistance": plant.network.fault.resistance,
        "gov_a": plant.governor.params.a,
        "gov_b": plant.governor.params.b,
        "gov_Tg": plant.governor.params.Tg,
        "V_inf": plant.V_inf,
        "Tm": plant.Tm,
        "Vref": plant.Vref,
        "pe0": plant._pe0,
    }
    for r, row in enumerate(m.Nd):
        out.update({f"Nd{r}{c}": v for c, v in enumerate(row)})
    for r, row in enumerate(m.Nq):
        out.update({f"Nq{r}{c}": v for c, v in enumerate(row)})
    out.update(dataclasses.asdict(plant.exciter.params))
    if plant.pss is not None:
        out.update(dataclasses.asdict(plant.pss.params))
    else:  # the C port reads no CPSS data without a CPSS
        out.update({f.name: 0.0 for f in dataclasses.fields(PSS1AParams)})
    return out


class SmibAnchor:
    """The C port of the single-machine plant, with its own state, reading ``plant``'s data.

    Events are applied to ``plant`` (``step_torque``, ``step_vref``, the topology): the
    parameters are read from it again at every :meth:`run`. ``x`` starts as the plant's state.
    """

    def __init__(self, lib: ctypes.CDLL, plant: SmibPlant) -> None:
        self.lib = lib
        self.plant = plant
        lib.smib_par_names.restype = ctypes.c_char_p
        lib.smib_run.argtypes = [
            _DOUBLE_P,
            _DOUBLE_P,
            ctypes.c_int,
            ctypes.c_double,
            ctypes.c_double,
        ]
        lib.smib_run.restype = ctypes.c_int
        lib.smib_derivative.argtypes = [_DOUBLE_P, _DOUBLE_P, ctypes.c_double, _DOUBLE_P]
        lib.smib_derivative.restype = None
        self.names = _names(lib.smib_par_names())
        if len(self.names) != lib.smib_npar():
            raise RuntimeError("smib_par_names() and smib_npar() disagree")
        self.x: FloatArray = np.ascontiguousarray(plant.x, dtype=np.float64)
        self.t = 0.0

    def parameters(self) -> FloatArray:
        """The C parameter array from the plant's present data (raises on a name mismatch)."""
        return np.array(_by_name(self.names, smib_parameters(self.plant)), dtype=np.float64)

    def run(self, nsteps: int, h: float, par: FloatArray | None = None, vs: float = 0.0) -> None:
        """``nsteps`` RK4 steps of ``h`` s with ``vs`` held (``par``: a prepared array)."""
        p = self.parameters() if par is None else par
        rc = self.lib.smib_run(_ptr(p), _ptr(self.x), nsteps, h, vs)
        if rc != 0:
            raise SimulationError(f"C port diverged (smib_run returned {rc})")
        self.t += nsteps * h

    def step(self, dt: float, vs: float = 0.0) -> None:
        """Advance by ``dt`` as :meth:`SmibPlant.step` does (same sub-steps)."""
        n, h = substeps(dt, self.plant.params.max_step)
        self.run(n, h, vs=vs)

    def derivative(self, x: FloatArray, vs: float = 0.0) -> FloatArray:
        """The C right-hand side at ``x`` with the plant's present data."""
        xc = np.ascontiguousarray(x, dtype=np.float64)
        out = np.zeros_like(xc)
        self.lib.smib_derivative(_ptr(self.parameters()), _ptr(xc), vs, _ptr(out))
        return out


def _names(raw: bytes) -> tuple[str, ...]:
    return tuple(n for n in raw.decode().split(",") if n)


def _by_name(names: tuple[str, ...], values: dict[str, float]) -> list[float]:
    missing = [n for n in names if n not in values]
    extra = sorted(set(values) - set(names))
    if missing or extra:
        raise RuntimeError(f"C/Python parameter names differ: missing {missing}, extra {extra}")
    return [values[n] for n in names]


def multimachine_unit_parameters(plant: MultiMachinePlant, k: int) -> dict[str, float]:
    """Every value ``MultiMachinePlant._evaluate`` reads for unit ``k``, by the C names, now."""
    mach = plant.machine
    o_e, o_g, o_p = plant._offsets[k]
    pss = plant.psss[k]
    out: dict[str, float] = {
        "o_e": float(o_e),
        "o_g": float(o_g),
        "o_p": float(o_p),
        "pss_speed_input": float(plant._pss_speed[k]),
        "alpha_re": float(plant.alpha[k].real),
        "alpha_im": float(plant.alpha[k].imag),
        "beta_re": float(plant.beta[k].real),
        "beta_im": float(plant.beta[k].imag),
        "Tm": float(plant.Tm[k]),
        "Vref": float(plant.Vref[k]),
        "pe0": plant._pe0[k],
        "vs_external": float(plant.vs_external[k]),
        "gov_a": plant.governors[k].params.a,
        "gov_b": plant.governors[k].params.b,
        "gov_Tg": plant.governors[k].params.Tg,
    }
    for name in ("ra", "xd", "xdp", "xdpp", "xq", "xqpp", "Td0p", "Td0pp", "Tq0pp", "H", "Kd"):
        out[name] = float(getattr(mach, name)[k])
    out["c4_coupling"] = float(mach.c4_coupling[k])
    out["omega0"] = float(mach.omega0[k])
    out.update(dataclasses.asdict(plant.exciters[k].params))
    if pss is not None:
        out.update(dataclasses.asdict(pss.params))
    else:  # the C port reads no CPSS data without a CPSS (o_p = -1)
        out.update({f.name: 0.0 for f in dataclasses.fields(PSS1AParams)})
    return out


class MultiMachineAnchor:
    """The C port of the five-machine plant, with its own state, reading ``plant``'s data.

    Events are applied to ``plant`` (torque, V_ref, the topology: its ``_Y``); the
    parameters are read from it again at every :meth:`run`. ``x`` starts as the plant's state.
    """

    def __init__(self, lib: ctypes.CDLL, plant: MultiMachinePlant) -> None:
        self.lib = lib
        self.plant = plant
        lib.mm_unit_par_names.restype = ctypes.c_char_p
        lib.mm_run.argtypes = [_DOUBLE_P, _DOUBLE_P, ctypes.c_int, ctypes.c_double]
        lib.mm_run.restype = ctypes.c_int
        lib.mm_derivative.argtypes = [_DOUBLE_P, _DOUBLE_P, _DOUBLE_P]
        lib.mm_derivative.restype = ctypes.c_int
        self.unit_names = _names(lib.mm_unit_par_names())
        if len(self.unit_names) != lib.mm_unit_npar():
            raise RuntimeError("mm_unit_par_names() and mm_unit_npar() disagree")
        if plant.n > lib.mm_max_units():
            raise RuntimeError(f"{plant.n} units; the C port takes {lib.mm_max_units()}")
        self.x: FloatArray = np.ascontiguousarray(plant.x, dtype=np.float64)
        self.t = 0.0

    def parameters(self) -> FloatArray:
        """``[n, n_states, Re Y, Im Y, unit blocks]`` from the plant's present data."""
        p = self.plant
        Y = np.asarray(p._Y)
        head = [float(p.n), float(len(p.state_names))]
        units = [
            v
            for k in range(p.n)
            for v in _by_name(self.unit_names, multimachine_unit_parameters(p, k))
        ]
        return np.concatenate(
            [np.array(head), Y.real.ravel(), Y.imag.ravel(), np.array(units)]
        ).astype(np.float64)

    def run(self, nsteps: int, h: float, par: FloatArray | None = None) -> None:
        """``nsteps`` RK4 steps of ``h`` s (``par``: a prepared parameter array)."""
        p = self.parameters() if par is None else par
        rc = self.lib.mm_run(_ptr(p), _ptr(self.x), nsteps, h)
        if rc != 0:
            raise SimulationError(f"C port failed (mm_run returned {rc})")
        self.t += nsteps * h

    def step(self, dt: float) -> None:
        """Advance by ``dt`` as :meth:`MultiMachinePlant.step` does (same sub-steps)."""
        n, h = substeps(dt, self.plant.params.max_step)
        self.run(n, h)

    def derivative(self, x: FloatArray) -> FloatArray:
        """The C right-hand side at ``x`` with the plant's present data."""
        xc = np.ascontiguousarray(x, dtype=np.float64)
        out = np.zeros_like(xc)
        if self.lib.mm_derivative(_ptr(self.parameters()), _ptr(xc), _ptr(out)) != 0:
            raise SimulationError("C port: singular network matrix")
        return out

"""One operating point of an envelope sweep: power flow, linearised modes, the runs.

:func:`evaluate_point` is the task a Dask worker runs. It never raises for a property of
the point; everything it finds goes into the returned record (JSON-able, non-finite
numbers as ``None``):

``status``
    ``ok``; ``no_solution`` (the power flow or the initialisation has no solution: no
    runs); ``invalid`` (a value outside a field's range); ``timeout`` (the point's budget
    ran out: the runs done by then are kept, the others are ``timeout``); or ``error``.
``power_flow``
    Single machine: P, Q, V_t, V_∞, δ (rad), E_FD; five machines: per machine P, Q, V, δ.
``linear``
    Per ``none`` and ``cpss``: the electromechanical modes of the plant linearised at the
    point (``pss study modes``) and the least damped one's f and ζ (five machines: also
    of the local / inter-machine and the inter-area modes).
``runs``
    One per stabiliser and seed (no PSS and CPSS once: they do not depend on the seed),
    each with ``status`` ``ok``, ``diverged`` (a non-finite state: counts as loss of
    synchronism), ``timeout`` (the point's wall-time budget ran out before or during it)
    or ``error``, and the fields of :func:`run_fields`.

The runs call the study runners (:func:`~sim_hil.studies.dispatch.runner_for`:
``run_smib`` / ``run_multimachine``) with their default APSS configuration, exactly as
``pss study run`` does: the same firmware ``Controller``, nothing copied.

Loss of synchronism (``lost_sync``): the rotor angle leaves its initial value by more than
:data:`LOSS_OF_SYNC_RAD` (π: a pole slip) at any sample, or the integration diverged.
Single machine: δ against the infinite bus; five machines: each machine's angle against
the centre of inertia, integrated from its relative speed (20 Hz samples, trapezoidal).

Fitted damping (the windows of ``pss study run``: after each disturbance): ``zeta`` is the
smallest ζ of any mode holding at least :data:`ENERGY_SHOWN` of a window's energy, over
every window (new modes a stabiliser brings in count); ``zeta_local`` (and five machines
``zeta_inter_area``) the smallest ζ of the matched linearised local (inter-machine
included) / inter-area mode, NaN when no window shows it.

Timeout: a watchdog thread raises :class:`PointTimeout` in the task's thread when the
point's budget is spent (``PyThreadState_SetAsyncExc``: it interrupts the pure-Python
integration loop at its next bytecode; a NumPy call in progress finishes first).
"""

from __future__ import annotations

import ctypes
import math
import os
import threading
import time
import traceback
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from typing import Any

import numpy as np

from firmware_py.controller import ControllerState
from firmware_py.errors import ConfigError, ScenarioError, SimulationError
from sim_hil.scenarios import Scenario
from sim_hil.studies.chatter import second_difference
from sim_hil.studies.dispatch import runner_for
from sim_hil.studies.envelope import PointTask, point_scenario
from sim_hil.studies.modes import modes_report
from sim_hil.studies.runner import OMEGA0, RunResult
from sim_hil.studies.runner_mm import ModalRunResult

LOSS_OF_SYNC_RAD = math.pi
"""A rotor angle that moves more than this from its initial value has slipped a pole."""
ENERGY_SHOWN = 0.05
"""Smallest energy share of a window for a mode to count in ``zeta`` (as the mode tables of
``pss study run`` show new modes from 5 %)."""
STATES = tuple(s.value for s in ControllerState)
"""The firmware controller's states; each gets a ``share_<state>`` column."""


class PointTimeout(BaseException):
    """The point's wall-time budget ran out.

    A ``BaseException`` for the reason ``KeyboardInterrupt`` is one: it is raised
    asynchronously wherever the task's thread happens to be, and the code it interrupts
    (the controller's step, say) may hold an ``except Exception`` that must not swallow it.
    :func:`evaluate_point` turns it into ``timeout`` records; it never leaves the task.
    """


@contextmanager
def deadline(seconds: float) -> Iterator[None]:
    """Raise :class:`PointTimeout` in this thread if the block runs longer than ``seconds``."""
    tid = threading.get_ident()
    lock = threading.Lock()
    state = {"armed": True, "fired": False}

    def fire() -> None:
        with lock:
            if state["armed"]:
                state["fired"] = True
                ctypes.pythonapi.PyThreadState_SetAsyncExc(
                    ctypes.c_ulong(tid), ctypes.py_object(PointTimeout)
                )

    timer = threading.Timer(seconds, fire)
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        with lock:
            state["armed"] = False
        timer.cancel()
        if state["fired"]:
            # not yet delivered: withdraw it and raise it here instead (delivered already:
            # it is what is propagating now)
            pending = ctypes.pythonapi.PyThreadState_SetAsyncExc(ctypes.c_ulong(tid), None)
            if pending:
                raise PointTimeout(f"over the point's budget of {seconds:g} s")


def _finite(v: Any) -> Any:
    """``v`` with non-finite floats as ``None`` (strict JSON), recursively."""
    if isinstance(v, float | np.floating):
        return float(v) if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_finite(x) for x in v]
    if isinstance(v, np.integer):
        return int(v)
    return v


def _error_text(exc: BaseException) -> str:
    tb = traceback.extract_tb(exc.__traceback__)
    where = f" at {tb[-1].filename.rsplit('/', 1)[-1]}:{tb[-1].lineno}" if tb else ""
    return f"{type(exc).__name__}: {exc}{where}"


def _least_damped(
    modes: list[dict[str, Any]], kinds: tuple[str, ...] | None = None
) -> dict[str, Any]:
    sel = [m for m in modes if kinds is None or m.get("kind", "local") in kinds]
    if not sel:
        return {"freq_hz": math.nan, "damping_ratio": math.nan}
    m = min(sel, key=lambda m: m["damping_ratio"])
    return {"freq_hz": m["freq_hz"], "damping_ratio": m["damping_ratio"]}


def linear_fields(
    scenario: Scenario, pss: str, report: dict[str, Any] | None = None
) -> dict[str, Any]:
    """Modes of the plant linearised at the point (``pss``: none or cpss), see module doc;
    ``report``: its :func:`modes_report`, if already made."""
    rep = report if report is not None else modes_report(scenario, pss)
    modes = rep["modes"]
    out: dict[str, Any] = {"modes": modes, "least_damped": _least_damped(modes)}
    if scenario.system == "five-machine":
        out["local"] = _least_damped(modes, ("local", "inter-machine"))
        out["inter_area"] = _least_damped(modes, ("inter-area",))
    return out


def power_flow_fields(scenario: Scenario) -> tuple[dict[str, Any], dict[str, Any]]:
    """The solved operating point (:func:`modes_report`'s, without the modes), and the
    no-PSS report it came from."""
    rep = modes_report(scenario, "none")
    return dict(rep["operating_point"]), rep


def _fitted(res: RunResult) -> dict[str, float]:
    """``zeta``, ``zeta_local``, ``zeta_inter_area`` and their frequencies (module doc)."""
    out = {
        k: math.nan
        for k in (
            "zeta",
            "freq_hz",
            "zeta_local",
            "freq_local_hz",
            "zeta_inter_area",
            "freq_inter_area_hz",
        )
    }
    if not isinstance(res, ModalRunResult):
        return out
    kinds = {r.ref.name: r.kind for r in res.references}

    def take(prefix: str, zeta: float, freq: float) -> None:
        zk = "zeta" if not prefix else f"zeta_{prefix}"
        fk = "freq_hz" if not prefix else f"freq_{prefix}_hz"
        if math.isfinite(zeta) and not zeta >= out[zk]:
            out[zk], out[fk] = zeta, freq

    for w in res.modal:
        for name, fm in w.matched.items():
            if fm is None:
                continue
            kind = kinds.get(name, "local")
            group = "inter_area" if kind == "inter-area" else "local"
            take(group, fm.damping_ratio, fm.freq_hz)
            if fm.energy_share >= ENERGY_SHOWN:
                take("", fm.damping_ratio, fm.freq_hz)
        for fm in w.others:
            if fm.energy_share >= ENERGY_SHOWN:
                take("", fm.damping_ratio, fm.freq_hz)
    return out


def angle_swing(res: RunResult, system: str) -> float:
    """Largest rotor-angle excursion from the initial angle over the run, rad (module doc)."""
    if system == "smib" or not res.all_domega:
        return float(np.max(np.abs(res.delta - res.delta[0])))
    h = float(res.t[1] - res.t[0])
    worst = 0.0
    for dw in res.all_domega.values():
        ang = OMEGA0 * np.concatenate([[0.0], np.cumsum(0.5 * (dw[1:] + dw[:-1]) * h)])
        worst = max(worst, float(np.max(np.abs(ang))))
    return worst


def state_shares(states: list[str]) -> dict[str, float]:
    """Share of controller periods (all APSS units together) in each controller state."""
    flat = [s for row in states for s in row.split(",") if s]
    n = len(flat)
    return {f"share_{s}": (flat.count(s) / n if n else math.nan) for s in STATES}


def run_fields(res: RunResult, system: str) -> dict[str, Any]:
    """Metrics of one run: the study metrics, fitted ζ, max |Vs|, chatter, loss of sync."""
    swing = angle_swing(res, system)
    out: dict[str, Any] = dict(res.metrics)
    out.update(_fitted(res))
    out["max_abs_vs"] = float(res.metrics["max_abs_u"])
    out["chatter_d2"] = second_difference(res.vs[1:])
    out["angle_swing_rad"] = swing
    out["lost_sync"] = bool(swing > LOSS_OF_SYNC_RAD)
    out.update(state_shares(res.states))
    out["sim_wall_s"] = res.wall_s
    return out


def _one_run(scenario: Scenario, pss: str, seed: int, commission_s: float) -> dict[str, Any]:
    sc = replace(scenario, seed=seed)
    t0 = time.perf_counter()
    run = runner_for(sc)
    rec: dict[str, Any] = {"pss": pss, "seed": seed if pss == "apss" else None}
    try:
        res = run(sc, pss, input_signal="speed", commission_s=commission_s)
        rec.update(status="ok", error=None, **run_fields(res, sc.system))
    except SimulationError as exc:
        rec.update(status="diverged", error=_error_text(exc), lost_sync=True)
    except Exception as exc:  # a bug or an unforeseen case: recorded, the sweep goes on
        rec.update(status="error", error=_error_text(exc))
    rec["wall_s"] = time.perf_counter() - t0
    return rec


def evaluate_point(task: PointTask) -> dict[str, Any]:
    """The record of one operating point (module docstring); never raises for the point."""
    t0 = time.perf_counter()
    record: dict[str, Any] = {
        "kind": "point",
        "index": task.index,
        "point": task.point,
        "pid": os.getpid(),
        "status": "ok",
        "error": None,
        "power_flow": None,
        "linear": {},
        "runs": [],
    }
    todo = [
        (p, task.base.seed + k) for p in task.pss for k in range(task.seeds if p == "apss" else 1)
    ]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            with deadline(task.timeout_s):
                sc = point_scenario(task.base, task.point, task.index)
                try:
                    record["power_flow"], report_none = power_flow_fields(sc)
                except (ConfigError, SimulationError) as exc:  # no solution, E_FD beyond limits
                    record.update(status="no_solution", error=str(exc))
                    todo = []
                for p in ("none", "cpss") if todo else ():
                    record["linear"][p] = linear_fields(sc, p, report_none if p == "none" else None)
                while todo:
                    p, seed = todo[0]
                    record["runs"].append(_one_run(sc, p, seed, task.commission_s))
                    todo.pop(0)
        except PointTimeout:
            why = f"PointTimeout: over the point's budget of {task.timeout_s:g} s"
            record["runs"] += [
                {"pss": p, "seed": s if p == "apss" else None, "status": "timeout", "error": why}
                for p, s in todo
            ]
            record.update(status="timeout", error=why)
        except ScenarioError as exc:
            record.update(status="invalid", error=str(exc))
        except Exception as exc:  # linearisation failed, or a bug: recorded
            record.update(status="error", error=_error_text(exc))
    record["warnings"] = sorted({f"{w.category.__name__}: {w.message}" for w in caught})[:5]
    record["compute_s"] = time.perf_counter() - t0
    return _finite(record)  # type: ignore[no-any-return]


__all__ = [
    "ENERGY_SHOWN",
    "LOSS_OF_SYNC_RAD",
    "STATES",
    "PointTimeout",
    "angle_swing",
    "deadline",
    "evaluate_point",
    "linear_fields",
    "power_flow_fields",
    "run_fields",
    "state_shares",
]

"""Result types of the lock-step studies, and the fitting windows of the modal analysis.

The bottom of :mod:`sim_hil.studies`: :mod:`.runner`, :mod:`.runner_mm`, :mod:`.smib_modal`
and the reports import from here, and this module imports none of them, so the runners and
the modal analysis do not import each other in a circle. :class:`RunResult` is one scenario
× stabiliser (time series at the controller rate and the metrics of
:func:`sim_hil.studies.runner.compute_metrics`); :class:`ModalRunResult` adds the modes
fitted after each disturbance (:mod:`sim_hil.studies.runner_mm` explains the method and the
windows, :func:`fit_windows`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from sim_hil.scenarios import Scenario
from sim_hil.studies.chatter import second_difference
from sim_hil.studies.modal_fit import FittedMode, ReferenceMode

__all__ = [
    "DISTURBANCE_GAP_S",
    "MIN_WINDOW_S",
    "WINDOW_SKIP_S",
    "FloatArray",
    "LinearMode",
    "ModalRunResult",
    "RunResult",
    "WindowModes",
    "coi_relative",
    "disturbance_groups",
    "fit_windows",
    "mode_json",
    "unit_chatter",
]

FloatArray = npt.NDArray[np.float64]


def coi_relative(x: FloatArray, H: FloatArray, names: tuple[str, ...]) -> dict[str, FloatArray]:
    """Each column of ``x`` (one per machine, in ``names`` order) minus the centre of inertia
    Σ H_k x_k / Σ H_k (``H``: the inertia constants, s)."""
    rel = x - (x @ H / H.sum())[:, None]
    return {name: rel[:, j] for j, name in enumerate(names)}


@dataclass
class RunResult:
    """Time series (at the controller rate) and metrics of one scenario × stabiliser."""

    scenario: str
    pss: str
    t: FloatArray
    domega: FloatArray
    delta: FloatArray
    pe: FloatArray
    vt: FloatArray
    efd: FloatArray
    vs: FloatArray
    states: list[str]
    wall_s: float
    metrics: dict[str, float] = field(default_factory=dict)
    unit: str = "G1"
    """The machine whose signals are recorded (five machines: the largest relative swing)."""
    all_domega: dict[str, FloatArray] = field(default_factory=dict)
    """Five machines: every unit's speed deviation relative to the centre of inertia."""
    all_delta: dict[str, FloatArray] = field(default_factory=dict)
    """Five machines: every unit's rotor angle relative to the centre of inertia, rad."""
    unit_vs: dict[str, FloatArray] = field(default_factory=dict)
    """Vs at the AVR summing junction of each unit under study (``pss_units``), pu."""
    seed: int = 0
    """The scenario's (commissioning) seed of this run."""
    tunings: list[dict[str, Any]] = field(default_factory=list)
    """A tuned fixed stabiliser's settings per unit (:meth:`sim_hil.studies.tuning.Tuning.
    as_json`); empty for the other stabilisers."""

    def as_json(self) -> dict[str, Any]:
        """The JSON record of ``pss study run``."""
        out = {
            "scenario": self.scenario,
            "pss": self.pss,
            "seed": self.seed,
            "metrics": dict(self.metrics),
            "chatter_d2_units": unit_chatter(self.unit_vs),
            "lost_sync": loss_of_synchronism(self),
        }
        if self.tunings:
            out["tunings"] = self.tunings
        return out


SYNC_LIMIT_DEG = 180.0
"""A rotor angle this far from the centre of inertia (five machines), or from its initial
value (the single machine against the infinite bus), in degrees, is a lost machine: beyond
180° its electrical torque reverses (a pole slip)."""


def loss_of_synchronism(run: RunResult) -> dict[str, float]:
    """Machines of ``run`` that lost synchronism, with the first time (s) they did."""
    out: dict[str, float] = {}
    # the single machine has no all_delta: its angle is against the infinite bus
    angles = dict(run.all_delta) if run.all_delta else {run.unit: run.delta - run.delta[0]}
    for name, d in angles.items():
        over = np.nonzero(~(np.abs(np.degrees(d)) <= SYNC_LIMIT_DEG))[0]
        if over.size:
            out[name] = float(run.t[over[0]])
    return out


def unit_chatter(unit_vs: Mapping[str, FloatArray]) -> dict[str, float]:
    """``d2`` (:func:`sim_hil.studies.chatter.second_difference`) of each unit's Vs, pu: on the
    outputs held over each period (the record from the first period's end on)."""
    return {u: second_difference(v[1:]) for u, v in unit_vs.items()}


DISTURBANCE_GAP_S = 0.2
"""Events less than this apart (s) are one disturbance (a fault and its clearing)."""
WINDOW_SKIP_S = 0.1
"""A fitting window starts this long (two controller periods, s) after a disturbance ends."""
MIN_WINDOW_S = 3.0
"""Shortest window fitted, s (two periods of the slowest mode of interest, 0.64 Hz)."""


@dataclass(frozen=True)
class LinearMode:
    """An electromechanical mode of the plant without stabiliser (the reference of the fits).

    ``ref.shape`` is the speed part of the right eigenvector relative to the centre of
    inertia; ``damping_ratio``, ``kind`` and ``participation`` are those of
    :class:`~sim_hil.models.multimachine_modes.ElectromechanicalMode`.
    """

    ref: ReferenceMode
    damping_ratio: float
    kind: str
    participation: dict[str, float]


@dataclass(frozen=True)
class WindowModes:
    """Modes found in one window of a run (see the module docstring).

    ``matched`` maps each reference mode's name to the window's mode or ``None`` (not
    excited); ``others`` are the present modes that match no reference.
    """

    window_s: tuple[float, float]
    order: int
    residual: float
    matched: dict[str, FittedMode | None]
    mac: dict[str, float]
    others: list[FittedMode]


def disturbance_groups(scenario: Scenario) -> list[list[float]]:
    """The plant events' times, grouped into disturbances (events < 0.2 s apart are one)."""
    groups: list[list[float]] = []
    for ev in scenario.plant_events:
        if groups and ev.t - groups[-1][-1] < DISTURBANCE_GAP_S:
            groups[-1].append(ev.t)
        else:
            groups.append([ev.t])
    return groups


def fit_windows(scenario: Scenario, t_end: float) -> list[tuple[float, float]]:
    """The fitting windows (start, end) in s of a run ending at ``t_end`` (module docstring)."""
    groups = disturbance_groups(scenario)
    out = []
    for k, g in enumerate(groups):
        start = g[-1] + WINDOW_SKIP_S
        end = groups[k + 1][0] if k + 1 < len(groups) else t_end
        if end - start >= MIN_WINDOW_S:
            out.append((start, end))
    return out


def mode_json(mode: FittedMode, window: int, ref: LinearMode | None, mac: float) -> dict[str, Any]:
    """One entry of the study JSON's ``modes``: ``mode`` found in fitting window ``window``,
    matched to reference ``ref`` with MAC ``mac`` (``None``/NaN: a mode matching none)."""
    return {
        "window": window,
        "mode": ref.ref.name if ref else None,
        "ref_freq_hz": ref.ref.freq_hz if ref else None,
        "freq_hz": mode.freq_hz,
        "damping_ratio": mode.damping_ratio,
        "energy_share": mode.energy_share,
        "mac": mac,
        "poles": mode.poles,
        "spread": mode.spread,
        "shape": {u: [v.real, v.imag] for u, v in mode.shape.items()},
    }


@dataclass
class ModalRunResult(RunResult):
    """:class:`RunResult` plus the modes found after each disturbance (either system)."""

    modal: list[WindowModes] = field(default_factory=list)
    references: tuple[LinearMode, ...] = ()

    def as_json(self) -> dict[str, Any]:
        """``{"scenario", "pss", "metrics", "modal_fit", "modes"}`` (docs/studies.md)."""
        out = super().as_json()
        out["modal_fit"] = [
            {"window": k, "window_s": list(w.window_s), "order": w.order, "residual": w.residual}
            for k, w in enumerate(self.modal)
        ]
        modes: list[dict[str, Any]] = []
        for k, w in enumerate(self.modal):
            for r in self.references:
                fm = w.matched.get(r.ref.name)
                if fm is not None:
                    modes.append(mode_json(fm, k, r, w.mac[r.ref.name]))
            modes += [mode_json(o, k, None, math.nan) for o in w.others]
        out["modes"] = modes
        return out

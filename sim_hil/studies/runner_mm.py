"""The study runner for the five-machine system (thesis §4.4).

As :mod:`sim_hil.studies.runner`, with one firmware ``Controller`` per APSS unit (each fed its
own unit's measurement) and the continuous CPSS of
:data:`sim_hil.models.multimachine_params.THESIS_CPSS` on the CPSS units.

Which unit gets what (``pss``): ``none``: no stabiliser anywhere; ``cpss``: CPSS on
``pss_units`` and ``fixed_cpss_units``; ``apss``: APSS on ``pss_units``, CPSS on
``fixed_cpss_units``.

Metrics: with no infinite bus, a torque step moves the common frequency (the governors'
droop leaves an offset), which no stabiliser should fight. The speed deviations are
therefore taken relative to the centre of inertia, Δω_i − Σ H_k Δω_k / Σ H_k:
``iae_domega`` sums ∫|·| dt over the five machines (``iae_swing`` its swing part, summed
the same way); the other metrics are those of the
single-machine runner computed on the unit with the largest relative swing; ``max_abs_u``
is over all units. The APSS input is the unit's ω0·Δω through a 3 s washout (the common
frequency offset would otherwise be a standing error).

Modes (:func:`modal_analysis`, :mod:`sim_hil.studies.modal_fit`): after each disturbance the
five relative speeds are fitted with damped sinusoids by the multi-channel matrix pencil
method, over a window from :data:`WINDOW_SKIP_S` after the disturbance's last event (the
fault clearing, say) to the next disturbance or the end of the run (events less than
:data:`DISTURBANCE_GAP_S` apart are one disturbance; windows shorter than
:data:`MIN_WINDOW_S` are not fitted). The poles are named after the electromechanical modes
of the plant without stabiliser, linearised at the initial operating point
(:func:`reference_modes`), by frequency (±30 %) and mode shape (MAC ≥ 0.7, the shapes
taken relative to the centre of inertia like the data); modes that match none are reported
as new.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from firmware_py.config import ControllerConfig
from firmware_py.controller import Controller
from sim_hil.hil.plant_adapter import MultiMachineAdapter, five_machine_case
from sim_hil.models.multimachine import MultiMachinePlant
from sim_hil.models.multimachine_params import MultiMachineParams
from sim_hil.scenarios import Scenario
from sim_hil.studies.modal_fit import ReferenceMode, fit_modes, match_modes
from sim_hil.studies.results import (  # moved there (import circle); re-exported here
    DISTURBANCE_GAP_S as DISTURBANCE_GAP_S,
)
from sim_hil.studies.results import MIN_WINDOW_S as MIN_WINDOW_S
from sim_hil.studies.results import WINDOW_SKIP_S as WINDOW_SKIP_S
from sim_hil.studies.results import FloatArray as FloatArray
from sim_hil.studies.results import LinearMode as LinearMode
from sim_hil.studies.results import ModalRunResult as ModalRunResult
from sim_hil.studies.results import RunResult as RunResult
from sim_hil.studies.results import WindowModes as WindowModes
from sim_hil.studies.results import coi_relative
from sim_hil.studies.results import disturbance_groups as disturbance_groups
from sim_hil.studies.results import fit_windows as fit_windows
from sim_hil.studies.results import mode_json as mode_json
from sim_hil.studies.runner import (
    COMMISSION_S,
    apss_config,
    check_run_args,
    commission_lockstep,
    compute_metrics,
    fixed_of,
    run_lockstep,
    swing_iae,
    unit_chatter,
)


def relative_speed_metrics(
    t: FloatArray, dw: FloatArray, H: FloatArray, vs_abs: FloatArray, scenario: Scenario
) -> tuple[dict[str, float], FloatArray, int]:
    """Metrics of the five machines (see the module docstring).

    ``dw`` holds one column of Δω per machine, ``H`` their inertias, ``vs_abs`` the largest
    |Vs| over the units at each sample. Returns the metrics, the speeds relative to the
    centre of inertia and the column of the machine with the largest relative swing.
    """
    rel = dw - (dw @ H / H.sum())[:, None]
    worst = int(np.argmax(np.max(np.abs(rel), axis=0)))
    metrics = compute_metrics(t, rel[:, worst], vs_abs, scenario)
    metrics["iae_domega"] = float(np.sum(np.abs(rel)) * (t[1] - t[0]))
    metrics["iae_swing"] = swing_iae(t, rel, scenario)
    return metrics, rel, worst


def _mode_name(freq_hz: float, kind: str, participation: dict[str, float]) -> str:
    main = [u for u, p in sorted(participation.items(), key=lambda kv: -kv[1]) if p >= 0.25]
    return f"{freq_hz:.2f} Hz {kind} {'/'.join(main)}"


@functools.cache
def _reference_modes_of(params: MultiMachineParams) -> tuple[LinearMode, ...]:
    plant = MultiMachinePlant(params)
    H = np.array([u.machine.H for u in plant.params.units])
    out = []
    for m in plant.electromechanical_modes():
        s = np.array([m.shape[u] for u in plant.names])
        s = s - (s @ H) / H.sum()
        name = _mode_name(m.freq_hz, m.kind, m.participation)
        ref = ReferenceMode(
            name, m.freq_hz, {u: complex(v) for u, v in zip(plant.names, s, strict=True)}
        )
        out.append(LinearMode(ref, m.damping_ratio, m.kind, dict(m.participation)))
    return tuple(out)


def reference_modes(scenario: Scenario) -> tuple[LinearMode, ...]:
    """Electromechanical modes of the scenario's plant with no stabiliser, slowest first."""
    return _reference_modes_of(five_machine_case(scenario))


def modal_analysis(
    t: FloatArray, rel: FloatArray, names: tuple[str, ...], scenario: Scenario
) -> list[WindowModes]:
    """Fit and name the modes of the relative speeds ``rel`` (one column per machine)."""
    refs = reference_modes(scenario)
    out = []
    for win in fit_windows(scenario, float(t[-1])):
        fit = fit_modes(t, rel, names, win)
        m = match_modes(fit, [r.ref for r in refs])
        span = (round(fit.window_s[0], 6), round(fit.window_s[1], 6))  # t = k·h, no 1e-15 tails
        out.append(WindowModes(span, fit.order, fit.residual, m.matched, m.mac, m.others))
    return out


@dataclass
class MultiMachineRunResult(ModalRunResult):
    """A five-machine run: :class:`RunResult` plus the modes found after each disturbance."""


def mm_apss_config(input_signal: str) -> ControllerConfig:
    """APSS configuration for the five machines: the studies' one (:func:`apss_config`)."""
    return apss_config(input_signal)


def commission_mm(
    scenario: Scenario, config: ControllerConfig, signal: str, seconds: float
) -> dict[str, dict[str, Any]]:
    """Identifier snapshots of the APSS units after ``seconds`` under random torque noise."""
    plant = MultiMachineAdapter(scenario, list(scenario.pss_units), "apss")
    ctls = {u: Controller(config) for u in scenario.pss_units}
    h = config.period_s
    return commission_lockstep(plant, ctls, signal, h, round(seconds / h), scenario.seed)


def run_multimachine(
    scenario: Scenario,
    pss: str,
    config: ControllerConfig | None = None,
    input_signal: str = "speed",
    commission_s: float = COMMISSION_S,
    gain_scale: float = 1.0,
    make_controller: Callable[[ControllerConfig], Controller] = Controller,
) -> MultiMachineRunResult:
    """Run one five-machine scenario with stabiliser ``pss`` (one of ``PSS_KINDS``);
    ``gain_scale`` multiplies a tuned fixed stabiliser's gain (the oracle's search).
    ``make_controller`` builds the run's APSS controllers (not the commissioning ones): the
    firmware ``Controller`` unless a study wraps it (``sim_hil.studies.forced_model``)."""
    check_run_args(pss, input_signal)
    cfg = config or mm_apss_config(input_signal)
    fixed, tunings = fixed_of(scenario, pss, gain_scale)
    plant = MultiMachineAdapter(scenario, list(scenario.pss_units), pss, fixed)
    H = np.array([u.machine.H for u in plant.plant.params.units])
    ctls: dict[str, Controller] = {}
    if pss == "apss":
        snaps = commission_mm(scenario, cfg, input_signal, commission_s) if commission_s else {}
        for u in scenario.pss_units:
            ctls[u] = make_controller(cfg)
            if u in snaps:
                ctls[u].restore(snaps[u])
    h = cfg.period_s
    n = round(scenario.duration_s / h)
    rec = run_lockstep(
        plant, ctls, input_signal, h, n, scenario.plant_events, f"{scenario.name} with {pss}"
    )
    t_log, names, logs, states, wall = rec.t, rec.names, rec.signals, rec.states, rec.wall_s
    dw = logs["domega"]
    metrics, rel, worst = relative_speed_metrics(
        t_log, dw, H, np.max(np.abs(logs["vs"]), axis=1), scenario
    )
    result = MultiMachineRunResult(
        scenario.name,
        pss,
        t_log,
        rel[:, worst],
        logs["delta"][:, worst],
        logs["pe"][:, worst],
        logs["vt"][:, worst],
        logs["efd"][:, worst],
        logs["vs"][:, worst],
        states,
        wall,
    )
    result.metrics = metrics
    result.unit = names[worst]
    result.all_domega = {name: rel[:, j] for j, name in enumerate(names)}
    result.all_delta = coi_relative(logs["delta"], H, names)
    result.unit_vs = {u: logs["vs"][:, names.index(u)] for u in scenario.pss_units}
    result.seed = scenario.seed
    result.metrics["chatter_d2"] = max(unit_chatter(result.unit_vs).values())
    result.tunings = tunings
    result.references = reference_modes(scenario)
    result.modal = modal_analysis(t_log, rel, names, scenario)
    return result


__all__ = [
    "LinearMode",
    "ModalRunResult",
    "MultiMachineRunResult",
    "WindowModes",
    "commission_mm",
    "disturbance_groups",
    "fit_windows",
    "mm_apss_config",
    "modal_analysis",
    "mode_json",
    "reference_modes",
    "relative_speed_metrics",
    "run_multimachine",
]

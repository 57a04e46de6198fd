"""A HIL run's lock-step twin and no-PSS baseline, and the per-unit comparison with them.

The *twin* runs the scenario's plant (:func:`~sim_hil.hil.plant_adapter.make_adapter`, the
same adapter the HIL plant process steps) in lock-step (:func:`sim_hil.studies.runner.
run_lockstep`) with one :class:`~firmware_py.controller.Controller` per unit, built from the
very configuration each HIL controller process was given and with the same identifier
snapshot restored: what the HIL would produce with an ideal transport (no CAN quantisation,
every sample and command in its period). The *baseline* is the same plant with no stabiliser
(Vs = 0), the reference of the IAE ratios. On the light plant (system ``arma``) both are
exact references: the plant is discrete at the controller rate and its load noise is
seeded, so the HIL differs from the twin only by the wire's quantisation (Δω 1e-6 pu, Vs
2e-5 pu in ``pss.dbc``) and by any sample or command that missed its period.

Per unit, :func:`compare_units` gives (IAE = ∫|Δω| dt over the run, pu·s, from the Δω
samples at the controller rate, as :func:`sim_hil.studies.runner.compute_metrics`)::

    mode                      the controller's output mode (apss, cpss, off)
    hil, lockstep, none       the five study metrics of the HIL run, the twin, the baseline
    iae_ratio_vs_none         IAE(HIL) / IAE(baseline)
    iae_ratio_lockstep_vs_none  IAE(twin) / IAE(baseline)
    iae_hil_vs_lockstep       IAE(HIL) / IAE(twin) − 1
    domega_max_dev_pu         max |Δω_HIL − Δω_twin| over the run, pu
    domega_peak_pu            max |Δω_twin|, pu
    vs_max_dev_pu             max |Vs_HIL − Vs_twin| at the plant, pu
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from firmware_py.config import ControllerConfig
from firmware_py.controller import Controller
from sim_hil.hil.plant_adapter import make_adapter
from sim_hil.scenarios import Scenario
from sim_hil.studies.runner import (
    LockstepRecord,
    commission_lockstep,
    compute_metrics,
    run_lockstep,
)

__all__ = ["commission_units", "compare_units", "run_baseline", "run_twin"]


def _n_periods(scenario: Scenario, h: float) -> int:
    return round(scenario.duration_s / h)


def commission_units(
    scenario: Scenario, cfg: ControllerConfig, units: list[str], seconds: float
) -> dict[str, dict[str, Any]]:
    """Identifier snapshots of every unit after ``seconds`` of commissioning on a copy of the
    scenario's plant (:func:`sim_hil.studies.runner.commission_lockstep`, seeded by the
    scenario's seed); empty for ``seconds`` ≤ 0."""
    if seconds <= 0:
        return {}
    plant = make_adapter(scenario, list(units), "none")
    ctls = {u: Controller(cfg) for u in units}
    h = cfg.period_s
    return commission_lockstep(plant, ctls, "speed", h, round(seconds / h), scenario.seed)


def run_twin(
    scenario: Scenario,
    configs: Mapping[str, ControllerConfig],
    snapshots: Mapping[str, Any],
) -> LockstepRecord:
    """The lock-step twin: ``configs`` per unit, each restored from ``snapshots`` if there."""
    ctls: dict[str, Controller] = {}
    for unit, cfg in configs.items():
        ctl = Controller(cfg)
        if unit in snapshots:
            ctl.restore(snapshots[unit])
        ctls[unit] = ctl
    h = next(iter(configs.values())).period_s
    plant = make_adapter(scenario, list(configs), "none")
    return run_lockstep(
        plant, ctls, "speed", h, _n_periods(scenario, h), scenario.plant_events, "lock-step twin"
    )


def run_baseline(scenario: Scenario, units: list[str], rate_hz: float) -> LockstepRecord:
    """The scenario's plant with Vs = 0 on every unit (no stabiliser inside or outside)."""
    h = 1.0 / rate_hz
    plant = make_adapter(scenario, list(units), "none")
    return run_lockstep(
        plant, {}, "speed", h, _n_periods(scenario, h), scenario.plant_events, "no-PSS baseline"
    )


def compare_units(
    scenario: Scenario,
    capture: Mapping[str, np.ndarray],
    modes: Mapping[str, str],
    twin: LockstepRecord | None,
    baseline: LockstepRecord | None,
) -> dict[str, dict[str, Any]]:
    """Per unit: metrics of the HIL capture, the twin and the baseline, and the comparisons
    of the module docstring (those needing a missing record are left out)."""
    t = np.asarray(capture["t"], dtype=np.float64)
    out: dict[str, dict[str, Any]] = {}
    for unit, mode in modes.items():
        dw = np.asarray(capture[f"{unit}.domega"], dtype=np.float64)
        vs = np.asarray(capture[f"{unit}.vs_applied"], dtype=np.float64)
        row: dict[str, Any] = {"mode": mode, "hil": compute_metrics(t, dw, vs, scenario)}
        iae = row["hil"]["iae_domega"]
        for key, rec in (("lockstep", twin), ("none", baseline)):
            if rec is None:
                continue
            j = rec.names.index(unit)
            r_dw = rec.signals["domega"][:, j]
            r_vs = rec.signals["vs"][:, j]
            row[key] = compute_metrics(rec.t, r_dw, r_vs, scenario)
            if key == "lockstep":
                n = min(len(dw), len(r_dw))
                row["domega_max_dev_pu"] = float(np.max(np.abs(dw[:n] - r_dw[:n])))
                row["domega_peak_pu"] = float(np.max(np.abs(r_dw)))
                row["vs_max_dev_pu"] = float(np.max(np.abs(vs[:n] - r_vs[:n])))
                row["iae_hil_vs_lockstep"] = iae / row["lockstep"]["iae_domega"] - 1.0
                row["rows"] = {"hil": len(dw), "lockstep": len(r_dw)}
        if "none" in row:
            base = row["none"]["iae_domega"]
            row["iae_ratio_vs_none"] = iae / base
            if "lockstep" in row:
                row["iae_ratio_lockstep_vs_none"] = row["lockstep"]["iae_domega"] / base
        out[unit] = row
    return out

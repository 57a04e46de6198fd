"""APSS output chatter, damping and voltage tracking on every study scenario, per configuration.

Runs the nine study scenarios (five single-machine, four five-machine) with the APSS under one
or more controller configurations (the study defaults, with washout and pole-shift settings
overridden from the command line), plus the no-PSS runs as the IAE reference, and prints one
table row per scenario and configuration.

Chatter metrics (``d2``, ``hf_rms``, ``flip``: :mod:`sim_hil.studies.chatter`), on the APSS
output u(t) at the controller rate, over the scenario run (after commissioning); five
machines: the worst APSS unit.

Damping and voltage: ``iae_vs_none`` the relative change of ∫|Δω| dt against the no-PSS run
(five machines: speeds relative to the centre of inertia, summed); for ``smib-voltage-step``
``vt_rise`` is V_t(5.95 s) − V_t(0.95 s) as a share of the no-PSS run's, ``vt_return`` the
same for the return (11.95 s against 5.95 s), ``vt_offset`` V_t(end) − V_t(0) in pu (no PSS:
about 0).

Usage::

    .venv/bin/python benchmarks/apss_chatter.py                       # study defaults
    .venv/bin/python benchmarks/apss_chatter.py --washout 0 2.85 5 10
    .venv/bin/python benchmarks/apss_chatter.py --set pole_shift.effort_weight=0.05
    .venv/bin/python benchmarks/apss_chatter.py --only smib --json out/chatter.json

The APSS closed loops are sensitive to small changes (the commissioning seed, a washout of
2.85 s against 3 s): one run per row can mislead, so use ``--seeds 5`` (about 1 s per
single-machine run, 2 s per five-machine run) and read the median and range.

``--washout`` values replace the configuration's ``washout_s`` (single machine: default 0;
five machines: default 3 s). ``--set`` takes dotted ControllerConfig fields (repeatable; a
comma-separated list of values makes one configuration per value).
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

import sim_hil.studies.runner as runner_smib
import sim_hil.studies.runner_mm as runner_mm
from firmware_py.config import ControllerConfig
from firmware_py.controller import Controller, StepResult
from sim_hil.scenarios import NAMED, Scenario
from sim_hil.studies.chatter import chatter

SMIB = ["smib-normal-load", "smib-light-load", "smib-voltage-step", "smib-leading-pf", "smib-fault"]
MM = ["mm-g3-step", "mm-three-apss", "mm-coordination", "mm-fault"]

_CREATED: list[RecordingController] = []


class RecordingController(Controller):
    """The firmware Controller, keeping every StepResult (for the study runs only)."""

    def __init__(self, config: ControllerConfig) -> None:
        super().__init__(config)
        self.results: list[StepResult] = []
        _CREATED.append(self)

    def step(self, measurement: float, valid: bool = True, y_ref: float = 0.0) -> StepResult:
        r = super().step(measurement, valid, y_ref)
        self.results.append(r)
        return r


def _vt_at(res: Any, t: float) -> float:
    i = int(np.searchsorted(res.t, t - 1e-9))
    return float(res.vt[min(i, len(res.vt) - 1)])


def base_config(scenario: Scenario) -> ControllerConfig:
    """The study runners' default APSS configuration for the scenario (speed input)."""
    if scenario.system == "smib":
        return runner_smib.apss_config("speed")
    return runner_mm.mm_apss_config("speed")


def with_overrides(cfg: ControllerConfig, overrides: dict[str, Any]) -> ControllerConfig:
    """``cfg`` with dotted fields replaced (``pole_shift.sigma``, ``washout_s`` ...)."""
    top: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    for key, val in overrides.items():
        if "." in key:
            sec, name = key.split(".", 1)
            nested.setdefault(sec, {})[name] = val
        else:
            top[key] = val
    for sec, vals in nested.items():
        top[sec] = dataclasses.replace(getattr(cfg, sec), **vals)
    return dataclasses.replace(cfg, **top)


def run_one(scenario: Scenario, cfg: ControllerConfig | None, pss: str) -> tuple[Any, list[Any]]:
    """One run; the APSS controllers of the scenario run (not the commissioning ones)."""
    if scenario.system == "smib":
        vars(runner_smib)["Controller"] = RecordingController
        run = runner_smib.run_smib
        n_units = 1
    else:
        vars(runner_mm)["Controller"] = RecordingController
        run = runner_mm.run_multimachine
        n_units = len(scenario.pss_units)
    _CREATED.clear()
    try:
        res = run(scenario, pss, config=cfg)
    finally:
        vars(runner_smib)["Controller"] = Controller
        vars(runner_mm)["Controller"] = Controller
    # the scenario's controllers made n steps (the commissioning ones made more, at other
    # times: run_smib builds its controller before commissioning, run_multimachine after)
    n_steps = round(scenario.duration_s / (cfg or base_config(scenario)).period_s)
    ctls = [c for c in _CREATED if len(c.results) == n_steps] if pss == "apss" else []
    if len(ctls) != (n_units if pss == "apss" else 0):
        raise RuntimeError(f"{scenario.name}: found {len(ctls)} scenario controllers")
    return res, ctls


def evaluate(scenario: Scenario, cfg: ControllerConfig, none: Any) -> dict[str, Any]:
    """Chatter, IAE and voltage metrics of the APSS run with ``cfg``."""
    res, ctls = run_one(scenario, cfg, "apss")
    per_unit = [chatter(np.array([r.u for r in c.results]), cfg.rate_hz) for c in ctls]
    row: dict[str, Any] = {key: max(m[key] for m in per_unit) for key in ("d2", "hf_rms", "flip")}
    row["max_abs_u"] = float(res.metrics["max_abs_u"])
    iae, iae0 = float(res.metrics["iae_domega"]), float(none.metrics["iae_domega"])
    row["iae"] = iae
    row["iae_vs_none"] = iae / iae0 - 1.0
    # mean |Δα| between consecutive pole-shift steps: how much the α choice jumps
    jumps = [
        abs(r2.alpha - r1.alpha)
        for c in ctls
        for r1, r2 in itertools.pairwise(c.results)
        if math.isfinite(r1.alpha) and math.isfinite(r2.alpha)
    ]
    row["alpha_jump"] = float(np.mean(jumps)) if jumps else math.nan
    if scenario.name == "smib-voltage-step":
        rise = _vt_at(res, 5.95) - _vt_at(res, 0.95)
        rise0 = _vt_at(none, 5.95) - _vt_at(none, 0.95)
        ret = _vt_at(res, 11.95) - _vt_at(res, 5.95)
        ret0 = _vt_at(none, 11.95) - _vt_at(none, 5.95)
        row["vt_rise"] = rise / rise0
        row["vt_return"] = ret / ret0
        row["vt_offset"] = float(res.vt[-1] - res.vt[0])
    return row


def _parse_sets(items: Sequence[str]) -> list[dict[str, Any]]:
    axes: list[list[tuple[str, Any]]] = []
    for item in items:
        key, _, vals = item.partition("=")
        parsed: list[Any] = []
        for v in vals.split(","):
            try:
                parsed.append(float(v) if v.lower() not in ("true", "false") else v == "true")
            except ValueError:
                parsed.append(v)
        axes.append([(key, v) for v in parsed])
    return [dict(c) for c in itertools.product(*axes)] if axes else [{}]


def _fmt(vals: Sequence[float], spec: str, scale: float = 1.0) -> str:
    """``median`` or, over several seeds, ``median [min, max]``."""
    v = np.array(vals, dtype=float) * scale
    if len(v) == 1:
        return format(v[0], spec)
    return f"{format(np.median(v), spec)} [{format(v.min(), spec)}, {format(v.max(), spec)}]"


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--washout", type=float, nargs="*", default=None)
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=V[,V...]")
    ap.add_argument("--only", choices=("smib", "mm"), default=None)
    ap.add_argument("--scenario", action="append", default=[])
    ap.add_argument(
        "--seeds",
        type=int,
        default=1,
        help="commissioning seeds per run (scenario seed + 0..N-1): median [min, max]",
    )
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    names = args.scenario or (
        SMIB if args.only == "smib" else MM if args.only == "mm" else SMIB + MM
    )
    variants = _parse_sets(args.set)
    if args.washout is not None:
        variants = [dict(v, washout_s=w) for v in variants for w in args.washout]
    rows = []
    print(
        "| scenario | config | d2 pu | hf_rms pu | flip | max|u| pu | IAE vs none "
        "| V_t rise let through | V_t return let through | V_t offset pu |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name in names:
        sc0 = NAMED[name]
        none, _ = run_one(sc0, None, "none")
        cpss, _ = run_one(sc0, None, "cpss")
        cpss_rel = float(cpss.metrics["iae_domega"]) / float(none.metrics["iae_domega"]) - 1.0
        for var in variants:
            cfg = with_overrides(base_config(sc0), var)
            runs = []
            for k in range(args.seeds):
                sc = dataclasses.replace(sc0, seed=sc0.seed + k)
                row = evaluate(sc, cfg, none)
                row.update(
                    scenario=name,
                    config=var,
                    washout_s=cfg.washout_s,
                    seed=sc.seed,
                    cpss_iae_vs_none=cpss_rel,
                )
                runs.append(row)
            rows += runs
            label = (
                ", ".join(
                    f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in var.items()
                )
                or "default"
            )
            label += "" if "washout_s" in var else f" (washout {cfg.washout_s:g})"

            def col(
                key: str, spec: str, scale: float = 1.0, runs: list[dict[str, Any]] = runs
            ) -> str:
                if key not in runs[0]:
                    return "—"
                return _fmt([r[key] for r in runs], spec, scale)

            print(
                f"| {name} | {label} | {col('d2', '.4f')} | {col('hf_rms', '.4f')} | "
                f"{col('flip', '.2f')} | {col('max_abs_u', '.3f')} | "
                f"{col('iae_vs_none', '+.0f', 100)} % (CPSS {100 * cpss_rel:+.0f} %) | "
                f"{col('vt_rise', '.0f', 100)} | {col('vt_return', '.0f', 100)} | "
                f"{col('vt_offset', '+.4f')} |",
                flush=True,
            )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rows, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

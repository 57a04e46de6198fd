"""``pss study run``: the scenarios × stabilisers, with a progress line per run (on stderr),
then the tables, the JSON, the figures and the COMTRADE/CSV exports."""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time

from firmware_py.errors import PssError
from firmware_py.fileio import write_json
from sim_hil.scenarios import resolve
from sim_hil.studies.dispatch import PSS_KINDS, runner_for
from sim_hil.studies.results import RunResult

__all__ = ["progress_line", "run_scenarios"]


def progress_line(k: int, total: int, run: RunResult, elapsed_s: float) -> str:
    """``[k/total] scenario / pss: IAE …, wall … s (elapsed … s)``."""
    iae = run.metrics.get("iae_domega", float("nan"))
    return (
        f"[{k}/{total}] {run.scenario} / {run.pss}: IAE {iae:.3e} pu·s, "
        f"{run.wall_s:.1f} s (elapsed {elapsed_s:.0f} s)"
    )


def run_scenarios(args: argparse.Namespace) -> int:
    """Entry of ``pss study run``."""
    kinds = [k.strip() for k in args.pss.split(",") if k.strip()]
    bad = [k for k in kinds if k not in PSS_KINDS]
    if bad or not kinds:
        raise PssError(
            f"--pss: unknown stabiliser(s) {bad or kinds}; choose from {list(PSS_KINDS)}"
        )
    if args.commission < 0:
        raise PssError("--commission must be ≥ 0")
    seeds = int(getattr(args, "seeds", 1))
    if not 1 <= seeds <= 1000:
        raise PssError(f"--seeds must be in 1 … 1000, got {seeds}")
    scenarios = [s for name in args.scenarios for s in resolve(name)]
    from sim_hil.studies.run_report import (
        plot_scenario,
        print_mode_table,
        print_run_table,
        study_json,
    )
    from sim_hil.studies.seeds import print_seed_table, seed_summary

    n_apss = seeds if "apss" in kinds else 0
    total = len(scenarios) * (len(kinds) + max(0, n_apss - 1))
    print(
        f"pss study run: {len(scenarios)} scenario(s) × {len(kinds)} stabiliser(s)"
        + (f", {seeds} APSS seeds" if seeds > 1 else "")
        + f" = {total} runs",
        file=sys.stderr,
        flush=True,
    )
    results: list[RunResult] = []
    seed_runs: list[RunResult] = []
    t0 = time.monotonic()
    exported = 0
    for sc in scenarios:
        run = runner_for(sc)
        per = []
        for k in kinds:
            for j in range(seeds if k == "apss" else 1):
                sj = dataclasses.replace(sc, seed=sc.seed + j)
                res = run(sj, k, input_signal=args.input, commission_s=args.commission)
                seed_runs.append(res)
                print(
                    progress_line(len(seed_runs), total, res, time.monotonic() - t0)
                    + (f" (seed {sj.seed})" if k == "apss" and seeds > 1 else ""),
                    file=sys.stderr,
                    flush=True,
                )
                if j:
                    continue
                per.append(res)
                if getattr(args, "export", None):
                    from firmware_py.export.cli import write_recording
                    from sim_hil.export import run_recording

                    rec = run_recording(res, sc.first_event_s)
                    write_recording(rec, args.export, f"{sc.name}-{k}")
                    exported += 1
        results.extend(per)
        if args.plot:
            plot_scenario(per, args.plot)
    print_run_table(results)
    print_mode_table(results)
    summary = seed_summary(seed_runs) if seeds > 1 else []
    print_seed_table(summary)
    if args.json:
        doc = study_json(results)
        if summary:
            doc["seed_summary"] = summary
            doc["seed_runs"] = [r.as_json() for r in seed_runs if r.pss == "apss"]
        write_json(args.json, doc)
    if args.plot:
        print(f"wrote {len(scenarios)} figure(s) to {args.plot}")
    if exported:
        print(f"wrote {exported} COMTRADE (.cfg + .dat) and CSV recording(s) to {args.export}")
    return 0

"""Envelope sweep on 1 and 2 Dask workers: speed-up and Dask's task overhead, one run.

The same 32-point sweep (``smib-weak-tie``: P 0.3-1.0 × x_E 0.1, 0.3, 0.5, 0.7 pu, none,
cpss and apss with one commissioning seed) runs on an embedded ``LocalCluster`` with 1 and
then 2 worker processes (one thread each), each from an empty journal. Measured per run:

``wall``
    From submitting the first task to the last result (``SweepTiming.compute_wall_s``;
    the cluster's start and the workers' first imports are outside, reported apart).
``compute``
    Σ over the points of the compute time measured inside each task (``compute_s``).
``overhead``
    ``(workers · wall − compute) / compute``: the share of worker time not spent
    computing points — Dask's scheduling, serialisation and the journal's fsync per
    result; with 2 workers it also holds the idle tail (one worker waiting for the
    other's last point), given apart as ``tail``.

Targets (issue 9): 2 workers ≥ 1.7× faster than 1; the overhead ≤ 5 % of the compute time.
The machine is shared: the load average before and after each run is printed, and the
compute time per point with 2 workers against 1 (1.0 when each worker has a core; about 2
when other jobs leave them one between them); a ratio hurt by other load should be re-run
when the machine is quieter.

Usage::

    .venv/bin/python benchmarks/envelope_scaling.py [--points-p 8] [--json out/scaling.json]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from machine import cpu_model  # benchmarks/machine.py

from sim_hil.scenarios import NAMED
from sim_hil.studies.envelope import SweepSpec, grid_points
from sim_hil.studies.envelope_run import Journal, run_sweep


def measure(spec: SweepSpec, workers: int) -> dict[str, Any]:
    """One sweep of ``spec`` on ``workers`` embedded workers (module docstring)."""
    with tempfile.TemporaryDirectory(prefix="pss-envelope-bench-") as tmp:
        out = Path(tmp)
        load0 = os.getloadavg()
        t0 = time.perf_counter()
        timing = run_sweep(spec, out, workers=workers, progress=False)
        total = time.perf_counter() - t0
        load1 = os.getloadavg()
        _, records = Journal(out / "journal.jsonl").read()
    compute = sum(float(r["compute_s"]) for r in records)
    per_worker: dict[int, float] = {}
    for r in records:
        per_worker[r["pid"]] = per_worker.get(r["pid"], 0.0) + float(r["compute_s"])
    busiest = max(per_worker.values())
    wall = timing.compute_wall_s
    return {
        "workers": workers,
        "points": len(records),
        "failed": sum(r["status"] != "ok" for r in records),
        "wall_s": wall,
        "compute_s": compute,
        "overhead": (workers * wall - compute) / compute,
        "tail": (workers * busiest - compute) / compute,
        "cluster_start_s": timing.cluster_start_s,
        "total_s": total,
        "load_before": load0,
        "load_after": load1,
    }


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--points-p", type=int, default=8, help="P values (x 4 x_E values)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    points = grid_points(
        [
            ("P", [round(0.3 + 0.7 * k / (args.points_p - 1), 12) for k in range(args.points_p)]),
            ("x_E", [0.1, 0.3, 0.5, 0.7]),
        ]
    )
    spec = SweepSpec.build(NAMED["smib-weak-tie"], points, ["none", "cpss", "apss"], 1)
    print(
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, {cpu_model()}, "
        f"{os.cpu_count()} CPUs; {len(points)} points x none, cpss, apss (1 seed)"
    )
    results = [measure(spec, w) for w in (1, 2)]
    one, two = results
    print(
        "| workers | wall (s) | Σ compute in tasks (s) | overhead | of which idle tail "
        "| cluster start (s) | load avg before → after |"
    )
    print("|---|---|---|---|---|---|---|")
    for r in results:
        print(
            f"| {r['workers']} | {r['wall_s']:.1f} | {r['compute_s']:.1f} | "
            f"{100 * r['overhead']:.1f} % | {100 * r['tail']:.1f} % | "
            f"{r['cluster_start_s']:.1f} | {r['load_before'][0]:.2f} → {r['load_after'][0]:.2f} |"
        )
    speedup = one["wall_s"] / two["wall_s"]
    # 1.0 when each worker has a core of its own; 2.0 when the two share one (other load)
    contention = two["compute_s"] / one["compute_s"]
    print(f"compute per point, 2 workers / 1 worker: {contention:.2f} (1.0: a core each)")
    print(
        f"speed-up 2 vs 1 workers: {speedup:.2f}x (target >= 1.7); overhead with 1 worker "
        f"{100 * one['overhead']:.1f} %, with 2 {100 * two['overhead']:.1f} % "
        f"(tail {100 * two['tail']:.1f} %) (target <= 5 %)"
    )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(
            json.dumps({"runs": results, "speedup": speedup, "contention": contention}, indent=1)
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""`pss study run` serially, on 1 and on 2 Dask workers: the speed-up, in one run.

Each configuration runs ``pss study run SCENARIOS --pss none,cpss,apss`` as its own
process (``--workers 0``: in the process, no Dask; ``--workers 1`` and ``--workers 2``: the
embedded cluster; no ``--workers``: the default, the idle cores and serial below two),
timed from start to exit, so cluster start-up and the workers' imports count. The rounds
are interleaved (serial, 1, 2, default, serial, …) so that a change of the machine's other
load falls on every configuration alike; the load average before and after each run is
printed. Ratios: serial / w2, w1 / w2 (target, issue 13: w1 / w2 ≥ 1.7) and serial /
default ("no slower than the serial run today" under a busy other core: ≥ 1 within the
default's 0.1 s measurement of the idle cores).

Usage::

    .venv/bin/python benchmarks/study_parallel.py [--rounds 2] [--scenarios all] [--seeds N]
        [--json out/study_parallel.json]

The anchor is the serial run itself (same machine, same minute); the absolute seconds do
not carry over between machines.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

from machine import cpu_model  # benchmarks/machine.py

CONFIGS: tuple[tuple[str, str | None], ...] = (
    ("serial", "0"),
    ("w1", "1"),
    ("w2", "2"),
    ("default", None),  # no --workers: the idle cores, serial below two (worker_count)
)


def run_once(scenarios: list[str], workers: str | None, seeds: int) -> float:
    cmd = [
        sys.executable, "-c", "import sys; from firmware_py.cli import main; sys.exit(main())",
        "study", "run", *scenarios, "--pss", "none,cpss,apss", "--seeds", str(seeds),
        *(["--workers", workers] if workers is not None else []),
    ]  # fmt: skip
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=3600)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise SystemExit(f"study_parallel: {' '.join(cmd)} failed:\n{p.stderr[-2000:]}")
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--rounds", type=int, default=2, help="interleaved rounds (default 2)")
    ap.add_argument("--scenarios", nargs="+", default=["all"], help="default: all")
    ap.add_argument(
        "--seeds",
        type=int,
        default=1,
        help="APSS commissioning seeds per scenario (default 1; the study reports over seeds)",
    )
    ap.add_argument("--json", type=Path, help="write the timings as JSON")
    args = ap.parse_args()
    print(
        f"{cpu_model()}, {os.cpu_count()} CPUs, python {platform.python_version()}; "
        f"pss study run {' '.join(args.scenarios)} --pss none,cpss,apss --seeds {args.seeds}"
    )
    walls: dict[str, list[float]] = {name: [] for name, _ in CONFIGS}
    for r in range(args.rounds):
        for name, workers in CONFIGS:
            before = os.getloadavg()[0]
            w = run_once(args.scenarios, workers, args.seeds)
            walls[name].append(w)
            print(
                f"round {r + 1} {name:6s} {w:7.1f} s  (load average {before:.2f} → "
                f"{os.getloadavg()[0]:.2f})",
                flush=True,
            )
    med = {k: statistics.median(v) for k, v in walls.items()}
    print(
        f"median: serial {med['serial']:.1f} s, 1 worker {med['w1']:.1f} s, "
        f"2 workers {med['w2']:.1f} s, default {med['default']:.1f} s; "
        f"w1/w2 {med['w1'] / med['w2']:.2f}×, serial/w2 {med['serial'] / med['w2']:.2f}×, "
        f"serial/default {med['serial'] / med['default']:.2f}×"
    )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(
            json.dumps({"cpu": cpu_model(), "seeds": args.seeds, "walls_s": walls}, indent=1)
        )


if __name__ == "__main__":
    main()

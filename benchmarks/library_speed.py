"""Wall time of `pss study run mm-library` (issue 22: >= 30 five-machine cases in under 10
minutes on 2 cores), against an anchor measured in the same run.

Usage: python benchmarks/library_speed.py [--pss LIST] [--seeds N] [--family NAME]

Runs ``pss study run FAMILY --pss LIST --seeds N --json`` in a child process (the command a
user types, with its default choice of Dask workers) and times it; then prints the number of
cases and runs, the wall time, and the wall time over the anchor. Anchor: the plain
NumPy RK4 workload of benchmarks/plant_speed.py (7 states, 20 000 steps), best of 5, timed
before and after the study (the larger is used: a busy machine slows both).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

from machine import cpu_model  # benchmarks/machine.py
from plant_speed import anchor  # benchmarks/plant_speed.py


def best_anchor(n: int = 5) -> float:
    best = float("inf")
    for _ in range(n):
        t0 = time.perf_counter()
        anchor()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--family", default="mm-library", help="scenario family (default mm-library)")
    ap.add_argument(
        "--pss",
        default="none,cpss,pss1a-tuned,pss2b,apss",
        help="stabilisers (default none,cpss,pss1a-tuned,pss2b,apss)",
    )
    ap.add_argument("--seeds", type=int, default=5, help="APSS seeds (default 5)")
    args = ap.parse_args()
    print(f"{datetime.now(UTC):%Y-%m-%d %H:%M} UTC, {cpu_model()}, {os.cpu_count()} cores")
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    a0 = best_anchor()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "lib.json"
        pss = [sys.executable, "-m", "firmware_py.cli"]
        cmd = [*pss, "study", "run", args.family, "--pss", args.pss, "--seeds", str(args.seeds)]
        t0 = time.perf_counter()
        proc = subprocess.run([*cmd, "--json", str(out)], capture_output=True, text=True)
        if proc.returncode != 0:
            sys.exit(f"the study failed (exit {proc.returncode}):\n{proc.stderr[-3000:]}")
        wall = time.perf_counter() - t0
        doc = json.loads(out.read_text())
    a1 = best_anchor()
    cases = len({r["scenario"] for r in doc["runs"]})
    n_runs = (
        len(doc["runs"])
        + len(doc.get("seed_runs", []))
        - sum(1 for r in doc["runs"] if r["pss"] == "apss")
    )
    lost = sum(1 for r in doc.get("seed_runs", []) if r["lost_sync"])
    lost += sum(1 for r in doc["runs"] if r["pss"] != "apss" and r["lost_sync"])
    a = max(a0, a1)
    print(f"command: pss study run {args.family} --pss {args.pss} --seeds {args.seeds}")
    print(f"{cases} cases, {n_runs} runs ({lost} lost synchronism), wall {wall:.1f} s")
    print(
        f"anchor {a0 * 1e3:.0f} / {a1 * 1e3:.0f} ms (before / after); wall / anchor {wall / a:.0f}"
    )
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()

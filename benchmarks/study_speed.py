"""Wall time of the offline study: each scenario × stabiliser, and the whole `pss study run all`.

Usage: python benchmarks/study_speed.py [--repeat N]

Prints, per scenario and stabiliser, the wall time of the scenario run (the APSS's 30 s
commissioning run is timed separately) and the real-time factor (simulated s / wall s).
Targets (issue 3): single machine ≥ 50×, five machines ≥ 10×.
"""

from __future__ import annotations

import argparse
import platform
import time

from sim_hil.scenarios import NAMED
from sim_hil.studies.dispatch import runner_for
from sim_hil.studies.runner import PSS_KINDS, apss_config, commission, operating_point


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--repeat", type=int, default=3, help="best of N (default 3)")
    args = ap.parse_args()
    print(f"python {platform.python_version()} on {platform.machine()}")
    total_t0 = time.perf_counter()
    for sc in NAMED.values():
        run = runner_for(sc)
        for pss in PSS_KINDS:
            best = min(run(sc, pss).wall_s for _ in range(args.repeat))
            print(
                f"{sc.name:20s} {pss:5s} {sc.duration_s:5.1f} s simulated in {best:6.3f} s "
                f"wall: {sc.duration_s / best:6.0f}x real time"
            )
        if sc.system == "smib":
            t0 = time.perf_counter()
            commission(operating_point(sc), apss_config("speed"), "speed", 30.0, sc.seed)
            dt = time.perf_counter() - t0
            print(f"{sc.name:20s} commissioning 30 s in {dt:.3f} s ({30.0 / dt:.0f}x)")
    total = time.perf_counter() - total_t0
    print(f"all of the above (with repeats): {total:.1f} s")
    t0 = time.perf_counter()
    from firmware_py.cli import main as pss_main

    pss_main(["study", "run", "all"])
    print(f"pss study run all: {time.perf_counter() - t0:.2f} s wall")


if __name__ == "__main__":
    main()

"""Controller restart time in a HIL run: SIGKILL, restart, first command the AVR accepts.

Usage: python benchmarks/restart_time.py [--runs N] [--json PATH]

Each run is `run_hil` on the single machine (8 s, +0.05 pu torque at 1 s) with the
controller SIGKILLed at 2 s and started again at 3 s of scenario time (the plant's progress
events come every 0.5 s; the restart is issued at the 3.0 s event). The restart time is
from 3.0 s to the first capture sample whose command age at the AVR is below 100 ms (the
capture has one sample per 50 ms controller period, so this is rounded up to 50 ms).
Target (issue 11): ≤ 1 s.

Anchor, measured in the same run: the wall time of a new Python interpreter that imports
what a controller needs (`firmware_py.service.runner`, `firmware_py.service.loop`, `can`,
`numpy`), the part of a restart no code of ours can avoid; a busy machine slows both.
Results: median [min, max] over the runs.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from sim_hil.hil.capture import PlantCapture
from sim_hil.hil.orchestrate import run_hil
from sim_hil.scenarios import load_scenario_file

SCENARIO = {
    "name": "restart-bench",
    "system": "smib",
    "operating_point": {"P": 0.97, "pf": 0.97},
    "duration_s": 8.0,
    "events": [{"t": 1.0, "kind": "torque_step", "delta": 0.05}],
}
RESTART_AT = 3.0
IMPORTS = "import firmware_py.service.runner, firmware_py.service.loop, can, numpy"


def anchor_s() -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-c", IMPORTS], check=True)
    return time.perf_counter() - t0


def one_run(work: Path) -> dict[str, float]:
    work.mkdir(parents=True, exist_ok=True)
    path = work / "scenario.yaml"
    path.write_text(yaml.safe_dump(SCENARIO))
    run = run_hil(
        load_scenario_file(path),
        commission_s=10.0,
        workdir=work / "hil",
        lockstep=False,
        scenario_arg=str(path),
        actions=[(2.0, "kill", "G1"), (RESTART_AT, "restart", "G1")],
    )
    cap = PlantCapture.load(run.workdir / "plant.npz")
    t, age, mode = cap["t"], cap["G1.cmd_age_ms"], cap["G1.cmd_mode"]
    back = t[(t > RESTART_AT) & (age < 100.0)]
    resume = float(back[0] - RESTART_AT) if back.size else float("nan")
    apss_at_once = bool(back.size and np.all(mode[t >= back[0]] == 2.0))
    return {
        "restart_s": resume,
        "anchor_s": anchor_s(),
        "apss_at_once": float(apss_at_once),
        "snapshot_restored": float(run.controller_reports["G1"]["snapshot_restored"]),
    }


def _summary(xs: list[float]) -> str:
    return f"{statistics.median(xs):.3f} [{min(xs):.3f}, {max(xs):.3f}]"


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--json", metavar="PATH")
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f}; {os.cpu_count()} CPUs")
    runs = []
    with tempfile.TemporaryDirectory(prefix="pss-restart-bench-") as tmp:
        for i in range(args.runs):
            r = one_run(Path(tmp) / f"run{i}")
            runs.append(r)
            print(
                f"run {i}: back after {r['restart_s']:.3f} s (anchor {r['anchor_s']:.3f} s, "
                f"ratio {r['restart_s'] / r['anchor_s']:.2f}); APSS at once: "
                f"{bool(r['apss_at_once'])}; snapshot restored: {bool(r['snapshot_restored'])}"
            )
    restart = [r["restart_s"] for r in runs]
    anchor = [r["anchor_s"] for r in runs]
    ratio = [r["restart_s"] / r["anchor_s"] for r in runs]
    met = "met" if max(restart) <= 1.0 else "MISSED"
    print(
        f"restart {_summary(restart)} s (target <= 1 s: {met}); anchor {_summary(anchor)} s; "
        f"restart / anchor {_summary(ratio)}; load average {os.getloadavg()[0]:.2f}"
    )
    if args.json:
        Path(args.json).write_text(json.dumps({"runs": runs}, indent=2))


if __name__ == "__main__":
    main()

"""Per-step time of Controller.step() in APSS mode (ACTIVE), p50/p99/p99.9/max.

Usage: python benchmarks/step_time.py [--steps N] [--optimizer exact|newton]

The controller runs in closed loop on the PSS-like ARMA plant of sim_hil/studies/quiet.py
with noise 1e-3 and an output kick every 5 s, so the identifier and the pole shift do real
work every step. Only Controller.step() is timed (time.perf_counter_ns around the call).
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import os
import platform
import time

import numpy as np

from firmware_py.controller import Controller, ControllerState
from sim_hil.models.arma import ArmaPlant
from sim_hil.studies.quiet import PSS_A, PSS_B, quiet_controller_config


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--steps", type=int, default=200_000)
    ap.add_argument("--optimizer", choices=("exact", "newton"), default="exact")
    ap.add_argument(
        "--gc-freeze",
        action="store_true",
        help="gc.freeze() and disable the collector while timing, as the service does",
    )
    args = ap.parse_args()
    cfg = quiet_controller_config()
    cfg = dataclasses.replace(
        cfg, pole_shift=dataclasses.replace(cfg.pole_shift, optimizer=args.optimizer)
    )
    ctl = Controller(cfg)
    plant = ArmaPlant(PSS_A, PSS_B, noise=1e-3, seed=0)
    y = 0.0
    for t in range(400):  # warm up past WARMUP
        y = plant.step(ctl.step(y).u)
        if t % 100 == 10:
            y = plant.kick(0.05)
    load_before = os.getloadavg()
    times = np.empty(args.steps, dtype=np.int64)
    active = 0
    gc.collect()
    if args.gc_freeze:
        gc.freeze()
        gc.disable()
    pc = time.perf_counter_ns
    for t in range(args.steps):
        t0 = pc()
        r = ctl.step(y)
        times[t] = pc() - t0
        active += r.state is ControllerState.ACTIVE
        y = plant.step(r.u)
        if t % 100 == 10:
            y = plant.kick(0.05)
    load_after = os.getloadavg()
    us = times / 1000.0
    p50, p99, p999 = np.percentile(us, [50, 99, 99.9])
    print(
        f"machine: {platform.machine()} {platform.processor() or ''} "
        f"python {platform.python_version()} numpy {np.__version__}"
    )
    print(
        f"optimizer={args.optimizer} steps={args.steps} gc_freeze={args.gc_freeze} "
        f"active={active / args.steps:.1%}"
    )
    print(
        f"Controller.step: p50 {p50:.1f} µs  p99 {p99:.1f} µs  "
        f"p99.9 {p999:.1f} µs  max {us.max():.1f} µs"
    )
    print(f"share of a 50 ms period at p99: {p99 / 50_000:.3%}")
    print(
        "load average (1, 5, 15 min) before / after: "
        + " ".join(f"{v:.2f}" for v in load_before)
        + " / "
        + " ".join(f"{v:.2f}" for v in load_after)
    )


if __name__ == "__main__":
    main()

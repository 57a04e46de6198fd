"""Per-step time of Controller.step() in APSS mode (ACTIVE), p50/p99/p99.9/max.

Usage: python benchmarks/step_time.py [--steps N] [--optimizer exact|newton] [--order 3..6]

The controller runs in closed loop on the PSS-like ARMA plant of sim_hil/studies/quiet.py
with noise 1e-3 and an output kick every 5 s, so the identifier and the pole shift do real
work every step. Only Controller.step() is timed (time.perf_counter_ns around the call).
``--order`` n > 3 runs the numpy order-n identifier and pole shift on the same plant.

Anchor, measured in the same run and interleaved with the steps: a fixed plain-Python
workload (:func:`anchor`: 100 multiply-adds and a 3×3 matrix-vector product in floats,
about the arithmetic of one RLS update) timed the same way. The ratios step/anchor at p50
and p99 carry over between machines; the absolute figures do not.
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


def anchor(x: float) -> float:
    """The fixed reference workload (module docstring); returns a value so it is not elided."""
    acc = 0.0
    for k in range(100):
        acc = acc * 0.999 + x * k
    m = ((1.0, 0.1, 0.2), (0.3, 1.0, 0.4), (0.5, 0.6, 1.0))
    v = (acc, x, 1.0)
    return sum(r[0] * v[0] + r[1] * v[1] + r[2] * v[2] for r in m)


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--steps", type=int, default=200_000)
    ap.add_argument("--optimizer", choices=("exact", "newton"), default="exact")
    ap.add_argument("--order", type=int, choices=(3, 4, 5, 6), default=3, help="ARMA order")
    ap.add_argument(
        "--gc-freeze",
        action="store_true",
        help="gc.freeze() and disable the collector while timing, as the service does",
    )
    args = ap.parse_args()
    cfg = quiet_controller_config()
    cfg = dataclasses.replace(
        cfg,
        pole_shift=dataclasses.replace(cfg.pole_shift, optimizer=args.optimizer),
        identifier=dataclasses.replace(
            cfg.identifier,
            order=args.order,
            b0=(cfg.identifier.b_init[0],) + (0.0,) * (args.order - 1),
        ),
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
    anchors = np.empty(args.steps, dtype=np.int64)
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
        t0 = pc()
        anchor(y)
        anchors[t] = pc() - t0
        y = plant.step(r.u)
        if t % 100 == 10:
            y = plant.kick(0.05)
    load_after = os.getloadavg()
    us = times / 1000.0
    p50, p99, p999 = np.percentile(us, [50, 99, 99.9])
    a50, a99 = np.percentile(anchors / 1000.0, [50, 99])
    print(
        f"machine: {platform.machine()} {platform.processor() or ''} "
        f"python {platform.python_version()} numpy {np.__version__}"
    )
    print(
        f"order={args.order} optimizer={args.optimizer} steps={args.steps} "
        f"gc_freeze={args.gc_freeze} "
        f"active={active / args.steps:.1%}"
    )
    print(
        f"Controller.step: p50 {p50:.1f} µs  p99 {p99:.1f} µs  "
        f"p99.9 {p999:.1f} µs  max {us.max():.1f} µs"
    )
    print(
        f"anchor: p50 {a50:.2f} µs  p99 {a99:.2f} µs;  step / anchor: p50 {p50 / a50:.1f}×  "
        f"p99 {p99 / a99:.1f}×"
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

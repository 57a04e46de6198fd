"""Per-step time of Controller.step() in APSS mode (ACTIVE), p50/p99/p99.9/max.

Usage: python benchmarks/step_time.py [--steps N] [--optimizer exact|newton] [--order 3..6]
       [--gc-freeze] [--no-c] [--supervisor]

The controller runs in closed loop on the PSS-like ARMA plant of sim_hil/studies/quiet.py
with noise 1e-3 and an output kick every 5 s, so the identifier and the pole shift do real
work every step. Only Controller.step() is timed (time.perf_counter_ns around the call).
``--order`` n > 3 runs the numpy order-n identifier and pole shift on the same plant.

Anchor, measured in the same run and interleaved with the steps: a fixed plain-Python
workload (:func:`anchor`: 100 multiply-adds and a 3×3 matrix-vector product in floats,
about the arithmetic of one RLS update) timed the same way. The ratios step/anchor at p50
and p99 carry over between machines; the absolute figures do not.

C anchor (issue 13: "Controller step p99 ≤ 20× the C anchor step in the same run"):
benchmarks/anchors/controller_step.c, a plain-C99 port of the order-3 APSS step (identifier,
pole shift with the configured criterion, guard and optimiser 'exact', CPSS, state machine;
what it leaves out is listed at its top), driven by benchmarks/anchors/c_controller.py:
compiled at run time with ``cc -std=c99 -O2 -ffp-contract=off`` into a temporary directory,
loaded with ctypes, configured from the same ControllerConfig. It is stepped on the same
measurements as the Python controller, warm-up included, and timed in the same loop right
after the Python step and the anchor, inside C (clock_gettime around the step, without the
ctypes call; that call's own cost is printed beside it). The script prints the C p50/p99,
the ratios Python / C at p50 and p99, and the largest |u_Python − u_C| of the run (the port
agrees bit for bit here, tests/benchmarks/test_c_controller_anchor.py). Order 3 with
``--optimizer exact`` only; skipped, with a note, otherwise, without a C compiler or with
--no-c.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
import importlib.util
import os
import platform
import sys
import time
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
from machine import cpu_model  # benchmarks/machine.py

from firmware_py.config import ControllerConfig, SupervisorConfig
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


def _c_driver() -> ModuleType:
    """benchmarks/anchors/c_controller.py, loaded by path (benchmarks/ is no package)."""
    name = "fln_apss_c_anchor"
    if name not in sys.modules:
        path = Path(__file__).resolve().parent / "anchors" / "c_controller.py"
        spec = importlib.util.spec_from_file_location(name, path)
        assert spec is not None and spec.loader is not None
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
    return sys.modules[name]


def _c_port(cfg: ControllerConfig, args: argparse.Namespace) -> tuple[Any, str]:
    """The C port for ``cfg`` (a ``CController``, or None) and a note on it."""
    if args.no_c:
        return None, "off (--no-c)"
    if args.order != 3 or args.optimizer != "exact":
        return None, "not run: the C port is the order-3 path with optimizer 'exact'"
    drv = _c_driver()
    cc = drv.find_compiler()
    if cc is None:
        return None, "not run: no C compiler ($CC, cc, gcc or clang)"
    try:
        port = drv.CController(cfg, cc)
    except (RuntimeError, ValueError) as exc:
        return None, f"not run: {exc}"
    return port, f"{drv.compiler_version(cc)}, {' '.join(drv.CFLAGS)}"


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
    ap.add_argument(
        "--no-c",
        action="store_true",
        help="do not build and time the C anchor (benchmarks/anchors/controller_step.c)",
    )
    ap.add_argument(
        "--supervisor",
        action="store_true",
        help="with config.supervisor on, as in the studies (off by default on the board; "
        "the C port has none: it costs the Python step only)",
    )
    args = ap.parse_args()
    cfg = quiet_controller_config()
    if args.supervisor:
        cfg = dataclasses.replace(cfg, supervisor=SupervisorConfig(enabled=True))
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
    cport, c_note = _c_port(cfg, args)
    c_step = None if cport is None else cport.step  # untimed (warm-up)
    c_timed = None if cport is None else cport.step_timed  # returns its ns
    plant = ArmaPlant(PSS_A, PSS_B, noise=1e-3, seed=0)
    y = 0.0
    for t in range(400):  # warm up past WARMUP
        if c_step is not None:
            c_step(y)  # the same measurements from the start: the same state
        y = plant.step(ctl.step(y).u)
        if t % 100 == 10:
            y = plant.kick(0.05)
    load_before = os.getloadavg()
    times = np.empty(args.steps, dtype=np.int64)
    anchors = np.empty(args.steps, dtype=np.int64)
    c_times = np.zeros(args.steps, dtype=np.int64)
    c_calls = np.zeros(args.steps, dtype=np.int64)
    u_py = np.empty(args.steps)
    u_c = np.full(args.steps, np.nan)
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
        if c_timed is not None:  # the C port on the same y, timed inside C
            t0 = pc()
            c_times[t] = c_timed(y)
            c_calls[t] = pc() - t0
            u_c[t] = cport.u
        u_py[t] = r.u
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
    print(f"cpu: {cpu_model()}")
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
    if c_timed is not None:
        c50, c99 = np.percentile(c_times / 1000.0, [50, 99])
        k50, k99 = np.percentile(c_calls / 1000.0, [50, 99])
        du = float(np.max(np.abs(u_py - u_c)))
        print(f"C anchor: {c_note}")
        print(
            f"C step (timed in C): p50 {c50:.3f} µs  p99 {c99:.3f} µs;  Python / C: "
            f"p50 {p50 / c50:.1f}×  p99 {p99 / c99:.1f}×  (issue 13: p99 ≤ 20×: "
            f"{'met' if p99 <= 20.0 * c99 else 'not met'})"
        )
        print(
            f"C step called from Python (ctypes, perf_counter_ns around it): p50 {k50:.2f} µs  "
            f"p99 {k99:.2f} µs;  max |u_Python − u_C| over the run: {du:.3g}"
        )
    else:
        print(f"C anchor: {c_note}")
    print(f"share of a 50 ms period at p99: {p99 / 50_000:.3%}")
    print(
        "load average (1, 5, 15 min) before / after: "
        + " ".join(f"{v:.2f}" for v in load_before)
        + " / "
        + " ".join(f"{v:.2f}" for v in load_after)
    )


if __name__ == "__main__":
    main()

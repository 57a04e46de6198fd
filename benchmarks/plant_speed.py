"""Real-time factor of the plant models, against anchors measured in the same run.

Usage: python benchmarks/plant_speed.py [--repeat N] [--no-c]

Workloads (formerly the speed tests of tests/sim_hil; targets from issue 3):

- smib: the single-machine plant with the thesis PSS1A, 30 s at 20 Hz sampling, +0.05 pu
  torque at 1 s and back at 6 s; target ≥ 50× real time;
- five-machine: the five-machine plant with CPSS on G1-G3, 15 s, fault at 1 s, line opened
  at 1.05 s and reclosed at 11 s; target ≥ 10× real time.

Anchor: a fixed NumPy/Python workload of the same kind (an RK4 integration of a 7-state
linear system, 20 000 steps of 2.5 ms) timed in the same run. A busy or slower machine
slows both, so ``wall / anchor`` compares runs across machines and loads; the real-time
factor is what the targets are stated in. Best of N for each.

C anchor (issue 13: "single-machine plant ≤ 10× a C port of the same RK4 step in the same
run"): benchmarks/anchors/smib_rk4.c, a plain-C99 port of the single-machine plant's
right-hand side and RK4 step (bit-identical to the Python plant,
tests/benchmarks/test_c_anchor.py), compiled at run time with ``cc -O2`` into a temporary
directory and loaded with ctypes; its parameters come from a constructed SmibPlant. It runs
the smib workload's RK4 steps (the same count, step and torque events) in three calls, 50
times over in each timed sample (``C_REPEATS``); the script prints whether its final state
equals the Python run's, the time per RK4 step of each and the ratio Python / C. The Python
figure is the smib workload's wall time over its RK4 steps, so it also carries the plant's
construction and the outputs computed at each 50 ms sample (one extra right-hand side per 20
steps). Skipped, with a note, if there is no C compiler or with --no-c.
"""

from __future__ import annotations

import argparse
import ctypes
import math
import os
import platform
import sys
import tempfile
import time
from collections.abc import Callable
from datetime import UTC, datetime
from functools import partial
from pathlib import Path

import numpy as np
from machine import cpu_model  # benchmarks/machine.py

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "anchors"))
import c_anchor  # benchmarks/anchors/c_anchor.py

from sim_hil.blocks import FloatArray
from sim_hil.models.multimachine import (
    CPSS_LARGE,
    CPSS_SMALL,
    THESIS_MULTIMACHINE,
    MultiMachinePlant,
)
from sim_hil.models.operating_point import THESIS_OPERATING_POINTS
from sim_hil.models.pss.pss1a import THESIS_PSS1A
from sim_hil.models.smib import SmibParams, SmibPlant

DT = 0.05
SMIB_SECONDS = 30.0
SMIB_EVENTS = {1.0: 0.05, 6.0: -0.05}
"""The smib workload's torque steps: time (s) → ΔT_m (pu)."""
C_REPEATS = 50
"""The C anchor's timed sample runs the smib workload this many times (from the same initial
state), so that it lasts about as long as one Python sample (~0.2 s against ~0.5 s): a
short sample on a shared machine is either hit by another job or not, a long one averages."""


def anchor() -> None:
    """RK4 on dx/dt = A x, 7 states, 20 000 steps of 2.5 ms (the plant's kind of work)."""
    rng = np.random.default_rng(0)
    a = -np.eye(7) + 0.1 * rng.standard_normal((7, 7))
    x = np.ones(7)
    h = 0.0025
    for _ in range(20_000):
        k1 = a @ x
        k2 = a @ (x + 0.5 * h * k1)
        k3 = a @ (x + 0.5 * h * k2)
        k4 = a @ (x + h * k3)
        x = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)


def smib_plant() -> SmibPlant:
    return SmibPlant(SmibParams(pss=THESIS_PSS1A), THESIS_OPERATING_POINTS["normal-load"])


FINAL: dict[str, FloatArray] = {}
"""The state at the end of the last smib run (the C anchor's is compared with it)."""


def smib() -> None:
    p = smib_plant()
    events = {t: partial(p.step_torque, d) for t, d in SMIB_EVENTS.items()}
    for k in range(round(SMIB_SECONDS / DT)):
        t = round(k * DT, 9)
        if t in events:
            events[t]()
        p.step(DT, 0.0)
    FINAL["smib"] = p.x


def smib_segments(max_step: float) -> tuple[list[tuple[int, float]], float, int]:
    """The smib workload as RK4 steps: ``([(steps, ΔT_m before them)], h, total steps)``."""
    n, h = c_anchor.substeps(DT, max_step)
    samples = round(SMIB_SECONDS / DT)
    starts = sorted(round(t / DT) for t in SMIB_EVENTS)
    bounds = [0, *starts, samples]
    deltas = [0.0, *(SMIB_EVENTS[t] for t in sorted(SMIB_EVENTS))]
    segments = [(n * (b - a), d) for a, b, d in zip(bounds[:-1], bounds[1:], deltas, strict=True)]
    return segments, h, n * samples


def smib_c(lib: ctypes.CDLL) -> tuple[Callable[[], None], c_anchor.SmibAnchor]:
    """The smib workload's RK4 steps in the C port (plant built, C parameters read, outside);
    the run, and the anchor whose state it advances."""
    plant = smib_plant()
    x0 = plant.x
    segments, h, _ = smib_segments(plant.params.max_step)
    anchor = c_anchor.SmibAnchor(lib, plant)
    tm0 = plant.Tm
    pars = []
    for _, d in segments:
        plant.Tm += d
        pars.append(anchor.parameters())
    plant.Tm = tm0

    def run() -> None:
        for _ in range(C_REPEATS):
            anchor.x[:] = x0
            for (steps, _), par in zip(segments, pars, strict=True):
                anchor.run(steps, h, 0.0, par)

    return run, anchor


def five_machine() -> None:
    p = MultiMachinePlant(
        THESIS_MULTIMACHINE.with_cpss(G1=CPSS_LARGE, G2=CPSS_LARGE, G3=CPSS_SMALL)
    )
    events: dict[float, Callable[[], None]] = {
        1.0: p.apply_fault,
        1.05: p.open_line,
        11.0: p.reclose_line,
    }
    for k in range(round(15.0 / DT)):
        t = round(k * DT, 9)
        if t in events:
            events[t]()
        p.step(DT)


def best(fn: Callable[[], None], repeat: int) -> float:
    out = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        out = min(out, time.perf_counter() - t0)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--repeat", type=int, default=3, help="best of N (default 3)")
    ap.add_argument("--no-c", action="store_true", help="skip the C anchor (no compiler needed)")
    args = ap.parse_args()
    print(
        f"{datetime.now(UTC):%Y-%m-%d %H:%M} UTC; {cpu_model()}; {os.cpu_count()} CPUs; "
        f"python {platform.python_version()}; load average {os.getloadavg()[0]:.2f}"
    )
    a = best(anchor, args.repeat)
    print(f"anchor (RK4, 7 states, 20 000 steps): {a:.3f} s")
    walls: dict[str, float] = {}
    for name, fn, sim_s, target in (
        ("smib", smib, SMIB_SECONDS, 50.0),
        ("five-machine", five_machine, 15.0, 10.0),
    ):
        walls[name] = wall = best(fn, args.repeat)
        factor = sim_s / wall
        verdict = "met" if factor >= target else "MISSED"
        print(
            f"{name:13s} {sim_s:4.0f} s simulated in {wall:.3f} s wall: {factor:5.0f}x real "
            f"time (target >= {target:.0f}x: {verdict}); wall / anchor = {wall / a:.2f}"
        )
    c_ratio(walls["smib"], args)


def c_ratio(smib_wall: float, args: argparse.Namespace) -> None:
    """The smib workload per RK4 step, against the C port's, and the ratio (issue 13)."""
    _, _, steps = smib_segments(smib_plant().params.max_step)
    py_step = smib_wall / steps
    if args.no_c or c_anchor.compiler() is None:
        why = "--no-c" if args.no_c else "no C compiler (cc or $CC)"
        print(f"C anchor skipped ({why}); smib per RK4 step: {py_step * 1e6:.2f} us")
        return
    with tempfile.TemporaryDirectory(prefix="plant_speed_c_") as tmp:
        lib = c_anchor.build("smib_rk4", Path(tmp))
        run, c_port = smib_c(lib)
        c_wall = best(run, args.repeat)
    c_step = c_wall / (steps * C_REPEATS)
    py_x = FINAL["smib"]
    diff = float(np.max(np.abs(c_port.x - py_x) / np.maximum(np.abs(py_x), 1e-300)))
    same = "bit-identical" if np.array_equal(c_port.x, py_x) else f"max rel. diff {diff:.1e}"
    print(f"C port's state at {SMIB_SECONDS:.0f} s against the Python run's: {same}")
    print(
        f"smib per RK4 step ({steps} steps; C: x{C_REPEATS}): python {py_step * 1e6:.2f} us, "
        f"C port (cc -O2) {c_step * 1e6:.3f} us: python / C = "
        f"{py_step / c_step:.0f}x (issue 13 target <= 10x: "
        f"{'met' if py_step / c_step <= 10.0 else 'MISSED'})"
    )


if __name__ == "__main__":
    main()

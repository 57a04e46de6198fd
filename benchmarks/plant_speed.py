"""Real-time factor of the plant models, against an anchor measured in the same run.

Usage: python benchmarks/plant_speed.py [--repeat N]

Workloads (formerly the speed tests of tests/sim_hil; targets from issue 3):

- smib: the single-machine plant with the thesis PSS1A, 30 s at 20 Hz sampling, +0.05 pu
  torque at 1 s and back at 6 s; target ≥ 50× real time;
- five-machine: the five-machine plant with CPSS on G1-G3, 15 s, fault at 1 s, line opened
  at 1.05 s and reclosed at 11 s; target ≥ 10× real time.

Anchor: a fixed NumPy/Python workload of the same kind (an RK4 integration of a 7-state
linear system, 20 000 steps of 2.5 ms) timed in the same run. A busy or slower machine
slows both, so ``wall / anchor`` compares runs across machines and loads; the real-time
factor is what the targets are stated in. Best of N for each.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import time
from collections.abc import Callable
from datetime import UTC, datetime
from functools import partial

import numpy as np
from machine import cpu_model  # benchmarks/machine.py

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


def smib() -> None:
    p = SmibPlant(SmibParams(pss=THESIS_PSS1A), THESIS_OPERATING_POINTS["normal-load"])
    events = {1.0: partial(p.step_torque, 0.05), 6.0: partial(p.step_torque, -0.05)}
    for k in range(round(30.0 / DT)):
        t = round(k * DT, 9)
        if t in events:
            events[t]()
        p.step(DT, 0.0)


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
    args = ap.parse_args()
    print(
        f"{datetime.now(UTC):%Y-%m-%d %H:%M} UTC; {cpu_model()}; {os.cpu_count()} CPUs; "
        f"python {platform.python_version()}; load average {os.getloadavg()[0]:.2f}"
    )
    a = best(anchor, args.repeat)
    print(f"anchor (RK4, 7 states, 20 000 steps): {a:.3f} s")
    for name, fn, sim_s, target in (
        ("smib", smib, 30.0, 50.0),
        ("five-machine", five_machine, 15.0, 10.0),
    ):
        wall = best(fn, args.repeat)
        factor = sim_s / wall
        verdict = "met" if factor >= target else "MISSED"
        print(
            f"{name:13s} {sim_s:4.0f} s simulated in {wall:.3f} s wall: {factor:5.0f}x real "
            f"time (target >= {target:.0f}x: {verdict}); wall / anchor = {wall / a:.2f}"
        )


if __name__ == "__main__":
    main()

"""Real-time factor of the plant models, against anchors measured in the same run.

Usage: python benchmarks/plant_speed.py [--repeat N] [--no-c]

Both plants run compiled (``sim_hil.jit``: their right-hand sides and RK4 compiled by
numba from the models' own source) when numba is installed, and interpreted otherwise;
with numba the script times both, "smib" / "five-machine" (compiled) and
"smib-interpreted" / "five-machine-interpreted".

Workloads (formerly the speed tests of tests/sim_hil; targets from issue 3):

- smib: the single-machine plant with the thesis PSS1A, 30 s at 20 Hz sampling, +0.05 pu
  torque at 1 s and back at 6 s; target ≥ 50× real time;
- five-machine: the five-machine plant with CPSS on G1-G3, 15 s, fault at 1 s, line opened
  at 1.05 s and reclosed at 11 s; target ≥ 10× real time.

Anchor: a fixed NumPy/Python workload of the same kind (an RK4 integration of a 7-state
linear system, 20 000 steps of 2.5 ms) timed in the same run. A busy or slower machine
slows both, so ``wall / anchor`` compares runs across machines and loads; the real-time
factor is what the targets are stated in. Best of N for each.

C anchors (issue 13: "single-machine plant ≤ 10× a C port of the same RK4 step in the same
run, five machines likewise"): benchmarks/anchors/smib_rk4.c and multimachine_rk4.c,
plain-C99 ports of each plant's right-hand side and RK4 step (checked against the Python
plants by tests/benchmarks/test_c_anchor.py: the single machine bit-identical, the five
machines to ~1e-13), compiled at run time with ``cc -O2`` into a temporary directory and
loaded with ctypes; their parameters come from constructed plants. Each runs its workload's
RK4 steps (the same count, step and events, one call per stretch between events),
``C_REPEATS`` = 50 times over in each timed sample. Per workload the script prints the
time per RK4 step of the Python workload and of the C port, the ratio Python / C, and
whether the C port's final state equals the Python run's. The Python figure is the
workload's wall time over its RK4 steps, so it also carries the plant's construction and
the outputs computed at each 50 ms sample; the figure without the construction (timed
separately, best of N) is printed beside it. Skipped, with a note, if there is no C compiler
or with --no-c.
"""

from __future__ import annotations

import argparse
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

from sim_hil import jit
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
FIVE_MACHINE_SECONDS = 15.0
C_REPEATS = 50
"""A C anchor's timed sample runs its workload this many times (from the same initial state),
so that it lasts about as long as one Python sample (~0.1-0.2 s against ~0.5-0.8 s): a short
sample on a shared machine is either hit by another job or not, a long one averages."""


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


def smib_plant(compiled: bool | None = None) -> SmibPlant:
    return SmibPlant(
        SmibParams(pss=THESIS_PSS1A), THESIS_OPERATING_POINTS["normal-load"], compiled=compiled
    )


def smib_events(p: SmibPlant) -> dict[float, Callable[[], None]]:
    return {1.0: partial(p.step_torque, 0.05), 6.0: partial(p.step_torque, -0.05)}


def five_machine_plant(compiled: bool | None = None) -> MultiMachinePlant:
    return MultiMachinePlant(
        THESIS_MULTIMACHINE.with_cpss(G1=CPSS_LARGE, G2=CPSS_LARGE, G3=CPSS_SMALL),
        compiled=compiled,
    )


def five_machine_events(p: MultiMachinePlant) -> dict[float, Callable[[], None]]:
    return {1.0: p.apply_fault, 1.05: p.open_line, 11.0: p.reclose_line}


FINAL: dict[str, FloatArray] = {}
"""The state at the end of each workload's last run (its C anchor's is compared with it)."""


def smib(compiled: bool | None = None) -> None:
    p = smib_plant(compiled)
    events = smib_events(p)
    for k in range(round(SMIB_SECONDS / DT)):
        t = round(k * DT, 9)
        if t in events:
            events[t]()
        p.step(DT, 0.0)
    FINAL["smib-interpreted" if compiled is False else "smib"] = p.x


def five_machine(compiled: bool | None = None) -> None:
    p = five_machine_plant(compiled)
    events = five_machine_events(p)
    for k in range(round(FIVE_MACHINE_SECONDS / DT)):
        t = round(k * DT, 9)
        if t in events:
            events[t]()
        p.step(DT)
    FINAL["five-machine-interpreted" if compiled is False else "five-machine"] = p.x


Anchor = c_anchor.SmibAnchor | c_anchor.MultiMachineAnchor


def c_workload(
    c_port: Anchor, events: dict[float, Callable[[], None]], seconds: float
) -> tuple[Callable[[], None], int]:
    """A workload's RK4 steps in its C port: the timed run and the number of RK4 steps.

    The events are applied to the port's plant here, before the timing, and the parameter
    array of each stretch between events is read then; the run is ``C_REPEATS`` times the
    stretches from the plant's initial state.
    """
    x0 = c_port.x.copy()
    n, h = c_anchor.substeps(DT, c_port.plant.params.max_step)
    stretches: list[tuple[int, FloatArray]] = []
    for k in range(round(seconds / DT)):
        t = round(k * DT, 9)
        if t in events:
            events[t]()
        if k == 0 or t in events:
            stretches.append((0, c_port.parameters()))
        stretches[-1] = (stretches[-1][0] + n, stretches[-1][1])

    def run() -> None:
        for _ in range(C_REPEATS):
            c_port.x[:] = x0
            for steps, par in stretches:
                c_port.run(steps, h, par)

    return run, sum(steps for steps, _ in stretches)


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
    print(
        "plants: "
        + ("compiled (sim_hil.jit, numba)" if jit.available() else f"interpreted ({jit.why_not()})")
    )
    workloads: list[tuple[str, Callable[[], None], float, float]] = [
        ("smib", smib, SMIB_SECONDS, 50.0)
    ]
    if jit.available():
        workloads.append(("smib-interpreted", partial(smib, False), SMIB_SECONDS, 50.0))
    workloads.append(("five-machine", five_machine, FIVE_MACHINE_SECONDS, 10.0))
    if jit.available():
        workloads.append(
            ("five-machine-interpreted", partial(five_machine, False), FIVE_MACHINE_SECONDS, 10.0)
        )
    for name, fn, sim_s, target in workloads:
        walls[name] = wall = best(fn, args.repeat)
        factor = sim_s / wall
        verdict = "met" if factor >= target else "MISSED"
        print(
            f"{name:24s} {sim_s:4.0f} s simulated in {wall:.3f} s wall: {factor:5.0f}x real "
            f"time (target >= {target:.0f}x: {verdict}); wall / anchor = {wall / a:.2f}"
        )
    c_ratio(walls, args)


def _discard(fn: Callable[[], object]) -> None:
    fn()


def c_ratio(walls: dict[str, float], args: argparse.Namespace) -> None:
    """Each workload per RK4 step, against its C port's, and the ratio (issue 13)."""
    if args.no_c or c_anchor.compiler() is None:
        why = "--no-c" if args.no_c else "no C compiler (cc or $CC)"
        print(f"C anchors skipped ({why})")
        return
    with tempfile.TemporaryDirectory(prefix="plant_speed_c_") as tmp:
        smib_lib = c_anchor.build("smib_rk4", Path(tmp))
        mm_lib = c_anchor.build("multimachine_rk4", Path(tmp))
        sp, mp = smib_plant(), five_machine_plant()
        smib_port = c_anchor.SmibAnchor(smib_lib, sp)
        mm_port = c_anchor.MultiMachineAnchor(mm_lib, mp)
        smib_c = c_workload(smib_port, smib_events(sp), SMIB_SECONDS)
        mm_c = c_workload(mm_port, five_machine_events(mp), FIVE_MACHINE_SECONDS)
        cases: list[tuple[str, Anchor, Callable[[], object], Callable[[], None], int]] = [
            ("smib", smib_port, smib_plant, *smib_c),
            ("five-machine", mm_port, five_machine_plant, *mm_c),
        ]
        if "smib-interpreted" in walls:
            cases.insert(1, ("smib-interpreted", smib_port, partial(smib_plant, False), *smib_c))
        if "five-machine-interpreted" in walls:
            cases.append(
                ("five-machine-interpreted", mm_port, partial(five_machine_plant, False), *mm_c)
            )
        for name, c_port, build_plant, run, steps in cases:
            c_step = best(run, args.repeat) / (steps * C_REPEATS)
            py_step = walls[name] / steps
            setup = best(partial(_discard, build_plant), args.repeat) / steps
            py_x = FINAL[name]
            if np.array_equal(c_port.x, py_x):
                same = "bit-identical"
            else:
                scale = np.maximum(np.abs(py_x), 1e-300)
                same = f"max rel. diff {float(np.max(np.abs(c_port.x - py_x) / scale)):.1e}"
            ratio = py_step / c_step
            print(
                f"{name:24s} per RK4 step ({steps} steps): python {py_step * 1e6:.2f} us "
                f"({(py_step - setup) * 1e6:.2f} without building the plant), C port "
                f"{c_step * 1e6:.3f} us (cc -O2, x{C_REPEATS} per sample)\n"
                f"{'':24s} python / C = {ratio:.0f}x (issue 13 target <= 10x: "
                f"{'met' if ratio <= 10.0 else 'MISSED'}); the C port's final state against "
                f"python's: {same}"
            )


if __name__ == "__main__":
    main()

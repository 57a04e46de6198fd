"""Wake-up latency, execution time and missed cycles of the controller service loop.

Usage:
  python benchmarks/loop_latency.py [--rate HZ] [--seconds S] [--stress] [--bare]
                                    [--relative-sleep] [--fifo PRIO] [--cpu N]
                                    [--mlockall] [--gc-freeze] [--idle-latency US]
                                    [--json PATH]

Default: the full ControllerService at 20 Hz for 60 s on an in-process python-can
``virtual`` bus. A plant frame (PSS_INPUT) is sent just before each sleep from the same
thread (no thread in the process), so every cycle drains, decodes and E2E-checks a frame,
steps the controller, and encodes and sends AVR_PSS_CMD (and PSS_STATUS at 1 Hz).
``--stress``: 1 kHz for 60 s (unless --rate/--seconds say otherwise). ``--bare``: only the
clock loop (sleep until the deadline, record), to separate the OS from the service.
``--relative-sleep``: time.sleep instead of clock_nanosleep(TIMER_ABSTIME), for comparison.
The real-time options apply the service's real-time setup; a refused step prints a warning
and the run goes on without it.

Prints wake-up latency, execution time and the frame-read → command-sent latency (from
reading the sample used off the bus to the return of the AVR_PSS_CMD send) (p50/p99/p99.9/
max, µs), overruns, missed cycles, the CPU use of the process (user + system time over wall
time) and the hypervisor's steal time over the run (``/proc/stat``; of the pinned CPUs with
``--cpu``): a stall of the virtual CPU that no guest setting prevents shows up there.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import platform
import resource
import sys
import time
from pathlib import Path
from typing import Any

import can

from firmware_py.service.clock import MonotonicClock
from firmware_py.service.config import RealtimeConfig, service_config_from_mapping
from firmware_py.service.loop import ControllerService
from firmware_py.service.rtsetup import apply_realtime
from firmware_py.service.sdnotify import SdNotifier
from firmware_py.service.stats import DeadlineStats
from protocol.codec import default_codec
from protocol.e2e import SequenceCounter
from protocol.frames import PssInput


class PlantClock(MonotonicClock):
    """The real clock; after each wake-up, one PSS_INPUT frame from the 'plant' bus."""

    def __init__(self, plant: can.BusABC, rate_hz: float, relative: bool) -> None:
        super().__init__(use_clock_nanosleep=not relative)
        self.plant = plant
        self.codec = default_codec()
        self.counter = SequenceCounter()
        self.k = 0
        self.commands = 0
        self.echo = 0
        self.w = 2 * math.pi / rate_hz  # a 1 Hz oscillation in Δω

    def sleep_until(self, deadline_ns: int) -> None:
        # The plant's work happens in the slack before the deadline, so that it is part of
        # neither the wake-up latency nor the execution time: read the commands, then send
        # the sample the loop will find when it wakes.
        while (msg := self.plant.recv(timeout=0)) is not None:
            self.commands += 1
            if msg.arbitration_id == 0x111:  # AVR_PSS_CMD of unit 1: echo its counter
                self.echo = msg.data[1] & 0x0F  # (CmdEcho, pss.dbc 1.1)
        value = PssInput(0.0, 5e-4 * math.sin(self.w * self.k), 1.0, self.echo)
        self.k += 1
        self.plant.send(self.codec.encode(value, unit=1, counter=self.counter.next()))
        super().sleep_until(deadline_ns)


def _steal_ms(cpus: list[int] | None) -> float:
    """Steal time (the hypervisor ran something else on our virtual CPUs), ms since boot;
    the pinned CPUs' when given, else all CPUs'. NaN where /proc/stat has no steal column."""
    try:
        with open("/proc/stat", encoding="ascii") as f:
            rows = [line.split() for line in f if line.startswith("cpu")]
    except OSError:
        return math.nan
    names = {f"cpu{c}" for c in cpus} if cpus else {"cpu"}
    ticks = sum(int(r[8]) for r in rows if r[0] in names and len(r) > 8)
    return 1e3 * ticks / os.sysconf("SC_CLK_TCK")


def _bare(rate_hz: float, seconds: float, relative: bool) -> DeadlineStats:
    clock = MonotonicClock(use_clock_nanosleep=not relative)
    period = round(1e9 / rate_hz)
    n = round(rate_hz * seconds)
    stats = DeadlineStats(period, window=n)
    t0 = clock.now_ns()
    slot = 1
    for _ in range(n):
        deadline = t0 + slot * period
        clock.sleep_until(deadline)
        wake = clock.now_ns()
        end = clock.now_ns()
        overrun = end > deadline + period
        nxt = -((t0 - end) // period) if overrun else slot + 1
        stats.record(wake - deadline, end - wake, overrun, nxt - slot - 1)
        slot = nxt
    return stats


def _service(
    rate_hz: float, seconds: float, relative: bool, telemetry: Any = None
) -> tuple[DeadlineStats, Any]:
    """Run the full ControllerService for ``seconds``; ``telemetry``: a TelemetryPublisher."""
    channel = f"bench-{os.getpid()}-{time.monotonic_ns()}"
    config = service_config_from_mapping(
        {
            "bus": {"interface": "virtual", "channel": channel},
            "rate_hz": rate_hz,
            "realtime": {"gc_freeze": False, "timer_slack": False},
        }
    )
    n = round(rate_hz * seconds)
    ctl_bus = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    plant = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    try:
        svc = ControllerService(
            config,
            ctl_bus,
            clock=PlantClock(plant, rate_hz, relative),
            notifier=SdNotifier({}),
            stats_window=n,
            telemetry=telemetry,
        )
        svc.run(max_cycles=n)
        svc.shutdown()
    finally:
        ctl_bus.shutdown()
        plant.shutdown()
    return svc.stats, svc.report()


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--rate", type=float, help="loop rate, Hz (default 20; 1000 with --stress)")
    ap.add_argument("--seconds", type=float, default=60.0, help="run time, s (default 60)")
    ap.add_argument("--stress", action="store_true", help="1 kHz stress mode")
    ap.add_argument("--bare", action="store_true", help="clock loop only, no service")
    ap.add_argument("--relative-sleep", action="store_true", help="time.sleep instead")
    ap.add_argument("--fifo", type=int, metavar="PRIO", help="SCHED_FIFO priority")
    ap.add_argument("--cpu", type=int, action="append", metavar="N", help="pin to CPU N")
    ap.add_argument("--mlockall", action="store_true")
    ap.add_argument("--gc-freeze", action="store_true")
    ap.add_argument(
        "--idle-latency",
        type=int,
        metavar="US",
        help="PM QoS idle exit-latency limit, µs (0: poll); per --cpu CPU, else all CPUs",
    )
    ap.add_argument("--json", metavar="PATH", help="write the results as JSON")
    args = ap.parse_args()
    rate = args.rate if args.rate is not None else (1000.0 if args.stress else 20.0)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(message)s")
    rt = RealtimeConfig(
        sched_fifo_priority=args.fifo,
        cpu_affinity=tuple(args.cpu or ()),
        mlockall=args.mlockall,
        gc_freeze=args.gc_freeze,
        timer_slack=True,
        idle_latency_us=args.idle_latency,
    )
    rt_report = apply_realtime(rt)
    ru0, wall0 = resource.getrusage(resource.RUSAGE_SELF), time.monotonic()
    steal0 = _steal_ms(args.cpu)
    report: Any = None
    if args.bare:
        stats = _bare(rate, args.seconds, args.relative_sleep)
    else:
        stats, report = _service(rate, args.seconds, args.relative_sleep)
    ru1, wall1 = resource.getrusage(resource.RUSAGE_SELF), time.monotonic()
    steal = _steal_ms(args.cpu) - steal0
    rt_report.release()
    cpu_s = (ru1.ru_utime - ru0.ru_utime) + (ru1.ru_stime - ru0.ru_stime)
    s = stats.summary()
    result = {
        "mode": "bare" if args.bare else "service",
        "rate_hz": rate,
        "seconds": args.seconds,
        "sleep": "time.sleep" if args.relative_sleep else "clock_nanosleep(TIMER_ABSTIME)",
        "realtime": rt_report.steps,
        "machine": f"{platform.node()} {platform.machine()} {os.cpu_count()} CPUs, "
        f"Linux {platform.release()}, Python {platform.python_version()}",
        "deadline": s,
        "cpu_percent": 100.0 * cpu_s / (wall1 - wall0),
        "steal_ms": steal,
    }
    if report is not None:
        result["counters"] = {k: v for k, v in report["counters"].items() if v}
    lat, exe = s["latency_us"], s["exec_us"]
    print(f"{result['mode']} loop at {rate:g} Hz for {args.seconds:g} s, {result['sleep']}")
    print(f"  real-time setup: {rt_report.steps}")
    print(
        f"  wake-up latency µs: p50 {lat['p50']:.1f}  p99 {lat['p99']:.1f}  "
        f"p99.9 {lat['p999']:.1f}  max {lat['max']:.1f}"
    )
    print(
        f"  execution time  µs: p50 {exe['p50']:.1f}  p99 {exe['p99']:.1f}  "
        f"p99.9 {exe['p999']:.1f}  max {exe['max']:.1f}"
    )
    if not args.bare:
        io = s["io_us"]
        print(
            f"  frame read → command sent µs: p50 {io['p50']:.1f}  p99 {io['p99']:.1f}  "
            f"p99.9 {io['p999']:.1f}  max {io['max']:.1f}  ({s['io_count']} samples)"
        )
    print(
        f"  cycles {s['cycles']}  overruns {s['overruns']}  missed {s['missed']} "
        f"({100 * s['missed_fraction']:.3f} %)  CPU {result['cpu_percent']:.1f} %  "
        f"steal {steal:.0f} ms ({'CPUs ' + str(args.cpu) if args.cpu else 'all CPUs'})"
    )
    if report is not None:
        print(f"  counters: {result['counters']}")
    print(f"  machine: {result['machine']}")
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Fleet telemetry through a zenoh router: N units at 20 Hz, one subscriber, loss and latency.

Usage: python benchmarks/fleet.py [--units 20] [--seconds 60] [--rate 20]

A Python session in router mode (standing in for zenohd) listens on 127.0.0.1; one client
session per simulated unit publishes ``pss/fleet/<u>/telemetry/fast`` through
:class:`firmware_py.telemetry.TelemetryPublisher` (the controller's own code path) from a
process of its own; the subscriber (this process) counts, per unit, the samples received,
the gaps in the cycle numbers (loss) and the latency from the publisher's monotonic
timestamp to arrival (one machine, one clock).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import socket
import statistics
import threading
import time
from typing import Any

SCOUT = {"multicast": {"enabled": False}, "gossip": {"enabled": False}}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _publishers(port: int, units: int, seconds: float, rate: float, start: Any) -> None:
    from firmware_py.telemetry import TelemetryPublisher, ZenohSink

    cfg = {"mode": "client", "connect": {"endpoints": [f"tcp/127.0.0.1:{port}"]}, "scouting": SCOUT}
    pubs = [
        TelemetryPublisher(ZenohSink(f"pss/fleet/{u}", cfg), f"pss/fleet/{u}")
        for u in range(1, units + 1)
    ]
    start.wait()
    period = 1.0 / rate
    t0 = time.monotonic()
    k = 0
    while k * period < seconds:
        for u, p in enumerate(pubs, 1):
            p.offer("telemetry/fast", {"unit": u, "cycle": k, "t_ns": time.monotonic_ns()})
            p.flush()
        k += 1
        time.sleep(max(0.0, t0 + k * period - time.monotonic()))
    time.sleep(0.5)
    for p in pubs:
        p.close()


def main() -> None:
    import zenoh

    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--units", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--rate", type=float, default=20.0)
    args = ap.parse_args()
    port = _free_port()
    router = zenoh.open(
        zenoh.Config.from_json5(
            json.dumps(
                {
                    "mode": "router",
                    "listen": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
                    "scouting": SCOUT,
                }
            )
        )
    )
    sub_session = zenoh.open(
        zenoh.Config.from_json5(
            json.dumps(
                {
                    "mode": "client",
                    "connect": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
                    "scouting": SCOUT,
                }
            )
        )
    )
    lock = threading.Lock()
    seen: dict[int, list[int]] = {}
    lat: list[float] = []

    def on_sample(s: Any) -> None:
        now = time.monotonic_ns()
        p = json.loads(s.payload.to_bytes())
        with lock:
            seen.setdefault(p["unit"], []).append(p["cycle"])
            lat.append((now - p["t_ns"]) / 1000.0)

    sub = sub_session.declare_subscriber("pss/fleet/*/telemetry/fast", on_sample)
    ctx = mp.get_context("spawn")
    start = ctx.Event()
    proc = ctx.Process(target=_publishers, args=(port, args.units, args.seconds, args.rate, start))
    proc.start()
    time.sleep(3.0)  # sessions connected, routes declared
    start.set()
    proc.join(args.seconds + 60)
    time.sleep(0.5)
    sub.undeclare()
    sub_session.close()
    router.close()
    expected = int(args.seconds * args.rate)
    lost = {u: expected - len(set(c)) for u, c in seen.items()}
    missing = sorted({k for c in seen.values() for k in set(range(expected)) - set(c)})
    lat.sort()
    print(f"{args.units} units x {args.rate:.0f} Hz x {args.seconds:.0f} s through a router")
    print(
        f"units heard: {len(seen)}; samples {sum(len(c) for c in seen.values())} "
        f"of {expected * args.units}; lost per unit: max {max(lost.values(), default=-1)}; "
        f"missing cycle numbers: {missing[:10]}"
    )
    if lat:
        print(
            f"latency: p50 {lat[len(lat) // 2]:.0f} µs, p99 {lat[int(0.99 * len(lat))]:.0f} µs, "
            f"max {lat[-1]:.0f} µs, mean {statistics.mean(lat):.0f} µs"
        )


if __name__ == "__main__":
    main()

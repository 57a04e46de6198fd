"""Does telemetry touch the control loop? Deadline statistics with and without it, one run.

Usage: python benchmarks/telemetry_isolation.py [--seconds 30] [--rate 20]

Three back-to-back runs of the full ControllerService (virtual bus, one PSS_INPUT per
cycle, as benchmarks/loop_latency.py):

1. ``none``: telemetry off;
2. ``stalled``: zenoh telemetry to a subscriber whose callback sleeps 1 s per sample;
3. ``blocked``: zenoh telemetry as a client of a router that was killed after connecting
   (every put goes nowhere).

Prints wake-up latency and execution time percentiles, overruns and missed cycles of each,
and the publisher's counters (published, dropped, errors).
"""

from __future__ import annotations

import argparse
import json
import socket
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from loop_latency import _service

from firmware_py.telemetry import TelemetryPublisher, ZenohSink

SCOUT = {"multicast": {"enabled": False}, "gossip": {"enabled": False}}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _run(rate: float, seconds: float, telemetry: TelemetryPublisher | None) -> dict[str, Any]:
    stats, _ = _service(rate, seconds, False, telemetry)
    return dict(stats.summary())


def main() -> None:
    import zenoh

    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--rate", type=float, default=20.0)
    args = ap.parse_args()
    results: dict[str, dict[str, Any]] = {}
    results["none"] = _run(args.rate, args.seconds, None)

    port = _free_port()
    peer = {"mode": "peer", "listen": {"endpoints": [f"tcp/127.0.0.1:{port}"]}, "scouting": SCOUT}
    sink = ZenohSink("pss/iso/1", peer)
    viewer = zenoh.open(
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
    sub = viewer.declare_subscriber("pss/iso/1/**", lambda s: time.sleep(1.0))
    time.sleep(0.5)
    pub = TelemetryPublisher(sink, "pss/iso/1")
    results["stalled"] = {**_run(args.rate, args.seconds, pub), "telemetry": vars(pub.counters)}
    sub.undeclare()
    viewer.close()
    pub.close()

    rport = _free_port()
    router = zenoh.open(
        zenoh.Config.from_json5(
            json.dumps(
                {
                    "mode": "router",
                    "listen": {"endpoints": [f"tcp/127.0.0.1:{rport}"]},
                    "scouting": SCOUT,
                }
            )
        )
    )
    client = {
        "mode": "client",
        "connect": {"endpoints": [f"tcp/127.0.0.1:{rport}"]},
        "scouting": SCOUT,
    }
    sink2 = ZenohSink("pss/iso/1", client)
    router.close()  # the router is gone: telemetry has nowhere to go
    time.sleep(0.5)
    pub2 = TelemetryPublisher(sink2, "pss/iso/1")
    results["blocked"] = {**_run(args.rate, args.seconds, pub2), "telemetry": vars(pub2.counters)}
    pub2.close()

    print(f"ControllerService at {args.rate:.0f} Hz, {args.seconds:.0f} s per run")
    for name, r in results.items():
        lat, ex = r["latency_us"], r["exec_us"]
        tel = r.get("telemetry", {})
        print(
            f"{name:8s} wake-up p50/p99/max {lat['p50']:.0f}/{lat['p99']:.0f}/{lat['max']:.0f} µs"
            f"  exec p50/p99/max {ex['p50']:.0f}/{ex['p99']:.0f}/{ex['max']:.0f} µs"
            f"  overruns {r['overruns']} missed {r['missed']}  {tel}"
        )


if __name__ == "__main__":
    main()

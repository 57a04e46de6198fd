"""Latency of the embedded transport and of the controller's frame-in to command-out path.

Usage: python benchmarks/transport_latency.py [--frames N]

1. Hub round trip: two python-can ``socketcand`` clients on a :class:`protocol.hub.SocketcandHub`
   in this process; A sends, B answers, A receives: one-way latency ≈ RTT/2 (both clients
   in one process, so it includes two GIL hand-offs; cross-process it is no worse).
2. Frame in → command out inside the controller: ``pss hil`` writes each controller's
   deadline statistics (``exec_us``: drain, decode, E2E, Controller.step, encode, send) to
   ``controller-G1-report.json``; pass ``--report FILE`` to print them.
"""

from __future__ import annotations

import argparse
import json
import statistics
import threading
import time
from pathlib import Path

import can

from protocol.hub import SocketcandHub


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--frames", type=int, default=2000)
    ap.add_argument("--report", type=Path, help="a controller report JSON from pss hil")
    args = ap.parse_args()
    with SocketcandHub() as hub:
        opts = {"interface": "socketcand", "host": "127.0.0.1", "port": hub.port, "channel": "pss0"}
        a, b = can.Bus(**opts), can.Bus(**opts)
        try:
            while hub.client_count < 2:
                time.sleep(0.01)
            time.sleep(0.1)
            stop = threading.Event()

            def echo() -> None:
                while not stop.is_set():
                    m = b.recv(timeout=0.1)
                    if m is not None:
                        b.send(can.Message(arbitration_id=0x111, data=m.data, is_extended_id=False))

            th = threading.Thread(target=echo)
            th.start()
            rtts = []
            for i in range(args.frames):
                t0 = time.perf_counter_ns()
                a.send(
                    can.Message(
                        arbitration_id=0x101, data=i.to_bytes(8, "little"), is_extended_id=False
                    )
                )
                r = a.recv(timeout=1.0)
                if r is not None:
                    rtts.append(time.perf_counter_ns() - t0)
                time.sleep(0.001)
            stop.set()
            th.join()
        finally:
            a.shutdown()
            b.shutdown()
    one_way = sorted(x / 2000.0 for x in rtts)  # µs
    p = lambda q: one_way[min(len(one_way) - 1, int(q * len(one_way)))]  # noqa: E731
    print(
        f"hub one-way latency over {len(one_way)} frames: p50 {p(0.5):.0f} µs, "
        f"p99 {p(0.99):.0f} µs, max {one_way[-1]:.0f} µs (mean {statistics.mean(one_way):.0f})"
    )
    if args.report:
        rep = json.loads(args.report.read_text())
        ex = rep["deadline"]["exec_us"]
        print(
            f"controller frame-in to command-out (exec): p50 {ex['p50']:.0f} µs, "
            f"p99 {ex['p99']:.0f} µs, max {ex['max']:.0f} µs"
        )


if __name__ == "__main__":
    main()

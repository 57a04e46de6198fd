"""Time to detection and to recovery, in periods, of the faults issue 11 adds guards for.

In process and deterministic: the real ``ControllerService`` on the python-can ``virtual``
bus with a fake clock, a plant side that sends PSS_INPUT ``--frames`` times per period (10:
the HIL plant's 200 Hz) with the echo of the last command it read (an ideal AVR), and the
real AVR side of the HIL plant (``HilPlant._handle``) for the AVR's faults. Each row counts
periods (20 Hz) from the fault's onset to the first command that shows the reaction
(detection) and from the fault's end to the first APSS command again (recovery; for the AVR,
to Vs applied again), and what was lost meanwhile.

Usage::

    .venv/bin/python benchmarks/fault_table.py [--frames 10]
"""

from __future__ import annotations

import argparse
import itertools
import math
import sys
from collections import deque
from collections.abc import Callable
from typing import Any

import can

from firmware_py.controller import Status
from firmware_py.service.clock import FakeClock
from firmware_py.service.config import service_config_from_mapping
from firmware_py.service.loop import ControllerService
from firmware_py.service.sdnotify import SdNotifier
from protocol.codec import default_codec
from protocol.e2e import SequenceCounter
from protocol.frames import AvrPssCmd, FrameKind, PssInput, PssMode
from sim_hil.hil.plant import HilPlant, PlantRunConfig
from sim_hil.scenarios import scenario_from_mapping

CODEC = default_codec()
_ch = itertools.count()


class Rig:
    """Service + plant side on one virtual channel; ``cycle()`` runs one period."""

    def __init__(self, frames: int, **overrides: Any) -> None:
        ch = f"fault-table-{next(_ch)}"
        self.config = service_config_from_mapping(
            {"bus": {"interface": "virtual", "channel": ch}, **overrides}
        )
        self.ctl_bus = can.Bus(interface="virtual", channel=ch, ignore_config=True)
        self.plant = can.Bus(interface="virtual", channel=ch, ignore_config=True)
        self.svc = ControllerService(
            self.config, self.ctl_bus, clock=FakeClock(1_000_000_000), notifier=SdNotifier({})
        )
        self.frames = frames
        self.counter = SequenceCounter()
        self.echo = 0
        self.k = 0
        self.delay = 0  # periods the measurement path holds frames back
        self.queue: deque[tuple[int, can.Message]] = deque()
        self.extra: list[can.Message] = []  # foreign frames injected this period
        self.last: AvrPssCmd | None = None

    def close(self) -> None:
        self.ctl_bus.shutdown()
        self.plant.shutdown()

    def cycle(self, send: bool = True, read: bool = True) -> AvrPssCmd:
        if send:
            for j in range(self.frames):
                x = self.k + j / self.frames
                v = PssInput(0.0, 5e-4 * math.sin(2 * math.pi * x / 20), 1.0, self.echo)
                msg = CODEC.encode(v, unit=1, counter=self.counter.next())
                self.queue.append((self.k + self.delay, msg))
        while self.queue and self.queue[0][0] <= self.k:
            self.plant.send(self.queue.popleft()[1])
        for msg in self.extra:
            self.plant.send(msg)
        self.extra.clear()
        self.k += 1
        self.svc.run_cycle()
        while read and (got := self.plant.recv(timeout=0)) is not None:
            f = CODEC.decode(got)
            if f.kind is FrameKind.AVR_PSS_CMD and isinstance(f.value, AvrPssCmd):
                self.echo, self.last = f.counter, f.value
        assert self.last is not None
        return self.last


def _until(rig: Rig, cond: Callable[[AvrPssCmd], bool], limit: int = 200, **kw: Any) -> int:
    for n in range(1, limit + 1):
        if cond(rig.cycle(**kw)):
            return n
    return -1


def _apss(c: AvrPssCmd) -> bool:
    return c.mode is PssMode.APSS


def delay_row(frames: int, k: int) -> dict[str, Any]:
    rig = Rig(frames)
    try:
        for _ in range(100):
            rig.cycle()
        rig.delay = k
        det = _until(rig, lambda c: not _apss(c))
        reason = [e["event"] for e in rig.svc.events][-1:] or ["input"]
        for _ in range(40):
            rig.cycle()
        rig.delay = 0
        rec = _until(rig, _apss)
        held = rig.svc.counters.held_samples
        return {
            "fault": f"measurement path delayed {k} period(s)",
            "detected": det,
            "recovered": rec,
            "lost": f"Vs 0 from detection to recovery (first reaction: {reason[0]}); "
            f"{det} delayed samples used before it; {held} held samples in all",
        }
    finally:
        rig.close()


def foreign_row(frames: int) -> dict[str, Any]:
    rig = Rig(frames)
    try:
        for _ in range(100):
            rig.cycle()
        intruder = SequenceCounter(start=9)
        det = -1
        for n in range(1, 11):
            rig.extra.append(
                CODEC.encode(AvrPssCmd(0.1, PssMode.APSS), unit=1, counter=intruder.next())
            )
            c = rig.cycle()
            if det < 0 and c.mode is PssMode.FAILSAFE:
                det = n
        rec = _until(rig, _apss)
        return {
            "fault": "second sender of AVR_PSS_CMD for the unit (10 periods)",
            "detected": det,
            "recovered": rec,
            "lost": "Vs 0 until foreign_sender_hold_s (2 s) after the last foreign frame",
        }
    finally:
        rig.close()


def spoof_row(frames: int) -> dict[str, Any]:
    rig = Rig(frames)
    try:
        for _ in range(100):
            rig.cycle()
        spoof = SequenceCounter(start=(rig.counter.peek() + 2) % 16)  # OKSOMELOST: worst
        used, det = 0, -1
        for n in range(1, 11):
            for j in range(frames):  # the real stream and the spoofer, frame by frame
                x = rig.k + j / frames
                real = PssInput(0.0, 5e-4 * math.sin(2 * math.pi * x / 20), 1.0, rig.echo)
                rig.extra.append(CODEC.encode(real, unit=1, counter=rig.counter.next()))
                fake = PssInput(0.0, 0.02, 1.0, rig.echo)
                rig.extra.append(CODEC.encode(fake, unit=1, counter=spoof.next()))
            c = rig.cycle(send=False)
            r = rig.svc.last_result
            fresh = r is not None and not r.flags & Status.HELD_SAMPLE
            if fresh and r is not None and abs(r.y - 2 * math.pi * 60 * 0.02) < 1e-3:
                used += 1
            if det < 0 and c.mode is PssMode.FAILSAFE:
                det = n
        rec = _until(rig, _apss)
        return {
            "fault": "second PSS_INPUT stream for the unit, interleaved (10 periods)",
            "detected": det,
            "recovered": rec,
            "lost": f"spoofed samples used: {used}; "
            "Vs 0 until a clean window (32 frames) + E2E 3 + recovery_frames 10",
        }
    finally:
        rig.close()


def stall_row(frames: int) -> dict[str, Any]:
    rig = Rig(frames)
    try:
        for _ in range(100):
            rig.cycle()
        for _ in range(20):  # 1 s of frames wait in the queue
            for _j in range(frames):
                v = PssInput(0.0, 0.02, 1.0, rig.echo)
                rig.plant.send(CODEC.encode(v, unit=1, counter=rig.counter.next()))
        assert isinstance(rig.svc.clock, FakeClock)
        rig.svc.clock.jump_on_next_sleep(1_000_000_000)
        first = rig.cycle(send=False)
        rec = 1 + _until(rig, _apss)
        return {
            "fault": "process stopped 1 s (SIGSTOP) with its frames queued",
            "detected": 1 if first.mode is not PssMode.APSS else -1,
            "recovered": rec,
            "lost": f"{rig.svc.counters.stale_discarded} queued frames discarded (by design); "
            "CPSS output (DEGRADED) until 5 clean samples",
        }
    finally:
        rig.close()


def _avr() -> tuple[HilPlant, can.BusABC]:
    ch = f"fault-table-avr-{next(_ch)}"
    sc = {
        "name": "t",
        "system": "smib",
        "operating_point": {"P": 0.97, "pf": 0.97},
        "duration_s": 1.0,
        "events": [],
    }
    bus = can.Bus(interface="virtual", channel=ch, ignore_config=True)
    return HilPlant(
        scenario_from_mapping(sc), bus, PlantRunConfig(), CODEC, clock_ns=lambda: 0
    ), bus


def avr_interleave_row() -> dict[str, Any]:
    plant, bus = _avr()
    try:
        a, b = SequenceCounter(), SequenceCounter(start=12)  # 2 ahead: OKSOMELOST, worst
        for _ in range(10):
            plant._handle(CODEC.encode(AvrPssCmd(0.02, PssMode.APSS), unit=1, counter=a.next()), 0)
        det, applied_b = -1, 0
        for n in range(1, 11):
            plant._handle(CODEC.encode(AvrPssCmd(0.02, PssMode.APSS), unit=1, counter=a.next()), 0)
            plant._handle(CODEC.encode(AvrPssCmd(-0.08, PssMode.APSS), unit=1, counter=b.next()), 0)
            vs = plant.applied_vs(0)["G1"]
            applied_b += abs(vs + 0.08) < 1e-4
            if det < 0 and vs == 0.0:
                det = n
        rec = -1
        for n in range(1, 200):
            plant._handle(CODEC.encode(AvrPssCmd(0.02, PssMode.APSS), unit=1, counter=a.next()), 0)
            if plant.applied_vs(0)["G1"] != 0.0:
                rec = n
                break
        return {
            "fault": "AVR: two interleaved command streams (10 periods)",
            "detected": det,
            "recovered": rec,
            "lost": f"intruder's Vs applied in {applied_b} period(s); Vs 0 until a clean window "
            "(32 commands) + 3",
        }
    finally:
        plant.close()
        bus.shutdown()


def avr_range_row() -> dict[str, Any]:
    plant, bus = _avr()
    try:
        c = SequenceCounter()
        for _ in range(10):
            plant._handle(CODEC.encode(AvrPssCmd(0.05, PssMode.APSS), unit=1, counter=c.next()), 0)
        payload = bytearray(
            CODEC.encode(AvrPssCmd(0.05, PssMode.APSS), unit=1, counter=c.peek()).data
        )
        payload[2:4] = (15000).to_bytes(2, "little", signed=True)  # 0.3 pu
        from cantools.autosar.end_to_end import compute_profile2_crc

        spec = CODEC.database.lookup(0x111)
        payload[0] = int(
            compute_profile2_crc(bytes(payload), spec.data_ids[payload[1] & 0x0F]) or 0
        )
        bad = can.Message(arbitration_id=0x111, data=bytes(payload), is_extended_id=False)
        plant._handle(bad, 0)
        after_one = plant.applied_vs(0)["G1"]
        c.next()
        plant._handle(bad, 0)
        det = 2 if plant.applied_vs(0)["G1"] == 0.0 else -1
        rec = -1
        for n in range(1, 50):
            plant._handle(CODEC.encode(AvrPssCmd(0.05, PssMode.APSS), unit=1, counter=c.next()), 0)
            if plant.applied_vs(0)["G1"] != 0.0:
                rec = n
                break
        return {
            "fault": "AVR: Vs beyond the contract (0.3 pu), two commands",
            "detected": 1,
            "recovered": rec,
            "lost": f"never applied (after one: Vs {after_one:g}, the last good; after two in the "
            f"window: INVALID, Vs 0 from command {det})",
        }
    finally:
        plant.close()
        bus.shutdown()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--frames", type=int, default=10, help="PSS_INPUT frames per period")
    args = p.parse_args(argv)
    rows = [delay_row(args.frames, k) for k in (1, 2, 4)]
    rows += [foreign_row(args.frames), spoof_row(args.frames), stall_row(args.frames)]
    rows += [avr_interleave_row(), avr_range_row()]
    print(f"PSS_INPUT {args.frames} frames per period; periods at 20 Hz; -1: not reached")
    print("| fault | detected after (periods) | recovered after (periods) | lost |")
    print("|---|---|---|---|")
    for r in rows:
        print(f"| {r['fault']} | {r['detected']} | {r['recovered']} | {r['lost']} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Fuzz the receive path: arbitrary IDs and payloads give counted typed errors, never a crash."""

from __future__ import annotations

import itertools
from typing import Any

import can
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from firmware_py.service.clock import FakeClock
from firmware_py.service.config import service_config_from_mapping
from firmware_py.service.counters import ServiceCounters
from firmware_py.service.loop import ControllerService
from firmware_py.service.receive import InputReceiver
from firmware_py.service.sdnotify import SdNotifier
from protocol.codec import default_codec
from protocol.frames import FrameKind
from tests.e2e_support import with_crc

_channels = itertools.count()
CODEC = default_codec()
KNOWN_IDS = sorted(
    CODEC.database.spec(kind, unit).frame_id for kind in FrameKind for unit in range(1, 16)
)


@st.composite
def messages(draw: st.DrawFn) -> can.Message:
    """Anything a bus can deliver: known and unknown IDs, any length, error/remote/FD flags."""
    kind = draw(st.sampled_from(["known", "known_crc", "std", "ext", "error", "remote", "fd"]))
    data = draw(st.binary(min_size=0, max_size=8))
    if kind in ("known", "known_crc"):
        arbitration_id = draw(st.sampled_from(KNOWN_IDS))
        if kind == "known_crc" and len(data) == 8:  # valid CRC: reach the range checks
            data = with_crc(CODEC, arbitration_id, data)
        return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)
    if kind == "std":
        return can.Message(
            arbitration_id=draw(st.integers(0, 0x7FF)), data=data, is_extended_id=False
        )
    if kind == "ext":
        return can.Message(
            arbitration_id=draw(st.integers(0, 0x1FFF_FFFF)), data=data, is_extended_id=True
        )
    if kind == "error":
        return can.Message(
            arbitration_id=draw(st.integers(0, 0x1FFF_FFFF)),
            data=data,
            is_extended_id=True,
            is_error_frame=True,
        )
    if kind == "remote":
        return can.Message(
            arbitration_id=draw(st.integers(0, 0x7FF)),
            is_extended_id=False,
            is_remote_frame=True,
            dlc=draw(st.integers(0, 8)),
        )
    fd = draw(st.binary(min_size=0, max_size=64))
    return can.Message(
        arbitration_id=draw(st.integers(0, 0x7FF)), data=fd, is_extended_id=False, is_fd=True
    )


_REJECTED = (
    "crc_errors",
    "length_errors",
    "range_errors",
    "protocol_errors",
    "unknown_frames",
    "other_unit_frames",
    "unexpected_frames",
    "error_frames",
)


def _accounted(c: ServiceCounters) -> int:
    d: dict[str, Any] = c.as_dict()
    return sum(d[k] for k in _REJECTED)


@settings(max_examples=1500, deadline=None)
@given(st.lists(messages(), min_size=1, max_size=20), st.integers(1, 15))
def test_receiver_counts_every_frame_and_never_raises(msgs: list[can.Message], unit: int) -> None:
    counters = ServiceCounters()
    rx = InputReceiver(unit, counters, lambda: 0, age_limit_ns=10**9)
    for msg in msgs:
        rx.accept(msg, 0)
    rx.end_tick(0)
    assert counters.rx_frames == len(msgs)
    good = len(msgs) - _accounted(counters)
    # What is not rejected is this unit's PSS_INPUT that decoded cleanly.
    assert 0 <= good <= len(msgs)
    assert counters.rx_samples <= good


@settings(
    max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(st.lists(messages(), min_size=0, max_size=12), st.integers(1, 3))
def test_loop_receive_path_survives_arbitrary_frames(msgs: list[can.Message], ticks: int) -> None:
    channel = f"service-fuzz-{next(_channels)}"
    config = service_config_from_mapping({"bus": {"interface": "virtual", "channel": channel}})
    ctl_bus = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    plant = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    try:
        svc = ControllerService(config, ctl_bus, clock=FakeClock(), notifier=SdNotifier({}))
        for msg in msgs:
            plant.send(msg)
        for _ in range(ticks):
            svc.run_cycle()
        c = svc.counters
        assert c.exceptions == 0 and c.rx_bus_errors == 0
        assert c.rx_frames == len(msgs)
        assert _accounted(c) <= len(msgs)
        # Every cycle still sent a decodable command with a finite Vs.
        cmds = []
        while (out := plant.recv(timeout=0)) is not None:
            frame = CODEC.decode(out, unit=1)
            if frame.kind is FrameKind.AVR_PSS_CMD:
                cmds.append(frame)
        assert len(cmds) == ticks
    finally:
        ctl_bus.shutdown()
        plant.shutdown()

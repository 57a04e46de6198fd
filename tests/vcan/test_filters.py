"""Kernel receive filters from ``protocol.unit_filters`` drop other units' frames."""

from __future__ import annotations

import select
import socket
import struct

import can
import pytest

from protocol.bus import unit_filters
from protocol.codec import PssCodec
from protocol.frames import AvrPssCmd, FrameKind, PssInput, PssMode, PssState, PssStatus
from tests.vcan.conftest import VcanFactory
from tests.vcan.support import RX_TIMEOUT_S, recv_expected, recv_n, same_frame

pytestmark = pytest.mark.vcan

CAN_EFF_FLAG = 0x8000_0000
CAN_RTR_FLAG = 0x4000_0000
_FILTER = struct.Struct("=II")  # struct can_filter {canid_t can_id; canid_t can_mask;}


def _kernel_filters(bus: can.BusABC) -> list[tuple[int, int]]:
    """The CAN_RAW_FILTER list installed on the bus's raw socket, read back from the kernel."""
    sock: socket.socket = bus.socket  # type: ignore[attr-defined]
    raw = sock.getsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FILTER, 64 * _FILTER.size)
    return [_FILTER.unpack_from(raw, i) for i in range(0, len(raw), _FILTER.size)]


def _raw_ids_queued(bus: can.BusABC) -> list[int]:
    """CAN IDs (with flags) waiting in the bus's raw socket, read past python-can.

    python-can also filters in software when the kernel refuses a filter (and only logs that),
    so reading the socket directly is what shows the kernel dropped the frames.
    """
    sock: socket.socket = bus.socket  # type: ignore[attr-defined]
    ids = []
    while select.select([sock], [], [], 0.0)[0]:
        frame = sock.recv(72)
        ids.append(struct.unpack_from("=I", frame)[0])
    return ids


def test_unit_filters_are_installed_in_the_kernel(vcan: VcanFactory) -> None:
    bus = vcan(filters=unit_filters(3, [FrameKind.PSS_INPUT, FrameKind.AVR_PSS_CMD]))
    # python-can adds CAN_EFF_FLAG to the mask so an extended 0x103 cannot match
    assert _kernel_filters(bus) == [(0x103, 0x7FF | CAN_EFF_FLAG), (0x113, 0x7FF | CAN_EFF_FLAG)]


def test_kernel_drops_other_units_and_foreign_ids(vcan: VcanFactory, codec: PssCodec) -> None:
    plant = vcan()
    controller = vcan(filters=unit_filters(3, [FrameKind.PSS_INPUT]))
    monitor = vcan()  # no filter: everything that was on the bus
    noise: list[can.Message] = [
        codec.encode(PssInput(0.0, 0.0, 1.0), unit=unit, counter=0)
        for unit in range(1, 16)
        if unit != 3
    ]
    noise += [
        codec.encode(AvrPssCmd(0.0, PssMode.OFF), unit=3, counter=0),
        codec.encode(PssStatus(PssState.RUNNING, PssMode.APSS, 0.5, 0.99), unit=3, counter=0),
        can.Message(arbitration_id=0x103, data=bytes(8), is_extended_id=True),
        can.Message(arbitration_id=0x7FF, data=bytes(8), is_extended_id=False),
        can.Message(arbitration_id=0x103, dlc=8, is_remote_frame=True, is_extended_id=False),
    ]
    own = codec.encode(PssInput(0.03, 0.0, 1.0), unit=3, counter=1)
    for msg in [*noise, own]:
        plant.send(msg)
    for rx, tx in zip(recv_n(monitor, len(noise) + 1), [*noise, own], strict=True):
        assert same_frame(rx, tx)
    # `own` was sent last and the monitor has it, so the kernel has judged every frame
    select.select([controller], [], [], RX_TIMEOUT_S)
    queued = _raw_ids_queued(controller)
    # A remote frame with the unit's ID passes: SocketCAN filters compare can_id & can_mask
    # and python-can leaves CAN_RTR_FLAG out of the mask. The codec rejects it (test_errors).
    assert queued == [CAN_RTR_FLAG | 0x103, 0x103], f"kernel let through {list(map(hex, queued))}"


def test_filtered_bus_yields_only_its_units_frames(vcan: VcanFactory, codec: PssCodec) -> None:
    plant = vcan()
    avr = vcan(filters=unit_filters(9, [FrameKind.AVR_PSS_CMD]))
    for unit in (8, 9, 10):
        plant.send(codec.encode(PssInput(0.0, 0.0, 1.0), unit=unit, counter=2))
        plant.send(codec.encode(AvrPssCmd(0.01 * unit, PssMode.APSS), unit=unit, counter=2))
    got = recv_expected(avr, "unit 9's AVR_PSS_CMD")
    frame = codec.decode_as(got, AvrPssCmd, unit=9)
    assert frame.value.vs == pytest.approx(0.09, abs=2e-5)
    sentinel = codec.encode(AvrPssCmd(0.0, PssMode.OFF), unit=9, counter=3)
    plant.send(sentinel)
    assert same_frame(recv_expected(avr, "the sentinel"), sentinel)

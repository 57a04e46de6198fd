"""Malformed frames from real SocketCAN give the typed protocol errors; error frames arrive."""

from __future__ import annotations

from pathlib import Path

import can
import pytest

from firmware_py.errors import ProtocolError
from protocol.bus import unit_filters
from protocol.codec import PssCodec
from protocol.errors import (
    E2ECrcError,
    FrameLengthError,
    SignalRangeError,
    UnitMismatchError,
    UnknownFrameError,
)
from protocol.frames import FrameKind, PssInput
from tests.e2e_support import with_crc
from tests.vcan.conftest import VcanFactory
from tests.vcan.support import QUIET_S, recv_expected, same_frame

pytestmark = pytest.mark.vcan

CAN_ERR_BUSOFF = 0x40
CAN_ERR_CRTL = 0x04


def _over_the_bus(vcan: VcanFactory, msg: can.Message) -> can.Message:
    tx, rx = vcan(), vcan()
    tx.send(msg)
    got = recv_expected(rx, f"frame 0x{msg.arbitration_id:X}")
    assert same_frame(got, msg)
    return got


@pytest.mark.parametrize("length", [0, 1, 7])
def test_wrong_length_is_a_frame_length_error(
    vcan: VcanFactory, codec: PssCodec, length: int
) -> None:
    good = codec.encode(PssInput(0.01, 0.0, 1.0), unit=1, counter=0)
    short = can.Message(
        arbitration_id=good.arbitration_id, data=good.data[:length], is_extended_id=False
    )
    got = _over_the_bus(vcan, short)
    with pytest.raises(FrameLengthError) as info:
        codec.decode(got, unit=1)
    assert (info.value.expected, info.value.actual) == (8, length)


@pytest.mark.parametrize(
    ("arbitration_id", "extended"),
    [(0x7FF, False), (0x100, False), (0x101, True), (0x1ABCDEF, True)],
)
def test_unknown_id_is_an_unknown_frame_error(
    vcan: VcanFactory, codec: PssCodec, arbitration_id: int, extended: bool
) -> None:
    got = _over_the_bus(
        vcan, can.Message(arbitration_id=arbitration_id, data=bytes(8), is_extended_id=extended)
    )
    with pytest.raises(UnknownFrameError) as info:
        codec.decode(got)
    assert info.value.arbitration_id == arbitration_id


def test_other_unit_crc_and_range_errors(vcan: VcanFactory, codec: PssCodec) -> None:
    other_unit = _over_the_bus(vcan, codec.encode(PssInput(0.0, 0.0, 1.0), unit=2, counter=0))
    with pytest.raises(UnitMismatchError):
        codec.decode(other_unit, unit=1)
    corrupted = codec.encode(PssInput(0.0, 0.0, 1.0), unit=1, counter=5)
    corrupted.data[6] ^= 0x80
    with pytest.raises(E2ECrcError) as crc_info:
        codec.decode(_over_the_bus(vcan, corrupted), unit=1)
    assert crc_info.value.counter == 5
    # V_t raw 30000 (3.0 pu) is outside 0..2 pu although the CRC is right
    payload = with_crc(codec, 0x101, bytes([0, 0x07, 0, 0, 0, 0, 0x30, 0x75]))
    out_of_range = can.Message(arbitration_id=0x101, data=payload, is_extended_id=False)
    with pytest.raises(SignalRangeError) as range_info:
        codec.decode(_over_the_bus(vcan, out_of_range), unit=1)
    assert (range_info.value.signal, range_info.value.counter) == ("Vt", 7)


def test_remote_frame_passes_the_unit_filter_and_is_rejected(
    vcan: VcanFactory, codec: PssCodec
) -> None:
    tx = vcan()
    rx = vcan(filters=unit_filters(1, [FrameKind.PSS_INPUT]))
    tx.send(can.Message(arbitration_id=0x101, dlc=8, is_remote_frame=True, is_extended_id=False))
    got = recv_expected(rx, "remote frame 0x101")
    assert got.is_remote_frame
    with pytest.raises(UnknownFrameError, match="remote"):
        codec.decode(got, unit=1)


def test_fd_frame_reaches_only_fd_sockets_and_is_rejected(
    vcan: VcanFactory, codec: PssCodec, vcan_channel: str
) -> None:
    mtu = int(Path(f"/sys/class/net/{vcan_channel}/mtu").read_text())
    if mtu < 72:
        pytest.skip(f"{vcan_channel} has MTU {mtu}, not CAN FD (ip link set {vcan_channel} mtu 72)")
    tx, classic, fd = vcan(fd=True), vcan(), vcan(fd=True)
    tx.send(can.Message(arbitration_id=0x101, data=bytes(12), is_fd=True, is_extended_id=False))
    sentinel = codec.encode(PssInput(0.0, 0.0, 1.0), unit=1, counter=0)
    tx.send(sentinel)
    got = recv_expected(fd, "the CAN FD frame")
    assert got.is_fd and len(got.data) == 12
    with pytest.raises(UnknownFrameError, match="FD"):
        codec.decode(got, unit=1)
    assert same_frame(recv_expected(classic, "the sentinel"), sentinel)  # FD frame not there


def test_error_frames_arrive_through_unit_filters(vcan: VcanFactory, codec: PssCodec) -> None:
    """An error frame (bus-off) written to vcan reaches a filtered receiver as is_error_frame.

    On real CAN the controller driver generates these; on vcan a raw socket may write one,
    which is how the error path is proven here. python-can subscribes to all error classes
    (CAN_RAW_ERR_FILTER) unless ``ignore_rx_error_frames`` is set.
    """
    tx = vcan()
    rx = vcan(filters=unit_filters(1, [FrameKind.PSS_INPUT]))
    deaf = vcan(filters=unit_filters(1, [FrameKind.PSS_INPUT]), ignore_rx_error_frames=True)
    error = can.Message(
        arbitration_id=CAN_ERR_BUSOFF | CAN_ERR_CRTL,
        data=bytes(8),
        is_error_frame=True,
        is_extended_id=False,
    )
    tx.send(error)
    sentinel = codec.encode(PssInput(0.0, 0.0, 1.0), unit=1, counter=0)
    tx.send(sentinel)
    got = recv_expected(rx, "the error frame")
    assert got.is_error_frame and got.arbitration_id & CAN_ERR_BUSOFF
    with pytest.raises(UnknownFrameError, match="error frame") as info:
        codec.decode(got, unit=1)
    assert isinstance(info.value, ProtocolError)
    assert same_frame(recv_expected(rx, "the sentinel"), sentinel)
    assert same_frame(recv_expected(deaf, "the sentinel"), sentinel)  # no error frame first
    assert deaf.recv(timeout=QUIET_S) is None

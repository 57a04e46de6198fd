"""Byte-exact golden vectors per frame, and the Profile 2 CRC checked against its definition."""

from __future__ import annotations

import math

import can
import pytest
from cantools.autosar.end_to_end import compute_profile2_crc

from protocol.codec import PssCodec
from protocol.frames import (
    AvrPssCmd,
    CommandFlags,
    FrameValue,
    PssInput,
    PssMode,
    PssState,
    PssStatus,
)


def crc8_h2f(data: bytes) -> int:
    """CRC-8H2F as AUTOSAR defines it: poly 0x2F, init 0xFF, no reflection, xorout 0xFF.

    Written out bit by bit here so that the tests do not trust cantools' helper alone.
    """
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x2F) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def test_crc8_h2f_check_value() -> None:
    assert crc8_h2f(b"123456789") == 0xDF


def test_cantools_profile2_crc_matches_the_definition() -> None:
    # Profile 2: CRC over payload bytes 1..n-1, then the Data ID byte for the counter.
    payload = bytes.fromhex("00 00 64 00 38 ff d8 27")
    data_id = 0x11
    expected = crc8_h2f(payload[1:] + bytes([data_id]))
    assert compute_profile2_crc(payload, data_id) == expected == 0xF6


def test_hand_checked_pss_input_vector(codec: PssCodec) -> None:
    """PSS_INPUT, unit 1, counter 0, worked out by hand from the DBC.

    ID 0x100 + 1. Byte 1: counter 0 in the low nibble. ΔP = 0.01 pu / 1e-4 = 100 = 0x0064
    (little-endian 64 00); Δω = −2e-4 / 1e-6 = −200 = 0xFF38 (38 ff); V_t = 1.02 / 1e-4 =
    10200 = 0x27D8 (d8 27). Data ID for counter 0 = 0x10 + 1 + 17·0 = 0x11. CRC-8H2F over
    00 64 00 38 ff d8 27 11 = 0xF6.
    """
    msg = codec.encode(PssInput(0.01, -2e-4, 1.02), unit=1, counter=0)
    assert msg.arbitration_id == 0x101
    assert not msg.is_extended_id
    body = bytes.fromhex("00 64 00 38 ff d8 27")
    assert crc8_h2f(body + bytes([0x11])) == 0xF6
    assert bytes(msg.data) == bytes([0xF6]) + body


def test_hand_checked_cmd_echo_vector(codec: PssCodec) -> None:
    """CmdEcho (pss.dbc 1.1) sits in bits 12..15, the high nibble of byte 1, beside the
    counter: echo 5 and counter 10 give byte 1 = 0x5A. Data ID for counter 10 = 0x11 + 170 =
    0xBB; CRC-8H2F over 5a 64 00 38 ff d8 27 bb = 0x82."""
    msg = codec.encode(PssInput(0.01, -2e-4, 1.02, cmd_echo=5), unit=1, counter=10)
    body = bytes.fromhex("5a 64 00 38 ff d8 27")
    assert crc8_h2f(body + bytes([0xBB])) == 0x82
    assert bytes(msg.data) == bytes([0x82]) + body
    assert codec.decode_as(msg, PssInput).value.cmd_echo == 5


def test_vs_beyond_the_contracted_range_is_refused(codec: PssCodec) -> None:
    """pss.dbc 1.1: Vs is ±0.1 pu (raw ±5000). Raw 5001 (0.10002 pu) with a valid CRC is a
    range error, so an AVR that decodes with this codec never applies it."""
    from protocol.errors import SignalRangeError
    from tests.e2e_support import with_crc

    ok = with_crc(codec, 0x111, bytes.fromhex("00 02 88 13 00 00 00 00"))  # raw 5000
    assert codec.decode_as(can_message(0x111, ok), AvrPssCmd).value.vs == pytest.approx(
        0.1, abs=1e-9
    )
    bad = with_crc(codec, 0x111, bytes.fromhex("00 02 89 13 00 00 00 00"))  # raw 5001
    with pytest.raises(SignalRangeError) as info:
        codec.decode_frame(0x111, bad)
    assert (info.value.signal, info.value.raw, info.value.raw_max) == ("Vs", 5001, 5000)


GOLDEN: list[tuple[FrameValue, int, int, int, str]] = [
    (PssInput(0.01, -2e-4, 1.02), 1, 0, 0x101, "f6 00 64 00 38 ff d8 27"),
    (PssInput(-1.5, 0.0125, 0.0), 7, 9, 0x107, "3f 09 68 c5 d4 30 00 00"),
    # CmdEcho 5 in the high nibble of byte 1 (counter 10 in the low one), pss.dbc 1.1
    (PssInput(0.01, -2e-4, 1.02, 5), 1, 10, 0x101, "82 5a 64 00 38 ff d8 27"),
    (AvrPssCmd(0.05, PssMode.APSS), 1, 1, 0x111, "8d 21 c4 09 00 00 00 00"),
    (
        AvrPssCmd(-0.1, PssMode.FAILSAFE, CommandFlags(input_lost=True, ramping=True)),
        15,
        15,
        0x11F,
        "91 3f 78 ec 81 00 00 00",
    ),
    (
        PssStatus(PssState.RUNNING, PssMode.APSS, 0.7, 0.98, 3, 12),
        1,
        2,
        0x301,
        "e7 22 02 bc 02 c8 03 0c",
    ),
    (
        PssStatus(PssState.WARMUP, PssMode.CPSS, math.nan, math.nan),
        4,
        0,
        0x304,
        "7b 10 01 00 f8 ff 00 00",
    ),
]


@pytest.mark.parametrize(("value", "unit", "counter", "frame_id", "hex_payload"), GOLDEN)
def test_golden_encode(
    codec: PssCodec, value: FrameValue, unit: int, counter: int, frame_id: int, hex_payload: str
) -> None:
    msg = codec.encode(value, unit=unit, counter=counter)
    assert (msg.arbitration_id, bytes(msg.data)) == (frame_id, bytes.fromhex(hex_payload))
    spec = codec.database.lookup(frame_id)
    assert msg.data[0] == crc8_h2f(bytes(msg.data[1:]) + bytes([spec.data_ids[counter]]))


@pytest.mark.parametrize(("value", "unit", "counter", "frame_id", "hex_payload"), GOLDEN)
def test_golden_decode(
    codec: PssCodec, value: FrameValue, unit: int, counter: int, frame_id: int, hex_payload: str
) -> None:
    frame = codec.decode_frame(frame_id, bytes.fromhex(hex_payload), unit=unit)
    assert (frame.unit, frame.counter, frame.arbitration_id) == (unit, counter, frame_id)
    assert type(frame.value) is type(value)
    for name in type(value).__slots__:
        got, want = getattr(frame.value, name), getattr(value, name)
        if isinstance(want, float):
            spec = codec.database.lookup(frame_id)
            lsb = next(s.scale for s in spec.signals if s.field == name)
            assert (math.isnan(got) and math.isnan(want)) or abs(got - want) <= lsb
        else:
            assert got == want


def can_message(frame_id: int, data: bytes) -> can.Message:
    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)

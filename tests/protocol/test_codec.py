"""Codec behaviour: saturation, non-finite values, and every typed decode error."""

from __future__ import annotations

import math

import can
import pytest

from firmware_py.errors import ProtocolError, PssError
from protocol.codec import PssCodec
from protocol.errors import (
    E2ECrcError,
    FrameLengthError,
    SignalRangeError,
    UnitMismatchError,
    UnknownFrameError,
)
from protocol.frames import (
    AvrPssCmd,
    CommandFlags,
    FrameKind,
    PssInput,
    PssMode,
    PssState,
    PssStatus,
)
from tests.e2e_support import with_crc


def test_errors_share_the_project_base() -> None:
    for cls in (
        UnknownFrameError,
        UnitMismatchError,
        FrameLengthError,
        E2ECrcError,
        SignalRangeError,
    ):
        assert issubclass(cls, ProtocolError)
        assert issubclass(cls, PssError)
        assert issubclass(cls, ValueError)


def test_encode_saturates_to_the_signal_range(codec: PssCodec) -> None:
    msg = codec.encode(PssInput(10.0, -1.0, 5.0), unit=2, counter=3)
    value = codec.decode_as(msg, PssInput).value
    assert value.delta_p == pytest.approx(3.2767, abs=1e-4)
    assert value.delta_omega == pytest.approx(-0.032767, abs=1e-6)
    assert value.v_t == pytest.approx(2.0, abs=1e-4)
    cmd = codec.decode_as(codec.encode(AvrPssCmd(3.0, PssMode.APSS), unit=2, counter=0), AvrPssCmd)
    assert cmd.value.vs == pytest.approx(0.1, abs=2e-5)  # the contracted limit, pss.dbc 1.1
    status = codec.decode_as(
        codec.encode(
            PssStatus(PssState.RUNNING, PssMode.APSS, -7.0, 0.5, 1000, -3), unit=2, counter=0
        ),
        PssStatus,
    ).value
    assert status.alpha == pytest.approx(-2.0, abs=1e-3)
    assert status.forgetting_factor == pytest.approx(0.9, abs=2.5e-5)
    assert (status.overrun_count, status.rx_error_count) == (255, 0)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_values_travel_as_invalid_and_decode_as_nan(codec: PssCodec, bad: float) -> None:
    frame = codec.decode_as(codec.encode(PssInput(bad, bad, bad), unit=1, counter=0), PssInput)
    assert all(
        math.isnan(v) for v in (frame.value.delta_p, frame.value.delta_omega, frame.value.v_t)
    )
    cmd = codec.decode_as(codec.encode(AvrPssCmd(bad, PssMode.APSS), unit=1, counter=0), AvrPssCmd)
    assert math.isnan(cmd.value.vs)


def test_invalid_raw_values_are_the_dbc_ones(codec: PssCodec) -> None:
    msg = codec.encode(PssInput(math.nan, math.nan, math.nan), unit=1, counter=0)
    assert bytes(msg.data[2:]) == bytes.fromhex("0080 0080 ffff")


def test_flags_round_trip_one_by_one(codec: PssCodec) -> None:
    for name in CommandFlags.__slots__:
        flags = CommandFlags(**{name: True})
        msg = codec.encode(AvrPssCmd(0.0, PssMode.OFF, flags), unit=5, counter=0)
        assert codec.decode_as(msg, AvrPssCmd).value.flags == flags


@pytest.mark.parametrize("counter", [-1, 16, True])
def test_encode_rejects_counter_outside_0_15(codec: PssCodec, counter: int) -> None:
    with pytest.raises(SignalRangeError):
        codec.encode(PssInput(0, 0, 1), unit=1, counter=counter)


@pytest.mark.parametrize("unit", [0, 16, -1])
def test_encode_rejects_unknown_unit(codec: PssCodec, unit: int) -> None:
    with pytest.raises(UnknownFrameError):
        codec.encode(PssInput(0, 0, 1), unit=unit, counter=0)


def test_encode_rejects_enum_value_outside_table(codec: PssCodec) -> None:
    with pytest.raises(SignalRangeError):
        codec.encode(AvrPssCmd(0.0, 9), unit=1, counter=0)  # type: ignore[arg-type]


def test_encode_rejects_non_frames(codec: PssCodec) -> None:
    with pytest.raises(TypeError):
        codec.encode("PSS_INPUT", unit=1, counter=0)  # type: ignore[arg-type]


def test_unknown_id(codec: PssCodec) -> None:
    with pytest.raises(UnknownFrameError):
        codec.decode(can.Message(arbitration_id=0x100, data=bytes(8), is_extended_id=False))
    with pytest.raises(UnknownFrameError):
        codec.decode(can.Message(arbitration_id=0x101, data=bytes(8), is_extended_id=True))


@pytest.mark.parametrize(
    "flags",
    [{"is_error_frame": True}, {"is_remote_frame": True}, {"is_fd": True}],
    ids=["error", "remote", "fd"],
)
def test_non_data_frames_are_unknown(codec: PssCodec, flags: dict[str, bool]) -> None:
    good = codec.encode(PssInput(0, 0, 1), unit=1, counter=0)
    msg = can.Message(arbitration_id=0x101, data=good.data, is_extended_id=False, **flags)
    with pytest.raises(UnknownFrameError):
        codec.decode(msg)


def test_frame_of_another_unit(codec: PssCodec) -> None:
    msg = codec.encode(PssInput(0, 0, 1), unit=3, counter=0)
    with pytest.raises(UnitMismatchError) as info:
        codec.decode(msg, unit=2)
    assert (info.value.unit, info.value.expected_unit) == (3, 2)
    assert codec.decode(msg, unit=3).unit == 3


def test_frame_of_another_kind(codec: PssCodec) -> None:
    msg = codec.encode(AvrPssCmd(0.0, PssMode.OFF), unit=1, counter=0)
    with pytest.raises(UnknownFrameError, match="expected PSS_INPUT"):
        codec.decode_as(msg, PssInput)


@pytest.mark.parametrize("length", [0, 1, 7, 9, 64])
def test_wrong_length(codec: PssCodec, length: int) -> None:
    with pytest.raises(FrameLengthError) as info:
        codec.decode_frame(0x101, bytes(length))
    assert (info.value.expected, info.value.actual) == (8, length)


def test_every_single_bit_flip_is_a_crc_error(codec: PssCodec) -> None:
    good = bytes(codec.encode(PssInput(0.2, 1e-3, 1.0), unit=1, counter=4).data)
    for bit in range(64):
        bad = bytearray(good)
        bad[bit // 8] ^= 1 << (bit % 8)
        with pytest.raises(E2ECrcError):
            codec.decode_frame(0x101, bytes(bad))


def test_frame_replayed_under_another_unit_id_fails_the_crc(codec: PssCodec) -> None:
    data = bytes(codec.encode(PssInput(0.2, 1e-3, 1.0), unit=1, counter=4).data)
    with pytest.raises(E2ECrcError) as info:
        codec.decode_frame(0x102, data)
    assert info.value.counter == 4


def test_raw_0x7fff_is_out_of_range_although_cantools_decodes_it(codec: PssCodec) -> None:
    # Vs raw 0x7FFF = 0.65534 pu > max 0.1 pu: cantools returns it, the codec refuses it.
    data = with_crc(codec, 0x111, bytes.fromhex("00 20 ff 7f 00 00 00 00"))
    spec = codec.database.lookup(0x111)
    assert spec.message.decode(data)["Vs"] == pytest.approx(0.65534)
    with pytest.raises(SignalRangeError) as info:
        codec.decode_frame(0x111, data)
    assert (info.value.signal, info.value.raw, info.value.raw_max) == ("Vs", 0x7FFF, 5000)
    assert info.value.counter == 0


def test_boundary_raw_values(codec: PssCodec) -> None:
    # Vt raw 20000 (2.0 pu) is the maximum, 20001 is out of range, 65535 is INVALID.
    ok = codec.decode_frame(0x101, with_crc(codec, 0x101, bytes.fromhex("00 00 00 00 00 00 20 4e")))
    assert ok.value.v_t == pytest.approx(2.0, abs=1e-4)  # type: ignore[union-attr]
    with pytest.raises(SignalRangeError):
        codec.decode_frame(0x101, with_crc(codec, 0x101, bytes.fromhex("00 00 00 00 00 00 21 4e")))
    nan = codec.decode_frame(
        0x101, with_crc(codec, 0x101, bytes.fromhex("00 00 00 00 00 00 ff ff"))
    )
    assert math.isnan(nan.value.v_t)  # type: ignore[union-attr]


@pytest.mark.parametrize("mode_raw", [4, 15])
def test_mode_outside_value_table(codec: PssCodec, mode_raw: int) -> None:
    data = with_crc(codec, 0x111, bytes([0, mode_raw << 4, 0, 0, 0, 0, 0, 0]))
    with pytest.raises(SignalRangeError, match="Mode"):
        codec.decode_frame(0x111, data)


def test_state_outside_value_table(codec: PssCodec) -> None:
    data = with_crc(codec, 0x301, bytes([0, 6 << 4, 0, 0, 0, 0, 0, 0]))
    with pytest.raises(SignalRangeError, match="State"):
        codec.decode_frame(0x301, data)


def test_frame_ids_and_kinds(codec: PssCodec) -> None:
    assert codec.database.frame_id(FrameKind.AVR_PSS_CMD, 4) == 0x114
    frame = codec.decode(
        codec.encode(PssStatus(PssState.FAILSAFE, PssMode.FAILSAFE, 0.0, 1.0), unit=9, counter=11)
    )
    assert (frame.kind, frame.unit, frame.counter) == (FrameKind.PSS_STATUS, 9, 11)

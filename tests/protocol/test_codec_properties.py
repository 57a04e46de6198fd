"""Hypothesis round trips over each signal's range, and a decoder fuzz over arbitrary frames."""

from __future__ import annotations

import contextlib
import math
from typing import Any

import can
from cantools.autosar.end_to_end import compute_profile2_crc
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.codec import default_codec
from protocol.dbc import MessageSpec, SignalKind
from protocol.errors import ProtocolError, SignalRangeError
from protocol.frames import (
    AvrPssCmd,
    CommandFlags,
    FrameKind,
    FrameValue,
    PssInput,
    PssMode,
    PssState,
    PssStatus,
)

CODEC = default_codec()
units = st.integers(1, 15)
counters = st.integers(0, 15)


def _lsb(kind: FrameKind, field: str) -> float:
    spec = CODEC.database.spec(kind, 1)
    return next(s.scale for s in spec.signals if s.field == field)


def _within_one_lsb(got: float, want: float, lsb: float) -> bool:
    """Tolerance: one LSB of the signal (rounding alone costs at most half of one)."""
    return abs(got - want) <= lsb


def _in(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def _check_round_trip(value: FrameValue, unit: int, counter: int) -> FrameValue:
    frame = CODEC.decode(CODEC.encode(value, unit=unit, counter=counter), unit=unit)
    assert (frame.unit, frame.counter) == (unit, counter)
    return frame.value


@given(_in(-3.2767, 3.2767), _in(-0.032767, 0.032767), _in(0.0, 2.0), counters, units, counters)
def test_pss_input_round_trip(
    dp: float, dw: float, vt: float, echo: int, unit: int, counter: int
) -> None:
    got = _check_round_trip(PssInput(dp, dw, vt, echo), unit, counter)
    assert isinstance(got, PssInput)
    assert got.cmd_echo == echo
    k = FrameKind.PSS_INPUT
    assert _within_one_lsb(got.delta_p, dp, _lsb(k, "delta_p"))
    assert _within_one_lsb(got.delta_omega, dw, _lsb(k, "delta_omega"))
    assert _within_one_lsb(got.v_t, vt, _lsb(k, "v_t"))


@given(
    _in(-0.1, 0.1),  # the contracted range (pss.dbc 1.1)
    st.sampled_from(PssMode),
    st.builds(CommandFlags, *[st.booleans()] * len(CommandFlags.__slots__)),
    units,
    counters,
)
def test_avr_pss_cmd_round_trip(
    vs: float, mode: PssMode, flags: CommandFlags, unit: int, counter: int
) -> None:
    got = _check_round_trip(AvrPssCmd(vs, mode, flags), unit, counter)
    assert isinstance(got, AvrPssCmd)
    assert _within_one_lsb(got.vs, vs, _lsb(FrameKind.AVR_PSS_CMD, "vs"))
    assert (got.mode, got.flags) == (mode, flags)


@given(
    st.sampled_from(PssState),
    st.sampled_from(PssMode),
    _in(-2.0, 2.0),
    _in(0.9, 1.0),
    st.integers(0, 255),
    st.integers(0, 255),
    units,
    counters,
)
def test_pss_status_round_trip(
    state: PssState,
    mode: PssMode,
    alpha: float,
    lam: float,
    overruns: int,
    rx_errors: int,
    unit: int,
    counter: int,
) -> None:
    got = _check_round_trip(PssStatus(state, mode, alpha, lam, overruns, rx_errors), unit, counter)
    assert isinstance(got, PssStatus)
    k = FrameKind.PSS_STATUS
    assert _within_one_lsb(got.alpha, alpha, _lsb(k, "alpha"))
    assert _within_one_lsb(got.forgetting_factor, lam, _lsb(k, "forgetting_factor"))
    assert (got.state, got.mode, got.overrun_count, got.rx_error_count) == (
        state,
        mode,
        overruns,
        rx_errors,
    )


@given(st.floats(allow_nan=True, allow_infinity=True), units)
def test_any_float_encodes_to_saturated_or_invalid(x: float, unit: int) -> None:
    got = _check_round_trip(PssInput(x, x, x), unit, 0)
    assert isinstance(got, PssInput)
    if not math.isfinite(x):
        assert math.isnan(got.delta_p) and math.isnan(got.v_t)
    else:
        lsb = _lsb(FrameKind.PSS_INPUT, "delta_p")
        assert _within_one_lsb(got.delta_p, min(max(x, -3.2767), 3.2767), lsb)
        assert _within_one_lsb(got.v_t, min(max(x, 0.0), 2.0), lsb)


# ---- fuzz: nothing but typed protocol errors, ever ------------------------------------------

frames = st.builds(
    can.Message,
    arbitration_id=st.one_of(
        st.integers(0, 0x7FF),
        st.integers(0, 0x1FFF_FFFF),
        st.sampled_from([s.frame_id for s in CODEC.database.specs]),
    ),
    is_extended_id=st.booleans(),
    is_remote_frame=st.booleans(),
    is_error_frame=st.booleans(),
    is_fd=st.booleans(),
    data=st.binary(max_size=64),
    check=st.just(False),
)


@settings(max_examples=2000)
@given(frames, st.one_of(st.none(), units))
def test_fuzz_decode_raises_only_protocol_errors(msg: can.Message, unit: int | None) -> None:
    with contextlib.suppress(ProtocolError):
        CODEC.decode(msg, unit=unit)


def _fix_crc(spec: MessageSpec, payload: bytes) -> bytes:
    data = bytearray(payload)
    crc = compute_profile2_crc(bytes(data), spec.data_ids[data[1] & 0x0F])
    assert crc is not None
    data[0] = crc
    return bytes(data)


@settings(max_examples=2000)
@given(st.sampled_from(CODEC.database.specs), st.binary(min_size=8, max_size=8))
def test_fuzz_payloads_with_valid_crc_decode_in_range_or_raise_range_error(
    spec: MessageSpec, payload: bytes
) -> None:
    """Past the CRC, a payload either decodes to in-range values or is a SignalRangeError."""
    data = _fix_crc(spec, payload)
    try:
        frame = CODEC.decode_frame(spec.frame_id, data)
    except SignalRangeError as exc:
        assert exc.counter == data[1] & 0x0F
        return
    for sig in spec.signals:
        value = _field(frame.value, sig.field)
        if sig.kind is SignalKind.ANALOG:
            lo, hi = sig.to_physical(sig.raw_min), sig.to_physical(sig.raw_max)
            assert math.isnan(value) or lo - sig.scale <= value <= hi + sig.scale
    # Re-encoding gives the same values (the payload may differ only in unused bits).
    again = CODEC.decode(CODEC.encode(frame.value, unit=spec.unit, counter=frame.counter))
    assert _nan_equal(again.value, frame.value)


def _field(value: Any, path: str) -> Any:
    for part in path.split("."):
        value = getattr(value, part)
    return value


def _nan_equal(a: FrameValue, b: FrameValue) -> bool:
    for name in type(a).__slots__:
        x, y = getattr(a, name), getattr(b, name)
        if not (x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y))):
            return False
    return True

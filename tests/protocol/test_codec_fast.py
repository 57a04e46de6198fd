"""The codec's compiled fast path against the cantools reference path, bit for bit.

Both codecs load the same ``pss.dbc``; for random payloads of every frame and unit the fast
decoder must give the same value or raise the same error type with the same fields, and the
fast encoder the same bytes. The table CRC is checked against cantools' (crccheck's)
``compute_profile2_crc`` for every Data ID.
"""

from __future__ import annotations

import math
from typing import Any

import pytest
from cantools.autosar.end_to_end import compute_profile2_crc
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol.codec import PssCodec, crc8h2f_profile2
from protocol.errors import ProtocolError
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
from tests.e2e_support import with_crc

FAST = PssCodec()
REF = PssCodec(FAST.database, fast=False)


def _all_ids() -> list[int]:
    return sorted(
        FAST.database.spec(kind, unit).frame_id for kind in FrameKind for unit in range(1, 16)
    )


def test_every_packaged_message_compiles() -> None:
    """All frames of pss.dbc are little-endian integers, so none falls back to cantools."""
    for kind in FrameKind:
        for unit in range(1, 16):
            assert FAST._layout(FAST.database.spec(kind, unit)) is not None
    assert REF._layout(REF.database.spec(FrameKind.PSS_INPUT, 1)) is None


@given(st.binary(min_size=2, max_size=64), st.integers(0, 255))
def test_table_crc_equals_cantools(payload: bytes, data_id: int) -> None:
    assert crc8h2f_profile2(payload, data_id) == compute_profile2_crc(payload, data_id)


def test_table_crc_every_data_id_of_the_database() -> None:
    payload = bytes(range(8))
    for kind in FrameKind:
        for unit in range(1, 16):
            for data_id in FAST.database.spec(kind, unit).data_ids:
                assert crc8h2f_profile2(payload, data_id) == compute_profile2_crc(payload, data_id)


def _outcome(codec: PssCodec, arbitration_id: int, data: bytes, unit: int | None) -> Any:
    try:
        frame = codec.decode_frame(arbitration_id, data, unit=unit)
    except ProtocolError as exc:
        return (type(exc).__name__, str(exc))
    return frame


def _with_crc(codec: PssCodec, arbitration_id: int, data: bytes) -> bytes:
    """``data`` with a correct CRC, so that the range checks behind the CRC are reached too."""
    if len(data) != codec.database.lookup(arbitration_id).length:
        return data
    return with_crc(codec, arbitration_id, data)


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, tuple):
        return a == b
    if (a.kind, a.unit, a.counter, a.arbitration_id) != (
        b.kind,
        b.unit,
        b.counter,
        b.arbitration_id,
    ):
        return False
    return _values_equal(a.value, b.value)


def _values_equal(x: Any, y: Any) -> bool:
    if type(x) is not type(y):
        return False
    if isinstance(x, float):
        return (math.isnan(x) and math.isnan(y)) or x == y
    if hasattr(x, "__dataclass_fields__"):
        return all(_values_equal(getattr(x, f), getattr(y, f)) for f in x.__dataclass_fields__)
    return bool(x == y)


@settings(max_examples=2000)
@given(
    st.sampled_from(_all_ids()),
    st.one_of(st.binary(min_size=8, max_size=8), st.binary(max_size=9)),  # mostly 8 bytes
    st.booleans(),
    st.one_of(st.none(), st.integers(1, 15)),
)
def test_fast_decode_equals_reference(
    arbitration_id: int, data: bytes, fix_crc: bool, unit: int | None
) -> None:
    if fix_crc:
        data = _with_crc(REF, arbitration_id, data)
    a = _outcome(FAST, arbitration_id, data, unit)
    b = _outcome(REF, arbitration_id, data, unit)
    assert _same(a, b), (a, b)


def _floats(lo: float, hi: float) -> st.SearchStrategy[float]:
    # beyond the range (saturated) and non-finite (INVALID) values too
    return st.one_of(st.floats(lo * 1.5, hi * 1.5), st.just(math.nan), st.just(math.inf))


values: st.SearchStrategy[FrameValue] = st.one_of(
    st.builds(PssInput, _floats(-3.3, 3.3), _floats(-0.033, 0.033), _floats(-0.5, 2.5)),
    st.builds(
        AvrPssCmd,
        _floats(-0.6, 0.6),
        st.sampled_from(list(PssMode)),
        st.builds(CommandFlags, *[st.booleans()] * 8),
    ),
    st.builds(
        PssStatus,
        st.sampled_from(list(PssState)),
        st.sampled_from(list(PssMode)),
        _floats(-2.5, 2.5),
        _floats(0.85, 1.05),
        overrun_count=st.integers(-5, 300),
        rx_error_count=st.integers(-5, 300),
    ),
)


@settings(max_examples=1000)
@given(values, st.integers(1, 15), st.integers(0, 15))
def test_fast_encode_equals_reference(value: FrameValue, unit: int, counter: int) -> None:
    a = FAST.encode(value, unit=unit, counter=counter)
    b = REF.encode(value, unit=unit, counter=counter)
    assert (a.arbitration_id, bytes(a.data), a.dlc) == (b.arbitration_id, bytes(b.data), b.dlc)


@pytest.mark.parametrize("codec", [FAST, REF], ids=["fast", "reference"])
def test_both_paths_reject_a_bad_crc(codec: PssCodec) -> None:
    msg = FAST.encode(PssInput(0.01, 1e-4, 1.0), unit=3, counter=7)
    data = bytearray(msg.data)
    data[0] ^= 0x01
    with pytest.raises(ProtocolError, match="CRC"):
        codec.decode_frame(msg.arbitration_id, bytes(data), unit=3)

"""Typed encode and decode of the frames in ``pss.dbc``, with E2E Profile 2 and range checks.

Encoding saturates every value to its signal range, sends non-finite analog values as the
signal's ``INVALID`` raw value, writes the alive counter and then the Profile 2 CRC.
Decoding checks, in this order: frame type and ID, the expected unit, the payload length, the
CRC, and every raw value against its range and value table (cantools' decode checks none of
these). Each failure raises a :class:`~protocol.errors.ProtocolError` subclass from
:mod:`protocol.errors`; no other exception escapes :meth:`PssCodec.decode` for any input.

Fast path: the control loop encodes and decodes a few frames every period, and cantools'
generic encode/decode plus crccheck's CRC cost ≈ 12 µs per decode and ≈ 26 µs per encode.
At construction the codec compiles each message whose signals are all little-endian
integers into a bit layout (shift, mask, sign) and uses a 256-entry table for the
CRC-8H2F of Profile 2; both give bit-identical results to the cantools path, which is kept
(``fast=False``) as the reference (``tests/protocol/test_codec_fast.py`` compares the two on
random payloads, every Data ID and every error).

Examples
--------
>>> from protocol.codec import default_codec
>>> from protocol.frames import PssInput
>>> codec = default_codec()
>>> msg = codec.encode(PssInput(delta_p=0.01, delta_omega=-2e-4, v_t=1.02), unit=1, counter=0)
>>> hex(msg.arbitration_id), len(msg.data)
('0x101', 8)
>>> frame = codec.decode(msg, unit=1)
>>> frame.counter, round(frame.value.delta_p, 4)
(0, 0.01)
"""

from __future__ import annotations

import functools
import math
import operator
from dataclasses import dataclass
from typing import Any, TypeVar

import can
from cantools.autosar.end_to_end import compute_profile2_crc

from protocol.dbc import (
    E2E_COUNTER_SIGNAL,
    E2E_CRC_SIGNAL,
    MessageSpec,
    PssDatabase,
    SignalKind,
    SignalSpec,
)
from protocol.errors import (
    E2ECrcError,
    FrameLengthError,
    ProtocolError,
    SignalRangeError,
    UnitMismatchError,
    UnknownFrameError,
)
from protocol.frames import (
    AvrPssCmd,
    CommandFlags,
    DecodedFrame,
    FrameKind,
    FrameValue,
    PssInput,
    PssStatus,
)

__all__ = ["COUNTER_MAX", "PssCodec", "crc8h2f_profile2", "default_codec"]

COUNTER_MAX = 15
"""Largest Profile 2 alive counter value; counters run 0..15 and wrap."""

T = TypeVar("T", PssInput, AvrPssCmd, PssStatus)

_KIND_OF: dict[type[Any], FrameKind] = {
    PssInput: FrameKind.PSS_INPUT,
    AvrPssCmd: FrameKind.AVR_PSS_CMD,
    PssStatus: FrameKind.PSS_STATUS,
}
_TYPE_OF: dict[FrameKind, type[Any]] = {kind: cls for cls, kind in _KIND_OF.items()}
_NESTED: dict[str, type[Any]] = {"flags": CommandFlags}


class PssCodec:
    """Encoder and decoder for every frame and unit of one :class:`PssDatabase`.

    Parameters
    ----------
    database:
        The loaded contract; the packaged ``pss.dbc`` when omitted.
    fast:
        Use the compiled bit layouts and the table CRC (default); ``False`` runs every frame
        through cantools and crccheck (the reference implementation).
    """

    def __init__(self, database: PssDatabase | None = None, *, fast: bool = True) -> None:
        self.database = database if database is not None else PssDatabase()
        self._fast = bool(fast)
        self._layouts: dict[str, _Layout | None] = {
            spec.name: _Layout.compile(spec) if self._fast else None for spec in self.database.specs
        }

    @property
    def fast(self) -> bool:
        """Whether the compiled layouts are in use (fixed at construction)."""
        return self._fast

    def _layout(self, spec: MessageSpec) -> _Layout | None:
        return self._layouts.get(spec.name)

    def encode(self, value: FrameValue, *, unit: int, counter: int) -> can.Message:
        """Encode one frame for ``unit`` with alive counter ``counter``.

        Parameters
        ----------
        value:
            Physical values. Out-of-range values are saturated to the signal range;
            non-finite analog values are sent as ``INVALID``; counts are saturated to 0..255.
        unit:
            Generator unit, 1..15.
        counter:
            Alive counter 0..15 (see :class:`protocol.e2e.SequenceCounter`).

        Returns
        -------
        can.Message
            Classic CAN data frame, standard ID, payload length from the DBC, CRC applied.

        Raises
        ------
        UnknownFrameError
            If the database has no such frame for ``unit``.
        SignalRangeError
            If ``counter`` is outside 0..15 or an enum field holds a value not in the table.
        TypeError
            If ``value`` is not a frame dataclass.
        """
        kind = _KIND_OF.get(type(value))
        if kind is None:
            raise TypeError(f"not a frame value: {type(value).__name__}")
        spec = self.database.spec(kind, unit)
        if isinstance(counter, bool) or not 0 <= operator.index(counter) <= COUNTER_MAX:
            raise SignalRangeError(E2E_COUNTER_SIGNAL, int(counter), 0, COUNTER_MAX)
        layout = self._layout(spec)
        if layout is not None:
            payload = layout.encode(
                [_to_raw(sig, _get_field(value, sig.field)) for sig in spec.signals],
                int(counter),
            )
            payload[0] = crc8h2f_profile2(payload, spec.data_ids[int(counter)])
        else:
            raw: dict[str, int] = {E2E_CRC_SIGNAL: 0, E2E_COUNTER_SIGNAL: int(counter)}
            for sig in spec.signals:
                raw[sig.name] = _to_raw(sig, _get_field(value, sig.field))
            payload = bytearray(spec.message.encode(raw, scaling=False, strict=True))
            payload[0] = _crc(spec, payload, int(counter))
        return can.Message(
            arbitration_id=spec.frame_id,
            is_extended_id=spec.is_extended_id,
            data=payload,
            dlc=spec.length,
            is_rx=False,
        )

    def decode(self, msg: can.Message, *, unit: int | None = None) -> DecodedFrame[FrameValue]:
        """Decode and check one received frame.

        Parameters
        ----------
        msg:
            Any message from a bus, including error, remote and CAN FD frames.
        unit:
            When given, a frame of another unit raises :class:`UnitMismatchError`.

        Returns
        -------
        DecodedFrame
            Kind, unit, alive counter and physical values (NaN for ``INVALID``).

        Raises
        ------
        UnknownFrameError
            Error, remote or FD frame, or an ID not in the database.
        UnitMismatchError
            A frame of another unit than ``unit``.
        FrameLengthError
            Payload length differs from the DBC.
        E2ECrcError
            Profile 2 CRC mismatch.
        SignalRangeError
            A raw value outside its range and value table.
        """
        arbitration_id = int(msg.arbitration_id)
        if msg.is_error_frame:
            raise UnknownFrameError(arbitration_id, "error frame")
        if msg.is_remote_frame:
            raise UnknownFrameError(arbitration_id, "remote frame")
        if msg.is_fd:
            raise UnknownFrameError(arbitration_id, "CAN FD frame; the contract is classic CAN")
        return self.decode_frame(
            arbitration_id,
            bytes(msg.data or b""),
            is_extended_id=bool(msg.is_extended_id),
            unit=unit,
        )

    def decode_as(
        self, msg: can.Message, value_type: type[T], *, unit: int | None = None
    ) -> DecodedFrame[T]:
        """Like :meth:`decode`, and also require the frame to carry ``value_type``.

        Raises
        ------
        UnknownFrameError
            Additionally when the frame is another kind than ``value_type``.
        """
        frame = self.decode(msg, unit=unit)
        if not isinstance(frame.value, value_type):
            raise UnknownFrameError(
                frame.arbitration_id,
                f"is {frame.kind.value}, expected {_KIND_OF[value_type].value}",
            )
        return DecodedFrame(
            frame.kind, frame.unit, frame.counter, frame.value, frame.arbitration_id
        )

    def decode_frame(
        self,
        arbitration_id: int,
        data: bytes | bytearray,
        *,
        is_extended_id: bool = False,
        unit: int | None = None,
    ) -> DecodedFrame[FrameValue]:
        """Decode a data frame given as identifier and payload; see :meth:`decode`."""
        spec = self.database.lookup(arbitration_id, is_extended_id)
        if unit is not None and spec.unit != unit:
            raise UnitMismatchError(arbitration_id, spec.unit, unit)
        payload = bytes(data)
        if len(payload) != spec.length:
            raise FrameLengthError(arbitration_id, spec.length, len(payload))
        layout = self._layout(spec)
        values: list[int]
        if layout is not None:
            counter, received_crc, values = layout.decode(payload)
            expected_crc = crc8h2f_profile2(payload, spec.data_ids[counter])
        else:
            try:
                raw = spec.message.decode(payload, decode_choices=False, scaling=False)
            except Exception as exc:  # length is checked; anything left is a cantools surprise
                raise ProtocolError(f"frame 0x{arbitration_id:X}: cannot decode: {exc}") from exc
            counter = int(raw[E2E_COUNTER_SIGNAL])
            received_crc = int(raw[E2E_CRC_SIGNAL])
            expected_crc = _crc(spec, payload, counter)
            values = [int(raw[sig.name]) for sig in spec.signals]
        if received_crc != expected_crc:
            raise E2ECrcError(arbitration_id, counter, expected_crc, received_crc)
        fields: dict[str, Any] = {}
        for sig, value in zip(spec.signals, values, strict=True):
            if not sig.raw_in_range(value):
                raise SignalRangeError(sig.name, value, sig.raw_min, sig.raw_max, counter)
            _set_field(fields, sig.field, _from_raw(sig, value))
        return DecodedFrame(
            kind=spec.kind,
            unit=spec.unit,
            counter=counter,
            value=_build(_TYPE_OF[spec.kind], fields),
            arbitration_id=arbitration_id,
        )


@functools.cache
def default_codec() -> PssCodec:
    """The codec for the packaged ``pss.dbc``, loaded once per process."""
    return PssCodec()


def _crc8h2f_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x2F) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC8H2F = _crc8h2f_table()


def crc8h2f_profile2(payload: bytes | bytearray, data_id: int) -> int:
    """AUTOSAR E2E Profile 2 CRC: CRC-8H2F (poly 0x2F, init and final XOR 0xFF) over
    ``payload[1:]`` and then ``data_id``; table driven, equal to cantools'
    ``compute_profile2_crc`` for every payload of two or more bytes.
    """
    table = _CRC8H2F
    crc = 0xFF
    for byte in memoryview(payload)[1:]:
        crc = table[crc ^ byte]
    return table[crc ^ (data_id & 0xFF)] ^ 0xFF


@dataclass(frozen=True, slots=True)
class _Layout:
    """Bit layout of one message whose signals are all little-endian integers.

    ``fields`` holds (shift, mask, sign bit or 0) per payload signal, in the order of
    ``MessageSpec.signals``; ``crc`` and ``counter`` the same for the E2E signals.
    """

    length: int
    names: tuple[str, ...]
    crc: tuple[int, int, int]
    counter: tuple[int, int, int]
    fields: tuple[tuple[int, int, int], ...]

    @classmethod
    def compile(cls, spec: MessageSpec) -> _Layout | None:
        """The layout of ``spec``, or ``None`` when any signal is big-endian or a float."""
        by_name = {s.name: s for s in spec.message.signals}

        def bits(name: str) -> tuple[int, int, int] | None:
            s = by_name[name]
            if s.byte_order != "little_endian" or s.is_float:
                return None
            if s.start + s.length > 8 * spec.length:
                return None
            sign = 1 << (s.length - 1) if s.is_signed else 0
            return (int(s.start), (1 << s.length) - 1, sign)

        crc, counter = bits(E2E_CRC_SIGNAL), bits(E2E_COUNTER_SIGNAL)
        fields = [bits(sig.name) for sig in spec.signals]
        if crc is None or counter is None or any(f is None for f in fields):
            return None
        return cls(
            spec.length,
            tuple(sig.name for sig in spec.signals),
            crc,
            counter,
            tuple(f for f in fields if f is not None),
        )

    def decode(self, payload: bytes) -> tuple[int, int, list[int]]:
        """(counter, CRC, raw signal values) of a payload of the right length."""
        x = int.from_bytes(payload, "little")
        values = []
        for shift, mask, sign in self.fields:
            v = (x >> shift) & mask
            if sign and v & sign:
                v -= sign << 1
            values.append(v)
        cs, cm, _ = self.counter
        rs, rm, _ = self.crc
        return (x >> cs) & cm, (x >> rs) & rm, values

    def encode(self, values: list[int], counter: int) -> bytearray:
        """Payload with the counter and raw values in place and a zero CRC field.

        Raises
        ------
        SignalRangeError
            A raw value that does not fit its bits (the callers saturate, so never in use).
        """
        cs, cm, _ = self.counter
        x = (counter & cm) << cs
        for name, (shift, mask, sign), v in zip(self.names, self.fields, values, strict=True):
            lo, hi = (-sign, sign - 1) if sign else (0, mask)
            if not lo <= v <= hi:
                raise SignalRangeError(name, v, lo, hi)
            x |= (v & mask) << shift
        return bytearray(x.to_bytes(self.length, "little"))


def _crc(spec: MessageSpec, payload: bytes | bytearray, counter: int) -> int:
    crc = compute_profile2_crc(bytes(payload), spec.data_ids[counter])
    if crc is None:  # only for payloads shorter than 2 bytes, which the DBC rules out
        raise ProtocolError(f"{spec.name}: payload too short for E2E Profile 2")
    return int(crc)


def _to_raw(sig: SignalSpec, value: Any) -> int:
    if sig.kind is SignalKind.ANALOG:
        x = float(value)
        if not math.isfinite(x):
            assert sig.invalid_raw is not None
            return sig.invalid_raw
        lo, hi = sig.to_physical(sig.raw_min), sig.to_physical(sig.raw_max)
        raw = round((min(max(x, lo), hi) - sig.offset) / sig.scale)
        return min(max(raw, sig.raw_min), sig.raw_max)
    if sig.kind is SignalKind.ENUM:
        raw = operator.index(value)
        if raw not in sig.choices:
            raise SignalRangeError(sig.name, raw, sig.raw_min, sig.raw_max)
        return raw
    if sig.kind is SignalKind.FLAG:
        return 1 if value else 0
    return min(max(operator.index(value), sig.raw_min), sig.raw_max)


def _from_raw(sig: SignalSpec, raw: int) -> Any:
    if sig.kind is SignalKind.ANALOG:
        return math.nan if raw == sig.invalid_raw else sig.to_physical(raw)
    if sig.kind is SignalKind.ENUM:
        assert sig.enum_type is not None
        return sig.enum_type(raw)
    if sig.kind is SignalKind.FLAG:
        return bool(raw)
    return raw


def _get_field(value: Any, path: str) -> Any:
    for part in path.split("."):
        value = getattr(value, part)
    return value


def _set_field(fields: dict[str, Any], path: str, value: Any) -> None:
    head, _, rest = path.partition(".")
    if rest:
        fields.setdefault(head, {})[rest] = value
    else:
        fields[head] = value


def _build(cls: type[Any], fields: dict[str, Any]) -> Any:
    for name, nested in _NESTED.items():
        if isinstance(fields.get(name), dict):
            fields[name] = nested(**fields[name])
    return cls(**fields)

"""Load ``pss.dbc`` once, strictly, and check it against the rules the codec relies on.

The DBC is the only frame definition. This module reads from it, per message: the frame
kind and unit (attributes ``PssFrame``, ``PssUnit``), the 16 E2E Data IDs (attribute
``E2EDataIDs``) and, per signal, the raw range, the reserved ``INVALID`` raw value and the
value table. Python holds only the names that tie a dataclass field to a DBC signal
(:data:`FIELD_SIGNALS`); any disagreement with the file is a :class:`DatabaseError` at load.
"""

from __future__ import annotations

import enum
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cantools

from protocol.errors import DatabaseError, UnknownFrameError
from protocol.frames import FrameKind, PssMode, PssState

__all__ = [
    "DBC_PATH",
    "E2E_COUNTER_SIGNAL",
    "E2E_CRC_SIGNAL",
    "FIELD_SIGNALS",
    "MessageSpec",
    "PssDatabase",
    "SignalKind",
    "SignalSpec",
]

DBC_PATH = Path(__file__).with_name("pss.dbc")
"""The contract shipped with the package."""

E2E_CRC_SIGNAL = "E2E_CRC"
E2E_COUNTER_SIGNAL = "E2E_Counter"
INVALID_NAME = "INVALID"
_DATA_IDS_PER_MESSAGE = 16


class SignalKind(enum.Enum):
    """How a dataclass field is carried by its signal."""

    ANALOG = "analog"
    """``float``, scaled, saturated on encode, with one ``INVALID`` raw for non-finite."""
    ENUM = "enum"
    """An :class:`enum.IntEnum` whose members equal the signal's value table."""
    FLAG = "flag"
    """``bool`` in a one-bit signal."""
    COUNT = "count"
    """Non-negative ``int``, saturated on encode."""


_Field = tuple[str, str, SignalKind, type[enum.IntEnum] | None]

FIELD_SIGNALS: Mapping[FrameKind, tuple[_Field, ...]] = {
    FrameKind.PSS_INPUT: (
        ("delta_p", "DeltaP", SignalKind.ANALOG, None),
        ("delta_omega", "DeltaOmega", SignalKind.ANALOG, None),
        ("v_t", "Vt", SignalKind.ANALOG, None),
        ("cmd_echo", "CmdEcho", SignalKind.COUNT, None),
    ),
    FrameKind.AVR_PSS_CMD: (
        ("vs", "Vs", SignalKind.ANALOG, None),
        ("mode", "Mode", SignalKind.ENUM, PssMode),
        ("flags.input_lost", "FlagInputLost", SignalKind.FLAG, None),
        ("flags.input_invalid", "FlagInputInvalid", SignalKind.FLAG, None),
        ("flags.ident_frozen", "FlagIdentFrozen", SignalKind.FLAG, None),
        ("flags.ident_diverged", "FlagIdentDiverged", SignalKind.FLAG, None),
        ("flags.vs_limited", "FlagVsLimited", SignalKind.FLAG, None),
        ("flags.rate_limited", "FlagRateLimited", SignalKind.FLAG, None),
        ("flags.overrun", "FlagOverrun", SignalKind.FLAG, None),
        ("flags.ramping", "FlagRamping", SignalKind.FLAG, None),
    ),
    FrameKind.PSS_STATUS: (
        ("state", "State", SignalKind.ENUM, PssState),
        ("mode", "Mode", SignalKind.ENUM, PssMode),
        ("alpha", "Alpha", SignalKind.ANALOG, None),
        ("forgetting_factor", "Lambda", SignalKind.ANALOG, None),
        ("overrun_count", "OverrunCount", SignalKind.COUNT, None),
        ("rx_error_count", "RxErrorCount", SignalKind.COUNT, None),
    ),
}
"""Per frame: (dataclass field path, DBC signal name, kind, enum class)."""


@dataclass(frozen=True, slots=True)
class SignalSpec:
    """One payload signal as the codec uses it (all limits in raw integer units).

    Parameters
    ----------
    name:
        DBC signal name.
    field:
        Dataclass field path, ``"flags.vs_limited"`` for a nested field.
    kind:
        How the field is carried.
    raw_min, raw_max:
        Raw value of the DBC minimum and maximum.
    scale, offset:
        Physical value = raw * scale + offset.
    invalid_raw:
        Raw value named ``INVALID`` (``ANALOG`` only), else ``None``.
    enum_type:
        Enum class of an ``ENUM`` signal, else ``None``.
    choices:
        Raw values of the value table (``ENUM`` only).
    """

    name: str
    field: str
    kind: SignalKind
    raw_min: int
    raw_max: int
    scale: float
    offset: float
    invalid_raw: int | None
    enum_type: type[enum.IntEnum] | None
    choices: frozenset[int]

    def to_physical(self, raw: int) -> float:
        """Physical value of an in-range raw value, in the signal's unit."""
        return raw * self.scale + self.offset

    def raw_in_range(self, raw: int) -> bool:
        """Whether a decoded raw value is acceptable (range, value table or ``INVALID``)."""
        if self.kind is SignalKind.ENUM:
            return raw in self.choices
        return self.raw_min <= raw <= self.raw_max or raw == self.invalid_raw


@dataclass(frozen=True, slots=True)
class MessageSpec:
    """One DBC message: a frame kind for one unit.

    Parameters
    ----------
    kind, unit:
        Frame kind and generator unit, from the DBC attributes.
    frame_id:
        CAN identifier (base ID + unit, see the DBC's global comment).
    is_extended_id:
        Whether the identifier is 29-bit (always ``False`` in ``pss.dbc``).
    length:
        Payload length in bytes.
    data_ids:
        The 16 Profile 2 Data IDs, indexed by the alive counter.
    signals:
        Payload signals, without the E2E CRC and counter.
    message:
        The cantools message, for encoding and decoding.
    """

    kind: FrameKind
    unit: int
    frame_id: int
    is_extended_id: bool
    length: int
    data_ids: tuple[int, ...]
    signals: tuple[SignalSpec, ...]
    message: Any

    @property
    def name(self) -> str:
        """DBC message name, e.g. ``"PSS_INPUT_U01"``."""
        return str(self.message.name)


class PssDatabase:
    """``pss.dbc`` loaded strictly and checked; lookups by (kind, unit) and by CAN ID.

    Parameters
    ----------
    path:
        DBC file; the packaged ``pss.dbc`` by default.

    Raises
    ------
    DatabaseError
        If the file cannot be read or parsed, or breaks a codec rule.
    """

    def __init__(self, path: str | os.PathLike[str] = DBC_PATH) -> None:
        self.path = Path(path)
        try:
            database = cantools.database.load_file(str(self.path), strict=True)
        except Exception as exc:  # cantools raises many types: parse, OSError, ValueError
            raise DatabaseError(f"{self.path}: cannot load: {exc}") from exc
        if not isinstance(database, cantools.database.can.Database):
            raise DatabaseError(f"{self.path}: not a CAN database")
        self.database = database
        """The cantools database (for tools such as ``cantools monitor``)."""
        specs = [_message_spec(m) for m in database.messages]
        self._by_key: dict[tuple[FrameKind, int], MessageSpec] = {}
        self._by_id: dict[tuple[bool, int], MessageSpec] = {}
        for spec in specs:
            key = (spec.kind, spec.unit)
            if key in self._by_key:
                raise DatabaseError(f"{spec.name}: second {spec.kind.value} for unit {spec.unit}")
            self._by_key[key] = spec
            self._by_id[(spec.is_extended_id, spec.frame_id)] = spec
        self.specs: tuple[MessageSpec, ...] = tuple(specs)
        self.units: tuple[int, ...] = tuple(sorted({s.unit for s in specs}))

    def spec(self, kind: FrameKind, unit: int) -> MessageSpec:
        """The message for ``kind`` and ``unit``.

        Raises
        ------
        UnknownFrameError
            If the database has no such message.
        """
        try:
            return self._by_key[(kind, unit)]
        except KeyError:
            raise UnknownFrameError(
                None, f"{kind.value} for unit {unit!r} is not in {self.path.name}"
            ) from None

    def lookup(self, arbitration_id: int, is_extended_id: bool = False) -> MessageSpec:
        """The message with this CAN identifier.

        Raises
        ------
        UnknownFrameError
            If no message has this identifier.
        """
        spec = self._by_id.get((bool(is_extended_id), arbitration_id))
        if spec is None:
            kind = "extended" if is_extended_id else "standard"
            raise UnknownFrameError(arbitration_id, f"no {kind}-ID message in {self.path.name}")
        return spec

    def frame_id(self, kind: FrameKind, unit: int) -> int:
        """CAN identifier of ``kind`` for ``unit``."""
        return self.spec(kind, unit).frame_id


def _message_spec(message: Any) -> MessageSpec:
    name = str(message.name)
    if message.is_container or message.is_multiplexed() or message.is_fd:
        raise DatabaseError(f"{name}: containers, multiplexing and CAN FD are not supported")
    attrs = message.dbc.attributes if message.dbc is not None else {}
    kind = _kind_attribute(name, attrs)
    unit = _int_attribute(name, attrs, "PssUnit")
    data_ids = _data_ids(name, attrs)
    by_name = {s.name: s for s in message.signals}
    _check_e2e_signals(name, by_name)
    fields = FIELD_SIGNALS[kind]
    expected = {E2E_CRC_SIGNAL, E2E_COUNTER_SIGNAL} | {sig for _, sig, _, _ in fields}
    if set(by_name) != expected:
        raise DatabaseError(
            f"{name}: signals {sorted(by_name)} differ from the codec's {sorted(expected)}"
        )
    signals = tuple(_signal_spec(name, by_name[sig], fld, sk, et) for fld, sig, sk, et in fields)
    return MessageSpec(
        kind=kind,
        unit=unit,
        frame_id=int(message.frame_id),
        is_extended_id=bool(message.is_extended_frame),
        length=int(message.length),
        data_ids=data_ids,
        signals=signals,
        message=message,
    )


def _kind_attribute(name: str, attrs: Mapping[str, Any]) -> FrameKind:
    if "PssFrame" not in attrs:
        raise DatabaseError(f"{name}: attribute PssFrame missing")
    attr = attrs["PssFrame"]
    choices = list(attr.definition.choices or [])
    value = attr.value
    label = choices[value] if isinstance(value, int) and 0 <= value < len(choices) else value
    try:
        return FrameKind(str(label))
    except ValueError:
        raise DatabaseError(f"{name}: PssFrame {label!r} is not a known frame") from None


def _int_attribute(name: str, attrs: Mapping[str, Any], key: str) -> int:
    if key not in attrs or not isinstance(attrs[key].value, int):
        raise DatabaseError(f"{name}: integer attribute {key} missing")
    return int(attrs[key].value)


def _data_ids(name: str, attrs: Mapping[str, Any]) -> tuple[int, ...]:
    if "E2EDataIDs" not in attrs:
        raise DatabaseError(f"{name}: attribute E2EDataIDs missing")
    text = str(attrs["E2EDataIDs"].value)
    try:
        ids = tuple(int(part, 0) for part in text.split(","))
    except ValueError:
        raise DatabaseError(f"{name}: E2EDataIDs {text!r} is not a list of integers") from None
    if len(ids) != _DATA_IDS_PER_MESSAGE or not all(0 <= i <= 0xFF for i in ids):
        raise DatabaseError(f"{name}: E2EDataIDs needs 16 values in 0..255, got {text!r}")
    return ids


def _check_e2e_signals(name: str, by_name: Mapping[str, Any]) -> None:
    # cantools' Profile 2 helpers read the CRC from byte 0 and the counter from the low
    # nibble of byte 1; the DBC must put them there.
    for sig, start, length in ((E2E_CRC_SIGNAL, 0, 8), (E2E_COUNTER_SIGNAL, 8, 4)):
        s = by_name.get(sig)
        if s is None:
            raise DatabaseError(f"{name}: signal {sig} missing")
        layout = (s.start, s.length, s.byte_order, s.is_signed)
        if layout != (start, length, "little_endian", False):
            raise DatabaseError(
                f"{name}: {sig} must be unsigned, little-endian, bits {start}+{length}"
            )


def _signal_spec(
    message: str, s: Any, field: str, kind: SignalKind, enum_type: type[enum.IntEnum] | None
) -> SignalSpec:
    where = f"{message}.{s.name}"
    if s.is_float or s.minimum is None or s.maximum is None:
        raise DatabaseError(f"{where}: needs an integer raw value and a minimum and maximum")
    scale, offset = float(s.scale), float(s.offset)
    raw_min, raw_max = (
        _raw_limit(where, s.minimum, scale, offset),
        _raw_limit(where, s.maximum, scale, offset),
    )
    bits_lo, bits_hi = (
        (-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1)
        if s.is_signed
        else (
            0,
            (1 << s.length) - 1,
        )
    )
    if not bits_lo <= raw_min <= raw_max <= bits_hi:
        raise DatabaseError(f"{where}: range [{s.minimum}, {s.maximum}] does not fit the bits")
    table = {int(raw): str(label) for raw, label in (s.choices or {}).items()}
    invalid_raw: int | None = None
    if kind is SignalKind.ANALOG:
        if list(table.values()) != [INVALID_NAME]:
            raise DatabaseError(f"{where}: an analog signal needs exactly one {INVALID_NAME} value")
        invalid_raw = next(iter(table))
        if raw_min <= invalid_raw <= raw_max or not bits_lo <= invalid_raw <= bits_hi:
            raise DatabaseError(f"{where}: {INVALID_NAME} must lie outside the range, in the bits")
    elif kind is SignalKind.ENUM:
        assert enum_type is not None
        members = {int(m.value): m.name for m in enum_type}
        if table != members:
            raise DatabaseError(f"{where}: value table {table} differs from {enum_type.__name__}")
        if not all(raw_min <= raw <= raw_max for raw in table):
            raise DatabaseError(f"{where}: value table outside the signal range")
    elif table or (kind is SignalKind.FLAG and (s.length, raw_min, raw_max) != (1, 0, 1)):
        raise DatabaseError(f"{where}: flags are one bit 0..1 and counts have no value table")
    if kind in (SignalKind.FLAG, SignalKind.COUNT) and (scale, offset) != (1.0, 0.0):
        raise DatabaseError(f"{where}: flags and counts are unscaled")
    return SignalSpec(
        name=str(s.name),
        field=field,
        kind=kind,
        raw_min=raw_min,
        raw_max=raw_max,
        scale=scale,
        offset=offset,
        invalid_raw=invalid_raw,
        enum_type=enum_type,
        choices=frozenset(table) if kind is SignalKind.ENUM else frozenset(),
    )


def _raw_limit(where: str, physical: float, scale: float, offset: float) -> int:
    raw = (float(physical) - offset) / scale
    nearest = round(raw)
    if not math.isfinite(raw) or abs(raw - nearest) > 1e-6:
        raise DatabaseError(f"{where}: limit {physical} is not a whole number of LSBs")
    return int(nearest)

"""Typed errors of the CAN contract, and the root of the project's exception tree.

``protocol`` is the bottom layer and imports nothing of the project, so the root class
:class:`PssError` and the two kinds of error every layer raises, :class:`ConfigError` and
:class:`ProtocolError`, live here; :mod:`firmware_py.errors` re-exports them (the same
classes) with the rest of the tree. Every error the codec raises derives from
:class:`ProtocolError` (a :class:`PssError` and a :class:`ValueError`), so a receive path can
catch exactly one class, count the event and go on. :class:`BusError` covers failures to open
a bus; it is a :class:`PssError` and an :class:`OSError`.
"""

from __future__ import annotations

__all__ = [
    "BusError",
    "ConfigError",
    "DatabaseError",
    "E2ECrcError",
    "FrameLengthError",
    "ProtocolError",
    "PssError",
    "SignalRangeError",
    "UnitMismatchError",
    "UnknownFrameError",
]


class PssError(Exception):
    """Base class of every error raised on purpose by this project (all layers)."""


class ConfigError(PssError, ValueError):
    """A configuration value is missing, has the wrong type or is out of range.

    Parameters
    ----------
    field:
        Dotted path of the offending field, e.g. ``"identifier.lambda_min"``.
    message:
        What is wrong with it, in words a person can act on.
    """

    def __init__(self, field: str, message: str) -> None:
        self.field = field
        self.message = message
        super().__init__(f"{field}: {message}")


class ProtocolError(PssError, ValueError):
    """A CAN frame could not be encoded or decoded under the contract in ``pss.dbc``."""


class DatabaseError(ProtocolError):
    """``pss.dbc`` cannot be loaded, or it breaks a rule the codec relies on.

    Raised once, when the database is loaded; never while encoding or decoding.
    """


class UnknownFrameError(ProtocolError):
    """A frame is not part of the contract: unknown or extended ID, error, remote or FD frame.

    Parameters
    ----------
    arbitration_id:
        CAN identifier of the offending frame; ``None`` when encoding for a unit that the
        database does not hold.
    message:
        What is wrong with it.
    """

    def __init__(self, arbitration_id: int | None, message: str) -> None:
        self.arbitration_id = arbitration_id
        where = "frame" if arbitration_id is None else f"frame 0x{arbitration_id:X}"
        super().__init__(f"{where}: {message}")


class UnitMismatchError(UnknownFrameError):
    """A known frame that belongs to another generator unit than the one expected.

    Parameters
    ----------
    arbitration_id:
        CAN identifier of the frame.
    unit:
        Unit the frame belongs to.
    expected_unit:
        Unit the receiver serves.
    """

    def __init__(self, arbitration_id: int, unit: int, expected_unit: int) -> None:
        self.unit = unit
        self.expected_unit = expected_unit
        super().__init__(arbitration_id, f"belongs to unit {unit}, expected unit {expected_unit}")


class FrameLengthError(ProtocolError):
    """A frame's payload length differs from the DLC in ``pss.dbc``.

    Parameters
    ----------
    arbitration_id:
        CAN identifier of the frame.
    expected:
        Payload length in bytes from the database.
    actual:
        Payload length in bytes received.
    """

    def __init__(self, arbitration_id: int, expected: int, actual: int) -> None:
        self.arbitration_id = arbitration_id
        self.expected = expected
        self.actual = actual
        super().__init__(
            f"frame 0x{arbitration_id:X}: payload is {actual} bytes, expected {expected}"
        )


class E2ECrcError(ProtocolError):
    """The AUTOSAR E2E Profile 2 CRC of a frame does not match its payload and Data ID.

    Parameters
    ----------
    arbitration_id:
        CAN identifier of the frame.
    counter:
        Alive counter read from the (untrusted) payload, 0..15.
    expected:
        CRC computed over the received payload.
    actual:
        CRC byte received.
    """

    def __init__(self, arbitration_id: int, counter: int, expected: int, actual: int) -> None:
        self.arbitration_id = arbitration_id
        self.counter = counter
        self.expected = expected
        self.actual = actual
        super().__init__(
            f"frame 0x{arbitration_id:X}: E2E CRC 0x{actual:02X} received, "
            f"0x{expected:02X} computed (counter {counter})"
        )


class SignalRangeError(ProtocolError):
    """A raw signal value lies outside the signal's range and value table.

    Raised by decoding (the CRC was good, the content is not) and by encoding for an alive
    counter or unit outside its range.

    Parameters
    ----------
    signal:
        Signal name as in ``pss.dbc``.
    raw:
        Offending raw (integer) value.
    raw_min, raw_max:
        Allowed raw range, inclusive.
    counter:
        Alive counter of the frame when the error comes from decoding, else ``None``; a
        receiver may still feed it to its E2E check.
    """

    def __init__(
        self, signal: str, raw: int, raw_min: int, raw_max: int, counter: int | None = None
    ) -> None:
        self.signal = signal
        self.raw = raw
        self.raw_min = raw_min
        self.raw_max = raw_max
        self.counter = counter
        super().__init__(f"signal {signal}: raw value {raw} outside [{raw_min}, {raw_max}]")


class BusError(PssError, OSError):
    """A CAN bus could not be opened (missing interface, driver or channel)."""

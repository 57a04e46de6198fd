"""Physical values of the three frames in ``pss.dbc``, as typed frozen dataclasses.

The dataclasses carry engineering values only (per unit, dimensionless factors, enums, counts);
bit positions, scales and ranges live in ``pss.dbc`` alone. The enum values must equal the
DBC value tables: :class:`protocol.dbc.PssDatabase` checks that when it loads the file.

Non-finite values
-----------------
Every ``float`` field maps to a DBC signal with one reserved raw value named ``INVALID``.
Encoding a non-finite value (NaN, +inf, -inf) sends ``INVALID``; decoding ``INVALID`` gives
``math.nan``. A receiver therefore sees NaN exactly when the sender had no valid value.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Generic, TypeVar

__all__ = [
    "AvrPssCmd",
    "CommandFlags",
    "DecodedFrame",
    "FrameKind",
    "FrameValue",
    "PssInput",
    "PssMode",
    "PssState",
    "PssStatus",
]


class FrameKind(enum.Enum):
    """The three frames of the contract; values are the DBC ``PssFrame`` attribute names."""

    PSS_INPUT = "PSS_INPUT"
    AVR_PSS_CMD = "AVR_PSS_CMD"
    PSS_STATUS = "PSS_STATUS"


class PssMode(enum.IntEnum):
    """Operating mode of the stabilizer (DBC signal ``Mode``)."""

    OFF = 0
    CPSS = 1
    APSS = 2
    FAILSAFE = 3


class PssState(enum.IntEnum):
    """Controller state reported in PSS_STATUS (DBC signal ``State``)."""

    STARTING = 0
    WARMUP = 1
    RUNNING = 2
    DEGRADED = 3
    FAILSAFE = 4
    STOPPING = 5


@dataclass(frozen=True, slots=True)
class PssInput:
    """Measurement frame PSS_INPUT, plant to PSS, once per sampling period.

    Parameters
    ----------
    delta_p:
        Active-power deviation ΔP, pu on the machine base, range ±3.2767, LSB 1e-4.
    delta_omega:
        Rotor speed deviation Δω, pu, range ±0.032767, LSB 1e-6.
    v_t:
        Terminal voltage magnitude V_t, pu, range 0..2, LSB 1e-4.
    cmd_echo:
        E2E alive counter (0..15) of the last AVR_PSS_CMD the AVR applied, echoed by the
        plant side so that the PSS can measure the loop's round trip in its own clock
        (0 until a command has been applied).
    """

    delta_p: float
    delta_omega: float
    v_t: float
    cmd_echo: int = 0


@dataclass(frozen=True, slots=True)
class CommandFlags:
    """Status flag bits of AVR_PSS_CMD (one DBC signal each, ``Flag*``)."""

    input_lost: bool = False
    """No valid PSS_INPUT within the configured number of periods."""
    input_invalid: bool = False
    """E2E state of PSS_INPUT not VALID, or the held sample is a substitute."""
    ident_frozen: bool = False
    """Identifier update suspended."""
    ident_diverged: bool = False
    """Identifier rejected as diverged or non-finite."""
    vs_limited: bool = False
    """Vs held at its output limit."""
    rate_limited: bool = False
    """Vs limited by the rate limit."""
    overrun: bool = False
    """Deadline overrun since the last command."""
    ramping: bool = False
    """Vs ramping towards zero."""


@dataclass(frozen=True, slots=True)
class AvrPssCmd:
    """Command frame AVR_PSS_CMD, PSS to AVR, once per sampling period.

    Parameters
    ----------
    vs:
        Stabilizing signal V_s at the AVR summing junction, pu, LSB 2e-5, within the
        contracted range of ``pss.dbc`` (±0.1 pu; the encoder saturates to it and the AVR
        rejects a frame beyond it). NaN (sent as ``INVALID``) tells the AVR to use 0.
    mode:
        Operating mode.
    flags:
        Status flags.
    """

    vs: float
    mode: PssMode
    flags: CommandFlags = CommandFlags()


@dataclass(frozen=True, slots=True)
class PssStatus:
    """Low-rate status frame PSS_STATUS, PSS to monitors and AVR.

    Parameters
    ----------
    state:
        Controller state.
    mode:
        Operating mode.
    alpha:
        Pole-shift factor α (dimensionless), range ±2, LSB 1e-3; NaN when not applicable.
    forgetting_factor:
        RLS forgetting factor λ (dimensionless), range 0.9..1, LSB 2.5e-5; NaN when not
        applicable.
    overrun_count:
        Deadline overruns since start, 0..255 (saturating).
    rx_error_count:
        Rejected received frames since start, 0..255 (saturating).
    """

    state: PssState
    mode: PssMode
    alpha: float
    forgetting_factor: float
    overrun_count: int = 0
    rx_error_count: int = 0


FrameValue = PssInput | AvrPssCmd | PssStatus
"""Any frame's physical values."""

T = TypeVar("T", bound=FrameValue)


@dataclass(frozen=True, slots=True)
class DecodedFrame(Generic[T]):
    """A frame that passed every check: ID, length, E2E CRC and signal ranges.

    Parameters
    ----------
    kind:
        Which frame it is.
    unit:
        Generator unit number from the CAN ID, 1..15.
    counter:
        E2E alive counter, 0..15; feed it to :class:`protocol.e2e.E2EReceiver`.
    value:
        The physical values.
    arbitration_id:
        CAN identifier.
    """

    kind: FrameKind
    unit: int
    counter: int
    value: T
    arbitration_id: int

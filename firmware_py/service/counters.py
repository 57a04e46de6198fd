"""Event counters of the controller service: one integer per kind of event, never reset."""

from __future__ import annotations

from dataclasses import asdict, dataclass

__all__ = ["ServiceCounters"]


@dataclass(slots=True)
class ServiceCounters:
    """Counts since start. Receive-side counts are frames; loop-side counts are cycles."""

    cycles: int = 0
    """Cycles run."""
    rx_frames: int = 0
    """Frames read from the bus."""
    rx_samples: int = 0
    """PSS_INPUT frames of this unit that passed the codec and the E2E counter check."""
    crc_errors: int = 0
    length_errors: int = 0
    range_errors: int = 0
    protocol_errors: int = 0
    """Other :class:`~firmware_py.errors.ProtocolError` (a cantools surprise)."""
    unknown_frames: int = 0
    """IDs not in ``pss.dbc``, extended, remote and CAN FD frames."""
    other_unit_frames: int = 0
    """Frames of the contract that belong to another generator unit."""
    unexpected_frames: int = 0
    """PSS_STATUS frames of this unit (another controller with the same unit number)."""
    foreign_commands: int = 0
    """AVR_PSS_CMD frames of this unit that this service did not send (FAILSAFE)."""
    own_echoes: int = 0
    """This service's own commands received back (``receive_own_messages``)."""
    sender_conflicts: int = 0
    """Times foreign commands put the service into FAILSAFE."""
    input_conflicts: int = 0
    """Times two interleaved PSS_INPUT streams were detected (E2E sequence conflict)."""
    input_conflict_frames: int = 0
    """PSS_INPUT frames judged while in sequence conflict (never used)."""
    error_frames: int = 0
    bus_off: int = 0
    """Error frames with the bus-off class bit."""
    rx_bus_errors: int = 0
    """Exceptions from ``bus.recv`` (the drain stops for that tick)."""
    rx_budget_exhausted: int = 0
    """Ticks whose drain hit its time budget; the rest waits a tick."""
    rx_queue_drops: int = 0
    """Frames the kernel dropped because the socket's receive queue was full (SocketCAN)."""
    rx_clock_steps: int = 0
    """Wall-clock steps seen while mapping kernel receive timestamps (ages from the read)."""
    e2e_repeated: int = 0
    e2e_oksomelost: int = 0
    e2e_wrongsequence: int = 0
    e2e_invalid_entries: int = 0
    """Transitions of the E2E state into INVALID."""
    timeouts: int = 0
    """Periods in which no frame of this unit's PSS_INPUT stream arrived (NONEWDATA)."""
    stale_samples: int = 0
    """Samples rejected because they were older than the age limit at use."""
    held_samples: int = 0
    """Steps without a usable new sample (the controller held the last one)."""
    loop_delay_trips: int = 0
    """Times the loop's round trip (command → echo) stayed beyond its bound and degraded."""
    stalls: int = 0
    """Times the loop did not run for more than ``stall_periods`` (stopped or starved)."""
    stale_discarded: int = 0
    """Samples of the backlog after a stall that were discarded unused."""
    stalled_commands: int = 0
    """Commands not sent because their own cycle was stopped or starved for more than a stall
    gap between its wake-up and its send (the output would have gone out that late)."""
    tx_frames: int = 0
    tx_errors: int = 0
    bus_reopen_attempts: int = 0
    """Attempts to reopen the bus after it kept failing (see ``ControllerService``)."""
    bus_reopens: int = 0
    """Successful reopens."""
    overruns: int = 0
    missed_cycles: int = 0
    degrade_entries: int = 0
    """Times K consecutive overruns set DEGRADED."""
    exceptions: int = 0
    """Unexpected exceptions caught inside a tick (the output was driven to 0)."""
    snapshot_writes: int = 0
    snapshot_errors: int = 0

    @property
    def rx_errors(self) -> int:
        """Rejected frames of the contract, for PSS_STATUS ``RxErrorCount``."""
        return (
            self.crc_errors
            + self.length_errors
            + self.range_errors
            + self.protocol_errors
            + self.unknown_frames
        )

    def as_dict(self) -> dict[str, int]:
        """All counts by name."""
        return asdict(self)

"""The loop's round trip, measured in the controller's own clock from the AVR's echo.

The AVR puts the E2E counter of the last AVR_PSS_CMD it applied into every PSS_INPUT it
sends (``CmdEcho``, ``pss.dbc`` 1.1). The service remembers when (monotonic ns) and in which
cycle it sent each command; when a PSS_INPUT shows the echo of a newer command than
before, that command's round trip is known: from its sending to the tick that read the echo.
Sample age from the read time alone never sees a transport that delays every frame; the
round trip does (DESIGN.md: "Loop delay is measured in the controller's own clock").

The loop delay checked every cycle is ``D = cycle_now − cycle_sent(m)``, in cycles (periods
of the loop), where ``m`` is the newest command whose echo has been seen: 1 when the AVR
applies each command and its echo comes back before the next tick (the controller reads
once per period), 1 + k when the measurement path holds frames back by k periods, and
growing by one per cycle while frames come but no newer echo (the AVR applies nothing of
ours). Cycles, not period slots, so that the controller's own overruns (handled by the
overrun guard) do not count as transport delay. Only cycles that read frames of the stream
are judged: a cycle without any is input loss, which the input path handles (held samples,
then FAILSAFE after ``max_missing``). D above ``max_round_trip_periods`` in ``trip_periods``
judged cycles in a row trips the guard; as many as ``release_periods`` within the bound
release it.

Which command an echo names: the counter has 16 values, so an echo matches one command in
every 16. The monitor assumes the least progress since the last echo it saw (the next
command whose counter matches); that is right for a transport that starts to delay frames,
however long, because the frames come back in order. After a gap of ``RESYNC_GAP_PERIODS``
or more without an echo *and* with frames lost in it (a blackout: the AVR kept applying
commands meanwhile), it takes the newest matching command instead. A round trip of 16
periods or more with lost frames in its gap cannot be told apart from one 16 periods
shorter: this is the limit of a 4-bit echo.
"""

from __future__ import annotations

import enum
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass

__all__ = ["RESYNC_GAP_PERIODS", "DelayAction", "EchoFrame", "LoopDelayMonitor"]

RESYNC_GAP_PERIODS = 8
"""Periods without any echo after which a gap with lost frames resynchronises the monitor."""

_HISTORY = 64
"""Commands remembered (their counter, cycle and send time)."""


class DelayAction(enum.Enum):
    """What the service does while the loop delay is beyond its bound."""

    ZERO = "zero"
    """FAILSAFE: ramp Vs to 0 and freeze the identifier (it would learn the delayed loop)."""
    CPSS = "cpss"
    """DEGRADED: the CPSS output, the identifier keeps learning."""


@dataclass(frozen=True, slots=True)
class EchoFrame:
    """One CRC-valid PSS_INPUT frame of this unit as the monitor needs it.

    Parameters
    ----------
    echo:
        Its ``CmdEcho``, 0..15.
    in_sequence:
        Its E2E verdict was OK (no frame lost or repeated just before it).
    rx_ns:
        Monotonic time at which the service read it, ns.
    """

    echo: int
    in_sequence: bool
    rx_ns: int


class LoopDelayMonitor:
    """Round trip of the command → echo loop and the guard on it (see the module docstring).

    Parameters
    ----------
    period_ns:
        Sampling period, ns.
    max_round_trip_periods:
        Largest acceptable loop delay D, periods (1: the echo of each command is seen at the
        next tick).
    trip_periods, release_periods:
        Consecutive periods beyond (within) the bound that trip (release) the guard.
    """

    def __init__(
        self,
        period_ns: int,
        max_round_trip_periods: int = 1,
        trip_periods: int = 3,
        release_periods: int = 10,
    ) -> None:
        self.period_ns = int(period_ns)
        self.max_periods = int(max_round_trip_periods)
        self.trip_periods = int(trip_periods)
        self.release_periods = int(release_periods)
        self._sent: deque[tuple[int, int, int, int]] = deque(maxlen=_HISTORY)
        """(seq, counter, cycle, tx_ns) of the last commands, oldest first."""
        self._seq = -1
        self._m: int | None = None  # seq of the newest command whose echo was seen
        self._m_cycle = 0
        self._last_echo_cycle: int | None = None
        self._lost = False
        self.tripped = False
        """The loop delay is beyond its bound (the service degrades)."""
        self._beyond = 0
        self._within = 0
        self._judge = False
        self.delay_periods: int | None = None
        """D of the last period, periods (None before the first command)."""
        self.round_trip_ns: int | None = None
        """Round trip of the newest echoed command: send to the read of its echo, ns."""
        self.round_trip_periods: int | None = None
        """The same in cycles."""
        self.max_round_trip_ns = 0
        """Largest round trip measured since start, ns."""
        self.trips = 0
        self.out_of_order = 0
        """Echoes of a command older than the newest seen (reordered or foreign frames)."""
        self.resyncs = 0
        """Gaps with lost frames after which the newest matching command was taken."""

    # -- inputs ------------------------------------------------------------------------------
    def on_command(self, counter: int, cycle: int, tx_ns: int) -> None:
        """A command with E2E counter ``counter`` was sent in cycle ``cycle`` at ``tx_ns``."""
        self._seq += 1
        self._sent.append((self._seq, counter & 0x0F, cycle, tx_ns))

    def on_frames(self, frames: Iterable[EchoFrame], cycle: int) -> None:
        """The CRC-valid PSS_INPUT frames read in cycle ``cycle``, in arrival order."""
        for f in frames:
            if not f.in_sequence:
                self._lost = True
            self._observe(f.echo, f.rx_ns, cycle)
            self._last_echo_cycle = cycle
            self._judge = True

    def _observe(self, echo: int, rx_ns: int, cycle: int) -> None:
        sent = self._sent
        if not sent:
            return
        m = self._m
        oldest = sent[0][0]
        gap = None if self._last_echo_cycle is None else cycle - self._last_echo_cycle
        resync = (
            m is None
            or m < oldest
            or (gap is not None and gap >= RESYNC_GAP_PERIODS and self._lost)
        )
        hit: tuple[int, int, int, int] | None = None
        if resync:  # the newest command with this counter, not older than the last echo
            for entry in reversed(sent):
                if entry[1] == echo and (m is None or entry[0] >= m):
                    hit = entry
                    break
            if hit is not None and m is not None:
                self.resyncs += 1
        else:
            assert m is not None
            delta = (echo - sent[m - oldest][1]) % 16
            if delta == 0:
                return  # the AVR applied nothing newer since the last echo
            s = m + delta
            if s > sent[-1][0]:
                self.out_of_order += 1  # names a command older than m (or never sent)
                return
            hit = sent[s - oldest]
        if hit is None or (m is not None and hit[0] <= m):
            return
        seq, _, sent_cycle, tx_ns = hit
        self._m, self._m_cycle = seq, sent_cycle
        self._lost = False
        self.round_trip_ns = rx_ns - tx_ns
        self.round_trip_periods = cycle - sent_cycle
        self.max_round_trip_ns = max(self.max_round_trip_ns, self.round_trip_ns)

    # -- the guard ---------------------------------------------------------------------------
    def end_tick(self, cycle: int) -> bool | None:
        """Judge cycle ``cycle`` (after its frames, before its command); returns ``True``
        when the guard tripped in this cycle, ``False`` when it was released, else None.
        A cycle without frames is not judged."""
        judge, self._judge = self._judge, False
        if not self._sent:
            self.delay_periods = None
            return None
        ref = self._m_cycle if self._m is not None else self._sent[0][2]
        d = cycle - ref
        self.delay_periods = d
        if not judge:
            return None
        if d > self.max_periods:
            self._beyond += 1
            self._within = 0
            if not self.tripped and self._beyond >= self.trip_periods:
                self.tripped = True
                self.trips += 1
                return True
        else:
            self._within += 1
            self._beyond = 0
            if self.tripped and self._within >= self.release_periods:
                self.tripped = False
                return False
        return None

    def summary(self) -> dict[str, object]:
        """Plain data for ``health``: the measured round trip and the guard's state."""
        ms = None if self.round_trip_ns is None else round(self.round_trip_ns / 1e6, 3)
        return {
            "round_trip_ms": ms,
            "round_trip_periods": self.round_trip_periods,
            "delay_periods": self.delay_periods,
            "max_round_trip_ms": round(self.max_round_trip_ns / 1e6, 3),
            "bound_periods": self.max_periods,
            "exceeded": self.tripped,
            "trips": self.trips,
            "out_of_order": self.out_of_order,
            "resyncs": self.resyncs,
        }

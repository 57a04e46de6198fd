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
however long, because the frames come back in order. It is wrong by 16·k commands when the
AVR applied 16 or more commands between two echoes the controller saw: after a blackout of
the measurements, or a plant that stalled and then caught up with a burst. Two rules set it
right:

* after a gap of ``RESYNC_GAP_PERIODS`` or more without an echo *and* with frames lost in
  it (a blackout), it takes the newest matching command instead;
* while the loop delay it reads is ``PROBE_FROM_PERIODS`` or more (the zone where a 16-alias
  is possible), the service skips one counter value in one command (a *probe*: the AVR sees
  OKSOMELOST and applies it). The echo jumps by two values exactly when the probe is
  applied, which names that command without ambiguity; the monitor then takes it, whatever
  it assumed before. A probe not seen within ``PROBE_TIMEOUT_PERIODS`` (the AVR took it in
  a burst) is sent again.

At start the monitor waits for the echo to change before it trusts it (the AVR sends 0
until it has applied a command); while it has no echo it does not judge the delay, except
that more than ``UNSYNCED_GRACE_PERIODS`` cycles with frames and no moving echo count as
beyond the bound (an AVR that does not echo leaves the loop delay unobservable).
"""

from __future__ import annotations

import enum
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass

__all__ = [
    "PROBE_FROM_PERIODS",
    "PROBE_TIMEOUT_PERIODS",
    "RESYNC_GAP_PERIODS",
    "UNSYNCED_GRACE_PERIODS",
    "DelayAction",
    "EchoFrame",
    "LoopDelayMonitor",
]

RESYNC_GAP_PERIODS = 8
"""Periods without any echo after which a gap with lost frames resynchronises the monitor."""
PROBE_FROM_PERIODS = 8
"""A loop delay read at or above this sends probes (one skipped counter value)."""
PROBE_TIMEOUT_PERIODS = 40
"""A probe whose echo was not recognised within this many cycles is sent again."""
UNSYNCED_GRACE_PERIODS = 20
"""Cycles with frames but no moving echo tolerated before the delay counts as beyond."""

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
        self._last_value: int | None = None  # the last echo value seen
        self._first_value: int | None = None  # the echo before sync (the AVR's initial one)
        self._unsynced_judged = 0
        self._lost = False
        self._probe_wanted = False
        self._probe: tuple[int, int, int] | None = None  # (seq, counter before, cycle sent)
        self.probes = 0
        """Probes sent (commands with one counter value skipped)."""
        self.probe_hits = 0
        """Probes recognised in the echo."""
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
    def probe_due(self, cycle: int) -> bool:
        """Whether the next command should skip one counter value (a probe); the caller then
        skips it and passes the command to :meth:`on_command` as usual."""
        d = self.delay_periods
        if self._m is None or not self._sent or d is None or d < PROBE_FROM_PERIODS:
            return False
        if self._probe is not None and cycle - self._probe[2] < PROBE_TIMEOUT_PERIODS:
            return False
        self._probe_wanted = True
        return True

    def on_command(self, counter: int, cycle: int, tx_ns: int) -> None:
        """A command with E2E counter ``counter`` was sent in cycle ``cycle`` at ``tx_ns``."""
        before = self._sent[-1][1] if self._sent else None
        self._seq += 1
        self._sent.append((self._seq, counter & 0x0F, cycle, tx_ns))
        if self._probe_wanted and before is not None:
            self._probe = (self._seq, before, cycle)
            self.probes += 1
        self._probe_wanted = False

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
        last, self._last_value = self._last_value, echo
        if not sent:
            return
        m = self._m
        oldest = sent[0][0]
        hit: tuple[int, int, int, int] | None = None
        probe = self._probe
        if probe is not None and probe[0] >= oldest:
            p = sent[probe[0] - oldest]
            if echo == p[1] and last == probe[1]:  # the jump over the skipped value
                hit = p
                self._probe = None
                self.probe_hits += 1
        if hit is None:
            if m is None:
                if self._first_value is None:
                    self._first_value = echo
                if echo == self._first_value:
                    return  # not yet moved: the AVR's value from before any command
            gap = None if self._last_echo_cycle is None else cycle - self._last_echo_cycle
            resync = (
                m is None
                or m < oldest
                or (gap is not None and gap >= RESYNC_GAP_PERIODS and self._lost)
            )
            if resync:  # the newest command with this counter, not older than the last echo
                for entry in reversed(sent):
                    if entry[1] == echo and (m is None or entry[0] >= m):
                        hit = entry
                        break
                if hit is not None and m is not None:
                    self.resyncs += 1
            else:
                assert m is not None
                if echo == sent[m - oldest][1]:
                    return  # the AVR applied nothing newer since the last echo
                for entry in list(sent)[m - oldest + 1 :]:  # the least progress
                    if entry[1] == echo:
                        hit = entry
                        break
                if hit is None:
                    self.out_of_order += 1  # names a command older than m (or never sent)
                    return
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
        if self._m is None:  # no moving echo yet: unknown, beyond only after the grace
            self.delay_periods = None
            if not judge:
                return None
            self._unsynced_judged += 1
            beyond = self._unsynced_judged > UNSYNCED_GRACE_PERIODS
        else:
            d = cycle - self._m_cycle
            self.delay_periods = d
            if not judge:
                return None
            beyond = d > self.max_periods
        if beyond:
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
            "probes": self.probes,
            "probe_hits": self.probe_hits,
        }

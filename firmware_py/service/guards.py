"""The guards that hold the controller in FAILSAFE or DEGRADED from outside the algorithm.

Each has a counter, an event and automatic release (issue 11):

* **loop delay**: the round trip from a command to its echo in PSS_INPUT
  (:mod:`firmware_py.service.loopdelay`) beyond ``loop_delay.max_round_trip_periods`` for
  ``trip_periods`` judged cycles: FAILSAFE (``action: zero``) or DEGRADED (``cpss``) until
  ``release_periods`` cycles within the bound;
* **foreign sender**: an AVR_PSS_CMD of this unit that this service did not send (a second
  controller on the unit): FAILSAFE until ``foreign_sender_hold_s`` after the last one;
* **stall**: a cycle that starts more than ``stall_periods`` periods after the one before
  it (the process was stopped or starved): the frames that waited meanwhile are dropped
  unjudged (up to ``DISCARD_BUDGET`` of a period per cycle until the queue is empty), then
  DEGRADED until ``resume_samples`` consecutive usable samples; the event gives the stall's
  length.

Two interleaved PSS_INPUT streams need no guard here: the E2E check forces the input
INVALID (:mod:`protocol.e2e`), which the loop turns into FAILSAFE as any INVALID input.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable

from firmware_py.service.config import ServiceConfig
from firmware_py.service.counters import ServiceCounters
from firmware_py.service.loopdelay import DelayAction, LoopDelayMonitor
from firmware_py.service.receive import InputReceiver

__all__ = ["DISCARD_BUDGET", "ServiceGuards"]

_LOG = logging.getLogger("firmware_py.service.loop")

DISCARD_BUDGET = 0.8
"""Share of a period that dropping the backlog after a stall may take (once per stall; more
than ``max_missing`` periods of it would be input loss)."""

EventSink = Callable[..., None]
"""``event(name, **fields)``: records and publishes one event."""


class ServiceGuards:
    """State and decisions of the three guards for one service loop.

    Parameters
    ----------
    config:
        The service configuration.
    counters:
        Where the guards count.
    receiver:
        The input path (foreign commands, echoes, backlog).
    event:
        Records an event (the loop's, which also publishes it).
    """

    def __init__(
        self,
        config: ServiceConfig,
        counters: ServiceCounters,
        receiver: InputReceiver,
        event: EventSink,
    ) -> None:
        self.config = config
        self.counters = counters
        self.receiver = receiver
        self._event = event
        period_ns = config.period_ns
        self.period_ns = period_ns
        ld = config.loop_delay
        self.loop_delay = LoopDelayMonitor(
            period_ns, ld.max_round_trip_periods, ld.trip_periods, ld.release_periods
        )
        """Round trip of command → echo, and its guard."""
        self._delay_zero = ld.action is DelayAction.ZERO
        self.delay_tripped = False
        """The loop delay is beyond its bound (and the guard is enabled)."""
        self.sender_conflict = False
        """Another sender commands this unit's AVR (or did within the hold time)."""
        self._foreign_last_slot = 0
        self._foreign_hold_slots = max(1, math.ceil(config.foreign_sender_hold_s * config.rate_hz))
        self._stall_gap_ns = (config.stall_periods + 1) * period_ns
        self.discard_budget_ns = int(period_ns * DISCARD_BUDGET)
        self.discarding = False
        """The backlog of a stall is being dropped."""
        self.resume_left = 0
        """Usable samples still needed after a stall before APSS output."""
        self._prev_wake: int | None = None

    # -- what the loop asks ------------------------------------------------------------------
    @property
    def failsafe(self) -> bool:
        """A guard holds FAILSAFE."""
        return self.sender_conflict or (self.delay_tripped and self._delay_zero)

    @property
    def degrade(self) -> bool:
        """A guard holds DEGRADED (CPSS output)."""
        return (
            self.resume_left > 0 or self.discarding or (self.delay_tripped and not self._delay_zero)
        )

    @property
    def resuming(self) -> bool:
        """After a stall: dropping the backlog or re-validating the input."""
        return self.resume_left > 0 or self.discarding

    # -- the loop's hooks --------------------------------------------------------------------
    @property
    def stall_gap_ns(self) -> int:
        """A gap longer than this (``stall_periods + 1`` periods) is a stall."""
        return self._stall_gap_ns

    def on_wake(self, wake_ns: int) -> None:
        """At each wake-up: a gap of more than ``stall_periods + 1`` periods since the last
        one is a stall (stopped or starved, in the sleep or inside a cycle)."""
        prev, self._prev_wake = self._prev_wake, wake_ns
        if prev is not None and wake_ns - prev > self._stall_gap_ns:
            self._on_stall(wake_ns - prev - self.period_ns)

    def after_receive(self, cycle: int, slot: int, usable: bool) -> None:
        """After the drain of cycle ``cycle`` (period slot ``slot``): judge the loop delay and
        the senders, count the re-validation (``usable``: this cycle has a usable sample)."""
        self._check_loop_delay(cycle)
        self._check_senders(slot)
        if self.resume_left > 0 and not self.discarding:
            self.resume_left = self.resume_left - 1 if usable else self.config.resume_samples
            if self.resume_left == 0:
                self._event("resumed", samples=self.config.resume_samples)

    def on_command(self, counter_next: Callable[[], int], cycle: int, now_ns: int) -> int:
        """The counter for the next command (one value skipped for a loop-delay probe), and
        its record in the monitor."""
        mon = self.loop_delay
        if mon.probe_due(cycle):
            counter_next()
        counter = counter_next()
        mon.on_command(counter, cycle, now_ns)
        return counter

    def summary(self) -> dict[str, object]:
        """The guards' state for ``health``."""
        return {
            "loop_delay": {
                **self.loop_delay.summary(),
                "enabled": self.config.loop_delay.enabled,
                "action": self.config.loop_delay.action.value,
            },
            "foreign_sender": self.sender_conflict,
            "input_conflict": self.receiver.in_conflict,
            "resuming_after_stall": self.resuming,
        }

    # -- the guards --------------------------------------------------------------------------
    def _check_loop_delay(self, cycle: int) -> None:
        rx, mon = self.receiver, self.loop_delay
        mon.on_frames(rx.echoes, cycle)
        rx.echoes.clear()
        change = mon.end_tick(cycle)
        if not self.config.loop_delay.enabled or change is None:
            return
        self.delay_tripped = change
        if change:
            self.counters.loop_delay_trips += 1
            _LOG.warning(
                "loop delay %s periods (round trip %s ms) beyond %d: %s",
                mon.delay_periods,
                None if mon.round_trip_ns is None else round(mon.round_trip_ns / 1e6, 1),
                mon.max_periods,
                "FAILSAFE (Vs 0)" if self._delay_zero else "DEGRADED (CPSS)",
            )
        else:
            _LOG.info("loop delay back within %d periods: released", mon.max_periods)
        self._event(
            "loop_delay",
            exceeded=change,
            action=self.config.loop_delay.action.value,
            delay_periods=mon.delay_periods,
            round_trip_ms=mon.summary()["round_trip_ms"],
        )

    def _check_senders(self, slot: int) -> None:
        rx = self.receiver
        if rx.foreign_commands:
            if not self.sender_conflict:
                self.sender_conflict = True
                self.counters.sender_conflicts += 1
                _LOG.error(
                    "unit %d: AVR_PSS_CMD frames this controller did not send (a second "
                    "controller on the unit?): FAILSAFE",
                    self.config.unit,
                )
                self._event("foreign_sender", active=True, frames=rx.foreign_commands)
            self._foreign_last_slot = slot
            rx.foreign_commands = 0
        elif self.sender_conflict and slot - self._foreign_last_slot >= self._foreign_hold_slots:
            self.sender_conflict = False
            _LOG.warning(
                "unit %d: no foreign commands for %.1f s: released",
                self.config.unit,
                self.config.foreign_sender_hold_s,
            )
            self._event("foreign_sender", active=False, frames=0)

    def _on_stall(self, stall_ns: int) -> None:
        self.counters.stalls += 1
        self.discarding = True
        self.resume_left = self.config.resume_samples
        ms = round(stall_ns / 1e6, 1)
        _LOG.warning(
            "the loop stalled for %.1f ms (%d periods): backlog discarded, DEGRADED until %d "
            "clean samples",
            ms,
            stall_ns // self.period_ns,
            self.config.resume_samples,
        )
        self._event("stall", stall_ms=ms, periods=stall_ns // self.period_ns)

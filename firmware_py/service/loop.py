"""The fixed-rate controller service: timing, I/O and safety around ``Controller.step()``.

One cycle per period slot ``t0 + k·period`` of the monotonic clock:

1. sleep until the slot (absolute deadline), note the wake-up latency;
2. drain the bus and judge every frame (:mod:`firmware_py.service.receive`);
3. step the controller with the newest usable sample, or with ``valid=False`` when there is
   none (the controller holds the last sample, skips the identifier, and enters FAILSAFE
   after ``max_missing`` periods by itself); while the E2E state is INVALID the controller
   is held in FAILSAFE (:meth:`Controller.set_external_failsafe`) until it is VALID again;
4. send AVR_PSS_CMD (Vs, the effective mode, flags); PSS_STATUS every ``status_period_s``;
   the periodic identifier snapshot; ``WATCHDOG=1`` while healthy;
5. note the execution time. A cycle that ends after its slot is an *overrun*; the slots that
   passed meanwhile are *missed*: skipped, and the loop continues on the period grid with
   the first slot still ahead (never a burst of late cycles). K consecutive overruns hold the
   controller in DEGRADED (CPSS output) until ``overrun_release_cycles`` on-time cycles.

Guards that hold the controller in FAILSAFE or DEGRADED from outside (loop delay, a foreign
sender for the unit, a stall), each with a counter, an event and automatic release, are in
:mod:`firmware_py.service.guards`; two interleaved PSS_INPUT streams make the input E2E
INVALID, hence FAILSAFE.

Nothing raises out of a cycle: an unexpected exception is counted, logged once per kind, the
output is ramped to 0 (at the controller's ``failsafe_rate``, from the last value sent) and
the controller is held in FAILSAFE for a recovery period.
"""

from __future__ import annotations

import contextlib
import datetime
import hashlib
import json
import logging
import math
import os
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import can

from firmware_py import package_version
from firmware_py.commands import CommandRequest, CommandSlot, utc_now
from firmware_py.config import InputSignal, OutputMode, WarmupOutput
from firmware_py.controller import Controller, ControllerState, Status, StepResult
from firmware_py.service.busretry import BusRetry, NoBus
from firmware_py.service.clock import Clock, MonotonicClock
from firmware_py.service.config import ServiceConfig
from firmware_py.service.counters import ServiceCounters
from firmware_py.service.guards import ServiceGuards
from firmware_py.service.loopdelay import LoopDelayMonitor
from firmware_py.service.modestore import ModeRecord, ModeStore
from firmware_py.service.receive import InputReceiver
from firmware_py.service.sdnotify import SdNotifier
from firmware_py.service.snapshot import (
    check_snapshot_path,
    clean_stale_temps,
    restore_snapshot,
    write_snapshot,
)
from firmware_py.service.stats import DeadlineStats
from firmware_py.telemetry import TelemetryPublisher, dominant_mode
from protocol.codec import PssCodec, default_codec
from protocol.e2e import E2EState, SequenceCounter
from protocol.frames import AvrPssCmd, CommandFlags, FrameValue, PssMode, PssState, PssStatus

__all__ = ["ControllerService", "CycleInfo"]

_LOG = logging.getLogger("firmware_py.service.loop")

LOG_INTERVAL_NS = 10_000_000_000
REOPEN_AFTER_CYCLES = 10
"""Consecutive cycles with bus errors before the bus is reopened (0.5 s at 20 Hz)."""
"""Repeated state-change messages (DEGRADED entered/released) are logged at most this often."""

_MODE = {OutputMode.APSS: PssMode.APSS, OutputMode.CPSS: PssMode.CPSS, OutputMode.OFF: PssMode.OFF}
_STATE = {
    ControllerState.WARMUP: PssState.WARMUP,
    ControllerState.ACTIVE: PssState.RUNNING,
    ControllerState.DEGRADED: PssState.DEGRADED,
    ControllerState.FAILSAFE: PssState.FAILSAFE,
}
_INPUT_LOST = int(Status.INPUT_LOST)
_INPUT_INVALID = int(
    Status.INVALID_INPUT | Status.NONFINITE_INPUT | Status.INPUT_OUT_OF_RANGE | Status.HELD_SAMPLE
)
_IDENT_FROZEN = int(Status.IDENT_SKIPPED | Status.IDENT_LOW_EXCITATION)
_IDENT_DIVERGED = int(Status.IDENT_DIVERGED)
_LIMITED = int(Status.OUTPUT_LIMITED)
_RATE_LIMITED = int(Status.RATE_LIMITED)
_SUPERVISOR = int(Status.SUPERVISOR)
_FALLBACK_CPSS = int(Status.FALLBACK_CPSS)


@dataclass(frozen=True, slots=True)
class CycleInfo:
    """Timing and outcome of the last cycle (for telemetry and tests).

    Parameters
    ----------
    slot:
        Index of the period slot run (``deadline = t0 + slot·period``).
    deadline_ns, wake_ns, end_ns:
        Requested wake-up, actual wake-up and end of the cycle, monotonic ns.
    overrun:
        The cycle ended after its slot.
    missed:
        Slots skipped after this cycle.
    vs:
        Vs sent in AVR_PSS_CMD, pu.
    """

    slot: int
    deadline_ns: int
    wake_ns: int
    end_ns: int
    overrun: bool
    missed: int
    vs: float

    @property
    def latency_ns(self) -> int:
        """Wake-up latency, ns."""
        return self.wake_ns - self.deadline_ns

    @property
    def exec_ns(self) -> int:
        """Execution time, ns."""
        return self.end_ns - self.wake_ns


class ControllerService:
    """The controller service loop for one generator unit.

    Parameters
    ----------
    config:
        Resolved service configuration.
    bus:
        Open CAN bus (the caller owns it and shuts it down); python-can ``virtual`` in tests.
    clock:
        Time and absolute sleep; :class:`~firmware_py.service.clock.MonotonicClock` by
        default, :class:`~firmware_py.service.clock.FakeClock` in tests.
    controller:
        The controller; a new one from ``config.controller`` by default.
    notifier:
        systemd notifications; from the environment (when ``config.watchdog``) by default.
    codec:
        Frame codec; the packaged ``pss.dbc`` by default.
    stats_window:
        Cycles kept for the latency percentiles.
    """

    def __init__(
        self,
        config: ServiceConfig,
        bus: can.BusABC,
        *,
        clock: Clock | None = None,
        controller: Controller | None = None,
        notifier: SdNotifier | None = None,
        codec: PssCodec | None = None,
        stats_window: int = 4096,
        bus_factory: Callable[[], can.BusABC] | None = None,
        telemetry: TelemetryPublisher | None = None,
    ) -> None:
        self.config = config
        self.bus = bus
        self.telemetry = telemetry
        om = config.operating_mode
        self.mode_store = ModeStore(om, config.unit) if om.path else None
        """The operator's mode file (:mod:`firmware_py.service.modestore`), if configured."""
        self.commands = CommandSlot(persist=self.mode_store.save if self.mode_store else None)
        """Operator commands from the ``cmd`` queryable: at most one pending, applied at the
        start of a cycle unless past its deadline; persisted in the mode file."""
        self.mode_record = ModeRecord(
            config.controller.mode.value, "config", utc_now(), "", "config"
        )
        """Who selected the current mode, when and why (in ``health`` and ``status``)."""
        self._commission_end: int | None = None
        """The cycle at which an operator's commissioning dither stops (None: not on)."""
        self.bus_retry = BusRetry()
        """Back-off of the reopen attempts of a missing or failing bus."""
        self.version = package_version()
        self.status_text = "{}"
        """Latest full status as JSON (swapped once a second; read by the status queryable)."""
        self._last_state_mode: tuple[str, str] | None = None
        self._bus_factory = bus_factory
        self._bus_errors_seen = 0
        self._bus_error_cycles = 0
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        self.controller = controller if controller is not None else Controller(config.controller)
        self.notifier = notifier if notifier is not None else SdNotifier(enabled=config.watchdog)
        self.codec = codec if codec is not None else default_codec()
        self.counters = ServiceCounters()
        self.period_ns = config.period_ns
        self.stats = DeadlineStats(self.period_ns, stats_window)
        self.receiver = InputReceiver(
            config.unit,
            self.counters,
            self.clock.now_ns,
            config.sample_age_limit_ns,
            codec=self.codec,
            check_config=config.e2e_check,
            window_config=config.e2e_window,
        )
        ctl = config.controller
        self._speed_input = ctl.input_signal is InputSignal.SPEED
        self._warmup_cpss = ctl.warmup_output is WarmupOutput.CPSS
        self._omega0 = config.omega0
        self._du_failsafe = ctl.failsafe_rate * ctl.period_s
        limit = max(abs(ctl.u_min), abs(ctl.u_max))
        self._fault_hold_cycles = max(
            config.recovery_frames, math.ceil(limit / self._du_failsafe) + 1
        )
        self._rx_budget_ns = int(self.period_ns * config.rx_budget)
        self._status_period_ns = round(config.status_period_s * 1e9)
        snap = config.snapshot
        self._snapshot_period_ns = round(snap.period_s * 1e9) if snap.path and snap.period_s else 0
        self._cmd_counter = SequenceCounter()
        self._status_counter = SequenceCounter()
        self._t0 = 0
        self._slot = 0
        self._started = False
        self._stopped = False
        self._stop_requested = False
        self._overrun_run = 0
        self._ontime_run = 0
        self.degraded = False
        """DEGRADED is held because of K consecutive overruns."""
        self._overrun_pending = False
        self._e2e_failsafe = False
        self._external_failsafe = False
        self._external_degrade = False
        self._supervised = False  # the last result carried Status.SUPERVISOR
        self._fault_hold = 0
        self._envelope = 0.0
        self._last_vs = 0.0
        self._last_x = 0.0
        self._next_status_ns = 0
        self._next_snapshot_ns = 0
        self._snapshot_updates = -1
        self._snapshot_stat: os.stat_result | None = None
        self._tx_ok = True
        self._logged: set[str] = set()
        self._last_limited_log: int | None = None
        self._cur_slot = 0
        self.events: deque[dict[str, Any]] = deque(maxlen=64)
        """The latest events (also published on ``events`` when telemetry is on)."""
        self.guards = ServiceGuards(config, self.counters, self.receiver, self._event)
        """Loop delay, foreign sender and stall (see :mod:`firmware_py.service.guards`)."""
        self.last_result: StepResult | None = None
        """The controller's result of the last cycle (None before the first)."""
        self.last_cycle: CycleInfo | None = None
        """Timing of the last cycle."""
        self.restored = False
        """True when the identifier snapshot was restored at start."""

    # -- life cycle --------------------------------------------------------------------------
    def start(self) -> None:
        """Restore the snapshot, announce STARTING, anchor the period grid, send READY=1."""
        if self._started:
            return
        if self.mode_store is not None:  # ConfigError if the file is not this unit's
            self.mode_record = self.mode_store.load()
            self.controller.set_mode(self.mode_record.output_mode)
            _LOG.info(
                "mode %s (%s by %s, %s)",
                self.mode_record.mode,
                self.mode_record.source,
                self.mode_record.by,
                self.mode_record.utc,
            )
        snap = self.config.snapshot
        if snap.path:  # ConfigError if the file there is not this unit's snapshot
            check_snapshot_path(snap.path, self.config.unit)
            clean_stale_temps(snap.path, _LOG)
            self.restored = restore_snapshot(snap.path, self.controller, self.config.unit, _LOG)
            self._snapshot_updates = self.controller.identifier.updates
            with contextlib.suppress(OSError):
                self._snapshot_stat = os.lstat(snap.path)
        now = self.clock.now_ns()
        # The grid is the period's multiples of CLOCK_MONOTONIC, so that the controllers of
        # one machine tick together (the HIL plant phase-locks to all of them at once).
        self._t0, self._slot = now - now % self.period_ns, 1
        self._next_status_ns = now + self.period_ns
        self._next_snapshot_ns = now + self._snapshot_period_ns
        self._cur_slot = 0
        self._send_status(PssState.STARTING, PssMode.OFF)
        self._started = True
        if self.bus_missing:
            self._event("bus", state="no bus", error=getattr(self.bus, "reason", ""))
        self.notifier.ready(f"unit {self.config.unit} at {self.config.rate_hz:g} Hz")

    def request_stop(self) -> None:
        """Ask the loop to stop after the current cycle (safe to call from a signal handler)."""
        self._stop_requested = True

    @property
    def stop_requested(self) -> bool:
        """True after :meth:`request_stop`."""
        return self._stop_requested

    def run(self, *, max_cycles: int | None = None, duration_s: float | None = None) -> int:
        """Run cycles until :meth:`request_stop`, ``max_cycles`` or ``duration_s``; return count.

        Calls :meth:`start` first if needed; does not call :meth:`shutdown`.
        """
        self.start()
        n = 0
        end_ns = None if duration_s is None else self.clock.now_ns() + round(duration_s * 1e9)
        while not self._stop_requested:
            if max_cycles is not None and n >= max_cycles:
                break
            if end_ns is not None and self.clock.now_ns() >= end_ns:
                break
            self.run_cycle()
            n += 1
        return n

    def shutdown(self) -> None:
        """Send a zero command and STOPPING, write the snapshot, send STOPPING=1; never raises."""
        if self._stopped:
            return
        self._stopped = True
        self.notifier.stopping()
        try:
            self._send_command(AvrPssCmd(0.0, PssMode.OFF, CommandFlags()))
            self._last_vs = 0.0
            self._send_status(PssState.STOPPING, PssMode.OFF)
        except Exception as exc:  # encoding cannot fail for these values; kept as a guard
            self._log_once("shutdown-send", "shutdown: zero command not sent: %r", exc)
        if self.config.snapshot.path:
            self._write_snapshot()
        self.notifier.close()

    # -- one cycle ---------------------------------------------------------------------------
    def run_cycle(self) -> CycleInfo:
        """Sleep until the next slot and run one cycle; never raises for a failing tick."""
        if not self._started:
            self.start()
        clock, period = self.clock, self.period_ns
        slot = self._slot
        deadline = self._t0 + slot * period
        try:
            clock.sleep_until(deadline)
        except Exception as exc:  # e.g. OSError from clock_nanosleep: never busy-loop on it
            self.counters.exceptions += 1
            self._log_once(f"sleep-{type(exc).__name__}", "sleep failed: %r", exc)
            time.sleep(max(0, deadline - clock.now_ns()) / 1e9)
        wake = clock.now_ns()
        self._cur_slot = slot
        self.guards.on_wake(wake)
        try:
            self._tick(wake)
        except Exception as exc:
            self._on_exception(exc)
        self._maybe_reopen_bus(wake)
        end = clock.now_ns()
        overrun = end > deadline + period
        missed = 0
        if overrun:  # continue with the first slot not yet past (ceil), skipping the others
            next_slot = -((self._t0 - end) // period)
            missed = next_slot - slot - 1
            self._slot = next_slot
        else:
            self._slot = slot + 1
        self._account(overrun, missed)
        self.stats.record(wake - deadline, end - wake, overrun, missed)
        info = CycleInfo(slot, deadline, wake, end, overrun, missed, self._last_vs)
        self.last_cycle = info
        return info

    def _account(self, overrun: bool, missed: int) -> None:
        c = self.counters
        c.missed_cycles += missed
        if overrun:
            c.overruns += 1
            self._overrun_pending = True
            self._overrun_run += 1
            self._ontime_run = 0
            if self._overrun_run >= self.config.overrun_degrade_count and not self.degraded:
                self.degraded = True
                c.degrade_entries += 1
                self._log_limited(
                    logging.WARNING,
                    "%d consecutive deadline overruns: DEGRADED (CPSS output); %d time(s) so far",
                    self._overrun_run,
                    c.degrade_entries,
                )
        else:
            self._overrun_run = 0
            self._ontime_run += 1
            if self.degraded and self._ontime_run >= self.config.overrun_release_cycles:
                self.degraded = False
                self._log_limited(
                    logging.INFO, "%d on-time cycles: DEGRADED released", self._ontime_run
                )

    def _apply_commands(self) -> None:
        """An operator command (at most one per cycle, never one past its deadline), logged
        and published with its caller: a mode change (bumpless by the rate limit) or the
        commissioning dither on/off (:meth:`_commission`)."""
        req = self.commands.take()
        if req is None:
            return
        ctl = self.controller
        if req.commission is not None:
            self._commission(req)
            return
        dither = ctl.commissioning
        old = ctl.set_mode(OutputMode(req.mode))
        extra = {"commission": "off"} if dither and not ctl.commissioning else {}
        if extra:
            self._commission_end = None
        event = req.applied(old.value, self.counters.cycles, **extra)
        source = "file" if self.mode_store is not None else "command"
        self.mode_record = ModeRecord(req.mode, req.caller, event["utc"], req.reason, source)
        self._publish_event(event)

    def _commission(self, req: CommandRequest) -> None:
        """``{"commission": "on"|"off"}``: the identifier's PRBS dither, on only in CPSS or
        OFF mode (refused in APSS: the dither is an excitation for commissioning, not for
        service), for at most ``commissioning.max_s`` (then :meth:`_tick` stops it), never
        persisted (a restart starts without it)."""
        ctl, cycle = self.controller, self.counters.cycles
        if req.commission and ctl.mode is OutputMode.APSS:
            req.refused(
                "the commissioning dither is only for cpss or off mode (the unit is in apss); "
                "select cpss first",
                cycle,
            )
            return
        previous = "on" if ctl.commissioning else "off"
        on = ctl.set_commissioning(bool(req.commission))
        cc = ctl.config.commissioning
        self._commission_end = cycle + round(cc.max_s * ctl.config.rate_hz) if on else None
        extra: dict[str, Any] = {}
        if on:
            extra = {"amplitude_pu": cc.dither_amplitude, "max_s": cc.max_s}
        self._publish_event(req.applied(previous, cycle, **extra))

    def _commission_timeout(self) -> None:
        self._commission_end = None
        if self.controller.commissioning:
            self.controller.set_commissioning(False)
            max_s = self.controller.config.commissioning.max_s
            _LOG.warning("commissioning dither stopped after %g s (commissioning.max_s)", max_s)
            self._publish_event(
                {
                    "event": "commission",
                    "commission": "off",
                    "why": f"commissioning.max_s ({max_s:g} s) elapsed",
                    "cycle": self.counters.cycles,
                    "utc": utc_now(),
                }
            )

    def _publish_event(self, event: dict[str, Any]) -> None:
        self.events.append(event)
        if self.telemetry is not None:
            self.telemetry.offer("events", event)

    def _tick(self, wake: int) -> None:
        c = self.counters
        c.cycles += 1
        if self.commands:
            self._apply_commands()
        if self._commission_end is not None and c.cycles >= self._commission_end:
            self._commission_timeout()
        rx, guards = self.receiver, self.guards
        if guards.discarding:  # the backlog of a stall: dropped unread
            c.stale_discarded += rx.discard(self.bus, wake + guards.discard_budget_ns)
            guards.discarding = not rx.emptied
        else:
            rx.drain(self.bus, wake + self._rx_budget_ns)
        sample = rx.end_tick(self.clock.now_ns())
        guards.after_receive(c.cycles, self._cur_slot, sample is not None)

        # E2E INVALID holds FAILSAFE until VALID; so does the recovery after an exception.
        state = rx.state
        if state is E2EState.INVALID:
            self._e2e_failsafe = True
        elif state is E2EState.VALID:
            self._e2e_failsafe = False
        if self._fault_hold > 0:
            self._fault_hold -= 1
            self._envelope = max(0.0, self._envelope - self._du_failsafe)
        external = self._e2e_failsafe or self._fault_hold > 0 or guards.failsafe
        if external is not self._external_failsafe:
            self.controller.set_external_failsafe(external)
            self._external_failsafe = external
        degrade = self.degraded or guards.degrade
        if degrade is not self._external_degrade:
            self.controller.set_external_degrade(degrade)
            self._external_degrade = degrade

        if sample is not None:
            v = sample.value
            x = self._omega0 * v.delta_omega if self._speed_input else v.delta_p
            valid = True
            if math.isfinite(x):
                self._last_x = x
        else:
            x, valid = self._last_x, False
            c.held_samples += 1
        result = self.controller.step(x, valid)
        self.last_result = result
        if (int(result.flags) & _SUPERVISOR != 0) is not self._supervised:
            self._supervisor_event(result)

        vs = result.u
        if self._fault_hold > 0:  # never above the ramp that started with the exception
            vs = min(self._envelope, max(-self._envelope, vs))
        failsafe = result.state is ControllerState.FAILSAFE
        f = int(result.flags)
        flags = CommandFlags(
            input_lost=bool(f & _INPUT_LOST),
            input_invalid=bool(f & _INPUT_INVALID) or state is not E2EState.VALID,
            ident_frozen=bool(f & _IDENT_FROZEN),
            ident_diverged=bool(f & _IDENT_DIVERGED),
            vs_limited=bool(f & _LIMITED),
            rate_limited=bool(f & _RATE_LIMITED),
            overrun=self._overrun_pending,
            ramping=(failsafe or self._fault_hold > 0) and vs != 0.0,
        )
        mode = self._effective_mode(result)
        if self.clock.now_ns() - wake > self.guards.stall_gap_ns:
            # stopped or starved inside this cycle (e.g. SIGSTOP after the sample was read):
            # its output is that of a sample a stall old and would go out as APSS; it is not
            # sent. The next wake-up sees the gap as a stall (backlog dropped, re-validation).
            self.counters.stalled_commands += 1
            return
        self._tx_ok = True
        self._send_command(AvrPssCmd(vs, mode, flags))
        now = self.clock.now_ns()
        if sample is not None and self._tx_ok:
            self.stats.record_io(now - sample.rx_ns)
        self._last_vs = vs
        self._overrun_pending = False

        periodic = bool(self._status_period_ns) and now >= self._next_status_ns
        if self.telemetry is not None:
            self._offer_telemetry(result, x, vs, mode, now, periodic)
        if periodic:
            self._next_status_ns = _next_on_grid(self._next_status_ns, self._status_period_ns, now)
            self._send_status(_STATE[result.state], mode, result)
        if self._snapshot_period_ns and now >= self._next_snapshot_ns:
            self._next_snapshot_ns = _next_on_grid(
                self._next_snapshot_ns, self._snapshot_period_ns, now
            )
            if self.controller.identifier.updates != self._snapshot_updates:
                self._write_snapshot()
        if self.healthy:
            self.notifier.watchdog(now)

    # -- events ------------------------------------------------------------------------------
    def _supervisor_event(self, result: StepResult) -> None:
        """Event ``supervisor`` when the controller's supervisor hands the APSS over (with
        the trigger: limit, no_mode, bias or growth, and the fallback) and when it gives the
        output back (docs/apss.md, "Supervisor")."""
        self._supervised = not self._supervised
        ctl = self.controller
        if self._supervised:
            fallback = ctl.config.supervisor.fallback.value
            _LOG.warning("supervisor: APSS handed over to %s (%s)", fallback, ctl.supervisor_reason)
            self._event(
                "supervisor", handed_over=True, reason=ctl.supervisor_reason, fallback=fallback
            )
        else:
            _LOG.info("supervisor: hand-over ended (state %s)", result.state.value)
            self._event("supervisor", handed_over=False, state=result.state.value)

    def _event(self, event: str, **fields: object) -> None:
        """Record an event; published on ``events`` when telemetry is on."""
        rec: dict[str, Any] = {
            "cycle": self.counters.cycles,
            "t_ns": self.clock.now_ns(),
            "utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="milliseconds"),
            "event": event,
            **fields,
        }
        self.events.append(rec)
        if self.telemetry is not None:
            self.telemetry.offer("events", rec)

    def _offer_telemetry(
        self, result: StepResult, x: float, vs: float, mode: PssMode, now: int, periodic: bool
    ) -> None:
        """Queue this cycle's telemetry and flush a bounded batch (never blocks)."""
        tel = self.telemetry
        assert tel is not None
        cyc = self.counters.cycles
        state = result.state.value
        tel.offer(
            "telemetry/fast",
            {
                "cycle": cyc,
                "t_ns": now,
                "utc_ns": time.time_ns(),
                "y": x,
                "vs": vs,
                "mode": mode.name,
                "state": state,
                "limited": bool(int(result.flags) & _LIMITED),
            },
        )
        if cyc % self.config.telemetry.ident_every == 0:
            a = result.arma
            f_hz, zeta = dominant_mode((a[0], a[1], a[2]), self.config.controller.period_s)
            ident = self.controller.identifier
            tel.offer(
                "telemetry/ident",
                {
                    "cycle": cyc,
                    "arma": list(a),
                    "lambda": result.lam,
                    "alpha": result.alpha,
                    "mode_freq_hz": f_hz,
                    "mode_damping": zeta,
                    "p_trace": float(ident.P.trace()),
                    "prediction_error": result.error,
                },
            )
        key = (state, mode.name)
        if key != self._last_state_mode:
            if self._last_state_mode is not None:
                change = {
                    "cycle": cyc,
                    "t_ns": now,
                    "utc": utc_now(),
                    "event": "state",
                    "from": list(self._last_state_mode),
                    "to": list(key),
                }
                self.events.append(change)
                tel.offer("events", change)
            self._last_state_mode = key
        if periodic:
            report = self.report()
            report["telemetry"] = vars(tel.counters)
            tel.offer("health", report)
            self.status_text = json.dumps(
                {**report, "config": self.config.as_mapping(), "config_hash": self.config_hash},
                default=str,
            )
        tel.flush()

    @property
    def config_hash(self) -> str:
        """SHA-256 (16 hex digits) of the resolved configuration."""
        text = json.dumps(self.config.as_mapping(), sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    def _effective_mode(self, result: StepResult) -> PssMode:
        """The output's source: FAILSAFE, OFF, CPSS (selected, fallback, warm-up) or APSS."""
        if result.state is ControllerState.FAILSAFE:
            return PssMode.FAILSAFE
        mode = _MODE[result.mode]
        if mode is PssMode.APSS and (
            int(result.flags) & _FALLBACK_CPSS
            or (result.state is ControllerState.WARMUP and self._warmup_cpss)
        ):
            return PssMode.CPSS
        return mode

    @property
    def healthy(self) -> bool:
        """The loop works: no recent exception, and the last command was sent."""
        return self._fault_hold == 0 and self._tx_ok

    # -- failure handling --------------------------------------------------------------------
    def _on_exception(self, exc: Exception) -> None:
        self.counters.exceptions += 1
        kind = type(exc).__name__
        self._log_once(f"exc-{kind}", "cycle failed with %s: %s (output ramped to 0)", kind, exc)
        if self._fault_hold == 0:
            self._envelope = abs(self._last_vs)
        self._envelope = max(0.0, self._envelope - self._du_failsafe)
        self._fault_hold = self._fault_hold_cycles
        vs = math.copysign(min(self._envelope, abs(self._last_vs)), self._last_vs)
        self._tx_ok = False
        try:
            if not self._external_failsafe:
                self.controller.set_external_failsafe(True)
                self._external_failsafe = True
            self._send_command(
                AvrPssCmd(vs, PssMode.FAILSAFE, CommandFlags(input_invalid=True, ramping=vs != 0))
            )
            self._last_vs = vs
        except Exception as exc2:
            self._log_once(f"exc2-{type(exc2).__name__}", "fail-safe command failed: %r", exc2)

    def _log_limited(self, level: int, msg: str, *args: object) -> None:
        """Log state changes at most once per LOG_INTERVAL_NS (they are counted anyway)."""
        now = self.clock.now_ns()
        if self._last_limited_log is None or now - self._last_limited_log >= LOG_INTERVAL_NS:
            self._last_limited_log = now
            _LOG.log(level, msg, *args)

    def _log_once(self, key: str, msg: str, *args: object) -> None:
        if key not in self._logged:
            self._logged.add(key)
            _LOG.error(msg + " (logged once)", *args)

    # -- bus recovery ------------------------------------------------------------------------
    @property
    def bus_missing(self) -> bool:
        """The bus could not be opened (yet): the loop runs on a :class:`NoBus`."""
        return isinstance(self.bus, NoBus)

    def _maybe_reopen_bus(self, now_ns: int) -> None:
        """Open the bus when it is missing, or reopen it after REOPEN_AFTER_CYCLES cycles in
        a row with send or receive errors (a broken TCP link to the embedded hub, an
        interface taken down), on the back-off of :attr:`bus_retry`. Needs a
        ``bus_factory``; never raises."""
        if self._bus_factory is None:
            return
        if self.bus_missing:
            if self.bus_retry.due(now_ns):
                self._reopen_bus(now_ns)
            return
        errors = self.counters.tx_errors + self.counters.rx_bus_errors
        if errors == self._bus_errors_seen:
            self._bus_error_cycles = 0
            return
        self._bus_errors_seen = errors
        self._bus_error_cycles += 1
        if self._bus_error_cycles < REOPEN_AFTER_CYCLES or not self.bus_retry.due(now_ns):
            return
        self._reopen_bus(now_ns)

    def _reopen_bus(self, now_ns: int) -> None:
        self.counters.bus_reopen_attempts += 1
        assert self._bus_factory is not None
        try:
            new_bus = self._bus_factory()
        except Exception as exc:
            self.bus_retry.failed(now_ns, exc)
            self._log_limited(
                logging.WARNING,
                "bus open failed: %s (attempt %d; next in %.0f s)",
                exc,
                self.bus_retry.attempts,
                self.bus_retry.delay_s,
            )
            return
        was_missing = self.bus_missing
        old, self.bus = self.bus, new_bus
        with contextlib.suppress(Exception):
            old.shutdown()
        self.counters.bus_reopens += 1
        self._bus_error_cycles = 0
        self._bus_errors_seen = self.counters.tx_errors + self.counters.rx_bus_errors
        self.bus_retry.succeeded(now_ns)
        self._tx_ok = True
        if was_missing:
            _LOG.warning("bus opened: %s", getattr(new_bus, "channel_info", new_bus))
            self._event("bus", state="ok")
        else:
            _LOG.warning("bus reopened after %d failing cycles", REOPEN_AFTER_CYCLES)

    # -- output ------------------------------------------------------------------------------
    def _send_command(self, value: AvrPssCmd) -> None:
        """Send AVR_PSS_CMD; remember its bytes (own-echo check) and when it left (loop delay).
        A loop-delay probe skips one counter value (the AVR sees OKSOMELOST)."""
        counter = self.guards.on_command(
            self._cmd_counter.next, self.counters.cycles, self.clock.now_ns()
        )
        msg = self.codec.encode(value, unit=self.config.unit, counter=counter)
        self.receiver.note_sent(msg)
        self._transmit(msg)

    def _send(self, value: FrameValue, counter: SequenceCounter) -> None:
        self._transmit(self.codec.encode(value, unit=self.config.unit, counter=counter.next()))

    def _transmit(self, msg: can.Message) -> None:
        if self.bus_missing:  # not a send error: reported as "no bus", retried on back-off
            return
        try:
            self.bus.send(msg, timeout=self.config.send_timeout_s)
        except (can.CanError, OSError, ValueError) as exc:
            self.counters.tx_errors += 1
            self._tx_ok = False
            if "tx" not in self._logged:
                self._logged.add("tx")
                _LOG.warning("bus send failed: %s (further failures only counted)", exc)
        else:
            self.counters.tx_frames += 1

    def _send_status(
        self, state: PssState, mode: PssMode, result: StepResult | None = None
    ) -> None:
        alpha = result.alpha if result is not None else math.nan
        lam = result.lam if result is not None else math.nan
        self._send(
            PssStatus(
                state,
                mode,
                alpha,
                lam,
                overrun_count=min(255, self.counters.overruns),
                rx_error_count=min(255, self.counters.rx_errors),
            ),
            self._status_counter,
        )

    def _write_snapshot(self) -> None:
        path = self.config.snapshot.path
        assert path is not None
        try:
            self._snapshot_stat = write_snapshot(
                path, self.controller, self.config.unit, self._snapshot_stat
            )
        except Exception as exc:  # OSError mostly, SnapshotError; never out of the loop
            self.counters.snapshot_errors += 1
            self._log_once("snapshot", "snapshot write to %s failed: %s", path, exc)
        else:
            self.counters.snapshot_writes += 1
            self._snapshot_updates = self.controller.identifier.updates

    @property
    def loop_delay(self) -> LoopDelayMonitor:
        """The loop-delay monitor (round trip command → echo)."""
        return self.guards.loop_delay

    # -- operator hooks ----------------------------------------------------------------------
    def set_mode(self, mode: OutputMode) -> OutputMode:
        """Select APSS, CPSS or OFF (bumpless through the controller's rate limit)."""
        return self.controller.set_mode(mode)

    def _commissioning_report(self) -> dict[str, object]:
        """``{"dither": bool, "left_s": s or None}``: whether the dither is on and how long
        the operator's command keeps it on."""
        on = self.controller.commissioning
        end = self._commission_end
        left = None
        if on and end is not None:
            left = max(0, end - self.counters.cycles) / self.controller.config.rate_hz
        return {"dither": on, "left_s": left}

    def report(self, *, events: bool = False) -> dict[str, object]:
        """Counters, deadline statistics, guards and controller counters as plain data (the
        ``health`` payload); with ``events`` also the latest events (the exit report)."""
        r = self.last_result
        out: dict[str, object] = {
            "unit": self.config.unit,
            "counters": self.counters.as_dict(),
            "controller_counters": dict(self.controller.counters),
            "deadline": self.stats.summary(),
            "e2e_state": self.receiver.state.value,
            "sample_age": self.receiver.ages.summary(),
            "state": None if r is None else r.state.value,
            # the last step's Status flags by name: which reason holds FAILSAFE or DEGRADED
            "flags": None if r is None else (r.flags.name or ""),
            "degraded_by_overruns": self.degraded,
            "snapshot_restored": self.restored,
            "commands": self.commands.counters.as_dict(),
            "commissioning": self._commissioning_report(),
            "limited": None if r is None else bool(int(r.flags) & _LIMITED),
            "last_event": self.events[-1] if self.events else None,
            "bus": self.bus_retry.summary(self.clock.now_ns(), self.bus_missing),
            "operating_mode": self.mode_record.as_dict(),
            "version": self.version,
            **self.guards.summary(),
        }
        if events:
            out["events"] = list(self.events)
        return out


def _next_on_grid(scheduled: int, period: int, now: int) -> int:
    """The first time ``scheduled + k·period`` (k ≥ 1) after ``now``."""
    nxt = scheduled + period
    if nxt <= now:
        nxt += ((now - nxt) // period + 1) * period
    return nxt

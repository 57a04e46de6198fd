"""The HIL plant process: a scenario's plant stepped in real time, speaking the CAN contract.

Every ``1/plant_rate_hz`` of wall time (5 ms by default) the process

1. drains the bus and takes each unit's AVR_PSS_CMD through the AVR-side checks: decode
   (typed errors counted; a CRC, length or range error is an error in the E2E window), E2E
   (:class:`protocol.e2e.E2EReceiver`, with the frame's bytes, so that two interleaved
   command streams are a sequence conflict: INVALID, Vs 0); a repeated command is never
   acted on and does not refresh the command's age. The contract is enforced: a Vs beyond
   the DBC's range (±0.1 pu, ``pss.dbc`` 1.1) is a range error, rejected and counted
   (``SignalRangeError``), never applied;
2. applies Vs per unit: the last accepted command while it is younger than
   ``avr_timeout_periods`` controller periods and the E2E state is VALID, else 0;
3. applies the scenario's plant events when their time has come;
4. steps the plant by one period of the inner loop;

and every ``1/measurement_rate_hz`` (5 ms) it sends each unit's PSS_INPUT (ΔP, Δω, V_t and
``cmd_echo``, the counter of the last command it applied, from which the controller measures
the loop's round trip) through the scenario's bus faults (drop, blackout, corrupt CRC,
delay). Pacing is by absolute deadlines on the monotonic clock; a late wake-up is reported
and caught up (the plant is physics: it does not skip time). Everything is recorded in a
capture (:mod:`sim_hil.hil.capture`: NPZ
at the end, a journal written every second while it runs).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import can

from firmware_py.errors import ProtocolError
from protocol.codec import PssCodec, default_codec
from protocol.e2e import E2EReceiver, E2EState, E2EStatus, SequenceCounter
from protocol.errors import E2ECrcError, FrameLengthError, SignalRangeError
from protocol.faults import FaultConfig, FaultInjectingBus
from protocol.frames import AvrPssCmd, FrameKind, PssInput, PssMode
from sim_hil.hil.capture import PlantCapture
from sim_hil.hil.plant_adapter import PlantAdapter, make_adapter
from sim_hil.scenarios import BUS_FAULTS, Event, Scenario

log = logging.getLogger(__name__)

ALIGN_PERIODS = 20
"""Shortest pre-roll of :meth:`HilPlant.align`, controller periods."""
ALIGN_MAX_PERIODS = 200
"""Longest pre-roll: past :data:`ALIGN_PERIODS` it waits for every controller's commands to
leave FAILSAFE, at most this many periods (then the scenario starts anyway)."""


@dataclass(frozen=True)
class PlantRunConfig:
    """How the HIL plant runs (everything except the bus and the scenario).

    Attributes
    ----------
    rate_hz:
        The controller's sampling rate, Hz: the capture's rate and the unit of
        ``avr_timeout_periods``.
    plant_rate_hz:
        Inner loop rate: how often commands are read and the plant is stepped, Hz.
    measurement_rate_hz:
        PSS_INPUT frame rate, Hz (a whole divisor of ``plant_rate_hz``). Above ``rate_hz``
        the controller's newest sample is at most one frame old when it ticks, as with a
        transducer read at the tick; at ``rate_hz`` it may be up to a period old.
    avr_timeout_periods:
        A command older than this many measurement periods is stale: Vs = 0.
    units:
        Machine name → CAN unit number for every stabilised unit.
    seed:
        Seed of the bus-fault random numbers.
    phase_lead_ms:
        With a controller (:meth:`HilPlant.align`): how long before the controllers'
        commands arrive the plant takes the sample of each controller period. The window
        of one plant step (5 ms) is shared by the sample's transport and the wait for the
        controller's tick (the lead) and by the command's way back (the rest): a sample
        that misses the tick is answered a step late, so is a command that misses the next
        plant step. 3 ms leaves ≈ 2 ms on either side on the development VM (wake-up,
        frame-to-command and hub latencies in BENCHMARKS.md).
    """

    rate_hz: float = 20.0
    plant_rate_hz: float = 200.0
    measurement_rate_hz: float = 200.0
    avr_timeout_periods: int = 3
    units: dict[str, int] = field(default_factory=lambda: {"G1": 1})
    seed: int = 0
    phase_lead_ms: float = 3.0


@dataclass
class AvrSide:
    """The AVR's view of one unit's command stream."""

    unit: int
    e2e: E2EReceiver = field(default_factory=E2EReceiver)
    vs: float = 0.0
    mode: int = -1
    """PssMode of the last accepted command (-1: none yet)."""
    last_ok_ns: int | None = None
    echo: int = 0
    """E2E counter of the last command applied, sent back in PSS_INPUT's ``cmd_echo``."""
    counters: dict[str, int] = field(default_factory=dict)

    def count(self, key: str) -> None:
        self.counters[key] = self.counters.get(key, 0) + 1


def _mean_phase_ns(times_ns: list[int], period_ns: int) -> int:
    """Circular mean of ``times_ns`` modulo ``period_ns``, in 0..period_ns."""
    ang = [2 * math.pi * (a % period_ns) / period_ns for a in times_ns]
    phase = math.atan2(sum(math.sin(x) for x in ang), sum(math.cos(x) for x in ang))
    return round((phase % (2 * math.pi)) / (2 * math.pi) * period_ns)


class HilPlant:
    """Runs one scenario in real time on an open bus. See the module docstring.

    Parameters
    ----------
    scenario:
        The scenario (plant, operating point, events, bus faults).
    bus:
        An open python-can bus; the process owns it (it is shut down by :meth:`close`).
    config:
        Rates, AVR timeout and units.
    codec:
        CAN contract (the packaged ``pss.dbc`` by default).
    clock_ns, sleep:
        Injected monotonic clock and sleep (tests drive them).
    """

    def __init__(
        self,
        scenario: Scenario,
        bus: can.BusABC,
        config: PlantRunConfig,
        codec: PssCodec | None = None,
        clock_ns: Callable[[], int] = time.monotonic_ns,
        sleep: Callable[[float], None] = time.sleep,
    ) -> None:
        self.scenario = scenario
        self.config = config
        self.codec = codec or default_codec()
        self.plant: PlantAdapter = make_adapter(scenario, list(config.units))
        self._clock_ns = clock_ns
        self._sleep = sleep
        self.bus = FaultInjectingBus(
            bus, FaultConfig(), direction="send", seed=config.seed, clock_ns=clock_ns
        )
        self.avr = {name: AvrSide(unit) for name, unit in config.units.items()}
        self._by_unit = {unit: name for name, unit in config.units.items()}
        self._counters = {name: SequenceCounter() for name in config.units}
        self.capture = PlantCapture()
        self.stats: dict[str, int] = {
            "late_wakeups": 0,
            "rx_unknown": 0,
            "rx_errors": 0,
            "frames_sent": 0,
            "inner_steps": 0,
        }
        self.max_late_ms = 0.0
        self._arrivals: list[tuple[str, int]] = []  # (machine, monotonic ns) per command
        self.phase_lead_ms: float | None = None
        self._run_t0_ns: int | None = None
        self._sample_lags: list[int] = []  # ns after its instant each period's sample left

    # -- commands ---------------------------------------------------------------------------
    def _recv(self, timeout: float) -> tuple[bool, can.Message | None]:
        """``(ok, frame)`` from one receive. A receive that fails (the link is down:
        ``ENETDOWN``) is counted in ``rx_errors`` and gives ``(False, None)``: the plant
        runs on with the commands it has (the AVR side's timeout zeroes a silent unit)."""
        try:
            return True, self.bus.recv(timeout=timeout)
        except (can.CanError, OSError, ValueError) as exc:
            self.stats["rx_errors"] += 1
            log.debug("receive failed: %s", exc)
            return False, None

    def _sleep_until(self, deadline_ns: int) -> None:
        now = self._clock_ns()
        if deadline_ns > now:
            self._sleep((deadline_ns - now) / 1e9)

    def _drain(self, now_ns: int) -> None:
        """Handle the frames already received; a failed receive ends the drain."""
        while True:
            ok, msg = self._recv(0)
            if not ok or msg is None:
                return
            self._handle(msg, now_ns)

    def _wait_until(self, deadline_ns: int) -> None:
        """Sleep until ``deadline_ns``. With the real sleep the wait is spent in ``bus.recv``,
        so each command is handled and stamped when it arrives, not at the next plant step
        (the alignment and :meth:`command_timing` need the arrival times)."""
        if self._sleep is not time.sleep:
            self._sleep_until(deadline_ns)
            return
        while (now := self._clock_ns()) < deadline_ns:
            ok, msg = self._recv((deadline_ns - now) / 1e9)
            if not ok:
                self._sleep_until(deadline_ns)
                return
            if msg is not None:
                self._handle(msg, self._clock_ns())
            elif deadline_ns - self._clock_ns() > 500_000:
                # recv gave up well before its timeout: python-can's socketcand client does
                # so at once when the hub closed the connection, so sleep instead of spinning
                self.stats["rx_early_returns"] = self.stats.get("rx_early_returns", 0) + 1
                self._sleep_until(deadline_ns)
                return

    def _handle(self, msg: can.Message, now_ns: int) -> None:
        """One received frame: AVR-side checks of a command (see the module docstring)."""
        try:
            frame = self.codec.decode(msg)
        except ProtocolError as exc:
            self.stats["rx_errors"] += 1
            name = self._command_unit(msg)
            if name is not None:  # a command of ours that fails the contract: never applied
                self.avr[name].count(type(exc).__name__)
                if isinstance(exc, E2ECrcError | FrameLengthError | SignalRangeError):
                    self.avr[name].e2e.update(None, crc_valid=False)
            return
        if frame.kind is not FrameKind.AVR_PSS_CMD:
            return  # our own kind of traffic (status frames, other plants' inputs)
        name = self._by_unit.get(frame.unit)
        if name is None:
            self.stats["rx_unknown"] += 1
            return
        side = self.avr[name]
        self._arrivals.append((name, now_ns))
        before = side.e2e.conflict_entries
        res = side.e2e.update(frame.counter, payload=bytes(msg.data))
        side.count(res.status.name)
        if res.conflict:
            side.count("conflict")  # two interleaved command streams: INVALID, Vs 0
            if side.e2e.conflict_entries != before:
                side.count("conflict_entries")
                log.warning("unit %d: two interleaved command streams: Vs 0", side.unit)
        if res.status is E2EStatus.REPEATED:
            return  # never act on a repeated command
        value = frame.value
        assert isinstance(value, AvrPssCmd)
        if res.usable and math.isfinite(value.vs):
            side.vs = value.vs
            side.mode = int(value.mode)
            side.last_ok_ns = now_ns
            side.echo = frame.counter

    def _command_unit(self, msg: can.Message) -> str | None:
        """The machine whose AVR_PSS_CMD ID ``msg`` carries (None for any other frame)."""
        try:
            spec = self.codec.database.lookup(int(msg.arbitration_id), bool(msg.is_extended_id))
        except ProtocolError:
            return None
        if spec.kind is not FrameKind.AVR_PSS_CMD:
            return None
        return self._by_unit.get(spec.unit)

    def applied_vs(self, now_ns: int) -> dict[str, float]:
        """Vs per unit after the AVR-side checks (stale, not VALID → 0)."""
        limit_ns = int(self.config.avr_timeout_periods * 1e9 / self.config.rate_hz)
        out: dict[str, float] = {}
        for name, side in self.avr.items():
            fresh = side.last_ok_ns is not None and now_ns - side.last_ok_ns < limit_ns
            out[name] = side.vs if fresh and side.e2e.state is E2EState.VALID else 0.0
        return out

    # -- bus faults -------------------------------------------------------------------------
    def _faults_at(self, t: float) -> FaultConfig:
        drop = corrupt = delay = 0.0
        for ev in self.scenario.events:
            if ev.kind not in BUS_FAULTS or not ev.t <= t < ev.t + ev.params["duration"]:
                continue
            if ev.kind == "bus_blackout":
                drop = 1.0
            elif ev.kind == "bus_drop":
                drop = max(drop, ev.params["fraction"])
            elif ev.kind == "bus_corrupt":
                corrupt = max(corrupt, ev.params["fraction"])
            elif ev.kind == "bus_delay":
                delay = max(delay, ev.params["delay_s"])
        return FaultConfig(drop=drop, corrupt_crc=corrupt, delay_s=delay)

    # -- the run ----------------------------------------------------------------------------
    def align(self, seconds: float | None = None, lead_s: float | None = None) -> int:
        """Pre-roll on the steady state and return a start time phase-locked to the controller.

        For ``seconds`` (default: 1 s or :data:`ALIGN_PERIODS` controller periods, whichever
        is longer) the plant sends its (unchanging) initial measurements and reads the
        commands without stepping. The controllers' commands arrive at their tick phase; the
        returned monotonic start time puts the plant's sampling instants ``lead_s`` before
        that phase, so each tick sees a sample taken just before it: the timing the lock-step
        study assumes (``lead_s`` defaults to the config's ``phase_lead_ms``). On that
        phase-locked grid it then goes on sending them until every unit's last accepted
        command is out of FAILSAFE (at most :data:`ALIGN_MAX_PERIODS` periods in all): a
        controller leaves its start-up FAILSAFE after ``recovery_frames`` good samples and a
        full E2E window, which the unlocked pre-roll may not give it (in the VM at 10 Hz the
        samples then met the controller's tick and it stayed FAILSAFE). The services
        tick on the period grid of CLOCK_MONOTONIC, so several controllers share one phase;
        a spread of more than 1 ms between the units' phases is logged as a warning. Returns
        ``now`` when no command arrived.
        """
        cfg = self.config
        if seconds is None:
            seconds = max(1.0, ALIGN_PERIODS / cfg.rate_hz)
        if lead_s is None:
            lead_s = cfg.phase_lead_ms / 1e3
        step_ns = round(1e9 / cfg.measurement_rate_hz)
        period_ns = round(1e9 / cfg.rate_hz)
        t = self._clock_ns()
        end = t + round(seconds * 1e9)
        last = t + max(round(seconds * 1e9), ALIGN_MAX_PERIODS * period_ns)
        self._arrivals.clear()
        failsafe = int(PssMode.FAILSAFE)
        while t < end:
            self._send_measurements(0.0)
            t += step_ns
            self._wait_until(t)
            self._drain(self._clock_ns())
        now = self._clock_ns()
        if not self._arrivals:
            return now
        recent = self._arrivals[-20 * len(self.avr) :]
        phase_ns = _mean_phase_ns([a for _, a in recent], period_ns)
        per_unit = {
            n: _mean_phase_ns([a for m, a in recent if m == n], period_ns)
            for n in {m for m, _ in recent}
        }
        spread = max(
            abs((p - phase_ns + period_ns // 2) % period_ns - period_ns // 2)
            for p in per_unit.values()
        )
        if spread > 1_000_000:
            log.warning(
                "controllers' command phases differ by up to %.1f ms: %s",
                spread / 1e6,
                {n: round(p / 1e6, 2) for n, p in sorted(per_unit.items())},
            )
        start = now - (now % period_ns) + (phase_ns - round(lead_s * 1e9)) % period_ns
        while start <= now + step_ns:
            start += period_ns
        # the steady state on the phase-locked grid until every unit is out of FAILSAFE: before
        # the lock the samples may reach a controller at its tick, half of them late
        while start < last and any(a.mode in (-1, failsafe) for a in self.avr.values()):
            self._wait_until(start)
            self._send_measurements(0.0)
            self._drain(self._clock_ns())
            start += step_ns
        self.phase_lead_ms = lead_s * 1e3
        return start

    def run(
        self,
        duration_s: float | None = None,
        progress: Callable[[float], None] | None = None,
        stop: Callable[[], bool] | None = None,
        start_ns: int | None = None,
    ) -> None:
        """Run the scenario in real time for ``duration_s`` (default: the scenario's).

        ``start_ns`` (monotonic) is when scenario time 0 begins, e.g. from :meth:`align`.
        """
        cfg = self.config
        duration = self.scenario.duration_s if duration_s is None else duration_s
        inner = round(cfg.plant_rate_hz / cfg.rate_hz)
        if inner < 1 or abs(inner * cfg.rate_hz - cfg.plant_rate_hz) > 1e-6:
            raise ValueError("plant_rate_hz must be a whole multiple of rate_hz")
        per_meas = round(cfg.plant_rate_hz / cfg.measurement_rate_hz)
        if per_meas < 1 or abs(per_meas * cfg.measurement_rate_hz - cfg.plant_rate_hz) > 1e-6:
            raise ValueError("plant_rate_hz must be a whole multiple of measurement_rate_hz")
        dt = 1.0 / cfg.plant_rate_hz
        n_inner = round(duration * cfg.plant_rate_hz)
        events: list[Event] = list(self.scenario.plant_events)
        period_ns = round(1e9 * dt)
        t0 = self._clock_ns()
        if start_ns is not None and start_ns > t0:
            self._sleep((start_ns - t0) / 1e9)
            t0 = start_ns  # the grid, not the sleep's overshoot: keeps the phase lead exact
        self._run_t0_ns = t0
        self._arrivals.clear()
        self._sample_lags.clear()
        self._send_measurements(0.0)
        self._record(0.0, t0)
        for k in range(n_inner):
            deadline = t0 + (k + 1) * period_ns
            now = self._clock_ns()
            if deadline > now:
                self._wait_until(deadline)
            else:
                late = (now - deadline) / 1e6
                if late > 1.0:
                    self.stats["late_wakeups"] += 1
                self.max_late_ms = max(self.max_late_ms, late)
            now = self._clock_ns()
            self._drain(now)
            t = k * dt
            while events and events[0].t <= t + 1e-9:
                self.plant.apply(events.pop(0))
            self.plant.step(dt, self.applied_vs(now))
            self.stats["inner_steps"] += 1
            t_next = (k + 1) * dt
            self.bus.faults = self._faults_at(t_next)
            self.bus.release_due()
            if (k + 1) % per_meas == 0:
                if (k + 1) % inner == 0:  # the sample of a controller period: how late
                    self._sample_lags.append(self._clock_ns() - deadline)
                self._send_measurements(t_next)
            if (k + 1) % inner == 0:
                self._record(t_next, now)
                if progress is not None:
                    progress(t_next)
            if stop is not None and stop():
                break

    def command_timing(self) -> dict[str, Any]:
        """When the commands of the last :meth:`run` arrived, against the sampling instants.

        ``phase_ms`` (p1, p50, p99, max) is the arrival time of each AVR_PSS_CMD after the
        latest controller-period sampling instant (wall time of scenario time k/rate_hz; the
        sample itself goes out after that step's integration). A command that arrives within
        one plant step of it (``phase < 1/plant_rate_hz``) acts from the sample's time on,
        as in the lock-step study (this sees the command side only: a sample that reached
        the controller after its tick is not detected here); ``late`` counts the others,
        which act one or more plant steps later. All units together, and per unit under
        ``per_unit``.
        """
        t0 = self._run_t0_ns
        period_ns = round(1e9 / self.config.rate_hz)
        step_ns = round(1e9 / self.config.plant_rate_hz)
        arrivals = [(n, a) for n, a in self._arrivals if t0 is not None and a >= t0]

        def summary(phases: list[int]) -> dict[str, Any]:
            if not phases:
                return {"commands": 0, "late": 0, "phase_ms": {}}
            phases.sort()

            def q(p: float) -> float:
                return round(phases[min(len(phases) - 1, int(p * len(phases)))] / 1e6, 3)

            return {
                "commands": len(phases),
                "late": sum(1 for x in phases if x >= step_ns),
                "phase_ms": {"p1": q(0.01), "p50": q(0.5), "p99": q(0.99), "max": q(1.0)},
            }

        base = 0 if t0 is None else t0
        lags = sorted(self._sample_lags)
        out = summary([(a - base) % period_ns for _, a in arrivals])
        out["sample_lag_ms"] = (
            {
                "p50": round(lags[len(lags) // 2] / 1e6, 3),
                "p99": round(lags[min(len(lags) - 1, int(0.99 * len(lags)))] / 1e6, 3),
                "max": round(lags[-1] / 1e6, 3),
            }
            if lags
            else {}
        )
        out["per_unit"] = {
            name: summary([(a - base) % period_ns for n, a in arrivals if n == name])
            for name in self.avr
        }
        return out

    def _send_measurements(self, t: float) -> None:
        meas = self.plant.measurements()
        for name, unit in self.config.units.items():
            dp, dw, vt = meas[name]
            msg = self.codec.encode(
                PssInput(dp, dw, vt, self.avr[name].echo),
                unit=unit,
                counter=self._counters[name].next(),
            )
            try:
                self.bus.send(msg)
                self.stats["frames_sent"] += 1
            except (can.CanError, OSError) as exc:
                self.stats["tx_errors"] = self.stats.get("tx_errors", 0) + 1
                log.debug("send failed: %s", exc)

    def _record(self, t: float, now_ns: int) -> None:
        values = self.plant.record()
        applied = self.applied_vs(now_ns)
        for name in self.config.units:
            values[f"{name}.vs_applied"] = applied[name]
            values[f"{name}.e2e_valid"] = float(self.avr[name].e2e.state is E2EState.VALID)
            values[f"{name}.cmd_mode"] = float(self.avr[name].mode)
            values[f"{name}.cmd_vs"] = self.avr[name].vs  # of the last accepted command
            last = self.avr[name].last_ok_ns
            values[f"{name}.cmd_age_ms"] = math.inf if last is None else (now_ns - last) / 1e6
        values["utc_s"] = time.time()  # UTC of the row, for exports (COMTRADE, CSV)
        self.capture.add(t, now_ns / 1e9, values)

    def close(self) -> None:
        """Shut the bus down."""
        self.bus.shutdown()

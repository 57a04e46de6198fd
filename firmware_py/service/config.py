"""Configuration of the controller service (``pss controller --config FILE``).

One YAML file; every section is a frozen dataclass validated once, with errors that name the
field by its dotted path (:class:`~firmware_py.errors.ConfigError`). Example::

    unit: 1                      # generator unit, 1..15 (the unit number in the CAN IDs)
    rate_hz: 20                  # sampling and control rate
    bus: {interface: socketcan, channel: can0}
    max_missing: 3               # periods without a usable sample tolerated before FAILSAFE
    max_sample_age_s: 0.075      # default 1.5 periods
    recovery_frames: 10          # consecutive usable samples to leave FAILSAFE
    overrun_degrade_count: 3     # K consecutive overruns → DEGRADED (CPSS output)
    overrun_release_cycles: 40   # on-time cycles in a row to leave it again
    status_period_s: 1.0         # PSS_STATUS rate
    nominal_frequency_hz: 60     # ω0 = 2π·f0 for the speed input
    e2e: {max_delta_counter: 3, window_size: 4, conflict_window: 32, conflict_limit: 2}
    loop_delay: {max_round_trip_periods: 1, action: zero, trip_periods: 3, release_periods: 10}
    stall_periods: 3             # a cycle later than this many periods: the loop stalled
    resume_samples: 5            # after a stall: clean samples (DEGRADED) before APSS output
    foreign_sender_hold_s: 2.0   # FAILSAFE lasts this long after the last foreign command
    snapshot: {path: /var/lib/pss/unit1.json, period_s: 60}
    operating_mode: {path: /var/lib/pss/mode-unit-1.json, initial: off}  # see modestore
    realtime: {sched_fifo_priority: 80, cpu_affinity: [1], mlockall: true, gc_freeze: true,
               idle_latency_us: 0}
    controller: {...}            # firmware_py.config.ControllerConfig

``rate_hz``, ``max_missing`` and ``recovery_frames`` are the service's; they set the
controller's ``rate_hz``, ``max_invalid`` and ``recovery_samples``. The ``controller``
section may repeat them only with the same value, and its ``u_max``/``u_min`` must lie within
the Vs range of the CAN contract (``pss.dbc``: ±0.1 pu), the limit the AVR enforces.

Every number is bounded to a physical range, and what only fails when the objects are built
(the CPSS's pre-warping below Nyquist, the unit's frames in the DBC, the snapshot file) is
checked by :func:`check_startable`, which ``pss controller --check`` runs too: a file that
passes ``--check`` starts.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from firmware_py.config import ControllerConfig, from_mapping, load_yaml, to_mapping
from firmware_py.errors import ConfigError
from firmware_py.service.loopdelay import DelayAction
from firmware_py.service.modestore import OperatingModeConfig
from protocol.bus import BusConfig
from protocol.e2e import E2ECheckConfig, E2EWindowConfig, config_from_mapping

__all__ = [
    "LoopDelayConfig",
    "RealtimeConfig",
    "ServiceConfig",
    "SnapshotConfig",
    "load_service_config",
    "service_config_from_mapping",
]

MAX_UNIT = 15


def _int(name: str, value: object, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(name, f"must be an integer, got {value!r}")
    if not lo <= value <= hi:
        raise ConfigError(name, f"must be in {lo}..{hi}, got {value}")
    return value


def _float(name: str, value: object, lo: float, hi: float, lo_open: bool = True) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(name, f"must be a number, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ConfigError(name, f"must be finite, got {value!r}")
    if v < lo or (lo_open and v == lo) or v > hi:
        op = ">" if lo_open else "≥"
        raise ConfigError(name, f"must be {op} {lo} and ≤ {hi}, got {value!r}")
    return v


def _bool(name: str, value: object) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(name, f"must be true or false, got {value!r}")
    return value


def _known(data: Mapping[str, object], cls: type[Any], prefix: str) -> None:
    names = set(cls.__dataclass_fields__)
    for key in data:
        if key not in names:
            raise ConfigError(
                f"{prefix}{key}", f"unknown setting (known: {', '.join(sorted(names))})"
            )


def _mapping(name: str, value: object) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ConfigError(name, f"must be a mapping, got {type(value).__name__}")
    return value


@dataclass(frozen=True)
class SnapshotConfig:
    """Identifier snapshot file.

    Parameters
    ----------
    path:
        JSON file written atomically on shutdown and every ``period_s``, restored at start;
        ``None``: no snapshot.
    period_s:
        Seconds between periodic writes (0: only on shutdown).
    """

    path: str | None = None
    period_s: float = 60.0

    def __post_init__(self) -> None:
        if self.path is not None and (not isinstance(self.path, str) or not self.path):
            raise ConfigError("snapshot.path", f"must be a file path, got {self.path!r}")
        if isinstance(self.period_s, bool) or self.period_s != 0:
            # each write is an fsync in the loop: not more often than ten times a second
            _float("snapshot.period_s", self.period_s, 0.1, 1e6, lo_open=False)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> SnapshotConfig:
        """Build from the ``snapshot:`` section."""
        return from_mapping(cls, data, prefix="snapshot.")


@dataclass(frozen=True)
class RealtimeConfig:
    """Optional real-time setup of the process; each step degrades with a warning.

    Parameters
    ----------
    sched_fifo_priority:
        SCHED_FIFO priority 1..99 for the loop thread; ``None`` keeps normal scheduling.
    cpu_affinity:
        CPUs to pin the process to; empty keeps the current set.
    mlockall:
        Lock all current and future pages (``mlockall(MCL_CURRENT | MCL_FUTURE)``); about
        380 MB with numpy, python-can and zenoh loaded.
    gc_freeze:
        ``gc.freeze()`` after start-up, so the collector never walks the start-up objects.
    timer_slack:
        ``prctl(PR_SET_TIMERSLACK, 1)``: 1 ns timer slack instead of the default 50 µs.
    idle_latency_us:
        Limit the exit latency of the CPU idle states, µs, through PM QoS
        (``/dev/cpu_dma_latency``, held open while the process runs; it applies to all CPUs
        and needs root). ``0``: no idle state with any exit latency, i.e. the CPUs poll where
        polling is an idle state (x86 ``POLL``; on Arm the shallowest state is WFI).
        ``None`` (default) leaves the idle states alone. Deep idle made the first cycle after
        each sleep several times slower on the development VM (BENCHMARKS.md, "CPU idle
        states"); the price is the power of polling CPUs. Under systemd the unit
        ``pss-cpu-idle.service`` limits only the controllers' CPU instead.
    """

    sched_fifo_priority: int | None = None
    cpu_affinity: tuple[int, ...] = ()
    mlockall: bool = False
    gc_freeze: bool = True
    timer_slack: bool = True
    idle_latency_us: int | None = None

    def __post_init__(self) -> None:
        if self.sched_fifo_priority is not None:
            _int("realtime.sched_fifo_priority", self.sched_fifo_priority, 1, 99)
        if not isinstance(self.cpu_affinity, tuple):
            raise ConfigError("realtime.cpu_affinity", "must be a list of CPU numbers")
        for i, cpu in enumerate(self.cpu_affinity):
            _int(f"realtime.cpu_affinity[{i}]", cpu, 0, 4095)
        _bool("realtime.mlockall", self.mlockall)
        _bool("realtime.gc_freeze", self.gc_freeze)
        _bool("realtime.timer_slack", self.timer_slack)
        if self.idle_latency_us is not None:
            _int("realtime.idle_latency_us", self.idle_latency_us, 0, 1_000_000)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> RealtimeConfig:
        """Build from the ``realtime:`` section."""
        _known(data, cls, "realtime.")
        kwargs = dict(data)
        if "cpu_affinity" in kwargs:
            cpus = kwargs["cpu_affinity"]
            if isinstance(cpus, str | bytes) or not isinstance(cpus, list | tuple):
                raise ConfigError("realtime.cpu_affinity", f"must be a list, got {cpus!r}")
            kwargs["cpu_affinity"] = tuple(cpus)
        return cls(**kwargs)


@dataclass(frozen=True)
class TelemetryConfig:
    """Operator telemetry over zenoh (``telemetry:`` section).

    Parameters
    ----------
    enabled:
        Publish (off by default: a board opts in).
    site:
        Site name in the keys ``pss/<site>/<unit>/…``.
    ident_every:
        Cycles between ``telemetry/ident`` samples.
    connect:
        zenoh endpoints to connect to (client of a router), e.g. ``["tcp/127.0.0.1:7447"]``;
        empty: a loopback-only peer that listens on ``listen``.
    listen:
        Endpoints to listen on as a peer (default ``["tcp/127.0.0.1:0"]``).
    config_file:
        A full zenoh configuration (JSON5) instead of ``connect``/``listen``: the site's
        TLS and access control (``deploy/zenoh/site-controller.json5``).
    """

    enabled: bool = False
    site: str = "site"
    ident_every: int = 5
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ("tcp/127.0.0.1:0",)
    config_file: str | None = None

    def __post_init__(self) -> None:
        _bool("telemetry.enabled", self.enabled)
        if not isinstance(self.site, str) or not self.site or any(c in self.site for c in "/*?#$"):
            raise ConfigError("telemetry.site", f"must be a plain name, got {self.site!r}")
        _int("telemetry.ident_every", self.ident_every, 1, 10**6)
        if self.config_file is not None and (
            not isinstance(self.config_file, str) or not self.config_file
        ):
            raise ConfigError("telemetry.config_file", f"must be a path, got {self.config_file!r}")
        for name in ("connect", "listen"):
            eps = getattr(self, name)
            if not isinstance(eps, tuple) or not all(isinstance(e, str) and e for e in eps):
                raise ConfigError(f"telemetry.{name}", f"must be a list of endpoints, got {eps!r}")

    def zenoh_config(self) -> dict[str, Any]:
        """The zenoh configuration mapping: a client of ``connect``, or a loopback peer."""
        from firmware_py.telemetry import zenoh_config

        return zenoh_config(connect=self.connect, listen=self.listen)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> TelemetryConfig:
        """Build from the ``telemetry:`` section."""
        _known(data, cls, "telemetry.")
        kwargs = dict(data)
        for name in ("connect", "listen"):
            if name in kwargs:
                v = kwargs[name]
                if isinstance(v, str | bytes) or not isinstance(v, list | tuple):
                    raise ConfigError(f"telemetry.{name}", f"must be a list, got {v!r}")
                kwargs[name] = tuple(v)
        return cls(**kwargs)


@dataclass(frozen=True)
class LoopDelayConfig:
    """The guard on the loop's round trip (``loop_delay:`` section; see
    :mod:`firmware_py.service.loopdelay`).

    Parameters
    ----------
    enabled:
        Check the round trip (the AVR must echo the command counter, ``pss.dbc`` 1.1).
    max_round_trip_periods:
        Largest acceptable loop delay, periods, 1..15: 1 means the echo of each command is
        back by the next tick (the controller reads once per period).
    action:
        While beyond the bound: ``zero`` (FAILSAFE: Vs ramps to 0, the identifier is frozen)
        or ``cpss`` (DEGRADED: the CPSS output). ``zero`` by default: in HIL runs of
        smib-normal-load with the delay from 0.5 s on (benchmarks/loop_delay_hil.py, 5 seeds)
        the CPSS on delayed samples gave 0.88× the no-PSS speed IAE at 1 period of delay but
        1.05× at 2 and 1.60× at 4; ``zero`` gives 1.00× (no PSS) at each.
    trip_periods:
        Consecutive periods beyond the bound that trip the guard, 1..100.
    release_periods:
        Consecutive periods within it that release the guard, 1..10000.
    """

    enabled: bool = True
    max_round_trip_periods: int = 1
    action: DelayAction = DelayAction.ZERO
    trip_periods: int = 3
    release_periods: int = 10

    def __post_init__(self) -> None:
        _bool("loop_delay.enabled", self.enabled)
        _int("loop_delay.max_round_trip_periods", self.max_round_trip_periods, 1, 15)
        if not isinstance(self.action, DelayAction):
            raise ConfigError("loop_delay.action", f"must be a DelayAction, got {self.action!r}")
        _int("loop_delay.trip_periods", self.trip_periods, 1, 100)
        _int("loop_delay.release_periods", self.release_periods, 1, 10_000)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> LoopDelayConfig:
        """Build from the ``loop_delay:`` section."""
        _known(data, cls, "loop_delay.")
        kwargs = dict(data)
        if "action" in kwargs:
            allowed = [a.value for a in DelayAction]
            if kwargs["action"] not in allowed:
                raise ConfigError(
                    "loop_delay.action", f"must be one of {allowed}, got {kwargs['action']!r}"
                )
            kwargs["action"] = DelayAction(kwargs["action"])
        return cls(**kwargs)


def _default_controller() -> ControllerConfig:
    return ControllerConfig()


def _vs_range() -> tuple[float, float]:
    """The physical range of AVR_PSS_CMD's Vs in the packaged ``pss.dbc``, pu."""
    from protocol.codec import default_codec
    from protocol.frames import FrameKind

    spec = default_codec().database.spec(FrameKind.AVR_PSS_CMD, 1)
    vs = next(sig for sig in spec.signals if sig.field == "vs")
    return vs.to_physical(vs.raw_min), vs.to_physical(vs.raw_max)


@dataclass(frozen=True)
class ServiceConfig:
    """The whole controller service: unit, bus, timing, safety, snapshot, real time.

    Parameters
    ----------
    bus:
        Which CAN interface to open (:class:`protocol.bus.BusConfig`).
    unit:
        Generator unit 1..15 (selects the frame IDs).
    rate_hz:
        Sampling and control rate, Hz, 5..1000; must equal ``controller.rate_hz``.
    max_missing:
        Consecutive periods without a usable sample that are held before FAILSAFE; the
        controller's ``max_invalid``.
    max_sample_age_s:
        A sample older than this (from its receive time, monotonic clock) is not used, s;
        ``None``: 1.5 periods.
    recovery_frames:
        Consecutive usable samples to leave FAILSAFE; the controller's ``recovery_samples``.
    overrun_degrade_count:
        K: this many consecutive deadline overruns set DEGRADED (CPSS output).
    overrun_release_cycles:
        On-time cycles in a row that release DEGRADED again.
    status_period_s:
        Period of PSS_STATUS, s.
    nominal_frequency_hz:
        f0 of ω0 = 2π·f0, Hz: the speed input is ω0·Δω in rad/s.
    send_timeout_s:
        Timeout of each ``bus.send``, s (0: never wait for the transmit queue).
    rx_budget:
        Fraction of the period the receive drain may take before the rest waits a tick.
    watchdog:
        Send systemd ``sd_notify`` messages when ``$NOTIFY_SOCKET`` is set.
    stall_periods:
        A cycle that starts more than this many periods after it was due means the process
        was stopped or starved: the backlog is discarded and the input re-validated.
    resume_samples:
        After a stall, consecutive usable samples (DEGRADED: CPSS output meanwhile) before
        APSS output is used again.
    foreign_sender_hold_s:
        An AVR_PSS_CMD of this unit that this service did not send (a second controller)
        holds FAILSAFE until this long after the last one, s.
    e2e_check, e2e_window:
        E2E Profile 2 receiver settings (``e2e:`` section).
    loop_delay:
        See :class:`LoopDelayConfig`.
    snapshot, realtime:
        See :class:`SnapshotConfig`, :class:`RealtimeConfig`.
    operating_mode:
        The operator's mode file and the first-boot mode
        (:class:`~firmware_py.service.modestore.OperatingModeConfig`); with a file the
        ``controller`` section must not set ``mode``.
    controller:
        The controller's own configuration.
    """

    bus: BusConfig
    unit: int = 1
    rate_hz: float = 20.0
    max_missing: int = 3
    max_sample_age_s: float | None = None
    recovery_frames: int = 10
    overrun_degrade_count: int = 3
    overrun_release_cycles: int = 40
    status_period_s: float = 1.0
    nominal_frequency_hz: float = 60.0
    send_timeout_s: float = 0.0
    rx_budget: float = 0.25
    watchdog: bool = True
    stall_periods: int = 3
    resume_samples: int = 5
    foreign_sender_hold_s: float = 2.0
    e2e_check: E2ECheckConfig = field(default_factory=E2ECheckConfig)
    e2e_window: E2EWindowConfig = field(default_factory=E2EWindowConfig)
    loop_delay: LoopDelayConfig = field(default_factory=LoopDelayConfig)
    snapshot: SnapshotConfig = field(default_factory=SnapshotConfig)
    realtime: RealtimeConfig = field(default_factory=RealtimeConfig)
    telemetry: TelemetryConfig = field(default_factory=TelemetryConfig)
    operating_mode: OperatingModeConfig = field(default_factory=OperatingModeConfig)
    controller: ControllerConfig = field(default_factory=_default_controller)

    def __post_init__(self) -> None:
        if not isinstance(self.bus, BusConfig):
            raise ConfigError("bus", "must be a BusConfig")
        _int("unit", self.unit, 1, MAX_UNIT)
        # below 5 Hz a stabiliser cannot see the local modes (1-2.5 Hz) at all
        _float("rate_hz", self.rate_hz, 5.0, 1000.0, lo_open=False)
        period_s = 1.0 / self.rate_hz
        _int("max_missing", self.max_missing, 0, 1000)
        if self.max_sample_age_s is not None:
            _float("max_sample_age_s", self.max_sample_age_s, 0.0, 10.0)
        _int("recovery_frames", self.recovery_frames, 1, 10_000)
        _int("overrun_degrade_count", self.overrun_degrade_count, 1, 1000)
        _int("overrun_release_cycles", self.overrun_release_cycles, 1, 100_000)
        _float("status_period_s", self.status_period_s, 0.01, 3600.0, lo_open=False)
        _float("nominal_frequency_hz", self.nominal_frequency_hz, 10.0, 500.0, lo_open=False)
        # a send that may block for a whole period guarantees an overrun
        _float("send_timeout_s", self.send_timeout_s, 0.0, period_s / 2, lo_open=False)
        _float("rx_budget", self.rx_budget, 0.0, 0.9)
        _bool("watchdog", self.watchdog)
        _int("stall_periods", self.stall_periods, 1, 1000)
        _int("resume_samples", self.resume_samples, 1, 1000)
        _float("foreign_sender_hold_s", self.foreign_sender_hold_s, 0.0, 3600.0)
        if not isinstance(self.loop_delay, LoopDelayConfig):
            raise ConfigError("loop_delay", "must be a LoopDelayConfig")
        ctl = self.controller
        if not isinstance(ctl, ControllerConfig):
            raise ConfigError("controller", "must be a ControllerConfig")
        lo, hi = _vs_range()
        for name, value in (("u_max", ctl.u_max), ("u_min", ctl.u_min)):
            if not lo <= value <= hi:
                raise ConfigError(
                    f"controller.{name}",
                    f"is {value!r} pu, beyond the Vs range of the CAN contract "
                    f"[{lo:g}, {hi:g}] pu (pss.dbc): the AVR rejects such commands",
                )
        for own, theirs in (
            ("rate_hz", "rate_hz"),
            ("max_missing", "max_invalid"),
            ("recovery_frames", "recovery_samples"),
        ):
            if getattr(ctl, theirs) != getattr(self, own):
                raise ConfigError(
                    f"controller.{theirs}",
                    f"is {getattr(ctl, theirs)!r} but the service's {own} is "
                    f"{getattr(self, own)!r}; set {own} at the top level only",
                )

    @property
    def period_ns(self) -> int:
        """Sampling period, ns."""
        return round(1e9 / self.rate_hz)

    @property
    def sample_age_limit_ns(self) -> int:
        """Oldest usable sample, ns (``max_sample_age_s`` or 1.5 periods)."""
        if self.max_sample_age_s is None:
            return self.period_ns * 3 // 2
        return round(self.max_sample_age_s * 1e9)

    @property
    def omega0(self) -> float:
        """ω0 = 2π·f0, electrical rad/s."""
        return 2.0 * math.pi * self.nominal_frequency_hz

    def as_mapping(self) -> dict[str, Any]:
        """Plain data of the resolved configuration, for the start-up log line."""
        out: dict[str, Any] = {}
        for name in self.__dataclass_fields__:
            value = getattr(self, name)
            if name == "bus":
                out[name] = {
                    "interface": value.interface,
                    "channel": value.channel,
                    "bitrate": value.bitrate,
                    "options": dict(value.options),
                }
            elif name in ("e2e_check", "e2e_window"):
                out.setdefault("e2e", {}).update(
                    {k: getattr(value, k) for k in value.__dataclass_fields__}
                )
            elif name == "controller":
                out[name] = to_mapping(value)
            elif name in ("snapshot", "realtime", "telemetry", "loop_delay", "operating_mode"):
                out[name] = {
                    k: list(v) if isinstance(v, tuple) else getattr(v, "value", v)
                    for k, v in ((k, getattr(value, k)) for k in value.__dataclass_fields__)
                }
            else:
                out[name] = value
        return out


_SCALARS = (
    "unit",
    "rate_hz",
    "max_missing",
    "max_sample_age_s",
    "recovery_frames",
    "overrun_degrade_count",
    "overrun_release_cycles",
    "status_period_s",
    "nominal_frequency_hz",
    "send_timeout_s",
    "rx_budget",
    "watchdog",
    "stall_periods",
    "resume_samples",
    "foreign_sender_hold_s",
)
_SECTIONS = (
    "bus",
    "e2e",
    "loop_delay",
    "snapshot",
    "realtime",
    "telemetry",
    "operating_mode",
    "controller",
)
_FLOATS = frozenset(
    {
        "rate_hz",
        "max_sample_age_s",
        "status_period_s",
        "nominal_frequency_hz",
        "send_timeout_s",
        "rx_budget",
        "foreign_sender_hold_s",
    }
)


def service_config_from_mapping(data: Mapping[str, Any]) -> ServiceConfig:
    """Build a :class:`ServiceConfig` from the YAML mapping (see the module docstring).

    Raises
    ------
    ConfigError
        On a missing ``bus``, an unknown key, or a mistyped or out-of-range value; the error
        names the field, e.g. ``realtime.sched_fifo_priority``.
    """
    data = _mapping("(top level)", data)
    known = set(_SCALARS) | set(_SECTIONS)
    for key in data:
        if key not in known:
            raise ConfigError(str(key), f"unknown setting (known: {', '.join(sorted(known))})")
    if "bus" not in data:
        raise ConfigError("bus", "is required (interface, channel, ...)")
    kwargs: dict[str, Any] = {}
    for key in _SCALARS:
        if key in data:
            value = data[key]
            if key in _FLOATS and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)
            kwargs[key] = value
    kwargs["bus"] = BusConfig.from_mapping(_mapping("bus", data["bus"]), prefix="bus")
    if "e2e" in data:
        check, window = config_from_mapping(_mapping("e2e", data["e2e"]), prefix="e2e")
        kwargs["e2e_check"], kwargs["e2e_window"] = check, window
    if "loop_delay" in data:
        kwargs["loop_delay"] = LoopDelayConfig.from_mapping(
            _mapping("loop_delay", data["loop_delay"])
        )
    if "snapshot" in data:
        kwargs["snapshot"] = SnapshotConfig.from_mapping(_mapping("snapshot", data["snapshot"]))
    if "realtime" in data:
        kwargs["realtime"] = RealtimeConfig.from_mapping(_mapping("realtime", data["realtime"]))
    if "telemetry" in data:
        kwargs["telemetry"] = TelemetryConfig.from_mapping(_mapping("telemetry", data["telemetry"]))
    if "operating_mode" in data:
        om = OperatingModeConfig.from_mapping(_mapping("operating_mode", data["operating_mode"]))
        if om.path is not None and "mode" in (data.get("controller") or {}):
            raise ConfigError(
                "controller.mode",
                "is set by the operator (pss mode) and kept in operating_mode.path; the unit "
                f"starts in operating_mode.initial ({om.initial}) until then: remove it",
            )
        kwargs["operating_mode"] = om
    kwargs["controller"] = _controller_section(
        _mapping("controller", data.get("controller") or {}),
        rate_hz=kwargs.get("rate_hz", 20.0),
        max_missing=kwargs.get("max_missing", 3),
        recovery_frames=kwargs.get("recovery_frames", 10),
    )
    return ServiceConfig(**kwargs)


_SERVICE_OWNED = frozenset({"rate_hz", "max_invalid", "recovery_samples"})


def _controller_section(
    data: Mapping[str, Any], *, rate_hz: object, max_missing: object, recovery_frames: object
) -> ControllerConfig:
    # Fill in the service-owned fields the section left out, then build once, so that a
    # cross-field error (the CPSS's pre-warping against the rate) names its own field.
    overrides: dict[str, Any] = {}
    for theirs, value in (
        ("rate_hz", rate_hz),
        ("max_invalid", max_missing),
        ("recovery_samples", recovery_frames),
    ):
        if theirs not in data:
            overrides[theirs] = value
    try:
        return from_mapping(ControllerConfig, {**overrides, **data}, prefix="controller.")
    except ConfigError as exc:
        if not overrides or exc.field.removeprefix("controller.") not in _SERVICE_OWNED:
            raise
    # The top-level value itself is bad: ServiceConfig names it there.
    ctl = from_mapping(ControllerConfig, data, prefix="controller.")
    try:
        return replace(ctl, **overrides)
    except (ConfigError, TypeError):
        return ctl


def load_service_config(path: str | Path) -> ServiceConfig:
    """Read and validate the YAML file at ``path``."""
    return service_config_from_mapping(load_yaml(path))

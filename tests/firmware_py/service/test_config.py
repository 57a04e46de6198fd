"""ServiceConfig: YAML loading, defaults, and errors that name the field."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from firmware_py.config import InputSignal
from firmware_py.errors import ConfigError
from firmware_py.service.config import (
    RealtimeConfig,
    ServiceConfig,
    SnapshotConfig,
    load_service_config,
    service_config_from_mapping,
)
from protocol.bus import BusConfig

BUS = {"interface": "virtual", "channel": "cfg"}


def test_defaults() -> None:
    cfg = service_config_from_mapping({"bus": BUS})
    assert (cfg.unit, cfg.rate_hz, cfg.max_missing, cfg.recovery_frames) == (1, 20.0, 3, 10)
    assert cfg.period_ns == 50_000_000
    assert cfg.sample_age_limit_ns == 75_000_000
    assert cfg.controller.rate_hz == 20.0 and cfg.controller.max_invalid == 3
    assert cfg.controller.input_signal is InputSignal.SPEED
    assert cfg.omega0 == pytest.approx(376.99, abs=0.01)
    assert cfg.snapshot == SnapshotConfig() and cfg.realtime == RealtimeConfig()
    assert cfg.as_mapping()["e2e"]["window_size"] == 4


def test_yaml_file_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "pss.yaml"
    path.write_text(
        """
unit: 4
rate_hz: 50
bus: {interface: virtual, channel: yaml}
max_missing: 5
max_sample_age_s: 0.03
recovery_frames: 20
overrun_degrade_count: 2
e2e: {window_size: 6, min_ok_invalid: 4}
snapshot: {path: /tmp/x.json, period_s: 30}
realtime: {sched_fifo_priority: 80, cpu_affinity: [1], mlockall: true, gc_freeze: false}
controller:
  input_signal: dp
  washout_s: 3.0
  identifier: {lambda_min: 0.97}
""",
        encoding="utf-8",
    )
    cfg = load_service_config(path)
    assert cfg.unit == 4 and cfg.rate_hz == 50.0 and cfg.period_ns == 20_000_000
    assert cfg.sample_age_limit_ns == 30_000_000
    assert cfg.controller.rate_hz == 50.0
    assert cfg.controller.max_invalid == 5 and cfg.controller.recovery_samples == 20
    assert cfg.controller.input_signal is InputSignal.DP
    assert cfg.controller.identifier.lambda_min == 0.97
    assert cfg.e2e_window.window_size == 6 and cfg.e2e_window.min_ok_invalid == 4
    assert cfg.realtime == RealtimeConfig(80, (1,), True, False, True)
    assert cfg.snapshot == SnapshotConfig("/tmp/x.json", 30.0)
    assert cfg.bus == BusConfig("virtual", "yaml")


@pytest.mark.parametrize(
    ("patch", "field"),
    [
        ({"unit": 0}, "unit"),
        ({"unit": 16}, "unit"),
        ({"unit": "one"}, "unit"),
        ({"rate_hz": 0}, "rate_hz"),
        ({"rate_hz": "fast"}, "rate_hz"),
        ({"max_missing": -1}, "max_missing"),
        ({"max_sample_age_s": 0}, "max_sample_age_s"),
        ({"recovery_frames": 0}, "recovery_frames"),
        ({"overrun_degrade_count": 0}, "overrun_degrade_count"),
        ({"status_period_s": -1.0}, "status_period_s"),
        ({"rx_budget": 1.5}, "rx_budget"),
        ({"watchdog": "yes"}, "watchdog"),
        ({"colour": "blue"}, "colour"),
        ({"bus": {"interface": "udp_multicast"}}, "bus.interface"),
        ({"bus": {"channel": "x"}}, "bus.interface"),
        ({"bus": "can0"}, "bus"),
        ({"e2e": {"window_size": 0}}, "e2e.window_size"),
        ({"e2e": {"bogus": 1}}, "e2e.bogus"),
        ({"snapshot": {"period_s": -5}}, "snapshot.period_s"),
        ({"snapshot": {"where": "x"}}, "snapshot.where"),
        ({"realtime": {"sched_fifo_priority": 100}}, "realtime.sched_fifo_priority"),
        ({"realtime": {"cpu_affinity": 1}}, "realtime.cpu_affinity"),
        ({"realtime": {"cpu_affinity": [0, -1]}}, "realtime.cpu_affinity[1]"),
        ({"realtime": {"mlockall": 1}}, "realtime.mlockall"),
        ({"realtime": {"idle_latency_us": -1}}, "realtime.idle_latency_us"),
        ({"realtime": {"idle_latency_us": "poll"}}, "realtime.idle_latency_us"),
        ({"realtime": {"turbo": True}}, "realtime.turbo"),
        ({"controller": {"rate_hz": 50}}, "controller.rate_hz"),
        ({"controller": {"max_invalid": 7}}, "controller.max_invalid"),
        ({"controller": {"recovery_samples": 2}}, "controller.recovery_samples"),
        ({"controller": {"identifier": {"lambda_min": 2}}}, "controller.identifier.lambda_min"),
        ({"controller": {"u_max": "big"}}, "controller.u_max"),
        ({"controller": {"nope": 1}}, "controller.nope"),
    ],
)
def test_errors_name_the_field(patch: dict[str, Any], field: str) -> None:
    data: dict[str, Any] = {"bus": BUS, **patch}
    with pytest.raises(ConfigError) as info:
        service_config_from_mapping(data)
    assert info.value.field == field


def test_bus_is_required() -> None:
    with pytest.raises(ConfigError) as info:
        service_config_from_mapping({"unit": 1})
    assert info.value.field == "bus"


def test_controller_section_may_repeat_service_values() -> None:
    cfg = service_config_from_mapping(
        {"bus": BUS, "rate_hz": 50, "controller": {"rate_hz": 50.0, "max_invalid": 3}}
    )
    assert cfg.controller.rate_hz == 50.0


def test_direct_construction_is_validated() -> None:
    with pytest.raises(ConfigError) as info:
        ServiceConfig(bus=BusConfig("virtual", "x"), rate_hz=50.0)  # controller still 20 Hz
    assert info.value.field == "controller.rate_hz"
    with pytest.raises(ConfigError):
        RealtimeConfig(cpu_affinity=[1])  # type: ignore[arg-type]


def test_missing_file_is_a_config_error(tmp_path: Path) -> None:
    with pytest.raises(ConfigError):
        load_service_config(tmp_path / "absent.yaml")

"""Configs fully validated, and ``--check`` does everything a start does (issue 11 item 6).

Before: ``rate_hz: 1`` passed ``pss controller --check`` and the start then crashed with a
ValueError from the CPSS's Tustin pre-warping (a restart loop under systemd). The class of
problem: values checked one by one, while what fails only when objects are built was not
checked at all. Now every number is bounded, cross-field rules are config errors, and
``--check`` builds the service; the property test below says that whatever the
configuration loader accepts also builds and runs.
"""

from __future__ import annotations

import math
import tracemalloc
from pathlib import Path
from typing import Any

import can
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from firmware_py.cli import main
from firmware_py.config import load_yaml
from firmware_py.errors import ConfigError
from firmware_py.service.clock import FakeClock
from firmware_py.service.config import service_config_from_mapping
from firmware_py.service.loop import ControllerService
from firmware_py.service.sdnotify import SdNotifier

BUS = {"interface": "virtual", "channel": "hardening"}
MAX_BYTES = 1 << 20  # firmware_py.config.MAX_CONFIG_BYTES (literal: the test also runs on 1.0)


def _check(path: Path, capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    code = main(["controller", "--config", str(path), "--check"])
    return code, capsys.readouterr().err


def test_rate_hz_1_fails_check_with_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "r1.yaml"
    cfg.write_text("bus: {interface: virtual, channel: r1}\nrate_hz: 1\n")
    code, err = _check(cfg, capsys)
    assert code == 2 and "rate_hz" in err and "Traceback" not in err


def test_prewarping_at_or_above_nyquist_is_a_config_error() -> None:
    with pytest.raises(ConfigError) as info:
        service_config_from_mapping(
            {"bus": BUS, "rate_hz": 5, "controller": {"cpss": {"prewarp_hz": 3.0}}}
        )
    assert info.value.field == "controller.cpss.prewarp_hz"


def test_u_limits_beyond_the_contract_are_refused() -> None:
    for name, value in (("u_max", 0.2), ("u_min", -0.5)):
        with pytest.raises(ConfigError) as info:
            service_config_from_mapping({"bus": BUS, "controller": {name: value}})
        assert info.value.field == f"controller.{name}"
        assert "pss.dbc" in info.value.message
    ok = service_config_from_mapping({"bus": BUS, "controller": {"u_max": 0.1, "u_min": -0.1}})
    assert ok.controller.u_max == 0.1


@pytest.mark.parametrize(
    ("patch", "field"),
    [
        ({"rate_hz": 4.9}, "rate_hz"),
        ({"rate_hz": 1001}, "rate_hz"),
        ({"max_missing": 1001}, "max_missing"),
        ({"max_sample_age_s": 11.0}, "max_sample_age_s"),
        ({"status_period_s": 0.001}, "status_period_s"),
        ({"nominal_frequency_hz": 5.0}, "nominal_frequency_hz"),
        ({"send_timeout_s": 0.03}, "send_timeout_s"),  # more than half a 50 ms period
        ({"rx_budget": 0.95}, "rx_budget"),
        ({"stall_periods": 0}, "stall_periods"),
        ({"resume_samples": 0}, "resume_samples"),
        ({"foreign_sender_hold_s": 0.0}, "foreign_sender_hold_s"),
        ({"loop_delay": {"max_round_trip_periods": 16}}, "loop_delay.max_round_trip_periods"),
        ({"loop_delay": {"action": "hold"}}, "loop_delay.action"),
        ({"snapshot": {"period_s": 0.01}}, "snapshot.period_s"),
        ({"e2e": {"conflict_limit": 40}}, "e2e.conflict_limit"),
        ({"controller": {"washout_s": 1000.0}}, "controller.washout_s"),
        ({"controller": {"failsafe_rate": 0.001}}, "controller.failsafe_rate"),
        ({"controller": {"rate_limit": 1e6}}, "controller.rate_limit"),
        ({"controller": {"warmup_samples": 10**7}}, "controller.warmup_samples"),
        ({"controller": {"cpss": {"T5": 1000.0}}}, "controller.cpss.T5"),
        ({"controller": {"cpss": {"KS": 500.0}}}, "controller.cpss.KS"),
        ({"controller": {"cpss": {"prewarp_hz": 11.0}}}, "controller.cpss.prewarp_hz"),
    ],
)
def test_every_number_is_bounded(patch: dict[str, Any], field: str) -> None:
    with pytest.raises(ConfigError) as info:
        service_config_from_mapping({"bus": BUS, **patch})
    assert info.value.field == field


# -- whatever the loader accepts, starts -------------------------------------------------------

_numbers = st.one_of(st.integers(-10, 10_000), st.floats(-1e3, 1e4, allow_nan=False))


@settings(max_examples=150, deadline=None)
@given(
    st.fixed_dictionaries(
        {},
        optional={
            "rate_hz": _numbers,
            "max_missing": st.integers(-1, 2000),
            "recovery_frames": st.integers(-1, 20_000),
            "send_timeout_s": st.floats(0, 0.5),
            "controller": st.fixed_dictionaries(
                {},
                optional={
                    "washout_s": _numbers,
                    "rate_limit": _numbers,
                    "failsafe_rate": _numbers,
                    "u_max": st.floats(-0.2, 0.2),
                    "u_min": st.floats(-0.2, 0.2),
                    "cpss": st.fixed_dictionaries(
                        {},
                        optional={
                            "prewarp_hz": st.floats(0, 20),
                            "T1": _numbers,
                            "T2": _numbers,
                            "T5": _numbers,
                            "A1": st.floats(0, 20),
                            "A2": st.floats(0, 20),
                        },
                    ),
                },
            ),
        },
    )
)
@example({"rate_hz": 1})
@example({"rate_hz": 2.5})
def test_what_the_loader_accepts_builds_and_runs(patch: dict[str, Any]) -> None:
    try:
        cfg = service_config_from_mapping({"bus": BUS, **patch})
    except ConfigError:
        return
    from firmware_py.service.runner import check_startable

    check_startable(cfg)
    bus = can.Bus(interface="virtual", channel="hardening-run", ignore_config=True)
    try:
        svc = ControllerService(cfg, bus, clock=FakeClock(), notifier=SdNotifier(environ={}))
        for _ in range(3):
            info = svc.run_cycle()
            assert math.isfinite(info.vs)
        assert svc.counters.exceptions == 0
    finally:
        bus.shutdown()


# -- the file itself -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("content", "problem"),
    [
        (b"bus: {interface: virtual}\n\x00\x01\x02", "binary"),
        ("bus: {interface: virtual, channel: caf\xe9}\n".encode("latin-1"), "UTF-8"),
        (b"a: " + b"[" * 5000 + b"]" * 5000 + b"\n", "nested deeper"),
        (b"bus: {interface: virtual}\nunit: 1\nunit: 2\n", "duplicate key"),
        (b"bus: &b {interface: virtual}\nother: *b\n", "aliases"),
        (b"- just\n- a list\n", "mapping"),
        (b"bus: [unclosed\n", "not valid YAML"),
        (b"#" * (MAX_BYTES + 1), "larger than"),
    ],
)
def test_bad_files_are_config_errors_with_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], content: bytes, problem: str
) -> None:
    path = tmp_path / "bad.yaml"
    path.write_bytes(content)
    with pytest.raises(ConfigError, match=problem):
        load_yaml(path)
    code, err = _check(path, capsys)
    assert code == 2 and problem in err and "Traceback" not in err


def test_dev_zero_is_read_only_up_to_the_limit() -> None:
    tracemalloc.start()
    try:
        with pytest.raises(ConfigError, match="larger than"):
            load_yaml("/dev/zero")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 4 * MAX_BYTES  # one bounded read, not an endless one


# -- the snapshot file ---------------------------------------------------------------------------


def _snap_config(tmp_path: Path, target: Path) -> Path:
    cfg = tmp_path / "c.yaml"
    cfg.write_text(
        f"bus: {{interface: virtual, channel: snap}}\nsnapshot: {{path: {target}, period_s: 0}}\n"
    )
    return cfg


@pytest.mark.parametrize("kind", ["text", "json", "directory", "other-unit"])
def test_check_refuses_a_snapshot_path_that_is_not_a_snapshot(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], kind: str
) -> None:
    target = tmp_path / "target"
    if kind == "text":
        target.write_text("root:x:0:0\n")
    elif kind == "json":
        target.write_text('{"important": true}')
    elif kind == "directory":
        target.mkdir()
    else:
        target.write_text('{"format": "pss-controller-service/1", "unit": 2, "controller": {}}')
    before = target.read_text() if target.is_file() else None
    code, err = _check(_snap_config(tmp_path, target), capsys)
    assert code == 2 and "snapshot.path" in err and "Traceback" not in err
    assert (target.read_text() if target.is_file() else None) == before


def test_stale_temporary_files_are_cleaned_at_start(tmp_path: Path) -> None:
    snap = tmp_path / "unit1.json"
    stale = [tmp_path / ".unit1.json.abc123.tmp", tmp_path / ".unit1.json.zz.tmp"]
    for p in stale:
        p.write_text("{half")
    keep = tmp_path / ".other.json.x.tmp"
    keep.write_text("not ours")
    cfg = service_config_from_mapping({"bus": BUS, "snapshot": {"path": str(snap), "period_s": 0}})
    bus = can.Bus(interface="virtual", channel="stale", ignore_config=True)
    try:
        svc = ControllerService(cfg, bus, clock=FakeClock(), notifier=SdNotifier(environ={}))
        svc.start()
    finally:
        bus.shutdown()
    assert not any(p.exists() for p in stale) and keep.exists()


def test_the_size_limit_is_the_documented_one() -> None:
    from firmware_py.config import MAX_CONFIG_BYTES

    assert MAX_CONFIG_BYTES == MAX_BYTES

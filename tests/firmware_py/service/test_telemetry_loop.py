"""Telemetry from the service loop into the in-memory sink (fake clock, virtual bus)."""

from __future__ import annotations

from collections.abc import Callable

from firmware_py.telemetry import MemorySink, TelemetryPublisher
from tests.firmware_py.service.conftest import Rig


def test_fast_ident_health_events(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    sink = MemorySink()
    rig.service.telemetry = TelemetryPublisher(sink, "pss/test/1")
    rig.cycles(60)  # 3 s at 20 Hz
    fast = sink.on("/telemetry/fast")
    assert [p["cycle"] for p in fast] == list(range(1, 61))  # every cycle, none lost
    assert all({"y", "vs", "mode", "state", "limited"} <= set(p) for p in fast)
    ident = sink.on("/telemetry/ident")
    assert [p["cycle"] for p in ident] == list(range(5, 61, 5))
    assert {"arma", "lambda", "alpha", "mode_freq_hz", "mode_damping", "p_trace"} <= set(ident[0])
    health = sink.on("/health")
    assert 2 <= len(health) <= 4  # once a second
    assert "deadline" in health[-1] and "counters" in health[-1]
    # the loop's measured round trip (issue 11): command → its echo in PSS_INPUT
    assert health[-1]["loop_delay"]["round_trip_periods"] == 1
    assert health[-1]["loop_delay"]["round_trip_ms"] == 50.0  # fake clock: exact
    events = sink.on("/events")
    assert events and events[0]["event"] == "state"  # warm-up -> active at least
    status = rig.service.status_text
    assert '"config_hash"' in status and '"config"' in status
    assert rig.service.telemetry.counters.dropped == 0


def test_a_failing_sink_does_not_touch_control(make_rig: Callable[..., Rig]) -> None:
    class Broken:
        def put(self, key: str, payload: bytes) -> None:
            raise OSError("router gone")

        def close(self) -> None:
            pass

    rig = make_rig()
    rig.service.telemetry = TelemetryPublisher(Broken(), "pss/test/1")
    frames = rig.cycles(40)
    assert sum(1 for f in frames if f.kind.name == "AVR_PSS_CMD") == 40  # a command every cycle
    assert rig.service.counters.exceptions == 0
    assert rig.service.telemetry.counters.errors > 0


def test_operator_command_takes_effect_within_one_period_and_is_bumpless(
    make_rig: Callable[..., Rig],
) -> None:
    from firmware_py.commands import CommandRequest

    rig = make_rig()
    sink = MemorySink()
    rig.service.telemetry = TelemetryPublisher(sink, "pss/test/1")
    rig.cycles(60)
    cfg = rig.service.config.controller
    step_max = cfg.rate_limit * cfg.period_s
    prev = rig.service.last_result.u if rig.service.last_result else 0.0
    req = CommandRequest("off", caller="test")
    assert rig.service.commands.submit(req)
    rig.cycle()
    assert req.done.is_set() and req.result["ok"] and req.result["mode"] == "off"
    assert rig.service.last_result is not None
    assert rig.service.last_result.mode.value == "off"  # in effect in the very next cycle
    for _ in range(10):
        u = rig.service.last_result.u
        assert abs(u - prev) <= step_max + 1e-12  # no jump larger than the rate limit
        prev = u
        rig.cycle()
    assert rig.service.last_result.u == 0.0
    (event,) = [e for e in sink.on("/events") if e.get("event") == "command"]
    assert (event["mode"], event["previous"], event["caller"]) == ("off", "apss", "test")
    assert event["utc"].endswith("Z") and req.result["utc"] == event["utc"]


def test_guard_events_are_published_with_utc(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    sink = MemorySink()
    rig.service.telemetry = TelemetryPublisher(sink, "pss/test/1")
    rig.cycles(80)
    rig.clock.jump_on_next_sleep(500_000_000)  # a stall of 0.5 s
    rig.cycles(10)
    ev = [e for e in sink.on("/events") if e["event"] in ("stall", "resumed")]
    assert [e["event"] for e in ev] == ["stall", "resumed"]
    assert ev[0]["stall_ms"] == 500.0 and ev[0]["utc"].endswith("+00:00")

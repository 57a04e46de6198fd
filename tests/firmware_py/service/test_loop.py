"""The service loop on the virtual bus with a fake clock: frames in, commands out, fail-safe."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any

import can
import pytest

from firmware_py.config import OutputMode
from firmware_py.controller import Controller, ControllerState, Status, StepResult
from firmware_py.service.loop import ControllerService
from protocol.e2e import E2EReceiver, E2EState
from protocol.frames import AvrPssCmd, FrameKind, PssInput, PssMode, PssState
from tests.e2e_support import with_crc

from .conftest import PERIOD_NS, T0_NS, Rig, commands, last_cmd, statuses
from .step_patch import replace_step

VS_LSB = 2e-5


def test_frames_in_commands_out_match_the_controller(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    frames = rig.cycles(60)
    cmds = commands(frames)
    assert len(cmds) == 60
    # Counters run 0..15 and wrap; every frame passed the codec's CRC check; E2E sees OK.
    assert [c.counter for c in cmds] == [k % 16 for k in range(60)]
    rx = E2EReceiver()
    assert all(rx.update(c.counter).status.is_ok for c in cmds)
    # Same Vs as the pure controller fed the same samples (the first two are in E2E INIT).
    ref = Controller(rig.config.controller)
    omega0 = 2 * math.pi * 60
    for k, cmd in enumerate(cmds):
        sent = rig.codec.encode(rig.signal(k), unit=1, counter=0)
        dw = rig.codec.decode_as(sent, PssInput).value.delta_omega  # as quantised on the wire
        result = ref.step(0.0, False) if k < 2 else ref.step(omega0 * dw)
        assert isinstance(cmd.value, AvrPssCmd)
        assert cmd.value.vs == pytest.approx(result.u, abs=VS_LSB / 2)
    assert any(abs(c.value.vs) > 0.005 for c in cmds)
    assert cmds[-1].value.mode is PssMode.APSS
    c = rig.service.counters
    assert (c.cycles, c.rx_frames, c.rx_samples, c.held_samples) == (60, 60, 58, 2)
    assert c.exceptions == 0 and c.overruns == 0 and c.missed_cycles == 0


def test_commands_are_sent_before_each_deadline(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    rig.cycles(3)
    # One sleep per cycle, on the period grid anchored at start.
    assert rig.clock.sleeps == [T0_NS + k * PERIOD_NS for k in (1, 2, 3)]


def test_status_at_one_hertz(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    rig.service.start()
    first = statuses(rig.collect())
    assert [s.value.state for s in first] == [PssState.STARTING]
    st = statuses(rig.cycles(100))  # 5 s
    assert len(st) == 5
    assert [s.counter for s in first + st] == [0, 1, 2, 3, 4, 5]
    # Warm-up puts out the CPSS (warmup_output: cpss), so the effective mode says CPSS.
    assert (st[0].value.state, st[0].value.mode) == (PssState.WARMUP, PssMode.CPSS)
    assert (st[-1].value.state, st[-1].value.mode) == (PssState.RUNNING, PssMode.APSS)
    assert 0.9 <= st[-1].value.forgetting_factor <= 1.0
    assert math.isfinite(st[-1].value.alpha)


def test_newest_of_several_frames_is_used(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    rig.cycles(5)
    rig.send_input(PssInput(0.0, 1e-4, 1.0))
    rig.send_input(PssInput(0.0, 3e-4, 1.0))
    rig.cycle(send=False)
    result = rig.service.last_result
    assert result is not None
    assert result.y == pytest.approx(2 * math.pi * 60 * 3e-4, rel=1e-3)


def test_dp_input_signal_uses_delta_p(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig(controller={"input_signal": "dp", "washout_s": 0.0})
    rig.cycles(4)
    rig.send_input(PssInput(0.123, 1e-4, 1.0))
    rig.cycle(send=False)
    assert rig.service.last_result is not None
    assert rig.service.last_result.y == pytest.approx(0.123, abs=1e-4)


def test_one_missing_sample_is_held(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    rig.cycles(50)
    updates = rig.service.controller.identifier.updates
    frames = rig.cycle(send=False)
    r = rig.service.last_result
    assert r is not None
    assert r.flags & Status.HELD_SAMPLE and r.flags & Status.IDENT_SKIPPED
    assert r.state is not ControllerState.FAILSAFE
    assert rig.service.controller.identifier.updates == updates  # no identifier update
    cmd = last_cmd(frames)
    assert cmd.flags.input_invalid and not cmd.flags.input_lost
    assert cmd.mode is PssMode.APSS
    assert rig.service.counters.timeouts == 1 and rig.service.counters.held_samples == 3
    rig.cycles(5)
    assert rig.service.last_result is not None
    assert rig.service.last_result.state is not ControllerState.FAILSAFE


def test_repeated_sample_is_held(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    rig.cycles(10)
    counter = rig.send_input()
    rig.cycle(send=False)
    rig.send_input(counter=counter)  # the same counter again: REPEATED
    rig.cycle(send=False)
    r = rig.service.last_result
    assert r is not None and r.flags & Status.HELD_SAMPLE
    assert rig.service.counters.e2e_repeated == 1


def test_more_than_three_missing_is_failsafe_and_vs_ramps_to_zero(
    make_rig: Callable[..., Rig],
) -> None:
    rig = make_rig()
    rig.cycles(65)
    assert abs(last_cmd(rig.received).vs) > 0.0
    states, vs = [], []
    for _ in range(8):
        cmd = last_cmd(rig.cycle(send=False))
        assert rig.service.last_result is not None
        states.append(rig.service.last_result.state)
        vs.append(cmd.vs)
    # Missing 1..3 are held; the 4th is FAILSAFE (and the E2E window is INVALID too).
    assert all(s is not ControllerState.FAILSAFE for s in states[:3])
    assert all(s is ControllerState.FAILSAFE for s in states[3:])
    entry = 3
    assert all(v == 0.0 for v in vs[entry + 2 :])  # 0 within 3 periods of FAILSAFE
    cmd = last_cmd(rig.received)
    assert cmd.mode is PssMode.FAILSAFE and cmd.flags.input_lost
    assert rig.service.counters.timeouts == 8
    assert "INPUT_LOST" in rig.service.report()["flags"]  # the report names the reason
    # Recovery by itself once frames return: E2E VALID after 3, the controller after 10 more.
    recovered_after = None
    for k in range(30):
        rig.cycle()
        r = rig.service.last_result
        assert r is not None
        if r.state is not ControllerState.FAILSAFE:
            recovered_after = k + 1
            break
    assert recovered_after is not None and recovered_after <= 15
    assert last_cmd(rig.received).mode is PssMode.APSS


def test_bad_crc_burst_is_failsafe_then_recovers(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    rig.cycles(50)
    for _ in range(3):
        msg = rig.codec.encode(rig.signal(rig.k), unit=1, counter=rig.counter.next())
        msg.data[0] ^= 0xFF
        rig.plant.send(msg)
        rig.cycle(send=False)
    c = rig.service.counters
    assert c.crc_errors == 3 and c.e2e_invalid_entries == 1
    assert rig.service.receiver.state is E2EState.INVALID
    r = rig.service.last_result
    assert r is not None and r.state is ControllerState.FAILSAFE
    assert r.flags & Status.EXTERNAL_FAILSAFE
    assert last_cmd(rig.received).mode is PssMode.FAILSAFE
    for _ in range(20):
        rig.cycle()
    assert rig.service.report()["e2e_state"] == E2EState.VALID.value
    r = rig.service.last_result
    assert r is not None and r.state is not ControllerState.FAILSAFE
    assert not r.flags & Status.EXTERNAL_FAILSAFE


def test_out_of_range_and_wrong_length_frames_are_counted(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    rig.cycles(20)
    c = rig.counter.next()
    # Vt raw 20001 > 2.0 pu with a valid CRC: a range error.
    payload = bytes([0, c, 0, 0, 0, 0]) + (20001).to_bytes(2, "little")
    rig.send_raw(0x101, with_crc(rig.codec, 0x101, payload))
    rig.cycle(send=False)
    rig.send_raw(0x101, bytes(7))  # wrong length
    rig.cycle(send=False)
    counters = rig.service.counters
    assert counters.range_errors == 1 and counters.length_errors == 1
    assert counters.exceptions == 0
    r = rig.service.last_result
    assert r is not None and r.flags & Status.HELD_SAMPLE


def test_frames_of_another_unit_are_ignored(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig(unit=3)
    rig.cycles(30)
    before = rig.service.counters.rx_samples
    for _ in range(5):
        rig.send_input(PssInput(0.5, 0.02, 1.0), unit=4)
        rig.cycle(send=False)
    c = rig.service.counters
    assert c.other_unit_frames == 5 and c.rx_samples == before and c.timeouts == 5
    r = rig.service.last_result
    assert r is not None and r.state is ControllerState.FAILSAFE  # its own input was lost
    assert all(f.unit == 3 for f in rig.received)
    assert all(f.arbitration_id in (0x113, 0x303) for f in rig.received)


def test_own_unit_command_frames_of_another_sender_are_foreign(
    make_rig: Callable[..., Rig],
) -> None:
    """Issue 11: an AVR_PSS_CMD of this unit that the service did not send is a second
    sender (it was only counted as unexpected before): FAILSAFE (see test_senders.py)."""
    rig = make_rig()
    rig.cycles(5)
    rig.plant.send(rig.codec.encode(AvrPssCmd(0.1, PssMode.APSS), unit=1, counter=0))
    rig.cycle()
    assert rig.service.counters.foreign_commands == 1
    assert last_cmd(rig.received).mode is PssMode.FAILSAFE


def test_error_frames_and_bus_off_are_counted(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    rig.send_raw(0x40, bytes(8), is_error_frame=True)
    rig.send_raw(0x04, bytes(8), is_error_frame=True)
    rig.cycle()
    c = rig.service.counters
    assert (c.error_frames, c.bus_off, c.exceptions) == (2, 1, 0)


def _slow_step(rig: Rig, ns: int) -> Callable[[], None]:
    ctl = rig.service.controller
    orig = ctl.step

    def slow(*args: Any, **kwargs: Any) -> StepResult:
        rig.clock.advance(ns)
        return orig(*args, **kwargs)

    return replace_step(rig.service, slow)


def test_overruns_degrade_after_k_and_release(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig(overrun_degrade_count=3, overrun_release_cycles=10)
    rig.cycles(60)
    undo = _slow_step(rig, 60_000_000)  # 1.2 periods per cycle
    infos = []
    for _ in range(3):
        rig.cycle()
        assert rig.service.last_cycle is not None
        infos.append(rig.service.last_cycle)
    assert all(i.overrun and i.missed == 1 for i in infos)
    svc = rig.service
    assert svc.degraded and svc.counters.degrade_entries == 1
    assert svc.counters.overruns == 3 and svc.counters.missed_cycles == 3
    frames = rig.cycle()
    assert last_cmd(frames).flags.overrun
    assert last_cmd(frames).mode is PssMode.CPSS  # the output is the CPSS fallback
    r = svc.last_result
    assert r is not None and r.state is ControllerState.DEGRADED
    assert r.flags & Status.EXTERNAL_DEGRADE
    undo()
    frames = rig.cycle()  # this one is on time; its command still reports the last overrun
    assert last_cmd(frames).flags.overrun
    assert not last_cmd(rig.cycle()).flags.overrun
    rig.cycles(7)
    assert svc.degraded  # 9 on-time cycles
    rig.cycle()
    assert not svc.degraded  # the 10th releases it
    rig.cycle()
    r = svc.last_result
    assert r is not None and r.state is ControllerState.ACTIVE
    assert svc.stats.overruns == 4 and svc.stats.missed == 4


def test_a_clock_jump_skips_slots_and_never_bursts(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    rig.cycles(5)
    slot = rig.service.last_cycle.slot  # type: ignore[union-attr]
    rig.clock.jump_on_next_sleep(1_000_000_000)  # a 1 s stall (20 periods)
    frames = rig.cycle()
    info = rig.service.last_cycle
    assert info is not None
    assert info.slot == slot + 1 and info.overrun and info.missed == 19
    assert len(commands(frames)) == 1  # one command, not a burst of twenty
    before = rig.clock.now_ns()
    rig.cycles(3)
    # Back on the grid: the next slot is the first one not yet past, then one per period.
    grid = [T0_NS + (slot + 21 + k) * PERIOD_NS for k in range(3)]
    assert rig.clock.sleeps[-3:] == grid
    assert grid[0] >= before
    assert rig.service.counters.missed_cycles == 19
    assert all(
        (b - a) % PERIOD_NS == 0 and b > a
        for a, b in zip(rig.clock.sleeps, rig.clock.sleeps[1:], strict=False)
    )


def test_late_wakeup_is_latency_not_overrun(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    rig.clock.wake_latency_ns = 200_000
    rig.cycles(3)
    info = rig.service.last_cycle
    assert info is not None and info.latency_ns == 200_000 and not info.overrun
    summary = rig.service.stats.summary()
    assert summary["latency_us"]["max"] == pytest.approx(200.0)
    assert summary["overruns"] == 0


def test_an_exception_in_a_tick_is_caught_and_ramps_vs_to_zero(
    make_rig: Callable[..., Rig], caplog: pytest.LogCaptureFixture
) -> None:
    rig = make_rig()
    rig.cycles(65)
    vs0 = last_cmd(rig.received).vs
    assert abs(vs0) > 0.0
    calls = {"n": 0}

    def broken(*args: Any, **kwargs: Any) -> StepResult:
        calls["n"] += 1
        raise RuntimeError("boom")

    undo = replace_step(rig.service, broken)
    caplog.set_level(logging.ERROR, logger="firmware_py.service")
    vs = [last_cmd(rig.cycle()).vs for _ in range(3)]
    assert calls["n"] == 3 and rig.service.counters.exceptions == 3
    assert sum("RuntimeError" in r.getMessage() for r in caplog.records) == 1  # logged once
    du = rig.config.controller.failsafe_rate / rig.config.rate_hz
    assert abs(vs[0]) <= max(0.0, abs(vs0) - du) + VS_LSB
    assert vs[-1] == 0.0
    assert last_cmd(rig.received).mode is PssMode.FAILSAFE
    assert not rig.service.healthy
    undo()
    out = [last_cmd(rig.cycle()) for _ in range(rig.config.recovery_frames)]
    assert all(c.vs == 0.0 and c.mode is PssMode.FAILSAFE for c in out[:-1])
    rig.cycles(15)
    r = rig.service.last_result
    assert r is not None and r.state is not ControllerState.FAILSAFE
    assert rig.service.healthy


def test_send_failures_are_counted_not_raised(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    rig.cycles(2)
    rig.ctl_bus.shutdown()  # every send and receive now raises CanOperationError
    for _ in range(3):
        rig.service.run_cycle()
    c = rig.service.counters
    assert c.tx_errors >= 3 and c.rx_bus_errors == 3 and c.exceptions == 0
    assert not rig.service.healthy


def test_mode_selection_reaches_the_command(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    rig.cycles(5)
    assert rig.service.set_mode(OutputMode.CPSS) is OutputMode.APSS
    assert last_cmd(rig.cycle()).mode is PssMode.CPSS
    rig.service.set_mode(OutputMode.OFF)
    assert last_cmd(rig.cycle()).mode is PssMode.OFF


def test_shutdown_sends_zero_and_stopping(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    rig.cycles(65)
    rig.service.shutdown()
    frames = rig.collect()
    cmd = last_cmd(frames)
    assert cmd.vs == 0.0 and cmd.mode is PssMode.OFF
    assert statuses(frames)[-1].value.state is PssState.STOPPING
    rig.service.shutdown()  # idempotent
    assert rig.collect() == []


def test_run_stops_on_request_and_on_limits(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    assert rig.service.run(max_cycles=7) == 7
    assert rig.service.run(duration_s=0.5) == 10
    rig.service.request_stop()
    assert rig.service.stop_requested and rig.service.run() == 0


def test_report_is_plain_data(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    rig.cycles(3)
    report = rig.service.report()
    assert report["unit"] == 1 and report["e2e_state"] == "valid"
    assert isinstance(report["counters"], dict) and report["counters"]["cycles"] == 3
    assert isinstance(report["deadline"], dict) and report["deadline"]["cycles"] == 3


def test_service_accepts_an_injected_controller(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    ctl = Controller(rig.config.controller)
    svc = ControllerService(rig.config, rig.ctl_bus, clock=rig.clock, controller=ctl)
    assert svc.controller is ctl
    assert FrameKind.PSS_INPUT.value == "PSS_INPUT"


def test_a_failing_sleep_is_counted_and_the_loop_goes_on(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    real = rig.clock.sleep_until

    def failing(deadline: int) -> None:
        real(deadline)
        raise OSError(22, "Invalid argument")

    rig.clock.sleep_until = failing  # type: ignore[method-assign,assignment]
    rig.cycles(3)
    c = rig.service.counters
    assert c.exceptions == 3 and c.cycles == 3 and len(commands(rig.received)) == 3


def test_frame_to_command_latency_is_recorded_for_new_samples_only(
    make_rig: Callable[..., Rig],
) -> None:
    rig = make_rig()
    send = rig.ctl_bus.send

    def slow_send(msg: can.Message, timeout: float | None = None) -> None:
        rig.clock.advance(250_000)  # each send takes 250 µs of fake time
        send(msg, timeout)

    rig.ctl_bus.send = slow_send  # type: ignore[method-assign]
    rig.cycles(4)
    rig.cycles(2, send=False)  # held samples: no input, so no input-to-output latency
    s = rig.service.stats.summary()
    held = rig.service.counters.held_samples  # the two silent cycles and the E2E start-up
    assert s["cycles"] == 6 and held >= 2 and s["io_count"] == 6 - held > 0
    # read → command sent: only the AVR_PSS_CMD send's 250 µs (nothing else moves the clock)
    assert s["io_us"]["p50"] == s["io_us"]["max"] == 250.0

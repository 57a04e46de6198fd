"""Delay on the measurement path is detected in the controller's own clock (issue 11 item 1).

The rig's plant side echoes the counter of the last command it read in every PSS_INPUT (an
ideal AVR). A transport that holds every measurement back by k periods is invisible to the
sample age (stamped when the frame is read); the echo's round trip shows it. These tests run
the real service loop on the ``virtual`` bus with a fake clock.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from collections.abc import Callable

import can
import pytest

from firmware_py.controller import ControllerState
from protocol.frames import PssMode

from .conftest import _HAS_ECHO, PERIOD_NS, Rig, last_cmd


class DelayLine:
    """The measurement path of the rig with a delay of ``k`` periods (FIFO: in order)."""

    def __init__(self, rig: Rig) -> None:
        self.rig = rig
        self.k = 0
        self.queue: deque[tuple[int, can.Message]] = deque()

    def cycle(self) -> None:
        rig = self.rig
        c = rig.counter.next()
        value = rig.signal(rig.k)
        if _HAS_ECHO:
            value = dataclasses.replace(value, cmd_echo=rig.echo)
        due = rig.k + self.k
        self.queue.append((due, rig.codec.encode(value, unit=rig.config.unit, counter=c)))
        while self.queue and self.queue[0][0] <= rig.k:
            rig.plant.send(self.queue.popleft()[1])
        rig.k += 1
        rig.service.run_cycle()
        rig.collect()


def _mode(rig: Rig) -> PssMode:
    return last_cmd(rig.received).mode


def test_ideal_loop_round_trip_is_one_period_and_reported(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    rig.cycles(200)
    ld = rig.service.report()["loop_delay"]
    assert isinstance(ld, dict)
    assert ld["round_trip_periods"] == 1 and ld["delay_periods"] == 1
    assert ld["round_trip_ms"] == pytest.approx(PERIOD_NS / 1e6)  # fake clock: exact
    assert ld["exceeded"] is False and ld["trips"] == 0
    assert _mode(rig) is PssMode.APSS


@pytest.mark.parametrize("k", [1, 2, 4])
@pytest.mark.parametrize("action", ["zero", "cpss"])
def test_a_delayed_measurement_path_is_detected_and_released(
    make_rig: Callable[..., Rig], k: int, action: str
) -> None:
    rig = make_rig(**({"loop_delay": {"action": action}} if action != "zero" else {}))
    line = DelayLine(rig)
    for _ in range(100):
        line.cycle()
    assert _mode(rig) is PssMode.APSS
    line.k = k  # onset: from now on every frame arrives k periods late
    detected = None
    for n in range(1, 40):
        line.cycle()
        if rig.service.report().get("loop_delay", {}).get("exceeded"):  # type: ignore[attr-defined]
            detected = n
            break
    assert detected is not None and detected <= 10, detected  # within 10 periods of onset
    # k > max_missing: the onset's gap was input loss too (FAILSAFE, then recovery_frames)
    for _ in range(15):
        line.cycle()
    ld = rig.service.report()["loop_delay"]
    assert isinstance(ld, dict)
    assert ld["round_trip_periods"] == k + 1 and ld["delay_periods"] == k + 1
    assert rig.service.counters.loop_delay_trips == 1
    r = rig.service.last_result
    assert r is not None
    if action == "zero":
        assert _mode(rig) is PssMode.FAILSAFE and last_cmd(rig.received).vs == 0.0
        assert r.state is ControllerState.FAILSAFE
    else:
        assert _mode(rig) is PssMode.CPSS and r.state is ControllerState.DEGRADED
    events = [e for e in rig.service.events if e["event"] == "loop_delay"]
    assert events[-1]["exceeded"] is True and events[-1]["delay_periods"] == k + 1
    # Back to normal: held frames arrive in order, then the guard releases by itself.
    line.k = 0
    for _ in range(40):
        line.cycle()
    ld = rig.service.report()["loop_delay"]
    assert isinstance(ld, dict)
    assert ld["exceeded"] is False and ld["delay_periods"] == 1
    assert _mode(rig) is PssMode.APSS
    assert [e["exceeded"] for e in rig.service.events if e["event"] == "loop_delay"] == [
        True,
        False,
    ]


def test_an_avr_that_stops_applying_commands_trips_the_guard(
    make_rig: Callable[..., Rig],
) -> None:
    rig = make_rig()
    rig.cycles(100)
    rig.echoing = False  # frames keep coming, their echo no longer moves
    rig.cycles(3)  # the echo of the last command seen, then D = 2, 3: not yet
    assert not rig.service.loop_delay.tripped
    rig.cycle()  # D = 4, the third cycle beyond the bound
    assert rig.service.loop_delay.tripped
    assert _mode(rig) is PssMode.FAILSAFE


def test_loss_of_input_is_left_to_the_input_path(make_rig: Callable[..., Rig]) -> None:
    """No frames at all is input loss (held samples, then FAILSAFE after max_missing), not
    loop delay; after a blackout of 20 periods with the AVR applying every command, the
    monitor takes the newest matching command and the loop is normal again."""
    rig = make_rig()
    rig.cycles(100)
    for _ in range(20):
        rig.cycle(send=False)
        for _ in range(10):  # the plant's frames of this period are lost on the way
            rig.counter.next()
    assert rig.service.loop_delay.trips == 0
    rig.cycles(30)
    mon = rig.service.loop_delay
    assert mon.trips == 0 and mon.delay_periods == 1 and mon.resyncs == 1
    assert _mode(rig) is PssMode.APSS


def test_a_delay_longer_than_the_counter_cycle_is_measured(make_rig: Callable[..., Rig]) -> None:
    """20 periods (more than the 16 counter values): the frames come back in order, so the
    least progress since the last echo is the right reading."""
    rig = make_rig()
    line = DelayLine(rig)
    for _ in range(100):
        line.cycle()
    line.k = 20
    for _ in range(30):
        line.cycle()
    assert rig.service.loop_delay.delay_periods == 21
    assert rig.service.loop_delay.tripped


def test_monitor_ignores_echoes_older_than_the_newest() -> None:
    from firmware_py.service.loopdelay import EchoFrame, LoopDelayMonitor

    mon = LoopDelayMonitor(PERIOD_NS)
    for cycle in range(1, 6):
        mon.on_command(cycle - 1, cycle, cycle * PERIOD_NS)
    mon.on_frames([EchoFrame(0, True, 5 * PERIOD_NS)], 5)  # the AVR's value before any
    assert mon.round_trip_periods is None  # not trusted until it moves
    mon.on_frames([EchoFrame(3, True, 5 * PERIOD_NS)], 5)
    assert mon.round_trip_periods == 1  # command 3 (cycle 4) seen in cycle 5
    mon.on_frames([EchoFrame(2, False, 5 * PERIOD_NS)], 5)  # a reordered older frame
    assert mon.out_of_order == 1 and mon.round_trip_periods == 1


def test_a_plant_that_stalls_and_catches_up_is_resolved_by_a_probe(
    make_rig: Callable[..., Rig],
) -> None:
    """The plant stops for 20 periods, then applies the 20 waiting commands at once and
    sends its frames without a loss: the echo moved by 20 (4 modulo 16) between two frames,
    and the least-progress reading is 16 commands too old. A probe (one skipped counter,
    here sent while the plant was stopped) makes the counter sequence non-periodic, so the
    reading is set right, and the guard releases by itself."""
    rig = make_rig()
    rig.cycles(100)
    for _ in range(20):
        rig.k += 1
        rig.service.run_cycle()  # no frames, nothing collected: the plant is stopped
    rig.collect()  # it comes back and applies the 20 commands at once
    rig.cycle()
    mon = rig.service.loop_delay
    assert mon.delay_periods == 16  # the alias: least progress, 16 commands too old
    rig.cycles(2)  # with a probe in the sequence, the 16-old reading stops fitting the echo
    assert mon.probes >= 1 and mon.delay_periods == 1
    rig.cycles(30)
    assert mon.delay_periods == 1 and not mon.tripped
    assert _mode(rig) is PssMode.APSS


def test_an_avr_that_never_echoes_leaves_the_delay_unobservable_and_trips(
    make_rig: Callable[..., Rig],
) -> None:
    rig = make_rig()
    rig.echoing = False  # CmdEcho stays 0 (an AVR of pss.dbc 1.0)
    rig.cycles(20)
    assert not rig.service.loop_delay.tripped  # the start-up grace
    rig.cycles(5)
    assert rig.service.loop_delay.tripped and rig.service.loop_delay.delay_periods is None
    assert _mode(rig) is PssMode.FAILSAFE


def test_a_probe_names_its_command_when_its_echo_is_seen(make_rig: Callable[..., Rig]) -> None:
    """A genuine 20-period delay: least progress reads it right, probes confirm it (the echo
    jumps over the skipped value 20 periods after the probe)."""
    rig = make_rig()
    line = DelayLine(rig)
    for _ in range(100):
        line.cycle()
    line.k = 20
    for _ in range(80):
        line.cycle()
    mon = rig.service.loop_delay
    assert mon.probes >= 1 and mon.probe_hits >= 1
    assert mon.delay_periods == 21 and mon.tripped

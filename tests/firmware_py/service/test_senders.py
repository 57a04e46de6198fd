"""Two senders for one stream are detected (issue 11 item 2), on the ``virtual`` bus.

(a) A second controller on the same unit, or anyone sending AVR_PSS_CMD for it: each
controller sees command frames it did not send, raises an alarm event and goes FAILSAFE;
both end at Vs = 0. Its own frames coming back (``receive_own_messages``) are not foreign.
(b) A second PSS_INPUT stream for the unit, interleaved with the real one, is caught by the
E2E check and never mixed into the input.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import can

from firmware_py.controller import ControllerState, Status
from firmware_py.service.loop import ControllerService
from firmware_py.service.sdnotify import SdNotifier
from protocol.e2e import E2EState, SequenceCounter
from protocol.frames import AvrPssCmd, PssInput, PssMode

from .conftest import Rig, commands, last_cmd


def test_a_foreign_command_for_this_unit_is_failsafe_with_an_event(
    make_rig: Callable[..., Rig],
) -> None:
    rig = make_rig()  # foreign_sender_hold_s: 2 s by default
    rig.cycles(80)
    assert abs(last_cmd(rig.received).vs) > 0.0
    intruder = SequenceCounter(start=9)
    vs = []
    for _ in range(5):
        rig.plant.send(
            rig.codec.encode(AvrPssCmd(0.1, PssMode.APSS), unit=1, counter=intruder.next())
        )
        vs.append(last_cmd(rig.cycle()).vs)
    svc = rig.service
    assert last_cmd(rig.received).mode is PssMode.FAILSAFE
    assert vs[-1] == 0.0  # ramped at failsafe_rate (0.2 pu per period): 0 at once
    assert svc.counters.foreign_commands == 5 and svc.counters.sender_conflicts == 1
    assert svc.report()["foreign_sender"] is True
    ev = [e for e in svc.events if e["event"] == "foreign_sender"]
    assert ev and ev[0]["active"] is True
    # The intruder stops: FAILSAFE holds for foreign_sender_hold_s (40 periods), then the
    # controller recovers by itself.
    rig.cycles(39)
    assert last_cmd(rig.received).mode is PssMode.FAILSAFE
    rig.cycles(15)
    assert svc.report()["foreign_sender"] is False
    assert last_cmd(rig.received).mode is PssMode.APSS
    assert [e["active"] for e in svc.events if e["event"] == "foreign_sender"] == [True, False]


def test_two_controllers_on_one_unit_both_end_at_zero(
    make_rig: Callable[..., Rig],
) -> None:
    rig = make_rig()
    second_bus = can.Bus(interface="virtual", channel=rig.config.bus.channel, ignore_config=True)
    try:
        second = ControllerService(
            rig.config, second_bus, clock=rig.clock, notifier=SdNotifier(environ={})
        )
        rig.cycles(60)
        for _ in range(10):
            rig.send_input()
            rig.k += 1
            rig.service.run_cycle()
            second.run_cycle()
            rig.collect()
        # the plant side sees both streams; the last commands of both are FAILSAFE, Vs 0
        last = commands(rig.received)[-4:]
        assert all(c.value.vs == 0.0 and c.value.mode is PssMode.FAILSAFE for c in last)
        assert rig.service.last_result is not None and second.last_result is not None
        assert rig.service.last_result.state is ControllerState.FAILSAFE
        assert second.last_result.state is ControllerState.FAILSAFE
        assert second.last_cycle is not None and second.last_cycle.vs == 0.0
        assert rig.service.counters.sender_conflicts == 1
        assert second.counters.sender_conflicts == 1
    finally:
        second_bus.shutdown()


def test_own_frames_received_back_are_not_foreign(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    own = can.Bus(
        interface="virtual",
        channel=rig.config.bus.channel,
        ignore_config=True,
        receive_own_messages=True,
    )
    try:
        svc = ControllerService(rig.config, own, clock=rig.clock, notifier=SdNotifier(environ={}))
        for _ in range(60):
            rig.send_input()
            rig.k += 1
            svc.run_cycle()
            rig.collect()
        assert svc.counters.own_echoes >= 59 and svc.counters.foreign_commands == 0
        assert svc.counters.sender_conflicts == 0
        assert last_cmd(rig.received).mode is PssMode.APSS
    finally:
        own.shutdown()


def test_a_second_input_stream_is_never_mixed_into_the_input(
    make_rig: Callable[..., Rig],
) -> None:
    rig = make_rig()
    rig.cycles(80)
    spoof = SequenceCounter(start=(rig.counter.peek() + 2) % 16)  # close behind: OKSOMELOST
    dw_spoof = 0.02  # 0.02 pu of speed: ω0·Δω = 7.5 rad/s, plainly not the plant's
    ys = []
    for _ in range(10):
        rig.send_input()
        rig.send_input(PssInput(0.0, dw_spoof, 1.0), counter=spoof.next())
        rig.k += 1
        rig.service.run_cycle()
        rig.collect()
        r = rig.service.last_result
        assert r is not None
        ys.append((r.y, not r.flags & Status.HELD_SAMPLE))
    y_spoof = 2 * math.pi * 60 * dw_spoof
    used = [fresh and abs(y - y_spoof) < 1e-3 for y, fresh in ys]
    # The spoofer's first frame looks like one after a lost frame (OKSOMELOST) and is taken
    # once; from then on no new sample is taken (the controller holds, then FAILSAFE).
    assert used[0] and not any(used[1:])
    assert not any(fresh for _, fresh in ys[1:])
    svc = rig.service
    assert svc.receiver.state is E2EState.INVALID
    assert last_cmd(rig.received).mode is PssMode.FAILSAFE
    assert svc.counters.input_conflicts == 1 and svc.report()["input_conflict"] is True
    # The spoofer stops: VALID again after a clean window (32 frames; 1.6 s at this rig's
    # 20 Hz input, 0.16 s at the HIL plant's 200 Hz), then the controller recovers.
    rig.cycles(32)
    assert svc.receiver.state is not E2EState.VALID
    rig.cycles(18)
    assert svc.receiver.state is E2EState.VALID and not svc.receiver.in_conflict
    assert last_cmd(rig.received).mode is PssMode.APSS

"""Resume after a stall (issue 11 item 5): the backlog is discarded and the input re-validated.

A process stopped (SIGSTOP) or starved for longer than a few periods finds the frames of the
whole stall waiting; read now, each would look fresh (its age is taken from the read). The
service discards what it reads in the first cycle after the stall, stays DEGRADED (CPSS
output) until ``resume_samples`` clean samples, and an event gives the stall's length. The
fake clock stands in for the stopped process.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import pytest

from firmware_py.controller import ControllerState, StepResult
from protocol.frames import PssInput, PssMode

from .conftest import PERIOD_NS, Rig, last_cmd
from .step_patch import replace_step

STALE_DW = 0.02  # a value the rig's signal (5e-4 pu) never takes
Y_STALE = 2 * 3.141592653589793 * 60 * STALE_DW


def _stall_with_backlog(rig: Rig, stall_ns: int, frames: int) -> None:
    """Frames pile up in the queue while the loop does not run for ``stall_ns``."""
    for _ in range(frames):
        rig.send_input(PssInput(0.0, STALE_DW, 1.0))
    rig.clock.jump_on_next_sleep(stall_ns)


def test_backlog_after_a_stall_is_discarded_and_the_input_revalidated(
    make_rig: Callable[..., Rig],
) -> None:
    rig = make_rig()  # resume_samples: 5 by default
    rig.cycles(80)
    assert last_cmd(rig.received).mode is PssMode.APSS
    _stall_with_backlog(rig, 1_000_000_000, frames=20)
    rig.cycle(send=False)  # the first cycle after 1 s: reads the 20 stale frames
    svc = rig.service
    r = svc.last_result
    assert r is not None and abs(r.y - Y_STALE) > 1.0  # the stale value was not used
    assert last_cmd(rig.received).mode is PssMode.CPSS  # DEGRADED: no APSS output
    assert svc.counters.stalls == 1 and svc.counters.stale_discarded == 20
    ev = [e for e in svc.events if e["event"] == "stall"]
    assert len(ev) == 1 and ev[0]["stall_ms"] == pytest.approx(1000.0, abs=PERIOD_NS / 1e6)
    modes, states = [], []
    for _ in range(7):
        cmd = last_cmd(rig.cycle())
        modes.append(cmd.mode)
        r = svc.last_result
        assert r is not None
        states.append(r.state)
    # The backlog was dropped unjudged, so the first fresh frame's counter jumps (the E2E
    # check resynchronises on it, WRONGSEQUENCE: not used); then five clean samples
    # re-validate (DEGRADED meanwhile), and the fifth one's cycle is APSS.
    assert modes == [PssMode.CPSS] * 5 + [PssMode.APSS] * 2, modes
    assert states[:5] == [ControllerState.DEGRADED] * 5 and states[5] is ControllerState.ACTIVE
    assert [e["event"] for e in svc.events][-2:] == ["stall", "resumed"]
    assert svc.report()["resuming_after_stall"] is False


def test_a_missing_sample_restarts_the_revalidation(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    rig.cycles(80)
    _stall_with_backlog(rig, 500_000_000, frames=5)
    rig.cycle(send=False)
    rig.cycles(3)
    rig.cycle(send=False)  # a gap in the re-validation: the count starts again
    modes = [last_cmd(rig.cycle()).mode for _ in range(6)]
    assert modes == [PssMode.CPSS] * 4 + [PssMode.APSS] * 2


def test_a_stall_inside_a_cycle_is_a_stall_too(make_rig: Callable[..., Rig]) -> None:
    """SIGSTOP may land in the middle of a cycle: the next wake-up is then on time, but far
    from the one before it."""
    rig = make_rig()
    rig.cycles(80)
    ctl = rig.service.controller
    orig = ctl.step

    def stopped(*args: Any, **kwargs: Any) -> StepResult:
        rig.clock.advance(700_000_000)
        return orig(*args, **kwargs)

    sent_before = len(rig.received)
    undo = replace_step(rig.service, stopped)
    rig.cycle()
    undo()
    # the stalled cycle's own output (a sample 0.7 s old, as APSS) is not sent at all (CI:
    # the HIL stall test saw it as the first command after SIGCONT)
    assert len(rig.received) == sent_before
    assert rig.service.counters.stalled_commands == 1
    for _ in range(8):
        rig.send_input(PssInput(0.0, STALE_DW, 1.0))
    rig.cycle(send=False)
    svc = rig.service
    r = svc.last_result
    assert r is not None and abs(r.y - Y_STALE) > 1.0
    assert svc.counters.stalls == 1
    ev = [e for e in svc.events if e["event"] == "stall"]
    assert ev[0]["stall_ms"] >= 650.0


def test_ordinary_jitter_and_single_overruns_are_not_stalls(
    make_rig: Callable[..., Rig],
) -> None:
    rig = make_rig()  # stall_periods: 3 by default
    rig.cycles(80)
    rig.clock.jump_on_next_sleep(2 * PERIOD_NS)  # woke two periods late: an overrun only
    rig.cycles(5)
    assert last_cmd(rig.received).mode is PssMode.APSS
    assert rig.service.counters.stalls == 0

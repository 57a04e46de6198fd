"""The service reports the supervisor's hand-over and its end as events (issue 23: "hands
over … with an event and the reason"): ``supervisor`` with ``handed_over``, the trigger
(``reason``) and the ``fallback``, once per transition, never per cycle."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable

from firmware_py.controller import Status, StepResult

from .conftest import Rig
from .step_patch import replace_step


def test_hand_over_and_return_are_one_event_each(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    rig.cycles(40)
    svc = rig.service
    real = svc.controller
    n = 0

    def step(x: float, valid: bool = True) -> StepResult:
        nonlocal n
        n += 1
        r = real.step(x, valid)
        if 5 <= n < 25:  # the supervisor holds the output for 20 cycles
            return dataclasses.replace(r, flags=r.flags | Status.SUPERVISOR)
        return r

    undo = replace_step(svc, step)
    svc.controller.supervisor_reason = "growth"  # type: ignore[misc]
    try:
        rig.cycles(40)
    finally:
        undo()
    ev = [e for e in svc.events if e["event"] == "supervisor"]
    assert [e["handed_over"] for e in ev] == [True, False]
    assert ev[0]["reason"] == "growth" and ev[0]["fallback"] == "cpss"
    assert ev[1]["cycle"] - ev[0]["cycle"] == 20

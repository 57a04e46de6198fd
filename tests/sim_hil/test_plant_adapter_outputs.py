"""The plant adapters reuse the outputs that step() returned instead of evaluating the plant
again for each measurements()/record()/outputs() call; an event between two steps must
still show at once (the fault's voltage dip, a torque step's unchanged outputs)."""

from __future__ import annotations

import pytest

from sim_hil.hil.plant_adapter import make_adapter
from sim_hil.scenarios import NAMED, Event


@pytest.mark.parametrize(
    ("scenario", "units", "fault"),
    [
        ("smib-fault", ["G1"], Event(0.0, "fault", {"location": 0.5})),
        ("mm-fault", ["G1", "G2", "G3"], Event(0.0, "fault", {"location": 0.5})),
    ],
)
def test_outputs_after_step_equal_a_fresh_evaluation_and_follow_events(
    scenario: str, units: list[str], fault: Event
) -> None:
    a = make_adapter(NAMED[scenario], units, "cpss")
    for _ in range(3):
        a.step(0.05, dict.fromkeys(units, 0.01))
    cached = a.record()
    fresh = make_adapter(NAMED[scenario], units, "cpss")
    for _ in range(3):
        fresh.step(0.05, dict.fromkeys(units, 0.01))
    fresh_plant = fresh.plant  # type: ignore[attr-defined]
    fresh_plant.outputs()  # a new evaluation at the same state
    assert cached == fresh.record()
    before = a.measurements()
    a.apply(fault)
    after = a.measurements()
    for u in units:
        # (ΔP, Δω, V_T): the speed is a state (unchanged); the terminal voltage dips at once
        assert after[u][1] == before[u][1]
        assert after[u][2] < before[u][2] - 0.05, (u, before[u], after[u])

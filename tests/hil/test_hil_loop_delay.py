"""A delayed measurement path in a real HIL run (issue 11 item 1): detected, Vs held at 0.

smib-normal-load with every PSS_INPUT held back by two controller periods (``bus_delay``
0.1 s) from 0.5 s to the end: without the guard the APSS acts on old data and the speed IAE
is 5-7 times the no-PSS one (benchmarks/loop_delay_hil.py, variant ``off``). With it the
controller sees its commands' echo come back three periods late, goes FAILSAFE and reports
the round trip; the IAE is that of no PSS. Timing is not asserted (a busy machine); the
measured detection times are in the issue 11 note.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from sim_hil.hil.orchestrate import run_hil
from sim_hil.scenarios import NAMED, load_scenario_file
from sim_hil.studies.runner import run_smib

pytestmark = [pytest.mark.hil, pytest.mark.slow]


def test_two_periods_of_measurement_delay_are_detected_and_fail_safe(tmp_path: Path) -> None:
    base = NAMED["smib-normal-load"]
    events = [{"t": e.t, "kind": e.kind, **e.params} for e in base.events]
    events.append({"t": 0.5, "kind": "bus_delay", "delay_s": 0.1, "duration": 11.5})
    path = tmp_path / "delay.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "name": "smib-normal-load-delay2",
                "system": "smib",
                "operating_point": dict(base.operating_point),
                "duration_s": base.duration_s,
                "events": sorted(events, key=lambda e: float(e["t"])),  # type: ignore[arg-type]
            }
        )
    )
    run = run_hil(
        load_scenario_file(path),
        commission_s=10.0,
        workdir=tmp_path / "work",
        lockstep=False,
        scenario_arg=str(path),
    )
    assert run.controller_exit_codes == {"G1": 0}
    rep = run.controller_reports["G1"]
    ld = rep["loop_delay"]
    assert ld["trips"] >= 1
    assert ld["max_round_trip_ms"] >= 2.5 * 50.0  # 2 periods of delay + 1 of the loop
    assert any(e["event"] == "loop_delay" and e["exceeded"] for e in rep["events"])
    with np.load(run.workdir / "plant.npz") as z:
        t, mode = z["t"], z["G1.cmd_mode"]
    assert np.mean(mode[t >= 2.0] == 3) > 0.9  # FAILSAFE after the onset
    none = run_smib(base, "none").metrics["iae_domega"]
    assert run.result.metrics["iae_domega"] <= 1.02 * none

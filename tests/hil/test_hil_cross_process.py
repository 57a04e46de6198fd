"""HIL across processes on the embedded transport: plant + controller(s), real time.

Each test is one `run_hil` (≈ 8-20 s of wall time). No test asserts a wall-clock bound
(restart time, missed cycles: BENCHMARKS.md); counts and states are exact.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from protocol.frames import PssMode
from sim_hil.hil.orchestrate import HilRun, run_hil
from sim_hil.scenarios import NAMED, load_scenario_file

pytestmark = [pytest.mark.hil, pytest.mark.slow]

QUIET = {
    "name": "hil-faults",
    "system": "smib",
    "operating_point": {"P": 0.97, "pf": 0.97},
    "duration_s": 8.0,
}


def _run(
    tmp_path: Path, events: list[dict[str, object]], duration_s: float = 8.0, **kw: object
) -> HilRun:
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump({**QUIET, "duration_s": duration_s, "events": events}))
    sc = load_scenario_file(path)
    return run_hil(
        sc,
        commission_s=10.0,
        workdir=tmp_path / "work",
        lockstep=False,
        scenario_arg=str(path),
        **kw,
    )  # type: ignore[arg-type]


def _capture(run: HilRun) -> dict[str, np.ndarray]:
    with np.load(run.workdir / "plant.npz") as z:
        return {k: z[k] for k in z.files}


def test_reproduces_the_lockstep_study_smib_fault(tmp_path: Path) -> None:
    """HIL IAE within 10 % of lock-step. Real time on a shared machine, so a second run is
    allowed; both ratios are reported if both miss. The controller runs with the service's
    default (non-real-time) setup: on this VM the idle-state limit of ``pss hil --realtime``
    raised the hypervisor's steal time and the non-real-time plant stalled ~95 ms in 4 of
    ~20 runs (BENCHMARKS.md), and a test should not change the host's PM QoS."""
    ratios = []
    for attempt in range(2):
        run = run_hil(NAMED["smib-fault"], workdir=tmp_path / f"w{attempt}")
        assert run.controller_exit_codes == {"G1": 0}
        assert run.lockstep is not None
        ratios.append(run.result.metrics["iae_domega"] / run.lockstep.metrics["iae_domega"])
        if abs(ratios[-1] - 1.0) <= 0.10:
            break
    assert abs(ratios[-1] - 1.0) <= 0.10, ratios
    rep = run.controller_reports["G1"]
    assert rep["snapshot_restored"] is True
    # missed cycles depend on the machine's load: BENCHMARKS.md (Embedded transport and HIL)
    assert rep["counters"]["exceptions"] == 0


def test_measurement_blackout_fails_safe_and_recovers(tmp_path: Path) -> None:
    """A 1 s blackout of PSS_INPUT: the controller goes FAILSAFE (mode in its commands),
    Vs at the AVR is 0 within 3 periods, and both recover by themselves."""
    run = _run(
        tmp_path,
        [
            {"t": 1.0, "kind": "torque_step", "delta": 0.05},
            {"t": 3.0, "kind": "bus_blackout", "duration": 1.0},
        ],
    )
    cap = _capture(run)
    t, mode, vs = cap["t"], cap["G1.cmd_mode"], cap["G1.vs_applied"]
    failsafe = 3.0
    # The tick after 3.0 still has the last sample (2.995 s); ticks 3.05, 3.10 and 3.15 hold
    # (max_missing = 3) and the tick at 3.20, three periods after the first missing sample,
    # is FAILSAFE with Vs at 0. A capture sample at t holds the command applied over the
    # period before t, so that tick shows from t = 3.25 on.
    in_blackout = (t > 3.0 + 4.5 * 0.05) & (t < 4.0)
    assert np.all(mode[in_blackout] == failsafe), (t[in_blackout], mode[in_blackout])
    assert np.all(vs[in_blackout] == 0.0), vs[in_blackout]
    _assert_recovered(run, cap)
    assert run.controller_exit_codes == {"G1": 0}


def test_twenty_percent_frame_loss_is_ridden_through(tmp_path: Path) -> None:
    run = _run(
        tmp_path,
        [
            {"t": 0.5, "kind": "bus_drop", "fraction": 0.2, "duration": 6.0},
            {"t": 1.0, "kind": "torque_step", "delta": 0.05},
        ],
    )
    st = run.plant_stats["faults"]
    assert 0.1 < st["dropped"] / st["seen"] < 0.3
    assert run.controller_exit_codes == {"G1": 0}
    cap = _capture(run)
    assert not np.any(cap["G1.cmd_mode"][cap["t"] > 1.0] == 3.0)  # 200 Hz: no FAILSAFE
    _assert_recovered(run, cap)


def test_crc_burst_is_counted_and_recovered(tmp_path: Path) -> None:
    run = _run(tmp_path, [{"t": 2.0, "kind": "bus_corrupt", "fraction": 1.0, "duration": 0.5}])
    counters = run.controller_reports["G1"]["counters"]
    corrupted = run.plant_stats["faults"]["corrupted"]
    assert corrupted > 50  # 0.5 s at 200 frames/s
    assert abs(counters["crc_errors"] - corrupted) <= 2  # every bad CRC seen and counted
    assert counters["e2e_invalid_entries"] >= 1  # the burst drove E2E to INVALID
    assert counters["exceptions"] == 0
    _assert_recovered(run, _capture(run))
    assert run.controller_exit_codes == {"G1": 0}


def _assert_recovered(run: HilRun, cap: dict[str, np.ndarray]) -> None:
    """The unit is out of FAILSAFE by itself: no command of the run's last second is
    FAILSAFE (APSS, or CPSS while a degraded controller falls back: the states the exit
    report's "not failsafe" allowed).

    Judged on the commands the AVR received, not on the controller's exit report: between
    the plant's last sample and the controller's SIGTERM the orchestrator saves the capture,
    and when that takes more than three periods (a loaded machine) the controller rightly
    goes FAILSAFE on the silence and reports it (CI run 7, and once on a loaded host since:
    state "failsafe" with every command APSS to the end, 11 timeouts beyond the blackout's
    20)."""
    t, mode = cap["t"], cap["G1.cmd_mode"]
    last = t > t[-1] - 1.0
    assert last.sum() >= 15, t[-5:]  # about 20 commands at 20 Hz
    ok = (float(PssMode.APSS), float(PssMode.CPSS))
    assert np.all(np.isin(mode[last], ok)), (mode[last], _why(run))


def _why(run: HilRun) -> str:
    """The controller's end state, last events and guard counters, compact (pytest cuts a
    long dict short, and which guard held FAILSAFE is the question)."""
    rep = run.controller_reports["G1"]
    keys = ("state", "flags", "e2e_state", "bus", "loop_delay", "deadline", "last_event")
    brief = {k: rep.get(k) for k in keys if k in rep}
    brief["events"] = (rep.get("events") or [])[-6:]
    brief["counters"] = {k: v for k, v in rep.get("counters", {}).items() if v}
    brief["controller_counters"] = {
        k: v for k, v in rep.get("controller_counters", {}).items() if v
    }
    return json.dumps(brief, default=str)[:4000]


def test_controller_sigkill_and_restart(tmp_path: Path) -> None:
    """SIGKILL the controller at 2 s, restart it at 3 s: the AVR zeroes Vs within 3
    periods, the restarted controller restores its snapshot and commands APSS again at
    once: no warm-up, no relearning. How fast it is back (target ≤ 1 s) is a benchmark
    (benchmarks/restart_time.py); here it only has to be back before the 14 s run ends."""
    run = _run(
        tmp_path,
        [{"t": 1.0, "kind": "torque_step", "delta": 0.05}],
        actions=[(2.0, "kill", "G1"), (3.0, "restart", "G1")],
        duration_s=14.0,
    )
    assert run.extra["killed_exit_codes"]["G1"] == -9
    cap = _capture(run)
    t, vs, valid = cap["t"], cap["G1.vs_applied"], cap["G1.e2e_valid"]
    age, mode = cap["G1.cmd_age_ms"], cap["G1.cmd_mode"]
    back = t[(t > 3.0) & (age < 100.0)]
    assert back.size, "control never resumed after the restart"
    dead = (t > 2.6) & (t < back[0] - 0.2)
    assert np.all(vs[dead] == 0.0)
    assert np.all(age[dead] > 150.0)  # no command arrived while the controller was dead
    assert valid[-1] == 1.0  # commands VALID again after the restart
    assert np.all(mode[t >= back[0]] == 2.0)  # APSS at once: no warm-up, no relearning
    rep = run.controller_reports["G1"]
    assert rep["snapshot_restored"] is True
    assert run.controller_exit_codes == {"G1": 0}

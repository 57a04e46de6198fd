"""Envelope sweeps without a cluster: points, one point's record, journal, table, summary."""

from __future__ import annotations

import json
import math
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import sim_hil.studies.envelope_point as ep
from firmware_py.errors import ConfigError, ScenarioError, SimulationError
from sim_hil.scenarios import NAMED, scenario_from_mapping
from sim_hil.studies.envelope import (
    SweepSpec,
    check_points,
    grid_points,
    load_points_file,
    parse_axis,
    point_scenario,
)
from sim_hil.studies.envelope_point import PointTimeout, deadline, evaluate_point, state_shares
from sim_hil.studies.envelope_report import (
    read_table,
    summarise,
    summary_markdown,
    table_rows,
    write_table,
)
from sim_hil.studies.envelope_run import Journal, JournalError, open_journal

SHORT = scenario_from_mapping(
    {
        "name": "short",
        "system": "smib",
        "operating_point": {
            "P": 0.8,
            "pf": 0.95,
            "x_E": 0.4,
            "r_E": 0.025,
            "tie": "total",
            "governor": False,
        },
        "duration_s": 4.0,
        "events": [{"t": 0.5, "kind": "torque_step", "delta": 0.05}],
    }
)


def test_parse_axis_and_grid_order() -> None:
    assert parse_axis("P=0.3:1.0:8", "smib") == ("P", [0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0])
    assert parse_axis("governor=true,false", "smib") == ("governor", [True, False])
    assert parse_axis("line_out=none,3-6", "five-machine") == ("line_out", [None, "3-6"])
    pts = grid_points([("P", [0.5, 1.0]), ("x_E", [0.1, 0.2, 0.3])])
    assert len(pts) == 6 and pts[0] == {"P": 0.5, "x_E": 0.1} and pts[3]["P"] == 1.0


@pytest.mark.parametrize(
    "text", ["speed=1,2", "P=1:2", "P=1:2:x", "P=a,b", "P=", "governor=maybe", "load_scale=1"]
)
def test_bad_axes_are_named(text: str) -> None:
    with pytest.raises(ConfigError, match="--grid"):
        parse_axis(text, "smib")


def test_point_scenario_reads_x_e_as_total_and_keeps_the_rest() -> None:
    sc = point_scenario(NAMED["smib-normal-load"], {"x_E": 0.5}, 3)
    op = sc.operating_point
    assert sc.name == "smib-normal-load-p3"
    assert (op["x_E"], op["r_E"], op["tie"]) == (0.5, 0.025, "total")  # thesis r, total
    assert op["P"] == 0.97 and sc.events == NAMED["smib-normal-load"].events
    q = point_scenario(NAMED["smib-leading-pf"], {"Q": 0.2}, 0).operating_point
    assert "pf" not in q and "leading" not in q and q["Q"] == 0.2
    with pytest.raises(ScenarioError, match=r"point 1: operating_point\.x_E"):
        point_scenario(SHORT, {"x_E": -1.0}, 1)


def test_points_file(tmp_path: Path) -> None:
    p = tmp_path / "pts.yaml"
    p.write_text("points:\n  - {P: 0.5, x_E: 0.2}\n  - {P: 1, governor: true}\n")
    assert load_points_file(p, "smib") == [{"P": 0.5, "x_E": 0.2}, {"P": 1.0, "governor": True}]
    p.write_text("points:\n  - {P: 0.5, governor: 'no'}\n")
    with pytest.raises(ConfigError, match=r"points\[0\]\.governor"):
        load_points_file(p, "smib")


def test_spec_digest_changes_with_what_decides_results() -> None:
    a = SweepSpec.build(SHORT, [{"P": 0.5}], ["none"], 1)
    assert a.digest() == SweepSpec.build(SHORT, [{"P": 0.5}], ["none"], 1, timeout_s=5).digest()
    assert a.digest() != SweepSpec.build(SHORT, [{"P": 0.6}], ["none"], 1).digest()
    assert a.digest() != SweepSpec.build(SHORT, [{"P": 0.5}], ["none"], 2).digest()
    with pytest.raises(ConfigError, match="--pss"):
        SweepSpec.build(SHORT, [{"P": 0.5}], ["fancy"], 1)
    with pytest.raises(ScenarioError):
        check_points(SweepSpec.build(SHORT, [{"P": -0.5}], ["none"], 1))


def test_point_record_without_power_flow_solution() -> None:
    """V_inf held and P beyond the tie's transfer limit: recorded as no solution, no runs."""
    base = scenario_from_mapping(
        {
            **_mapping(SHORT),
            "operating_point": {
                "P": 0.5,
                "pf": 0.95,
                "V_inf": 1.0,
                "x_E": 0.8,
                "r_E": 0.025,
                "tie": "total",
            },
        }
    )
    spec = SweepSpec.build(base, [{"P": 0.5}, {"P": 3.0}], ["none"], 1)
    ok, bad = (evaluate_point(t) for t in spec.tasks())
    assert ok["status"] == "ok" and ok["runs"][0]["status"] == "ok"
    assert bad["status"] == "no_solution" and "no power-flow solution" in bad["error"]
    assert bad["runs"] == [] and bad["power_flow"] is None
    json.dumps(bad, allow_nan=False)


def _mapping(sc: Any) -> dict[str, Any]:
    from sim_hil.scenarios import scenario_to_mapping

    return scenario_to_mapping(sc)


def test_point_record_of_the_three_stabilisers() -> None:
    spec = SweepSpec.build(SHORT, [{"P": 0.9}], ["none", "cpss", "apss"], 2, commission_s=2.0)
    rec = evaluate_point(spec.tasks()[0])
    assert rec["status"] == "ok"
    assert [(r["pss"], r["seed"]) for r in rec["runs"]] == [
        ("none", None),
        ("cpss", None),
        ("apss", 0),
        ("apss", 1),
    ]
    assert all(r["status"] == "ok" for r in rec["runs"])
    none, cpss, apss = rec["runs"][0], rec["runs"][1], rec["runs"][2]
    # linearised: the CPSS damps the local mode
    assert (
        rec["linear"]["cpss"]["least_damped"]["damping_ratio"]
        > (rec["linear"]["none"]["least_damped"]["damping_ratio"])
    )
    assert none["max_abs_vs"] == 0.0 and none["chatter_d2"] == 0.0
    assert none["share_active"] is None  # no controller
    assert apss["share_active"] + apss["share_degraded"] + apss["share_failsafe"] + apss[
        "share_warmup"
    ] == pytest.approx(1.0)
    assert 0.0 < apss["max_abs_vs"] <= 0.1 and apss["chatter_d2"] > 0.0
    assert cpss["zeta_local"] > none["zeta_local"]
    assert not any(r["lost_sync"] for r in rec["runs"])
    json.dumps(rec, allow_nan=False)


def test_a_diverged_run_is_loss_of_synchronism_and_the_point_goes_on(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    real = ep.runner_for

    def runner(sc: Any) -> Any:
        run = real(sc)

        def wrapped(sc: Any, pss: str, **kw: Any) -> Any:
            if pss == "cpss":
                raise SimulationError("simulation diverged at t = 1.0 s: state omega = nan")
            if pss == "apss":
                raise ValueError("a bug")
            return run(sc, pss, **kw)

        return wrapped

    monkeypatch.setattr(ep, "runner_for", runner)
    spec = SweepSpec.build(SHORT, [{"P": 0.9}], ["none", "cpss", "apss"], 1, commission_s=0.0)
    rec = evaluate_point(spec.tasks()[0])
    st = {r["pss"]: r for r in rec["runs"]}
    assert st["none"]["status"] == "ok"
    assert st["cpss"]["status"] == "diverged" and st["cpss"]["lost_sync"] is True
    assert st["apss"]["status"] == "error" and "ValueError: a bug" in st["apss"]["error"]


def test_deadline_interrupts_a_python_loop() -> None:
    """The deadline interrupts a loop that would not end by itself, and not before its time
    (how promptly it fires is not a test's business on a shared machine: the guard below
    only turns a deadline that never fires into a failure instead of a hung test)."""
    t0 = time.perf_counter()
    with pytest.raises(PointTimeout), deadline(0.2):
        while time.perf_counter() - t0 < 600.0:
            sum(range(100))
    assert time.perf_counter() - t0 >= 0.2
    with deadline(5.0):  # a block that ends in time is untouched, and no timer is left
        pass
    time.sleep(0.05)
    assert all(
        not isinstance(t, threading.Timer) or not t.is_alive() for t in threading.enumerate()
    )


def test_point_over_its_budget_is_recorded_as_timeout() -> None:
    # 1 ms: no point can finish in it (building the plant alone takes longer), however fast
    # the plant is (with the compiled plant this point takes ~0.3 s, under the 0.5 s it had)
    spec = SweepSpec.build(SHORT, [{"P": 0.9}], ["none", "apss"], 3, timeout_s=0.001)
    rec = evaluate_point(spec.tasks()[0])
    assert rec["status"] == "timeout"
    assert [r["status"] for r in rec["runs"]][-1] == "timeout"
    assert len(rec["runs"]) == 4  # every run is accounted for


def test_state_shares() -> None:
    s = state_shares(["active", "active", "degraded", "failsafe"])
    assert s == {
        "share_warmup": 0.0,
        "share_active": 0.5,
        "share_degraded": 0.25,
        "share_failsafe": 0.25,
    }
    assert state_shares(["active,degraded"])["share_degraded"] == 0.5  # five machines
    assert math.isnan(state_shares([])["share_active"])


def test_journal_drops_a_torn_line_and_refuses_another_spec(tmp_path: Path) -> None:
    spec = SweepSpec.build(SHORT, [{"P": 0.5}, {"P": 0.6}], ["none"], 1)
    journal, done = open_journal(spec, tmp_path, resume=False, overwrite=False)
    assert done == set()
    journal.append({"kind": "point", "index": 1, "runs": []})
    with journal.path.open("ab") as f:
        f.write(b'{"kind": "point", "ind')  # killed mid-write
    with pytest.raises(JournalError, match="--resume"):
        open_journal(spec, tmp_path, resume=False, overwrite=False)
    _, done = open_journal(spec, tmp_path, resume=True, overwrite=False)
    assert done == {1}
    assert journal.path.read_bytes().endswith(b"\n")  # the torn tail is gone
    other = SweepSpec.build(SHORT, [{"P": 0.7}], ["none"], 1)
    with pytest.raises(JournalError, match="another sweep"):
        open_journal(other, tmp_path, resume=True, overwrite=False)
    _, done = open_journal(other, tmp_path, resume=False, overwrite=True)
    assert done == set()
    header, points = Journal(journal.path).read()
    assert header is not None and header["digest"] == other.digest() and points == []


def test_table_summary_round_trip(tmp_path: Path) -> None:
    spec = SweepSpec.build(
        SHORT, grid_points([("P", [0.5, 0.9]), ("x_E", [0.05, 0.6])]), ["none", "cpss"], 1
    )
    records = [evaluate_point(t) for t in spec.tasks()]
    rows = table_rows(records, spec.axes, "smib", spec.pss)
    assert len(rows) == 8 and [r["pss"] for r in rows[:2]] == ["none", "cpss"]
    write_table(rows, spec.axes, "smib", tmp_path)
    back = read_table(tmp_path / "envelope.parquet")
    assert [r["index"] for r in back] == [r["index"] for r in rows]
    np.testing.assert_array_equal([r["zeta"] for r in back], [r["zeta"] for r in rows])
    assert (tmp_path / "envelope.csv").read_text().splitlines()[0].startswith('"index","P","x_E"')
    s = summarise(rows, spec.axes, spec.pss)
    weak = next(r["index"] for r in rows if r["P"] == 0.9 and r["x_E"] == 0.6)
    assert s["stabilisers"]["none"]["worst"][0]["index"] == weak
    assert weak in s["stabilisers"]["none"]["below_0.05"]
    md = summary_markdown(s, rows, spec.axes, "pss study envelope short", "t")
    assert "x_E 0.6: P 0.9" in md


def test_one_sweep_at_a_time_per_directory(tmp_path: Path) -> None:
    from sim_hil.studies.envelope_run import _exclusive, run_sweep

    spec = SweepSpec.build(SHORT, [{"P": 0.5}], ["none"], 1)
    with _exclusive(tmp_path), pytest.raises(JournalError, match="another sweep"):
        run_sweep(spec, tmp_path, workers=1, progress=False)
    assert not (tmp_path / "journal.jsonl").exists()


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--grid", "speed=1,2"], "unknown axis"),
        (["--grid", "P=0.5", "--points", "x.yaml"], "--points and --grid"),
        (["--grid", "P=-1,0.5"], "operating_point.P"),
        (["--grid", "P=0.5", "--pss", "none,fancy"], "--pss"),
        (["--grid", "P=0.5", "--axes", "P,Q"], "--axes"),
    ],
)
def test_envelope_cli_bad_input_exits_2(
    args: list[str], needle: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from firmware_py.cli import main

    rc = main(["study", "envelope", "smib-weak-tie", *args, "--out", str(tmp_path / "o")])
    assert rc == 2
    assert needle in capsys.readouterr().err
    assert not (tmp_path / "o" / "journal.jsonl").exists()


def test_envelope_cli_refuses_to_mix_sweeps(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from firmware_py.cli import main

    spec = SweepSpec.build(SHORT, [{"P": 0.5}], ["none"], 1)
    open_journal(spec, tmp_path, resume=False, overwrite=False)
    base = ["study", "envelope", "smib-weak-tie", "--grid", "P=0.5", "--out", str(tmp_path)]
    assert main(base) == 2
    assert "--resume" in capsys.readouterr().err
    assert main([*base, "--resume"]) == 2
    assert "another sweep" in capsys.readouterr().err

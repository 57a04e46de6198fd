"""Scenario validation and the study runner's plumbing (single machine)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from firmware_py.cli import main
from firmware_py.errors import ConfigError, ScenarioError
from sim_hil.scenarios import NAMED, load_scenario_file, resolve, scenario_from_mapping
from sim_hil.studies.runner import compute_metrics, run_smib

GOOD = {
    "name": "x",
    "system": "smib",
    "operating_point": {"P": 0.9, "pf": 0.95},
    "duration_s": 3.0,
    "events": [{"t": 1.0, "kind": "torque_step", "delta": 0.05}],
}


def test_named_scenarios_exist() -> None:
    assert {
        "smib-normal-load",
        "smib-light-load",
        "smib-voltage-step",
        "smib-leading-pf",
        "smib-fault",
    } <= set(NAMED)
    assert len(resolve("all")) == len(NAMED)


@pytest.mark.parametrize(
    "patch, field",
    [
        ({"events": [{"t": 1.0, "kind": "explode"}]}, "events[0].kind"),
        ({"events": [{"t": 1.0, "kind": "torque_step"}]}, "events[0].delta"),
        ({"events": [{"t": 9.0, "kind": "torque_step", "delta": 0.1}]}, "events[0].t"),
        ({"events": [{"t": 1.0, "kind": "torque_step", "delta": "big"}]}, "events[0].delta"),
        ({"events": [{"t": 1.0, "kind": "fault", "location": 1.5}]}, "events[0].location"),
        ({"duration_s": -1.0}, "duration_s"),
        ({"system": "three-machine"}, "system"),
        ({"colour": "red"}, "colour"),
        (
            {"events": [{"t": 2.0, "kind": "open_line"}, {"t": 1.0, "kind": "open_line"}]},
            "events[1].t",
        ),
    ],
)
def test_bad_scenarios_name_the_field(patch: dict[str, object], field: str) -> None:
    with pytest.raises(ScenarioError, match=field.replace("[", r"\[").replace("]", r"\]")):
        scenario_from_mapping({**GOOD, **patch})


def test_yaml_round_trip_and_unknown_name(tmp_path: Path) -> None:
    p = tmp_path / "s.yaml"
    p.write_text(json.dumps(GOOD))  # JSON is YAML
    sc = load_scenario_file(p)
    assert sc.events[0].params["delta"] == 0.05
    with pytest.raises(ScenarioError, match="unknown scenario"):
        resolve("no-such-scenario")


def test_operating_point_without_solution_is_a_clear_error() -> None:
    sc = scenario_from_mapping({**GOOD, "operating_point": {"P": 200.0, "pf": 0.9, "V_inf": 1.0}})
    with pytest.raises(ConfigError, match=r"operating_point\.P: no power-flow solution"):
        run_smib(sc, "none")


def test_undisturbed_run_is_flat_for_each_stabiliser() -> None:
    sc = scenario_from_mapping({**GOOD, "events": []})
    for pss in ("none", "cpss", "apss"):
        r = run_smib(sc, pss, commission_s=0.0)
        assert np.max(np.abs(r.domega)) < 1e-6, pss


def test_metrics_on_a_known_damped_sine() -> None:
    """Δω = e^{−ζω t} sin(ω_d t) after 1 s: the log-decrement damping is recovered to 1 %."""
    sc = scenario_from_mapping({**GOOD, "duration_s": 10.0})
    t = np.arange(0, 10.0001, 0.01)
    zeta, wn = 0.1, 2 * math.pi * 1.5
    wd = wn * math.sqrt(1 - zeta**2)
    x = np.where(t >= 1.0, np.exp(-zeta * wn * (t - 1.0)) * np.sin(wd * (t - 1.0)), 0.0)
    m = compute_metrics(t, x, np.zeros_like(t), sc)
    assert m["damping_ratio"] == pytest.approx(zeta, rel=0.01)
    assert m["overshoot_pct"] == pytest.approx(
        100 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2)), rel=0.02
    )
    assert m["iae_domega"] > 0 and m["max_abs_u"] == 0.0


def test_study_run_cli_json(tmp_path: Path) -> None:
    out = tmp_path / "r.json"
    rc = main(
        [
            "study",
            "run",
            "smib-normal-load",
            "--pss",
            "none,cpss",
            "--workers",
            "0",
            "--json",
            str(out),
            "--plot",
            str(tmp_path),
        ]
    )
    assert rc == 0
    runs = json.loads(out.read_text())["runs"]
    assert [r["pss"] for r in runs] == ["none", "cpss"]
    assert set(runs[0]["metrics"]) == {
        "iae_domega",
        "iae_swing",
        "settling_time_s",
        "overshoot_pct",
        "damping_ratio",
        "max_abs_u",
        "chatter_d2",
    }
    assert (tmp_path / "smib-normal-load.png").exists()


def test_study_modes_cli_json(tmp_path: Path) -> None:
    out = tmp_path / "m.json"
    assert main(["study", "modes", "smib-light-load", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    (g1,) = data["operating_point"]["machines"]
    assert g1["name"] == "G1" and g1["P"] == pytest.approx(0.5)
    assert data["modes"] and 0.5 < data["modes"][0]["freq_hz"] < 3.0


def test_study_run_bad_pss(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["study", "run", "smib-fault", "--pss", "fancy"]) == 2
    assert "fancy" in capsys.readouterr().err

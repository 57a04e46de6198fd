"""Scenario files: bounded duration and event counts, strict booleans, safe names (issue 11)."""

from __future__ import annotations

from pathlib import Path

import pytest

from firmware_py.cli import main
from firmware_py.errors import ScenarioError
from sim_hil.hil.plant_adapter import operating_point
from sim_hil.scenarios import NAMED, load_scenario_file, scenario_from_mapping

# literal limits (sim_hil.scenarios.MAX_DURATION_S, MAX_EVENTS), so the file also runs, and
# fails, against the code before the limits existed
MAX_DURATION_S = 3600.0
MAX_EVENTS = 1000

GOOD = {
    "name": "x",
    "system": "smib",
    "operating_point": {"P": 0.9, "pf": 0.95},
    "duration_s": 3.0,
    "events": [{"t": 1.0, "kind": "torque_step", "delta": 0.05}],
}


def test_duration_is_bounded() -> None:
    scenario_from_mapping({**GOOD, "duration_s": MAX_DURATION_S})
    with pytest.raises(ScenarioError, match="duration_s"):
        scenario_from_mapping({**GOOD, "duration_s": 1e9})


def test_event_count_is_bounded() -> None:
    events = [{"t": 1.0, "kind": "torque_step", "delta": 0.0}] * (MAX_EVENTS + 1)
    with pytest.raises(ScenarioError, match=f"events: at most {MAX_EVENTS}"):
        scenario_from_mapping({**GOOD, "events": events})


@pytest.mark.parametrize("value", ["no", "false", 0, 1, "yes", None])
def test_leading_must_be_a_yaml_boolean(value: object) -> None:
    """``leading: "no"`` used to be truthy (a leading power factor); now it names the field."""
    op = {"P": 0.9, "pf": 0.95, "leading": value}
    with pytest.raises(ScenarioError, match=r"operating_point\.leading: must be true or false"):
        scenario_from_mapping({**GOOD, "operating_point": op})


def test_leading_string_in_a_file_is_an_error_not_true(tmp_path: Path) -> None:
    p = tmp_path / "s.yaml"
    p.write_text(
        'name: x\nsystem: smib\noperating_point: {P: 0.9, pf: 0.95, leading: "no"}\n'
        "duration_s: 3\nevents: []\n"
    )
    with pytest.raises(ScenarioError, match="leading"):
        load_scenario_file(p)
    # unquoted YAML booleans still work, and mean what they say
    p.write_text(p.read_text().replace('"no"', "no"))
    assert operating_point(load_scenario_file(p)).Q > 0.0


@pytest.mark.parametrize(
    "name", ["../escape", "a/b", "a\\b", "..", ".hidden", "", "x" * 65, "sp ace", "ä", "a..b"]
)
def test_names_cannot_escape_the_output_directory(name: str) -> None:
    with pytest.raises(ScenarioError, match="name"):
        scenario_from_mapping({**GOOD, "name": name})


def test_good_names_and_every_named_scenario_pass() -> None:
    for name in ("smib-1", "A.b_c-9", "x" * 64):
        scenario_from_mapping({**GOOD, "name": name})
    assert all(scenario_from_mapping({**GOOD, "name": n}).name == n for n in NAMED)


def test_plot_of_a_hostile_name_is_refused_before_any_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    p = tmp_path / "s.yaml"
    p.write_text(
        "name: ../../evil\nsystem: smib\noperating_point: {P: 0.9, pf: 0.95}\n"
        "duration_s: 2\nevents: []\n"
    )
    out = tmp_path / "plots"
    assert main(["study", "run", str(p), "--pss", "none", "--plot", str(out)]) == 2
    assert "name" in capsys.readouterr().err
    assert not out.exists() and not (tmp_path.parent / "evil.png").exists()


@pytest.mark.parametrize(
    "op, field",
    [
        ({"P": "0.9", "pf": 0.95}, "operating_point.P"),
        ({"P": 0.9, "pf": True}, "operating_point.pf"),
        ({"P": 0.9, "pf": 0.95, "governor": "off"}, "operating_point.governor"),
        ({"P": 0.9, "pf": 0.95, "x_E": 0.5}, "operating_point.r_E"),
        ({"P": 0.9, "pf": 0.95, "x_E": 0.5, "r_E": 0.02, "tie": "both"}, "operating_point.tie"),
        ({"P": 0.9, "pf": 0.95, "x_E": 9.0, "r_E": 0.02, "tie": "total"}, "operating_point.x_E"),
        ({"P": 0.9, "Q": 0.3, "pf": 0.95}, "operating_point.pf"),
        ({"P": 0.9}, "operating_point.pf"),
        ({"P": 0.9, "pf": 0.95, "colour": 1}, "operating_point.colour"),
    ],
)
def test_operating_point_fields_are_checked_when_loaded(op: dict[str, object], field: str) -> None:
    with pytest.raises(ScenarioError, match=field.replace(".", r"\.")):
        scenario_from_mapping({**GOOD, "operating_point": op})


@pytest.mark.parametrize(
    "op, field",
    [
        ({"case": 2}, "case"),
        ({"case": True}, "case"),
        ({"case": 1, "load_scale": 3.0}, "load_scale"),
        ({"case": 1, "line_out": "1-9"}, "line_out"),
        ({"case": 1, "line_out": 36}, "line_out"),
        ({"case": 1, "speed": 1}, "speed"),
    ],
)
def test_five_machine_operating_point_is_checked(op: dict[str, object], field: str) -> None:
    mm = {**GOOD, "system": "five-machine", "operating_point": op, "pss_units": ["G3"]}
    with pytest.raises(ScenarioError, match=field):
        scenario_from_mapping(mm)

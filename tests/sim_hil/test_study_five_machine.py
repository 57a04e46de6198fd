"""The five-machine scenarios through the study runner and `pss study modes`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from firmware_py.cli import main
from firmware_py.errors import ScenarioError
from sim_hil.scenarios import NAMED, scenario_from_mapping
from sim_hil.studies.runner_mm import run_multimachine

SHORT = {
    "name": "mm-short",
    "system": "five-machine",
    "operating_point": {"case": 1},
    "duration_s": 3.0,
    "pss_units": ["G3"],
    "events": [{"t": 0.5, "kind": "torque_step", "unit": "G3", "delta": -0.1}],
}


def test_named_five_machine_scenarios() -> None:
    for name in ("mm-g3-step", "mm-three-apss", "mm-coordination", "mm-fault"):
        assert NAMED[name].system == "five-machine"
    assert NAMED["mm-coordination"].fixed_cpss_units == ("G2", "G4", "G5")


def test_unit_names_are_validated() -> None:
    bad = {**SHORT, "events": [{"t": 0.5, "kind": "torque_step", "unit": "G9", "delta": 0.1}]}
    with pytest.raises(ScenarioError, match=r"events\[0\]\.unit"):
        scenario_from_mapping(bad)
    with pytest.raises(ScenarioError, match="pss_units"):
        scenario_from_mapping({**SHORT, "pss_units": ["G7"]})


@pytest.mark.parametrize("pss", ["none", "cpss", "apss"])
def test_short_run_each_stabiliser(pss: str) -> None:
    r = run_multimachine(scenario_from_mapping(SHORT), pss, commission_s=2.0)
    assert np.all(np.isfinite(r.domega)) and set(r.all_domega) == {"G1", "G2", "G3", "G4", "G5"}
    assert r.metrics["iae_domega"] > 0.0
    if pss == "none":
        assert r.metrics["max_abs_u"] == 0.0
    else:
        assert 0.0 < r.metrics["max_abs_u"] <= 0.1 + 1e-12


def test_undisturbed_five_machines_stay_put() -> None:
    r = run_multimachine(scenario_from_mapping({**SHORT, "events": []}), "none")
    assert max(float(np.max(np.abs(v))) for v in r.all_domega.values()) < 1e-6


def test_modes_json_five_machines(tmp_path: Path) -> None:
    out = tmp_path / "m.json"
    assert main(["study", "modes", "mm-g3-step", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    names = [m["name"] for m in data["operating_point"]["machines"]]
    assert names == ["G1", "G2", "G3", "G4", "G5"]
    p = {m["name"]: m["P"] for m in data["operating_point"]["machines"]}
    assert p["G1"] == pytest.approx(5.1076, abs=0.01) and p["G3"] == pytest.approx(0.81, abs=0.01)
    freqs = sorted(m["freq_hz"] for m in data["modes"])
    assert any(0.5 < f < 0.8 for f in freqs) and any(1.3 < f < 1.5 for f in freqs)
    g3 = max(data["modes"], key=lambda m: m["participation"].get("G3", 0.0))
    assert g3["participation"]["G3"] > 0.8

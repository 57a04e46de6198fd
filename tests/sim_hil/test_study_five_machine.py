"""The five-machine scenarios through the study runner and `pss study modes`."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from firmware_py.cli import main
from firmware_py.errors import ScenarioError
from sim_hil.scenarios import NAMED, scenario_from_mapping
from sim_hil.studies.run_report import _verdict, mode_summary
from sim_hil.studies.runner_mm import fit_windows, reference_modes, run_multimachine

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


# ----------------------------------------------------------------- modes of the runs
MODAL = {**SHORT, "name": "mm-modal", "duration_s": 6.0}
VERDICTS = {"damps", "less damped", "mixed", "no change", "not excited", "not seen"}


def test_fit_windows_follow_the_disturbances() -> None:
    assert fit_windows(NAMED["mm-g3-step"], 20.0) == [
        pytest.approx((1.1, 10.0)),
        pytest.approx((10.1, 20.0)),
    ]
    # the fault and its clearing 50 ms later are one disturbance
    assert fit_windows(NAMED["mm-fault"], 20.0) == [
        pytest.approx((1.15, 11.0)),
        pytest.approx((11.1, 20.0)),
    ]
    assert fit_windows(scenario_from_mapping(SHORT), 3.0) == []  # 2.4 s: too short


def test_reference_modes_are_the_linearised_electromechanical_modes() -> None:
    refs = reference_modes(NAMED["mm-g3-step"])
    assert [round(r.ref.freq_hz, 3) for r in refs] == [0.635, 1.022, 1.344, 1.382]
    assert [r.kind for r in refs] == ["inter-area", "inter-machine", "local", "local"]
    assert refs[3].ref.name == "1.38 Hz local G3"
    H = np.array([80.0, 80.0, 10.0, 80.0, 10.0])
    for r in refs:  # shapes relative to the centre of inertia, like the fitted speeds
        assert abs(np.array(list(r.ref.shape.values())) @ H) < 1e-9 * H.sum()


def test_run_reports_the_modes_it_excites() -> None:
    r = run_multimachine(scenario_from_mapping(MODAL), "none")
    (w,) = r.modal
    assert w.window_s == pytest.approx((0.6, 6.0))
    g3 = w.matched["1.38 Hz local G3"]
    assert g3 is not None and g3.energy_share > 0.5
    # a short window but a linear response: the linearised mode to 0.005 in ζ
    assert g3.freq_hz == pytest.approx(1.382, rel=0.005)
    assert g3.damping_ratio == pytest.approx(0.080, abs=0.005)
    data = r.as_json()
    assert set(data) == {
        "scenario", "pss", "seed", "metrics", "chatter_d2_units", "modal_fit", "modes",
        "lost_sync",
    }  # fmt: skip
    assert data["lost_sync"] == {}
    assert data["modal_fit"][0]["window_s"] == pytest.approx([0.6, 6.0])
    (row,) = [m for m in data["modes"] if m["mode"] == "1.38 Hz local G3"]
    assert row["window"] == 0 and row["damping_ratio"] == pytest.approx(g3.damping_ratio)
    assert set(row["shape"]) == {"G1", "G2", "G3", "G4", "G5"}


def test_verdict_rules() -> None:
    assert _verdict([(0.05, False), (0.03, False)], True) == "damps"
    assert _verdict([(0.05, False), None], True) == "damps"
    assert _verdict([(-0.05, False), (0.0, False)], True) == "less damped"
    assert _verdict([(-0.05, True)], True) == "less damped ~"
    assert _verdict([(0.05, False), (-0.05, False)], True) == "mixed"
    assert _verdict([(0.01, False), (-0.015, False)], True) == "no change"  # within 0.02
    assert _verdict([None, None], True) == "not seen"
    assert _verdict([None, None], False) == "not excited"


def test_study_json_keeps_the_runs_format_and_adds_the_mode_summary(tmp_path: Path) -> None:
    sc = tmp_path / "mm-modal.yaml"
    sc.write_text(json.dumps(MODAL))  # JSON is YAML
    out = tmp_path / "run.json"
    assert (
        main(["study", "run", str(sc), "--pss", "none,cpss", "--workers", "0", "--json", str(out)])
        == 0
    )
    data = json.loads(out.read_text())
    assert [(r["scenario"], r["pss"]) for r in data["runs"]] == [
        ("mm-modal", "none"),
        ("mm-modal", "cpss"),
    ]
    assert all("iae_domega" in r["metrics"] for r in data["runs"])
    named = [s for s in data["mode_summary"] if s["mode"] is not None]
    assert [s["mode"] for s in named] == [r.ref.name for r in reference_modes(NAMED["mm-g3-step"])]
    g3 = named[3]
    assert g3["windows"][0]["none"] == pytest.approx(0.080, abs=0.005)
    assert g3["verdict"]["cpss"] == "damps"  # G3's CPSS: ζ 0.08 → about 0.15
    assert g3["margin"] == 0.02 and g3["verdict"].keys() == {"cpss"}


@pytest.mark.slow
def test_g3_step_mode_table() -> None:
    """The full §4.4.2.1 runs: no PSS matches the linearisation, the CPSS damps G3's mode."""
    sc = NAMED["mm-g3-step"]
    runs = [run_multimachine(sc, p) for p in ("none", "cpss", "apss")]
    summary = {s["mode"]: s for s in mode_summary(runs) if s["mode"] is not None}
    for name, zeta in (("0.63 Hz inter-area G2/G4", 0.043), ("1.38 Hz local G3", 0.080)):
        for w in summary[name]["windows"]:
            assert w["none"] == pytest.approx(zeta, abs=0.003)
    assert summary["1.38 Hz local G3"]["verdict"]["cpss"] == "damps"
    assert summary["1.02 Hz inter-machine G1/G4"]["verdict"]["apss"] == "not excited"
    assert all(s["verdict"]["apss"].rstrip(" ~") in VERDICTS for s in summary.values())
    assert [w.others for w in runs[0].modal] == [[], []]  # no PSS: only the four modes

"""The modal estimator on the single-machine runs (sim_hil/studies/smib_modal.py)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from firmware_py.cli import main
from sim_hil.scenarios import NAMED, Scenario, scenario_from_mapping
from sim_hil.studies.modes import modes_report
from sim_hil.studies.run_report import mode_summary
from sim_hil.studies.runner import RunResult, run_smib
from sim_hil.studies.smib_modal import SmibRunResult, reference_modes

F_TOL = 1e-3
"""Relative frequency tolerance: the estimator's stated accuracy on a linear free response
(sim_hil/studies/modal_fit.py); observed 0.06-0.07 % after a 0.005 pu torque step."""
ZETA_TOL = 1e-3
"""Absolute damping-ratio tolerance, likewise (observed ≤ 2e-4)."""


def _small_step(op: dict[str, object]) -> Scenario:
    return scenario_from_mapping(
        {
            "name": "smib-small-step",
            "system": "smib",
            "operating_point": op,
            "duration_s": 6.0,
            "events": [{"t": 0.5, "kind": "torque_step", "delta": 0.005}],
        }
    )


@pytest.mark.parametrize("op", [{"P": 0.97, "pf": 0.97}, {"P": 0.5, "pf": 0.9378}])
@pytest.mark.parametrize("pss", ["none", "cpss"])
def test_fitted_mode_matches_the_linearisation_after_a_small_step(
    op: dict[str, object], pss: str
) -> None:
    sc = _small_step(op)
    r = run_smib(sc, pss)
    assert isinstance(r, SmibRunResult)
    (lin,) = modes_report(sc, pss)["modes"]
    (w,) = r.modal
    assert w.window_s == (0.6, 6.0)
    (fm,) = w.matched.values()
    assert fm is not None and fm.poles == 1 and w.others == []
    assert fm.freq_hz == pytest.approx(lin["freq_hz"], rel=F_TOL)
    assert fm.damping_ratio == pytest.approx(lin["damping_ratio"], abs=ZETA_TOL)


def test_reference_is_the_mode_of_pss_study_modes() -> None:
    sc = NAMED["smib-light-load"]
    (ref,) = reference_modes(sc)
    (lin,) = modes_report(sc, "none")["modes"]
    assert ref.ref.freq_hz == lin["freq_hz"] and ref.damping_ratio == lin["damping_ratio"]
    assert ref.kind == "local" and ref.participation == {"G1": 1.0}


def test_study_run_json_has_the_smib_modes(tmp_path: Path) -> None:
    out = tmp_path / "smib.json"
    assert (
        main(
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
            ]
        )
        == 0
    )
    data = json.loads(out.read_text())
    assert [r["pss"] for r in data["runs"]] == ["none", "cpss"]
    for run in data["runs"]:
        assert {"scenario", "pss", "metrics", "modal_fit", "modes"} <= set(run)
        assert "iae_domega" in run["metrics"]
        assert [w["window_s"] for w in run["modal_fit"]] == [[1.1, 6.0], [6.1, 12.0]]
        named = [m for m in run["modes"] if m["mode"] is not None]
        assert [m["window"] for m in named] == [0, 1]
        for m in named:
            assert m["ref_freq_hz"] == pytest.approx(1.838, abs=1e-3)
            assert set(m["shape"]) == {"G1"} and m["mac"] == pytest.approx(1.0)
    (s,) = [s for s in data["mode_summary"] if s["mode"] is not None]
    assert s["system"] == "smib" and s["kind"] == "local"
    assert s["damping_ratio_linear"] == pytest.approx(0.193, abs=1e-3)
    for w in s["windows"]:
        assert math.isfinite(w["none"]) and math.isfinite(w["cpss_freq_hz"])
        assert w["cpss"] > w["none"] + 0.05  # the CPSS's 0.257 against 0.193
    assert s["verdict"] == {"cpss": "damps"}


def test_summary_skips_results_without_modes() -> None:
    r = run_smib(NAMED["smib-fault"], "none")
    assert mode_summary([r])[0]["system"] == "smib"
    plain = RunResult(
        r.scenario, r.pss, r.t, r.domega, r.delta, r.pe, r.vt, r.efd, r.vs, r.states, r.wall_s
    )
    assert mode_summary([plain]) == []

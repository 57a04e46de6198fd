"""Fixed stabilisers tuned at one operating point and run at another (``Scenario.tune_at``,
``pss study envelope --tune-at base``), and the envelope's APSS-against-the-others summary
(issue 23's measuring stick on the weak-tie envelope: the APSS against ``pss1a-tuned``
tuned at the nominal point, and against the per-point oracle)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import pytest

from firmware_py.errors import ScenarioError
from sim_hil.scenarios import NAMED, scenario_from_mapping, scenario_to_mapping
from sim_hil.studies.dispatch import runner_for
from sim_hil.studies.envelope import SweepSpec, point_scenario
from sim_hil.studies.envelope_point import evaluate_point
from sim_hil.studies.envelope_report import apss_versus, summarise, summary_markdown, table_rows
from sim_hil.studies.stabilisers import tunings_of

BASE = NAMED["smib-weak-tie"]
LIGHT = {**BASE.operating_point, "P": 0.5}


def test_tune_at_reads_back_and_bad_points_are_named() -> None:
    data = scenario_to_mapping(dataclasses.replace(BASE, tune_at=dict(LIGHT)))
    assert scenario_from_mapping(data).tune_at == LIGHT
    assert "tune_at" not in scenario_to_mapping(BASE)  # unchanged for scenarios without it
    with pytest.raises(ScenarioError, match=r"tune_at.*P"):
        scenario_from_mapping({**data, "tune_at": {**LIGHT, "P": "heavy"}})
    with pytest.raises(ScenarioError, match="tune_at: must be a mapping"):
        scenario_from_mapping({**data, "tune_at": [1.0]})


def test_the_stabiliser_tuned_elsewhere_is_the_one_tuned_there() -> None:
    at_light = dataclasses.replace(BASE, name="at-light", operating_point=dict(LIGHT))
    own = tunings_of(at_light, "pss1a-tuned")[0]
    nominal = tunings_of(
        dataclasses.replace(at_light, tune_at=dict(BASE.operating_point)), "pss1a-tuned"
    )[0]
    assert nominal.params == tunings_of(BASE, "pss1a-tuned")[0].params
    assert nominal.params != own.params  # the two operating points tune differently
    assert nominal.tuned_at.startswith("tune_at ") and "P=1.0" in nominal.tuned_at


def _row(i: int, pss: str, iae: float, seed: int | None = None) -> dict[str, Any]:
    return {
        "index": i,
        "pss": pss,
        "seed": seed,
        "status": "ok",
        "iae_domega": iae,
        "lost_sync": False,
        "point_status": "ok",
        "P": 0.5 + 0.1 * i,
    }


def test_apss_versus_counts_points() -> None:
    rows = [
        *(
            _row(i, "apss", v, s)
            for i, vals in enumerate([[1.0, 2.0, 3.0], [1.0, 1.0, 1.0], [5.0, 5.0, 5.0]])
            for s, v in enumerate(vals)
        ),
        _row(0, "pss1a-tuned", 2.0),
        _row(1, "pss1a-tuned", 0.95),
        _row(2, "pss1a-tuned", 4.0),
    ]
    v = apss_versus(rows, "pss1a-tuned", ("P",))
    # medians 2, 1, 5 against 2, 0.95, 4: ratios 1.0, 1.053, 1.25
    assert (v["points"], v["le"], v["near"]) == (3, 1, 2)
    assert math.isclose(v["max_ratio"], 1.25) and [b["index"] for b in v["beyond"]] == [2]
    assert v["beyond"][0]["point"] == {"P": pytest.approx(0.7)}


def test_an_envelope_point_with_the_nominal_tuning_and_the_oracle() -> None:
    short = dataclasses.replace(
        BASE, duration_s=4.0, events=BASE.events[:1], tune_at=dict(BASE.operating_point)
    )
    spec = SweepSpec.build(
        short, [{"P": 0.6}], ["none", "pss1a-tuned", "oracle-pss1a", "apss"], 1, commission_s=2.0
    )
    assert (
        spec.digest()
        != SweepSpec.build(
            dataclasses.replace(short, tune_at=None),
            [{"P": 0.6}],
            ["none", "pss1a-tuned", "oracle-pss1a", "apss"],
            1,
            commission_s=2.0,
        ).digest()
    )
    rec = evaluate_point(spec.tasks()[0])
    assert rec["status"] == "ok", rec["error"]
    runs = {r["pss"]: r for r in rec["runs"]}
    assert all(r["status"] == "ok" for r in runs.values()), runs
    # pss1a-tuned ran with the nominal tuning; the oracle with the point's own (tune_at
    # ignored): the same IAE as the oracle of the point scenario without tune_at
    point = dataclasses.replace(point_scenario(short, {"P": 0.6}, 0), tune_at=None)
    own = runner_for(point)(point, "oracle-pss1a", commission_s=2.0)
    assert runs["oracle-pss1a"]["iae_domega"] == pytest.approx(own.metrics["iae_domega"], 1e-12)
    nominal = runner_for(point)(
        dataclasses.replace(point, tune_at=dict(BASE.operating_point)),
        "pss1a-tuned",
        commission_s=2.0,
    )
    assert runs["pss1a-tuned"]["iae_domega"] == pytest.approx(nominal.metrics["iae_domega"], 1e-12)
    at_point = runner_for(point)(point, "pss1a-tuned", commission_s=2.0)
    assert at_point.metrics["iae_domega"] != pytest.approx(nominal.metrics["iae_domega"], 1e-3)
    rows = table_rows([rec], spec.axes, "smib", spec.pss)
    s = summarise(rows, spec.axes, spec.pss)
    assert set(s["apss_vs"]) == {"none", "pss1a-tuned", "oracle-pss1a"}
    md = summary_markdown(s, rows, spec.axes, "pss study envelope", "t")
    assert "APSS against the others" in md and "| oracle-pss1a | 1 |" in md


def test_the_envelope_takes_every_study_stabiliser() -> None:
    with pytest.raises(Exception, match="--pss"):
        SweepSpec.build(BASE, [{"P": 0.5}], ["pss3z"], 1)
    SweepSpec.build(BASE, [{"P": 0.5}], ["pss2b", "oracle-pss2b"], 1)


def test_the_iae_ratio_heatmaps(tmp_path: Path) -> None:
    """One ``iae_apss_over_<pss>.png`` per other stabiliser; over an axis not shown a cell
    holds the largest ratio (the worst for the APSS), where the ζ maps hold the smallest ζ."""
    from sim_hil.studies.envelope_plots import _grid, plot_heatmaps

    rows = []
    for i, (p, x) in enumerate([(0.5, 0.2), (0.5, 0.2), (1.0, 0.2), (1.0, 0.6)]):
        for pss, iae in (("apss", 1.0 + i), ("pss1a-tuned", 2.0)):
            r = _row(i, pss, iae, 0 if pss == "apss" else None)
            r.update(P=p, x_E=x, Q=0.1 * i, zeta=0.2, lin_none_zeta=0.1, lin_cpss_zeta=0.2)
            rows.append(r)
    paths = plot_heatmaps(rows, ("P", "x_E"), ["pss1a-tuned", "apss"], tmp_path, "t")
    assert tmp_path / "iae_apss_over_pss1a-tuned.png" in paths
    assert (tmp_path / "iae_apss_over_pss1a-tuned.png").stat().st_size > 1000
    ratio = {0: 0.5, 1: 1.0, 2: 1.5, 3: 2.0}
    _, _, z_max, _ = _grid(rows, ratio, {}, "P", "x_E", keep_max=True)
    _, _, z_min, _ = _grid(rows, ratio, {}, "P", "x_E")
    assert z_max[0, 0] == 1.0 and z_min[0, 0] == 0.5  # points 0 and 1 share a cell

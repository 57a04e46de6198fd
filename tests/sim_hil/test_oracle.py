"""The oracle (sim_hil/studies/oracle.py): the best fixed gain by running the scenario.

- On a synthetic IAE(gain) with its minimum between grid points, the golden section finds
  it to the documented 2 % of the gain, and the result is no worse than any grid point.
- On a real scenario (smib-normal-load, the tuned PSS1A), the oracle's IAE is at most the
  IAE of every gain of a coarse grid, each run again independently through the study
  runner (not the oracle's cache).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from firmware_py.errors import ConfigError
from sim_hil.scenarios import NAMED, Scenario
from sim_hil.studies.dispatch import runner_for
from sim_hil.studies.oracle import GRID, iae_runner, oracle


def test_golden_section_finds_a_minimum_between_grid_points() -> None:
    calls: list[float] = []

    def iae(_sc: Scenario, _kind: str, scale: float) -> float:
        calls.append(scale)
        return 1.0 + (math.log(scale) - math.log(3.0)) ** 2

    res = oracle(NAMED["smib-normal-load"], "pss1a-tuned", iae)
    assert res.scale == pytest.approx(3.0, rel=0.02)
    assert all(res.iae <= 1.0 + (math.log(g) - math.log(3.0)) ** 2 for g in GRID)
    assert len(set(calls)) == len(calls)  # each multiple run once
    assert res.tuned_iae == pytest.approx(1.0 + math.log(3.0) ** 2)


def test_an_unstable_run_is_never_chosen() -> None:
    def iae(_sc: Scenario, _kind: str, scale: float) -> float:
        return math.inf if scale > 2.5 else 1.0 / scale  # best just before it goes unstable

    res = oracle(NAMED["smib-normal-load"], "pss1a-tuned", iae)
    assert math.isfinite(res.iae)
    assert res.scale <= 2.5


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"grid": []}, "oracle.grid"),
        ({"grid": [0.0, 1.0]}, "oracle.grid"),
        ({"refine": -1}, "oracle.refine"),
    ],
)
def test_bad_search_settings_name_the_field(kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(ConfigError) as err:
        oracle(NAMED["smib-normal-load"], "pss1a-tuned", lambda *_: 1.0, **kwargs)  # type: ignore[arg-type]
    assert err.value.field == field


def test_oracle_beats_every_gain_of_a_coarse_grid() -> None:
    sc = NAMED["smib-normal-load"]
    run = runner_for(sc)
    res = oracle(sc, "pss1a-tuned", iae_runner(run))
    # a coarse grid of its own (none of its points but 1 is one of the oracle's grid points)
    coarse = {
        g: run(sc, "pss1a-tuned", gain_scale=g).metrics["iae_domega"]
        for g in (0.1, 0.3, 1.0, 3.0, 10.0, 30.0)
    }
    assert all(res.iae <= v * (1 + 1e-12) for v in coarse.values()), (res.iae, coarse)
    # and the search moved: the best is not the tuned gain's run
    assert res.iae < coarse[1.0]


def test_study_tune_and_run_with_the_fixed_and_oracle_stabilisers(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``pss study tune`` writes its search; ``pss study run`` with every stabiliser prints
    the tuned settings and puts them, with the oracle's gain multiple, in the JSON."""
    from firmware_py.cli import main

    out = tmp_path / "t.json"
    assert main(["study", "tune", "smib-weak-tie", "--refine", "2", "--json", str(out)]) == 0
    (search,) = json.loads(out.read_text())["oracle"]
    assert search["scenario"] == "smib-weak-tie" and search["kind"] == "pss1a-tuned"
    assert search["iae"] <= min(v for _, v in search["evaluations"] if v is not None)
    assert "best × tuned gain" in capsys.readouterr().out
    runs_out = tmp_path / "r.json"
    kinds = "none,cpss,pss1a-tuned,pss2b,oracle-pss1a"
    rc = main(["study", "run", "smib-weak-tie", "--pss", kinds, "--workers", "0",
               "--json", str(runs_out)])  # fmt: skip
    assert rc == 0
    printed = capsys.readouterr().out
    assert "tuned fixed stabilisers" in printed and "pss2b on G1 (dual)" in printed
    runs = {r["pss"]: r for r in json.loads(runs_out.read_text())["runs"]}
    assert list(runs) == kinds.split(",")
    assert runs["pss1a-tuned"]["tunings"][0]["gain_scale"] == 1.0
    oracle_run = runs["oracle-pss1a"]
    # the oracle's stabiliser is the tuned PSS1A at its best multiple (refine 10 here)
    assert oracle_run["tunings"][0]["gain_scale"] > 1.0
    assert oracle_run["metrics"]["iae_domega"] <= runs["pss1a-tuned"]["metrics"]["iae_domega"]
    assert all(r["lost_sync"] == {} for r in runs.values())

"""sim_hil/studies/tables.py: the measuring-stick tables of docs/library-results.md from the
JSON of ``pss study run`` (counts per layout, a line per case, bad files named)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from firmware_py.errors import ConfigError
from sim_hil.studies.seeds import spread
from sim_hil.studies.tables import layout_table, main, markdown


def _row(name: str, apss: list[float], pss2b: float, apss_lost: int = 0) -> dict[str, Any]:
    return {
        "scenario": name,
        "seeds": list(range(len(apss))),
        "apss_vs_none": spread(apss),
        "pss2b_vs_none": pss2b,
        "apss_vs_pss2b": spread([a / pss2b for a in apss]),
        "apss_lost_sync": apss_lost,
        "lost_sync": {"none": 0, "pss2b": 1 if pss2b > 2 else 0},
    }


ROWS = [
    _row("mm-lib-torque-g1-on-g3", [0.8, 0.9, 1.2], 0.5),
    _row("mm-lib-vref-g1-on-g3", [1.5, 1.6, 1.7], 3.0, apss_lost=2),
    _row("mm-lib-torque-g1-on-all", [0.5, 0.6, 0.7], 0.6),
]


def test_layout_counts() -> None:
    lines = layout_table(ROWS).splitlines()
    assert lines[0].startswith("| layout | cases | APSS ≤ none | APSS ≤ PSS2B |")
    g3 = next(x for x in lines if x.startswith("| g3 |"))
    # ≤ none: the torque case (median 0.9); ≤ PSS2B: the V_ref case (1.6/3.0); a seed above
    # none: both; above 1.10×: both; median of the medians 1.25; APSS lost 2 of 6 runs
    assert g3 == "| g3 | 2 | 1 | 1 | 2 | 2 | 1.25 | 2 (6) / 0 / 1 |"
    assert "| all | 1 | 1 | 1 | 0 | 0 | 0.60 | 0 (3) / 0 / 0 |" in lines  # 0.6 / 0.6 ≤ 1


def test_a_case_line_and_the_files_headings(tmp_path: Path) -> None:
    lib, other = tmp_path / "lib.json", tmp_path / "all.json"
    lib.write_text(json.dumps({"seed_summary": ROWS}))
    other.write_text(json.dumps({"seed_summary": [_row("smib-weak-tie", [0.03, 0.04], 0.07)]}))
    text = markdown([other, lib])
    assert "## all.json" in text and "## Library, per layout" in text
    assert "| torque-g1-on-g3 | 0.50 | 0.90 [0.80, 1.20] | 1.80 [1.60, 2.40] | 0/3; — |" in text
    assert "| vref-g1-on-g3 | 3.00 | 1.60 [1.50, 1.70] | 0.53 [0.50, 0.57] | 2/3; pss2b |" in text
    assert "| smib-weak-tie | 0.07 | 0.04 [0.03, 0.04] |" in text


def test_bad_files_are_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ConfigError) as err:
        markdown([bad])
    assert err.value.field == str(bad)
    no_seeds = tmp_path / "runs.json"
    no_seeds.write_text(json.dumps({"runs": [], "seed_summary": []}))
    assert main([str(no_seeds)]) == 2
    assert "--seeds" in capsys.readouterr().err

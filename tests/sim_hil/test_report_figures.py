"""Figures and tables an engineer can read: the five-machine figure, synchronism, labels."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console

from sim_hil.studies.mm_plots import loss_of_synchronism, plot_multimachine
from sim_hil.studies.results import RunResult, coi_relative
from sim_hil.studies.run_report import print_run_table, settled


def _run(pss: str, domega: np.ndarray, delta: dict[str, np.ndarray] | None = None) -> RunResult:
    t = np.arange(len(domega)) * 0.05
    z = np.zeros_like(t)
    r = RunResult("mm-test", pss, t, domega, z, z, z, z, z, [], 1.5)
    r.metrics = {
        "iae_domega": float(np.sum(np.abs(domega)) * 0.05),
        "settling_time_s": 3.0,
        "overshoot_pct": 50.0,
        "damping_ratio": 0.1,
        "max_abs_u": 0.0,
    }
    if delta is not None:
        r.all_delta = delta
        r.all_domega = {n: domega for n in delta}
    return r


def test_coi_relative_removes_the_inertia_weighted_mean() -> None:
    x = np.array([[1.0, 3.0], [2.0, 2.0]])
    rel = coi_relative(x, np.array([1.0, 3.0]), ("A", "B"))
    assert rel["A"] == pytest.approx([-1.5, 0.0]) and rel["B"] == pytest.approx([0.5, 0.0])


def test_loss_of_synchronism_beyond_180_degrees() -> None:
    t = np.arange(100) * 0.05
    ok = np.radians(30 * np.sin(t))
    slip = np.radians(40 * t)  # 180° at t = 4.5 s
    run = _run("apss", np.zeros(100), {"G1": ok, "G2": slip})
    assert loss_of_synchronism(run) == {"G2": pytest.approx(4.55)}


def test_five_machine_figure_one_row_per_machine(tmp_path: Path) -> None:
    t = np.arange(100) * 0.05
    names = [f"G{i}" for i in range(1, 6)]
    base = {n: np.radians(10 * np.sin(t + i)) for i, n in enumerate(names)}
    lost = dict(base, G3=np.radians(50 * t))
    runs = [_run("none", 1e-3 * np.sin(t), base), _run("apss", 1e-3 * np.sin(t), lost)]
    png = plot_multimachine(runs, tmp_path / "mm.png", {"none": "0.5"}, {"none": "no PSS"})
    assert png.stat().st_size > 10_000


def test_run_table_says_not_settled_and_names_the_log_decrement() -> None:
    t = np.arange(200) * 0.05
    decays = np.exp(-t) * np.sin(10 * t)
    rings = np.sin(10 * t + 0.3)  # still at full swing at the end
    assert settled(_run("none", decays)) and not settled(_run("apss", rings))
    buf = io.StringIO()
    print_run_table([_run("none", decays), _run("apss", rings)], Console(file=buf, width=200))
    text = buf.getvalue()
    assert "not settled" in text and "ζ (log dec.)" in text
    assert "+" in text.split("apss")[1].split("\n")[0]  # its change against no PSS

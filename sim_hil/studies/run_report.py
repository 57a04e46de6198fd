"""Tables, JSON and figures for ``pss study run`` (after thesis Figs 4.2-4.16)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

from rich.console import Console
from rich.table import Table

from sim_hil.studies.report import make_console
from sim_hil.studies.runner import RunResult

COLOURS = {"none": "0.55", "cpss": "tab:blue", "apss": "tab:red"}
LABELS = {"none": "no PSS", "cpss": "CPSS (PSS1A)", "apss": "APSS (FLN + pole shift)"}


def _fmt(v: float, spec: str) -> str:
    return "—" if not math.isfinite(v) else format(v, spec)


def print_run_table(results: Sequence[RunResult], console: Console | None = None) -> None:
    """One row per scenario × stabiliser, with the IAE change against no PSS."""
    con = console or make_console()
    table = Table(title="pss study run", header_style="bold")
    for col, just in (
        ("scenario", "left"),
        ("pss", "left"),
        ("IAE Δω (pu·s)", "right"),
        ("vs none", "right"),
        ("settling (s)", "right"),
        ("overshoot", "right"),
        ("ζ", "right"),
        ("max |Vs|", "right"),
        ("wall (s)", "right"),
    ):
        table.add_column(col, justify=just)  # type: ignore[arg-type]
    base = {r.scenario: r.metrics["iae_domega"] for r in results if r.pss == "none"}
    for r in results:
        m = r.metrics
        ref = base.get(r.scenario)
        rel = (
            ""
            if ref is None or r.pss == "none" or ref == 0
            else (f"{100 * (m['iae_domega'] / ref - 1):+.0f} %")
        )
        table.add_row(
            r.scenario,
            r.pss,
            f"{m['iae_domega']:.3e}",
            rel,
            _fmt(m["settling_time_s"], ".2f"),
            _fmt(m["overshoot_pct"], ".0f") + " %",
            _fmt(m["damping_ratio"], ".3f"),
            f"{m['max_abs_u']:.3f}",
            f"{r.wall_s:.2f}",
        )
    con.print(table)


def plot_scenario(results: Sequence[RunResult], out_dir: str | Path) -> Path:
    """Δω, δ, Vs and V_t of one scenario, one line per stabiliser; returns the PNG path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    name = results[0].scenario
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    panels = (
        ("domega", "speed deviation Δω (pu)"),
        ("delta", "rotor angle δ (rad)"),
        ("vs", "stabilising signal Vs (pu)"),
        ("vt", "terminal voltage V_t (pu)"),
    )
    for ax, (attr, label) in zip(axes, panels, strict=True):
        for r in results:
            ax.plot(
                r.t,
                getattr(r, attr),
                color=COLOURS.get(r.pss, "k"),
                lw=1.1,
                label=f"{LABELS.get(r.pss, r.pss)}",
            )
        ax.set_ylabel(label, fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[0].set_title(name)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout()
    path = out / f"{name}.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path

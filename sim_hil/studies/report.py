"""Terminal reports for studies (rich tables)."""

from __future__ import annotations

import sys

from rich.console import Console
from rich.table import Table

from sim_hil.studies.arma import ArmaStudyResult


def make_console() -> Console:
    """A console for reports; 140 columns when output is not a terminal (logs, CI, pipes),
    so tables are not squeezed to rich's 80-column default."""
    return Console() if sys.stdout.isatty() else Console(width=140)


def print_arma_metrics(result: ArmaStudyResult, title: str, console: Console | None = None) -> None:
    """Print the metrics and pole locations of an ARMA study."""
    con = console or make_console()
    m = result.metrics
    table = Table(title=title, show_header=True, header_style="bold")
    table.add_column("metric")
    table.add_column("value", justify="right")
    stable = "[green]yes[/green]" if m["closed_loop_stable"] else "[red]no[/red]"
    table.add_row("RMS tracking error (t ≥ 100)", f"{m['rms_tracking_error']:.4f}")
    table.add_row("max |u|", f"{m['max_abs_output']:.4f}")
    table.add_row("closed loop stable", stable)
    table.add_row("mean α", f"{m['alpha_mean']:.4f}")
    table.add_row("steps", str(m["steps"]))
    fmt = ", ".join
    table.add_row(
        "open-loop poles", fmt(f"{p.real:+.3f}{p.imag:+.3f}j" for p in result.open_loop_poles)
    )
    table.add_row(
        "closed-loop poles (final)",
        fmt(f"{p.real:+.3f}{p.imag:+.3f}j" for p in result.closed_loop_poles),
    )
    a = result.arma[-1]
    table.add_row("identified a1..a3", fmt(f"{v:+.4f}" for v in a[:3]))
    table.add_row("identified b1..b3", fmt(f"{v:+.4f}" for v in a[3:]))
    table.add_row("true a1..a3", fmt(f"{v:+.4f}" for v in result.a))
    table.add_row("true b1..b3", fmt(f"{v:+.4f}" for v in result.b))
    con.print(table)

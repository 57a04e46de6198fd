"""``pss study envelope``: the command line of the operating-envelope sweep.

See :mod:`.envelope` (points), :mod:`.envelope_point` (what one point computes),
:mod:`.envelope_run` (Dask, journal, resume) and :mod:`.envelope_report` /
:mod:`.envelope_plots` (table, summary, heatmaps). Dask and pyarrow (the ``studies``
extra) are imported only when a sweep runs.
"""

from __future__ import annotations

import argparse
import dataclasses
import shlex
from pathlib import Path
from typing import Any

from firmware_py.errors import ConfigError, PssError

DESCRIPTION = """\
Sweep a scenario over operating points x stabilisers x APSS commissioning seeds, on Dask:
an embedded LocalCluster on this machine (--workers, default: its cores) or an existing
cluster (--scheduler). Each point is one task: its power flow (no solution: recorded as
such), its linearised modes without PSS and with the CPSS, and the scenario's
disturbance run with each stabiliser (the study runners and their default APSS
configuration: the firmware Controller, as in 'pss study run'). Each result is appended to
OUT/journal.jsonl as it arrives; --resume continues an interrupted sweep. At the end: the
table (OUT/envelope.parquet, OUT/envelope.csv), heatmaps of the fitted damping ratio
(OUT/zeta_*.png) and the worst points (OUT/summary.md, OUT/summary.json).

Axes (single machine): P, pf, Q, Vt (pu), x_E, r_E (pu, both circuits in parallel),
governor (true/false); (five machines): load_scale, line_out (none or 3-6). Default grid:
single machine P=0.3:1.0:8 x_E=0.05:0.8:8; five machines load_scale=0.8:1.2:5
line_out=none,3-6. The other operating-point fields come from SCENARIO."""


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


def add_envelope_parser(ssub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``envelope`` to the ``pss study`` subcommands."""
    env = ssub.add_parser(
        "envelope",
        help="operating-envelope sweep on Dask: points x stabilisers x seeds",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    env.add_argument("scenario", metavar="SCENARIO", help="a scenario name or YAML file")
    env.add_argument(
        "--grid",
        action="append",
        default=[],
        metavar="AXIS=VALUES",
        help="an axis of the grid: START:STOP:NUM or V1,V2,... (repeat for each axis; the "
        "first varies slowest)",
    )
    env.add_argument(
        "--points", metavar="FILE", help="a YAML/JSON list of points instead of --grid"
    )
    env.add_argument(
        "--pss",
        default="none,cpss,apss",
        help="subset of none,cpss,pss1a-tuned,pss2b,oracle-pss1a,oracle-pss2b,apss (the tuned "
        "fixed stabilisers as in pss study run; an oracle searches its gain at every point)",
    )
    env.add_argument(
        "--tune-at",
        choices=("point", "base"),
        default="point",
        help="where pss1a-tuned and pss2b are tuned: at every point (default) or once at the "
        "base scenario's operating point, then kept fixed over the envelope as a fixed "
        "stabiliser is in service (the oracles always search at the point)",
    )
    env.add_argument(
        "--seeds", type=_positive_int, default=1, help="APSS commissioning seeds (default 1)"
    )
    env.add_argument(
        "--commission",
        type=float,
        default=60.0,
        metavar="SECONDS",
        help="APSS identifier commissioning before each run (default 60 s)",
    )
    env.add_argument("--out", metavar="DIR", help="output directory (default out/envelope/NAME)")
    where = env.add_mutually_exclusive_group()
    where.add_argument(
        "--workers", type=_positive_int, help="embedded cluster's worker processes (default: cores)"
    )
    where.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="an existing Dask scheduler, e.g. tcp://127.0.0.1:8786",
    )
    again = env.add_mutually_exclusive_group()
    again.add_argument("--resume", action="store_true", help="continue the sweep in --out")
    again.add_argument("--overwrite", action="store_true", help="discard the sweep in --out")
    env.add_argument(
        "--timeout",
        type=float,
        default=600.0,
        metavar="SECONDS",
        help="wall-time budget per point (default 600 s); later runs of it are 'timeout'",
    )
    env.add_argument(
        "--axes", metavar="X,Y", help="the heatmaps' axes (default: the first two of the grid)"
    )
    env.add_argument(
        "--dashboard", action="store_true", help="embedded cluster's dashboard on 127.0.0.1"
    )
    env.add_argument("--no-progress", action="store_true", help="no progress bar")


def _spec_from_args(args: argparse.Namespace) -> tuple[Any, list[str]]:
    from sim_hil.scenarios import resolve
    from sim_hil.studies.envelope import (
        DEFAULT_GRIDS,
        SweepSpec,
        check_points,
        grid_points,
        load_points_file,
        parse_axis,
    )

    scenarios = resolve(args.scenario)
    if len(scenarios) != 1:
        raise PssError("pss study envelope takes one scenario (not 'all')")
    base = scenarios[0]
    if args.tune_at == "base" and base.tune_at is None:
        base = dataclasses.replace(base, tune_at=dict(base.operating_point))
    if args.points and args.grid:
        raise PssError("--points and --grid: give one of them")
    grid = list(args.grid) or ([] if args.points else list(DEFAULT_GRIDS[base.system]))
    if args.points:
        points = load_points_file(args.points, base.system)
    else:
        points = grid_points([parse_axis(g, base.system) for g in grid])
    kinds = [k.strip() for k in args.pss.split(",") if k.strip()]
    spec = SweepSpec.build(base, points, kinds, args.seeds, args.commission, args.timeout)
    check_points(spec)
    return spec, grid


def _command(args: argparse.Namespace, grid: list[str], out: Path) -> str:
    parts = ["pss", "study", "envelope", args.scenario]
    for g in grid:
        parts += ["--grid", g]
    if args.points:
        parts += ["--points", args.points]
    parts += ["--pss", args.pss, "--seeds", str(args.seeds)]
    if args.tune_at != "point":
        parts += ["--tune-at", args.tune_at]
    if args.commission != 30.0:
        parts += ["--commission", f"{args.commission:g}"]
    parts += ["--out", str(out)]
    return shlex.join(parts)


def run_envelope(args: argparse.Namespace) -> int:
    """``pss study envelope``; returns the exit code (0)."""
    try:
        import dask.distributed  # noqa: F401
        import pyarrow  # noqa: F401
    except ImportError as exc:
        raise PssError(
            f"pss study envelope needs the 'studies' extra ({exc.name} is missing): "
            "pip install -e '.[studies]'"
        ) from None
    from firmware_py.fileio import write_json
    from sim_hil.studies.envelope_plots import plot_heatmaps
    from sim_hil.studies.envelope_report import (
        summarise,
        summary_markdown,
        table_rows,
        write_table,
    )
    from sim_hil.studies.envelope_run import Journal, run_sweep
    from sim_hil.studies.report import make_console

    spec, grid = _spec_from_args(args)
    out = Path(args.out) if args.out else Path("out") / "envelope" / spec.base.name
    axes = tuple(a.strip() for a in args.axes.split(",")) if args.axes else spec.axes[:2]
    if args.axes and (len(axes) != 2 or any(a not in spec.axes for a in axes)):
        raise ConfigError("--axes", f"two of the sweep's axes {list(spec.axes)}, got {args.axes!r}")
    console = make_console()
    n_runs = sum(args.seeds if p == "apss" else 1 for p in spec.pss)
    console.print(
        f"envelope {spec.base.name}: {len(spec.points)} points x {n_runs} runs "
        f"({', '.join(spec.pss)}; APSS seeds {args.seeds}) -> {out}"
    )
    try:
        timing = run_sweep(
            spec,
            out,
            workers=args.workers,
            scheduler=args.scheduler,
            resume=args.resume,
            overwrite=args.overwrite,
            dashboard=args.dashboard,
            progress=not args.no_progress,
        )
    except KeyboardInterrupt:
        _, held = Journal(out / "journal.jsonl").read()
        console.print(
            f"interrupted: {len(held)} of {len(spec.points)} points are in {out / 'journal.jsonl'};"
            " the same command with --resume continues"
        )
        raise
    _, records = Journal(out / "journal.jsonl").read()
    wanted = {t.index for t in spec.tasks()}
    records = [r for r in records if r["index"] in wanted]
    rows = table_rows(records, spec.axes, spec.base.system, spec.pss)
    write_table(rows, spec.axes, spec.base.system, out)
    summary = summarise(rows, spec.axes, spec.pss)
    command = _command(args, grid, out)
    summary["command"] = command
    summary["timing"] = {
        "points_computed": timing.points,
        "workers": timing.workers,
        "cluster_start_s": timing.cluster_start_s,
        "compute_wall_s": timing.compute_wall_s,
        "sessions": Journal(out / "journal.jsonl").sessions(),
    }
    write_json(out / "summary.json", summary)
    title = f"Envelope of {spec.base.name}"
    (out / "summary.md").write_text(
        summary_markdown(summary, rows, spec.axes, command, title) + "\n", encoding="utf-8"
    )
    pngs = (
        plot_heatmaps(rows, (axes[0], axes[1]), spec.pss, out, spec.base.name)
        if len(axes) == 2
        else []
    )
    _print_summary(console, summary)
    console.print(
        f"{timing.points} point(s) computed in {timing.compute_wall_s:.1f} s on "
        f"{timing.workers} worker(s); wrote {out / 'envelope.parquet'}, envelope.csv, "
        f"summary.md, {len(pngs)} heatmap(s)"
    )
    return 0


def _print_summary(console: Any, summary: dict[str, Any]) -> None:
    from rich.table import Table

    table = Table(title="envelope: per stabiliser", header_style="bold")
    for col in ("pss", "points", "failed runs", "loss of sync", "ζ < 0.05", "ζ < 0.10", "worst"):
        table.add_column(col)
    for p, e in summary["stabilisers"].items():
        w = e["worst"][0] if e["worst"] else None
        table.add_row(
            p,
            str(e["points"]),
            str(e["failed_runs"]),
            str(len(e["lost_sync_points"])),
            str(len(e["below_0.05"])),
            str(len(e["below_0.10"])),
            f"{w['label']}: ζ {w['zeta_text']}" if w else "—",
        )
    console.print(table)
    versus = summary.get("apss_vs") or {}
    if versus:
        vt = Table(title="envelope: APSS against the others (speed IAE)", header_style="bold")
        for col in ("against", "points", "APSS ≤", "APSS ≤ 1.10 ×", "median ratio", "largest"):
            vt.add_column(col)
        for p, v in versus.items():
            vt.add_row(
                p,
                str(v["points"]),
                str(v["le"]),
                str(v["near"]),
                f"{v['median_ratio']:.2f}",
                f"{v['max_ratio']:.2f}",
            )
        console.print(vt)
    if summary["point_status"].get("no_solution"):
        console.print(
            f"{summary['point_status']['no_solution']} point(s) without a power-flow solution"
        )


__all__ = ["add_envelope_parser", "run_envelope"]

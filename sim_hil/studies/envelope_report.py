"""The table and the summary of an envelope sweep, built from its journal.

Table (:func:`table_rows`, written by :func:`write_table` as ``envelope.parquet`` with
pyarrow and ``envelope.csv``): one row per point × run (stabiliser and, for the APSS,
seed); a point without runs (no power-flow solution, invalid, error) gets one row per
stabiliser with the point's status. Columns: ``index``, the sweep's axes, ``point_status``
and ``point_error``; the solved operating point (single machine: ``pf_P``, ``pf_Q``,
``pf_Vt``, ``pf_V_inf``, ``pf_delta_rad``, ``pf_Efd``, and the tie ``pf_r_E``, ``pf_x_E``,
both circuits in parallel);
the linearised modes (``lin_none_zeta``, ``lin_none_freq_hz``, ``lin_cpss_*``: the least
damped electromechanical mode; five machines also ``lin_<pss>_zeta_local`` and
``_zeta_inter_area``); the run: ``pss``, ``seed``, ``status``, ``error`` and the fields of
:func:`sim_hil.studies.envelope_point.run_fields`; ``compute_s`` (the point's compute time
inside its task) and ``pid`` (the worker process).

Summary (:func:`summarise`): per stabiliser and point, the APSS over its seeds as median
[min, max]; the points below ζ = 0.05 and 0.10 (``zeta``: the least damped mode the runs
show, see :mod:`.envelope_point`); the worst points (loss of synchronism or a failed run
first, then the lowest ζ).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sim_hil.studies.envelope_point import STATES

THRESHOLDS = (0.05, 0.10)
"""Damping ratios the summary reports the points below."""
RUN_FIELDS: tuple[tuple[str, str], ...] = (
    ("iae_domega", "float"),
    ("settling_time_s", "float"),
    ("overshoot_pct", "float"),
    ("damping_ratio", "float"),
    ("max_abs_vs", "float"),
    ("zeta", "float"),
    ("freq_hz", "float"),
    ("zeta_local", "float"),
    ("freq_local_hz", "float"),
    ("zeta_inter_area", "float"),
    ("freq_inter_area_hz", "float"),
    ("chatter_d2", "float"),
    ("angle_swing_rad", "float"),
    ("lost_sync", "bool"),
    *((f"share_{s}", "float") for s in STATES),
    ("wall_s", "float"),
)
TIMING_COLUMNS = ("wall_s", "compute_s", "pid")
"""Columns that depend on the machine and the cluster, not on the results."""


def _axis_type(axis: str) -> str:
    return "bool" if axis == "governor" else "str" if axis == "line_out" else "float"


def columns(axes: Sequence[str], system: str) -> list[tuple[str, str]]:
    """``(name, type)`` of every table column, type ``float``, ``int``, ``bool`` or ``str``."""
    cols: list[tuple[str, str]] = [("index", "int")]
    cols += [(a, _axis_type(a)) for a in axes]
    cols += [("point_status", "str"), ("point_error", "str")]
    if system == "smib":
        cols += [(f"pf_{k}", "float") for k in ("P", "Q", "Vt", "V_inf", "delta_rad", "Efd")]
        cols += [("pf_r_E", "float"), ("pf_x_E", "float")]
    for p in ("none", "cpss"):
        cols += [(f"lin_{p}_zeta", "float"), (f"lin_{p}_freq_hz", "float")]
        if system != "smib":
            cols += [(f"lin_{p}_zeta_local", "float"), (f"lin_{p}_zeta_inter_area", "float")]
    cols += [("pss", "str"), ("seed", "int"), ("status", "str"), ("error", "str")]
    cols += list(RUN_FIELDS)
    cols += [("compute_s", "float"), ("pid", "int")]
    return cols


def _nan(v: Any) -> float:
    return math.nan if v is None else float(v)


def _point_columns(rec: dict[str, Any], axes: Sequence[str], system: str) -> dict[str, Any]:
    row: dict[str, Any] = {"index": rec["index"]}
    point = rec.get("point") or {}
    for a in axes:
        row[a] = point.get(a)
    row["point_status"] = rec.get("status")
    row["point_error"] = rec.get("error")
    pf = rec.get("power_flow") or {}
    if system == "smib":
        m = (pf.get("machines") or [{}])[0]
        tie = pf.get("tie") or {}
        row.update(
            pf_P=_nan(m.get("P")),
            pf_Q=_nan(m.get("Q")),
            pf_Vt=_nan(m.get("V")),
            pf_V_inf=_nan(pf.get("infinite_bus_V")),
            pf_delta_rad=_nan(m.get("delta_rad")),
            pf_Efd=_nan(pf.get("Efd")),
            pf_r_E=_nan(tie.get("r_E_total")),
            pf_x_E=_nan(tie.get("x_E_total")),
        )
    lin = rec.get("linear") or {}
    for p in ("none", "cpss"):
        entry = lin.get(p) or {}
        least = entry.get("least_damped") or {}
        row[f"lin_{p}_zeta"] = _nan(least.get("damping_ratio"))
        row[f"lin_{p}_freq_hz"] = _nan(least.get("freq_hz"))
        if system != "smib":
            row[f"lin_{p}_zeta_local"] = _nan((entry.get("local") or {}).get("damping_ratio"))
            row[f"lin_{p}_zeta_inter_area"] = _nan(
                (entry.get("inter_area") or {}).get("damping_ratio")
            )
    row["compute_s"] = _nan(rec.get("compute_s"))
    row["pid"] = rec.get("pid")
    return row


def table_rows(
    records: Sequence[dict[str, Any]], axes: Sequence[str], system: str, pss: Sequence[str]
) -> list[dict[str, Any]]:
    """The table (module docstring), sorted by point, stabiliser (in ``pss`` order), seed."""
    cols = columns(axes, system)
    rows: list[dict[str, Any]] = []
    order = {p: k for k, p in enumerate(pss)}
    for rec in records:
        base = _point_columns(rec, axes, system)
        runs = rec.get("runs") or [
            {"pss": p, "seed": None, "status": rec.get("status"), "error": rec.get("error")}
            for p in pss
        ]
        for run in runs:
            row = dict(base)
            row.update(pss=run.get("pss"), seed=run.get("seed"), status=run.get("status"))
            row["error"] = run.get("error")
            for name, kind in RUN_FIELDS:
                v = run.get(name)
                row[name] = (None if v is None else bool(v)) if kind == "bool" else _nan(v)
            rows.append({c: row.get(c) for c, _ in cols})
    rows.sort(
        key=lambda r: (r["index"], order.get(r["pss"], 99), -1 if r["seed"] is None else r["seed"])
    )
    return rows


def write_table(rows: list[dict[str, Any]], axes: Sequence[str], system: str, out: Path) -> None:
    """``envelope.parquet`` (pyarrow) and ``envelope.csv`` in ``out``."""
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    types = {"float": pa.float64(), "int": pa.int64(), "bool": pa.bool_(), "str": pa.string()}
    schema = pa.schema([(c, types[t]) for c, t in columns(axes, system)])
    table = pa.Table.from_pylist(rows, schema=schema)
    pq.write_table(table, out / "envelope.parquet")
    pacsv.write_csv(table, out / "envelope.csv")


def read_table(path: Path) -> list[dict[str, Any]]:
    """The rows of an ``envelope.parquet``."""
    import pyarrow.parquet as pq

    rows: list[dict[str, Any]] = pq.read_table(path).to_pylist()
    return rows


def point_metric(
    rows: Sequence[dict[str, Any]], pss: str, metric: str = "zeta"
) -> dict[int, dict[str, Any]]:
    """Per point index: ``metric`` of stabiliser ``pss`` over its runs (the APSS's seeds):
    ``median``, ``min``, ``max`` (NaN when no run gives it), ``runs``, ``failed`` (runs not
    ``ok``), ``lost_sync`` (any), ``status`` (the point's) and the row of the first run."""
    out: dict[int, dict[str, Any]] = {}
    for r in rows:
        if r["pss"] != pss:
            continue
        e = out.setdefault(
            r["index"],
            {"values": [], "runs": 0, "failed": 0, "lost_sync": False, "row": r},
        )
        e["runs"] += 1
        e["failed"] += r["status"] != "ok"
        e["lost_sync"] |= bool(r["lost_sync"]) or r["status"] == "diverged"
        v = r.get(metric)
        if r["status"] == "ok" and v is not None and math.isfinite(v):
            e["values"].append(float(v))
    for e in out.values():
        v = np.array(e["values"])
        e["median"] = float(np.median(v)) if v.size else math.nan
        e["min"] = float(v.min()) if v.size else math.nan
        e["max"] = float(v.max()) if v.size else math.nan
        e["status"] = e["row"]["point_status"]
    return out


def _fmt(e: dict[str, Any], spec: str = ".3f") -> str:
    if not math.isfinite(e["median"]):
        return "—"
    if e["runs"] > 1 and e["max"] > e["min"]:
        return f"{e['median']:{spec}} [{e['min']:{spec}}, {e['max']:{spec}}]"
    return f"{e['median']:{spec}}"


def _text(v: Any) -> str:
    return "none" if v is None else str(v).lower() if isinstance(v, bool) else str(v)


def _label(row: dict[str, Any], axes: Sequence[str]) -> str:
    parts = []
    for a in axes:
        v = row.get(a)
        parts.append(f"{a} {v:.4g}" if isinstance(v, float) else f"{a} {_text(v)}")
    return ", ".join(parts)


def summarise(
    rows: Sequence[dict[str, Any]], axes: Sequence[str], pss: Sequence[str], worst: int = 5
) -> dict[str, Any]:
    """The summary (module docstring) as JSON: per stabiliser, the counts, the points below
    each threshold and the ``worst`` worst points."""
    n_points = len({r["index"] for r in rows})
    by_status: dict[str, int] = {}
    for idx in sorted({r["index"] for r in rows}):
        st = next(r["point_status"] for r in rows if r["index"] == idx)
        by_status[st] = by_status.get(st, 0) + 1
    out: dict[str, Any] = {"points": n_points, "point_status": by_status, "stabilisers": {}}
    for p in pss:
        pm = point_metric(rows, p)
        solved = {i: e for i, e in pm.items() if e["status"] in ("ok", "timeout")}
        entry: dict[str, Any] = {
            "points": len(solved),
            "runs": sum(e["runs"] for e in solved.values()),
            "failed_runs": sum(e["failed"] for e in solved.values()),
            "lost_sync_points": sorted(i for i, e in solved.items() if e["lost_sync"]),
            "no_mode_points": sorted(
                i for i, e in solved.items() if not math.isfinite(e["median"])
            ),
        }
        for th in THRESHOLDS:
            below = sorted(
                i for i, e in solved.items() if math.isfinite(e["median"]) and e["median"] < th
            )
            entry[f"below_{th:.2f}"] = below
        ranked = sorted(
            solved.items(),
            key=lambda ie: (
                not (ie[1]["lost_sync"] or ie[1]["failed"]),
                ie[1]["median"] if math.isfinite(ie[1]["median"]) else math.inf,
            ),
        )
        entry["worst"] = [
            {
                "index": i,
                "point": {a: e["row"].get(a) for a in axes},
                "zeta_median": e["median"],
                "zeta_min": e["min"],
                "zeta_max": e["max"],
                "zeta_text": _fmt(e),
                "lost_sync": e["lost_sync"],
                "failed_runs": e["failed"],
                "label": _label(e["row"], axes),
            }
            for i, e in ranked[:worst]
        ]
        out["stabilisers"][p] = entry
    if "apss" in pss:
        out["apss_vs"] = {p: apss_versus(rows, p, axes) for p in pss if p != "apss"}
    return out


RATIO_BOUND = 1.10
"""The APSS within this multiple of a stabiliser's IAE counts as near it (issue 23's bound
against the per-point oracle)."""


def apss_versus(
    rows: Sequence[dict[str, Any]], other: str, axes: Sequence[str] = ()
) -> dict[str, Any]:
    """The APSS's median speed IAE over its seeds against ``other``'s at each point where
    both ran: how many points it is ≤ (``le``) and ≤ :data:`RATIO_BOUND` × (``near``), the
    median and largest ratio, and the points beyond the bound (worst first)."""
    a, o = point_metric(rows, "apss", "iae_domega"), point_metric(rows, other, "iae_domega")
    ratios = {
        i: a[i]["median"] / o[i]["median"]
        for i in a
        if i in o and math.isfinite(a[i]["median"]) and o[i]["median"] > 0.0
    }
    v = np.array(list(ratios.values()))
    beyond = sorted((i for i, r in ratios.items() if r > RATIO_BOUND), key=lambda i: -ratios[i])
    first = {r["index"]: r for r in rows}
    return {
        "points": len(ratios),
        "le": int(np.sum(v <= 1.0)),
        "near": int(np.sum(v <= RATIO_BOUND)),
        "median_ratio": float(np.median(v)) if v.size else math.nan,
        "max_ratio": float(v.max()) if v.size else math.nan,
        "beyond": [
            {"index": i, "ratio": ratios[i], "point": {a: first[i].get(a) for a in axes}}
            for i in beyond
        ],
    }


def _region(rows: Sequence[dict[str, Any]], idx: list[int], axes: Sequence[str]) -> list[str]:
    """The points ``idx`` grouped by the second axis: ``x_E 0.6: P 0.8, 0.9, 1``."""
    if not idx:
        return ["none"]
    first = {r["index"]: r for r in rows}
    if len(axes) < 2:
        return [", ".join(_label(first[i], axes) for i in idx)]
    a, b = axes[0], axes[1]
    groups: dict[Any, list[Any]] = {}
    for i in idx:
        groups.setdefault(first[i][b], []).append(first[i][a])
    lines = []
    for key in sorted(groups, key=lambda v: (v is None, str(v) if not isinstance(v, float) else v)):
        vals = ", ".join(
            f"{v:.4g}" if isinstance(v, float) else str(v) for v in sorted(groups[key])
        )
        kb = f"{key:.4g}" if isinstance(key, float) else str(key)
        lines.append(f"{b} {kb}: {a} {vals}")
    return lines


def summary_markdown(
    summary: dict[str, Any],
    rows: Sequence[dict[str, Any]],
    axes: Sequence[str],
    command: str,
    title: str,
) -> str:
    """The summary as a Markdown page (``summary.md``)."""
    lines = [f"# {title}", "", f"Made by `{command}`.", ""]
    st = ", ".join(f"{k}: {v}" for k, v in sorted(summary["point_status"].items()))
    lines += [f"{summary['points']} operating points ({st}).", ""]
    for sess in summary.get("timing", {}).get("sessions", []):
        lines += [
            f"Computed {sess['utc']}: {sess['points']} points in {sess['compute_wall_s']:.0f} s"
            f" on {sess['workers']} worker(s) ({sess['scheduler']}; cluster start"
            f" {sess['cluster_start_s']:.1f} s).",
            "",
        ]
    lines += [
        "ζ is the least damped mode the runs show (energy ≥ 5 % of a window, every window "
        "after a disturbance); APSS: median [min, max] over the commissioning seeds.",
        "",
    ]
    for p, e in summary["stabilisers"].items():
        lines += [f"## {p}", ""]
        lines += [
            f"{e['points']} points, {e['runs']} runs, {e['failed_runs']} failed; loss of "
            f"synchronism at {len(e['lost_sync_points'])} points; no mode fitted at "
            f"{len(e['no_mode_points'])}.",
            "",
        ]
        for th in THRESHOLDS:
            lines.append(f"ζ < {th:.2f} at:")
            lines += [f"- {s}" for s in _region(rows, e[f"below_{th:.2f}"], axes)]
            lines.append("")
        lines += ["| worst point | ζ | loss of sync | failed runs |", "|---|---|---|---|"]
        lines += [
            f"| {w['label']} | {w['zeta_text']} | {'yes' if w['lost_sync'] else 'no'} "
            f"| {w['failed_runs']} |"
            for w in e["worst"]
        ]
        lines.append("")
    versus = summary.get("apss_vs") or {}
    if versus:
        lines += [
            "## APSS against the others (speed IAE, APSS median over its seeds)",
            "",
            f"| against | points | APSS ≤ | APSS ≤ {RATIO_BOUND:.2f} × | median ratio | largest |",
            "|---|---|---|---|---|---|",
        ]
        for p, v in versus.items():
            n = max(v["points"], 1)
            lines.append(
                f"| {p} | {v['points']} | {v['le']} ({100 * v['le'] / n:.0f} %) "
                f"| {v['near']} ({100 * v['near'] / n:.0f} %) | {v['median_ratio']:.2f} "
                f"| {v['max_ratio']:.2f} |"
            )
        lines.append("")
        for p, v in versus.items():
            if v["beyond"]:
                worst = ", ".join(
                    f"{_label(b['point'], axes)} ({b['ratio']:.2f})" for b in v["beyond"][:5]
                )
                lines += [f"Beyond {RATIO_BOUND:.2f} × {p}: {worst}.", ""]
    return "\n".join(lines)


__all__ = [
    "RATIO_BOUND",
    "THRESHOLDS",
    "TIMING_COLUMNS",
    "apss_versus",
    "columns",
    "point_metric",
    "read_table",
    "summarise",
    "summary_markdown",
    "table_rows",
    "write_table",
]

"""Heatmaps of an envelope sweep: ζ per stabiliser over two axes, APSS − CPSS, and the
APSS's speed IAE against each other stabiliser.

One PNG per map in the output directory: ``zeta_<pss>.png`` (the fitted ζ of the least
damped mode the runs show; APSS: the median over its seeds), ``iae_apss_over_<pss>.png``
(the APSS's median speed IAE over the other's, coloured on a log scale: blue where the APSS
is better; over other axes the cell holds the largest ratio), ``zeta_apss_minus_cpss.png``
(with both in the sweep), and ``zeta_linear_none.png`` / ``zeta_linear_cpss.png`` (the
least damped electromechanical mode of the linearised plant). Over axes other than the two
shown, each cell holds the minimum (the worst case). Cells are annotated with their value;
``LOS``: loss of synchronism in a run; ``n/s``: no power-flow solution; ``err``: a failed
run; ``—``: no mode with 5 % of a window's energy. Contours at ζ = 0.05 and 0.10.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sim_hil.studies.envelope_report import THRESHOLDS, point_metric

LABELS = {"none": "no PSS", "cpss": "CPSS", "apss": "APSS (median over seeds)"}
AXIS_LABELS = {
    "P": "P (pu)",
    "pf": "power factor",
    "Q": "Q (pu)",
    "Vt": "V_t (pu)",
    "x_E": "x_E, both circuits (pu)",
    "r_E": "r_E, both circuits (pu)",
    "governor": "governor",
    "load_scale": "load scale",
    "line_out": "line out",
}


def _sorted_values(rows: Sequence[dict[str, Any]], axis: str) -> list[Any]:
    vals = {r[axis] for r in rows}
    return sorted(vals, key=lambda v: (v is None, v if isinstance(v, int | float) else str(v)))


def _grid(
    rows: Sequence[dict[str, Any]],
    per_point: dict[int, float],
    flags: dict[int, str],
    xa: str,
    ya: str,
    keep_max: bool = False,
) -> tuple[list[Any], list[Any], np.ndarray, list[list[str]]]:
    xs, ys = _sorted_values(rows, xa), _sorted_values(rows, ya)
    Z = np.full((len(ys), len(xs)), math.nan)
    text = [["" for _ in xs] for _ in ys]
    first = {r["index"]: r for r in rows}
    for idx, r in first.items():
        i, j = ys.index(r[ya]), xs.index(r[xa])
        v = per_point.get(idx, math.nan)
        held = Z[i, j]
        if math.isfinite(v) and not (
            math.isfinite(held) and (held >= v if keep_max else held <= v)
        ):
            Z[i, j] = v
        flag = flags.get(idx, "")
        if flag and flag not in text[i][j]:
            text[i][j] = flag if not text[i][j] else f"{text[i][j]} {flag}"
    for i in range(len(ys)):
        for j in range(len(xs)):
            if not text[i][j]:
                text[i][j] = f"{Z[i, j]:.2f}" if math.isfinite(Z[i, j]) else "—"
            elif math.isfinite(Z[i, j]):
                text[i][j] = f"{Z[i, j]:.2f}\n{text[i][j]}"
    return xs, ys, Z, text


def _tick(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) else "none" if v is None else str(v)


def _draw(
    xs: list[Any],
    ys: list[Any],
    Z: np.ndarray,
    text: list[list[str]],
    xa: str,
    ya: str,
    title: str,
    path: Path,
    diverging: bool = False,
    ratio_of: str = "",
) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(max(5.5, 1.6 + 0.8 * len(xs)), max(4.0, 1.4 + 0.55 * len(ys))))
    if ratio_of:  # a ratio: coloured on log2, 1 white, below 1 (the APSS better) blue
        L = np.log2(Z)
        lim = max(float(np.nanmax(np.abs(L))) if np.isfinite(L).any() else 1.0, 0.1)
        cmap = matplotlib.colormaps["RdBu_r"].with_extremes(bad="0.8")
        im = ax.imshow(L, origin="lower", cmap=cmap, vmin=-lim, vmax=lim, aspect="auto")
    elif diverging:
        lim = float(np.nanmax(np.abs(Z))) if np.isfinite(Z).any() else 1.0
        cmap = matplotlib.colormaps["RdBu"].with_extremes(bad="0.8")
        im = ax.imshow(Z, origin="lower", cmap=cmap, vmin=-lim, vmax=lim, aspect="auto")
    else:
        cmap = matplotlib.colormaps["RdYlGn"].with_extremes(bad="0.8")
        im = ax.imshow(Z, origin="lower", cmap=cmap, vmin=-0.1, vmax=0.4, aspect="auto")
        if np.isfinite(Z).sum() >= 4 and min(len(xs), len(ys)) >= 2:
            cs = ax.contour(
                np.ma.masked_invalid(Z), levels=list(THRESHOLDS), colors="k", linewidths=1.0
            )
            ax.clabel(cs, fmt="ζ=%.2f", fontsize=7)
    for i in range(len(ys)):
        for j in range(len(xs)):
            ax.text(j, i, text[i][j], ha="center", va="center", fontsize=6.5)
    ax.set_xticks(range(len(xs)), [_tick(v) for v in xs], fontsize=8)
    ax.set_yticks(range(len(ys)), [_tick(v) for v in ys], fontsize=8)
    ax.set_xlabel(AXIS_LABELS.get(xa, xa))
    ax.set_ylabel(AXIS_LABELS.get(ya, ya))
    ax.set_title(title, fontsize=9)
    label = f"log2 IAE ratio APSS / {ratio_of}" if ratio_of else "Δζ" if diverging else "ζ"
    fig.colorbar(im, ax=ax, label=label)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _flags(pm: dict[int, dict[str, Any]]) -> dict[int, str]:
    out = {}
    for i, e in pm.items():
        if e["status"] == "no_solution":
            out[i] = "n/s"
        elif e["lost_sync"]:
            out[i] = "LOS"
        elif e["failed"]:
            out[i] = "err"
    return out


def plot_heatmaps(
    rows: Sequence[dict[str, Any]],
    axes: tuple[str, str],
    pss: Sequence[str],
    out: Path,
    title: str,
) -> list[Path]:
    """Write the heatmaps of the module docstring; returns their paths."""
    xa, ya = axes
    paths: list[Path] = []

    def heatmap(
        per_point: dict[int, float],
        flags: dict[int, str],
        name: str,
        label: str,
        keep_max: bool = False,
        **style: Any,
    ) -> None:
        xs, ys, Z, text = _grid(rows, per_point, flags, xa, ya, keep_max)
        paths.append(_draw(xs, ys, Z, text, xa, ya, f"{title}: {label}", out / name, **style))

    medians: dict[str, dict[int, float]] = {}
    for p in pss:
        pm = point_metric(rows, p)
        medians[p] = {i: e["median"] for i, e in pm.items()}
        heatmap(medians[p], _flags(pm), f"zeta_{p}.png", f"fitted ζ, {LABELS.get(p, p)}")
    if "apss" in medians and "cpss" in medians:
        diff = {i: medians["apss"][i] - medians["cpss"].get(i, math.nan) for i in medians["apss"]}
        heatmap(diff, {}, "zeta_apss_minus_cpss.png", "ζ APSS − ζ CPSS", diverging=True)
    if "apss" in pss:
        apss_iae = point_metric(rows, "apss", "iae_domega")
        for p in pss:
            if p == "apss":
                continue
            other = point_metric(rows, p, "iae_domega")
            ratio = {
                i: e["median"] / other[i]["median"]
                for i, e in apss_iae.items()
                if i in other and other[i]["median"] > 0.0
            }
            label = LABELS.get(p, p)
            heatmap(
                ratio,
                {**_flags(other), **_flags(apss_iae)},
                f"iae_apss_over_{p}.png",
                f"speed IAE, APSS (median) / {label}",
                keep_max=True,
                ratio_of=label,
            )
    first = {r["index"]: r for r in rows}
    for p in ("none", "cpss"):
        lin = {i: r[f"lin_{p}_zeta"] for i, r in first.items() if r[f"lin_{p}_zeta"] is not None}
        flags = {i: "n/s" for i, r in first.items() if r["point_status"] == "no_solution"}
        heatmap(
            lin,
            flags,
            f"zeta_linear_{p}.png",
            f"linearised ζ, {'no PSS' if p == 'none' else 'CPSS'}",
        )
    return paths


__all__ = ["plot_heatmaps"]

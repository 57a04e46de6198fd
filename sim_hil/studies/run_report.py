"""Tables, JSON and figures for ``pss study run`` (after thesis Figs 4.2-4.16), and the
mode tables of the five-machine and single-machine runs (:func:`mode_summary`,
:func:`print_mode_table`)."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

from sim_hil.studies.modal_fit import FittedMode
from sim_hil.studies.report import make_console
from sim_hil.studies.results import loss_of_synchronism
from sim_hil.studies.runner import PSS_KINDS, RunResult
from sim_hil.studies.runner_mm import ModalRunResult
from sim_hil.studies.smib_modal import SmibRunResult

COLOURS = {
    "none": "0.55",
    "cpss": "tab:blue",
    "pss1a-tuned": "tab:green",
    "pss2b": "tab:purple",
    "apss": "tab:red",
}
LABELS = {
    "none": "no PSS",
    "cpss": "CPSS (thesis PSS1A)",
    "pss1a-tuned": "PSS1A, tuned",
    "pss2b": "PSS2B, tuned",
    "apss": "APSS (FLN + pole shift)",
}


def _fmt(v: float, spec: str) -> str:
    return "—" if not math.isfinite(v) else format(v, spec)


def settled(r: RunResult) -> bool:
    """Δω is within 5 % of its peak at the end of the record (the settling time's band): a
    settling time that reached the end of the run is no settling time."""
    peak = float(np.max(np.abs(r.domega))) if len(r.domega) else 0.0
    return peak == 0.0 or abs(float(r.domega[-1])) <= SETTLING_BAND * peak


SETTLING_BAND = 0.05
"""The band of the settling time, a fraction of the peak |Δω| (``compute_metrics``)."""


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
        ("ζ (log dec.)", "right"),
        ("max |Vs|", "right"),
        ("lost sync", "left"),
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
            "not settled" if not settled(r) else _fmt(m["settling_time_s"], ".2f"),
            _fmt(m["overshoot_pct"], ".0f") + " %",
            _fmt(m["damping_ratio"], ".3f"),
            f"{m['max_abs_u']:.3f}",
            ", ".join(f"{u} at {t:.2f} s" for u, t in loss_of_synchronism(r).items()) or "—",
            f"{r.wall_s:.2f}",
        )
    con.print(table)


def print_tunings(results: Sequence[RunResult], console: Console | None = None) -> None:
    """The settings of every tuned fixed stabiliser in ``results``, one line per unit and
    operating point (the same tuning printed once)."""
    seen: set[str] = set()
    lines = []
    for r in results:
        for t in r.tunings:
            p = t["params"]
            key = repr((t["kind"], t["unit"], t["tuned_at"]))
            if key in seen:
                continue
            seen.add(key)
            ll = "  ".join(
                f"{a}/{b} {p[a]:.3f}/{p[b]:.3f}"
                for a, b in (("T1", "T2"), ("T3", "T4"), ("T10", "T11"))
                if a in p and p[b] > 0
            )
            gain = f"KS1 {p['KS1']:.4g}" if t["kind"] == "pss2b" else f"KS {p['KS']:.4g}"
            inst = t["instability_gain"]
            lm = t.get("local_mode") or {}
            lines.append(
                f"  {t['kind']} on {t['unit']} ({t['pss_input']}) tuned at {t['tuned_at']}:"
                f" {gain} [{t['gain_rule']}; {t['gain_pu_per_pu']:.3g} pu/pu at the local mode;"
                f" K_inst {'—' if inst is None else f'{inst:.4g}'}]  {ll}"
                f"  phase error ≤ {t['max_phase_error_deg']:.1f}°"
                + (
                    f"  local mode {lm['freq_hz']:.2f} Hz ζ {lm['damping_ratio']:.3f}"
                    if lm
                    else ""
                )
            )
    if lines:
        con = console or make_console()
        con.print("tuned fixed stabilisers (docs/studies.md, \"Fixed stabilisers\"):")
        for line in lines:
            con.print(line, markup=False, highlight=False)


def plot_scenario(results: Sequence[RunResult], out_dir: str | Path) -> Path:
    """Δω, δ, Vs and V_t of one scenario, one line per stabiliser; returns the PNG path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    name = results[0].scenario
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if all(r.all_domega for r in results):  # five machines: one row per machine
        from sim_hil.studies.mm_plots import plot_multimachine

        return plot_multimachine(results, out / f"{name}.png", COLOURS, LABELS)
    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    panels = (
        ("domega", "speed deviation Δω (pu)"),
        ("delta", "rotor angle δ (rad)"),
        ("vs", "stabilising signal Vs (pu)"),
        ("vt", "terminal voltage V_t (pu)"),
    )
    # rows that are not one of the three stabilisers (e.g. "apss (HIL)" and "apss
    # (lock-step)" from pss hil) get distinct colours and styles, so both stay visible
    others = itertools.cycle(("tab:red", "k", "tab:green", "tab:purple", "tab:orange"))
    styles = itertools.cycle(("-", "--", "-.", ":"))
    look = {
        r.pss: (COLOURS[r.pss], "-") if r.pss in COLOURS else (next(others), next(styles))
        for r in results
    }
    for ax, (attr, label) in zip(axes, panels, strict=True):
        for r in results:
            colour, style = look[r.pss]
            ax.plot(
                r.t,
                getattr(r, attr),
                color=colour,
                ls=style,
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


DAMPING_MARGIN = 0.02
"""A stabiliser damps a mode when its fitted ζ beats the reference by this much (absolute):
twice the estimator's tolerance on noisy synthetic data (0.01, :mod:`.modal_fit`)."""
OTHERS_SHOWN = 0.05
"""The table lists new modes (matching no linearised mode) from this energy share up."""
SPREAD_POOR = 0.3
"""A merged mode whose single-sinusoid misfit exceeds this is marked ``~`` (the window
shows a drifting frequency or damping, not one linear mode)."""


def _zeta(mode: FittedMode | None) -> float | None:
    return None if mode is None else mode.damping_ratio


def _verdict(diffs: list[tuple[float, bool] | None], present_without: bool) -> str:
    """Verdict over the windows from (ζ_pss − ζ_ref, drifting fit) per window (None: not
    excited with the stabiliser); a verdict resting on a drifting fit ends in ``~``."""
    seen = [d for d in diffs if d is not None]
    if not seen:
        return "not seen" if present_without else "not excited"
    up = [poor for d, poor in seen if d >= DAMPING_MARGIN]
    down = [poor for d, poor in seen if d <= -DAMPING_MARGIN]
    if up and down:
        return "mixed"
    if down:
        return "less damped" + (" ~" if all(down) else "")
    if up:
        return "damps" + (" ~" if all(up) else "")
    return "no change"


def mode_summary(results: Sequence[RunResult]) -> list[dict[str, Any]]:
    """Per scenario and reference mode: ζ (and f) per window and stabiliser, verdicts.

    Five-machine and single-machine runs alike (``system`` names which); each window row
    holds ``window_s``, per stabiliser its ζ, ``<pss>_freq_hz`` and ``<pss>_spread``
    (``None`` when the mode is not excited).

    The reference of a window is ζ fitted without stabiliser in that window, or the
    linearised ζ when the mode is not excited there; a stabiliser ``damps`` a mode when its
    ζ is above the reference by :data:`DAMPING_MARGIN` in a window and below it in none,
    ``less damped`` the other way round, ``mixed`` when both happen, ``no change``
    otherwise (a trailing ``~``: every window behind the verdict has a drifting fit,
    spread > :data:`SPREAD_POOR`); ``not excited`` when the mode appears in no window of
    either run, ``not seen`` when it appears only without the stabiliser.
    """
    by_sc: dict[str, dict[str, ModalRunResult]] = {}
    for r in results:
        if isinstance(r, ModalRunResult):
            by_sc.setdefault(r.scenario, {})[r.pss] = r
    out: list[dict[str, Any]] = []
    for sc, runs in by_sc.items():
        any_run = next(iter(runs.values()))
        system = "smib" if isinstance(any_run, SmibRunResult) else "five-machine"
        n_win = max(len(r.modal) for r in runs.values())
        for lm in any_run.references:
            name = lm.ref.name
            windows = []
            for k in range(n_win):
                row: dict[str, Any] = {}
                for pss, r in runs.items():
                    w = r.modal[k] if k < len(r.modal) else None
                    fm = w.matched.get(name) if w else None
                    row["window_s"] = list(w.window_s) if w else row.get("window_s")
                    row[pss] = _zeta(fm)
                    row[f"{pss}_freq_hz"] = None if fm is None else fm.freq_hz
                    row[f"{pss}_spread"] = None if fm is None else fm.spread
                windows.append(row)
            verdicts = {}
            for pss in runs:
                if pss == "none":
                    continue
                diffs: list[tuple[float, bool] | None] = []
                for row in windows:
                    z = row.get(pss)
                    ref = row.get("none")
                    ref = lm.damping_ratio if ref is None else ref
                    poor = (row.get(f"{pss}_spread") or 0.0) > SPREAD_POOR
                    diffs.append(None if z is None else (z - ref, poor))
                without = any(row.get("none") is not None for row in windows)
                verdicts[pss] = _verdict(diffs, without)
            out.append(
                {
                    "scenario": sc,
                    "system": system,
                    "mode": name,
                    "freq_hz": lm.ref.freq_hz,
                    "damping_ratio_linear": lm.damping_ratio,
                    "kind": lm.kind,
                    "participation": lm.participation,
                    "windows": windows,
                    "verdict": verdicts,
                    "margin": DAMPING_MARGIN,
                }
            )
        for pss, r in runs.items():
            for k, w in enumerate(r.modal):
                for o in w.others:
                    out.append(
                        {
                            "scenario": sc,
                            "system": system,
                            "mode": None,
                            "pss": pss,
                            "window": k,
                            "window_s": list(w.window_s),
                            "freq_hz": o.freq_hz,
                            "damping_ratio": o.damping_ratio,
                            "energy_share": o.energy_share,
                            "spread": o.spread,
                            "machines": [u for u, v in o.shape.items() if abs(v) >= 0.5],
                        }
                    )
    return out


def _cell(z: float | None, spread: float | None) -> str:
    if z is None:
        return "—"
    mark = "~" if spread is not None and spread > SPREAD_POOR else ""
    return f"{mark}{z:.3f}"


def _verdict_cell(v: str) -> str:
    colour = {"damps": "green", "less damped": "red", "mixed": "yellow"}.get(v.rstrip(" ~"))
    return f"[{colour}]{v}[/{colour}]" if colour else v


def _print_mm_modes(summary: list[dict[str, Any]], kinds: list[str], con: Console) -> None:
    table = Table(
        title="five-machine modes (matrix pencil fit of the relative speeds; "
        "ζ per window: after the disturbance · after the return; ~: drifting fit)",
        header_style="bold",
    )
    table.add_column("scenario", no_wrap=True)
    table.add_column("mode (linearised, no PSS)", no_wrap=True)
    table.add_column("ζ lin", justify="right")
    for k in kinds:
        table.add_column(f"ζ fit {k}", justify="right")
    judged = [k for k in kinds if k != "none"]
    for k in judged:
        table.add_column(k.upper(), justify="left")
    for s in summary:
        cells = [
            " · ".join(_cell(w.get(k), w.get(f"{k}_spread")) for w in s["windows"]) for k in kinds
        ]
        verdicts = [_verdict_cell(s["verdict"].get(k, "")) for k in judged]
        table.add_row(
            s["scenario"], s["mode"], f"{s['damping_ratio_linear']:.3f}", *cells, *verdicts
        )
    con.print(table)


def _print_smib_modes(summary: list[dict[str, Any]], kinds: list[str], con: Console) -> None:
    """One row per scenario × (linearised mode, stabilisers): f and ζ per window."""
    n_win = max(len(s["windows"]) for s in summary)
    heads = ["after the disturbance", "after the return"]
    table = Table(
        title="single-machine modes (matrix pencil fit of Δω; ~: drifting fit)",
        header_style="bold",
    )
    table.add_column("scenario", no_wrap=True)
    table.add_column("run", no_wrap=True)
    for j in range(n_win):
        head = heads[j] if j < len(heads) else f"window {j + 1}"
        table.add_column(f"f (Hz), {head}", justify="right")
        table.add_column("ζ fit", justify="right")
    table.add_column("verdict", justify="left")
    for s in summary:
        lin = [f"{s['freq_hz']:.3f}", f"{s['damping_ratio_linear']:.3f}"]
        table.add_row(s["scenario"], "linearised, no PSS", *lin, *[""] * (2 * n_win - 2), "")
        for k in kinds:
            cells: list[str] = []
            for w in s["windows"]:
                f = w.get(f"{k}_freq_hz")
                cells += ["—" if f is None else f"{f:.3f}", _cell(w.get(k), w.get(f"{k}_spread"))]
            cells += [""] * (2 * n_win - len(cells))
            table.add_row("", k, *cells, _verdict_cell(s["verdict"].get(k, "")))
    con.print(table)


def print_mode_table(results: Sequence[RunResult], console: Console | None = None) -> None:
    """The modes of the five-machine runs (ζ per window, after the disturbance · after the
    return, for each stabiliser, and each stabiliser's verdict) and of the single-machine
    runs (f and ζ per window); then the new modes (no linearised mode matches) with at
    least :data:`OTHERS_SHOWN` of a window's energy. Prints nothing without such results."""
    summary = mode_summary(results)
    if not summary:
        return
    con = console or make_console()
    kinds = [k for k in PSS_KINDS if any(r.pss == k for r in results)]
    for system, printer in (("five-machine", _print_mm_modes), ("smib", _print_smib_modes)):
        rows = [s for s in summary if s["system"] == system and s["mode"] is not None]
        if rows:
            printer(rows, kinds, con)
    others = [s for s in summary if s["mode"] is None and s["energy_share"] >= OTHERS_SHOWN]
    if others:
        ot = Table(
            title=f"modes matching no linearised mode (energy ≥ {100 * OTHERS_SHOWN:.0f} %;"
            " the JSON lists all ≥ 1 %)",
            header_style="bold",
        )
        for col in ("scenario", "pss", "window", "f (Hz)", "ζ fit", "energy", "machines"):
            ot.add_column(col, justify="left" if col in ("scenario", "pss") else "right")
        for s in others:
            ot.add_row(
                s["scenario"],
                s["pss"],
                str(s["window"]),
                f"{s['freq_hz']:.3f}",
                _cell(s["damping_ratio"], s["spread"]),
                f"{100 * s['energy_share']:.0f} %",
                " ".join(s["machines"]),
            )
        con.print(ot)


def study_json(results: Sequence[RunResult]) -> dict[str, Any]:
    """The JSON of ``pss study run``: ``{"runs": [...]}``, plus ``"mode_summary"`` when
    five-machine or single-machine runs are present (docs/studies.md, study JSON)."""
    out: dict[str, Any] = {"runs": [r.as_json() for r in results]}
    summary = mode_summary(results)
    if summary:
        out["mode_summary"] = summary
    return out

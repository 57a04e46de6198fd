"""Study results over commissioning seeds: median [min, max] per scenario (``--seeds N``).

An APSS closed loop depends on its commissioned model, hence on the commissioning seed (the
torque noise and the PRBS dither of :func:`sim_hil.studies.runner.commission_lockstep`).
``pss study run --seeds N`` runs the APSS with the scenario's seed + 0 … N−1; no PSS and the
CPSS do not depend on the seed and run once. Per scenario this module reports, over the
seeds:

``apss_vs_none``, ``apss_vs_cpss``
    speed IAE (``iae_domega``) of the APSS run divided by that of the no-PSS (CPSS) run.
``swing_vs_none``
    the same ratio of ``iae_swing``: the part of the IAE that is swing, not the rotor's move
    to its new angle (:func:`sim_hil.studies.runner.swing_iae`); where the speed drifts
    without changing sign (the voltage-reference step) it tells damping apart from the
    angle move that dominates ``iae_domega``. ``cpss_swing_vs_none`` the CPSS's.
``chatter_vs_cpss``
    per seed the largest, over the units under study, of the APSS's ``d2`` (mean |Δ²Vs|)
    divided by the CPSS's on the same unit in the CPSS run (``inf`` if the CPSS's is 0).
``apss_max_abs_u``
    max |Vs| of the APSS run, pu.
``apss_vs_<fixed>``, ``<fixed>_vs_none``
    for each tuned fixed stabiliser run beside it (``pss1a-tuned``, ``pss2b``, the oracles
    ``oracle-pss1a``, ``oracle-pss2b``): the APSS's
    speed IAE divided by the fixed stabiliser's, and the fixed stabiliser's own ratio to no
    PSS (one run, a number).
``apss_lost_sync``
    how many of the APSS seeds lost synchronism (any machine past 180°:
    :func:`sim_hil.studies.results.loss_of_synchronism`), and ``lost_sync`` per stabiliser
    run once (``{"none": 0, "cpss": 1, …}``).

Each ratio as ``{"median", "min", "max", "values"}``.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from typing import Any

from rich.console import Console
from rich.table import Table

from sim_hil.studies.oracle import ORACLE_KINDS
from sim_hil.studies.report import make_console
from sim_hil.studies.results import loss_of_synchronism
from sim_hil.studies.runner import RunResult, unit_chatter
from sim_hil.studies.stabilisers import FIXED_KINDS


def spread(values: Sequence[float]) -> dict[str, Any]:
    """``{"median", "min", "max", "values"}`` of ``values`` (non-empty)."""
    vals = [float(v) for v in values]
    return {
        "median": statistics.median(vals),
        "min": min(vals),
        "max": max(vals),
        "values": vals,
    }


def fmt_spread(s: dict[str, Any], spec: str = ".3f") -> str:
    """``median [min, max]`` (the median alone for one value)."""
    if len(s["values"]) == 1:
        return format(s["median"], spec)
    return f"{s['median']:{spec}} [{s['min']:{spec}}, {s['max']:{spec}}]"


def _ratio(num: float, den: float) -> float:
    return num / den if den > 0 else (math.inf if num > 0 else 1.0)


def seed_summary(results: Sequence[RunResult]) -> list[dict[str, Any]]:
    """One entry per scenario with APSS runs (module docstring); runs of one scenario must
    include its ``none`` run, and its ``cpss`` run for the CPSS ratios."""
    out: list[dict[str, Any]] = []
    names = list(dict.fromkeys(r.scenario for r in results))
    for name in names:
        runs = [r for r in results if r.scenario == name]
        apss = [r for r in runs if r.pss == "apss"]
        none = next((r for r in runs if r.pss == "none"), None)
        cpss = next((r for r in runs if r.pss == "cpss"), None)
        if not apss or none is None:
            continue
        entry: dict[str, Any] = {
            "scenario": name,
            "seeds": [r.seed for r in apss],
            "iae_none": none.metrics["iae_domega"],
            "apss_vs_none": spread(
                [_ratio(r.metrics["iae_domega"], none.metrics["iae_domega"]) for r in apss]
            ),
            "apss_max_abs_u": spread([r.metrics["max_abs_u"] for r in apss]),
        }
        if "iae_swing" in none.metrics:
            sw0 = none.metrics["iae_swing"]
            entry["swing_vs_none"] = spread([_ratio(r.metrics["iae_swing"], sw0) for r in apss])
        if cpss is not None:
            entry["cpss_vs_none"] = _ratio(cpss.metrics["iae_domega"], none.metrics["iae_domega"])
            if "swing_vs_none" in entry:
                entry["cpss_swing_vs_none"] = _ratio(
                    cpss.metrics["iae_swing"], none.metrics["iae_swing"]
                )
            entry["apss_vs_cpss"] = spread(
                [_ratio(r.metrics["iae_domega"], cpss.metrics["iae_domega"]) for r in apss]
            )
            c_d2 = unit_chatter(cpss.unit_vs)
            ratios = []
            for r in apss:
                a_d2 = unit_chatter(r.unit_vs)
                ratios.append(max(_ratio(a_d2[u], c_d2.get(u, 0.0)) for u in a_d2))
            entry["chatter_vs_cpss"] = spread(ratios)
        for kind in (*FIXED_KINDS, *ORACLE_KINDS):
            fixed = next((r for r in runs if r.pss == kind), None)
            if fixed is None:
                continue
            ref = fixed.metrics["iae_domega"]
            entry[f"{kind}_vs_none"] = _ratio(ref, none.metrics["iae_domega"])
            entry[f"apss_vs_{kind}"] = spread([_ratio(r.metrics["iae_domega"], ref) for r in apss])
        entry["apss_lost_sync"] = sum(1 for r in apss if loss_of_synchronism(r))
        once = {r.pss: r for r in runs if r.pss != "apss"}
        entry["lost_sync"] = {k: int(bool(loss_of_synchronism(r))) for k, r in once.items()}
        out.append(entry)
    return out


def _swing_cell(e: dict[str, Any]) -> str:
    if "swing_vs_none" not in e:
        return "—"
    cell = fmt_spread(e["swing_vs_none"])
    return cell + (f" ({e['cpss_swing_vs_none']:.3f})" if "cpss_swing_vs_none" in e else "")


def print_seed_table(summary: Sequence[dict[str, Any]], console: Console | None = None) -> None:
    """The seed summary as a table: median [min, max] over the commissioning seeds."""
    if not summary:
        return
    con = console or make_console()
    n = max(len(e["seeds"]) for e in summary)
    table = Table(
        title=f"APSS over {n} commissioning seed(s): median \\[min, max]", header_style="bold"
    )
    fixed = [k for k in (*FIXED_KINDS, *ORACLE_KINDS) if any(f"apss_vs_{k}" in e for e in summary)]
    cols = [
        "scenario",
        "CPSS / none",
        *[f"{k} / none" for k in fixed],
        "APSS / none (IAE Δω)",
        "APSS / CPSS",
        *[f"APSS / {k}" for k in fixed],
        "swing IAE APSS / none (CPSS)",
        "chatter APSS / CPSS",
        "max |Vs| APSS",
        "lost sync (APSS seeds; others)",
    ]
    for col in cols:
        table.add_column(col, justify="left" if col == "scenario" else "right")
    for e in summary:
        others = ", ".join(k for k, v in e.get("lost_sync", {}).items() if v) or "—"
        table.add_row(
            e["scenario"],
            f"{e['cpss_vs_none']:.3f}" if "cpss_vs_none" in e else "—",
            *[f"{e[f'{k}_vs_none']:.3f}" if f"{k}_vs_none" in e else "—" for k in fixed],
            fmt_spread(e["apss_vs_none"]),
            fmt_spread(e["apss_vs_cpss"]) if "apss_vs_cpss" in e else "—",
            *[fmt_spread(e[f"apss_vs_{k}"]) if f"apss_vs_{k}" in e else "—" for k in fixed],
            _swing_cell(e),
            fmt_spread(e["chatter_vs_cpss"], ".1f") if "chatter_vs_cpss" in e else "—",
            fmt_spread(e["apss_max_abs_u"]),
            f"{e.get('apss_lost_sync', 0)}/{len(e['seeds'])}; {others}",
        )
    con.print(table)


__all__ = ["fmt_spread", "print_seed_table", "seed_summary", "spread"]

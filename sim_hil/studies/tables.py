"""The measuring-stick tables of docs/library-results.md, from the JSON of ``pss study run``.

Usage::

    pss study run mm-library --pss none,cpss,pss1a-tuned,pss2b,oracle-pss1a,oracle-pss2b,apss \\
        --seeds 5 --json lib.json
    pss study run all --pss <the same> --seeds 5 --json all.json
    python -m sim_hil.studies.tables all.json lib.json > docs/library-results.md

Each JSON file is one table of cases (its ``seed_summary``: the APSS over its seeds against
each stabiliser that ran once); a file whose cases are the library's
(``mm-lib-<disturbance>-on-<layout>``) also gets the per-layout summary. Every number is a
ratio of speed IAEs (``iae_domega``); the APSS is given as median [min, max] over its seeds.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from firmware_py.errors import ConfigError
from sim_hil.studies.seeds import fmt_spread

FIXED = ("cpss", "pss1a-tuned", "pss2b", "oracle-pss1a", "oracle-pss2b")
"""The stabilisers that run once per case, in the tables' column order."""
LABEL = {
    "cpss": "CPSS",
    "pss1a-tuned": "PSS1A-tuned",
    "pss2b": "PSS2B",
    "oracle-pss1a": "oracle PSS1A",
    "oracle-pss2b": "oracle PSS2B",
}
LAYOUTS = ("g3", "g3-fixed", "g1-g3", "all")
LIBRARY_PREFIX = "mm-lib-"


def load_summary(path: str | Path) -> list[dict[str, Any]]:
    """The ``seed_summary`` of a ``pss study run --json`` file (ConfigError naming the file
    if it is not one: unreadable, not JSON, or run without ``--seeds`` and the APSS)."""
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise ConfigError(str(path), f"not a readable study JSON file: {exc}") from exc
    rows = data.get("seed_summary") if isinstance(data, dict) else None
    if not isinstance(rows, list) or not rows:
        raise ConfigError(
            str(path), "has no seed_summary: run pss study run with --pss ...,apss and --seeds N"
        )
    for r in rows:
        if not (isinstance(r, dict) and {"scenario", "seeds", "apss_vs_none"} <= r.keys()):
            raise ConfigError(str(path), f"a seed_summary row without the APSS's ratios: {r!r:.80}")
    return rows


def kinds_of(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The fixed stabilisers present in every row, in :data:`FIXED` order."""
    return [k for k in FIXED if all(f"{k}_vs_none" in r for r in rows)]


def _lost(row: Mapping[str, Any]) -> str:
    n = len(row["seeds"])
    others = [k for k, v in row.get("lost_sync", {}).items() if v]
    return f"{row['apss_lost_sync']}/{n}; {', '.join(others) if others else '—'}"


def case_table(rows: Sequence[Mapping[str, Any]], strip: str = "") -> str:
    """One line per case: each fixed stabiliser / none, the APSS / none and / each of them,
    and who lost synchronism (APSS seeds; the others by name)."""
    kinds = kinds_of(rows)
    head = [f"{LABEL[k]} / none" for k in kinds] + ["APSS / none"]
    head += [f"APSS / {LABEL[k]}" for k in kinds if k != "cpss"]
    head.append("lost sync: APSS seeds; others")
    out = ["| case | " + " | ".join(head) + " |", "|---" * (len(head) + 1) + "|"]
    for r in rows:
        name = r["scenario"].removeprefix(strip)
        cells = [f"{r[f'{k}_vs_none']:.2f}" for k in kinds] + [fmt_spread(r["apss_vs_none"], ".2f")]
        cells += [fmt_spread(r[f"apss_vs_{k}"], ".2f") for k in kinds if k != "cpss"]
        cells.append(_lost(r))
        out.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(out)


def layout_of(scenario: str) -> str | None:
    """The layout of a library case (``mm-lib-…-on-<layout>``), None for other cases."""
    if not scenario.startswith(LIBRARY_PREFIX) or "-on-" not in scenario:
        return None
    return scenario.rsplit("-on-", 1)[1]


def layout_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """Per layout: how many cases the APSS's median is ≤ each stabiliser, how many have a
    seed worse than none or beyond 1.10 × none, the median over cases of the APSS's medians,
    and the runs that lost synchronism (APSS over all its seeds; the others once per case)."""
    kinds = kinds_of(rows)
    vs = ["none", *kinds]
    head = ["layout", "cases"] + [f"APSS ≤ {LABEL.get(k, k)}" for k in vs]
    head += ["a seed > none", "a seed > 1.10 × none", "median of the medians: APSS / none"]
    head += ["runs lost sync: APSS (of) / " + " / ".join(["none", *(LABEL[k] for k in kinds)])]
    out = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    groups: dict[str, list[Mapping[str, Any]]] = {}
    for r in rows:
        lay = layout_of(r["scenario"])
        if lay is not None:
            groups.setdefault(lay, []).append(r)
    order = [g for g in LAYOUTS if g in groups] + sorted(set(groups) - set(LAYOUTS))
    for lay in order:
        g = groups[lay]
        cells = [lay, str(len(g))]
        cells += [str(sum(r[f"apss_vs_{k}"]["median"] <= 1.0 for r in g)) for k in vs]
        cells.append(str(sum(r["apss_vs_none"]["max"] > 1.0 for r in g)))
        cells.append(str(sum(r["apss_vs_none"]["max"] > 1.10 for r in g)))
        cells.append(f"{statistics.median(r['apss_vs_none']['median'] for r in g):.2f}")
        runs = sum(len(r["seeds"]) for r in g)
        lost = [f"{sum(r['apss_lost_sync'] for r in g)} ({runs})"]
        lost += [str(sum(r.get("lost_sync", {}).get(k, 0) for r in g)) for k in ["none", *kinds]]
        cells.append(" / ".join(lost))
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


def markdown(paths: Sequence[str | Path]) -> str:
    """The tables of all ``paths``, each under a heading (the library's with its layouts)."""
    parts = []
    for path in paths:
        rows = load_summary(path)
        if all(layout_of(r["scenario"]) for r in rows):
            parts.append("## Library, per layout\n\n" + layout_table(rows))
            parts.append(
                "## Library, every case\n\nNames without the `mm-lib-` prefix: "
                "`<disturbance>-on-<layout>`.\n\n" + case_table(rows, LIBRARY_PREFIX)
            )
        else:
            parts.append(f"## {Path(path).name}\n\n" + case_table(rows))
    return "\n\n".join(parts) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m sim_hil.studies.tables",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    ap.add_argument("json", nargs="+", help="JSON files written by pss study run --json")
    args = ap.parse_args(argv)
    try:
        sys.stdout.write(markdown(args.json))
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Delay on the measurement path in real ``pss hil`` runs: IAE and time to detection.

Issue 11's acceptance: with ``bus_delay`` of 1, 2 and 4 controller periods on
smib-normal-load, the APSS's speed IAE is never worse than no PSS, and the delay is
reported within 10 periods of its onset. Each run is a real HIL run (plant and controller as
processes on the embedded transport) of smib-normal-load with one ``bus_delay`` event from
``--onset`` to the end, per commissioning seed; the controller's loop-delay guard runs as
configured (``--variant``):

``zero``  the default (``loop_delay.action: zero``: FAILSAFE, Vs 0, identifier frozen);
``cpss``  ``loop_delay.action: cpss`` (DEGRADED, the CPSS output);
``off``   ``loop_delay.enabled: false``: the behaviour before the guard existed.

Per run: the HIL IAE of Δω (from the plant's capture), its ratio to the lock-step no-PSS run
of the same scenario, and the time from the onset to the controller's ``loop_delay`` event
(monotonic clock in both processes), in periods. Results go to ``--json``; the summary table
gives median [min, max] over the seeds.

Usage::

    .venv/bin/python benchmarks/loop_delay_hil.py --delays 0 1 2 4 --seeds 0 1 2 3 4 \\
        --variant zero --json out/loop_delay_zero.json

The controllers' service configuration is written by ``pss hil``; this script adds the
``loop_delay:`` section to it (by wrapping the YAML dump of ``sim_hil.hil.orchestrate``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

import sim_hil.hil.orchestrate as orchestrate
from sim_hil.scenarios import NAMED, load_scenario_file
from sim_hil.studies.runner import run_smib

PERIOD_S = 0.05


class _YamlWithLoopDelay:
    """Stands in for the ``yaml`` module inside orchestrate: adds ``loop_delay``."""

    def __init__(self, section: dict[str, Any] | None) -> None:
        self.section = section

    def safe_dump(self, data: Any, *args: Any, **kwargs: Any) -> str:
        if self.section is not None and isinstance(data, dict) and "unit" in data:
            data = {**data, "loop_delay": dict(self.section)}
        return str(yaml.safe_dump(data, *args, **kwargs))


VARIANTS: dict[str, dict[str, Any] | None] = {
    "zero": None,
    "cpss": {"action": "cpss"},
    "off": {"enabled": False},
}


def _scenario_file(
    work: Path, delay_periods: int, onset: float, seed: int, duration: float | None
) -> Path:
    base = NAMED["smib-normal-load"]
    events: list[dict[str, Any]] = [{"t": e.t, "kind": e.kind, **e.params} for e in base.events]
    if delay_periods:
        events.append(
            {
                "t": onset,
                "kind": "bus_delay",
                "delay_s": delay_periods * PERIOD_S,
                "duration": base.duration_s - onset if duration is None else duration,
            }
        )
    data = {
        "name": f"smib-normal-load-delay{delay_periods}",
        "system": "smib",
        "operating_point": dict(base.operating_point),
        "duration_s": base.duration_s,
        "seed": seed,
        "events": sorted(events, key=lambda e: float(e["t"])),
    }
    path = work / f"delay{delay_periods}-seed{seed}.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def one_run(
    delay: int, seed: int, onset: float, variant: str, work: Path, duration: float | None = None
) -> dict[str, Any]:
    path = _scenario_file(work, delay, onset, seed, duration)
    sc = load_scenario_file(path)
    setattr(orchestrate, "yaml", _YamlWithLoopDelay(VARIANTS[variant]))  # noqa: B010
    try:
        run = orchestrate.run_hil(
            sc,
            workdir=work / f"run-d{delay}-s{seed}-{variant}",
            lockstep=False,
            scenario_arg=str(path),
        )
    finally:
        setattr(orchestrate, "yaml", yaml)  # noqa: B010
    rep = run.controller_reports.get("G1", {})
    with np.load(run.workdir / "plant.npz") as z:
        t, wall, mode = z["t"], z["wall"], z["G1.cmd_mode"]
        vs = z["G1.vs_applied"]
    onset_wall = float(np.interp(onset, t, wall))
    events = rep.get("events", [])
    trips = [e for e in events if e["event"] == "loop_delay" and e["exceeded"]]
    detect = (trips[0]["t_ns"] / 1e9 - onset_wall) / PERIOD_S if trips and delay else None
    after = t >= onset
    recover = None
    if duration is not None and delay:
        back = np.nonzero((t >= onset + duration) & (mode == 2))[0]
        recover = round((float(t[back[0]]) - onset - duration) / PERIOD_S, 2) if back.size else -1
    return {
        "delay_periods": delay,
        "seed": seed,
        "variant": variant,
        "iae": run.result.metrics["iae_domega"],
        "max_abs_vs": float(np.max(np.abs(vs))),
        "detect_periods": None if detect is None else round(detect, 2),
        "recover_periods": recover,
        "loop_delay": rep.get("loop_delay"),
        "failsafe_share_after_onset": float(np.mean(mode[after] == 3)),
        "apss_share_after_onset": float(np.mean(mode[after] == 2)),
        "counters": {k: v for k, v in rep.get("counters", {}).items() if v},
        "plant_max_late_ms": run.plant_stats.get("max_late_ms"),
        "events": [e["event"] for e in events],
    }


def _fmt(xs: list[float]) -> str:
    if not xs:
        return "—"
    return f"{statistics.median(xs):.3g} [{min(xs):.3g}, {max(xs):.3g}]"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--delays", type=int, nargs="+", default=[0, 1, 2, 4])
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    p.add_argument("--variant", choices=sorted(VARIANTS), default="zero")
    p.add_argument("--onset", type=float, default=0.5, help="bus_delay start, scenario s")
    p.add_argument(
        "--duration", type=float, help="bus_delay length, s (default: to the end of the run)"
    )
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)
    none = run_smib(NAMED["smib-normal-load"], "none").metrics["iae_domega"]
    work = Path(tempfile.mkdtemp(prefix="pss-loopdelay-"))
    rows: list[dict[str, Any]] = []
    for delay in args.delays:
        for seed in args.seeds:
            t0 = time.monotonic()
            r = one_run(delay, seed, args.onset, args.variant, work, args.duration)
            r["iae_vs_none"] = r["iae"] / none
            rows.append(r)
            print(
                f"delay {delay} seed {seed} {args.variant}: IAE/none {r['iae_vs_none']:.3f} "
                f"detect {r['detect_periods']} periods, APSS again {r['recover_periods']} "
                f"periods after its end, plant late {r['plant_max_late_ms']} ms "
                f"({time.monotonic() - t0:.0f} s)",
                file=sys.stderr,
                flush=True,
            )
            if args.json:
                args.json.parent.mkdir(parents=True, exist_ok=True)
                args.json.write_text(
                    json.dumps({"iae_none": none, "runs": rows}, indent=2), encoding="utf-8"
                )
    print(f"no PSS (lock-step): IAE {none:.4g} pu·s; variant {args.variant}; files in {work}")
    print("| bus_delay | IAE / no PSS | detected after (periods) | FAILSAFE share after onset |")
    print("|---|---|---|---|")
    for delay in args.delays:
        rs = [r for r in rows if r["delay_periods"] == delay]
        det = [r["detect_periods"] for r in rs if r["detect_periods"] is not None]
        print(
            f"| {delay} | {_fmt([r['iae_vs_none'] for r in rs])} | {_fmt(det)}"
            f" ({len(det)}/{len(rs)}) | {_fmt([r['failsafe_share_after_onset'] for r in rs])} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())

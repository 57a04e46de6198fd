"""Post-processing of a five-machine study run against its length: share and growth, one run.

Runs ``mm-g3-step`` with the CPSS for 20, 40 and 80 s of simulated time and times, apart,
the lock-step run (``RunResult.wall_s``) and everything after it in
:func:`~sim_hil.studies.runner_mm.run_multimachine` (metrics, modal fits, chatter: the
post-processing). The post-processing is timed twice per length, with the pencil cap
(:data:`~sim_hil.studies.modal_fit.PENCIL_SPAN_S`, the code as it is) and without it
(L = N/2, the code before), interleaved. Growth is the 80 s figure over the 20 s one (4 for
linear growth); the share is post-processing over the whole run.

Usage::

    .venv/bin/python benchmarks/postprocess_growth.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import time

import sim_hil.studies.modal_fit as mf
from sim_hil.scenarios import NAMED
from sim_hil.studies.runner_mm import run_multimachine

LENGTHS = (20.0, 40.0, 80.0)


def timed(duration: float, capped: bool) -> tuple[float, float]:
    """(lock-step wall, post-processing wall) of one run, s."""
    sc = dataclasses.replace(NAMED["mm-g3-step"], duration_s=duration)
    saved = mf.PENCIL_SPAN_S
    mf.PENCIL_SPAN_S = saved if capped else 1e9
    try:
        t0 = time.perf_counter()
        res = run_multimachine(sc, "cpss")
        total = time.perf_counter() - t0
    finally:
        mf.PENCIL_SPAN_S = saved
    return res.wall_s, total - res.wall_s


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--repeat", type=int, default=3, help="best of N per cell (default 3)")
    args = ap.parse_args()
    print(f"python {platform.python_version()}, load average {os.getloadavg()[0]:.2f}")
    post: dict[tuple[float, bool], float] = {}
    run: dict[float, float] = {}
    for _ in range(args.repeat):
        for d in LENGTHS:
            for capped in (True, False):
                w, p = timed(d, capped)
                key = (d, capped)
                post[key] = min(post.get(key, float("inf")), p)
                run[d] = min(run.get(d, float("inf")), w)
    for capped in (True, False):
        label = "capped L (now)" if capped else "L = N/2 (before)"
        pp = {d: post[(d, capped)] for d in LENGTHS}
        share = {d: pp[d] / (run[d] + pp[d]) for d in LENGTHS}
        cells = ", ".join(f"{d:.0f} s: {pp[d]:.2f} s ({share[d]:.0%})" for d in LENGTHS)
        growth = post[(80.0, capped)] / post[(20.0, capped)]
        print(f"{label:18s} post-processing {cells}; 80 s / 20 s = {growth:.1f}× (linear: 4)")
    print(
        "lock-step run: "
        + ", ".join(f"{d:.0f} s: {run[d]:.1f} s" for d in LENGTHS)
        + f"; 80 s / 20 s = {run[80.0] / run[20.0]:.1f}×"
    )
    print(f"load average after: {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()

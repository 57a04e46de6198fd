"""One study run in this process and in an embedded Dask worker, alternated: the worker's
own cost per run, without the cluster's start-up.

Each pair runs the same task (default: mm-g3-step with the APSS, commissioning included)
once here and once on a one-worker embedded cluster (`dask_client`, as `pss study run`
uses it), after one warm-up run on each side, so the machine's drift falls on both halves
of a pair alike. Prints the median of the pairs' ratios worker / in-process, with Dask's
statistical profiler on and off in the worker (issue 13: the profiler cost 4-10 % per run,
hence `WORKER_PROFILE = False`).

Usage::

    .venv/bin/python benchmarks/worker_overhead.py [--pairs 20] [--scenario mm-g3-step]

The anchor is the in-process run of each pair; the absolute seconds do not carry over.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

from machine import cpu_model  # benchmarks/machine.py


def timed(task: object) -> float:
    from sim_hil.studies.study_cli import RunTask, run_one

    assert isinstance(task, RunTask)
    t = time.perf_counter()
    run_one(task)
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--pairs", type=int, default=20, help="alternated pairs (default 20)")
    ap.add_argument("--scenario", default="mm-g3-step", help="default: mm-g3-step")
    ap.add_argument("--pss", default="apss", choices=("none", "cpss", "apss"))
    args = ap.parse_args()

    import sim_hil.studies.envelope_run as er
    from sim_hil.scenarios import resolve
    from sim_hil.studies.study_cli import RunTask, one_blas_thread

    task = RunTask(0, resolve(args.scenario)[0], args.pss, "speed", 60.0)
    print(
        f"{cpu_model()}, {os.cpu_count()} CPUs, python {platform.python_version()}; "
        f"{args.scenario} / {args.pss}, {args.pairs} pairs"
    )
    for profile in (True, False):
        er.WORKER_PROFILE = profile
        here: list[float] = []
        there: list[float] = []
        with one_blas_thread(), er.dask_client(1, None) as client:
            timed(task)
            client.submit(timed, task, pure=False).result()
            for _ in range(args.pairs):
                here.append(timed(task))
                there.append(client.submit(timed, task, pure=False).result())
        ratios = [w / h for w, h in zip(there, here, strict=True)]
        print(
            f"profiler {'on ' if profile else 'off'}: in-process median "
            f"{statistics.median(here):.3f} s, worker {statistics.median(there):.3f} s; "
            f"worker / in-process per pair: median {statistics.median(ratios):.2f} "
            f"[{min(ratios):.2f}, {max(ratios):.2f}]",
            flush=True,
        )


if __name__ == "__main__":
    main()

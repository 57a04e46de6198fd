"""``pss study run``: the scenarios × stabilisers, with a progress line per run (on stderr),
then the tables, the JSON, the figures and the COMTRADE/CSV exports.

Execution: every run (scenario × stabiliser × APSS seed) is independent. With ``--workers
N`` (default: the idle cores, serial below two or for a short study: :func:`worker_count`)
they are Dask tasks on
the embedded ``LocalCluster`` of ``pss study envelope``
(:func:`~sim_hil.studies.envelope_run.dask_client`: one thread and one BLAS thread per worker
process, bound to 127.0.0.1), or with ``--scheduler ADDRESS`` on an existing cluster,
submitted longest first (:func:`cost_rank`); ``--workers 0`` runs them one after the other in
this process (no Dask).
Progress lines come as runs finish; the tables, JSON, figures and exports are in the serial
order whatever the execution, and each run's result does not depend on where it ran (a run
is a deterministic function of its scenario, stabiliser and seed: tests/sim_hil/
test_study_parallel.py)."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import math
import os
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from firmware_py.config import ControllerConfig
from firmware_py.errors import ConfigError, PssError
from firmware_py.fileio import write_json
from sim_hil.scenarios import Scenario, resolve
from sim_hil.studies.dispatch import PSS_KINDS, runner_for
from sim_hil.studies.results import RunResult

__all__ = [
    "RunTask",
    "dask_pays",
    "execute_runs",
    "expected_work_s",
    "progress_line",
    "run_one",
    "run_scenarios",
    "worker_count",
]


@dataclass(frozen=True)
class RunTask:
    """One run of ``pss study run``: what :func:`run_one` needs, picklable for a worker."""

    index: int
    scenario: Scenario
    pss: str
    input_signal: str
    commission_s: float
    config: ControllerConfig | None = None
    """The APSS configuration (None: the studies' own for the input, ``apss_config``)."""


def run_one(task: RunTask) -> RunResult:
    """Run one task with its scenario's runner (in this process or in a Dask worker)."""
    run = runner_for(task.scenario)
    return run(
        task.scenario,
        task.pss,
        config=task.config,
        input_signal=task.input_signal,
        commission_s=task.commission_s,
    )


def apss_overrides(items: list[str]) -> dict[str, Any]:
    """``KEY=VALUE`` strings (dotted keys, YAML values) as a nested mapping; ConfigError
    naming ``--apss-set`` for a malformed one."""
    import yaml

    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        parts = key.strip().split(".")
        if not sep or not all(p.strip() for p in parts):
            raise ConfigError("--apss-set", f"expected KEY=VALUE (dotted key), got {item!r}")
        try:
            value = yaml.safe_load(text) if text.strip() else ""
        except yaml.YAMLError as exc:
            raise ConfigError(f"--apss-set {key}", f"value is not YAML: {exc}") from None
        node = out
        for p in parts[:-1]:
            nxt = node.setdefault(p.strip(), {})
            if not isinstance(nxt, dict):
                raise ConfigError("--apss-set", f"{key}: {p} is set as a value and as a section")
            node = nxt
        node[parts[-1].strip()] = value
    return out


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def study_apss_config(input_signal: str, items: list[str]) -> ControllerConfig | None:
    """The studies' APSS configuration for ``input_signal`` with the ``--apss-set`` changes
    (None when there are none: each runner takes its own). Bad keys and values raise
    ConfigError naming the setting."""
    if not items:
        return None
    from firmware_py.config import from_mapping, to_mapping
    from sim_hil.studies.runner import apss_config

    data = _merge(to_mapping(apss_config(input_signal)), apss_overrides(items))
    return from_mapping(ControllerConfig, data)


def one_blas_thread() -> contextlib.AbstractContextManager[object]:
    """One BLAS thread in this process while the runs go on, as in each Dask worker.

    The study's matrices are small: a second OpenBLAS thread gains nothing and, with the
    other core busy, spins against it (serial ``pss study run all`` with a ``yes`` process
    on the other core: 7.6-9.1 s, against 5.1-5.3 s with one thread, 2026-12-17). OpenBLAS
    reads ``OPENBLAS_NUM_THREADS`` only when it loads, before a study starts, hence
    threadpoolctl (the studies extra); without it, nothing changes.
    """
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl is in the studies extra
        return contextlib.nullcontext()
    limits: contextlib.AbstractContextManager[object] = threadpool_limits(limits=1, user_api="blas")
    return limits


def idle_cores(window_s: float = 0.1) -> float | None:
    """How many CPUs were idle over the next ``window_s`` seconds (``/proc/stat``: idle and
    iowait time over all time, times the CPU count); None where that cannot be read. The
    counters tick at 100 Hz per CPU: over 0.1 s on two CPUs, 20 ticks, which tells one busy
    core from none (the count is rounded)."""

    def sample() -> tuple[int, int]:
        with open("/proc/stat", encoding="ascii") as f:
            fields = f.readline().split()
        if not fields or fields[0] != "cpu" or len(fields) < 5:
            raise ValueError("/proc/stat: no aggregate cpu line")
        v = [int(x) for x in fields[1:9]]  # user nice system idle iowait irq softirq steal
        return v[3] + v[4], sum(v)

    try:
        idle0, total0 = sample()
        time.sleep(window_s)
        idle1, total1 = sample()
    except (OSError, ValueError):
        return None
    if total1 <= total0:
        return None
    return (idle1 - idle0) / (total1 - total0) * (os.cpu_count() or 1)


RUN_COST_S_PER_SIM_S: dict[tuple[str, bool], float] = {
    ("five-machine", True): 5.1e-3,
    ("five-machine", False): 3.0e-3,
    ("smib", True): 1.8e-3,
    ("smib", False): 1.7e-3,
}
"""A run's serial cost per simulated second (the scenario, plus the commissioning for an
APSS run), by (system, APSS): medians over two serial passes of ``pss study run all``
(2026-12-23, AMD EPYC; five machines 2.3-6.8 ms, one machine 1.4-2.8 ms per simulated
second, post-processing included). Only :func:`expected_work_s` reads them, against
:data:`DASK_START_S` measured on the same machine: both scale with the machine's speed."""
DASK_START_S = 2.0
"""What the embedded cluster costs beyond the serial loop, s: its start (scheduler and
forked workers, 0.65-1.07 s), the workers' imports and kernel loads, the transfers and the
close (``pss study run all`` timelines, 2 workers against serial, 2026-12-23: 1.7-2.1 s on a
quiet stretch)."""
DASK_GAIN_MARGIN = 1.5
"""The default takes Dask only when the time it saves is this many times its cost."""


def expected_work_s(tasks: list[RunTask]) -> float:
    """The runs' serial time, estimated from :data:`RUN_COST_S_PER_SIM_S`, s."""
    total = 0.0
    for t in tasks:
        apss = t.pss == "apss"
        rate = RUN_COST_S_PER_SIM_S.get(
            (t.scenario.system, apss), RUN_COST_S_PER_SIM_S[("five-machine", apss)]
        )
        total += rate * (t.scenario.duration_s + (t.commission_s if apss else 0.0))
    return total


def worker_count(
    workers: int | None,
    runs: int,
    idle: Callable[[], float | None] = idle_cores,
    work_s: float | None = None,
) -> int:
    """Embedded workers for ``runs`` runs: ``workers`` as given (0: serial, no Dask).

    By default the idle cores (``idle()``, rounded; all of them where it is unknown), no
    more than the runs, and 0 (serial) when that leaves fewer than two: one Dask worker is
    slower than the loop in this process (its start-up and transfers: ``pss study run all``
    6.5-10.3 s on one worker against 4.8-5.6 s serial, 2026-12-18), and so are two workers on
    one free core (6.8-7.2 s against 4.8-5.1 s serial with the other core busy). Serial too
    when ``work_s`` (the runs' serial time, :func:`expected_work_s`) is too short for Dask
    to pay: N workers save ``work_s · (1 − 1/N)``, which must reach
    ``DASK_GAIN_MARGIN · DASK_START_S`` = 3 s (``pss study run all``, about 4.5 s of runs,
    is serial on 2 cores, 2.25 s saved, and on Dask from 4, 3.4 s; with ``--seeds 5``, about
    17 s, on Dask from 2)."""
    if workers is not None:
        if workers < 0:
            raise PssError(f"--workers must be ≥ 0, got {workers}")
        return workers
    n = min(runs, os.cpu_count() or 1)
    if n >= 2 and not dask_pays(work_s, n):
        return 0  # not even on every core: no need to measure the idle ones
    if n >= 2:
        free = idle()
        if free is not None:
            n = min(n, int(free + 0.5))
    return n if n >= 2 and dask_pays(work_s, n) else 0


def dask_pays(work_s: float | None, n: int) -> bool:
    """Whether ``n`` workers save :data:`DASK_GAIN_MARGIN` times :data:`DASK_START_S` on
    ``work_s`` of serial runs (None: unknown, taken as yes)."""
    return work_s is None or work_s * (1 - 1 / n) >= DASK_GAIN_MARGIN * DASK_START_S


def cost_rank(task: RunTask) -> tuple[bool, bool, float]:
    """A run's expected cost, coarsely, for submitting the longest runs first (so that the
    workers' last runs end close together): APSS runs (commissioning, a pole shift per
    period) before the others, five machines before one, then the longer scenario. Measured
    per run in ``pss study run all`` (2026-12-18, serial): five-machine APSS 0.30-0.47 s,
    single-machine APSS 0.17-0.19 s, five machines without 0.05-0.13 s, one 0.02-0.03 s."""
    return (task.pss == "apss", task.scenario.system == "five-machine", task.scenario.duration_s)


def execute_runs(
    tasks: list[RunTask], workers: int | None, scheduler: str | None
) -> Iterator[tuple[RunTask, RunResult]]:
    """Yield (task, result) as runs finish: serially here with ``workers == 0`` and no
    scheduler, else on Dask (module docstring). A run that raises stops the study: the
    others are cancelled and its exception propagates (as in the serial loop)."""
    if scheduler is None and workers == 0:
        with one_blas_thread():
            for task in tasks:
                yield task, run_one(task)
        return
    from dask.distributed import as_completed

    from sim_hil.studies.envelope_run import dask_client, dask_logs_to

    n = worker_count(workers, len(tasks))
    with (
        tempfile.TemporaryDirectory(prefix="pss-study-run-") as tmp,
        dask_logs_to(Path(tmp) / "dask.log"),
        dask_client(max(1, n), scheduler) as client,
    ):
        tag = f"{os.getpid()}-{time.time_ns()}"
        ordered = sorted(tasks, key=cost_rank, reverse=True)  # Dask runs them in this order
        futures = client.map(
            run_one, ordered, key=[f"study-run-{tag}-{t.index}" for t in ordered], pure=False
        )
        by_key = {f.key: t for f, t in zip(futures, ordered, strict=True)}
        try:
            for fut in as_completed(futures):  # type: ignore[no-untyped-call]
                yield by_key[fut.key], fut.result()
                fut.release()
        finally:
            client.cancel(futures)


def progress_line(k: int, total: int, run: RunResult, elapsed_s: float) -> str:
    """``[k/total] scenario / pss: IAE …, wall … s (elapsed … s)``."""
    iae = run.metrics.get("iae_domega", float("nan"))
    return (
        f"[{k}/{total}] {run.scenario} / {run.pss}: IAE {iae:.3e} pu·s, "
        f"{run.wall_s:.1f} s (elapsed {elapsed_s:.0f} s)"
    )


def run_scenarios(args: argparse.Namespace) -> int:
    """Entry of ``pss study run``."""
    kinds = [k.strip() for k in args.pss.split(",") if k.strip()]
    bad = [k for k in kinds if k not in PSS_KINDS]
    if bad or not kinds:
        raise PssError(
            f"--pss: unknown stabiliser(s) {bad or kinds}; choose from {list(PSS_KINDS)}"
        )
    if args.commission < 0:
        raise PssError("--commission must be ≥ 0")
    seeds = int(getattr(args, "seeds", 1))
    if not 1 <= seeds <= 1000:
        raise PssError(f"--seeds must be in 1 … 1000, got {seeds}")
    scenarios = [s for name in args.scenarios for s in resolve(name)]
    apss_set = list(getattr(args, "apss_set", None) or [])
    try:
        config = study_apss_config(args.input, apss_set)
    except ConfigError as exc:
        where = "" if exc.field.startswith("--apss-set") else "--apss-set: "
        raise PssError(f"{where}{exc}") from None
    from sim_hil.studies.run_report import (
        plot_scenario,
        print_mode_table,
        print_run_table,
        print_tunings,
        study_json,
    )
    from sim_hil.studies.seeds import print_seed_table, seed_summary

    for sc in scenarios:
        runner_for(sc)  # an unsupported system fails before anything runs
    tasks: list[RunTask] = []
    shown: list[list[RunTask]] = []  # per scenario: each stabiliser's first seed (the tables)
    for sc in scenarios:
        shown.append([])
        for k in kinds:
            for j in range(seeds if k == "apss" else 1):
                sj = dataclasses.replace(sc, seed=sc.seed + j)
                task = RunTask(len(tasks), sj, k, args.input, args.commission, config)
                tasks.append(task)
                if j == 0:
                    shown[-1].append(task)
    total = len(tasks)
    print(
        f"pss study run: {len(scenarios)} scenario(s) × {len(kinds)} stabiliser(s)"
        + (f", {seeds} APSS seeds" if seeds > 1 else "")
        + f" = {total} runs"
        + (f"; APSS with {', '.join(apss_set)}" if apss_set else ""),
        file=sys.stderr,
        flush=True,
    )
    done: dict[int, RunResult] = {}
    t0 = time.monotonic()
    workers = getattr(args, "workers", 0)
    scheduler = getattr(args, "scheduler", None)
    work_s = expected_work_s(tasks)
    n_workers = 0 if scheduler is not None else worker_count(workers, total, work_s=work_s)
    if scheduler is not None:
        where = f"on the Dask cluster at {scheduler}"
    elif n_workers == 0:
        where = "one after the other in this process"
        if workers is None:  # the default chose it (worker_count)
            cores = os.cpu_count() or 1
            if total < 2:
                why = "one run"
            elif not dask_pays(work_s, min(total, cores)):
                why = f"about {work_s:.0f} s of runs, too short to pay for Dask's start-up"
            else:
                why = f"too few of the {cores} cores idle for Dask to pay"
            where += f" ({why}; --workers N for N Dask workers)"
    else:
        where = f"on {n_workers} embedded Dask worker process(es)"
    print(f"running {where}", file=sys.stderr, flush=True)
    for task, res in execute_runs(tasks, n_workers, scheduler):
        done[task.index] = res
        print(
            progress_line(len(done), total, res, time.monotonic() - t0)
            + (f" (seed {task.scenario.seed})" if task.pss == "apss" and seeds > 1 else ""),
            file=sys.stderr,
            flush=True,
        )
    seed_runs = [done[t.index] for t in tasks]  # the serial order, whatever the execution
    results: list[RunResult] = []
    exported = 0
    for sc, shown_tasks in zip(scenarios, shown, strict=True):
        per = [done[t.index] for t in shown_tasks]
        for res in per:
            if getattr(args, "export", None):
                from firmware_py.export.cli import write_recording
                from sim_hil.export import run_recording

                rec = run_recording(res, sc.first_event_s)
                write_recording(rec, args.export, f"{sc.name}-{res.pss}")
                exported += 1
        results.extend(per)
        if args.plot:
            plot_scenario(per, args.plot)
    print_run_table(results)
    print_tunings(results)
    print_mode_table(results)
    summary = seed_summary(seed_runs) if seeds > 1 else []
    print_seed_table(summary)
    if args.json:
        doc = study_json(results)
        if apss_set:
            doc["apss_set"] = apss_set
        if summary:
            doc["seed_summary"] = summary
            doc["seed_runs"] = [r.as_json() for r in seed_runs if r.pss == "apss"]
        write_json(args.json, doc)
    if args.plot:
        print(f"wrote {len(scenarios)} figure(s) to {args.plot}")
    if exported:
        print(f"wrote {exported} COMTRADE (.cfg + .dat) and CSV recording(s) to {args.export}")
    return 0


def run_tune(args: argparse.Namespace) -> int:
    """Entry of ``pss study tune``: the oracle for each scenario, a table, optional JSON."""
    from rich.table import Table

    from sim_hil.studies.oracle import iae_runner, oracle
    from sim_hil.studies.report import make_console

    kind = "pss1a-tuned" if args.pss == "pss1a" else "pss2b"
    scenarios = [s for name in args.scenarios for s in resolve(name)]
    for sc in scenarios:
        runner_for(sc)  # an unsupported system fails before anything runs
    results = []
    con = make_console()
    for k, sc in enumerate(scenarios, 1):
        print(f"[{k}/{len(scenarios)}] {sc.name}: tuning {kind}", file=sys.stderr, flush=True)

        def shout(scale: float, iae: float, name: str = sc.name) -> None:
            print(f"    {name}: gain × {scale:.4g}: IAE {iae:.4e}", file=sys.stderr, flush=True)

        res = oracle(sc, kind, iae_runner(runner_for(sc)), refine=args.refine, progress=shout)
        results.append(res)
        for t in res.tunings:
            print(
                f"  tuned: {t['kind']} on {t['unit']} ({t['pss_input']}), rule {t['gain_rule']},"
                f" gain {t['gain']:.4g}, phase error ≤ {t['max_phase_error_deg']:.1f}°"
            )
    table = Table(
        title=f"pss study tune --pss {args.pss}: the best fixed gain", header_style="bold"
    )
    for col in (
        "scenario",
        "IAE at the tuned gain",
        "best × tuned gain",
        "best IAE",
        "best / tuned",
    ):
        table.add_column(col, justify="left" if col == "scenario" else "right")
    for r in results:
        ratio = r.iae / r.tuned_iae if math.isfinite(r.tuned_iae) and r.tuned_iae > 0 else math.nan
        table.add_row(
            r.scenario, f"{r.tuned_iae:.4e}", f"{r.scale:.4g}", f"{r.iae:.4e}", f"{ratio:.3f}"
        )
    con.print(table)
    if args.json:
        write_json(args.json, {"oracle": [r.as_json() for r in results]})
    return 0

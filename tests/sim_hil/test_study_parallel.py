"""``pss study run`` on Dask workers: the same runs, in the same order, with the same
results as one after the other in this process (sim_hil/studies/study_cli.py).

The Dask runs are in subprocesses: an embedded cluster leaves process-wide threads behind
(distributed's offload executor) that the suite's thread-leak check would count.
"""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from firmware_py.errors import PssError
from sim_hil.scenarios import resolve
from sim_hil.studies.study_cli import (
    DASK_GAIN_MARGIN,
    DASK_START_S,
    RunTask,
    cost_rank,
    dask_pays,
    expected_work_s,
    idle_cores,
    worker_count,
)

ROOT = Path(__file__).resolve().parents[2]
PSS = [sys.executable, "-c", "import sys; from firmware_py.cli import main; sys.exit(main())"]


def _study(tmp_path: Path, workers: str, name: str) -> tuple[dict[str, Any], str]:
    out = tmp_path / f"{name}.json"
    p = subprocess.run(
        [*PSS, "study", "run", "smib-normal-load", "--pss", "none,cpss,apss", "--seeds", "2",
         "--commission", "3", "--workers", workers, "--json", str(out),
         "--export", str(tmp_path / f"{name}-exp")],
        cwd=ROOT, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    return json.loads(out.read_text()), p.stderr


def test_two_workers_give_the_serial_runs_in_the_serial_order(tmp_path: Path) -> None:
    serial, err0 = _study(tmp_path, "0", "serial")
    assert "one after the other in this process" in err0
    parallel, err = _study(tmp_path, "2", "parallel")
    assert "on 2 embedded Dask worker process(es)" in err
    assert sum(line.startswith("[") for line in err.splitlines()) == 4  # one per run
    assert [r["pss"] for r in parallel["runs"]] == ["none", "cpss", "apss"]
    for key in ("runs", "seed_runs"):
        assert len(parallel[key]) == len(serial[key])
        for p, s in zip(parallel[key], serial[key], strict=True):
            assert (p["pss"], p["seed"]) == (s["pss"], s["seed"])
            # a run is deterministic in its scenario, stabiliser and seed: equal to the bit
            assert p["metrics"] == s["metrics"]
    assert [r["seed"] for r in parallel["seed_runs"]] == [0, 1]
    assert parallel["seed_summary"] == serial["seed_summary"]
    exported = sorted(f.name for f in (tmp_path / "parallel-exp").iterdir())
    assert exported == sorted(f.name for f in (tmp_path / "serial-exp").iterdir())
    for f in exported:
        if f.endswith(".csv"):  # the same samples (the utc column is the time of export)
            assert _without_utc(tmp_path / "parallel-exp" / f) == _without_utc(
                tmp_path / "serial-exp" / f
            )


def _without_utc(path: Path) -> list[list[str]]:
    rows = list(csv.reader(path.read_text().splitlines()))
    k = rows[0].index("utc")
    return [r[:k] + r[k + 1 :] for r in rows]


def test_a_run_that_fails_in_a_worker_fails_the_study() -> None:
    code = textwrap.dedent(
        """
        from firmware_py.errors import ConfigError
        from sim_hil.scenarios import NAMED
        from sim_hil.studies.study_cli import RunTask, execute_runs
        task = RunTask(0, NAMED["smib-normal-load"], "fancy", "speed", 0.0)  # refused there
        try:
            list(execute_runs([task], 1, None))
        except ConfigError as exc:
            print("raised", exc)
        """
    )
    p = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert p.returncode == 0, p.stderr
    assert p.stdout.startswith("raised") and "fancy" in p.stdout


def test_worker_count(monkeypatch: pytest.MonkeyPatch) -> None:
    assert worker_count(0, 10) == 0
    assert worker_count(3, 1) == 3  # as asked
    with pytest.raises(PssError, match="--workers"):
        worker_count(-1, 3)
    monkeypatch.setattr(os, "cpu_count", lambda: 4)
    assert worker_count(None, 100, idle=lambda: 3.9) == 4  # default: the idle cores
    assert worker_count(None, 100, idle=lambda: 2.4) == 2
    assert worker_count(None, 3, idle=lambda: 4.0) == 3  # no more workers than runs
    assert worker_count(None, 100, idle=lambda: None) == 4  # unknown: all cores
    # fewer than two: serial (one Dask worker, or two on one free core, is slower)
    assert worker_count(None, 100, idle=lambda: 1.4) == 0
    assert worker_count(None, 1, idle=lambda: 4.0) == 0
    monkeypatch.setattr(os, "cpu_count", lambda: 1)
    assert worker_count(None, 100, idle=lambda: 1.0) == 0


def _all_tasks() -> list[RunTask]:
    """``pss study run all --pss none,cpss,apss``'s runs, in its order."""
    return [
        RunTask(i, sc, k, "speed", 60.0)
        for i, (sc, k) in enumerate(
            (sc, k) for sc in resolve("all") for k in ("none", "cpss", "apss")
        )
    ]


def test_the_default_runs_short_studies_serially(monkeypatch: pytest.MonkeyPatch) -> None:
    """Dask only where it saves DASK_GAIN_MARGIN times its start-up (DASK_START_S):
    ``pss study run all`` is serial on two cores, on Dask on four; ``--seeds 5`` on two."""
    monkeypatch.setattr(os, "cpu_count", lambda: 2)
    tasks = _all_tasks()
    work = expected_work_s(tasks)
    assert 3.0 < work < 7.0  # 4.3-5.3 s of runs measured serially (2026-12-23)
    seeds = [*tasks, *(t for t in tasks if t.pss == "apss" for _ in range(4))]
    assert expected_work_s(seeds) > 3 * work

    def no_measurement() -> float:
        raise AssertionError("the idle cores were measured for a study Dask cannot speed up")

    assert worker_count(None, len(tasks), idle=no_measurement, work_s=work) == 0
    assert worker_count(None, len(seeds), idle=lambda: 2.0, work_s=expected_work_s(seeds)) == 2
    assert worker_count(2, len(tasks), work_s=work) == 2  # as asked, whatever the work
    monkeypatch.setattr(os, "cpu_count", lambda: 4)
    assert worker_count(None, len(tasks), idle=lambda: 4.0, work_s=work) == 4
    # four cores would pay, the two idle ones do not: measured, then serial
    assert worker_count(None, len(tasks), idle=lambda: 2.0, work_s=work) == 0
    assert dask_pays(None, 2) and dask_pays(DASK_GAIN_MARGIN * DASK_START_S * 2, 2)
    assert not dask_pays(DASK_GAIN_MARGIN * DASK_START_S * 2 - 0.01, 2)


def test_idle_cores_reads_this_machine() -> None:
    """Against a busy-wait in this process: at least one core is not idle over the window."""
    cores = os.cpu_count() or 1
    measured: list[float | None] = []
    measure = threading.Thread(target=lambda: measured.append(idle_cores(0.3)))
    measure.start()
    t_end = time.monotonic() + 0.35
    while time.monotonic() < t_end:  # this thread keeps one core busy meanwhile
        pass
    measure.join()
    (idle,) = measured
    if idle is None:
        pytest.skip("/proc/stat is not readable here")
    assert 0.0 <= idle <= cores - 0.5


def test_dask_gets_the_longest_runs_first() -> None:
    """Submitted in cost_rank order, longest first: five-machine APSS runs, then
    single-machine APSS runs, then the runs without an adaptive stabiliser."""
    tasks = _all_tasks()
    ordered = sorted(tasks, key=cost_rank, reverse=True)
    kinds = [(t.pss == "apss", t.scenario.system == "five-machine") for t in ordered]
    n_mm_apss = sum(a and m for a, m in kinds)
    n_apss = sum(a for a, _ in kinds)
    assert n_mm_apss > 0 and n_apss > n_mm_apss
    assert all(a and m for a, m in kinds[:n_mm_apss])
    assert all(a and not m for a, m in kinds[n_mm_apss:n_apss])
    assert not any(a for a, _ in kinds[n_apss:])


def test_serial_runs_use_one_blas_thread(monkeypatch: pytest.MonkeyPatch) -> None:
    """``--workers 0`` runs in the pss process, whose OpenBLAS loaded with its default
    threads before any study code ran: execute_runs limits it to one, as in a worker (with
    two threads and the other core busy, ``pss study run all`` took 1.5-1.7× longer). Fails
    without the limit (checked)."""
    threadpoolctl = pytest.importorskip("threadpoolctl")
    import sim_hil.studies.study_cli as cli

    seen: list[int] = []

    def blas_threads() -> list[int]:
        info = threadpoolctl.threadpool_info()
        return [i["num_threads"] for i in info if i["user_api"] == "blas"]

    def fake_run(task: object) -> str:
        seen.extend(blas_threads())
        return "ran"

    monkeypatch.setattr(cli, "run_one", fake_run)
    if not threadpoolctl.threadpool_info():
        pytest.skip("no BLAS library with a thread pool is loaded")
    with threadpoolctl.threadpool_limits(limits=2, user_api="blas"):  # the default on 2 cores
        out = list(cli.execute_runs([object(), object()], 0, None))  # type: ignore[list-item]
        after = blas_threads()
    assert [r for _, r in out] == ["ran", "ran"]
    assert seen and set(seen) == {1}, seen
    assert set(after) == {2}  # restored once the runs are done

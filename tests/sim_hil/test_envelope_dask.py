"""Envelope sweeps on Dask: a real scheduler and workers, the embedded cluster, resume after
a kill, failures recorded, nothing printed to the terminal (issue 9 acceptance)."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("dask.distributed")
pytest.importorskip("pyarrow")

from firmware_py.cli import main
from sim_hil.scenarios import scenario_from_mapping
from sim_hil.studies.envelope import SweepSpec
from sim_hil.studies.envelope_report import TIMING_COLUMNS, read_table
from sim_hil.studies.envelope_run import (
    Journal,
    _fds_to,
    dask_client,
    execute,
    open_journal,
)

BIN = Path(sys.executable).parent
SCENARIO = {
    "name": "env-short",
    "system": "smib",
    "operating_point": {
        "P": 0.8,
        "pf": 0.95,
        "x_E": 0.4,
        "r_E": 0.025,
        "tie": "total",
        "governor": False,
    },
    "duration_s": 3.0,
    "events": [{"t": 0.5, "kind": "torque_step", "delta": 0.05}],
}
GRID = ["--grid", "P=0.4:1.0:4", "--grid", "x_E=0.1,0.6"]  # 8 points


def _write_scenario(tmp: Path) -> Path:
    p = tmp / "env-short.yaml"
    p.write_text(json.dumps(SCENARIO))
    return p


@pytest.fixture(scope="module", autouse=True)
def _dask_offload_thread() -> None:
    """Start distributed's process-wide offload thread (a library singleton that lives as
    long as the process) before the per-test thread-leak check takes its snapshot."""
    from distributed.utils import _offload_executor

    _offload_executor.submit(lambda: None).result()


@pytest.fixture(scope="module", autouse=True)
def _stop_the_forkserver() -> Iterator[None]:
    """The embedded clusters fork their workers from a forkserver that this process starts
    (WORKER_START_METHOD) and that would otherwise stay until the suite exits: stopped after
    this module (a private method of the standard library's forkserver, CPython 3.11-3.14)."""
    yield
    from multiprocessing import forkserver

    stop = getattr(forkserver._forkserver, "_stop", None)
    if stop is not None:
        stop()


def _comparable(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    out = []
    for r in rows:
        out.append(
            {
                k: ("nan" if isinstance(v, float) and math.isnan(v) else v)
                for k, v in r.items()
                if k not in TIMING_COLUMNS and k != "sim_wall_s"
            }
        )
    return out


def _stop(procs: list[subprocess.Popen[bytes]]) -> None:
    for p in reversed(procs):
        if p.poll() is None:
            p.terminate()
    for p in reversed(procs):
        try:
            p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=5)


@pytest.fixture
def dask_cluster(tmp_path: Path) -> Iterator[str]:
    """``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1, ended by PID."""
    sched_file = tmp_path / "scheduler.json"
    logs = tmp_path / "cluster-logs"
    logs.mkdir()
    env = dict(os.environ)
    procs: list[subprocess.Popen[bytes]] = []
    try:
        with (logs / "scheduler.log").open("wb") as log:
            procs.append(
                subprocess.Popen(
                    [
                        str(BIN / "dask"),
                        "scheduler",
                        "--host",
                        "127.0.0.1",
                        "--port",
                        "0",
                        "--no-dashboard",
                        "--scheduler-file",
                        str(sched_file),
                    ],
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    env=env,
                )
            )
        deadline = time.monotonic() + 60
        while not sched_file.exists() or not sched_file.read_text().strip():
            assert procs[0].poll() is None, (logs / "scheduler.log").read_text()
            assert time.monotonic() < deadline, "scheduler did not start"
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for k in range(2):
            with (logs / f"worker{k}.log").open("wb") as log:
                procs.append(
                    subprocess.Popen(
                        [
                            str(BIN / "dask"),
                            "worker",
                            address,
                            "--host",
                            "127.0.0.1",
                            "--nthreads",
                            "1",
                            "--no-dashboard",
                            "--death-timeout",
                            "60",
                        ],
                        stdout=log,
                        stderr=subprocess.STDOUT,
                        env=env,
                    )
                )
        from dask.distributed import Client

        with Client(address, timeout="30s") as c:
            c.wait_for_workers(2, timeout=60)
            addrs = list(c.scheduler_info()["workers"])
        assert all(a.startswith("tcp://127.0.0.1:") for a in addrs)
        yield address
    finally:
        _stop(procs)


def test_existing_cluster_gives_the_embedded_table(
    dask_cluster: str, tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    sc = _write_scenario(tmp_path)
    common = ["study", "envelope", str(sc), *GRID, "--pss", "none,cpss", "--no-progress"]
    remote, local = tmp_path / "remote", tmp_path / "local"
    assert main([*common, "--scheduler", dask_cluster, "--out", str(remote)]) == 0
    capfd.readouterr()
    assert main([*common, "--workers", "2", "--out", str(local)]) == 0
    out, err = capfd.readouterr()
    assert err == ""  # the embedded workers and dask print nothing to the terminal
    assert "distributed" not in out and "Warning" not in out
    a, b = read_table(remote / "envelope.parquet"), read_table(local / "envelope.parquet")
    assert len(a) == 16 and {r["status"] for r in a} == {"ok"}
    assert _comparable(a) == _comparable(b)
    assert len({r["pid"] for r in a}) == 2  # both remote workers took points
    for name in ("envelope.csv", "summary.md", "zeta_none.png", "zeta_cpss.png"):
        assert (local / name).exists()


def test_resume_after_a_kill_loses_nothing_and_repeats_nothing(tmp_path: Path) -> None:
    sc = _write_scenario(tmp_path)
    out = tmp_path / "sweep"
    grid = ["--grid", "P=0.3:1.0:12"]
    cmd = [
        str(BIN / "pss"),
        "study",
        "envelope",
        str(sc),
        *grid,
        "--pss",
        "none,cpss",
        "--workers",
        "1",
        "--out",
        str(out),
        "--no-progress",
    ]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True
    )
    journal = out / "journal.jsonl"
    try:
        deadline = time.monotonic() + 120
        while True:
            n = len(journal.read_bytes().splitlines()) - 1 if journal.exists() else 0
            if n >= 3:
                break
            assert proc.poll() is None, "the sweep ended before it could be killed"
            assert time.monotonic() < deadline
            time.sleep(0.02)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its worker processes
        proc.wait(timeout=30)
    _, before = Journal(journal).read()
    assert 3 <= len(before) < 12, "killed half way"
    assert (
        main(
            [
                "study",
                "envelope",
                str(sc),
                *grid,
                "--pss",
                "none,cpss",
                "--workers",
                "1",
                "--out",
                str(out),
                "--no-progress",
                "--resume",
            ]
        )
        == 0
    )
    _, after = Journal(journal).read()
    indices = [r["index"] for r in after]
    assert sorted(indices) == list(range(12))  # none lost, none twice
    assert after[: len(before)] == before  # the first records are untouched
    summary = json.loads((out / "summary.json").read_text())
    assert summary["timing"]["points_computed"] == 12 - len(before)
    assert len(read_table(out / "envelope.parquet")) == 24
    deadline = time.monotonic() + 30
    while True:  # the killed sweep's worker processes are gone too
        try:
            os.killpg(proc.pid, 0)
        except ProcessLookupError:
            break
        assert time.monotonic() < deadline, "a killed sweep's process is still alive"
        time.sleep(0.2)


def _fails_on_two(task: Any) -> dict[str, Any]:
    if task.index == 2:
        raise RuntimeError("worker-side failure")
    return {"kind": "point", "index": task.index, "point": task.point, "status": "ok", "runs": []}


def test_a_failing_task_is_recorded_and_the_others_go_on(tmp_path: Path) -> None:
    spec = SweepSpec.build(
        scenario_from_mapping(SCENARIO), [{"P": p} for p in (0.5, 0.6, 0.7, 0.8)], ["none"], 1
    )
    journal, _ = open_journal(spec, tmp_path, resume=False, overwrite=False)
    with dask_client(1, None) as client:
        env = client.run(
            lambda: {k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
        )
        assert all(set(v.values()) == {"1"} for v in env.values())  # BLAS pinned in workers
        info = client.scheduler_info()
        assert info["address"].startswith("tcp://127.0.0.1:")
        assert all(a.startswith("tcp://127.0.0.1:") for a in info["workers"])
        execute(client, spec.tasks(), journal, func=_fails_on_two)
    _, records = journal.read()
    by = {r["index"]: r for r in records}
    assert sorted(by) == [0, 1, 2, 3]
    assert by[2]["status"] == "error" and "worker-side failure" in by[2]["error"]
    assert all(by[i]["status"] == "ok" for i in (0, 1, 3))


def _worker_start() -> dict[str, Any]:
    import numpy  # noqa: F401  (loads the BLAS)
    import threadpoolctl

    blas = [i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"]
    return {"ppid": os.getppid(), "blas_threads": blas}


def test_workers_are_forked_from_a_forkserver_with_one_blas_thread() -> None:
    """The embedded workers are forked from a forkserver, not spawned by this process
    (WORKER_START_METHOD: a spawned worker's interpreter shutdown made closing a cluster
    0.3-0.6 s), and the BLAS each one loads has one thread, as when spawned."""
    pytest.importorskip("threadpoolctl")
    with dask_client(2, None) as client:
        seen = client.run(_worker_start)
    assert len(seen) == 2
    parents = {v["ppid"] for v in seen.values()}
    assert len(parents) == 1 and os.getpid() not in parents  # one forkserver, not this process
    for v in seen.values():
        assert v["blas_threads"] and set(v["blas_threads"]) == {1}, v


def _worker_profiles(dask_worker: Any) -> bool:
    return "profile" in dask_worker.periodic_callbacks


def test_embedded_workers_run_without_dasks_profiler() -> None:
    """WORKER_PROFILE: no 10 ms stack sampling in the embedded workers (it made the runs
    4-10 % slower than in-process); an existing cluster keeps its own setting."""
    with dask_client(1, None) as client:
        seen = client.run(_worker_profiles)
    assert list(seen.values()) == [False]


def test_worker_output_goes_to_the_log_not_the_terminal(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    log = tmp_path / "dask.log"
    with _fds_to(log) as terminal:
        subprocess.run(
            [
                sys.executable,
                "-c",
                "import sys; print('worker out'); print('worker err', file=sys.stderr)",
            ],
            check=True,
        )
        terminal.write("progress\n")
    out, err = capfd.readouterr()
    assert "worker" not in out + err and "progress" in out
    assert "worker out" in log.read_text() and "worker err" in log.read_text()


def test_firmware_does_not_import_dask() -> None:
    code = (
        "import sys; from firmware_py.cli import build_parser; build_parser(); "
        "import sim_hil.studies.envelope_point; "
        "print(sorted(m for m in sys.modules if m.split('.')[0] in ('dask', 'distributed', "
        "'pyarrow')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"

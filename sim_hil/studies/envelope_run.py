"""Running an envelope sweep on Dask, with a journal that makes it resumable.

Execution (:func:`run_sweep`): every operating point is one independent Dask task
(:func:`~sim_hil.studies.envelope_point.evaluate_point`). By default the sweep starts an
embedded ``LocalCluster``: ``workers`` processes (default: the machine's cores) with one
thread each, forked from a forkserver (:data:`WORKER_START_METHOD`), without Dask's
profiler (:data:`WORKER_PROFILE`), BLAS pinned to one thread in every worker
(``OMP_NUM_THREADS`` and friends set before the worker starts), scheduler, workers and
nannies bound to 127.0.0.1, no dashboard (``dashboard=True``: on 127.0.0.1, a free port).
``scheduler`` (an address such as ``tcp://127.0.0.1:8786``) submits to an existing cluster
instead (start its workers with ``dask worker ADDRESS --nthreads 1``, from an environment
with this project installed; ``DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False`` turns
their profiler off as here).

Journal (``<out>/journal.jsonl``): the first line is the sweep's spec and its digest; then
one line per finished point, appended, flushed and fsynced as each result arrives, and one
``session`` line at the end of each call that computed points (when, where, how long). A
killed sweep therefore loses at most the points in flight; ``resume=True`` reads the
journal, drops a torn last line, and submits only the points it does not hold, so no
point is recorded twice. A journal of another spec (other points, stabilisers, seeds, or
another APSS configuration) is refused. A task that raises (a worker killed under it
three times, say) is recorded as a point with status ``error``, and the others go on.

Terminal: while the embedded cluster runs, this process's standard output and error (file
descriptors 1 and 2, which the worker processes inherit) go to ``<out>/logs/dask.log``;
the progress bar writes to the terminal through a saved descriptor. Dask's own loggers
in this process are routed to the same file. Nothing a worker prints reaches the user.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import logging
import os
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from firmware_py.errors import ConfigError, PssError
from sim_hil.studies.envelope import PointTask, SweepSpec

JOURNAL = "journal.jsonl"
LOG_DIR = "logs"
BLAS_ENV = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
}
"""Set in every embedded worker before it starts (one BLAS thread per worker process)."""
WORKER_START_METHOD = "forkserver"
"""How the embedded cluster starts its worker processes: forked from a forkserver (Dask's
default is ``spawn``). A spawned worker runs the interpreter's whole shutdown when the cluster
closes (numba's and LLVM's teardown): closing took 0.3-0.6 s, forked 0.04-0.08 s (four
``pss study run all`` timelines each, 2026-12-18). The forkserver is a single-threaded
process that this one starts with its first cluster; it stays (idle, for the next cluster)
until this process exits."""
WORKER_PROFILE = False
"""Whether the embedded workers run Dask's statistical profiler (Dask's default: yes, a
sample of the task thread's stack every 10 ms, taking the GIL from the task). Off: one
five-machine APSS run (mm-g3-step), alternated 20 times between this process and a worker,
took 1.04-1.06× as long in the worker with the profiler and 0.95-0.98× without it (median
of the pairs, two interleaved rounds each, 2026-12-23; ``pss study run all`` on one warm
worker of an existing cluster: 10-15 % slower than in-process with it, the same without).
The dashboard's profile page is then empty; the rest of the dashboard stays."""
DASK_LOGGERS = ("distributed", "dask", "tornado", "asyncio", "bokeh")


class JournalError(PssError, ValueError):
    """A journal cannot be used for this sweep (another spec, or not a journal)."""


class Journal:
    """The append-only record of a sweep (module docstring)."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def read(self) -> tuple[dict[str, Any] | None, list[dict[str, Any]]]:
        """Header and point records; a torn (unterminated or unparsable) last line is cut off."""
        if not self.path.exists():
            return None, []
        data = self.path.read_bytes()
        lines = data.split(b"\n")
        good = len(data) if data.endswith(b"\n") else len(data) - len(lines[-1])
        records: list[dict[str, Any]] = []
        for k, raw in enumerate(lines[:-1]):
            try:
                records.append(json.loads(raw))
            except json.JSONDecodeError:
                if k == len(lines) - 2:  # the last full line: torn by a kill mid-write
                    good = len(data) - len(lines[-1]) - len(raw) - 1
                    break
                raise JournalError(f"{self.path}: line {k + 1} is not JSON") from None
        if good < len(data):
            with self.path.open("r+b") as f:
                f.truncate(good)
        if not records or records[0].get("kind") != "sweep":
            raise JournalError(f"{self.path}: not a sweep journal (no header line)")
        return records[0], [r for r in records[1:] if r.get("kind") == "point"]

    def sessions(self) -> list[dict[str, Any]]:
        """The ``session`` records: one per :func:`run_sweep` call that computed points."""
        if not self.path.exists():
            return []
        out = []
        for raw in self.path.read_bytes().splitlines():
            try:
                rec = json.loads(raw)
            except json.JSONDecodeError:
                continue
            if rec.get("kind") == "session":
                out.append(rec)
        return out

    def append(self, record: dict[str, Any]) -> None:
        """Append one record as a JSON line, flushed and fsynced."""
        line = (json.dumps(record, separators=(",", ":"), allow_nan=False) + "\n").encode()
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            os.write(fd, line)
            os.fsync(fd)
        finally:
            os.close(fd)


def open_journal(
    spec: SweepSpec, out: Path, resume: bool, overwrite: bool
) -> tuple[Journal, set[int]]:
    """The sweep's journal in ``out`` and the indices of the points it already holds.

    Raises
    ------
    JournalError
        A journal exists and neither ``resume`` nor ``overwrite`` is given, or it belongs to
        another spec.
    """
    out.mkdir(parents=True, exist_ok=True)
    journal = Journal(out / JOURNAL)
    header = {"kind": "sweep", "digest": spec.digest(), "spec": spec.as_json()}
    if journal.path.exists() and not overwrite:
        if not resume:
            raise JournalError(
                f"{journal.path} exists: --resume to continue that sweep, --overwrite to start"
                " again, or another --out"
            )
        old, points = journal.read()
        assert old is not None
        if old.get("digest") != header["digest"]:
            raise JournalError(
                f"{journal.path} belongs to another sweep (digest {old.get('digest')}, this one"
                f" {header['digest']}: other points, stabilisers, seeds, commissioning or APSS"
                " configuration); --overwrite to start again"
            )
        return journal, {int(p["index"]) for p in points}
    if journal.path.exists():
        journal.path.unlink()
    journal.append(header)
    return journal, set()


@dataclass
class SweepTiming:
    """Wall times of a sweep, s (``time.perf_counter``)."""

    cluster_start_s: float = 0.0
    """Starting the cluster and connecting (and the workers' first imports)."""
    compute_wall_s: float = 0.0
    """From submitting the first task to the last result."""
    points: int = 0
    """Points computed in this call (not those found in the journal)."""
    workers: int = 0
    """Workers of the cluster (threads, if a worker has several)."""


@contextlib.contextmanager
def dask_logs_to(path: Path) -> Iterator[None]:
    """Route Dask's loggers in this process to ``path`` while the block runs."""
    handler = logging.FileHandler(path)
    handler.setFormatter(logging.Formatter("%(asctime)s %(name)s %(levelname)s %(message)s"))
    saved = []
    for name in DASK_LOGGERS:
        lg = logging.getLogger(name)
        saved.append((lg, lg.handlers[:], lg.propagate))
        lg.handlers = [handler]
        lg.propagate = False
    try:
        yield
    finally:
        for lg, handlers, propagate in saved:
            lg.handlers = handlers
            lg.propagate = propagate
        handler.close()


@contextlib.contextmanager
def _fds_to(path: Path) -> Iterator[IO[str]]:
    """Point file descriptors 1 and 2 at ``path`` (the worker processes inherit them);
    yield a text stream on the original standard output for the progress bar."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved_out, saved_err = os.dup(1), os.dup(2)
    log_fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    terminal = os.fdopen(os.dup(saved_out), "w", buffering=1, encoding="utf-8")
    try:
        os.dup2(log_fd, 1)
        os.dup2(log_fd, 2)
        yield terminal
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(saved_out, 1)
        os.dup2(saved_err, 2)
        for fd in (saved_out, saved_err, log_fd):
            os.close(fd)
        terminal.close()


def _warm_up() -> int:
    """Import the point evaluation in a worker (so the first task does not pay for it)."""
    import sim_hil.studies.envelope_point  # noqa: F401

    return os.getpid()


@contextlib.contextmanager
def dask_client(
    workers: int | None, scheduler: str | None, dashboard: bool = False
) -> Iterator[Any]:
    """A ``distributed.Client`` on the embedded cluster or on ``scheduler`` (module doc)."""
    import dask
    from dask.distributed import Client, LocalCluster

    if scheduler is not None:
        with Client(scheduler, timeout="30s") as client:  # type: ignore[no-untyped-call]
            yield client
        return
    n = workers if workers is not None else (os.cpu_count() or 1)
    if n < 1:
        raise ConfigError("--workers", f"must be >= 1, got {n}")
    scratch = tempfile.TemporaryDirectory(prefix="pss-envelope-dask-")
    start = dask.config.set(
        {
            "distributed.worker.multiprocessing-method": WORKER_START_METHOD,
            # Dask's profiler takes the GIL every 10 ms to walk the task thread's stack:
            # the runs took 4-10 % longer in a worker than in this process (WORKER_PROFILE)
            "distributed.worker.profile.enabled": WORKER_PROFILE,
            # in os.environ when the first worker starts, so the forkserver has them before
            # anything loads a BLAS (Nanny's `env` is applied only after the fork)
            "distributed.nanny.pre-spawn-environ": {
                **dask.config.get("distributed.nanny.pre-spawn-environ", default={}),
                **BLAS_ENV,
            },
        }
    )
    with start, contextlib.ExitStack() as stack:
        stack.callback(scratch.cleanup)
        cluster = LocalCluster(  # type: ignore[no-untyped-call]
            n_workers=n,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0" if dashboard else None,
            worker_dashboard_address=None,
            # without a dashboard the scheduler still serves /health on its HTTP port
            # (default 8787, on `host`): a free port instead, so two sweeps do not meet there
            scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
            silence_logs=logging.ERROR,
            env=dict(BLAS_ENV),
            local_directory=scratch.name,
        )
        stack.callback(cluster.close)
        with Client(cluster) as client:  # type: ignore[no-untyped-call]
            yield client


ProgressHook = Callable[[int, int, dict[str, Any]], None]


def execute(
    client: Any,
    tasks: list[PointTask],
    journal: Journal,
    on_result: ProgressHook | None = None,
    func: Callable[[PointTask], dict[str, Any]] | None = None,
) -> float:
    """Submit ``tasks`` to ``client``, journal each result as it arrives; returns the wall
    time from the first submission to the last result, s. ``func`` replaces
    :func:`~sim_hil.studies.envelope_point.evaluate_point` (tests)."""
    from dask.distributed import as_completed

    from sim_hil.studies.envelope_point import evaluate_point

    t0 = time.perf_counter()
    tag = f"{os.getpid()}-{time.time_ns()}"
    futures = client.map(
        func or evaluate_point, tasks, key=[f"envelope-{tag}-{t.index}" for t in tasks], pure=False
    )
    by_key = {f.key: t for f, t in zip(futures, tasks, strict=True)}
    for done, fut in enumerate(as_completed(futures), start=1):  # type: ignore[no-untyped-call]
        task = by_key[fut.key]
        try:
            record = fut.result()
        except Exception as exc:  # the task itself failed (worker lost, unpicklable, ...)
            record = {
                "kind": "point",
                "index": task.index,
                "point": task.point,
                "status": "error",
                "error": f"{type(exc).__name__}: {exc}",
                "power_flow": None,
                "linear": {},
                "runs": [],
                "compute_s": None,
            }
        journal.append(record)
        if on_result is not None:
            on_result(done, len(tasks), record)
        fut.release()
    return time.perf_counter() - t0


def run_sweep(
    spec: SweepSpec,
    out: Path,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    overwrite: bool = False,
    dashboard: bool = False,
    progress: bool = True,
) -> SweepTiming:
    """Run the sweep into ``out`` (journal and logs; see :mod:`.envelope_report` for the
    table); returns the timing. Points already in the journal (``resume``) are skipped."""
    out.mkdir(parents=True, exist_ok=True)
    with _exclusive(out):
        return _run_locked(spec, out, workers, scheduler, resume, overwrite, dashboard, progress)


@contextlib.contextmanager
def _exclusive(out: Path) -> Iterator[None]:
    """Hold ``<out>/logs/sweep.lock`` (flock): one sweep at a time writes a journal."""
    (out / LOG_DIR).mkdir(parents=True, exist_ok=True)
    fd = os.open(out / LOG_DIR / "sweep.lock", os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise JournalError(f"another sweep is running in {out}") from None
        yield
    finally:
        os.close(fd)


def _run_locked(
    spec: SweepSpec,
    out: Path,
    workers: int | None,
    scheduler: str | None,
    resume: bool,
    overwrite: bool,
    dashboard: bool,
    progress: bool,
) -> SweepTiming:
    journal, done = open_journal(spec, out, resume, overwrite)
    tasks = [t for t in spec.tasks() if t.index not in done]
    timing = SweepTiming(points=len(tasks))
    if not tasks:
        return timing
    log_dir = out / LOG_DIR
    log_dir.mkdir(exist_ok=True)
    redirect = _fds_to(log_dir / "dask.log") if scheduler is None else contextlib.nullcontext(None)
    with redirect as terminal, dask_logs_to(log_dir / "dask.log"):
        t0 = time.perf_counter()
        with dask_client(workers, scheduler, dashboard) as client:
            client.run(_warm_up)
            timing.workers = sum(client.nthreads().values())
            timing.cluster_start_s = time.perf_counter() - t0
            if dashboard and terminal is not None:
                terminal.write(f"dashboard: {client.dashboard_link}\n")
            with _progress(terminal, len(spec.points), len(done), progress) as hook:
                timing.compute_wall_s = execute(client, tasks, journal, hook)
    journal.append(
        {
            "kind": "session",
            "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "points": timing.points,
            "workers": timing.workers,
            "scheduler": scheduler or "embedded",
            "cluster_start_s": timing.cluster_start_s,
            "compute_wall_s": timing.compute_wall_s,
        }
    )
    return timing


@contextlib.contextmanager
def _progress(
    terminal: IO[str] | None, total: int, already: int, show: bool
) -> Iterator[ProgressHook | None]:
    if not show:
        yield None
        return
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    console = Console(file=terminal) if terminal is not None else Console(stderr=True)
    failed = 0
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )
    with Progress(*columns, console=console, transient=False) as bar:
        tid = bar.add_task("envelope", total=total, completed=already)

        def hook(done: int, n: int, record: dict[str, Any]) -> None:
            nonlocal failed
            bad = record.get("status") not in ("ok", "no_solution") or any(
                r.get("status") != "ok" for r in record.get("runs", [])
            )
            failed += bool(bad)
            bar.update(
                tid,
                advance=1,
                description=f"envelope ({failed} with a failure)" if failed else "envelope",
            )

        yield hook


__all__ = [
    "BLAS_ENV",
    "JOURNAL",
    "Journal",
    "JournalError",
    "SweepTiming",
    "dask_client",
    "execute",
    "open_journal",
    "run_sweep",
]

"""Optional real-time setup of the controller process, each step degrading with one warning.

In order: CPU affinity (``os.sched_setaffinity``), timer slack (``prctl(PR_SET_TIMERSLACK,
1)``), memory locking (``mlockall(MCL_CURRENT | MCL_FUTURE)``), SCHED_FIFO
(``os.sched_setscheduler``), the CPU idle-state limit (PM QoS, see
:attr:`~firmware_py.service.config.RealtimeConfig.idle_latency_us`) and ``gc.freeze()``.
Each needs privileges or limits (``CAP_SYS_NICE`` or ``LimitRTPRIO=``, ``CAP_IPC_LOCK`` or
``LimitMEMLOCK=infinity``, root for the PM QoS files); when one is refused the process goes
on without it and says so once. The system calls sit behind :class:`RealtimeOps` so tests
can refuse them without touching the test process. :meth:`RealtimeReport.release` lifts the
idle limit (the kernel also drops it when the process dies).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import logging
import os
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from firmware_py.service.config import RealtimeConfig

__all__ = ["LinuxRealtimeOps", "RealtimeOps", "RealtimeReport", "apply_realtime"]

_LOG = logging.getLogger("firmware_py.service.rtsetup")

MCL_CURRENT = 1
MCL_FUTURE = 2
PR_SET_TIMERSLACK = 29
CPU_DMA_LATENCY = "/dev/cpu_dma_latency"


class RealtimeOps(Protocol):
    """The system calls of the real-time setup; each raises :class:`OSError` when refused."""

    def set_affinity(self, cpus: set[int]) -> None:
        """Pin the process to ``cpus``."""
        ...

    def set_timer_slack(self, ns: int) -> None:
        """Timer slack of the calling thread, ns."""
        ...

    def lock_memory(self) -> None:
        """Lock current and future pages in RAM."""
        ...

    def set_fifo(self, priority: int) -> None:
        """SCHED_FIFO at ``priority`` for the calling thread."""
        ...

    def freeze_gc(self) -> None:
        """Move every tracked object to the permanent generation."""
        ...

    def limit_idle_latency(self, us: int) -> Callable[[], None]:
        """Keep the CPUs out of idle states slower than ``us`` to leave (PM QoS); returns
        the call that lifts the limit."""
        ...


def _libc() -> ctypes.CDLL:
    return ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)


class LinuxRealtimeOps:
    """The real calls (Linux)."""

    def set_affinity(self, cpus: set[int]) -> None:
        """``os.sched_setaffinity(0, cpus)``."""
        os.sched_setaffinity(0, cpus)

    def set_timer_slack(self, ns: int) -> None:
        """``prctl(PR_SET_TIMERSLACK, ns)`` through ctypes."""
        libc = _libc()
        if libc.prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(ns), 0, 0, 0) != 0:
            err = ctypes.get_errno()
            raise OSError(err, os.strerror(err))

    def lock_memory(self) -> None:
        """``mlockall(MCL_CURRENT | MCL_FUTURE)`` through ctypes."""
        libc = _libc()
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
            err = ctypes.get_errno()
            raise OSError(err, os.strerror(err))

    def set_fifo(self, priority: int) -> None:
        """``os.sched_setscheduler(0, SCHED_FIFO, priority)``."""
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))

    def freeze_gc(self) -> None:
        """``gc.collect()`` then ``gc.freeze()``."""
        gc.collect()
        gc.freeze()

    def limit_idle_latency(self, us: int) -> Callable[[], None]:
        """Open ``/dev/cpu_dma_latency``, write the 32-bit limit and hold the file open.

        The kernel keeps one request per open file, applies the smallest of them to every
        CPU, and drops a request when its file is closed, also when the process dies (no
        restore step that a SIGKILL could skip, and two processes cannot undo each other's
        limit, unlike the per-CPU ``pm_qos_resume_latency_us`` file, which holds one value).
        """
        fd = os.open(CPU_DMA_LATENCY, os.O_WRONLY | os.O_CLOEXEC)
        try:
            os.write(fd, struct.pack("=i", us))
        except OSError:
            os.close(fd)
            raise
        closed = False

        def close() -> None:
            nonlocal closed
            if not closed:
                closed = True
                os.close(fd)

        return close


@dataclass
class RealtimeReport:
    """What the setup did: step name → ``"applied"``, ``"skipped"`` or ``"refused: …"``."""

    steps: dict[str, str] = field(default_factory=dict)
    undo: list[Callable[[], None]] = field(default_factory=list)

    def release(self) -> None:
        """Lift the idle limit before the process ends; idempotent."""
        while self.undo:
            self.undo.pop()()

    @property
    def refused(self) -> list[str]:
        """Names of the steps that were asked for and refused."""
        return [k for k, v in self.steps.items() if v.startswith("refused")]


def apply_realtime(
    config: RealtimeConfig,
    ops: RealtimeOps | None = None,
    logger: logging.Logger | None = None,
) -> RealtimeReport:
    """Apply ``config``; never raises for a refused step (one warning each instead).

    Parameters
    ----------
    config:
        Which steps to take.
    ops:
        The system calls; :class:`LinuxRealtimeOps` by default.
    logger:
        Where the warnings go.
    """
    ops = ops if ops is not None else LinuxRealtimeOps()
    log = logger if logger is not None else _LOG
    report = RealtimeReport()

    def step(
        name: str, wanted: bool, action: str, call: Callable[..., object], *args: object
    ) -> None:
        if not wanted:
            report.steps[name] = "skipped"
            return
        try:
            call(*args)
        except (OSError, ValueError, AttributeError) as exc:
            report.steps[name] = f"refused: {exc}"
            log.warning("real-time setup: %s refused (%s); going on without it", action, exc)
        else:
            report.steps[name] = "applied"

    cpus = set(config.cpu_affinity)
    step("cpu_affinity", bool(cpus), f"CPU affinity {sorted(cpus)}", ops.set_affinity, cpus)
    step("timer_slack", config.timer_slack, "timer slack 1 ns", ops.set_timer_slack, 1)
    step("mlockall", config.mlockall, "mlockall", ops.lock_memory)
    prio = config.sched_fifo_priority
    step("sched_fifo", prio is not None, f"SCHED_FIFO priority {prio}", ops.set_fifo, prio)
    idle = config.idle_latency_us

    def limit_idle() -> None:
        assert idle is not None
        report.undo.append(ops.limit_idle_latency(idle))

    step("idle_latency", idle is not None, f"CPU idle exit latency ≤ {idle} µs", limit_idle)
    step("gc_freeze", config.gc_freeze, "gc.freeze", ops.freeze_gc)
    log.info("real-time setup: %s", report.steps)
    return report

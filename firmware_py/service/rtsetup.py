"""Optional real-time setup of the controller process, each step degrading with one warning.

In order: CPU affinity (``os.sched_setaffinity``), timer slack (``prctl(PR_SET_TIMERSLACK,
1)``), memory locking (``mlockall(MCL_CURRENT | MCL_FUTURE)``), SCHED_FIFO
(``os.sched_setscheduler``) and ``gc.freeze()``. Each needs privileges or limits
(``CAP_SYS_NICE`` or ``LimitRTPRIO=``, ``CAP_IPC_LOCK`` or ``LimitMEMLOCK=infinity``); when
one is refused the process goes on without it and says so once. The system calls sit behind
:class:`RealtimeOps` so tests can refuse them without touching the test process.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import logging
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from firmware_py.service.config import RealtimeConfig

__all__ = ["LinuxRealtimeOps", "RealtimeOps", "RealtimeReport", "apply_realtime"]

_LOG = logging.getLogger("firmware_py.service.rtsetup")

MCL_CURRENT = 1
MCL_FUTURE = 2
PR_SET_TIMERSLACK = 29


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


@dataclass
class RealtimeReport:
    """What the setup did: step name → ``"applied"``, ``"skipped"`` or ``"refused: …"``."""

    steps: dict[str, str] = field(default_factory=dict)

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
    step("gc_freeze", config.gc_freeze, "gc.freeze", ops.freeze_gc)
    log.info("real-time setup: %s", report.steps)
    return report

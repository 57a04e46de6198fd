"""Child processes of ``pss hil``: they die with it, and their last words are kept.

:func:`die_with_parent` makes a child get SIGTERM when its parent dies (even by SIGKILL);
:class:`LogTee` drains a child's stderr into its log file and keeps the last lines, so an
error still reaches the user when the log cannot be written (a full disk).
"""

from __future__ import annotations

import collections
import contextlib
import ctypes
import os
import signal
import threading
from collections.abc import Callable
from pathlib import Path
from typing import IO

__all__ = ["LOG_TAIL_LINES", "PR_SET_PDEATHSIG", "LogTee", "die_with_parent"]

PR_SET_PDEATHSIG = 1
"""prctl option (linux/prctl.h)."""
LOG_TAIL_LINES = 40
"""Lines of a child's stderr kept for error messages."""


def die_with_parent(fifo_priority: int | None = None) -> Callable[[], None]:
    """A ``preexec_fn`` that makes the child get SIGTERM when this process dies.

    ``prctl(PR_SET_PDEATHSIG)`` fires when the *thread* that started the child ends, so
    children must be started from the thread that lives as long as the run (here: the one
    that calls :func:`run_hil`). A parent that died before the ``prctl`` is noticed by the
    parent PID check. The function only calls into libc (looked up here, before the fork).

    With ``fifo_priority`` the child also runs SCHED_FIFO at that priority where this process
    may grant it (else it keeps normal scheduling): the HIL plant beside real-time controllers.
    """
    prctl = ctypes.CDLL(None, use_errno=True).prctl
    parent = os.getpid()

    def preexec() -> None:
        prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
        if os.getppid() != parent:
            os._exit(1)
        if fifo_priority is not None:
            # not permitted: normal scheduling (the plant's stats show any lateness)
            with contextlib.suppress(OSError):
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(fifo_priority))

    return preexec


class LogTee:
    """Drain a child's stderr pipe into its log file and keep the last lines in memory.

    A failing log write (full disk, /dev/full) is remembered and the draining goes on, so the
    child never blocks on a full pipe and its last words are still here (:meth:`tail`).
    """

    def __init__(self, stream: IO[bytes], path: Path) -> None:
        self.path = path
        self.lines: collections.deque[str] = collections.deque(maxlen=LOG_TAIL_LINES)
        self.write_error: OSError | None = None
        self._stream = stream
        try:
            self._file: IO[bytes] | None = path.open("wb")
        except OSError as exc:
            self._file, self.write_error = None, exc
        self._thread = threading.Thread(target=self._run, name=f"tee {path.name}", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        for raw in iter(self._stream.readline, b""):
            self.lines.append(raw.decode("utf-8", "replace").rstrip("\n"))
            if self._file is not None:
                try:
                    self._file.write(raw)
                    self._file.flush()
                except OSError as exc:
                    self.write_error = exc
                    with contextlib.suppress(OSError):
                        self._file.close()
                    self._file = None

    def close(self, timeout: float = 5.0) -> None:
        """Wait for the child's stderr to end (it has exited), then close the log."""
        self._thread.join(timeout)
        if self._thread.is_alive():  # the child still writes: leave the pipe to the thread
            return
        self._stream.close()
        if self._file is not None:
            with contextlib.suppress(OSError):
                self._file.close()
            self._file = None

    def tail(self) -> str:
        """The last lines, and why the log file misses them if it does."""
        text = "\n".join(self.lines) or "(nothing on stderr)"
        if self.write_error is not None:
            text += f"\n({self.path} could not be written: {self.write_error})"
        return text

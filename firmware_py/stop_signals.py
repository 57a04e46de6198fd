"""SIGINT and SIGTERM as a stop request for the operator tools (``pss record``, ``pss monitor``)."""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable
from typing import Any


def stop_on_signals(stop: threading.Event) -> Callable[[], None]:
    """Make SIGINT and SIGTERM set ``stop``; returns the function that restores the previous
    handlers. Explicit, not Python's KeyboardInterrupt: a process started from a background
    job inherits SIGINT ignored, and Python then installs no KeyboardInterrupt handler (CI
    under `nohup … &` saw `pss record` ignore the Ctrl-C it was sent)."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    previous: dict[signal.Signals, Any] = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        previous[sig] = signal.signal(sig, lambda signum, frame: stop.set())

    def restore() -> None:
        for sig, handler in previous.items():
            signal.signal(sig, handler)

    return restore

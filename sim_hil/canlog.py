"""``pss hil --can-log FILE``: every CAN frame of a HIL run, in a standard log format.

The logger joins the run's bus as one more node (a client of the embedded hub, or the
SocketCAN channel) and writes each frame with python-can's :class:`can.Logger`, which picks
the format by the file's suffix: ``.blf`` (Vector binary logging format), ``.asc`` (Vector
ASCII), ``.log`` (candump), ``.csv``, ``.trc`` (PEAK). The frames are the contract of
``protocol/pss.dbc``, so the file decodes with cantools (``cantools decode``,
``cantools plot``) or any tool that reads these formats and a DBC. Frames are received and
written on python-can's notifier thread in the ``pss hil`` process, never in the plant's or
a controller's.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import can

from firmware_py.errors import PssError
from protocol.bus import BusConfig, open_bus

__all__ = ["LOG_SUFFIXES", "CanLogRecorder", "check_log_path"]

LOG_SUFFIXES = (".blf", ".asc", ".log", ".csv", ".trc")


def check_log_path(path: str | Path) -> Path:
    """``path`` if python-can can write its format; a clear error otherwise."""
    p = Path(path)
    if p.suffix.lower() not in LOG_SUFFIXES:
        raise PssError(
            f"--can-log {p}: unknown log format {p.suffix or '(none)'!r}; "
            f"use one of {', '.join(LOG_SUFFIXES)}"
        )
    return p


class CanLogRecorder:
    """Record every frame on the bus described by ``bus`` into ``path`` until :meth:`stop`.

    Parameters
    ----------
    bus:
        The ``bus:`` mapping the controllers use (:class:`protocol.bus.BusConfig`).
    path:
        Log file; its suffix picks the format (:data:`LOG_SUFFIXES`).
    """

    def __init__(self, bus: Mapping[str, Any], path: str | Path) -> None:
        self.path = check_log_path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._bus = open_bus(BusConfig.from_mapping(dict(bus), prefix="bus"))
        self.frames = 0
        """Frames received so far."""
        try:
            self._logger = can.Logger(str(self.path))
            self._notifier = can.Notifier(self._bus, [self._logger, self._count], timeout=0.1)
        except Exception:
            self._bus.shutdown()
            raise
        self.stopped = False

    def _count(self, msg: can.Message) -> None:
        self.frames += 1

    def stop(self) -> None:
        """Stop receiving, close the file and the bus (idempotent)."""
        if self.stopped:
            return
        self.stopped = True
        try:
            self._notifier.stop()  # stops its listeners too: the log file is closed
        finally:
            self._bus.shutdown()

"""A controller without its bus stays up: a placeholder bus and the reopen back-off.

When the CAN bus cannot be opened at start (the interface is not there yet, a USB adapter is
unplugged, the embedded hub is not up), ``pss controller`` does not exit: it runs its loop on
a :class:`NoBus` (nothing received, nothing sent), reports ``"bus": {"state": "no bus", ...}``
in ``health`` and ``status``, and tries to open the bus again on a back-off schedule
(:class:`BusRetry`: 1 s, then doubling to at most 10 s) until it succeeds. A bus that fails
while running is reopened on the same schedule. Under systemd nothing restarts meanwhile, so
a slow CAN bring-up cannot exhaust the unit's start limit; the loop keeps answering the
watchdog, since it works, and operators see "no bus" instead of a unit that is down.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import can

__all__ = ["RETRY_INITIAL_S", "RETRY_MAX_S", "BusRetry", "NoBus"]

RETRY_INITIAL_S = 1.0
"""First wait before reopening a missing or failed bus, s."""
RETRY_MAX_S = 10.0
"""Longest wait between two attempts, s."""


class NoBus(can.BusABC):
    """The placeholder while the bus is missing: receives nothing; a send raises.

    Parameters
    ----------
    reason:
        Why the bus is missing (the open error), for the reports.
    """

    def __init__(self, reason: str) -> None:
        super().__init__(channel="no bus")
        self.reason = reason
        self.channel_info = f"no bus ({reason})"

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        raise can.CanOperationError(f"no bus: {self.reason}")

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return None, False


@dataclass
class BusRetry:
    """When to try opening the bus again: back-off from :data:`RETRY_INITIAL_S`, doubling to
    :data:`RETRY_MAX_S`, reset by a success.

    All times are monotonic ns from the caller's clock.
    """

    initial_s: float = RETRY_INITIAL_S
    max_s: float = RETRY_MAX_S
    attempts: int = 0
    """Failed attempts since the last success."""
    last_error: str = ""
    delay_s: float = 0.0
    next_ns: int = 0

    def due(self, now_ns: int) -> bool:
        """True when an attempt may be made now."""
        return now_ns >= self.next_ns

    def failed(self, now_ns: int, error: object) -> None:
        """Note a failed attempt at ``now_ns`` and schedule the next one."""
        self.attempts += 1
        self.last_error = str(error)
        self.delay_s = min(self.max_s, self.initial_s * 2 ** (self.attempts - 1))
        self.next_ns = now_ns + round(self.delay_s * 1e9)

    def succeeded(self, now_ns: int) -> None:
        """The bus is open again; the next failure starts a new back-off from ``now_ns``."""
        self.attempts, self.last_error, self.delay_s = 0, "", 0.0
        self.next_ns = now_ns + round(self.initial_s * 1e9)

    def summary(self, now_ns: int, missing: bool) -> dict[str, Any]:
        """The ``bus`` entry of ``health`` and ``status``."""
        out: dict[str, Any] = {"state": "no bus" if missing else "ok"}
        if missing or self.attempts:
            out.update(
                attempts=self.attempts,
                error=self.last_error,
                retry_in_s=round(max(0.0, (self.next_ns - now_ns) / 1e9), 3),
            )
        return out

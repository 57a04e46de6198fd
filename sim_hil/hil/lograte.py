"""Logging for the HIL processes (``pss plant``, ``pss hil``): to stderr, repeats rate-limited.

Libraries repeat themselves: python-can's socketcand client logs "Got incomplete message"
for every TCP segment that splits a frame and "Failed to connect to server" in a tight loop
while a hub is down. :class:`RateLimitFilter` lets the first message from one place in the
code (logger, level, file, line) through, suppresses the repeats for :data:`RATE_LIMIT_S`
and then says how many it suppressed. Messages from different places are never merged;
CRITICAL is never suppressed.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable
from typing import IO

__all__ = ["RATE_LIMIT_S", "RateLimitFilter", "configure_process_logging"]

RATE_LIMIT_S = 10.0
"""Least time between two messages from one place, s."""

FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"


class RateLimitFilter(logging.Filter):
    """Pass one record per call site (logger, level, path, line) per ``interval_s``.

    The next record let through after suppressed ones gets ``" (N similar messages
    suppressed)"`` appended. ``clock`` is injectable (monotonic seconds) for tests.
    """

    def __init__(
        self, interval_s: float = RATE_LIMIT_S, clock: Callable[[], float] = time.monotonic
    ) -> None:
        super().__init__()
        self.interval_s = interval_s
        self._clock = clock
        self._last: dict[tuple[str, int, str, int], float] = {}
        self._suppressed: dict[tuple[str, int, str, int], int] = {}
        self.suppressed_total = 0

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno >= logging.CRITICAL:
            return True
        key = (record.name, record.levelno, record.pathname, record.lineno)
        now = self._clock()
        last = self._last.get(key)
        if last is not None and now - last < self.interval_s:
            self._suppressed[key] = self._suppressed.get(key, 0) + 1
            self.suppressed_total += 1
            return False
        self._last[key] = now
        n = self._suppressed.pop(key, 0)
        if n:
            record.msg = f"{record.getMessage()} ({n} similar messages suppressed)"
            record.args = None
        return True


def configure_process_logging(
    level: int = logging.INFO, stream: IO[str] | None = None, interval_s: float = RATE_LIMIT_S
) -> logging.Handler:
    """Log to ``stream`` (stderr) with a :class:`RateLimitFilter`; returns the handler.

    Replaces the root logger's handlers: this is for a process's ``main``.
    """
    handler = logging.StreamHandler(stream if stream is not None else sys.stderr)
    handler.setFormatter(logging.Formatter(FORMAT))
    handler.addFilter(RateLimitFilter(interval_s))
    root = logging.getLogger()
    for h in list(root.handlers):
        root.removeHandler(h)
    root.addHandler(handler)
    root.setLevel(level)
    return handler

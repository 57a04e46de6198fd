"""Rate limiting for library log messages that a bad bus can repeat without end.

python-can logs some conditions once per occurrence: its socketcand client warns for every
TCP segment that ends inside a frame ("Got incomplete message") and for every line that is
not a frame, so a flood or a misbehaving peer turns into thousands of log lines a second.
:class:`RateLimitFilter` lets the first ``burst`` records of each call site through, then at
most one per ``interval_s``, and says how many it held back when it lets the next one pass.
It is a handler filter: install it on the handlers that receive the library's records
(:func:`rate_limit_library_logs`), so it also sees records propagated from child loggers.

Examples
--------
>>> import logging
>>> f = RateLimitFilter(prefixes=("can",), burst=2, interval_s=10.0, clock=lambda: 0.0)
>>> rec = logging.LogRecord("can.bus", logging.WARNING, "bus.py", 7, "bad", None, None)
>>> [f.filter(rec) for _ in range(4)]
[True, True, False, False]
>>> f.suppressed
2
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterable

__all__ = ["LIBRARY_LOGGERS", "RateLimitFilter", "rate_limit_library_logs"]

LIBRARY_LOGGERS = ("can",)
"""Logger name prefixes of the libraries whose records are rate limited (python-can)."""


class RateLimitFilter(logging.Filter):
    """Pass at most ``burst`` records per call site, then one per ``interval_s``.

    Parameters
    ----------
    prefixes:
        Only records of loggers named by or under these are limited; others always pass.
    burst:
        Records of one call site (logger, file, line) passed before limiting starts.
    interval_s:
        Least time between two passed records of one call site once limited, s.
    clock:
        Monotonic clock, s.
    """

    def __init__(
        self,
        prefixes: Iterable[str] = LIBRARY_LOGGERS,
        *,
        burst: int = 5,
        interval_s: float = 10.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__()
        self.prefixes = tuple(prefixes)
        self.burst = int(burst)
        self.interval_s = float(interval_s)
        self._clock = clock
        self._sites: dict[tuple[str, str, int], list[float]] = {}
        self.suppressed = 0
        """Records held back since start."""

    def _limited(self, name: str) -> bool:
        return any(name == p or name.startswith(p + ".") for p in self.prefixes)

    def filter(self, record: logging.LogRecord) -> bool:
        if not self._limited(record.name):
            return True
        key = (record.name, record.pathname, record.lineno)
        now = self._clock()
        state = self._sites.get(key)
        if state is None:  # [passed, held back since the last pass, time of the last pass]
            if len(self._sites) >= 1024:  # bounded: a flood of call sites cannot grow it
                self._sites.clear()
            state = self._sites[key] = [0.0, 0.0, -float("inf")]
        if state[0] < self.burst or now - state[2] >= self.interval_s:
            held = int(state[1])
            state[0] += 1
            state[1] = 0.0
            state[2] = now
            if held and state[0] > self.burst:
                record.msg = f"{record.getMessage()} ({held} similar messages suppressed)"
                record.args = None
            return True
        state[1] += 1
        self.suppressed += 1
        return False


def rate_limit_library_logs(
    handlers: Iterable[logging.Handler] | None = None,
    *,
    burst: int = 5,
    interval_s: float = 10.0,
) -> RateLimitFilter:
    """Add one :class:`RateLimitFilter` for :data:`LIBRARY_LOGGERS` to ``handlers`` (default:
    the root logger's); returns it (:attr:`RateLimitFilter.suppressed` counts what it held
    back). ``burst`` and ``interval_s`` as in :class:`RateLimitFilter`."""
    flt = RateLimitFilter(LIBRARY_LOGGERS, burst=burst, interval_s=interval_s)
    for handler in logging.getLogger().handlers if handlers is None else handlers:
        handler.addFilter(flt)
    return flt

"""The loop's clock: monotonic time and sleeping until an absolute deadline.

:class:`Clock` is the interface; :class:`MonotonicClock` is the real one (``CLOCK_MONOTONIC``,
the clock of :func:`time.monotonic_ns`, with ``clock_nanosleep(TIMER_ABSTIME)`` through
ctypes since CPython has no binding for it); :class:`FakeClock` is the in-memory twin that
tests drive: time moves only when the loop sleeps or the test advances it.

Why absolute deadlines: a relative ``sleep(period − elapsed)`` adds the wake-up latency of
every cycle to the schedule and drifts; sleeping until ``t0 + k·period`` does not.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import os
import time
from collections import deque
from collections.abc import Callable, Iterable
from typing import Protocol

__all__ = ["CLOCK_MONOTONIC", "TIMER_ABSTIME", "Clock", "FakeClock", "MonotonicClock"]

CLOCK_MONOTONIC = 1
TIMER_ABSTIME = 1
_NS = 1_000_000_000


class Clock(Protocol):
    """Monotonic time in nanoseconds and an absolute sleep on the same time base."""

    def now_ns(self) -> int:
        """Current monotonic time, ns."""
        ...

    def sleep_until(self, deadline_ns: int) -> None:
        """Return at or after ``deadline_ns`` (at once if it has passed)."""
        ...


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def _load_clock_nanosleep() -> Callable[..., int] | None:
    name = ctypes.util.find_library("c") or "libc.so.6"
    try:
        libc = ctypes.CDLL(name, use_errno=True)
        fn = libc.clock_nanosleep
    except (OSError, AttributeError):
        return None
    fn.argtypes = [
        ctypes.c_int,
        ctypes.c_int,
        ctypes.POINTER(_Timespec),
        ctypes.POINTER(_Timespec),
    ]
    fn.restype = ctypes.c_int
    return fn


class MonotonicClock:
    """The real clock: ``CLOCK_MONOTONIC`` and ``clock_nanosleep(TIMER_ABSTIME)``.

    ``clock_nanosleep`` returns the error number itself (it does not set ``errno``); on
    ``EINTR`` (a signal arrived, e.g. SIGTERM, whose Python handler then runs) it sleeps
    again until the same absolute deadline. Where libc lacks the call (not Linux), it falls
    back to :func:`time.sleep` of the remaining time, which is coarser.

    Parameters
    ----------
    use_clock_nanosleep:
        False forces the :func:`time.sleep` fallback (for comparisons in benchmarks).
    """

    def __init__(self, use_clock_nanosleep: bool = True) -> None:
        self._nanosleep = _load_clock_nanosleep() if use_clock_nanosleep else None
        self._ts = _Timespec()
        self._ts_ref = ctypes.byref(self._ts)
        self.interruptions = 0
        """EINTR returns seen (each followed by a retry)."""

    @property
    def absolute(self) -> bool:
        """True when sleeping through ``clock_nanosleep(TIMER_ABSTIME)``."""
        return self._nanosleep is not None

    def now_ns(self) -> int:
        """``time.monotonic_ns()``."""
        return time.monotonic_ns()

    def sleep_until(self, deadline_ns: int) -> None:
        """Sleep until ``deadline_ns`` on ``CLOCK_MONOTONIC``; retries on EINTR."""
        fn = self._nanosleep
        if fn is None:
            while (left := deadline_ns - time.monotonic_ns()) > 0:
                time.sleep(left / 1e9)
            return
        self._ts.tv_sec, self._ts.tv_nsec = divmod(deadline_ns, _NS)
        while True:
            rc = fn(CLOCK_MONOTONIC, TIMER_ABSTIME, self._ts_ref, None)
            if rc == 0:
                return
            if rc == errno.EINTR:
                self.interruptions += 1
                continue
            raise OSError(rc, f"clock_nanosleep: {os.strerror(rc)}")


class FakeClock:
    """In-memory clock for tests: time moves only by :meth:`sleep_until` and :meth:`advance`.

    Parameters
    ----------
    start_ns:
        Initial time, ns.
    wake_latency_ns:
        Added to every wake-up after the deadline (a constant scheduling latency), ns.

    Examples
    --------
    >>> clock = FakeClock(start_ns=1_000)
    >>> clock.jump_on_next_sleep(5_000)
    >>> clock.sleep_until(2_000); clock.now_ns()
    7000
    """

    def __init__(self, start_ns: int = 0, wake_latency_ns: int = 0) -> None:
        self._t = int(start_ns)
        self.wake_latency_ns = int(wake_latency_ns)
        self._jumps: deque[int] = deque()
        self.sleeps: list[int] = []
        """Every deadline passed to :meth:`sleep_until`, in order."""

    def now_ns(self) -> int:
        """Current fake time, ns."""
        return self._t

    def sleep_until(self, deadline_ns: int) -> None:
        """Move to ``deadline_ns`` (if later), plus the wake latency and any scheduled jump."""
        self.sleeps.append(deadline_ns)
        self._t = max(self._t, int(deadline_ns)) + self.wake_latency_ns
        if self._jumps:
            self._t += self._jumps.popleft()

    def advance(self, ns: int) -> None:
        """Let ``ns`` pass (execution time, a stall) without sleeping."""
        if ns < 0:
            raise ValueError("time does not run backwards")
        self._t += int(ns)

    def jump_on_next_sleep(self, *ns: int) -> None:
        """Make the next wake-ups late by these amounts, ns (one per sleep)."""
        self._jumps.extend(int(n) for n in ns)

    def jumps_pending(self) -> Iterable[int]:
        """Scheduled late wake-ups not yet used."""
        return tuple(self._jumps)

"""Deadline statistics of a fixed-rate loop: wake-up latency, execution time, overruns, misses.

Recording is O(1) and allocation-free (two preallocated ring buffers of ``window`` samples);
percentiles are computed on demand from the window, for telemetry or a final report.
"""

from __future__ import annotations

import math
from array import array
from typing import Any

__all__ = ["DeadlineStats", "percentile"]


def percentile(sorted_values: list[int], q: float) -> float:
    """The ``q``-quantile (0..1) of sorted values by linear interpolation; NaN if empty."""
    n = len(sorted_values)
    if n == 0:
        return math.nan
    pos = q * (n - 1)
    lo = math.floor(pos)
    hi = min(lo + 1, n - 1)
    return sorted_values[lo] + (sorted_values[hi] - sorted_values[lo]) * (pos - lo)


class DeadlineStats:
    """Per-cycle timing of the control loop.

    Parameters
    ----------
    period_ns:
        Loop period, ns.
    window:
        Cycles kept for the percentiles (the newest ones); maxima and counts cover all cycles.

    Attributes
    ----------
    cycles:
        Cycles run.
    overruns:
        Cycles that ended after their deadline (the start of the next period).
    missed:
        Period slots skipped without a cycle (late wake-ups and overruns), never run late.
    latency_max_ns, exec_max_ns:
        Largest wake-up latency and execution time since start (or :meth:`reset`), ns.
    io_max_ns:
        Largest input-to-output latency (:meth:`record_io`) since start, ns.
    """

    def __init__(self, period_ns: int, window: int = 4096) -> None:
        if window < 1:
            raise ValueError("window must be ≥ 1")
        self.period_ns = int(period_ns)
        self.window = int(window)
        self._lat = array("q", bytes(8 * self.window))
        self._exe = array("q", bytes(8 * self.window))
        self._io = array("q", bytes(8 * self.window))
        self.reset()

    def reset(self) -> None:
        """Forget everything recorded."""
        self.cycles = 0
        self.overruns = 0
        self.missed = 0
        self.latency_max_ns = 0
        self.exec_max_ns = 0
        self.io_max_ns = 0
        self.io_count = 0
        self._i = 0
        self._n = 0
        self._io_i = 0
        self._io_n = 0

    def record(self, latency_ns: int, exec_ns: int, overrun: bool, missed: int) -> None:
        """Enter one cycle: wake-up latency, execution time, overrun and slots skipped."""
        i = self._i
        self._lat[i] = latency_ns
        self._exe[i] = exec_ns
        self._i = i + 1 if i + 1 < self.window else 0
        if self._n < self.window:
            self._n += 1
        self.cycles += 1
        if overrun:
            self.overruns += 1
        self.missed += missed
        if latency_ns > self.latency_max_ns:
            self.latency_max_ns = latency_ns
        if exec_ns > self.exec_max_ns:
            self.exec_max_ns = exec_ns

    def record_io(self, io_ns: int) -> None:
        """Enter one input-to-output latency: from reading the sample used off the bus to
        the return of the command frame's send, ns (cycles without a new sample have none).
        """
        i = self._io_i
        self._io[i] = io_ns
        self._io_i = i + 1 if i + 1 < self.window else 0
        if self._io_n < self.window:
            self._io_n += 1
        self.io_count += 1
        if io_ns > self.io_max_ns:
            self.io_max_ns = io_ns

    def io_latencies_ns(self) -> list[int]:
        """Input-to-output latencies in the window, oldest first, ns."""
        if self._io_n < self.window:
            return list(self._io[: self._io_n])
        return list(self._io[self._io_i :]) + list(self._io[: self._io_i])

    def latencies_ns(self) -> list[int]:
        """Wake-up latencies in the window, oldest first, ns."""
        return self._ordered(self._lat)

    def exec_times_ns(self) -> list[int]:
        """Execution times in the window, oldest first, ns."""
        return self._ordered(self._exe)

    def _ordered(self, buf: array[int]) -> list[int]:
        if self._n < self.window:
            return list(buf[: self._n])
        return list(buf[self._i :]) + list(buf[: self._i])

    def summary(self) -> dict[str, Any]:
        """Percentiles (µs, over the window), maxima (µs, all cycles) and counts.

        Keys: ``cycles``, ``overruns``, ``missed``, ``missed_fraction``, ``window``,
        ``latency_us``, ``exec_us`` and ``io_us`` (input-to-output, see :meth:`record_io`),
        each with ``p50``, ``p99``, ``p999``, ``max``; ``io_count``.
        """
        out: dict[str, Any] = {
            "cycles": self.cycles,
            "overruns": self.overruns,
            "missed": self.missed,
            "missed_fraction": self.missed / max(1, self.cycles + self.missed),
            "window": self._n,
            "period_us": self.period_ns / 1e3,
            "io_count": self.io_count,
        }
        for key, values, peak in (
            ("latency_us", self.latencies_ns(), self.latency_max_ns),
            ("exec_us", self.exec_times_ns(), self.exec_max_ns),
            ("io_us", self.io_latencies_ns(), self.io_max_ns),
        ):
            values.sort()
            out[key] = {
                "p50": percentile(values, 0.5) / 1e3,
                "p99": percentile(values, 0.99) / 1e3,
                "p999": percentile(values, 0.999) / 1e3,
                "max": peak / 1e3,
            }
        return out

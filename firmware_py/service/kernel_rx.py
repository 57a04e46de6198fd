"""What SocketCAN's kernel tells the receive path: when a frame arrived, and what it dropped.

**Receive timestamps.** The kernel stamps every frame when it enters the socket's receive
queue (``SO_TIMESTAMPNS``; python-can's SocketCAN bus hands it over as ``msg.timestamp``),
so a frame's age is known even when it waited in the queue: behind a burst, or while the
loop was late. The stamp is wall-clock time (CLOCK_REALTIME), while every deadline and age
of the service is on CLOCK_MONOTONIC, and the wall clock can be stepped (NTP, an operator,
a GPS receiver coming up). :class:`KernelRx` therefore never compares a stamp with a
monotonic time directly. At the start of each drain it measures the offset between the two
clocks, ``offset = CLOCK_REALTIME − CLOCK_MONOTONIC`` (the midpoint of two wall-clock reads
around one monotonic read, the smallest of up to three tries, so a preemption between the
reads does not enter it), and maps each stamp to the monotonic clock as ``arrival =
stamp − offset``. This is exact while the offset does not change between the stamp and the
read; the offset only drifts by the slew NTP applies (at most 500 ppm: 25 µs per 50 ms
period), and a step is detected by comparing it with the previous drain's and with a
second measurement when the tick's sample is judged (:meth:`KernelRx.settle`). A change
beyond :data:`STEP_TOLERANCE_NS` means the wall clock was stepped; then, and until a drain
has emptied the queue after it (every frame left from before the step is read by then),
the stamps are not used and the age falls back to the read time on the monotonic clock,
the behaviour without kernel stamps (counted: ``rx_clock_steps``). An arrival later than
the read (impossible; a stamp from a clock stepped back) is not used either. Where the
bus is not SocketCAN (the embedded hub's TCP client, python-can's ``virtual``), there are
no kernel stamps and the read time is the age reference, as before.

**Receive-queue drops.** When the queue is full (``SO_RCVBUF``, about 200 kB by default,
some hundreds of frames) the kernel drops further frames and counts them per socket.
python-can asks for no ``SO_RXQ_OVFL`` ancillary data (and would reject it: it expects the
timestamp alone), so the count is read with ``getsockopt(SOL_SOCKET, SO_MEMINFO)``
(``SK_MEMINFO_DROPS``, Linux ≥ 4.12) once per drain; the new drops are counted
(``rx_queue_drops``) and logged once.
"""

from __future__ import annotations

import logging
import math
import socket
import struct
import time
from array import array
from collections.abc import Callable
from typing import Any

import can

__all__ = [
    "STEP_TOLERANCE_NS",
    "AgeStats",
    "KernelRx",
    "socket_drops",
]

_LOG = logging.getLogger("firmware_py.service.receive")

STEP_TOLERANCE_NS = 1_000_000
"""A change of CLOCK_REALTIME − CLOCK_MONOTONIC beyond this (plus the measurement's own
uncertainty) between two measurements is a step of the wall clock, ns."""
_READ_SPREAD_NS = 50_000
"""A clock-offset measurement whose wall-clock reads are this close is taken at once, ns."""
SO_MEMINFO = getattr(socket, "SO_MEMINFO", 55)
"""``SO_MEMINFO`` (asm-generic/socket.h); older Pythons do not export it."""
_SK_MEMINFO_VARS = 9
_SK_MEMINFO_DROPS = 8


def socket_drops(sock: socket.socket) -> int | None:
    """Frames the kernel dropped on ``sock`` since it was opened (``SK_MEMINFO_DROPS``), or
    None where the kernel does not say."""
    try:
        raw = sock.getsockopt(socket.SOL_SOCKET, SO_MEMINFO, 4 * _SK_MEMINFO_VARS)
    except (OSError, ValueError):
        return None
    if len(raw) < 4 * _SK_MEMINFO_VARS:
        return None
    return int(struct.unpack_from(f"={_SK_MEMINFO_VARS}I", raw)[_SK_MEMINFO_DROPS])


def _socketcan_socket(bus: can.BusABC) -> socket.socket | None:
    """The raw CAN socket of a python-can SocketCAN bus, None for any other bus."""
    try:
        from can.interfaces.socketcan import SocketcanBus
    except ImportError:  # pragma: no cover - not Linux
        return None
    if isinstance(bus, SocketcanBus):
        sock = getattr(bus, "socket", None)
        return sock if isinstance(sock, socket.socket) else None
    return None


class KernelRx:
    """Kernel receive timestamps (mapped to the monotonic clock) and queue drops of one bus.

    Parameters
    ----------
    mono_ns:
        The loop's monotonic clock, ns.
    wall_ns:
        CLOCK_REALTIME, ns (``time.time_ns``; injected by tests).
    enabled:
        Use kernel timestamps where the bus is SocketCAN (default); False: never.
    socket_of:
        The bus's raw CAN socket, or None for a bus without kernel stamps (the SocketCAN
        bus's by default; injected by tests).

    Attributes
    ----------
    clock_steps:
        Wall-clock steps detected.
    """

    def __init__(
        self,
        mono_ns: Callable[[], int],
        wall_ns: Callable[[], int] = time.time_ns,
        *,
        enabled: bool = True,
        socket_of: Callable[[can.BusABC], socket.socket | None] | None = None,
    ) -> None:
        self._socket_of = socket_of if socket_of is not None else _socketcan_socket
        self._mono = mono_ns
        self._wall = wall_ns
        self.enabled = enabled
        self._bus: can.BusABC | None = None
        self._sock: socket.socket | None = None
        self._drops_seen: int | None = None
        self._offset: int | None = None
        self._spread = 0
        self._trusted = True
        self.stamping = False
        """The bus of the current drain gives kernel timestamps and they are trusted."""
        self.clock_steps = 0
        self._drops_logged = False

    def _measure(self) -> tuple[int, int]:
        """(CLOCK_REALTIME − monotonic, uncertainty), ns."""
        best: tuple[int, int] | None = None
        for _ in range(3):
            w1 = self._wall()
            m = self._mono()
            w2 = self._wall()
            spread = abs(w2 - w1)
            if best is None or spread < best[1]:
                best = ((w1 + w2) // 2 - m, spread)
            if spread <= _READ_SPREAD_NS:
                break
        assert best is not None
        return best

    def _stepped(self, offset: int, spread: int) -> bool:
        if self._offset is None:
            return False
        return abs(offset - self._offset) > STEP_TOLERANCE_NS + spread + self._spread

    def begin(self, bus: can.BusABC) -> int:
        """Start a drain of ``bus``: measure the clock offset, look for a step; returns the
        frames the kernel dropped on the bus's socket since the last call (0 if unknown)."""
        if bus is not self._bus:
            self._bus = bus
            self._sock = self._socket_of(bus)
            self._drops_seen = None
        new_drops = 0
        if self._sock is not None:
            drops = socket_drops(self._sock)
            if drops is not None:
                if self._drops_seen is not None and drops > self._drops_seen:
                    new_drops = drops - self._drops_seen
                    if not self._drops_logged:
                        self._drops_logged = True
                        _LOG.warning(
                            "the kernel dropped %d frames: the socket's receive queue "
                            "overflowed (counted in rx_queue_drops, further drops not logged)",
                            new_drops,
                        )
                self._drops_seen = drops
        if not self.enabled or self._sock is None:
            self.stamping = False
            return new_drops
        offset, spread = self._measure()
        if self._stepped(offset, spread):
            self.clock_steps += 1
            self._trusted = False
            _LOG.warning(
                "the wall clock was stepped by %.3f ms: sample ages from the read time until "
                "the receive queue is emptied",
                (offset - (self._offset or 0)) / 1e6,
            )
        self._offset, self._spread = offset, spread
        self.stamping = self._trusted
        return new_drops

    def arrival_ns(self, msg: can.Message, read_ns: int) -> int | None:
        """When ``msg`` entered the socket's queue, monotonic ns; None when not known (no
        kernel stamps, untrusted after a clock step, a stamp later than the read)."""
        if not self.stamping or self._offset is None:
            return None
        stamp = msg.timestamp
        if not math.isfinite(stamp) or stamp <= 0.0:
            return None
        arrival = round(stamp * 1e9) - self._offset
        if arrival > read_ns + self._spread:
            return None
        return min(arrival, read_ns)

    def settle(self, emptied: bool) -> bool:
        """End the tick's judging: True when this drain's stamps stand (no step since
        :meth:`begin`). After a step the stamps come back once a drain emptied the queue."""
        if not self.stamping:
            if emptied and self._sock is not None and self.enabled:
                self._trusted = True  # the frames from before the step are all read
            return False
        offset, spread = self._measure()
        if self._stepped(offset, spread):
            self.clock_steps += 1
            self._trusted = False
            self._offset, self._spread = offset, spread
            return False
        return True


class AgeStats:
    """Ages of the samples used, at the time of use (a ring of the newest ``window``), ns."""

    def __init__(self, window: int = 4096) -> None:
        self.window = window
        self._buf = array("q", bytes(8 * window))
        self._i = 0
        self._n = 0
        self.count = 0
        self.kernel = 0
        """Of ``count``, the samples aged from their kernel receive timestamp."""
        self.max_ns = 0

    def record(self, age_ns: int, kernel: bool) -> None:
        """Enter the age of one sample used."""
        self._buf[self._i] = age_ns
        self._i = (self._i + 1) % self.window
        self._n = min(self._n + 1, self.window)
        self.count += 1
        self.kernel += kernel
        self.max_ns = max(self.max_ns, age_ns)

    def summary(self) -> dict[str, Any]:
        """``count``, ``kernel_stamped``, and p50/p99/max in µs (percentiles over the window)."""
        values = sorted(self._buf[: self._n])

        def q(p: float) -> float:
            return values[min(len(values) - 1, int(p * len(values)))] / 1e3 if values else math.nan

        return {
            "count": self.count,
            "kernel_stamped": self.kernel,
            "p50_us": q(0.5),
            "p99_us": q(0.99),
            "max_us": self.max_ns / 1e3,
        }

"""A fault-injecting wrapper around any python-can bus, for tests and HIL scenarios.

:class:`FaultInjectingBus` sits on one side of a link and, per frame, drops it, inverts its
E2E CRC byte, duplicates it or holds it back by a fixed delay. Random choices come from a
seeded :class:`random.Random`, three draws per frame in a fixed order, so a run is
reproducible and changing one probability leaves the other faults' pattern unchanged. No
thread is started: delayed frames are released by later ``recv``/``send`` calls or by
:meth:`FaultInjectingBus.release_due`, judged against an injectable monotonic clock.

Examples
--------
>>> import can
>>> inner = can.Bus(interface="virtual", channel="faults-doc", ignore_config=True)
>>> peer = can.Bus(interface="virtual", channel="faults-doc", ignore_config=True)
>>> bus = FaultInjectingBus(inner, FaultConfig(drop=1.0), direction="send")
>>> bus.send(can.Message(arbitration_id=0x101, data=bytes(8), is_extended_id=False))
>>> peer.recv(timeout=0) is None, bus.stats.dropped
(True, 1)
>>> bus.shutdown(); peer.shutdown()
"""

from __future__ import annotations

import copy
import heapq
import math
import random
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal

import can

from protocol.errors import ConfigError

__all__ = ["CRC_BYTE", "FaultConfig", "FaultInjectingBus", "FaultStats"]

CRC_BYTE = 0
"""Payload byte that holds the AUTOSAR E2E Profile 2 CRC (``E2E_CRC`` in ``pss.dbc``)."""

Direction = Literal["send", "receive"]


def _check_fraction(name: str, value: object) -> None:
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0.0 <= value <= 1.0:
        raise ConfigError(name, f"must be a fraction in 0..1, got {value!r}")


@dataclass(frozen=True, slots=True)
class FaultConfig:
    """Faults applied to each frame passing the wrapper.

    Parameters
    ----------
    drop:
        Probability that a frame is lost, 0..1 (1 is a blackout).
    duplicate:
        Probability that a frame is delivered twice, 0..1.
    corrupt_crc:
        Probability that the CRC byte (byte 0) is inverted, 0..1; the frame then fails the
        E2E check.
    delay_s:
        Extra latency of every frame, seconds, ≥ 0.
    """

    drop: float = 0.0
    duplicate: float = 0.0
    corrupt_crc: float = 0.0
    delay_s: float = 0.0

    def __post_init__(self) -> None:
        _check_fraction("drop", self.drop)
        _check_fraction("duplicate", self.duplicate)
        _check_fraction("corrupt_crc", self.corrupt_crc)
        d = self.delay_s
        if isinstance(d, bool) or not isinstance(d, int | float) or not math.isfinite(d) or d < 0:
            raise ConfigError("delay_s", f"must be a finite number of seconds ≥ 0, got {d!r}")


@dataclass(slots=True)
class FaultStats:
    """Counts of what the wrapper did, in frames."""

    seen: int = 0
    """Frames offered to the wrapper."""
    dropped: int = 0
    corrupted: int = 0
    duplicated: int = 0
    """Extra copies delivered."""
    delayed: int = 0
    """Copies held back by ``delay_s``."""


class FaultInjectingBus(can.BusABC):
    """A :class:`can.BusABC` that forwards to ``inner`` with faults on one direction.

    Parameters
    ----------
    inner:
        The real bus.
    faults:
        Initial faults; change them at run time through :attr:`faults`.
    direction:
        ``"send"``: faults hit frames this node transmits; ``"receive"``: frames it receives.
    seed:
        Seed of the random generator.
    clock_ns:
        Monotonic clock in nanoseconds that times the delay.
    owns_inner:
        Shut ``inner`` down with this bus.
    """

    def __init__(
        self,
        inner: can.BusABC,
        faults: FaultConfig | None = None,
        *,
        direction: Direction = "receive",
        seed: int = 0,
        clock_ns: Callable[[], int] = time.monotonic_ns,
        owns_inner: bool = True,
    ) -> None:
        if direction not in ("send", "receive"):
            raise ConfigError("direction", f"must be 'send' or 'receive', got {direction!r}")
        self.inner = inner
        self.faults = faults if faults is not None else FaultConfig()
        self.direction: Direction = direction
        self.stats = FaultStats()
        self.channel_info = f"faults({direction}) over {inner.channel_info}"
        self._rng = random.Random(seed)
        self._clock_ns = clock_ns
        self._owns_inner = owns_inner
        self._held: list[tuple[int, int, can.Message]] = []
        self._seq = 0
        super().__init__(channel=inner.channel_info)

    @property
    def held(self) -> int:
        """Frames currently held back by the delay."""
        return len(self._held)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Transmit ``msg``, through the faults when ``direction == "send"``."""
        if self.direction != "send":
            self.inner.send(msg, timeout)
            return
        self.release_due(timeout)
        for copy_ in self._inject(msg):
            self._hold(copy_)
        self.release_due(timeout)

    def release_due(self, timeout: float | None = None) -> int:
        """Transmit held frames whose delay has passed (send direction); return how many."""
        if self.direction != "send":
            return 0
        released = 0
        now = self._clock_ns()
        while self._held and self._held[0][0] <= now:
            _, _, msg = heapq.heappop(self._held)
            self.inner.send(msg, timeout)
            released += 1
        return released

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self.direction == "send":
            self.release_due()
            return self.inner.recv(timeout), False
        due = self._pop_due()
        if due is not None:
            return due, False
        wait = timeout
        if self._held:
            until = max(0.0, (self._held[0][0] - self._clock_ns()) / 1e9)
            wait = until if wait is None else min(wait, until)
        msg = self.inner.recv(timeout=wait)
        if msg is not None:
            for copy_ in self._inject(msg):
                self._hold(copy_)
        return self._pop_due(), False

    def shutdown(self) -> None:
        """Shut down (and ``inner`` too, when owned); held frames are discarded."""
        self._held.clear()
        if self._owns_inner:
            self.inner.shutdown()
        super().shutdown()

    def _inject(self, msg: can.Message) -> list[can.Message]:
        cfg = self.faults
        r_drop, r_corrupt, r_dup = self._rng.random(), self._rng.random(), self._rng.random()
        self.stats.seen += 1
        if r_drop < cfg.drop:
            self.stats.dropped += 1
            return []
        out = copy.deepcopy(msg)
        if r_corrupt < cfg.corrupt_crc and len(out.data) > CRC_BYTE:
            out.data[CRC_BYTE] ^= 0xFF
            self.stats.corrupted += 1
        copies = [out]
        if r_dup < cfg.duplicate:
            copies.append(copy.deepcopy(out))
            self.stats.duplicated += 1
        return copies

    def _hold(self, msg: can.Message) -> None:
        delay_ns = round(self.faults.delay_s * 1e9)
        if delay_ns > 0:
            self.stats.delayed += 1
        heapq.heappush(self._held, (self._clock_ns() + delay_ns, self._seq, msg))
        self._seq += 1

    def _pop_due(self) -> can.Message | None:
        if self._held and self._held[0][0] <= self._clock_ns():
            return heapq.heappop(self._held)[2]
        return None

"""The receive path on its own: drain budget, sample age, E2E bookkeeping."""

from __future__ import annotations

import itertools
from collections.abc import Iterator

import can
import pytest

from firmware_py.service.counters import ServiceCounters
from firmware_py.service.receive import InputReceiver
from protocol.codec import default_codec
from protocol.e2e import E2EState
from protocol.frames import PssInput

CODEC = default_codec()
_channels = itertools.count()


def _frame(counter: int, dw: float = 1e-4, unit: int = 1) -> can.Message:
    return CODEC.encode(PssInput(0.0, dw, 1.0), unit=unit, counter=counter)


@pytest.fixture
def pair() -> Iterator[tuple[can.BusABC, can.BusABC]]:
    channel = f"service-receive-{next(_channels)}"
    a = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    b = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    yield a, b
    a.shutdown()
    b.shutdown()


def _valid_receiver(counters: ServiceCounters, age_limit_ns: int = 10**9) -> InputReceiver:
    rx = InputReceiver(1, counters, lambda: 0, age_limit_ns)
    for c in range(3):  # NODATA → INIT → VALID
        rx.accept(_frame(c), 0)
        rx.end_tick(0)
    assert rx.state is E2EState.VALID
    return rx


def test_sample_older_than_the_limit_is_not_used() -> None:
    counters = ServiceCounters()
    rx = _valid_receiver(counters, age_limit_ns=1000)
    rx.accept(_frame(3), 5_000)
    assert rx.end_tick(6_000) is not None
    rx.accept(_frame(4), 5_000)
    assert rx.end_tick(6_001) is None
    assert counters.stale_samples == 1


def test_newest_usable_frame_wins_and_samples_do_not_carry_over() -> None:
    counters = ServiceCounters()
    rx = _valid_receiver(counters)
    rx.accept(_frame(3, 1e-4), 10)
    rx.accept(_frame(4, 2e-4), 20)
    sample = rx.end_tick(30)
    assert sample is not None and sample.counter == 4 and sample.rx_ns == 20
    assert rx.end_tick(40) is None  # nothing new: NONEWDATA, no stale reuse
    assert counters.timeouts == 1


def test_drain_stops_at_its_budget_and_leaves_the_rest(
    pair: tuple[can.BusABC, can.BusABC],
) -> None:
    plant, ctl = pair
    ticks = itertools.count()
    counters = ServiceCounters()
    rx = InputReceiver(1, counters, lambda: next(ticks), 10**9)
    for c in range(6):
        plant.send(_frame(c))
    assert rx.drain(ctl, budget_end_ns=2) == 3  # the clock reads 0, 1, 2
    assert counters.rx_budget_exhausted == 1
    assert rx.drain(ctl, budget_end_ns=10**6) == 3
    assert counters.rx_frames == 6


def test_frame_errors_of_the_stream_enter_the_e2e_window() -> None:
    counters = ServiceCounters()
    rx = _valid_receiver(counters)
    bad = _frame(3)
    bad.data[0] ^= 0xFF
    rx.accept(bad, 0)
    rx.accept(can.Message(arbitration_id=0x101, data=bytes(5), is_extended_id=False), 0)
    rx.end_tick(0)
    assert rx.state is E2EState.INVALID
    assert (counters.crc_errors, counters.length_errors, counters.e2e_invalid_entries) == (1, 1, 1)
    # Errors on other IDs (here: another unit's) leave this stream's window alone.
    rx2 = _valid_receiver(ServiceCounters())
    other = _frame(3, unit=2)
    other.data[0] ^= 0xFF
    rx2.accept(other, 0)
    rx2.accept(_frame(3), 0)
    rx2.end_tick(0)
    assert rx2.state is E2EState.VALID

"""The clocks (real clock_nanosleep with EINTR retry, the fake twin) and DeadlineStats."""

from __future__ import annotations

import math
import signal
import time
from types import FrameType

import pytest

from firmware_py.service.clock import FakeClock, MonotonicClock
from firmware_py.service.stats import DeadlineStats, percentile


def test_fake_clock_moves_only_when_told() -> None:
    clock = FakeClock(start_ns=100, wake_latency_ns=5)
    assert clock.now_ns() == 100
    clock.sleep_until(50)  # past: returns at once (plus latency)
    assert clock.now_ns() == 105
    clock.sleep_until(1_000)
    assert clock.now_ns() == 1_005
    clock.jump_on_next_sleep(10_000, 20)
    assert tuple(clock.jumps_pending()) == (10_000, 20)
    clock.sleep_until(2_000)
    clock.sleep_until(2_000)
    assert clock.now_ns() == 12_005 + 5 + 20
    clock.advance(7)
    assert clock.now_ns() == 12_037
    assert clock.sleeps == [50, 1_000, 2_000, 2_000]
    with pytest.raises(ValueError):
        clock.advance(-1)


def test_monotonic_clock_sleeps_to_an_absolute_deadline() -> None:
    clock = MonotonicClock()
    assert clock.absolute
    start = clock.now_ns()
    deadline = start + 20_000_000
    clock.sleep_until(deadline)
    woke = time.monotonic_ns()
    assert woke >= deadline  # how late it wakes is a benchmark (benchmarks/loop_latency.py)
    slept = woke - start  # the reference: a 20 ms sleep, measured here
    before = time.monotonic_ns()
    clock.sleep_until(before - 1_000_000)  # in the past: returns at once; read as a relative
    assert time.monotonic_ns() - before < 10 * slept  # time it would sleep for ~uptime


def test_monotonic_clock_retries_after_eintr() -> None:
    hits: list[int] = []

    def on_alarm(signum: int, frame: FrameType | None) -> None:
        hits.append(signum)

    old = signal.signal(signal.SIGALRM, on_alarm)
    try:
        clock = MonotonicClock()
        deadline = clock.now_ns() + 60_000_000
        signal.setitimer(signal.ITIMER_REAL, 0.01)  # interrupts the sleep after 10 ms
        clock.sleep_until(deadline)
        assert time.monotonic_ns() >= deadline  # slept on to the same deadline
        assert clock.interruptions >= 1 and hits
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def test_relative_sleep_fallback() -> None:
    clock = MonotonicClock(use_clock_nanosleep=False)
    assert not clock.absolute
    deadline = clock.now_ns() + 5_000_000
    clock.sleep_until(deadline)
    assert time.monotonic_ns() >= deadline


def test_percentile_interpolates() -> None:
    assert math.isnan(percentile([], 0.5))
    assert percentile([7], 0.99) == 7
    assert percentile([0, 10], 0.5) == 5
    assert percentile(list(range(101)), 0.99) == pytest.approx(99.0)


def test_deadline_stats_window_and_summary() -> None:
    stats = DeadlineStats(period_ns=1_000_000, window=4)
    for i in range(6):
        stats.record(latency_ns=i * 1000, exec_ns=10_000 + i, overrun=i == 5, missed=2 * (i == 5))
    assert stats.latencies_ns() == [2000, 3000, 4000, 5000]  # the newest four, oldest first
    assert stats.exec_times_ns() == [10_002, 10_003, 10_004, 10_005]
    s = stats.summary()
    assert (s["cycles"], s["overruns"], s["missed"], s["window"]) == (6, 1, 2, 4)
    assert s["missed_fraction"] == pytest.approx(2 / 8)
    assert s["latency_us"]["max"] == 5.0 and s["latency_us"]["p50"] == 3.5
    assert s["exec_us"]["max"] == pytest.approx(10.005)
    stats.reset()
    assert stats.summary()["cycles"] == 0 and math.isnan(stats.summary()["latency_us"]["p50"])
    with pytest.raises(ValueError):
        DeadlineStats(1, window=0)


def test_io_latency_window_is_separate_from_the_cycles() -> None:
    stats = DeadlineStats(period_ns=1_000_000, window=3)
    stats.record(0, 10, False, 0)
    for v in (5_000, 1_000, 9_000, 2_000):
        stats.record_io(v)
    assert stats.io_latencies_ns() == [1_000, 9_000, 2_000]  # newest three, oldest first
    s = stats.summary()
    assert s["io_count"] == 4 and s["cycles"] == 1
    assert s["io_us"]["max"] == 9.0 and s["io_us"]["p50"] == 2.0
    stats.reset()
    assert stats.summary()["io_count"] == 0 and math.isnan(stats.summary()["io_us"]["p50"])

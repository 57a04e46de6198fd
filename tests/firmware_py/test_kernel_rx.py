"""Kernel receive timestamps onto the monotonic clock (:mod:`firmware_py.service.kernel_rx`),
with clocks and stamps chosen by the test (the SocketCAN path itself: tests/vcan)."""

from __future__ import annotations

import socket

import can
import pytest

from firmware_py.service.kernel_rx import STEP_TOLERANCE_NS, AgeStats, KernelRx, socket_drops

OFFSET = 1_700_000_000 * 10**9  # CLOCK_REALTIME − CLOCK_MONOTONIC of the fake clocks


class Clocks:
    def __init__(self) -> None:
        self.mono = 10**12
        self.step = 0
        self.jitter: list[int] = []

    def mono_ns(self) -> int:
        return self.mono

    def wall_ns(self) -> int:
        return self.mono + OFFSET + self.step + (self.jitter.pop(0) if self.jitter else 0)


@pytest.fixture
def sock() -> socket.socket:
    a, b = socket.socketpair()
    b.close()
    return a


def _krx(clocks: Clocks, sock: socket.socket | None) -> KernelRx:
    return KernelRx(clocks.mono_ns, clocks.wall_ns, socket_of=lambda bus: sock)


def _msg(wall_ns: int) -> can.Message:
    return can.Message(arbitration_id=0x101, data=bytes(8), timestamp=wall_ns / 1e9)


class _NoBus(can.BusABC):
    """Stands for a bus; which socket it has is what ``socket_of`` says."""

    def __init__(self) -> None:
        super().__init__(channel="none")

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        raise NotImplementedError


BUS = _NoBus()
BUS.shutdown()  # never opened anything; KernelRx only asks socket_of about it


def test_a_stamp_maps_to_the_monotonic_time_of_arrival(sock: socket.socket) -> None:
    c = Clocks()
    krx = _krx(c, sock)
    arrived = c.mono - 30_000_000  # 30 ms in the queue
    krx.begin(BUS)
    assert krx.stamping
    got = krx.arrival_ns(_msg(arrived + OFFSET), c.mono)
    assert got is not None and abs(got - arrived) <= 1_000  # float seconds: sub-µs rounding
    assert krx.settle(True)


def test_no_stamps_without_a_socketcan_socket() -> None:
    c = Clocks()
    krx = _krx(c, None)
    krx.begin(BUS)
    assert not krx.stamping
    assert krx.arrival_ns(_msg(c.mono + OFFSET), c.mono) is None
    assert not krx.settle(True)


def test_a_stamp_after_the_read_is_not_used(sock: socket.socket) -> None:
    c = Clocks()
    krx = _krx(c, sock)
    krx.begin(BUS)
    assert krx.arrival_ns(_msg(c.mono + OFFSET + 5_000_000), c.mono) is None
    assert krx.arrival_ns(_msg(0), c.mono) is None  # no stamp at all


def test_a_step_between_drains_is_detected_and_stamps_return_after_an_emptied_queue(
    sock: socket.socket,
) -> None:
    c = Clocks()
    krx = _krx(c, sock)
    krx.begin(BUS)
    assert krx.settle(True)
    c.mono += 50_000_000
    c.step = 5 * 10**9  # the wall clock jumps 5 s forward
    krx.begin(BUS)
    assert krx.clock_steps == 1 and not krx.stamping
    assert krx.arrival_ns(_msg(c.mono + OFFSET), c.mono) is None
    assert not krx.settle(False)  # the queue was not emptied: still untrusted
    c.mono += 50_000_000
    krx.begin(BUS)
    assert not krx.stamping
    assert not krx.settle(True)  # emptied now
    c.mono += 50_000_000
    krx.begin(BUS)
    assert krx.stamping and krx.clock_steps == 1
    arrived = c.mono - 1_000_000
    got = krx.arrival_ns(_msg(arrived + OFFSET + c.step), c.mono)
    assert got is not None and abs(got - arrived) <= 1_000


def test_a_step_during_the_drain_voids_that_tick(sock: socket.socket) -> None:
    c = Clocks()
    krx = _krx(c, sock)
    krx.begin(BUS)
    c.step = -2 * STEP_TOLERANCE_NS
    assert not krx.settle(True)
    assert krx.clock_steps == 1


def test_ntp_slew_is_not_a_step(sock: socket.socket) -> None:
    """500 ppm, the most adjtime slews, is 25 µs per 50 ms period."""
    c = Clocks()
    krx = _krx(c, sock)
    for _ in range(200):
        krx.begin(BUS)
        assert krx.settle(True)
        c.mono += 50_000_000
        c.step += 25_000
    assert krx.clock_steps == 0


def test_a_preempted_offset_measurement_is_taken_again(sock: socket.socket) -> None:
    """The reads around the monotonic one 10 ms apart (a preemption): the next try is used."""
    c = Clocks()
    krx = _krx(c, sock)
    krx.begin(BUS)
    c.jitter = [0, 10_000_000]  # w1, w2 of the first try
    krx.begin(BUS)
    assert krx.clock_steps == 0 and krx.stamping


def test_socket_drops_reads_the_kernel_count(sock: socket.socket) -> None:
    assert socket_drops(sock) == 0
    sock.close()
    assert socket_drops(sock) is None


def test_age_stats_summary() -> None:
    st = AgeStats(window=4)
    assert st.summary()["count"] == 0
    for i, k in ((1_000, True), (2_000, False), (30_000, True), (4_000, True), (5_000, True)):
        st.record(i, k)
    s = st.summary()
    assert s["count"] == 5 and s["kernel_stamped"] == 4
    assert s["max_us"] == 30.0 and s["p50_us"] == 5.0  # window: 2, 30, 4, 5 µs

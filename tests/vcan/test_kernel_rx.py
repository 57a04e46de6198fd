"""The controller's receive path on real SocketCAN: kernel receive timestamps give the sample
age, a wall-clock step falls back to the read time, and queue overflows are counted.

Each test drives :class:`firmware_py.service.receive.InputReceiver` (the loop's receive path)
on a SocketCAN bus opened as the service opens it, with frames sent from another socket
through the kernel. Ages are shown by order, not by speed: a frame is sent, then the test
waits until the monotonic clock is past the age limit before the receiver reads it.
"""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator

import can
import pytest

from firmware_py.service.counters import ServiceCounters
from firmware_py.service.kernel_rx import KernelRx, socket_drops
from firmware_py.service.receive import InputReceiver
from protocol.bus import BusConfig, open_bus, unit_filters
from protocol.codec import PssCodec
from protocol.e2e import SequenceCounter
from protocol.frames import FrameKind, PssInput, PssMode, PssState, PssStatus
from tests.vcan.conftest import VcanFactory
from tests.vcan.hil_support import send_burst

pytestmark = [pytest.mark.vcan, pytest.mark.timeout(120)]

UNIT = 1
AGE_LIMIT_NS = 75_000_000  # the service's default at 20 Hz: 1.5 periods


@pytest.fixture
def rx_bus(vcan_channel: str) -> Iterator[can.BusABC]:
    """The controller's bus: SocketCAN with the unit's kernel filters, as the service opens it."""
    bus = open_bus(
        BusConfig(interface="socketcan", channel=vcan_channel),
        filters=unit_filters(UNIT, list(FrameKind)),
    )
    yield bus
    bus.shutdown()


def _receiver(wall_ns: object = time.time_ns) -> tuple[InputReceiver, ServiceCounters]:
    counters = ServiceCounters()
    krx = KernelRx(time.monotonic_ns, wall_ns)  # type: ignore[arg-type]
    rx = InputReceiver(UNIT, counters, time.monotonic_ns, AGE_LIMIT_NS, kernel_rx=krx)
    return rx, counters


def _wait_until(t_ns: int) -> None:
    while time.monotonic_ns() < t_ns:
        time.sleep(0.01)


def _send_inputs(tx: can.BusABC, codec: PssCodec, seq: SequenceCounter, n: int) -> None:
    for _ in range(n):
        tx.send(codec.encode(PssInput(0.01, 1e-4, 1.0, 0), unit=UNIT, counter=seq.next()))


def _drain_all(rx: InputReceiver, bus: can.BusABC) -> None:
    rx.drain(bus, time.monotonic_ns() + 60 * 10**9)
    assert rx.emptied


def test_a_sample_that_waited_in_the_queue_is_as_old_as_the_kernel_says(
    vcan: VcanFactory, rx_bus: can.BusABC, codec: PssCodec
) -> None:
    """Fails if ages came from the read time: the queued sample would look fresh."""
    tx = vcan()
    rx, counters = _receiver()
    seq = SequenceCounter()
    # bring the stream to VALID with frames read at once
    for _ in range(4):
        _send_inputs(tx, codec, seq, 1)
        time.sleep(0.02)
        _drain_all(rx, rx_bus)
        rx.end_tick(time.monotonic_ns())
    fresh_before = counters.rx_samples
    # one sample, read only after it is older than the age limit
    t_send = time.monotonic_ns()
    _send_inputs(tx, codec, seq, 1)
    _wait_until(t_send + 2 * AGE_LIMIT_NS)
    _drain_all(rx, rx_bus)
    assert counters.rx_samples == fresh_before + 1  # it passed every check but its age
    assert rx.end_tick(time.monotonic_ns()) is None
    assert counters.stale_samples == 1
    # the next one, read at once, is used, with its arrival from the kernel before the read
    t_send = time.monotonic_ns()
    _send_inputs(tx, codec, seq, 1)
    time.sleep(0.02)
    _drain_all(rx, rx_bus)
    sample = rx.end_tick(time.monotonic_ns())
    assert sample is not None and sample.kernel
    assert t_send <= sample.arrival_ns <= sample.rx_ns
    summary = rx.ages.summary()
    assert summary["kernel_stamped"] == summary["count"] >= 1
    assert counters.rx_clock_steps == 0


def test_a_wall_clock_step_falls_back_to_the_read_time(
    vcan: VcanFactory, rx_bus: can.BusABC, codec: PssCodec
) -> None:
    """The receiver's view of the wall clock goes back an hour (the kernel's does not: the
    test must not set the machine's clock). The step is detected and the sample aged from
    its read time; afterwards the kernel's stamps lie an hour after the read, impossible,
    and are not used either. Either way the sample is used, not judged an hour old or new."""
    step = [0]
    tx = vcan()
    rx, counters = _receiver(lambda: time.time_ns() + step[0])
    seq = SequenceCounter()
    for _ in range(4):
        _send_inputs(tx, codec, seq, 1)
        time.sleep(0.02)
        _drain_all(rx, rx_bus)
        rx.end_tick(time.monotonic_ns())
    assert rx.ages.kernel > 0
    step[0] = -3_600 * 10**9
    for _ in range(2):
        _send_inputs(tx, codec, seq, 1)
        time.sleep(0.02)
        _drain_all(rx, rx_bus)
        sample = rx.end_tick(time.monotonic_ns())
        assert sample is not None and not sample.kernel
        assert sample.arrival_ns == sample.rx_ns
    assert counters.rx_clock_steps == 1
    assert counters.stale_samples == 0


def test_a_burst_that_overflows_the_receive_queue_is_counted(
    vcan_channel: str, rx_bus: can.BusABC, codec: PssCodec
) -> None:
    """The kernel's drops of the controller's socket reach ``rx_queue_drops``."""
    rx, counters = _receiver()
    _drain_all(rx, rx_bus)  # baseline of the socket's drop counter
    sock = rx_bus.socket  # type: ignore[attr-defined]
    rcvbuf = sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    status = codec.encode(
        PssStatus(PssState.RUNNING, PssMode.CPSS, 0.0, 0.95, 0, 0), unit=UNIT, counter=0
    )
    n = send_burst(vcan_channel, status, frames=max(2000, rcvbuf // 100))
    while True:  # with the tick's budget, as the loop would, until the queue is empty
        rx.drain(rx_bus, time.monotonic_ns() + 12_500_000)
        if rx.emptied:
            break
    assert counters.rx_queue_drops > 0
    assert counters.rx_queue_drops == socket_drops(sock)
    assert counters.unexpected_frames + counters.rx_queue_drops == n
    assert counters.exceptions == 0

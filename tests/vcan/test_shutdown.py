"""Clean shutdown on real SocketCAN: sockets closed, no threads, no kernel cyclic tasks left.

The top-level ``tests/conftest.py`` also fails any of these tests that leaks a thread.
"""

from __future__ import annotations

import os
import threading

import can
import pytest

from protocol.bus import BusConfig, open_bus
from protocol.codec import PssCodec
from protocol.frames import PssInput
from tests.vcan.conftest import VcanFactory
from tests.vcan.support import QUIET_S, recv_expected, recv_n, same_frame

pytestmark = pytest.mark.vcan


def _open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


def test_shutdown_closes_every_socket(vcan_channel: str) -> None:
    before = _open_fds()
    for _ in range(20):
        with open_bus(BusConfig("socketcan", vcan_channel)) as bus:
            assert bus.recv(timeout=0) is None
    assert _open_fds() == before


def test_shutdown_is_final_and_idempotent(vcan: VcanFactory, codec: PssCodec) -> None:
    bus = vcan()
    sock = bus.socket  # type: ignore[attr-defined]
    bus.shutdown()
    assert sock.fileno() == -1
    bus.shutdown()  # a second shutdown is harmless
    # python-can 4.6 raises ValueError here (select on fd -1), not CanError: a loop that may
    # send after shutdown must not rely on catching CanError alone
    with pytest.raises((can.CanError, OSError, ValueError)):
        bus.send(codec.encode(PssInput(0.0, 0.0, 1.0), unit=1, counter=0))


def test_receiver_thread_stops_and_bus_closes(vcan: VcanFactory, codec: PssCodec) -> None:
    plant, controller = vcan(), vcan()
    stop = threading.Event()
    got: list[can.Message] = []

    def loop() -> None:
        while not stop.is_set():
            msg = controller.recv(timeout=0.05)
            if msg is not None:
                got.append(msg)

    worker = threading.Thread(target=loop, name="vcan-rx", daemon=True)
    worker.start()
    sent = [codec.encode(PssInput(0.0, 0.0, 1.0), unit=1, counter=k) for k in range(3)]
    for msg in sent:
        plant.send(msg)
    deadline = threading.Event()
    for _ in range(200):
        if len(got) == len(sent):
            break
        deadline.wait(0.05)
    stop.set()
    worker.join(timeout=30)
    assert not worker.is_alive()
    controller.shutdown()
    assert [bytes(m.data) for m in got] == [bytes(m.data) for m in sent]


def test_notifier_stops_its_thread(vcan: VcanFactory, codec: PssCodec) -> None:
    plant, controller = vcan(), vcan()
    threads = set(threading.enumerate())
    reader = can.BufferedReader()
    notifier = can.Notifier(controller, [reader], timeout=0.05)
    msg = codec.encode(PssInput(0.01, 0.0, 1.0), unit=1, counter=0)
    plant.send(msg)
    got = reader.get_message(timeout=10)
    assert got is not None and same_frame(got, msg)
    notifier.stop(timeout=30)
    controller.shutdown()
    assert not [t.name for t in threading.enumerate() if t not in threads and t.is_alive()]


def test_shutdown_stops_kernel_cyclic_transmission(vcan: VcanFactory, codec: PssCodec) -> None:
    """send_periodic runs in the kernel (CAN_BCM, no Python thread); shutdown must end it."""
    sender, listener = vcan(), vcan()
    threads = set(threading.enumerate())
    msg = codec.encode(PssInput(0.02, 0.0, 1.0), unit=6, counter=0)
    task = sender.send_periodic(msg, period=0.05)
    assert isinstance(task, can.broadcastmanager.CyclicSendTaskABC)
    assert set(threading.enumerate()) == threads, "cyclic task should not use a Python thread"
    assert all(same_frame(m, msg) for m in recv_n(listener, 3))
    sender.shutdown()
    while listener.recv(timeout=QUIET_S) is not None:  # drain what was already queued
        pass
    assert listener.recv(timeout=4 * QUIET_S) is None, "frames kept coming after shutdown"
    sentinel = codec.encode(PssInput(0.0, 0.0, 1.0), unit=6, counter=1)
    vcan().send(sentinel)
    assert same_frame(recv_expected(listener, "the sentinel"), sentinel)

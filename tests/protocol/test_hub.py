"""The socketcand-compatible hub: python-can's own socketcand client on both ends."""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator

import can
import pytest

from protocol.hub import SocketcandHub


@pytest.fixture
def hub() -> Iterator[SocketcandHub]:
    h = SocketcandHub()
    h.start()
    yield h
    h.stop()


def _bus(hub: SocketcandHub, channel: str = "pss0") -> can.BusABC:
    return can.Bus(interface="socketcand", host="127.0.0.1", port=hub.port, channel=channel)


def _wait_clients(hub: SocketcandHub, n: int) -> None:
    deadline = time.monotonic() + 5.0
    while hub.client_count < n and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.05)  # past the hub's join delay


def test_frames_reach_every_other_client_byte_exact(hub: SocketcandHub) -> None:
    a, b, c = _bus(hub), _bus(hub), _bus(hub)
    try:
        _wait_clients(hub, 3)
        sent = [
            can.Message(
                arbitration_id=0x101, data=bytes([i, 0xFF, 0x00, 0x7F]), is_extended_id=False
            )
            for i in range(20)
        ]
        for m in sent:
            a.send(m)
        for rx in (b, c):
            got = [rx.recv(timeout=2.0) for _ in sent]
            assert all(g is not None for g in got)
            assert [(g.arbitration_id, bytes(g.data)) for g in got if g] == [
                (m.arbitration_id, bytes(m.data)) for m in sent
            ]
        assert a.recv(timeout=0.1) is None  # no echo to the sender (SocketCAN loopback)
        ext = can.Message(arbitration_id=0x18FF0102, data=b"\x01\x02", is_extended_id=True)
        b.send(ext)
        g = a.recv(timeout=2.0)
        assert g is not None and g.is_extended_id and g.arbitration_id == 0x18FF0102
        empty = can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False)
        a.send(empty)
        g = b.recv(timeout=2.0)
        assert g is not None and g.dlc == 0
    finally:
        for bus in (a, b, c):
            bus.shutdown()


def test_channels_are_separate(hub: SocketcandHub) -> None:
    a, b = _bus(hub, "pss0"), _bus(hub, "other")
    try:
        _wait_clients(hub, 2)
        a.send(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False))
        assert b.recv(timeout=0.2) is None
    finally:
        a.shutdown()
        b.shutdown()


def test_malformed_input_is_counted_and_other_clients_unaffected(hub: SocketcandHub) -> None:
    a, b = _bus(hub), _bus(hub)
    raw = socket.create_connection(("127.0.0.1", hub.port))
    try:
        assert raw.recv(64) == b"< hi >"
        raw.sendall(b"< open pss0 >")
        assert raw.recv(64) == b"< ok >"
        raw.sendall(b"< rawmode >")
        assert raw.recv(64) == b"< ok >"
        raw.sendall(
            b"< send 12 1 ff >< send 123 3 01 >< send zz 1 01 >< bogus >"
            + b"x" * 300
            + b"< send 123 9 1 2 3 4 5 6 7 8 9 >"
        )
        deadline = time.monotonic() + 10.0  # the hub's thread has read it all
        while hub.stats.malformed < 4 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert hub.stats.malformed >= 4
        _wait_clients(hub, 3)
        a.send(can.Message(arbitration_id=0x321, data=b"\xaa", is_extended_id=False))
        g = b.recv(timeout=2.0)
        assert g is not None and g.arbitration_id == 0x321
    finally:
        raw.close()
        a.shutdown()
        b.shutdown()


def test_client_disconnect_is_survived(hub: SocketcandHub) -> None:
    a, b = _bus(hub), _bus(hub)
    c = _bus(hub)
    _wait_clients(hub, 3)
    c.shutdown()
    try:
        a.send(can.Message(arbitration_id=0x101, data=b"\x01", is_extended_id=False))
        g = b.recv(timeout=2.0)
        assert g is not None
    finally:
        a.shutdown()
        b.shutdown()
    deadline = time.monotonic() + 2.0
    while hub.stats.clients_closed < 3 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert hub.stats.clients_closed == 3


def test_binds_loopback_only(hub: SocketcandHub) -> None:
    assert hub._listener is not None and hub._listener.getsockname()[0] == "127.0.0.1"

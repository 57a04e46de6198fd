"""Receive filters are applied by the hub (issue 11: a flood of unknown IDs costs no cycles).

The controller opens its bus with python-can ``can_filters`` (:func:`protocol.bus.open_bus`);
on the embedded transport the hub must then relay only matching frames, so a flood of other
IDs never crosses TCP into the control process, and a non-blocking drain must still return
every matching frame that waits.
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import can
import pytest

from protocol.bus import BusConfig, CanFilter, open_bus
from protocol.hub import SocketcandHub


@pytest.fixture
def hub() -> Iterator[SocketcandHub]:
    h = SocketcandHub()
    h.start()
    yield h
    h.stop()


def _open(hub: SocketcandHub, *filters: CanFilter) -> can.BusABC:
    cfg = BusConfig(
        interface="socketcand", channel="pss0", options=(("host", "127.0.0.1"), ("port", hub.port))
    )
    return open_bus(cfg, filters=filters)


def _wait_clients(hub: SocketcandHub, n: int) -> None:
    deadline = time.monotonic() + 5.0
    while hub.client_count < n and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.05)  # past the hub's join delay


def _drain(bus: can.BusABC, want: int, timeout: float = 5.0) -> list[can.Message]:
    got: list[can.Message] = []
    deadline = time.monotonic() + timeout
    while len(got) < want and time.monotonic() < deadline:
        msg = bus.recv(timeout=0.05)
        if msg is not None:
            got.append(msg)
    return got


def test_a_flood_of_unknown_ids_never_reaches_a_filtered_client(hub: SocketcandHub) -> None:
    rx = _open(hub, CanFilter(0x101), CanFilter(0x111))
    tx = _open(hub)
    try:
        _wait_clients(hub, 2)
        n_flood = 3000
        for k in range(n_flood):
            tx.send(can.Message(arbitration_id=0x200 + k % 256, data=b"\x00", is_extended_id=False))
            if k % 100 == 0:
                tx.send(
                    can.Message(arbitration_id=0x101, data=bytes([k // 100]), is_extended_id=False)
                )
        tx.send(can.Message(arbitration_id=0x111, data=b"\xff", is_extended_id=False))
        got = _drain(rx, 31)
        assert [m.arbitration_id for m in got] == [0x101] * 30 + [0x111]
        assert [m.data[0] for m in got[:30]] == list(range(30))
        # the hub counts a frame after its send returns, so the client may read it first
        deadline = time.monotonic() + 5.0
        while hub.stats.frames_out < 31 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert hub.stats.frames_out == 31  # the flood was dropped in the hub, not the client
        assert hub.stats.frames_filtered == n_flood
        assert getattr(rx, "filtered_here", None) == 0
    finally:
        rx.shutdown()
        tx.shutdown()


def test_extended_and_standard_ids_are_told_apart(hub: SocketcandHub) -> None:
    rx = _open(hub, CanFilter(0x101))  # standard 0x101 only
    tx = _open(hub)
    try:
        _wait_clients(hub, 2)
        tx.send(can.Message(arbitration_id=0x101, data=b"\x01", is_extended_id=True))
        tx.send(can.Message(arbitration_id=0x101, data=b"\x02", is_extended_id=False))
        got = _drain(rx, 1)
        assert [(m.is_extended_id, m.data[0]) for m in got] == [(False, 2)]
        assert rx.recv(timeout=0.2) is None
    finally:
        rx.shutdown()
        tx.shutdown()


def test_a_nonblocking_drain_is_not_cut_short_when_the_server_does_not_filter(
    hub: SocketcandHub,
) -> None:
    """Against a server that ignores the filters (socketcand itself), the client filters:
    ``recv(timeout=0)`` skips non-matching frames instead of returning None at the first."""
    from protocol.hub_client import HubClientBus, rawfilter_line

    rx = _open(hub, CanFilter(0x101))
    tx = _open(hub)
    try:
        assert isinstance(rx, HubClientBus)
        rx._tcp_send(rawfilter_line(None))  # the hub forgets them: like a plain socketcand
        _wait_clients(hub, 2)
        for k in range(50):
            tx.send(can.Message(arbitration_id=0x300, data=b"\x00", is_extended_id=False))
            tx.send(can.Message(arbitration_id=0x101, data=bytes([k]), is_extended_id=False))
        deadline = time.monotonic() + 5.0
        while hub.stats.frames_out < 100 and time.monotonic() < deadline:
            time.sleep(0.01)
        time.sleep(0.1)  # let the last frames reach the client's socket
        got = []
        while (msg := rx.recv(timeout=0)) is not None:  # one non-blocking drain
            got.append(msg.data[0])
        assert got == list(range(50))
        assert rx.filtered_here == 50
    finally:
        rx.shutdown()
        tx.shutdown()


def test_malformed_filter_commands_are_counted_and_ignored(hub: SocketcandHub) -> None:
    from protocol.hub_client import HubClientBus

    rx = _open(hub, CanFilter(0x101))
    tx = _open(hub)
    try:
        assert isinstance(rx, HubClientBus)
        _wait_clients(hub, 2)
        before = hub.stats.malformed
        rx._tcp_send("< rawfilter 2 101 7FF s >")  # says two, gives one
        rx._tcp_send("< rawfilter 1 xyz 7FF s >")
        rx._tcp_send("< rawfilter 1 101 7FF q >")
        time.sleep(0.1)
        assert hub.stats.malformed == before + 3
        tx.send(can.Message(arbitration_id=0x300, data=b"\x00", is_extended_id=False))
        tx.send(can.Message(arbitration_id=0x101, data=b"\x07", is_extended_id=False))
        got = _drain(rx, 1)
        assert [m.arbitration_id for m in got] == [0x101]
        assert hub.stats.frames_filtered == 1  # the earlier filter still holds
    finally:
        rx.shutdown()
        tx.shutdown()

"""The operator command path on loopback zenoh into the service loop (issue 11, item 4).

A real zenoh session with the ``cmd`` queryable hands commands to a real
``ControllerService``: with the fake clock (cycles run by the test) for the size, busy and
deadline rules, and with the real clock and a 20 Hz loop thread for a burst of 1000
queries. Timing is judged by the loop's own counters, never by the wall clock.
"""

from __future__ import annotations

import json
import random
import socket
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import can
import pytest

from firmware_py.config import OutputMode
from firmware_py.service.clock import MonotonicClock
from firmware_py.service.config import service_config_from_mapping
from firmware_py.service.loop import ControllerService
from firmware_py.service.sdnotify import SdNotifier
from firmware_py.telemetry import TelemetryPublisher, ZenohSink
from protocol.codec import default_codec
from protocol.e2e import SequenceCounter
from protocol.frames import PssInput
from tests.firmware_py.service.conftest import Rig

SCOUTING = {"multicast": {"enabled": False}, "gossip": {"enabled": False}}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Replies:
    """Collects the replies of non-blocking ``get`` calls (zenoh's threads fill it)."""

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.by_query: dict[int, list[tuple[bool, dict[str, Any]]]] = {}
        self.arrived = threading.Condition(self.lock)

    def handler(self, i: int) -> Callable[[Any], None]:
        def on_reply(reply: Any) -> None:
            ok = reply.ok is not None
            body = json.loads((reply.ok if ok else reply.err).payload.to_bytes())
            with self.lock:
                self.by_query.setdefault(i, []).append((ok, body))
                self.arrived.notify_all()

        return on_reply

    def wait_for(self, n: int, timeout: float) -> int:
        with self.lock:
            self.arrived.wait_for(lambda: len(self.by_query) >= n, timeout)
            return len(self.by_query)


@pytest.fixture
def zenoh_pair() -> Iterator[Callable[[ControllerService], tuple[ZenohSink, Any]]]:
    """Factory: a ZenohSink wired to a service's commands, and a client session to it."""
    import zenoh

    opened: list[tuple[ZenohSink, Any]] = []

    def make(service: ControllerService) -> tuple[ZenohSink, Any]:
        port = _free_port()
        sink = ZenohSink(
            "pss/t/1",
            {
                "mode": "peer",
                "listen": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
                "scouting": SCOUTING,
            },
            status=lambda: service.status_text,
            commands=service.commands,
        )
        client = zenoh.open(
            zenoh.Config.from_json5(
                json.dumps(
                    {
                        "mode": "client",
                        "connect": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
                        "scouting": SCOUTING,
                    }
                )
            )
        )
        opened.append((sink, client))
        deadline = time.monotonic() + 10.0  # the client's queries reach the queryable
        while not list(client.get("pss/t/1/status", timeout=1.0)):
            assert time.monotonic() < deadline, "no status reply from the loopback peer"
        return sink, client

    yield make
    for sink, client in opened:
        client.close()
        sink.close()


def _get(client: Any, payload: bytes, replies: Replies, i: int, timeout: float = 5.0) -> None:
    client.get("pss/t/1/cmd", replies.handler(i), payload=payload, timeout=timeout)


def _cycle_in_background(rig: Rig, stop: threading.Event) -> threading.Thread:
    """Run the rig's (fake-clock) loop every 20 ms until ``stop``: the service's cycles."""

    def run() -> None:
        while not stop.is_set():
            rig.cycle()
            time.sleep(0.02)

    th = threading.Thread(target=run)
    th.start()
    return th


def test_oversized_command_is_refused_before_parsing(
    make_rig: Callable[..., Rig], zenoh_pair: Callable[..., tuple[ZenohSink, Any]]
) -> None:
    rig = make_rig()
    rig.cycles(5)
    _, client = zenoh_pair(rig.service)
    replies = Replies()
    stop = threading.Event()
    th = _cycle_in_background(rig, stop)
    try:
        big = b'{"mode": "off"' + b" " * 4000 + b"}"  # valid JSON, 4 KiB
        _get(client, big, replies, 0)
        assert replies.wait_for(1, 10.0) == 1
        deep = b'{"mode": [[["off"]]]}'
        _get(client, deep, replies, 1)
        assert replies.wait_for(2, 10.0) == 2
    finally:
        stop.set()
        th.join()
    ((ok, body),) = replies.by_query[0]
    assert not ok and "at most 1024" in body["error"], body
    ((ok, body),) = replies.by_query[1]
    assert not ok and "nested deeper" in body["error"], body
    assert rig.service.controller.mode is OutputMode.APSS  # nothing applied
    assert rig.service.commands.counters.invalid == 2


def test_one_pending_command_and_none_applied_after_its_deadline(
    make_rig: Callable[..., Rig], zenoh_pair: Callable[..., tuple[ZenohSink, Any]]
) -> None:
    """The loop is stalled (no cycle runs): the first command waits, a second one is refused
    at once as busy; at the first one's deadline it is answered with an error and dropped,
    so the cycles that follow do not apply it."""
    rig = make_rig()
    rig.cycles(5)
    _, client = zenoh_pair(rig.service)
    replies = Replies()
    _get(client, b'{"mode": "off"}', replies, 0)
    deadline = time.monotonic() + 30.0
    while not rig.service.commands:  # the first is pending
        assert time.monotonic() < deadline, "the first command never arrived"
        time.sleep(0.01)
    _get(client, b'{"mode": "cpss"}', replies, 1)
    assert replies.wait_for(2, 10.0) == 2  # both answered while no cycle ran
    ((ok0, body0),) = replies.by_query[0]
    ((ok1, body1),) = replies.by_query[1]
    assert not ok1 and "busy" in body1["error"], body1
    assert not ok0 and "deadline" in body0["error"], body0
    rig.cycles(5)  # the loop runs again
    assert rig.service.controller.mode is OutputMode.APSS  # the late command was dropped
    c = rig.service.commands.counters
    assert (c.received, c.busy, c.expired, c.applied) == (2, 1, 1, 0)


class _PlantClock(MonotonicClock):
    """The real clock; each sleep also sends one PSS_INPUT like a 20 Hz transducer."""

    def __init__(self, plant: can.BusABC) -> None:
        super().__init__()
        self.plant = plant
        self.codec = default_codec()
        self.counter = SequenceCounter()
        self.k = 0

    def sleep_until(self, deadline_ns: int) -> None:
        super().sleep_until(deadline_ns)
        self.k += 1
        dw = 5e-4 * (1 if (self.k // 10) % 2 else -1)
        self.plant.send(
            self.codec.encode(PssInput(0.0, dw, 1.0), unit=1, counter=self.counter.next())
        )


@pytest.mark.slow
def test_a_burst_of_1000_queries_costs_the_loop_no_cycle(
    zenoh_pair: Callable[..., tuple[ZenohSink, Any]],
) -> None:
    channel = f"cmd-burst-{time.monotonic_ns()}"
    config = service_config_from_mapping({"bus": {"interface": "virtual", "channel": channel}})
    ctl_bus = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    plant = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    svc = ControllerService(config, ctl_bus, clock=_PlantClock(plant), notifier=SdNotifier({}))
    sink, client = zenoh_pair(svc)
    svc.telemetry = TelemetryPublisher(sink, "pss/t/1")
    events: list[dict[str, Any]] = []
    ev_sub = client.declare_subscriber(
        "pss/t/1/events", lambda s: events.append(json.loads(s.payload.to_bytes()))
    )
    loop = threading.Thread(target=svc.run, name="service loop")
    loop.start()
    replies = Replies()
    rng = random.Random(11)
    modes = [rng.choice(("apss", "cpss", "off")) for _ in range(1000)]
    try:
        time.sleep(0.5)  # a few cycles on the grid first
        for i, m in enumerate(modes):
            _get(client, json.dumps({"mode": m}).encode(), replies, i)
            if i % 50 == 49:
                time.sleep(0.01)  # a burst over a few loop periods, not one packet
        cycle_at_end = svc.counters.cycles
        assert replies.wait_for(1000, 30.0) == 1000  # every query answered, once
        time.sleep(0.3)  # the events of the last commands are flushed
    finally:
        svc.request_stop()
        loop.join(10)
        ev_sub.undeclare()
        svc.shutdown()
        ctl_bus.shutdown()
        plant.shutdown()
    assert not loop.is_alive()
    assert all(len(r) == 1 for r in replies.by_query.values())
    applied = [b for ((ok, b),) in replies.by_query.values() if ok]
    refused = [b["error"] for ((ok, b),) in replies.by_query.values() if not ok]
    assert applied and all("busy" in e or "deadline" in e for e in refused), set(refused)
    last = max(applied, key=lambda b: int(b["cycle"]))
    print(
        f"\n1000 queries: {len(applied)} applied, {sum('busy' in e for e in refused)} busy, "
        f"{sum('deadline' in e for e in refused)} past their deadline; last applied at cycle "
        f"{last['cycle']}, burst ended at cycle {cycle_at_end}"
    )
    assert svc.controller.mode.value == last["mode"]  # where the last accepted one put it
    assert int(last["cycle"]) <= cycle_at_end + 20  # within a second (20 cycles) of the end
    assert len({b["cycle"] for b in applied}) == len(applied)  # at most one per cycle
    c = svc.counters
    assert c.missed_cycles == 0 and c.overruns == 0 and c.exceptions == 0, c.as_dict()
    cmd_events = [e for e in events if e.get("event") == "command"]
    assert sorted(e["cycle"] for e in cmd_events) == sorted(b["cycle"] for b in applied)
    assert all(e["caller"] and e["utc"].endswith("Z") for e in cmd_events)
    counters = svc.commands.counters
    assert counters.received == 1000 and counters.applied == len(applied)

"""A controller whose bus is missing stays up, reports "no bus" and reopens it on back-off."""

from __future__ import annotations

import itertools
import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest
import yaml

from firmware_py.service.busretry import RETRY_INITIAL_S, RETRY_MAX_S, BusRetry, NoBus
from firmware_py.service.clock import FakeClock
from firmware_py.service.config import service_config_from_mapping
from firmware_py.service.loop import ControllerService
from firmware_py.service.sdnotify import SdNotifier
from protocol.errors import BusError
from protocol.hub import SocketcandHub


def test_back_off_doubles_to_its_cap_and_resets() -> None:
    r = BusRetry()
    assert r.due(0)
    t = 0
    waits = []
    for _ in range(6):
        r.failed(t, "down")
        waits.append(r.delay_s)
        t = r.next_ns
    assert waits == [1.0, 2.0, 4.0, 8.0, 10.0, 10.0]
    assert not r.due(t - 1) and r.due(t)
    r.succeeded(t)
    assert r.attempts == 0 and r.summary(t, missing=False) == {"state": "ok"}


def test_service_without_bus_runs_reports_and_opens_it_later() -> None:
    """Bus missing at start: every cycle runs (nothing raises, the watchdog is fed), health
    says "no bus", the factory is tried at 1, 2, 4, 8 s (fake clock); the fifth try gets a
    bus, and the service then sends its commands on it."""
    channel = "no-bus-test"
    cfg = service_config_from_mapping({"bus": {"interface": "virtual", "channel": channel}})
    clock = FakeClock(start_ns=1_000_000_000)
    tries: list[float] = []
    opened: list[can.BusABC] = []

    def factory() -> can.BusABC:
        tries.append(clock.now_ns() / 1e9)
        if len(tries) < 5:
            raise BusError("can0: no such device")
        bus = can.Bus(interface="virtual", channel=channel, ignore_config=True)
        opened.append(bus)
        return bus

    watchdog: list[str] = []
    notifier = SdNotifier(environ={})
    notifier.watchdog = lambda now_ns=0: watchdog.append("w")  # type: ignore[method-assign]
    svc = ControllerService(
        cfg, NoBus("can0: no such device"), clock=clock, notifier=notifier, bus_factory=factory
    )
    plant = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    try:
        svc.run(max_cycles=20 * 18)  # 18 s at 20 Hz
        report = svc.report()
        cmds = []
        while (m := plant.recv(timeout=0)) is not None:
            cmds.append(m)
    finally:
        svc.shutdown()
        svc.bus.shutdown()
        plant.shutdown()
    t0 = 1.0
    # first attempt in the first cycle, then after 1, 2, 4 and 8 s (to the 50 ms grid)
    gaps = [round(b - a, 2) for a, b in itertools.pairwise(tries)]
    assert len(tries) == 5 and tries[0] - t0 < 0.1, tries
    assert gaps == pytest.approx([1.0, 2.0, 4.0, 8.0], abs=0.051), gaps
    assert report["bus"] == {"state": "ok"}
    assert svc.counters.exceptions == 0 and svc.counters.tx_errors == 0
    assert svc.counters.cycles == 20 * 18
    assert len(watchdog) >= 20 * 17  # the loop works: systemd must not restart it
    assert cmds, "commands are sent once the bus is there"
    assert [e["state"] for e in svc.events if e["event"] == "bus"] == ["no bus", "ok"]
    assert RETRY_INITIAL_S == 1.0 and RETRY_MAX_S == 10.0


def test_health_says_no_bus_while_it_is_missing() -> None:
    cfg = service_config_from_mapping({"bus": {"interface": "virtual", "channel": "nb2"}})
    clock = FakeClock(start_ns=0)

    def factory() -> can.BusABC:
        raise BusError("hub 127.0.0.1:1 not reachable")

    svc = ControllerService(
        cfg, NoBus("at start"), clock=clock, notifier=SdNotifier(environ={}), bus_factory=factory
    )
    try:
        svc.run(max_cycles=30)
        bus = svc.report()["bus"]
    finally:
        svc.shutdown()
    assert bus["state"] == "no bus" and bus["attempts"] == 2
    assert "not reachable" in bus["error"] and 0 < bus["retry_in_s"] <= 2.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.slow
def test_pss_controller_started_before_its_bus_comes_up(tmp_path: Path) -> None:
    """`pss controller` on the embedded transport with no hub yet: it does not exit (before
    this it exited 2 at once); when the hub comes, it connects and sends its commands."""
    port = _free_port()
    cfg = tmp_path / "ctl.yaml"
    cfg.write_text(
        yaml.safe_dump(
            {
                "bus": {
                    "interface": "socketcand",
                    "channel": "pss0",
                    "options": {"host": "127.0.0.1", "port": port},
                },
                "unit": 1,
            }
        )
    )
    out = tmp_path / "report.json"
    ctl = subprocess.Popen(
        [sys.executable, "-m", "firmware_py.cli", "controller", "--config", str(cfg),
         "--duration", "8", "--json", str(out)],
        stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    hub = SocketcandHub(port)
    try:
        time.sleep(2.5)
        assert ctl.poll() is None, ctl.stderr.read() if ctl.stderr else ""
        hub.start()
        _, err = ctl.communicate(timeout=60)
    finally:
        if ctl.poll() is None:
            ctl.kill()
            ctl.wait(5)
        hub.stop()
    assert ctl.returncode == 0, err
    report = json.loads(out.read_text())
    assert "no bus" in err
    assert report["bus"]["state"] == "ok", report["bus"]
    assert report["counters"]["bus_reopens"] >= 1 and report["counters"]["tx_frames"] > 20

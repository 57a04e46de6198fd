"""``pss controller``: argument parsing, an in-process run, a process stopped by SIGTERM,
and a real-time smoke run of the loop."""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from firmware_py.errors import ConfigError
from firmware_py.service.clock import MonotonicClock
from firmware_py.service.config import service_config_from_mapping
from firmware_py.service.loop import ControllerService
from firmware_py.service.runner import add_controller_parser, bus_filters, run_controller
from firmware_py.service.sdnotify import SdNotifier
from protocol.bus import CanFilter
from protocol.codec import default_codec
from protocol.e2e import SequenceCounter
from protocol.frames import PssInput

REPO = Path(__file__).resolve().parents[3]


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="pss")
    add_controller_parser(parser.add_subparsers(dest="command", required=True))
    return parser


def _write_config(tmp_path: Path, channel: str, **extra: str) -> Path:
    path = tmp_path / "controller.yaml"
    lines = [
        "unit: 2",
        f"bus: {{interface: virtual, channel: {channel}}}",
        f"snapshot: {{path: {tmp_path / 'snap.json'}, period_s: 0}}",
        "realtime: {gc_freeze: false, timer_slack: false}",
        *(f"{k}: {v}" for k, v in extra.items()),
    ]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def test_parser_options() -> None:
    args = _parser().parse_args(["controller", "--config", "c.yaml", "--duration", "2"])
    assert (args.command, args.config, args.duration, args.json) == (
        "controller",
        "c.yaml",
        2.0,
        None,
    )
    with pytest.raises(SystemExit):
        _parser().parse_args(["controller"])  # --config is required


def test_bus_filters_only_where_filtered_below_the_process() -> None:
    virtual = service_config_from_mapping({"bus": {"interface": "virtual"}, "unit": 3})
    assert bus_filters(virtual) == ()
    # the unit's input, and its command and status frames: a second sender must be seen
    want = (CanFilter(0x103), CanFilter(0x113), CanFilter(0x303))
    sock = service_config_from_mapping(
        {"bus": {"interface": "socketcan", "channel": "x"}, "unit": 3}
    )
    assert bus_filters(sock) == want
    hub = service_config_from_mapping(
        {"bus": {"interface": "socketcand", "channel": "pss0"}, "unit": 3}
    )
    assert bus_filters(hub) == want  # the embedded hub applies them (protocol.hub_client)


def test_run_controller_in_process(tmp_path: Path) -> None:
    cfg = _write_config(tmp_path, f"runner-{os.getpid()}")
    out = tmp_path / "report.json"
    args = _parser().parse_args(
        ["controller", "--config", str(cfg), "--duration", "0.3", "--json", str(out)]
    )
    assert run_controller(args) == 0
    report = json.loads(out.read_text())
    assert report["unit"] == 2
    assert 4 <= report["counters"]["cycles"] <= 7
    assert report["counters"]["exceptions"] == 0
    assert report["state"] == "failsafe"  # nothing sends PSS_INPUT here
    assert (tmp_path / "snap.json").exists()


def test_check_validates_without_running(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = _write_config(tmp_path, "check")
    args = _parser().parse_args(["controller", "--config", str(cfg), "--check"])
    assert run_controller(args) == 0
    resolved = json.loads(capsys.readouterr().out)
    assert resolved["unit"] == 2 and resolved["controller"]["rate_hz"] == 20.0
    assert not (tmp_path / "snap.json").exists()  # nothing ran


def test_run_controller_bad_config_raises_config_error(tmp_path: Path) -> None:
    # (a repeated "unit:" key, as this test used before, is now itself an error: duplicate key)
    cfg = _write_config(tmp_path, "bad", max_missing="-1")
    args = _parser().parse_args(["controller", "--config", str(cfg)])
    with pytest.raises(ConfigError) as info:
        run_controller(args)
    assert info.value.field == "max_missing"


def test_process_stops_on_sigterm_with_exit_0(tmp_path: Path) -> None:
    cfg = _write_config(tmp_path, "sigterm")
    out = tmp_path / "report.json"
    notify = str(tmp_path / "notify")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(notify)
    sock.settimeout(60.0)
    env = {**os.environ, "NOTIFY_SOCKET": notify, "WATCHDOG_USEC": "200000"}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "firmware_py.service.runner",
            "--config",
            str(cfg),
            "--json",
            str(out),
            "--log-level",
            "warning",
        ],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        messages = [sock.recv(4096).decode()]
        assert messages[0].startswith("READY=1")
        messages.append(sock.recv(4096).decode())  # the loop runs: watchdog...
        assert messages[1] == "WATCHDOG=1"
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
        assert proc.returncode == 0, err.decode()
        sock.settimeout(0.5)
        rest = []
        try:
            while True:
                rest.append(sock.recv(4096).decode())
        except TimeoutError:
            pass
        assert rest[-1] == "STOPPING=1"
        report = json.loads(out.read_text())
        assert report["counters"]["exceptions"] == 0 and report["counters"]["cycles"] >= 1
        assert (tmp_path / "snap.json").exists()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        sock.close()


class PlantClock(MonotonicClock):
    """The real clock; after each wake-up a plant frame is sent (no thread needed)."""

    def __init__(self, plant: can.BusABC) -> None:
        super().__init__()
        self.plant = plant
        self.codec = default_codec()
        self.counter = SequenceCounter()
        self.k = 0

    def sleep_until(self, deadline_ns: int) -> None:
        super().sleep_until(deadline_ns)
        dw = 5e-4 * math.sin(2 * math.pi * self.k / 20)
        self.k += 1
        self.plant.send(
            self.codec.encode(PssInput(0.0, dw, 1.0), unit=1, counter=self.counter.next())
        )


def _smoke_run() -> tuple[int, float, ControllerService]:
    channel = f"rt-smoke-{os.getpid()}"
    config = service_config_from_mapping({"bus": {"interface": "virtual", "channel": channel}})
    ctl_bus = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    plant = can.Bus(interface="virtual", channel=channel, ignore_config=True)
    try:
        svc = ControllerService(config, ctl_bus, clock=PlantClock(plant), notifier=SdNotifier({}))
        start = time.monotonic()
        n = svc.run(max_cycles=20)
        elapsed = time.monotonic() - start
        svc.shutdown()
    finally:
        ctl_bus.shutdown()
        plant.shutdown()
    return n, elapsed, svc


def test_realtime_smoke_one_second_at_20_hz() -> None:
    """The real clock for ~1 s at 20 Hz: every slot is run or counted as missed, nothing
    raises. Behaviour only: latency and missed cycles under load are benchmarks
    (benchmarks/loop_latency.py), not a test's business on a shared machine."""
    n, elapsed, svc = _smoke_run()
    s = svc.stats.summary()
    assert n == 20 and svc.counters.exceptions == 0
    last = svc.last_cycle
    assert last is not None
    # slots 1, 2, ...: each one run once or counted as skipped, none run twice
    assert n + s["missed"] == last.slot + last.missed
    assert elapsed >= 19 * 0.05  # absolute deadlines: 20 cycles cannot end before 19 periods
    assert svc.counters.rx_samples >= 17

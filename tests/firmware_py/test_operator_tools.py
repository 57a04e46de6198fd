"""End to end on loopback: `pss controller` publishes, `pss record` captures every fast sample."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

pytestmark = pytest.mark.slow


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_alive(port: int, token: str, proc: subprocess.Popen[bytes]) -> None:
    """Wait until the controller's zenoh peer listens and shows its alive token."""
    import zenoh

    cfg = {
        "mode": "client",
        "connect": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
    }
    deadline = time.monotonic() + 60.0
    while True:
        assert proc.poll() is None, "the controller exited"
        assert time.monotonic() < deadline, "the controller's alive token never came"
        try:
            session = zenoh.open(zenoh.Config.from_json5(json.dumps(cfg)))
        except Exception:  # not listening yet
            time.sleep(0.2)
            continue
        try:
            if list(session.liveliness().get(token, timeout=1.0)):
                return
        finally:
            session.close()


def test_record_captures_every_fast_sample(tmp_path: Path) -> None:
    port = _free_port()
    (tmp_path / "ctl.yaml").write_text(
        yaml.safe_dump(
            {
                "bus": {"interface": "virtual", "channel": "telemetry-e2e"},
                "unit": 3,
                "telemetry": {"enabled": True, "site": "lab", "listen": [f"tcp/127.0.0.1:{port}"]},
            }
        )
    )
    py = [sys.executable, "-m", "firmware_py.cli"]
    ctl = subprocess.Popen(
        [
            *py,
            "controller",
            "--config",
            str(tmp_path / "ctl.yaml"),
            "--json",
            str(tmp_path / "rep.json"),
        ],
        stdout=subprocess.DEVNULL,
        stderr=(tmp_path / "ctl.log").open("w"),
    )
    try:
        _wait_alive(port, "pss/lab/3/alive", ctl)
        rec = subprocess.run(
            [
                *py,
                "record",
                "--connect",
                f"tcp/127.0.0.1:{port}",
                "--site",
                "lab",
                "--unit",
                "3",
                "--duration",
                "3",
                "--out",
                str(tmp_path / "rec.jsonl"),
            ],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert rec.returncode == 0, rec.stderr
        ctl.terminate()  # runs until told: its start-up time does not matter
        assert ctl.wait(30) == 0
    finally:
        if ctl.poll() is None:
            ctl.kill()
            ctl.wait(5)
    lines = [json.loads(x) for x in (tmp_path / "rec.jsonl").read_text().splitlines()]
    fast = [x["payload"]["cycle"] for x in lines if x["key"] == "pss/lab/3/telemetry/fast"]
    assert len(fast) >= 20  # ~3 s at 20 Hz (fewer if the machine is busy: cycles missed)
    assert fast == list(range(fast[0], fast[0] + len(fast)))  # none lost, in order
    keys = {x["key"] for x in lines}
    assert "pss/lab/3/health" in keys and "pss/lab/3/telemetry/ident" in keys


def test_record_exits_with_a_complete_file_when_zenoh_does_not_close(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A session whose undeclare never returns (zenoh has had such deadlocks; CI saw `pss
    record` hang after Ctrl-C under load): the record is written and closed, and run_record
    returns after RECORD_CLOSE_TIMEOUT_S instead of hanging."""
    import argparse
    import threading

    from firmware_py import operator_tools

    never = threading.Event()

    class Sample:
        key_expr = "pss/lab/1/health"

        class payload:  # noqa: N801 - zenoh's attribute name
            @staticmethod
            def to_bytes() -> bytes:
                return b'{"ok": true}'

    class Sub:
        def undeclare(self) -> None:
            never.wait()  # a deadlock

    class Session:
        def declare_subscriber(self, sel: str, cb: object) -> Sub:
            cb(Sample())  # type: ignore[operator]
            return Sub()

        def close(self) -> None:
            never.wait()

    monkeypatch.setattr(operator_tools, "client_session", lambda *a: Session())
    monkeypatch.setattr(operator_tools, "RECORD_CLOSE_TIMEOUT_S", 0.2)
    out = tmp_path / "rec.jsonl"
    args = argparse.Namespace(
        out=str(out), connect=[], config=None, site="lab", unit=["1"], duration=0.1,
        hard_exit=False,
    )  # fmt: skip
    try:
        assert operator_tools.run_record(args) == 0
    finally:
        never.set()  # release the stuck helper thread
    lines = out.read_text().splitlines()
    assert lines and all(json.loads(x)["payload"] == {"ok": True} for x in lines)


RECORD_WITH_SIGINT_IGNORED = r"""
import argparse, os, signal, sys, threading
signal.signal(signal.SIGINT, signal.SIG_IGN)  # as inherited from a background job
from firmware_py import operator_tools

class Session:
    def declare_subscriber(self, sel, cb):
        return type("Sub", (), {"undeclare": lambda self: None})()
    def close(self):
        pass

operator_tools.client_session = lambda *a: Session()
threading.Timer(0.5, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
args = argparse.Namespace(out=sys.argv[1], connect=[], config=None, site="lab", unit=["1"],
                          duration=None, hard_exit=False)
sys.exit(operator_tools.run_record(args))
"""


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_record_stops_on_a_signal_even_when_sigint_was_ignored_at_start(
    tmp_path: Path, sig: str
) -> None:
    """A process started from a background job inherits SIGINT ignored and Python then has
    no KeyboardInterrupt: CI run under `nohup … &` saw `pss record` ignore its Ctrl-C for
    60 s. run_record installs its own SIGINT/SIGTERM handlers."""
    code = RECORD_WITH_SIGINT_IGNORED.replace("signal.SIGINT)).start()", f"signal.{sig})).start()")
    res = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path / "rec.jsonl")],
        capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "recorded 0 samples" in res.stdout


MONITOR_WITH_SIGINT_IGNORED = r"""
import argparse, io, os, signal, sys, threading
signal.signal(signal.SIGINT, signal.SIG_IGN)  # as inherited from a background job
from firmware_py import monitor, operator_tools

class Sub:
    def undeclare(self):
        pass

class Session:
    def declare_subscriber(self, sel, cb):
        return Sub()
    def liveliness(self):
        return type("L", (), {"declare_subscriber": lambda self, *a, **k: Sub()})()
    def close(self):
        pass

operator_tools.client_session = lambda *a, **k: Session()
threading.Timer(0.5, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
args = argparse.Namespace(connect=[], config=None, site="lab", unit=[], duration=None, every=None)
sys.exit(monitor.run_monitor(args))
"""


def test_monitor_stops_on_sigint_even_when_it_was_ignored_at_start() -> None:
    """As for `pss record`: `pss monitor` without --duration stops on Ctrl-C although the
    process inherited SIGINT ignored."""
    res = subprocess.run(
        [sys.executable, "-c", MONITOR_WITH_SIGINT_IGNORED],
        capture_output=True, text=True, timeout=30,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr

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

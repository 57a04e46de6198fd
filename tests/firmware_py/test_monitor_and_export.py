"""The operator tools of the core install: the monitor's table, its connection, record
exports, and the permissions of written files."""

from __future__ import annotations

import json
import os
import socket
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from firmware_py.errors import PssError
from firmware_py.monitor import UnitView, render
from firmware_py.operator_tools import check_endpoints


def test_render_fits_80_columns_and_shows_dead_units() -> None:
    now = time.monotonic_ns()
    up = UnitView(alive=True, last_ns=now)
    for topic, p in (
        ("telemetry/fast", {"state": "active", "mode": "APSS", "vs": -0.0123, "limited": True}),
        ("telemetry/ident", {"alpha": 0.85, "mode_freq_hz": 1.84, "mode_damping": 0.31}),
        ("health", {"e2e_state": "VALID", "deadline": {"latency_us": {"p99": 123.4}}}),
        ("events", {"event": "command", "mode": "apss", "caller": "operator" * 12}),
    ):
        up.on_sample(topic, p, now)
    gone = UnitView(alive=True, last_ns=now - 5_000_000_000, state="active")  # silent 5 s
    nobus = UnitView(alive=True, last_ns=now, state="failsafe", bus="no bus")
    text = render({"plant-a/1": up, "plant-a/2": gone, "plant-a/3": nobus}, now)
    lines = text.splitlines()
    assert max(len(line) for line in lines) <= 80, text
    row1 = next(line for line in lines if line.startswith("plant-a/1"))
    assert "alive" in row1 and "APSS" in row1 and "VALID" in row1 and "yes" in row1
    assert "1.84/0.31" in row1 and "-0.0123" in row1
    assert "DEAD" in next(line for line in lines if line.startswith("plant-a/2"))
    assert "no bus" in next(line for line in lines if line.startswith("plant-a/3"))
    assert any("plant-a/1: " in line and "command" in line for line in lines)


@pytest.mark.parametrize("bad", ["foo", "tcp/127.0.0.1", "tcp//x:1", "127.0.0.1:7447"])
def test_malformed_endpoints_are_refused_with_a_message(bad: str) -> None:
    with pytest.raises(PssError, match="not a zenoh endpoint"):
        check_endpoints([bad])
    check_endpoints(["tcp/127.0.0.1:7447", "tls/board-3:7447"])


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_monitor_waits_for_a_unit_not_up_yet_and_a_bad_endpoint_is_exit_2() -> None:
    r = subprocess.run(
        [sys.executable, "-m", "firmware_py.cli", "monitor", "--connect",
         f"tcp/127.0.0.1:{_free_port()}", "--duration", "1.5"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "waiting for tcp/127.0.0.1:" in r.stderr and "waiting for units" in r.stdout
    bad = subprocess.run(
        [sys.executable, "-m", "firmware_py.cli", "monitor", "--connect", "localhost:7447"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert bad.returncode == 2 and "not a zenoh endpoint" in bad.stderr
    assert "Traceback" not in bad.stderr


def test_record_file_exports_to_comtrade_per_unit(tmp_path: Path) -> None:
    comtrade = pytest.importorskip("comtrade")
    from firmware_py.cli import main

    t0, utc0 = 5_000_000_000, 1_780_000_000_000_000_000
    lines = []
    for k in range(40):
        for unit in (1, 2):
            fast = {
                "cycle": k, "t_ns": t0 + k * 50_000_000 + (1_000_000 if k % 3 else 0),
                "utc_ns": utc0 + k * 50_000_000, "y": 0.01 * k, "vs": -0.001 * k,
                "mode": "APSS" if k > 10 else "CPSS", "state": "active", "limited": k == 5,
            }  # fmt: skip
            lines.append({"key": f"pss/lab/{unit}/telemetry/fast", "t_rx_ns": 0,
                          "utc_ns": utc0, "payload": fast})  # fmt: skip
    lines.append({"key": "pss/lab/1/health", "payload": {}})
    rec = tmp_path / "rec.jsonl"
    rec.write_text("\n".join(json.dumps(x) for x in lines) + "\nnot json\n")
    out = tmp_path / "exp"
    assert main(["export", str(rec), "--out", str(out)]) == 0
    r = comtrade.Comtrade()
    r.load(str(out / "lab-1.cfg"))
    assert r.analog_channel_ids == ["y", "vs"] and r.status_channel_ids == [
        "limited", "apss", "failsafe"
    ]  # fmt: skip
    assert r.total_samples == 40 and r.cfg.timestamp_critical  # jittered: timestamps
    assert r.start_timestamp.isoformat().startswith("2026-05-28T")  # utc0 in UTC
    assert list(r.status[1])[10:13] == [0, 1, 1]
    assert (out / "lab-2.csv").exists()


def test_written_files_are_0644(tmp_path: Path) -> None:
    from firmware_py.fileio import write_json

    old = os.umask(0o022)
    try:
        write_json(tmp_path / "a.json", {"x": 1})
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "a.json").stat().st_mode) == 0o644

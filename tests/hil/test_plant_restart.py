"""The plant (and with it the embedded hub) restarts under a running controller: the
controller fails safe, reopens its bus when the hub is back, and commands VALID again."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

pytestmark = [pytest.mark.hil, pytest.mark.slow]

SCENARIO = {
    "name": "restart",
    "system": "smib",
    "operating_point": {"P": 0.97, "pf": 0.97},
    "duration_s": 5.0,
    "events": [{"t": 1.0, "kind": "torque_step", "delta": 0.02}],
}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _pss(*args: str, **kw: object) -> subprocess.Popen[bytes]:
    return subprocess.Popen([sys.executable, "-m", "firmware_py.cli", *args], **kw)  # type: ignore[call-overload]


def _wait_listening(port: int, proc: subprocess.Popen[bytes]) -> None:
    deadline = time.monotonic() + 60.0
    while True:
        assert proc.poll() is None, "the plant exited"
        assert time.monotonic() < deadline, "the plant's hub never listened"
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return
        except OSError:
            time.sleep(0.1)


def test_plant_restart_is_survived(tmp_path: Path) -> None:
    port = _free_port()
    (tmp_path / "sc.yaml").write_text(yaml.safe_dump(SCENARIO))
    # the first plant runs longer: the controller, started once the hub is up, must be
    # running before it ends however slowly a busy machine starts a Python process
    (tmp_path / "sc1.yaml").write_text(yaml.safe_dump({**SCENARIO, "duration_s": 10.0}))
    for i in (1, 2):
        (tmp_path / f"plant{i}.yaml").write_text(
            yaml.safe_dump(
                {
                    "hub": {"port": port},
                    "units": {"G1": 1},
                    "capture": str(tmp_path / f"plant{i}.npz"),
                }
            )
        )
    (tmp_path / "ctl.yaml").write_text(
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
    log = (tmp_path / "ctl.log").open("w")
    procs: list[subprocess.Popen[bytes]] = []
    try:
        p1 = _pss(
            "plant",
            "--scenario",
            str(tmp_path / "sc1.yaml"),
            "--config",
            str(tmp_path / "plant1.yaml"),
            stdout=subprocess.DEVNULL,
        )
        procs.append(p1)
        _wait_listening(port, p1)  # the hub is up
        ctl = _pss(
            "controller",
            "--config",
            str(tmp_path / "ctl.yaml"),
            "--json",
            str(tmp_path / "report.json"),
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        procs.append(ctl)
        assert p1.wait(60) == 0  # plant 1 runs its 10 s and exits: the hub goes with it
        time.sleep(1.0)  # the controller is without a bus
        p2 = _pss(
            "plant",
            "--scenario",
            str(tmp_path / "sc.yaml"),
            "--config",
            str(tmp_path / "plant2.yaml"),
            stdout=subprocess.DEVNULL,
        )
        procs.append(p2)
        assert p2.wait(30) == 0
        ctl.terminate()
        assert ctl.wait(15) == 0
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(5)
        log.close()
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["counters"]["bus_reopens"] >= 1, report["counters"]
    with np.load(tmp_path / "plant2.npz") as z:
        valid, mode = z["G1.e2e_valid"], z["G1.cmd_mode"]
    assert valid[-1] == 1.0  # the restarted plant gets VALID commands again
    assert mode[-1] != 3.0, report  # and the controller is no longer in FAILSAFE

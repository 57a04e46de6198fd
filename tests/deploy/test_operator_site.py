"""`pss mode` and `pss status` on a TLS + access-control site, against a real controller.

The site's certificates come from ``deploy/zenoh/make-certs.sh`` in a temporary directory and
everything runs on 127.0.0.1. The controller is a board configuration with a mode file: it
starts in OFF (first boot), the operator enables APSS with a reason, a viewer is refused
with a clear message, the event and the status name the operator, and after a restart the
unit comes back in APSS, still naming who enabled it.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from tests.deploy.site_support import Tls
from tests.deploy.site_support import wait as _wait

pytestmark = pytest.mark.slow


def _pss(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "firmware_py.cli", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def _start_controller(cfg: Path, log: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "firmware_py.cli", "controller", "--config", str(cfg)],
        stderr=log.open("a"),
        stdout=subprocess.DEVNULL,
        text=True,
    )


def _wait_alive(tls: Tls, ctl: subprocess.Popen[str], log: Path) -> None:
    deadline = time.monotonic() + 60.0
    while True:
        assert ctl.poll() is None, log.read_text()
        assert time.monotonic() < deadline, "the controller's alive token never came"
        try:
            probe = tls.client("viewer")
        except Exception:  # not listening yet
            time.sleep(0.2)
            continue
        try:
            if list(probe.liveliness().get("pss/lab/1/alive", timeout=1.0)):
                status = list(probe.get("pss/lab/1/status", timeout=1.0))
                if status and json.loads(status[0].ok.payload.to_bytes()).get("operating_mode"):
                    return
        finally:
            probe.close()
        time.sleep(0.2)


def _stop(ctl: subprocess.Popen[str]) -> None:
    if ctl.poll() is None:
        ctl.terminate()
        try:
            ctl.wait(30)
        except subprocess.TimeoutExpired:
            ctl.kill()
            ctl.wait(5)


def _status(viewer: Path) -> dict[str, Any]:
    r = _pss("status", "--config", str(viewer), "--site", "lab", "--unit", "1", "--json")
    assert r.returncode == 0, r.stderr
    return dict(json.loads(r.stdout))


def test_mode_and_status_on_a_tls_site(tls: Tls, tmp_path: Path) -> None:
    mode_file = tmp_path / "mode-unit-1.json"
    cfg = tmp_path / "unit-1.yaml"
    cfg.write_text(
        yaml.safe_dump(
            {
                "bus": {"interface": "virtual", "channel": "operator-site"},
                "unit": 1,
                "operating_mode": {"path": str(mode_file), "initial": "off"},
                "telemetry": {
                    "enabled": True,
                    "site": "lab",
                    "config_file": str(tls.controller_config()),
                },
            }
        )
    )
    viewer, operator = tls.client_config("viewer"), tls.client_config("operator")
    log = tmp_path / "ctl.log"
    ctl = _start_controller(cfg, log)
    try:
        _wait_alive(tls, ctl, log)
        first = _status(viewer)
        assert first["operating_mode"]["mode"] == "off"  # first boot: never APSS by itself
        assert first["operating_mode"]["source"] == "initial"
        assert first["version"] and first["bus"]["state"] == "ok"
        human = _pss("status", "--config", str(viewer), "--site", "lab", "--unit", "1")
        assert human.returncode == 0 and "mode off" in human.stdout, human.stdout
        assert all(len(line) <= 80 for line in human.stdout.splitlines()), human.stdout

        refused = _pss(
            "mode", "apss", "--config", str(viewer), "--site", "lab", "--unit", "1",
            "--timeout", "1",
        )  # fmt: skip
        assert refused.returncode == 1, refused.stderr
        assert "refused" in refused.stderr and "may not command" in refused.stderr
        assert not mode_file.exists()  # nothing changed

        wild = _pss("mode", "apss", "--config", str(operator), "--site", "lab", "--unit", "*")
        assert wild.returncode == 2 and "--all" in wild.stderr

        done = _pss(
            "mode", "apss", "--config", str(operator), "--site", "lab", "--unit", "1",
            "--reason", "commissioned: identifier converged, test 7",
        )  # fmt: skip
        assert done.returncode == 0, done.stderr
        answer = json.loads(done.stdout)
        assert answer["ok"] and answer["mode"] == "apss" and answer["previous"] == "off"
        assert answer["caller"] == "operator" and answer["persisted"] is True
        kept = json.loads(mode_file.read_text())
        assert kept["mode"] == "apss" and kept["by"] == "operator"
        assert kept["reason"] == "commissioned: identifier converged, test 7"

        _wait(lambda: _status(viewer)["operating_mode"]["mode"] == "apss", "status shows apss")
        st = _status(viewer)
        assert st["operating_mode"]["by"] == "operator"
        assert st["last_event"]["event"] in ("command", "state")
        assert "operator command from operator: mode off -> apss" in log.read_text()
    finally:
        _stop(ctl)
    assert ctl.returncode == 0, log.read_text()

    ctl = _start_controller(cfg, log)  # a restart keeps the operator's decision
    try:
        _wait_alive(tls, ctl, log)
        again = _status(viewer)["operating_mode"]
    finally:
        _stop(ctl)
    assert again["mode"] == "apss" and again["by"] == "operator" and again["source"] == "file"
    assert again["reason"] == "commissioned: identifier converged, test 7"

"""The systemd units pass `systemd-analyze verify` (with paths pointed at this checkout)."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "deploy"


def _verify(
    tmp_path: Path, unit: str, instance: str | None = None
) -> subprocess.CompletedProcess[str]:
    text = (DEPLOY / unit).read_text()
    text = text.replace("/opt/pss/venv/bin/pss", str(Path(sys.executable).parent / "pss"))
    text = text.replace("/opt/pss/deploy/", str(DEPLOY) + "/")
    name = unit.replace("@.", f"@{instance}.") if instance else unit
    (tmp_path / name).write_text(text)
    return subprocess.run(
        ["systemd-analyze", "verify", str(tmp_path / name)],
        capture_output=True,
        text=True,
        timeout=60,
    )


@pytest.mark.skipif(
    shutil.which("systemd-analyze") is None,
    reason="systemd-analyze not installed (.ci/run installs systemd)",
)
@pytest.mark.parametrize(
    "unit, instance",
    [
        ("pss-controller@.service", "1"),
        ("pss-can-setup.service", None),
        ("pss-cpu-idle.service", None),
    ],
)
def test_unit_verifies(tmp_path: Path, unit: str, instance: str | None) -> None:
    r = _verify(tmp_path, unit, instance)
    assert r.returncode == 0, r.stdout + r.stderr
    assert not (r.stdout + r.stderr).strip(), r.stdout + r.stderr


def test_controller_unit_has_the_required_settings() -> None:
    text = (DEPLOY / "pss-controller@.service").read_text()
    for setting in (
        "Type=notify",
        "WatchdogSec=",
        "Restart=on-failure",
        "CPUSchedulingPolicy=fifo",
        "LimitMEMLOCK=infinity",
        "User=pss",
    ):
        assert setting in text, setting
    assert "Wants=pss-can-setup.service pss-cpu-idle.service" in text


def test_cpu_idle_unit_limits_the_controllers_cpu_and_never_fails_their_start() -> None:
    ctl = (DEPLOY / "pss-controller@.service").read_text()
    idle = (DEPLOY / "pss-cpu-idle.service").read_text()
    cpu = next(line.split("=")[1] for line in ctl.splitlines() if line.startswith("CPUAffinity="))
    path = f"/sys/devices/system/cpu/cpu{cpu}/power/pm_qos_resume_latency_us"
    assert f"ExecStart=-/bin/sh -c 'echo n/a > {path}'" in idle
    assert f"ExecStop=-/bin/sh -c 'echo 0 > {path}'" in idle
    assert "StopWhenUnneeded=yes" in idle and "RemainAfterExit=yes" in idle
    assert "pss-cpu-idle.service" in (DEPLOY / "install.sh").read_text()


def test_board_config_is_a_valid_service_config() -> None:
    from firmware_py.service.config import load_service_config

    cfg = load_service_config(DEPLOY / "unit-1.yaml")
    assert cfg.unit == 1 and cfg.bus.channel == "can0"
    assert cfg.controller.u_max == 0.1

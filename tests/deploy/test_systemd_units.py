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
    text = text.replace("/opt/pss/current/venv/bin/pss", str(Path(sys.executable).parent / "pss"))
    text = text.replace("/opt/pss/current/deploy/", str(DEPLOY) + "/")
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
        ("pss-can-setup@.service", "can0"),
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
        "RestartPreventExitStatus=2",  # a bad config is not restarted in a loop
        "StartLimitIntervalSec=300",
        "LimitRTPRIO=90",
        "LimitMEMLOCK=infinity",
        "CAP_SYS_NICE",
        "User=pss",
        "ExecStart=/opt/pss/current/venv/bin/pss controller --config /etc/pss/unit-%i.yaml",
    ):
        assert setting in text, setting
    # the real-time CPU and the CAN interface are the board's (config), not the unit's
    for absent in ("CPUAffinity=", "CPUSchedulingPolicy=", "can0", "BindsTo="):
        assert absent not in text, absent


def test_can_setup_binds_to_the_device_and_takes_the_board_bit_rate() -> None:
    text = (DEPLOY / "pss-can-setup@.service").read_text()
    for setting in (
        "BindsTo=sys-subsystem-net-devices-%i.device",
        "After=sys-subsystem-net-devices-%i.device",
        "WantedBy=sys-subsystem-net-devices-%i.device",
        "StartLimitIntervalSec=0",
        "EnvironmentFile=/etc/pss/board.env",
        "can-setup.sh %i ${PSS_CAN_BITRATE} ${PSS_CAN_RESTART_MS}",
    ):
        assert setting in text, setting
    assert "500000" not in text


def test_cpu_idle_unit_limits_the_board_rt_cpu_and_never_fails_a_start() -> None:
    idle = (DEPLOY / "pss-cpu-idle.service").read_text()
    path = "/sys/devices/system/cpu/cpu$${PSS_RT_CPU}/power/pm_qos_resume_latency_us"
    assert f"ExecStart=-/bin/sh -c 'echo n/a > {path}'" in idle
    assert f"ExecStop=-/bin/sh -c 'echo 0 > {path}'" in idle
    assert "EnvironmentFile=/etc/pss/board.env" in idle
    assert "StopWhenUnneeded=yes" in idle and "RemainAfterExit=yes" in idle
    assert (
        "Wants=network-online.target pss-cpu-idle.service"
        in (DEPLOY / "pss-controller@.service").read_text()
    )

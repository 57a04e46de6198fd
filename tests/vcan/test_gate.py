"""The skip-or-fail rule of the vcan tests (runs everywhere, needs no CAN)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.vcan import gate

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(
    ("value", "demanded"),
    [
        (None, False),
        ("", False),
        ("0", False),
        ("false", False),
        ("No", False),
        ("off", False),
        ("1", True),
        ("yes", True),
        ("true", True),
        (" 1 ", True),
    ],
)
def test_required_reads_pss_vcan(value: str | None, demanded: bool) -> None:
    env = {} if value is None else {gate.REQUIRE_ENV: value}
    assert gate.required(env) is demanded


def test_channel_defaults_to_vcan0() -> None:
    assert gate.channel({}) == "vcan0"
    assert gate.channel({gate.CHANNEL_ENV: "vcan7"}) == "vcan7"


def test_decide() -> None:
    up, down = gate.Probe(True, "vcan0 is up"), gate.Probe(False, "no AF_CAN")
    assert gate.decide(up, demanded=False)[0] is gate.Verdict.RUN
    assert gate.decide(up, demanded=True)[0] is gate.Verdict.RUN
    verdict, reason = gate.decide(down, demanded=False)
    assert verdict is gate.Verdict.SKIP and "no AF_CAN" in reason and "PSS_VCAN=1" in reason
    verdict, reason = gate.decide(down, demanded=True)
    assert verdict is gate.Verdict.FAIL and "no AF_CAN" in reason


def test_probe_of_a_missing_interface_says_why() -> None:
    probe = gate.probe_socketcan("pssnosuch0")
    assert not probe.ok and probe.reason


def _run_one_vcan_test(demand: str | None) -> subprocess.CompletedProcess[str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("PSS_VCAN")}
    env[gate.CHANNEL_ENV] = "pssnosuch0"  # never usable, on any machine
    if demand is not None:
        env[gate.REQUIRE_ENV] = demand
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-q",
            "-rs",  # print the skip reason, which the test reads
            "-p",
            "no:cacheprovider",
            "tests/vcan/test_shutdown.py::test_shutdown_closes_every_socket",
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


def test_a_demanded_vcan_test_fails_and_an_optional_one_skips() -> None:
    """End to end through pytest: PSS_VCAN=1 without vcan is a failure, not a skip."""
    optional = _run_one_vcan_test(None)
    assert optional.returncode == 0, optional.stdout + optional.stderr
    assert "1 skipped" in optional.stdout and "pssnosuch0" in optional.stdout
    demanded = _run_one_vcan_test("1")
    assert demanded.returncode == 1, demanded.stdout + demanded.stderr
    assert "1 error" in demanded.stdout and "PSS_VCAN=1 demands" in demanded.stdout

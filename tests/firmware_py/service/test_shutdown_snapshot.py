"""SIGTERM/SIGINT handling, the identifier snapshot (atomic write, periodic, restore)."""

from __future__ import annotations

import json
import logging
import os
import signal
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from firmware_py.errors import ConfigError
from firmware_py.service.runner import install_stop_handlers
from firmware_py.service.snapshot import SERVICE_SNAPSHOT_FORMAT, restore_snapshot
from protocol.frames import PssMode, PssState

from .conftest import Rig, last_cmd, statuses


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_signal_stops_the_loop_and_shutdown_sends_zero(
    make_rig: Callable[..., Rig], tmp_path: Path, signum: int
) -> None:
    path = tmp_path / "snap.json"
    rig = make_rig(snapshot={"path": str(path), "period_s": 0})
    clock = rig.clock
    real_sleep = clock.sleep_until

    def sleep_then_signal(deadline: int) -> None:
        real_sleep(deadline)
        rig.collect()  # the AVR side reads the command (its counter goes into CmdEcho)
        rig.send_input()
        rig.k += 1
        if len(clock.sleeps) == 70:
            os.kill(os.getpid(), signum)  # arrives "during" the 70th sleep

    clock.sleep_until = sleep_then_signal  # type: ignore[method-assign,assignment]
    restore = install_stop_handlers(rig.service)
    try:
        n = rig.service.run(max_cycles=1000)
    finally:
        restore()
    assert n == 70 and rig.service.stop_requested
    assert abs(last_cmd(rig.collect()).vs) > 0.0
    rig.service.shutdown()
    frames = rig.collect()
    cmd = last_cmd(frames)
    assert cmd.vs == 0.0 and cmd.mode is PssMode.OFF
    assert statuses(frames)[-1].value.state is PssState.STOPPING
    assert path.exists() and rig.service.counters.snapshot_writes == 1
    assert signal.getsignal(signum) is not None  # handlers restored


def test_stop_handlers_are_restored(make_rig: Callable[..., Rig]) -> None:
    rig = make_rig()
    before = signal.getsignal(signal.SIGTERM)
    restore = install_stop_handlers(rig.service)
    assert signal.getsignal(signal.SIGTERM) is not before
    restore()
    assert signal.getsignal(signal.SIGTERM) is before


def test_snapshot_written_periodically_and_atomically(
    make_rig: Callable[..., Rig], tmp_path: Path
) -> None:
    path = tmp_path / "state" / "unit1.json"
    rig = make_rig(snapshot={"path": str(path), "period_s": 1.0})
    rig.cycles(19)
    assert not path.exists()
    rig.cycles(2)  # passes t0 + 1 s
    assert path.exists() and rig.service.counters.snapshot_writes == 1
    data = json.loads(path.read_text())
    assert data["format"] == SERVICE_SNAPSHOT_FORMAT and data["unit"] == 1
    assert data["controller"]["identifier"]["updates"] > 0
    assert [p.name for p in path.parent.iterdir()] == ["unit1.json"]  # no temp file left
    inode = path.stat().st_ino
    rig.cycles(20)
    assert rig.service.counters.snapshot_writes == 2
    assert path.stat().st_ino != inode  # replaced by rename, not rewritten in place


def test_snapshot_not_rewritten_without_identifier_updates(
    make_rig: Callable[..., Rig], tmp_path: Path
) -> None:
    path = tmp_path / "unit1.json"
    rig = make_rig(snapshot={"path": str(path), "period_s": 1.0})
    rig.cycles(30, send=False)  # no input: the identifier never updates
    assert rig.service.counters.snapshot_writes == 0


def test_snapshot_restored_at_start(make_rig: Callable[..., Rig], tmp_path: Path) -> None:
    path = tmp_path / "unit1.json"
    first = make_rig(snapshot={"path": str(path), "period_s": 0})
    first.cycles(80)
    first.service.shutdown()
    theta = first.service.controller.identifier.theta.copy()
    second = make_rig(snapshot={"path": str(path), "period_s": 0})
    second.service.start()
    assert second.service.restored
    np.testing.assert_allclose(second.service.controller.identifier.theta, theta, rtol=1e-12)
    assert second.service.report()["snapshot_restored"] is True


@pytest.mark.parametrize(
    ("content", "why"),
    [
        ("{not json", "not JSON"),
        ('{"format": "other"}', "format"),
        (json.dumps({"format": SERVICE_SNAPSHOT_FORMAT, "unit": 2, "controller": {}}), "unit 2"),
    ],
)
def test_a_file_that_is_not_this_units_snapshot_is_never_replaced(
    make_rig: Callable[..., Rig], tmp_path: Path, content: str, why: str
) -> None:
    """Issue 11: ``snapshot.path`` never replaces a file that is not a snapshot (this test
    used to expect a warning, a fresh start and the file overwritten at shutdown)."""
    path = tmp_path / "unit1.json"
    path.write_text(content)
    rig = make_rig(snapshot={"path": str(path), "period_s": 0})
    with pytest.raises(ConfigError, match=why) as info:
        rig.service.start()
    assert info.value.field == "snapshot.path"
    rig.service.shutdown()
    assert path.read_text() == content


def test_an_unusable_snapshot_of_this_unit_warns_and_starts_fresh(
    make_rig: Callable[..., Rig], tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    path = tmp_path / "unit1.json"
    path.write_text(json.dumps({"format": SERVICE_SNAPSHOT_FORMAT, "unit": 1}))
    rig = make_rig(snapshot={"path": str(path), "period_s": 0})
    with caplog.at_level(logging.WARNING):
        rig.service.start()
    assert not rig.service.restored
    assert any("controller section" in r.getMessage() for r in caplog.records)
    rig.cycles(5)
    assert rig.service.counters.exceptions == 0
    rig.service.shutdown()
    assert json.loads(path.read_text())["controller"]  # ours: replaced by a good one


def test_snapshot_of_another_identifier_config_is_refused(
    make_rig: Callable[..., Rig], tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    path = tmp_path / "unit1.json"
    first = make_rig(snapshot={"path": str(path), "period_s": 0})
    first.cycles(60)
    first.service.shutdown()
    other = make_rig(
        snapshot={"path": str(path), "period_s": 0}, controller={"identifier": {"p0": 500.0}}
    )
    with caplog.at_level(logging.WARNING):
        other.service.start()
    assert not other.service.restored
    assert any("different identifier configuration" in r.getMessage() for r in caplog.records)


def test_missing_snapshot_is_a_fresh_start(make_rig: Callable[..., Rig], tmp_path: Path) -> None:
    rig = make_rig()
    assert not restore_snapshot(tmp_path / "none.json", rig.service.controller, 1)


def test_snapshot_write_failure_is_counted(make_rig: Callable[..., Rig], tmp_path: Path) -> None:
    state = tmp_path / "state"
    state.mkdir()
    rig = make_rig(snapshot={"path": str(state / "unit1.json"), "period_s": 0.5})
    rig.service.start()
    state.rmdir()
    state.write_text("x")  # the directory became a file after start: every write fails
    rig.cycles(25)
    rig.service.shutdown()
    c = rig.service.counters
    assert c.snapshot_errors >= 1 and c.snapshot_writes == 0 and c.exceptions == 0

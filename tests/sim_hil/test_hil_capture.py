"""The plant capture's journal and the HIL processes' rate-limited logging (issue 11, item 7)."""

from __future__ import annotations

import io
import json
import logging
from pathlib import Path

import numpy as np
import pytest

from firmware_py.errors import SimulationError
from sim_hil.hil.capture import PlantCapture, journal_path
from sim_hil.hil.lograte import RateLimitFilter, configure_process_logging


def _fill(cap: PlantCapture, n: int) -> None:
    for k in range(n):
        t = k * 0.05
        cap.add(t, 100.0 + t, {"G1.domega": 1e-4 * k, "G1.vs_applied": -1e-3 * k})


def test_the_journal_holds_every_second_and_save_replaces_it(tmp_path: Path) -> None:
    path = tmp_path / "plant.npz"
    cap = PlantCapture()
    cap.open_journal(path)
    _fill(cap, 61)  # t = 0 … 3.0 s: chunks written at t = 0, 1, 2 and 3 s
    part = PlantCapture.load(path)  # no NPZ yet: the journal
    assert json.loads(str(part["meta"]))["complete"] is False
    np.testing.assert_array_equal(part["t"], np.asarray(cap.t))  # bit-exact, none missing
    np.testing.assert_array_equal(part["G1.vs_applied"], np.asarray(cap.columns["G1.vs_applied"]))
    _fill(cap, 10)  # 0.5 s more: not yet in the journal (under a second)
    assert PlantCapture.load(path)["t"].size == 61
    cap.save(path, {"scenario": "x"})
    assert not journal_path(path).exists()
    full = PlantCapture.load(path)
    assert full["t"].size == 71 and json.loads(str(full["meta"])) == {"scenario": "x"}
    with np.load(path) as z:  # the NPZ format the readers had before is unchanged
        assert set(z.files) == {"t", "wall", "meta", "G1.domega", "G1.vs_applied"}


def test_a_journal_cut_by_a_kill_keeps_its_whole_chunks(tmp_path: Path) -> None:
    path = tmp_path / "plant.npz"
    cap = PlantCapture()
    cap.open_journal(path)
    _fill(cap, 41)  # chunks at 0, 1, 2 s
    size = journal_path(path).stat().st_size
    with journal_path(path).open("r+b") as fh:
        fh.truncate(size - 50)  # the last chunk cut short
    got = PlantCapture.load(journal_path(path))
    assert got["t"].size == 21 and got["t"][-1] == pytest.approx(1.0)
    with pytest.raises(SimulationError, match="no capture"):
        PlantCapture.load(tmp_path / "other.npz")


def test_a_failing_journal_does_not_stop_the_capture(tmp_path: Path) -> None:
    cap = PlantCapture()
    cap.open_journal(tmp_path / "plant.npz")
    assert cap._journal is not None
    cap._journal.close()  # every write now fails
    _fill(cap, 30)
    assert cap.journal_errors == 1 and len(cap.t) == 30  # counted once, rows kept
    cap.save(tmp_path / "plant.npz", {})
    assert PlantCapture.load(tmp_path / "plant.npz")["t"].size == 30


def test_repeated_messages_are_rate_limited_per_call_site() -> None:
    now = [0.0]
    f = RateLimitFilter(10.0, clock=lambda: now[0])
    lib = logging.getLogger("can.interfaces.socketcand")

    def rec(msg: str, line: int, level: int = logging.WARNING) -> logging.LogRecord:
        return lib.makeRecord(lib.name, level, "socketcand.py", line, msg, None, None)

    passed = [f.filter(rec("Got incomplete message", 307)) for _ in range(1000)]
    assert passed.count(True) == 1 and f.suppressed_total == 999
    assert f.filter(rec("Failed to connect", 200))  # another place: its own budget
    assert f.filter(rec("boom", 1, logging.CRITICAL)) and f.filter(rec("boom", 1, 50))
    now[0] = 10.0
    r = rec("Got incomplete message", 307)
    assert (
        f.filter(r) and r.getMessage() == "Got incomplete message (999 similar messages suppressed)"
    )


def test_process_logging_writes_a_flood_as_one_line() -> None:
    root = logging.getLogger()
    saved = (list(root.handlers), root.level)
    out = io.StringIO()
    try:
        configure_process_logging(stream=out)
        lib = logging.getLogger("can.interfaces.socketcand")
        for i in range(500):
            lib.warning(f"Invalid Frame: < frame {i} >")
        logging.getLogger("sim_hil.hil.plant").info("plant started")
    finally:
        root.handlers[:] = saved[0]
        root.setLevel(saved[1])
    lines = out.getvalue().splitlines()
    assert len(lines) == 2, lines
    assert "Invalid Frame: < frame 0 >" in lines[0] and "plant started" in lines[1]

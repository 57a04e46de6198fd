"""`pss hil` as an integrator uses it: COMTRADE and CSV of the plant capture, a CAN log
decodable with the DBC, the hub's endpoint printed, and 'all' running every scenario.

One real-time run of smib-normal-load (12 s, plus commissioning) through the command line.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import can
import cantools
import numpy as np
import pytest

from sim_hil.scenarios import NAMED

ROOT = Path(__file__).resolve().parents[2]
DBC = ROOT / "protocol" / "pss.dbc"


@pytest.mark.hil
@pytest.mark.slow
def test_hil_exports_comtrade_and_a_decodable_can_log(tmp_path: Path) -> None:
    comtrade = pytest.importorskip("comtrade")
    out, log = tmp_path / "exp", tmp_path / "can.log"
    before = datetime.now(UTC).replace(tzinfo=None)
    r = subprocess.run(
        [sys.executable, "-m", "firmware_py.cli", "hil", "--scenario", "smib-normal-load",
         "--commission", "5", "--no-lockstep", "--export", str(out), "--can-log", str(log),
         "--workdir", str(tmp_path / "w")],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    assert "socketcand hub on 127.0.0.1:" in r.stdout and "cantools monitor" in r.stdout
    # COMTRADE of the plant capture: its channels, units, one sample per capture row, UTC
    rec = comtrade.Comtrade()
    rec.load(str(out / "smib-normal-load-hil.cfg"))
    with np.load(tmp_path / "w" / "plant.npz") as z:
        rows = len(z["t"])
        domega = z["G1.domega"]
    ids = rec.analog_channel_ids
    for name in ("G1.domega", "G1.delta", "G1.pe", "G1.vt", "G1.vs", "G1.vs_applied"):
        assert name in ids, ids
    units = {c.name: c.uu for c in rec.cfg.analog_channels}
    assert units["G1.domega"] == "pu" and units["G1.delta"] == "rad"
    assert units["G1.cmd_age_ms"] == "ms"
    assert rec.status_channel_ids == ["G1.e2e_valid"]
    assert rec.total_samples == rows and rows >= 12 * 20
    got = np.asarray(rec.analog[ids.index("G1.domega")])
    assert np.max(np.abs(got - domega)) <= 1e-9 * max(1.0, float(np.max(np.abs(domega))))
    start = rec.start_timestamp  # the plant host's UTC at the first row
    assert before <= start <= datetime.now(UTC).replace(tzinfo=None)
    assert rec.cfg.rec_dev_id == "pss hil plant capture"
    assert (out / "smib-normal-load-hil.csv").read_text().splitlines()[0].startswith("t_s,utc,")
    # the CAN log, decoded with the DBC by cantools' own command
    text = log.read_text()
    assert text.count("\n") > 12 * 200, "PSS_INPUT at 200 Hz for 12 s at least"
    dec = subprocess.run(
        [sys.executable, "-m", "cantools", "decode", "--single-line", str(DBC)],
        input=text, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert dec.returncode == 0, dec.stderr
    names = [
        line.split("(", 1)[1].split("(", 1)[0].strip()
        for line in dec.stdout.splitlines()
        if "::" in line or "(" in line
    ]
    assert any("PSS_INPUT_U01" in n for n in names), dec.stdout[:500]
    assert any("AVR_PSS_CMD_U01" in n for n in names)
    assert any("PSS_STATUS_U01" in n for n in names)


def test_can_log_recorder_writes_blf_that_cantools_decodes(tmp_path: Path) -> None:
    from protocol.codec import default_codec
    from protocol.e2e import SequenceCounter
    from protocol.frames import PssInput
    from sim_hil.canlog import CanLogRecorder

    path = tmp_path / "x.blf"
    rec = CanLogRecorder({"interface": "virtual", "channel": "canlog-test"}, path)
    tx = can.Bus(interface="virtual", channel="canlog-test", ignore_config=True)
    codec, counter = default_codec(), SequenceCounter()
    try:
        for k in range(20):
            tx.send(codec.encode(PssInput(0.01 * k, 1e-4 * k, 1.0), unit=1, counter=counter.next()))
        deadline = time.monotonic() + 30
        while rec.frames < 20 and time.monotonic() < deadline:  # the notifier's thread
            time.sleep(0.02)
    finally:
        rec.stop()
        tx.shutdown()
    db = cantools.database.load_file(str(DBC))
    msgs = list(can.BLFReader(str(path)))
    assert len(msgs) == 20
    decoded = [db.decode_message(m.arbitration_id, m.data) for m in msgs]
    assert [round(d["DeltaP"], 4) for d in decoded][:3] == [0.0, 0.01, 0.02]


def test_can_log_suffix_is_checked_before_anything_runs() -> None:
    from firmware_py.errors import PssError
    from sim_hil.canlog import check_log_path

    with pytest.raises(PssError, match="unknown log format"):
        check_log_path("run.pcap")


def test_scenario_all_runs_every_named_scenario(monkeypatch: pytest.MonkeyPatch) -> None:
    """'all' runs each scenario in turn (it used to run the first one only)."""
    from sim_hil.hil import hil_cli

    ran: list[str] = []

    def fake(args: argparse.Namespace, sc: Any, console: Any, log: Path | None) -> Any:
        ran.append(sc.name)
        return [], 0, {}

    monkeypatch.setattr(hil_cli, "_run_one", fake)
    args = argparse.Namespace(scenario="all", can_log=None, json=None, plot=None)
    assert hil_cli.run_hil_command(args) == 0
    assert ran == list(NAMED)

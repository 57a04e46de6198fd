"""COMTRADE (IEEE C37.111-2013) and CSV files, read back with the `comtrade` package (PyPI),
an implementation independent of the writer."""

from __future__ import annotations

import csv
import json
import math
import stat
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
import pytest

from firmware_py.export.comtrade import (
    AnalogChannel,
    ExportError,
    Recording,
    StatusChannel,
    write_comtrade,
)
from firmware_py.export.csvfile import write_csv

comtrade = pytest.importorskip("comtrade")

START = datetime(2026, 3, 4, 5, 6, 7, 890123, tzinfo=UTC)


def _read(cfg: Path) -> object:
    rec = comtrade.Comtrade()
    rec.load(str(cfg))
    return rec


def _rec(t: np.ndarray) -> Recording:
    return Recording(
        "lab",
        "unit 1",
        t,
        START,
        [
            AnalogChannel("G1.domega", "pu", 1e-3 * np.sin(2 * np.pi * 1.8 * t), "G1"),
            AnalogChannel("G1.vs", "pu", np.where(t > 1.0, np.nan, 0.05 * t), "G1"),
            AnalogChannel("G1.const", "pu", np.full_like(t, 0.7), "G1"),
        ],
        [StatusChannel("G1.e2e_valid", (t > 0.5).astype(float), "G1")],
        trigger_s=1.0,
    )


@pytest.mark.parametrize(
    "fmt, tol", [("BINARY32", 1e-9), ("BINARY", 2e-3 / 65534 * 1.01), ("ASCII", 2e-3 / 199996)]
)
def test_round_trip_through_an_independent_reader(tmp_path: Path, fmt: str, tol: float) -> None:
    """Names, units, sample count, times (UTC), values within the format's resolution
    (range/(2·limit): ±2³¹, ±2¹⁵, ±99998), missing values as NaN, status bits."""
    t = np.arange(41) * 0.05
    rec = _rec(t)
    cfg, dat = write_comtrade(rec, tmp_path, "run", fmt)
    r = _read(cfg)
    assert r.rev_year == "2013" and r.ft == fmt
    assert r.analog_channel_ids == ["G1.domega", "G1.vs", "G1.const"]
    assert [c.uu for c in r.cfg.analog_channels] == ["pu", "pu", "pu"]
    assert r.status_channel_ids == ["G1.e2e_valid"]
    assert r.total_samples == 41 and r.cfg.sample_rates == [[20.0, 41]]
    assert r.start_timestamp == START.replace(tzinfo=None)
    assert r.trigger_timestamp == (START + timedelta(seconds=1)).replace(tzinfo=None)
    assert np.allclose(r.time, t, atol=1e-6)
    assert np.max(np.abs(np.asarray(r.analog[0]) - rec.analog[0].values)) <= tol
    vs = np.asarray(r.analog[1])
    assert np.isnan(vs[t > 1.0]).all() and np.allclose(vs[t <= 1.0], 0.05 * t[t <= 1.0], atol=1e-6)
    assert np.allclose(r.analog[2], 0.7, atol=1e-6)
    assert list(r.status[0]) == [int(x > 0.5) for x in t]
    for p in (cfg, dat):
        assert stat.S_IMODE(p.stat().st_mode) == 0o644
    assert not list(tmp_path.glob(".*.tmp"))


def test_uneven_samples_carry_their_timestamps(tmp_path: Path) -> None:
    """Telemetry arrives with jitter: nrates 0, the .dat's timestamps are the time base."""
    t = np.cumsum(np.r_[0.0, 0.05 + 0.003 * np.sin(np.arange(30))])
    cfg, _ = write_comtrade(_rec(t), tmp_path, "jitter")
    r = _read(cfg)
    assert r.cfg.nrates == 1 and r.cfg.timestamp_critical  # nrates 0 in the file
    assert np.allclose(r.time, t - t[0], atol=1e-6)


def test_csv_has_utc_and_units(tmp_path: Path) -> None:
    t = np.arange(5) * 0.05
    path = write_csv(_rec(t), tmp_path / "run.csv")
    rows = list(csv.reader(path.open()))
    assert rows[0] == [
        "t_s",
        "utc",
        "G1.domega [pu]",
        "G1.vs [pu]",
        "G1.const [pu]",
        "G1.e2e_valid",
    ]
    assert rows[1][1] == "2026-03-04T05:06:07.890123Z"
    assert rows[2][1] == "2026-03-04T05:06:07.940123Z"
    assert len(rows) == 6 and float(rows[3][0]) == pytest.approx(0.1)
    assert stat.S_IMODE(path.stat().st_mode) == 0o644


def test_bad_recordings_are_refused_by_name() -> None:
    t = np.arange(3) * 0.1
    with pytest.raises(ExportError, match=r"G1\.x: 2 samples, expected 3"):
        Recording("s", "d", t, START, [AnalogChannel("G1.x", "pu", np.zeros(2))])
    with pytest.raises(ExportError, match="commas"):
        Recording("s", "d", t, START, [AnalogChannel("a,b", "pu", np.zeros(3))])
    with pytest.raises(ExportError, match="time zone"):
        Recording("s", "d", t, START.replace(tzinfo=None), [])
    with pytest.raises(ExportError, match="increase"):
        Recording("s", "d", t[::-1], START, [])


def test_study_run_exports_comtrade_read_back(tmp_path: Path) -> None:
    """`pss study run --export DIR`: one recording per run, the recorded machine's signals
    with their units, one sample per controller period."""
    from firmware_py.cli import main
    from sim_hil.scenarios import NAMED

    out = tmp_path / "exp"
    js = tmp_path / "runs.json"
    rc = main(
        ["study", "run", "smib-normal-load", "--pss", "none,apss", "--commission", "2",
         "--workers", "0", "--export", str(out), "--json", str(js)]
    )  # fmt: skip
    assert rc == 0
    n = round(NAMED["smib-normal-load"].duration_s * 20) + 1
    for pss in ("none", "apss"):
        r = _read(out / f"smib-normal-load-{pss}.cfg")
        assert r.analog_channel_ids == [
            "G1.domega", "G1.delta", "G1.pe", "G1.vt", "G1.efd", "G1.vs"
        ]  # fmt: skip
        assert [c.uu for c in r.cfg.analog_channels] == ["pu", "rad", "pu", "pu", "pu", "pu"]
        assert r.total_samples == n and r.cfg.sample_rates == [[20.0, n]]
        assert r.station_name == "smib-normal-load"
        domega = np.asarray(r.analog[0])
        iae = float(np.sum(np.abs(domega)) * 0.05)
        runs = {x["pss"]: x for x in json.loads(js.read_text())["runs"]}
        assert iae == pytest.approx(runs[pss]["metrics"]["iae_domega"], rel=1e-6)
        rows = list(csv.reader((out / f"smib-normal-load-{pss}.csv").open()))
        assert len(rows) == n + 1 and rows[0][2] == "G1.domega [pu]"
        assert math.isclose(float(rows[-1][0]), NAMED["smib-normal-load"].duration_s)

"""Nothing is lost on a crash (issue 11, item 7): a killed plant leaves its capture up to the
last second, a killed `pss hil` takes its plant and controllers with it, and the plant's
errors reach the user when its log cannot be written."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from sim_hil.hil.orchestrate import HilError, run_hil
from sim_hil.scenarios import load_scenario_file

pytestmark = [pytest.mark.hil, pytest.mark.slow]

LONG = {
    "name": "long-quiet",
    "system": "smib",
    "operating_point": {"P": 0.97, "pf": 0.97},
    "duration_s": 120.0,
    "events": [{"t": 1.0, "kind": "torque_step", "delta": 0.02}],
}


def _pss(*args: str, **kw: object) -> subprocess.Popen[str]:
    return subprocess.Popen(  # type: ignore[call-overload]
        [sys.executable, "-m", "firmware_py.cli", *args], text=True, **kw
    )


def _gone(pid: int) -> bool:
    """True once ``pid`` has exited (gone, or a zombie nobody reaped yet)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True
    return stat.rsplit(")", 1)[1].split()[0] in ("Z", "X")


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(d.name))
    return out


def _kill(pids: list[int]) -> None:
    for pid in pids:
        if not _gone(pid):
            os.kill(pid, signal.SIGKILL)


def test_a_killed_plant_leaves_its_capture_up_to_the_last_second(tmp_path: Path) -> None:
    (tmp_path / "sc.yaml").write_text(yaml.safe_dump(LONG))
    capture = tmp_path / "plant.npz"
    (tmp_path / "plant.yaml").write_text(
        yaml.safe_dump({"hub": {"port": 0}, "units": {"G1": 1}, "capture": str(capture)})
    )
    plant = _pss(
        "plant", "--scenario", str(tmp_path / "sc.yaml"), "--config", str(tmp_path / "plant.yaml"),
        "--control", stdin=subprocess.PIPE, stdout=subprocess.PIPE,
        stderr=(tmp_path / "plant.log").open("w"),
    )  # fmt: skip
    assert plant.stdin is not None and plant.stdout is not None
    try:
        assert json.loads(plant.stdout.readline())["event"] == "ready"
        plant.stdin.write("start\n")
        plant.stdin.flush()
        seen = 0.0
        while seen < 3.0:  # progress every 0.5 s of scenario time
            ev = json.loads(plant.stdout.readline())
            if ev["event"] == "progress":
                seen = float(ev["t"])
    finally:
        plant.kill()
        plant.wait(10)
    assert not capture.exists()  # no time to write the NPZ
    part = Path(str(capture) + ".part")
    assert part.exists(), "no capture journal: everything was lost"
    from sim_hil.hil.capture import PlantCapture

    data = PlantCapture.load(capture)
    t = data["t"]
    assert t[-1] >= seen - 1.0 - 1e-9  # at most a second lost
    assert t.size == round(t[-1] / 0.05) + 1  # every controller period up to there
    assert json.loads(str(data["meta"]))["complete"] is False
    out = tmp_path / "png"
    assert subprocess.run(
        [sys.executable, "-m", "firmware_py.cli", "plot", str(part), "--out", str(out)],
        capture_output=True, timeout=120,
    ).returncode == 0  # fmt: skip
    assert (out / "capture-G1.png").stat().st_size > 5_000


def test_a_killed_pss_hil_takes_its_plant_and_controllers_with_it(tmp_path: Path) -> None:
    (tmp_path / "sc.yaml").write_text(yaml.safe_dump(LONG))
    work = tmp_path / "work"
    hil = _pss(
        "hil", "--scenario", str(tmp_path / "sc.yaml"), "--commission", "0", "--no-lockstep",
        "--workdir", str(work), stdout=subprocess.DEVNULL,
        stderr=(tmp_path / "hil.log").open("w"),
    )  # fmt: skip
    kids: list[int] = []
    try:
        deadline = time.monotonic() + 120.0
        journal = work / "plant.npz.part"
        both_since = None
        while not (journal.exists() and journal.stat().st_size > 0):  # the scenario runs
            assert hil.poll() is None, (tmp_path / "hil.log").read_text()
            assert time.monotonic() < deadline, "the HIL run did not start"
            if len(_children(hil.pid)) == 2:  # without a journal: 5 s after both started
                both_since = both_since or time.monotonic()
                if time.monotonic() - both_since > 5.0:
                    break
            time.sleep(0.1)
        kids = _children(hil.pid)
        assert len(kids) == 2  # the plant and the controller
        hil.kill()
        hil.wait(10)
        deadline = time.monotonic() + 30.0  # behaviour, not speed: the scenario runs 120 s
        while not all(_gone(p) for p in kids) and time.monotonic() < deadline:
            time.sleep(0.1)
        alive = [p for p in kids if not _gone(p)]
    finally:
        kids = kids or _children(hil.pid)  # an assertion failed early: still clean up
        if hil.poll() is None:
            hil.kill()
            hil.wait(10)
        _kill(kids)
    assert alive == [], f"orphans still running: {alive}"
    # SIGTERM, not SIGKILL: the plant closed its capture, the controller its report
    from sim_hil.hil.capture import PlantCapture

    assert json.loads(str(PlantCapture.load(work / "plant.npz")["meta"]))["scenario"]
    report = json.loads((work / "controller-G1-report.json").read_text())
    assert report["counters"]["tx_frames"] > 0


def test_the_plants_errors_reach_the_user_when_its_log_cannot_be_written(
    tmp_path: Path,
) -> None:
    (tmp_path / "sc.yaml").write_text(yaml.safe_dump({**LONG, "duration_s": 2.0}))
    work = tmp_path / "work"
    work.mkdir()
    (work / "plant.log").symlink_to("/dev/full")  # every write: ENOSPC, as on a full disk
    with pytest.raises(HilError) as err:
        run_hil(
            load_scenario_file(tmp_path / "sc.yaml"),
            bus="socketcan:pssnosuch0",  # the plant cannot open it and says so on stderr
            commission_s=0.0,
            workdir=work,
            lockstep=False,
            scenario_arg=str(tmp_path / "sc.yaml"),
        )
    msg = str(err.value)
    assert "pssnosuch0" in msg, msg  # the plant's own words
    assert "could not be written" in msg and "No space left on device" in msg, msg

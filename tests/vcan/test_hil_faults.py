"""Faults through the kernel path, in one HIL run on vcan: plant silent, link down, burst.

The plant process and one controller process (CPSS mode, so that the output is
deterministic; the fault handling is the service's and the same in every mode) run the light
plant with ambient load noise (σ 0.002 pu of torque per period), so the controller's output
is non-zero when each fault starts. In scenario time:

- 3-4 s: the plant stops sending (``bus_blackout`` on its PSS_INPUT frames);
- from 7 s: ``ip link set vcan0 down``, and ``up`` again 1.5 s later;
- from 15.5 s: a burst of PSS_STATUS frames for the controller's unit from another socket, far
  more than its receive queue holds.

Each test reads its window of the plant's capture (the commands the AVR side accepted, one
row per period, with the monotonic time of the row) and the controller's exit report. What
each test checks fails when that handling is taken out (checked by hand, see the report of
issue 14): without the fail-safe on lost input, the commands keep the CPSS mode and a
non-zero Vs through the blackout and after the link comes back; without the bus reopen, no
reopen is counted; without the kernel's drop count, the burst's drops are not counted.
"""

from __future__ import annotations

import json
import os
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from firmware_py.service.config import ServiceConfig, load_service_config
from firmware_py.service.loop import REOPEN_AFTER_CYCLES
from protocol.codec import default_codec
from protocol.frames import PssMode, PssState, PssStatus
from sim_hil.hil.capture import PlantCapture
from sim_hil.hil.orchestrate import HilRun, hil_realtime, run_hil
from sim_hil.scenarios import load_scenario_file
from tests.vcan.hil_support import (
    MODE_CODE,
    READY_TIMEOUT_S,
    artifact,
    first_row,
    send_burst,
    write_scenario,
)

pytestmark = [pytest.mark.vcan, pytest.mark.timeout(900)]

RATE_HZ = 10.0
"""The light plant's 10 Hz model and controllers (tests/vcan/hil_support.py says why)."""
H = 1.0 / RATE_HZ
W = round(RATE_HZ)
"""One second of capture rows: the window before a fault that must show a live output."""
BLACKOUT = (3.0, 1.0)
"""From 3 s: the controller leaves its start-up FAILSAFE 19-30 periods after the plant's
pre-roll began (measured in the VM), up to 1 s into the scenario at 10 Hz; the window before
the blackout that must show a live CPSS output is 2-3 s."""
LINK_DOWN_AT, LINK_DOWN_FOR = 7.0, 1.5
BURST_AT, BURST_FRAMES = 15.5, 5000
DURATION = 20.0
LINK_RECOVERY_PERIODS_MAX = 60
"""After the link comes back, input recovery alone takes ``recovery_periods_max`` (13 periods
measured after the plant's silence); the loop-delay guard, which measured round trips across
the outage, then needs its echo stream resynchronised and ``release_periods`` in-bound round
trips (measured in the VM at 20 Hz: 44 periods in all). Held to 60 periods, before the
burst."""
SCENARIO = {
    "name": "vcan-faults",
    "system": "arma",
    "operating_point": {"model": "smib-normal-load-10hz", "load_noise_pu": 0.002},
    "duration_s": DURATION,
    "seed": 3,
    "pss_units": ["G1"],
    "events": [{"t": BLACKOUT[0], "kind": "bus_blackout", "duration": BLACKOUT[1]}],
}
FAILSAFE = MODE_CODE["failsafe"]
CPSS = MODE_CODE["cpss"]


def recovery_periods_max(cfg: ServiceConfig) -> int:
    """After a fault ends: the E2E window refills, then ``recovery_frames`` good samples leave
    FAILSAFE, and a period of margin."""
    return cfg.recovery_frames + cfg.e2e_window.window_size + 1


def _ip_link(channel: str, state: str) -> float:
    subprocess.run(["ip", "link", "set", channel, state], check=True, timeout=60)
    return time.monotonic()


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory, vcan_module: str) -> dict[str, Any]:
    vcan_channel = vcan_module
    tmp = tmp_path_factory.mktemp("hil-faults")
    scenario = load_scenario_file(write_scenario(tmp / "faults.yaml", SCENARIO))
    os.environ.setdefault("PSS_HIL_READY_TIMEOUT", READY_TIMEOUT_S)
    marks: dict[str, float] = {}
    burst: list[threading.Thread] = []
    status = default_codec().encode(
        PssStatus(PssState.RUNNING, PssMode.CPSS, 0.0, 0.95, 0, 0), unit=1, counter=0
    )

    def progress(t: float, total: float) -> None:
        if t >= LINK_DOWN_AT and "down" not in marks:
            marks["down"] = time.monotonic()
            marks["down_done"] = _ip_link(vcan_channel, "down")
        if t >= LINK_DOWN_AT + LINK_DOWN_FOR and "up" not in marks:
            marks["up"] = time.monotonic()  # the link may be up before `ip` returns
            marks["up_done"] = _ip_link(vcan_channel, "up")
        if t >= BURST_AT and not burst:
            marks["burst"] = time.monotonic()

            def flood() -> None:
                marks["burst_frames"] = send_burst(vcan_channel, status, BURST_FRAMES)
                marks["burst_done"] = time.monotonic()

            burst.append(threading.Thread(target=flood, name="burst"))
            burst[0].start()

    try:
        hil: HilRun = run_hil(
            scenario,
            bus=f"socketcan:{vcan_channel}",
            workdir=tmp / "work",
            progress=progress,
            lockstep=False,
            scenario_arg=str(tmp / "faults.yaml"),
            modes={"G1": "cpss"},
            realtime=hil_realtime(),  # the board's setup, as in the closed-loop test
        )
    finally:
        for th in burst:
            th.join(120)
        if "down" in marks and "up" not in marks:
            _ip_link(vcan_channel, "up")  # never leave the interface down
    cap = PlantCapture.load(tmp / "work" / "plant.npz")
    data = {
        "marks": marks,
        "report": hil.controller_reports["G1"],
        "exit_codes": hil.controller_exit_codes,
        "plant": hil.plant_stats,
        "log": (tmp / "work" / "controller-G1.log").read_text(encoding="utf-8"),
        "cap": cap,
        "config": load_service_config(tmp / "work" / "controller-G1.yaml"),
    }
    artifact(
        "hil-faults.json", {k: v for k, v in data.items() if k not in ("cap", "log", "config")}
    )
    return data


def _rows(run: dict[str, Any]) -> dict[str, np.ndarray]:
    cap = run["cap"]
    return {k: np.asarray(cap[k]) for k in ("t", "wall", "G1.cmd_mode", "G1.cmd_vs")}


def _summary(run: dict[str, Any], key: str, value: dict[str, Any]) -> None:
    path = os.environ.get("VCAN_VM_ARTIFACTS")
    if path:  # the periods measured, next to the run's metrics
        Path(path).mkdir(parents=True, exist_ok=True)
        p = Path(path) / "hil-faults-periods.json"
        old = json.loads(p.read_text(encoding="utf-8")) if p.exists() else {}
        old[key] = value
        p.write_text(json.dumps(old, indent=2), encoding="utf-8")


def test_the_controller_survived_every_fault(run: dict[str, Any]) -> None:
    assert run["exit_codes"] == {"G1": 0}
    c = run["report"]["counters"]
    assert c["exceptions"] == 0
    assert _rows(run)["G1.cmd_mode"][-1] == CPSS  # and recovered from the last one


def test_plant_silence_fails_safe_within_the_configured_periods_and_recovers(
    run: dict[str, Any],
) -> None:
    """The first sample missing is the one of period k0 = 3.0 s · RATE_HZ; the controller's
    command of tick k (its row k + 1 in the capture) is FAILSAFE once max_missing samples are
    held, at the latest at tick k0 + max_missing. Vs then ramps to 0 at ``failsafe_rate``."""
    r, cfg = _rows(run), run["config"]
    t, mode, vs = r["t"], r["G1.cmd_mode"], r["G1.cmd_vs"]
    k0 = round(BLACKOUT[0] * RATE_HZ)
    k_end = round((BLACKOUT[0] + BLACKOUT[1]) * RATE_HZ)
    assert np.all(mode[k0 - W : k0 + 1] == CPSS)
    assert np.any(vs[k0 - W : k0 + 1] != 0.0)  # a live output when the plant fell silent
    row = first_row(mode == FAILSAFE, k0 + 1)
    assert row is not None
    detect = (row - 1) - k0 + 1  # periods without a sample when the command said FAILSAFE
    assert 1 <= detect <= cfg.max_missing + 1, detect
    du = cfg.controller.failsafe_rate * H
    ramp = int(np.ceil(np.max(np.abs(vs[k0 - W : k0 + 1])) / du)) + 1
    zero = first_row(vs == 0.0, row)
    assert zero is not None and zero - row <= ramp
    assert np.all(mode[row:k_end] == FAILSAFE) and np.all(vs[zero:k_end] == 0.0)
    back = first_row(mode == CPSS, k_end)
    assert back is not None
    recover = (back - 1) - k_end + 1
    assert recover <= recovery_periods_max(cfg), recover
    _summary(run, "plant_silent", {"detect_periods": detect, "recover_periods": recover})
    assert t[row] > BLACKOUT[0]


def test_link_down_and_up_reports_the_error_outputs_zero_reopens_and_recovers(
    run: dict[str, Any],
) -> None:
    marks, r = run["marks"], _rows(run)
    wall, mode, vs = r["wall"], r["G1.cmd_mode"], r["G1.cmd_vs"]
    c = run["report"]["counters"]
    assert c["tx_errors"] > 0  # the bus error, counted ...
    assert "bus send failed" in run["log"]  # ... and reported
    assert c["bus_reopen_attempts"] >= 1 and c["bus_reopens"] >= 1
    assert LINK_DOWN_FOR * RATE_HZ > REOPEN_AFTER_CYCLES
    down = first_row(wall >= marks["down"])
    up = first_row(wall >= marks["up"])
    assert down is not None and up is not None
    assert np.all(mode[down - W : down] == CPSS) and np.any(vs[down - W : down] != 0.0)
    # no command crosses a link that is down: the first one the AVR accepted after the
    # controller had lost its input is FAILSAFE with Vs = 0, and it came after `up` began
    after = first_row(mode != CPSS, down)
    assert after is not None
    assert mode[after] == FAILSAFE and vs[after] == 0.0
    assert wall[after] >= marks["up"]
    back = first_row(mode == CPSS, after)
    assert back is not None
    recover = (back - 1) - (up - 1)
    assert recover <= LINK_RECOVERY_PERIODS_MAX, recover
    assert (BURST_AT - LINK_DOWN_AT - LINK_DOWN_FOR) * RATE_HZ > LINK_RECOVERY_PERIODS_MAX
    _summary(
        run,
        "link_down",
        {
            "recover_periods_after_up": recover,
            "tx_errors": c["tx_errors"],
            "rx_bus_errors": c["rx_bus_errors"],
            "bus_reopen_attempts": c["bus_reopen_attempts"],
            "bus_reopens": c["bus_reopens"],
            "loop_delay_trips": c["loop_delay_trips"],
        },
    )


def test_a_burst_that_overflows_the_receive_queue_is_counted_and_survived(
    run: dict[str, Any],
) -> None:
    marks, r = run["marks"], _rows(run)
    c = run["report"]["counters"]
    assert marks["burst_frames"] > 0
    assert c["rx_queue_drops"] > 0, c  # counted where the kernel dropped them
    assert c["unexpected_frames"] > 0  # the others were read and judged
    start = first_row(r["wall"] >= marks["burst"])
    assert start is not None
    mode = r["G1.cmd_mode"]
    # behind the burst the samples wait in the queue and are stale when read: FAILSAFE (in
    # the VM; a fast host may drain it in time); afterwards back to CPSS for good
    failsafe = first_row(mode == FAILSAFE, start)
    back = start if failsafe is None else first_row(mode == CPSS, failsafe)
    assert back is not None
    assert np.all(mode[back:] == CPSS)
    _summary(
        run,
        "burst",
        {
            "frames": marks["burst_frames"],
            "rx_queue_drops": c["rx_queue_drops"],
            "unexpected_frames": c["unexpected_frames"],
            "rx_budget_exhausted": c["rx_budget_exhausted"],
            "stale_samples": c["stale_samples"],
            "failsafe_periods_after_start": None if failsafe is None else int(failsafe - start),
            "periods_to_cpss_after_start": int(back - start),
        },
    )

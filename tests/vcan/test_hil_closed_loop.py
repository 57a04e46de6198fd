"""``pss hil --bus socketcan:vcan0``: the plant and a controller as processes on the kernel.

One run of the ``pss hil`` command (its ``main``, in this process; the plant and the
controller are new processes) on the light plant, the controller in CPSS mode (the
firmware's digital PSS1A), after the torque steps of smib-normal-load (+0.05 pu at 1 s, back
at 6 s). The closed-loop assertion is the CPSS's: it is linear and deterministic, and the
APSS's control law is being changed meanwhile (its defaults are tuned for the thesis plant,
of which the light plant is a reduced model). Two units (G1 CPSS, G2 APSS) do not fit in the
VM: with the plant and two controllers on its two emulated CPUs a controller cycle took
19 ms at the median and 120 ms at p99, 14-17 % of the cycles were missed and the loop-delay
guard held both in FAILSAFE (over the embedded hub on the development VM the same two-unit
run matches its twin: IAE +0.03 % CPSS, −0.25 % APSS; IAE against no PSS 0.82 and 0.85).

The controller runs with the board's real-time setup (``--realtime``: SCHED_FIFO 80 on the
last CPU, memory locked): without it, in the VM, the plant and the test process took its CPU
often enough for a few overruns per run (7 of 225 cycles in one run).

Tolerances. The light plant is discrete at the controller rate and noise-free here, so the
HIL differs from its lock-step twin only by the wire's quantisation (Δω 1e-6 pu, Vs 2e-5 pu)
and by any sample or command that missed its period. Measured over the embedded hub on the
development VM: IAE +0.03 % (CPSS), −0.25 % (APSS); largest Δω difference 1.6e-7 and 9e-7 pu
of a 4.2e-4 pu peak. Held to: IAE within 1 % (CPSS) and 3 % (APSS), Δω within 1 % and 3 %
of the peak (the APSS's bounds for a run with it); every command acted in its period (the
plant saw none late) and every tick of the run had its sample (the commands' mode never left
the unit's mode).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from firmware_py.cli import main as pss_main
from sim_hil.hil.capture import PlantCapture
from tests.vcan.hil_support import MODE_CODE, READY_TIMEOUT_S, artifact, write_scenario

pytestmark = [pytest.mark.vcan, pytest.mark.timeout(900)]

RATE_HZ = 10.0
"""The light plant's 10 Hz model and controllers (tests/vcan/hil_support.py says why)."""
SCENARIO = {
    "name": "vcan-closed-loop",
    "system": "arma",
    "operating_point": {"model": "smib-normal-load-10hz"},
    "duration_s": 10.0,
    "pss_units": ["G1"],
    "events": [
        {"t": 1.0, "kind": "torque_step", "unit": "G1", "delta": 0.05},
        {"t": 6.0, "kind": "torque_step", "unit": "G1", "delta": -0.05},
    ],
}
TOLERANCE = {"cpss": 0.01, "apss": 0.03}
"""Relative IAE difference HIL vs lock-step, and Δω difference as a fraction of its peak."""
CPSS_IAE_RATIO_MAX = 0.9
"""CPSS against no PSS (lock-step 0.873 at 10 Hz; 0.82 at 20 Hz, the thesis plant's 0.81)."""


def _hil_run(tmp: Any, vcan_channel: str) -> dict[str, Any]:
    """One ``pss hil`` run in ``tmp``; its JSON, with the capture."""
    import json
    import os

    scenario = write_scenario(tmp / "scenario.yaml", SCENARIO)
    os.environ.setdefault("PSS_HIL_READY_TIMEOUT", READY_TIMEOUT_S)
    out = tmp / "hil.json"
    code = pss_main(
        [
            "hil",
            "--scenario",
            str(scenario),
            "--bus",
            f"socketcan:{vcan_channel}",
            "--pss",
            "cpss",
            "--json",
            str(out),
            "--workdir",
            str(tmp / "work"),
            "--realtime",
        ]
    )
    data: dict[str, Any] = json.loads(out.read_text(encoding="utf-8"))
    data["exit_code"] = code
    data["capture"] = PlantCapture.load(tmp / "work" / "plant.npz")
    return data


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory, vcan_module: str) -> dict[str, Any]:
    """One ``pss hil`` run; its JSON, with the capture."""
    data = _hil_run(tmp_path_factory.mktemp("hil-closed-loop"), vcan_module)
    artifact("hil-closed-loop.json", {k: v for k, v in data.items() if k != "capture"})
    return data


def _twin_misses(u: dict[str, Any]) -> list[str]:
    tol = TOLERANCE[u["mode"]]
    out = []
    if not abs(u["iae_hil_vs_lockstep"]) < tol:
        out.append(f"IAE HIL vs lock-step {u['iae_hil_vs_lockstep']:+.4f} (bound {tol})")
    if not u["domega_max_dev_pu"] < tol * u["domega_peak_pu"]:
        out.append(
            f"max |Δω HIL − lock-step| {u['domega_max_dev_pu']:.3g} pu of a "
            f"{u['domega_peak_pu']:.3g} pu peak (bound {tol:.0%})"
        )
    return out


def test_the_hil_ran_its_processes_over_socketcan(run: dict[str, Any]) -> None:
    assert run["exit_code"] == 0
    assert run["controller_exit_codes"] == {"G1": 0}
    assert set(run["units"]) == {"G1"}
    for rep in run["controllers"].values():
        assert rep["counters"]["exceptions"] == 0
        assert rep["counters"]["tx_errors"] == 0


def test_the_cpss_reduces_the_speed_iae_against_no_pss(run: dict[str, Any]) -> None:
    g1 = run["units"]["G1"]
    assert g1["mode"] == "cpss"
    assert g1["iae_ratio_vs_none"] < CPSS_IAE_RATIO_MAX, g1
    assert g1["iae_ratio_lockstep_vs_none"] < CPSS_IAE_RATIO_MAX, g1


def test_the_hil_matches_its_lock_step_twin(
    run: dict[str, Any], tmp_path_factory: pytest.TempPathFactory, vcan_module: str
) -> None:
    """Within the module docstring's bounds. Real time in a VM on a shared machine: a second
    run is allowed when the first misses (with two CPU-bound processes beside the VM, one CI
    run saw a Δω deviation of 6 % of the peak at an IAE +0.49 %, with no command late at the
    plant and the controller's wake-up p99 at 12.7 ms of its 100 ms period; the cause was not
    traced), and both are reported if both miss."""
    u = run["units"]["G1"]
    assert u["rows"]["hil"] == u["rows"]["lockstep"] == round(SCENARIO["duration_s"] * RATE_HZ) + 1
    misses = _twin_misses(u)
    if misses:
        again = _hil_run(tmp_path_factory.mktemp("hil-closed-loop-again"), vcan_module)
        assert again["exit_code"] == 0
        second = _twin_misses(again["units"]["G1"])
        assert not second, {"first run": misses, "second run": second}


def test_every_sample_and_command_made_its_period(run: dict[str, Any]) -> None:
    """The plant saw no command later than its period, and each unit's commands kept the
    unit's mode through the run (a tick without its sample holds, then fails safe)."""
    ct = run["plant"]["command_timing"]
    assert ct["commands"] > 0
    assert ct["late"] == 0, ct
    cap = run["capture"]
    for unit, u in run["units"].items():
        modes = np.asarray(cap[f"{unit}.cmd_mode"])[1:]
        assert np.all(modes == MODE_CODE[u["mode"]]), np.unique(modes)
        assert np.all(np.asarray(cap[f"{unit}.e2e_valid"])[1:] == 1.0)


def test_deadline_statistics_are_reported_with_no_missed_cycles(run: dict[str, Any]) -> None:
    for rep in run["controllers"].values():
        d = rep["deadline"]
        assert d["cycles"] >= SCENARIO["duration_s"] * RATE_HZ
        assert d["period_us"] == 1e6 / RATE_HZ
        assert d["missed"] == 0, d
        assert d["overruns"] == 0, d
        for key in ("latency_us", "exec_us", "io_us"):
            assert np.isfinite(d[key]["p99"]) and d[key]["max"] >= d[key]["p50"]


def test_sample_ages_come_from_the_kernel_receive_timestamps(run: dict[str, Any]) -> None:
    for rep in run["controllers"].values():
        age = rep["sample_age"]
        assert age["count"] >= SCENARIO["duration_s"] * RATE_HZ
        assert age["kernel_stamped"] == age["count"]
        # the plant samples 0.75 of a period before the tick; the service's age limit is 1.5
        assert 0 <= age["p50_us"] <= age["max_us"] < 1.5e6 / RATE_HZ, age
        assert rep["counters"]["rx_clock_steps"] == 0

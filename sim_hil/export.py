"""Study runs and HIL plant captures as :class:`~firmware_py.export.comtrade.Recording`
(COMTRADE and CSV, :mod:`firmware_py.export`).

Channel names are ``MACHINE.signal`` with units: ``domega`` (speed deviation, pu; five
machines: also ``domega_coi``, relative to the centre of inertia, as the metrics use),
``delta`` (rotor angle, rad), ``pe`` (electrical power, pu), ``vt`` (terminal voltage, pu),
``efd`` (field voltage, pu), ``vs`` (stabiliser output at the AVR, pu); captures add
``vs_applied`` (what the AVR used, pu), ``cmd_age_ms`` (ms) and ``cmd_mode`` (the command's
mode code, PSS_MODE of ``pss.dbc``) and the status channel ``e2e_valid``.

Times: a study run is simulated, so its first sample is dated at the export (``time_quality``
F: not a real event time). A capture's rows carry the plant host's UTC (``utc_s``), so
its first sample is the real time of the scenario's start (``time_quality`` 0); a capture
without it (older files) is dated like a study run.
"""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from firmware_py.export.comtrade import AnalogChannel, Recording, StatusChannel
from sim_hil.studies.results import RunResult

__all__ = ["UNITS", "capture_recording", "run_recording"]

UNITS = {
    "domega": "pu",
    "domega_coi": "pu",
    "delta": "rad",
    "pe": "pu",
    "vt": "pu",
    "efd": "pu",
    "vs": "pu",
    "vs_applied": "pu",
    "cmd_age_ms": "ms",
    "cmd_mode": "code",
}
STATUS = ("e2e_valid",)


def run_recording(run: RunResult, first_event_s: float = 0.0) -> Recording:
    """One study run: the recorded machine's signals, and every machine's ``domega_coi`` for
    five-machine runs."""
    u = run.unit
    analog = [
        AnalogChannel(f"{u}.{name}", UNITS[name], np.asarray(getattr(run, name), float), u)
        for name in ("domega", "delta", "pe", "vt", "efd", "vs")
    ]
    analog += [
        AnalogChannel(f"{m}.domega_coi", "pu", np.asarray(v, float), m)
        for m, v in sorted(run.all_domega.items())
    ]
    return Recording(
        station=run.scenario,
        device=f"pss study run {run.pss}",
        t=np.asarray(run.t, float),
        start_utc=datetime.now(UTC),
        analog=analog,
        trigger_s=first_event_s,
        time_quality="F",
    )


def capture_recording(path: str | Path, first_event_s: float | None = None) -> Recording:
    """A HIL plant capture (``plant.npz``, or the ``plant.npz.part`` journal)."""
    import json

    from sim_hil.hil.capture import PlantCapture
    from sim_hil.scenarios import NAMED

    data = PlantCapture.load(path)
    meta = json.loads(str(data.get("meta", "{}")))
    t = np.asarray(data["t"], float)
    analog, status = [], []
    for key in sorted(data):
        machine, dot, sig = key.partition(".")
        if not dot:
            continue
        if sig in STATUS:
            status.append(StatusChannel(key, np.asarray(data[key], float), machine))
        else:
            analog.append(
                AnalogChannel(key, UNITS.get(sig, ""), np.asarray(data[key], float), machine)
            )
    scenario = str(meta.get("scenario", Path(path).parent.name))
    if first_event_s is None:
        sc = NAMED.get(scenario)
        first_event_s = sc.first_event_s if sc is not None else float(t[0])
    if "utc_s" in data and len(data["utc_s"]):
        start, quality = datetime.fromtimestamp(float(data["utc_s"][0]), UTC), "0"
    else:
        start, quality = datetime.now(UTC), "F"
    return Recording(
        station=scenario,
        device="pss hil plant capture",
        t=t - t[0] if t[0] != 0 else t,
        start_utc=start,
        analog=analog,
        status=status,
        trigger_s=first_event_s - float(t[0]),
        time_quality=quality,
    )

"""A ``pss record`` file (JSON lines) as one :class:`Recording` per unit.

Each line is ``{"key", "t_rx_ns", "utc_ns", "payload"}`` (``utc_ns``: when the recorder
received it, UTC, ns since the epoch; older files lack it). The recording of a unit is its
``telemetry/fast`` samples: the time axis is the controller's own ``t_ns`` (monotonic clock,
one sample per cycle), so it keeps the controller's spacing; the UTC of the first sample is
the controller's ``utc_ns`` stamp when the sample carries one (``time_quality`` 0: the board's
clock), else the recorder's arrival time (``time_quality`` 8: a network delay late, a few
ms). Channels: ``y`` (the controller's input, rad/s for the speed input, pu for ΔP), ``vs``
(pu); status: ``limited``, ``apss`` (the output is the APSS's), ``failsafe``.
"""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from firmware_py.errors import PssError
from firmware_py.export.comtrade import AnalogChannel, Recording, StatusChannel

__all__ = ["records_from_file"]


def records_from_file(path: str | Path) -> tuple[dict[str, Recording], int]:
    """The recordings in the ``pss record`` file at ``path`` by unit (``site/unit``), and the
    number of lines that could not be read (skipped).

    Raises
    ------
    PssError
        When the file cannot be read or holds no ``telemetry/fast`` sample.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise PssError(f"{p}: cannot read: {exc}") from exc
    fast: dict[str, list[tuple[dict[str, Any], int | None]]] = {}
    bad = 0
    for line in text.splitlines():
        try:
            rec = json.loads(line)
            key, payload = str(rec["key"]), rec["payload"]
            if not key.endswith("/telemetry/fast"):
                continue
            float(payload["t_ns"]), float(payload["y"]), float(payload["vs"])
            rx_utc = rec.get("utc_ns")
            unit = "/".join(key.split("/")[1:3])
            fast.setdefault(unit, []).append((payload, int(rx_utc) if rx_utc else None))
        except (ValueError, KeyError, TypeError):
            bad += 1
    if not fast:
        raise PssError(f"{p}: no telemetry/fast samples ({bad} unreadable lines)")
    return {u: _recording(u, samples) for u, samples in sorted(fast.items())}, bad


def _recording(unit: str, samples: list[tuple[dict[str, Any], int | None]]) -> Recording:
    samples = sorted(samples, key=lambda s: float(s[0]["t_ns"]))
    t_ns = np.array([float(s[0]["t_ns"]) for s in samples])
    keep = np.concatenate([[True], np.diff(t_ns) > 0])  # a repeated sample (two recorders)
    samples = [s for s, k in zip(samples, keep, strict=True) if k]
    t = (t_ns[keep] - t_ns[0]) / 1e9
    first, rx0 = samples[0]
    if first.get("utc_ns"):
        start, quality = int(first["utc_ns"]), "0"
    elif rx0 is not None:
        start, quality = rx0, "8"
    else:
        raise PssError(f"{unit}: the record carries no UTC time (recorded by an old pss record)")

    def col(name: str) -> np.ndarray:
        return np.array([float(s[0].get(name, np.nan)) for s in samples])

    mode = [str(s[0].get("mode")) for s in samples]
    site, _, u = unit.partition("/")
    return Recording(
        station=site,
        device=f"pss unit {u}",
        t=t,
        start_utc=datetime.fromtimestamp(start / 1e9, UTC),
        analog=[
            AnalogChannel("y", "input", col("y"), component=f"unit {u}"),
            AnalogChannel("vs", "pu", col("vs"), component=f"unit {u}"),
        ],
        status=[
            StatusChannel("limited", np.array([float(bool(s[0].get("limited"))) for s in samples])),
            StatusChannel("apss", np.array([float(m == "APSS") for m in mode])),
            StatusChannel("failsafe", np.array([float(m == "FAILSAFE") for m in mode])),
        ],
        time_quality=quality,
    )

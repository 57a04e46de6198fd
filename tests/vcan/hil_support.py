"""Running ``pss hil`` on vcan from the vcan tests: scenario files, artifacts, capture rows.

The HIL runs the light plant (system ``arma``: the single machine reduced to a third-order
ARMA model, :mod:`sim_hil.models.reduced_smib`) with its 10 Hz model
(``smib-normal-load-10hz``), so the controllers run at ``rate_hz`` 10, a rate the service
supports (5-1000 Hz) and a board may be configured with. The thesis plant's 2.5 ms steps
cannot keep real time in the software-emulated VM (Python there is about 100 times slower);
time-scaling the whole loop would run the service with a clock it never has on a board.
At 20 Hz the VM's cycles fitted their 50 ms only while the host was quiet: with a busy host
a cycle's work took 56-70 ms at p99 and the vcan stage failed 2 of 3 runs; 10 Hz gives
each cycle 100 ms. Everything else is the deployed configuration at that rate, and the
lock-step twin of the same controllers on the same plant is an exact reference
(:mod:`sim_hil.hil.twin`).
"""

from __future__ import annotations

import json
import os
import socket
import struct
import time
from pathlib import Path
from typing import Any

import can
import numpy as np
import yaml

from protocol.frames import PssMode

__all__ = [
    "MODE_CODE",
    "READY_TIMEOUT_S",
    "artifact",
    "first_row",
    "send_burst",
    "write_scenario",
]

READY_TIMEOUT_S = os.environ.get("PSS_HIL_READY_TIMEOUT", "600")
"""How long ``pss hil`` waits for its processes to start here: a Python process with numpy
and python-can takes about half a minute to start in the VM."""
MODE_CODE = {m.name.lower(): float(m.value) for m in PssMode}
"""The capture's ``cmd_mode`` codes by name (apss, cpss, off, failsafe)."""


def write_scenario(path: Path, data: dict[str, Any]) -> Path:
    """Write a scenario YAML file and return its path."""
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def artifact(name: str, data: dict[str, Any]) -> None:
    """Write ``data`` as JSON to ``$VCAN_VM_ARTIFACTS/name`` when that is set (the VM run's
    metrics come back to the host there: ``scripts/vcan-vm.sh --artifacts DIR``)."""
    out = os.environ.get("VCAN_VM_ARTIFACTS")
    if not out:
        return
    Path(out).mkdir(parents=True, exist_ok=True)
    (Path(out) / name).write_text(json.dumps(data, indent=2, default=str), encoding="utf-8")


def first_row(mask: np.ndarray, start: int = 0) -> int | None:
    """Index of the first True of ``mask`` at or after ``start``, or None."""
    idx = np.nonzero(mask[start:])[0]
    return None if idx.size == 0 else start + int(idx[0])


def send_burst(channel: str, msg: can.Message, frames: int) -> int:
    """Send ``frames`` copies of ``msg`` as fast as a raw socket takes them; returns the count.

    A plain ``AF_CAN`` socket, not python-can: in the VM it is the only way to send faster
    than a reader drains.
    """
    can_frame = struct.pack("=IB3x8s", msg.arbitration_id, msg.dlc, bytes(msg.data).ljust(8, b"\0"))
    sent = 0
    with socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW) as s:
        s.bind((channel,))
        for _ in range(frames):
            try:
                s.send(can_frame)
            except OSError:  # ENOBUFS: the interface's queue is full; try the next
                time.sleep(0.001)
                continue
            sent += 1
    return sent

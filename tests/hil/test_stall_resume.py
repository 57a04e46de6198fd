"""A controller process stopped with SIGSTOP for 1 s resumes safely (issue 11 item 5).

Cross-process on the embedded transport: the test hosts the hub and plays the plant side
(PSS_INPUT at 200 Hz with the echo of the last command read, as the HIL plant does); the
controller is a real ``pss controller`` process. While it is stopped its frames pile up; at
SIGCONT it must not use them: it reports a stall of about the stop's length, puts out the
CPSS (DEGRADED) until five clean samples, then APSS again, with one command per period (no
burst).
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import pytest
import yaml

from protocol.bus import BusConfig, open_bus
from protocol.codec import default_codec
from protocol.e2e import SequenceCounter
from protocol.frames import AvrPssCmd, FrameKind, PssInput, PssMode
from protocol.hub import SocketcandHub

pytestmark = [pytest.mark.hil, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]


class PlantSide:
    """PSS_INPUT at 200 Hz with CmdEcho; records every command as (monotonic s, mode)."""

    def __init__(self, port: int) -> None:
        self.bus = open_bus(
            BusConfig("socketcand", "pss0", options=(("host", "127.0.0.1"), ("port", port)))
        )
        self.codec = default_codec()
        self.commands: list[tuple[float, PssMode, float]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="plant-side")
        self._thread.start()

    def _run(self) -> None:
        counter, echo, k = SequenceCounter(), 0, 0
        t0 = time.monotonic()
        while not self._stop.is_set():
            while (msg := self.bus.recv(timeout=0)) is not None:
                f = self.codec.decode(msg)
                if f.kind is FrameKind.AVR_PSS_CMD and isinstance(f.value, AvrPssCmd):
                    echo = f.counter
                    self.commands.append((time.monotonic(), f.value.mode, f.value.vs))
            dw = 5e-4 * math.sin(2 * math.pi * 1.5 * k / 200)
            self.bus.send(
                self.codec.encode(PssInput(0.0, dw, 1.0, echo), unit=1, counter=counter.next())
            )
            k += 1
            time.sleep(max(0.0, t0 + k / 200 - time.monotonic()))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self.bus.shutdown()


def _wait(cond: Any, timeout: float) -> None:
    end = time.monotonic() + timeout
    while not cond() and time.monotonic() < end:
        time.sleep(0.05)


def test_sigstop_is_a_stall_the_backlog_is_discarded_and_apss_resumes(tmp_path: Path) -> None:
    hub = SocketcandHub()
    hub.start()
    cfg = tmp_path / "controller.yaml"
    cfg.write_text(
        yaml.safe_dump(
            {
                "bus": {
                    "interface": "socketcand",
                    "channel": "pss0",
                    "options": {"host": "127.0.0.1", "port": hub.port},
                },
                "unit": 1,
                "realtime": {"gc_freeze": False},
                "controller": {"warmup_samples": 20},
            }
        )
    )
    report = tmp_path / "report.json"
    plant = PlantSide(hub.port)
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "firmware_py.service.runner",
            "--config",
            str(cfg),
            "--json",
            str(report),
            "--log-level",
            "warning",
        ],
        cwd=REPO,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        # running APSS (after the 1 s warm-up), then stopped for 1 s
        _wait(lambda: any(m is PssMode.APSS for _, m, _ in plant.commands[-5:]), 60.0)
        assert plant.commands and plant.commands[-1][1] is PssMode.APSS
        os.kill(proc.pid, signal.SIGSTOP)
        stopped_at = time.monotonic()
        time.sleep(1.0)
        os.kill(proc.pid, signal.SIGCONT)
        resumed_at = time.monotonic()
        _wait(lambda: time.monotonic() > resumed_at + 2.0, 10.0)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=30)
        assert proc.returncode == 0, err.decode()
    finally:
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGCONT)
            proc.kill()
            proc.wait(10)
        plant.close()
        hub.stop()
    rep = json.loads(report.read_text())
    c = rep["counters"]
    assert c["stalls"] >= 1 and c["exceptions"] == 0 and c["stale_discarded"] >= 100
    stall = next(e for e in rep["events"] if e["event"] == "stall" and e["stall_ms"] >= 900)
    assert any(e["event"] == "resumed" and e["cycle"] > stall["cycle"] for e in rep["events"])
    # received after the middle of the stop: a command sent just before SIGSTOP can reach
    # the plant side after stopped_at on a loaded machine (CI saw it as modes[0] = APSS),
    # while nothing the stopped controller sends can arrive in the middle of the stop
    after = [(t, m) for t, m, _ in plant.commands if t > stopped_at + 0.5]
    # no burst: the first command after SIGCONT, then one per period
    assert len([t for t, _ in after if t < resumed_at + 0.2]) <= 6
    modes = [m for _, m in after]
    assert modes[0] is not PssMode.APSS  # DEGRADED (CPSS) while re-validating
    first_apss = modes.index(PssMode.APSS)  # and APSS again by itself (ValueError if not)
    # at least the five samples of the re-validation (4 periods; typically 5-7 here; on a
    # loaded machine dropping the backlog can take more than max_missing periods: FAILSAFE)
    assert first_apss >= 4, modes[:15]

"""``pss hil``: run a scenario in real time with the plant and the controllers as processes.

1. The APSS identifiers are commissioned exactly as in the offline study (same seeded torque
   noise, same duration) and written as snapshot files, which each controller restores at
   start, as a restarted controller would.
2. The plant process starts (``pss plant --control``; a new interpreter, never a fork), hosts
   the embedded CAN hub or joins the given SocketCAN bus, and reports ready.
3. One controller process per stabilised unit starts (``pss controller --config FILE``);
   the orchestrator waits for each one's systemd-style ``READY=1`` on a private
   ``$NOTIFY_SOCKET``.
4. The plant starts the scenario; progress is shown; at the end the controllers get SIGTERM
   and must exit 0.
5. The plant's capture gives the same metrics as ``pss study run``; the lock-step result of
   the same controller is computed alongside for comparison.

Output modes: by default every controller runs the APSS; ``modes`` gives a unit another
(``cpss``: the firmware's digital PSS1A, ``off``). With any non-APSS unit, and always on the
light plant (system ``arma``, :mod:`sim_hil.hil.light_adapter`), the comparison is
:mod:`sim_hil.hil.twin`'s: the lock-step twin of exactly the controllers the processes ran
and the no-PSS baseline, per unit (:attr:`HilRun.units`). The light plant runs at the
controller rate (``plant_rate_hz`` = ``measurement_rate_hz`` = ``rate_hz``) with the samples
taken :data:`LIGHT_PHASE_LEAD` of a period before the commands arrive.

Nothing outlives ``pss hil`` and nothing it learns is lost:

- every child gets ``PR_SET_PDEATHSIG`` = SIGTERM: when ``pss hil`` dies, even by SIGKILL,
  the plant writes its capture and stops, the controllers send 0 and stop (no orphan keeps
  retrying a hub that is gone);
- the plant's stderr comes through a pipe: a thread writes it to ``plant.log`` and keeps its
  last lines, so the plant's errors reach the user (in :class:`HilError`) even when the
  log cannot be written (a full disk);
- the plant writes its capture in chunks (``plant.npz.part``, see
  :mod:`sim_hil.hil.capture`); after a crash the error names what is left.
"""

from __future__ import annotations

import contextlib
import copy
import json
import os
import selectors
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import IO, Any

import numpy as np
import yaml

from firmware_py.config import ControllerConfig, OutputMode, to_mapping
from firmware_py.errors import PssError
from firmware_py.fileio import write_json
from firmware_py.service.snapshot import SERVICE_SNAPSHOT_FORMAT
from sim_hil.hil.capture import PlantCapture, journal_path
from sim_hil.hil.procs import LogTee, die_with_parent
from sim_hil.scenarios import Scenario
from sim_hil.studies.runner import (
    RunResult,
    apss_config,
    commission,
    compute_metrics,
    operating_point,
    run_smib,
)

READY_TIMEOUT_S = 60.0
"""Longest wait for the plant's ready line and the controllers' READY=1, s, unless
``PSS_HIL_READY_TIMEOUT`` says otherwise (the vcan VM, where a Python process takes about
half a minute to start, raises it)."""
HUB_CHANNEL = "pss0"
MODES = ("apss", "cpss", "off")
"""Output modes a HIL controller can be started in (``modes`` of :func:`run_hil`)."""
PLANT_FIFO_PRIORITY = 70
"""SCHED_FIFO priority of the plant process when the controllers run real-time (80)."""
LIGHT_PHASE_LEAD = 0.75
"""Light plant: the sampling instants lead the commands' arrival by this part of a period.

The command arrives a controller cycle (wake-up, drain, step, send) after the tick, so the
sample goes out ``LIGHT_PHASE_LEAD·P`` − cycle before the tick and the command arrives
(1 − LIGHT_PHASE_LEAD)·P before the next sample. In the vcan VM a controller cycle took
19 ms at the median and the plant's sample left 4 ms after its instant: with 0.5 (25 ms) the
samples reached the controller about when it ticked, half of them after it, and the
loop-delay guard saw two-period round trips and held FAILSAFE (as it should); 0.75 (37.5 ms)
gives ≈ 14 ms on either side there, and on a fast host the samples simply wait longer."""


class HilError(PssError, RuntimeError):
    """A HIL run could not be carried out (a process failed, timed out or misbehaved)."""


@dataclass
class HilRun:
    """Outcome of one ``pss hil`` run."""

    scenario: str
    result: RunResult
    lockstep: RunResult | None
    plant_stats: dict[str, Any]
    controller_exit_codes: dict[str, int]
    workdir: Path
    controller_reports: dict[str, Any] = field(default_factory=dict)
    """Each controller's exit report (counters, deadline statistics, state)."""
    extra: dict[str, Any] = field(default_factory=dict)
    units: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Per unit, with a twin comparison (see the module docstring): :func:`sim_hil.hil.twin.
    compare_units`'s mode, metrics of HIL, lock-step twin and no-PSS baseline, and ratios."""


def hil_realtime() -> dict[str, Any]:
    """The controllers' ``realtime:`` section for ``pss hil --realtime``: SCHED_FIFO 80 on the
    highest CPU this process may use, memory locked, the collector frozen and the CPUs kept
    out of deep idle states (``/dev/cpu_dma_latency``, dropped when the controller ends).
    Each step needs privileges (root, or the limits of the systemd unit) and degrades with
    a warning."""
    return {
        "sched_fifo_priority": 80,
        "cpu_affinity": [max(os.sched_getaffinity(0))],
        "mlockall": True,
        "gc_freeze": True,
        "idle_latency_us": 0,
    }


def parse_bus(spec: str) -> dict[str, Any] | None:
    """``embedded`` (None: the plant hosts the hub) or ``socketcan:CHANNEL``."""
    if spec in ("embedded", "tcp", ""):
        return None
    kind, _, channel = spec.partition(":")
    if kind == "socketcan" and channel:
        return {"interface": "socketcan", "channel": channel}
    raise HilError(f"--bus: expected 'embedded' or 'socketcan:CHANNEL', got {spec!r}")


def hil_units(scenario: Scenario) -> dict[str, int]:
    """Machine name → CAN unit of every stabilised unit of ``scenario``."""
    if scenario.system == "smib":
        return {"G1": 1}
    return {name: i + 1 for i, name in enumerate(scenario.pss_units)}


def parse_modes(spec: str, units: Mapping[str, int]) -> dict[str, str]:
    """``MODE`` for every unit, or ``UNIT=MODE,...`` (the others APSS); MODE in :data:`MODES`."""
    spec = spec.strip()
    if "=" not in spec:
        if spec not in MODES:
            raise HilError(f"--pss: expected one of {list(MODES)} or UNIT=MODE,..., got {spec!r}")
        return dict.fromkeys(units, spec)
    out = dict.fromkeys(units, "apss")
    for part in spec.split(","):
        unit, _, mode = part.strip().partition("=")
        if unit not in units:
            raise HilError(f"--pss: {unit!r} is not a unit of this scenario ({', '.join(units)})")
        if mode not in MODES:
            raise HilError(f"--pss: {unit}: expected one of {list(MODES)}, got {mode!r}")
        out[unit] = mode
    return out


def _controller_config(scenario: Scenario) -> ControllerConfig:
    if scenario.system == "arma":  # the single machine, reduced, at its model's rate
        from sim_hil.hil.light_adapter import model_rate_hz

        return replace(apss_config("speed"), rate_hz=model_rate_hz(scenario))
    if scenario.system == "smib":
        return apss_config("speed")
    from sim_hil.studies.runner_mm import mm_apss_config

    return mm_apss_config("speed")


def _snapshots(
    scenario: Scenario, cfg: ControllerConfig, seconds: float, units: Mapping[str, int]
) -> dict[str, Any]:
    if seconds <= 0:
        return {}
    if scenario.system == "arma":
        from sim_hil.hil.twin import commission_units

        return commission_units(scenario, cfg, list(units), seconds)
    if scenario.system == "smib":
        return {"G1": commission(operating_point(scenario), cfg, "speed", seconds, scenario.seed)}
    from sim_hil.studies.runner_mm import commission_mm

    return commission_mm(scenario, cfg, "speed", seconds)


def _plant_cmd(*args: str) -> list[str]:
    """``pss plant ARGS`` without building all of ``pss``'s parser (see :func:`_controller_cmd`)."""
    return [sys.executable, "-m", "sim_hil.hil.plant_main", *args]


def _controller_cmd(*args: str) -> list[str]:
    """``pss controller ARGS`` as the service's own entry point (the same ``run_controller``):
    ``pss``'s parser imports every subcommand's modules, the plant's and the studies' with
    them, which a controller does not need (in the software-emulated vcan VM that import
    alone took about a minute per process)."""
    return [sys.executable, "-m", "firmware_py.service.runner", *args]


class _Notify:
    """A private systemd-style notify socket: collects READY=1 per sender PID."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(str(path))
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_PASSCRED, 1)
        self.sock.setblocking(False)
        self.ready_pids: set[int] = set()
        self.messages: list[str] = []

    def poll(self) -> None:
        while True:
            try:
                data, anc, _, _ = self.sock.recvmsg(4096, socket.CMSG_SPACE(12))
            except BlockingIOError:
                return
            text = data.decode("utf-8", "replace")
            self.messages.append(text)
            pid = -1
            for level, kind, payload in anc:
                if level == socket.SOL_SOCKET and kind == socket.SCM_CREDENTIALS:
                    pid = int.from_bytes(payload[:4], "little")
            if "READY=1" in text.split("\n"):
                self.ready_pids.add(pid)

    def close(self) -> None:
        self.sock.close()
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()
        with contextlib.suppress(OSError):
            self.path.parent.rmdir()


def _read_event(stream: IO[str], timeout: float) -> dict[str, Any] | None:
    sel = selectors.DefaultSelector()
    sel.register(stream, selectors.EVENT_READ)
    try:
        if not sel.select(timeout):
            return None
        line = stream.readline()
    finally:
        sel.close()
    if not line:
        return None
    try:
        obj = json.loads(line)
    except json.JSONDecodeError:
        return {"event": "text", "text": line.rstrip()}
    return obj if isinstance(obj, dict) else {"event": "text", "text": line.rstrip()}


def _start_controller(
    cmd: list[str], log: IO[Any], env: dict[str, str], notify: _Notify
) -> subprocess.Popen[Any]:
    return subprocess.Popen(
        cmd,
        stdin=subprocess.DEVNULL,
        stdout=log,
        stderr=subprocess.STDOUT,
        env={**env, "NOTIFY_SOCKET": str(notify.path)},
        preexec_fn=die_with_parent(),
    )


def _stop(proc: subprocess.Popen[Any], timeout: float = 10.0) -> int:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5.0)
    return int(proc.returncode)


def run_hil(
    scenario: Scenario,
    bus: str = "embedded",
    commission_s: float = 30.0,
    workdir: Path | None = None,
    progress: Callable[[float, float], None] | None = None,
    lockstep: bool = True,
    scenario_arg: str | None = None,
    actions: list[tuple[float, str, str]] | None = None,
    telemetry_port: int | None = None,
    realtime: Mapping[str, Any] | None = None,
    modes: Mapping[str, str] | None = None,
    on_bus: Callable[[dict[str, Any]], None] | None = None,
) -> HilRun:
    """Run ``scenario`` in real time; see the module docstring.

    ``scenario_arg`` is what the plant process is given to find the scenario (its name, or
    the YAML file it came from). ``actions`` are process faults at scenario times (to the
    plant's 0.5 s progress resolution): ``(t, "kill", unit)`` sends SIGKILL to that unit's
    controller, ``(t, "restart", unit)`` starts it again (it restores its snapshot file).
    With ``telemetry_port`` P, the i-th unit's controller publishes zenoh telemetry as a
    loopback peer on ``tcp/127.0.0.1:P+i`` (site ``hil``), for ``pss monitor``/``record``.
    ``realtime`` is the controllers' ``realtime:`` section (:func:`hil_realtime` for
    ``pss hil --realtime``); by default they run with the service's defaults. ``modes``
    maps units to an output mode of :data:`MODES` (default APSS). ``on_bus`` is called
    with the controllers' ``bus:`` mapping once the plant is up (``pss hil`` prints the
    hub's endpoint and starts its CAN log there).
    """
    pending = sorted(actions or [])
    bus_cfg = parse_bus(bus)
    units = hil_units(scenario)
    cfg = _controller_config(scenario)
    unit_modes = {u: "apss" for u in units} | dict(modes or {})
    for u, m in unit_modes.items():
        if u not in units or m not in MODES:
            raise HilError(f"modes: {u}={m!r}: not a unit of the scenario or not one of {MODES}")
    unit_cfgs = {u: replace(cfg, mode=OutputMode(m)) for u, m in unit_modes.items()}
    work = workdir or Path(tempfile.mkdtemp(prefix=f"pss-hil-{scenario.name}-"))
    work.mkdir(parents=True, exist_ok=True)
    snaps = _snapshots(scenario, cfg, commission_s, units)
    plant_cfg: dict[str, Any] = {
        "units": units,
        "capture": str(work / "plant.npz"),
        "rate_hz": cfg.rate_hz,
    }
    if scenario.system == "arma":  # the light plant steps at the controller rate
        plant_cfg["plant_rate_hz"] = plant_cfg["measurement_rate_hz"] = cfg.rate_hz
        plant_cfg["phase_lead_ms"] = LIGHT_PHASE_LEAD * 1e3 / cfg.rate_hz
    if bus_cfg is None:
        plant_cfg["hub"] = {"port": 0}
    else:
        plant_cfg["bus"] = bus_cfg
    (work / "plant.yaml").write_text(yaml.safe_dump(plant_cfg), encoding="utf-8")
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    notify = _Notify(Path(tempfile.mkdtemp(prefix="pss-notify-")) / "notify.sock")
    procs: dict[str, subprocess.Popen[Any]] = {}
    cmds: dict[str, tuple[list[str], IO[Any]]] = {}
    killed: dict[str, int] = {}
    files = contextlib.ExitStack()
    plant: subprocess.Popen[str] | None = None
    tee: LogTee | None = None
    try:
        err_r, err_w = os.pipe()  # the plant's stderr, binary, through the tee
        try:
            plant = subprocess.Popen(
                _plant_cmd(
                    "--scenario",
                    scenario_arg or scenario.name,
                    "--config",
                    str(work / "plant.yaml"),
                    "--control",
                ),
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=err_w,
                text=True,
                env=env,
                # beside real-time controllers the plant runs SCHED_FIFO too, just below them
                preexec_fn=die_with_parent(PLANT_FIFO_PRIORITY if realtime is not None else None),
            )
        except BaseException:
            os.close(err_r)
            raise
        finally:
            os.close(err_w)
        tee = LogTee(os.fdopen(err_r, "rb"), work / "plant.log")
        assert plant.stdout is not None and plant.stdin is not None
        ready_timeout = float(os.environ.get("PSS_HIL_READY_TIMEOUT", READY_TIMEOUT_S))
        ready = _read_event(plant.stdout, ready_timeout)
        if not ready or ready.get("event") != "ready":
            raise HilError(_plant_failed(f"plant did not report ready ({ready})", plant, tee))
        ctl_bus = bus_cfg or {
            "interface": "socketcand",
            "channel": HUB_CHANNEL,
            "options": {"host": "127.0.0.1", "port": ready["port"]},
        }
        if on_bus is not None:
            on_bus(copy.deepcopy(ctl_bus))
        for name, unit in units.items():
            snap_path = work / f"snapshot-{name}.json"
            if name in snaps:  # the service's snapshot file wraps the controller's
                write_json(
                    snap_path,
                    {
                        "format": SERVICE_SNAPSHOT_FORMAT,
                        "unit": unit,
                        "cycle": 0,
                        "controller": snaps[name],
                    },
                )
            svc = {
                "bus": ctl_bus,
                "unit": unit,
                "rate_hz": cfg.rate_hz,
                "snapshot": {"path": str(snap_path), "period_s": 0},
                "controller": to_mapping(unit_cfgs[name]),
            }
            if realtime is not None:
                svc["realtime"] = copy.deepcopy(dict(realtime))
            if telemetry_port is not None:
                svc["telemetry"] = {
                    "enabled": True,
                    "site": "hil",
                    "listen": [f"tcp/127.0.0.1:{telemetry_port + list(units).index(name)}"],
                }
            (work / f"controller-{name}.yaml").write_text(yaml.safe_dump(svc), encoding="utf-8")
            log = files.enter_context((work / f"controller-{name}.log").open("a"))
            cmds[name] = (
                _controller_cmd(
                    "--config",
                    str(work / f"controller-{name}.yaml"),
                    "--json",
                    str(work / f"controller-{name}-report.json"),
                ),
                log,
            )
            procs[name] = _start_controller(*cmds[name], env, notify)
        deadline = time.monotonic() + ready_timeout
        want = {p.pid for p in procs.values()}
        while not want <= notify.ready_pids:
            notify.poll()
            for name, p in procs.items():
                if p.poll() is not None:
                    raise HilError(
                        f"controller {name} exited with {p.returncode} before ready;"
                        f" see {work / f'controller-{name}.log'}"
                    )
            if time.monotonic() > deadline:
                raise HilError("controllers did not report READY=1 in time")
            time.sleep(0.02)
        time.sleep(0.3)  # a few controller periods on the steady state before t = 0
        plant.stdin.write("start\n")
        plant.stdin.flush()
        done: dict[str, Any] | None = None
        end_by = time.monotonic() + scenario.duration_s * 3 + 30
        while done is None:
            ev = _read_event(plant.stdout, max(0.1, end_by - time.monotonic()))
            if ev is None:
                if plant.poll() is not None or time.monotonic() > end_by:
                    raise HilError(_plant_failed("plant stopped without a result", plant, tee))
                continue
            if ev.get("event") == "progress":
                t_now = float(ev["t"])
                while pending and pending[0][0] <= t_now:
                    _, verb, who = pending.pop(0)
                    if verb == "kill":
                        procs[who].kill()
                        killed[who] = procs[who].wait(10)
                    elif verb == "restart":
                        procs[who] = _start_controller(*cmds[who], env, notify)
                    else:
                        raise HilError(f"unknown action {verb!r}")
                if progress is not None:
                    progress(t_now, scenario.duration_s)
            elif ev.get("event") == "done":
                done = ev
        codes = {name: _stop(p) for name, p in procs.items()}
        plant.wait(30)
    finally:
        for p in procs.values():
            _stop(p)
        if plant is not None:
            _stop(plant)
        if tee is not None:
            tee.close()
        files.close()
        notify.close()
    result = _result_from_capture(scenario, work / "plant.npz", units)
    ls = None
    per_unit: dict[str, dict[str, Any]] = {}
    if scenario.system == "arma" or set(unit_modes.values()) != {"apss"}:
        from sim_hil.hil.twin import compare_units, run_baseline, run_twin

        twin = run_twin(scenario, unit_cfgs, snaps) if lockstep else None
        base = run_baseline(scenario, list(units), cfg.rate_hz) if lockstep else None
        per_unit = compare_units(
            scenario, PlantCapture.load(work / "plant.npz"), unit_modes, twin, base
        )
        result.pss = "/".join(sorted(set(unit_modes.values())))
    elif lockstep and scenario.system == "smib":
        ls = run_smib(scenario, "apss", cfg, input_signal="speed", commission_s=commission_s)
    elif lockstep:
        from sim_hil.studies.runner_mm import run_multimachine

        ls = run_multimachine(
            scenario, "apss", cfg, input_signal="speed", commission_s=commission_s
        )
    reports: dict[str, Any] = {}
    for name in units:
        path = work / f"controller-{name}-report.json"
        if path.exists():
            reports[name] = json.loads(path.read_text(encoding="utf-8"))
    run = HilRun(scenario.name, result, ls, dict(done.get("stats", {})), codes, work, reports)
    run.units = per_unit
    run.extra["killed_exit_codes"] = killed
    if tee is not None and tee.write_error is not None:
        run.extra["plant_log_error"] = tee.tail()  # its last lines and the write error
    return run


def _plant_failed(what: str, plant: subprocess.Popen[str], tee: LogTee) -> str:
    """An error message with the plant's last words and what is left of its capture."""
    with contextlib.suppress(subprocess.TimeoutExpired):
        plant.wait(5.0)  # its stderr ends with it
    tee.close(5.0)
    code = plant.poll()
    msg = f"{what} (exit code {code}); its stderr ends:\n{tee.tail()}"
    capture = tee.path.with_name("plant.npz")
    if journal_path(capture).exists():
        msg += f"\nthe capture so far is in {journal_path(capture)} (pss plot reads it)"
    return msg


def _result_from_capture(scenario: Scenario, path: Path, units: dict[str, int]) -> RunResult:
    data = PlantCapture.load(path)
    t = data["t"]
    # one sample per controller period, as in the lock-step study
    vs_all = np.max(np.abs(np.stack([data[f"{u}.vs_applied"] for u in units], axis=1)), axis=1)
    if scenario.system in ("smib", "arma"):  # arma: the first unit (all in HilRun.units)
        name = next(iter(units))
        dw = data[f"{name}.domega"]
        metrics = compute_metrics(t, dw, data[f"{name}.vs_applied"], scenario)
    else:
        from sim_hil.models.multimachine_params import THESIS_MULTIMACHINE
        from sim_hil.studies.runner_mm import relative_speed_metrics

        names = [u.name for u in THESIS_MULTIMACHINE.units]
        H = np.array([u.machine.H for u in THESIS_MULTIMACHINE.units])
        W = np.stack([data[f"{n}.domega"] for n in names], axis=1)
        metrics, rel, j = relative_speed_metrics(t, W, H, vs_all, scenario)
        dw, name = rel[:, j], names[j]
    res = RunResult(
        scenario.name,
        "apss",
        t,
        dw,
        data[f"{name}.delta"],
        data[f"{name}.pe"],
        data[f"{name}.vt"],
        data[f"{name}.efd"],
        data[f"{name}.vs"],
        [],
        0.0,
    )
    res.metrics = metrics
    res.unit = name
    return res

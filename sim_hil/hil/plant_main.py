"""``pss plant``: the HIL plant as a process.

Configuration (YAML)::

    bus:                       # protocol.bus.BusConfig; omit to use the embedded hub
      interface: socketcan
      channel: vcan0
    hub:                       # embedded transport: host a socketcand hub on 127.0.0.1
      port: 0                  # 0: a free port (reported on stdout)
    rate_hz: 20                # the controller's rate (capture, AVR timeout unit)
    plant_rate_hz: 200
    measurement_rate_hz: 200   # PSS_INPUT frames
    avr_timeout_periods: 3
    phase_lead_ms: 3.0         # with --control: sample this long before the commands arrive
    units: {G1: 1}             # machine -> CAN unit
    capture: out/plant.npz     # NPZ capture written at the end; out/plant.npz.part meanwhile

With ``--control`` the process talks JSON lines on stdout (``{"event": "ready", "port": N}``,
``{"event": "progress", "t": s}``, ``{"event": "done", "capture": path, "stats": {...}}``)
and waits for a ``start`` line on stdin before the scenario's time 0, so an orchestrator can
bring the controllers up first. SIGTERM/SIGINT end the run early; the capture is still
written. While it runs the capture goes to a journal ``<capture>.part`` every second
(:mod:`sim_hil.hil.capture`), so a killed plant loses at most the last second of it.

On SocketCAN the plant's socket has kernel receive filters for its units' AVR_PSS_CMD, the
only frames it acts on: other traffic on the bus (the controllers' status frames, a burst
aimed at a controller) never reaches the plant process.

The light plant (system ``arma``, :mod:`sim_hil.hil.light_adapter`) steps once per
controller period: ``plant_rate_hz`` and ``measurement_rate_hz`` default to ``rate_hz`` and
``phase_lead_ms`` to 0.75 of a period for it (as ``pss hil`` sets it), and other rates are
refused.

Logging goes to stderr (``pss hil`` keeps it in ``plant.log``); a message repeated from one
place is written at most once per :data:`~sim_hil.hil.lograte.RATE_LIMIT_S` with the count
of those suppressed.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import signal
import sys
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any

from firmware_py.config import load_yaml
from firmware_py.errors import ConfigError
from protocol.bus import BusConfig, CanFilter, open_bus, unit_filters
from protocol.frames import FrameKind
from protocol.hub import SocketcandHub
from sim_hil.hil.lograte import configure_process_logging
from sim_hil.hil.plant import HilPlant, PlantRunConfig
from sim_hil.scenarios import resolve

HUB_CHANNEL = "pss0"


@dataclass(frozen=True)
class PlantProcessConfig:
    """Validated ``pss plant`` configuration."""

    bus: BusConfig | None
    hub_port: int | None
    run: PlantRunConfig
    capture: Path | None


def plant_config_from_mapping(data: Mapping[str, Any], system: str = "smib") -> PlantProcessConfig:
    """Validate the YAML mapping for a plant of ``system``; errors name the field."""
    known = {
        "bus",
        "hub",
        "rate_hz",
        "plant_rate_hz",
        "measurement_rate_hz",
        "avr_timeout_periods",
        "phase_lead_ms",
        "units",
        "capture",
        "seed",
    }
    for key in data:
        if key not in known:
            raise ConfigError(key, f"unknown setting (known: {', '.join(sorted(known))})")
    bus = BusConfig.from_mapping(data["bus"], prefix="bus") if "bus" in data else None
    hub = data.get("hub")
    if bus is None and hub is None:
        hub = {}
    if bus is not None and hub is not None:
        raise ConfigError("hub", "give either bus (an existing CAN bus) or hub (embedded)")
    hub_port: int | None = None
    if hub is not None:
        if not isinstance(hub, Mapping):
            raise ConfigError("hub", "must be a mapping")
        port = hub.get("port", 0)
        if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
            raise ConfigError("hub.port", f"must be an integer 0..65535, got {port!r}")
        hub_port = port

    def num(key: str, default: float, lo: float, hi: float) -> float:
        v = data.get(key, default)
        if isinstance(v, bool) or not isinstance(v, int | float) or not lo < v <= hi:
            raise ConfigError(key, f"must be a number in ({lo}, {hi}], got {v!r}")
        return float(v)

    rate = num("rate_hz", 20.0, 0.0, 1000.0)
    light = system == "arma"  # steps once per controller period
    plant_rate = num("plant_rate_hz", rate if light else 200.0, 0.0, 5000.0)
    if light and plant_rate != rate:
        raise ConfigError("plant_rate_hz", f"the arma plant steps at rate_hz ({rate:g}) only")
    if abs(round(plant_rate / rate) * rate - plant_rate) > 1e-9:
        raise ConfigError("plant_rate_hz", "must be a whole multiple of rate_hz")
    meas_rate = num("measurement_rate_hz", plant_rate, 0.0, plant_rate)
    if abs(round(plant_rate / meas_rate) * meas_rate - plant_rate) > 1e-9:
        raise ConfigError("measurement_rate_hz", "must divide plant_rate_hz")
    timeout = data.get("avr_timeout_periods", 3)
    if isinstance(timeout, bool) or not isinstance(timeout, int) or not 1 <= timeout <= 1000:
        raise ConfigError("avr_timeout_periods", f"must be an integer 1..1000, got {timeout!r}")
    lead = num("phase_lead_ms", 750.0 / rate if light else 3.0, 0.0, 1e3 / plant_rate)
    if lead >= 1e3 / plant_rate:
        raise ConfigError("phase_lead_ms", f"must be below one plant step ({1e3 / plant_rate} ms)")
    units = data.get("units", {"G1": 1})
    if not isinstance(units, Mapping) or not units:
        raise ConfigError("units", "must be a mapping machine -> CAN unit, e.g. {G1: 1}")
    for name, unit in units.items():
        if isinstance(unit, bool) or not isinstance(unit, int) or not 1 <= unit <= 15:
            raise ConfigError(f"units.{name}", f"must be a CAN unit 1..15, got {unit!r}")
    if len(set(units.values())) != len(units):
        raise ConfigError("units", "two machines share a CAN unit")
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ConfigError("seed", f"must be an integer, got {seed!r}")
    capture = data.get("capture")
    run = PlantRunConfig(rate, plant_rate, meas_rate, timeout, dict(units), seed, lead)
    return PlantProcessConfig(bus, hub_port, run, Path(capture) if capture else None)


def add_plant_parser(sub: Any) -> None:
    """Register ``pss plant``."""
    p = sub.add_parser(
        "plant",
        help="the HIL plant emulator (real time, CAN)",
        description=__doc__.split("\n\n", 1)[0] if __doc__ else None,
    )
    p.add_argument("--scenario", required=True, help="scenario name or YAML file")
    p.add_argument("--config", help="plant configuration YAML (default: embedded hub, unit 1)")
    p.add_argument("--capture", help="override the capture path")
    p.add_argument(
        "--control",
        action="store_true",
        help="JSON-lines control on stdin/stdout (used by pss hil)",
    )


def _emit(obj: dict[str, Any]) -> None:
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()


def run_plant(args: argparse.Namespace) -> int:
    """Entry of ``pss plant``."""
    configure_process_logging()
    (scenario,) = resolve(args.scenario)[:1]
    cfg = plant_config_from_mapping(load_yaml(args.config) if args.config else {}, scenario.system)
    capture = Path(args.capture) if args.capture else cfg.capture
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    hub: SocketcandHub | None = None
    if cfg.hub_port is not None:
        hub = SocketcandHub(cfg.hub_port)
        hub.start()
        bus_cfg = BusConfig(
            interface="socketcand",
            channel=HUB_CHANNEL,
            options=(("host", "127.0.0.1"), ("port", hub.port)),
        )
    else:
        assert cfg.bus is not None
        bus_cfg = cfg.bus
    plant: HilPlant | None = None
    try:
        filters: tuple[CanFilter, ...] = ()
        if bus_cfg.interface == "socketcan":
            filters = tuple(
                f for u in cfg.run.units.values() for f in unit_filters(u, [FrameKind.AVR_PSS_CMD])
            )
        plant = HilPlant(scenario, open_bus(bus_cfg, filters=filters), cfg.run)
        if capture is not None:
            plant.capture.open_journal(capture)
        if args.control:
            _emit(
                {
                    "event": "ready",
                    "port": hub.port if hub else None,
                    "scenario": scenario.name,
                    "units": cfg.run.units,
                }
            )
            line = sys.stdin.readline().strip()
            if line != "start":
                _emit({"event": "aborted", "reason": f"expected 'start', got {line!r}"})
                return 2
        last = [0.0]

        def progress(t: float) -> None:
            if args.control and t - last[0] >= 0.5:
                last[0] = t
                _emit({"event": "progress", "t": round(t, 3)})

        lead_s = cfg.run.phase_lead_ms / 1e3
        start_ns = plant.align(lead_s=lead_s) if args.control else None
        plant.run(progress=progress, stop=stop.is_set, start_ns=start_ns)
        stats = {
            **plant.stats,
            "max_late_ms": round(plant.max_late_ms, 3),
            "command_timing": plant.command_timing(),
            "avr": {n: s.counters for n, s in plant.avr.items()},
            "faults": dataclasses.asdict(plant.bus.stats),
            "capture_journal_errors": plant.capture.journal_errors,
        }
        if capture is not None:
            plant.capture.save(
                capture, {"scenario": scenario.name, "stats": stats, "units": cfg.run.units}
            )
        if args.control:
            _emit({"event": "done", "capture": str(capture) if capture else None, "stats": stats})
        else:
            print(json.dumps(stats, indent=2))
        return 0
    finally:
        if plant is not None:
            plant.capture.close_journal()  # after save() a no-op; else the journal is the capture
            plant.close()
        if hub is not None:
            hub.stop()


def main(argv: list[str] | None = None) -> int:
    """``python -m sim_hil.hil.plant_main ARGS``: ``pss plant ARGS`` without the rest of ``pss``
    (``pss hil`` starts the plant so; errors as ``pss``'s: exit 2 on bad input)."""
    from firmware_py.errors import PssError

    parser = argparse.ArgumentParser(prog="pss")
    add_plant_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["plant", *(sys.argv[1:] if argv is None else argv)])
    try:
        return run_plant(args)
    except PssError as exc:
        print(f"pss: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"pss: error: {exc.filename or ''}: {exc.strerror or exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

"""``pss controller --config FILE``: load the configuration, open the bus, run the loop.

SIGTERM and SIGINT ask the loop to stop after the current cycle; the service then sends a
zero command and PSS_STATUS STOPPING, writes the identifier snapshot, tells systemd
``STOPPING=1``, and the bus is shut down: exit 0. Configuration and bus errors are
:class:`~firmware_py.errors.PssError` for ``pss``'s ``main()`` to report (exit 2).

``--check`` and a start run the same :func:`check_startable`: everything a start builds from
the configuration (the controller and its filters, the unit's frames, the service loop) is
built, and the files it will use are checked, so a file that passes ``--check`` does not
fail at start (under systemd that would be a restart loop). Only the bus is not opened.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import socket
import sys
from collections.abc import Callable
from types import FrameType
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # imported where used: building the parser stays cheap for ``pss``
    import can

    from firmware_py.commands import CommandSlot
    from firmware_py.service.config import ServiceConfig
    from firmware_py.service.loop import ControllerService
    from firmware_py.telemetry import TelemetryPublisher
    from protocol.bus import CanFilter

__all__ = [
    "FILTERING_INTERFACES",
    "KERNEL_FILTER_INTERFACES",
    "add_controller_parser",
    "bus_filters",
    "check_startable",
    "install_stop_handlers",
    "main",
    "run_controller",
]

_LOG = logging.getLogger("firmware_py.service")

KERNEL_FILTER_INTERFACES = frozenset({"socketcan"})
"""Interfaces that filter in the kernel."""
FILTERING_INTERFACES = KERNEL_FILTER_INTERFACES | {"socketcand"}
"""Interfaces whose filters cost the control process nothing: the kernel's, and the embedded
hub's (:class:`protocol.hub_client.HubClientBus`). Elsewhere python-can filters in ``recv``
and, with ``timeout=0``, returns ``None`` at the first frame that does not match even when
matching frames wait behind it, which would cut the drain short; there the service opens the
bus unfiltered and rejects other frames itself (counted, cheap)."""


def bus_filters(config: ServiceConfig) -> tuple[CanFilter, ...]:
    """Receive filters for the controller's bus where they are applied below the process:
    this unit's PSS_INPUT, and its AVR_PSS_CMD and PSS_STATUS (a second sender for the unit
    must be seen to be detected)."""
    from protocol.bus import unit_filters
    from protocol.frames import FrameKind

    if config.bus.interface in FILTERING_INTERFACES:
        return unit_filters(config.unit, list(FrameKind))
    return ()


def check_startable(config: ServiceConfig) -> None:
    """Build everything a start builds from ``config`` except the bus, and check the files.

    Raises
    ------
    ConfigError
        Naming the field whose value the construction refused (or ``controller`` when the
        refusal does not name one), ``snapshot.path`` for a file that must not be replaced,
        ``telemetry.config_file`` for an unreadable zenoh configuration.
    """
    import can

    from firmware_py.errors import ConfigError, PssError
    from firmware_py.service.loop import ControllerService
    from firmware_py.service.sdnotify import SdNotifier
    from firmware_py.service.snapshot import check_snapshot_path

    bus = can.Bus(interface="virtual", channel=f"pss-check-{id(config)}", ignore_config=True)
    try:
        ControllerService(config, bus, notifier=SdNotifier(enabled=False))
    except PssError:
        raise
    except (ValueError, ArithmeticError, TypeError) as exc:
        raise ConfigError("controller", f"cannot be built: {exc}") from exc
    finally:
        bus.shutdown()
    if config.snapshot.path:
        check_snapshot_path(config.snapshot.path, config.unit)
    if config.operating_mode.path:
        from firmware_py.service.modestore import ModeStore

        ModeStore(config.operating_mode, config.unit).load()  # ConfigError if not this unit's
    tcfg = config.telemetry
    if tcfg.enabled and tcfg.config_file:
        try:
            with open(tcfg.config_file, "rb") as fh:
                fh.read(1)
        except OSError as exc:
            raise ConfigError(
                "telemetry.config_file", f"{tcfg.config_file}: {exc.strerror or exc}"
            ) from exc


def install_stop_handlers(service: ControllerService) -> Callable[[], None]:
    """Make SIGTERM and SIGINT call ``service.request_stop()``; returns the undo function.

    Must be called from the main thread (a Python rule for signal handlers).
    """

    def handler(signum: int, frame: FrameType | None) -> None:
        service.request_stop()

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGTERM, signal.SIGINT)}

    def restore() -> None:
        for sig, old in previous.items():
            signal.signal(sig, old)

    return restore


def add_controller_parser(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``controller`` subcommand to ``pss``'s subparsers."""
    p = sub.add_parser(
        "controller",
        help="run the real-time controller service on a CAN bus",
        description=(
            "Run the fixed-rate APSS controller for one generator unit: read PSS_INPUT, "
            "step the controller, write AVR_PSS_CMD every period and PSS_STATUS at 1 Hz, "
            "until SIGTERM or SIGINT (or --duration). The configuration file is YAML "
            "(unit, bus, rate_hz, max_missing, snapshot, realtime, controller, ...)."
        ),
    )
    p.add_argument("--config", required=True, metavar="FILE", help="service configuration (YAML)")
    p.add_argument(
        "--duration",
        type=float,
        metavar="SECONDS",
        help="stop after this many seconds (default: run until SIGTERM/SIGINT)",
    )
    p.add_argument("--json", metavar="PATH", help="write counters and deadline statistics at exit")
    p.add_argument(
        "--check",
        action="store_true",
        help="validate the configuration, print it resolved (JSON) and exit without running",
    )
    p.add_argument(
        "--log-level",
        default="info",
        choices=("debug", "info", "warning", "error"),
        help="log level (default info)",
    )
    p.set_defaults(run=run_controller)


def open_telemetry(
    config: ServiceConfig,
    status: Callable[[], str],
    commands: CommandSlot | None = None,
) -> TelemetryPublisher | None:
    """The zenoh telemetry publisher, or None when disabled or zenoh cannot start (warned)."""
    from firmware_py.telemetry import TelemetryPublisher, ZenohSink

    tcfg = config.telemetry
    if not tcfg.enabled:
        return None
    prefix = f"pss/{tcfg.site}/{config.unit}"
    try:
        zcfg = tcfg.config_file if tcfg.config_file else tcfg.zenoh_config()
        sink = ZenohSink(prefix, zcfg, status, commands)
    except Exception as exc:  # telemetry is never a reason not to control
        _LOG.warning("telemetry disabled: zenoh did not start: %s", exc)
        return None
    _LOG.info("telemetry on %s/**", prefix)
    return TelemetryPublisher(sink, prefix)


def open_bus_checked(config: ServiceConfig) -> can.BusABC:
    """Open the service's bus. For the embedded ``socketcand`` transport a short TCP probe
    comes first: python-can's client retries a refused connection in a tight loop for 10 s,
    which a control loop must not sit in."""
    from protocol.bus import open_bus
    from protocol.errors import BusError

    if config.bus.interface == "socketcand":
        opts = dict(config.bus.options)
        host, port = str(opts.get("host", "127.0.0.1")), int(opts.get("port", 29536))
        try:
            socket.create_connection((host, port), timeout=0.2).close()
        except OSError as exc:
            raise BusError(f"socketcand hub {host}:{port} not reachable: {exc}") from exc
    return open_bus(config.bus, filters=bus_filters(config))


def open_or_placeholder(factory: Callable[[], can.BusABC]) -> can.BusABC:
    """The bus from ``factory``, or a :class:`~firmware_py.service.busretry.NoBus` when it
    cannot be opened: the service then runs, reports "no bus" and retries on back-off."""
    import can

    from firmware_py.errors import PssError
    from firmware_py.service.busretry import NoBus

    try:
        return factory()
    except (PssError, OSError, can.CanError) as exc:
        _LOG.warning("no bus: %s; running without it, retrying with back-off", exc)
        return NoBus(str(exc))


def run_controller(args: argparse.Namespace) -> int:
    """Run ``pss controller``; returns the exit code (0 after a SIGTERM/SIGINT stop)."""
    from firmware_py.errors import PssError
    from firmware_py.fileio import write_json
    from firmware_py.service.config import load_service_config
    from firmware_py.service.loop import ControllerService
    from firmware_py.service.rtsetup import apply_realtime

    if args.duration is not None and not args.duration > 0:
        raise PssError("--duration must be > 0 seconds")
    if not logging.getLogger().handlers:
        from protocol.lograte import rate_limit_library_logs

        logging.basicConfig(
            level=getattr(logging, args.log_level.upper()),
            stream=sys.stderr,
            format="%(asctime)s %(levelname)s %(name)s: %(message)s",
        )
        rate_limit_library_logs()  # python-can repeats some warnings once per bad frame
    config = load_service_config(args.config)
    check_startable(config)
    if getattr(args, "check", False):
        print(json.dumps(config.as_mapping(), indent=2, sort_keys=True))
        return 0
    _LOG.info("configuration: %s", json.dumps(config.as_mapping(), sort_keys=True))

    def factory() -> can.BusABC:
        return open_bus_checked(config)

    bus = open_or_placeholder(factory)
    service: ControllerService | None = None
    try:
        service = ControllerService(config, bus, bus_factory=factory)
        tel = open_telemetry(
            config, lambda: service.status_text if service else "{}", service.commands
        )
        service.telemetry = tel
        restore_handlers = install_stop_handlers(service)
        realtime = None
        try:
            realtime = apply_realtime(config.realtime, logger=_LOG)
            service.run(duration_s=args.duration)
        finally:
            service.shutdown()
            if realtime is not None:
                realtime.release()
            restore_handlers()
            if tel is not None:
                tel.close()  # always close the zenoh session (exit hang otherwise)
    finally:
        (service.bus if service is not None else bus).shutdown()
    report = service.report(events=True)
    _LOG.info("stopped: %s", json.dumps(report["deadline"]))
    if args.json:
        write_json(args.json, report)
    return 0


def main(argv: list[str] | None = None) -> int:
    """``python -m firmware_py.service.runner --config FILE``: the command without ``pss``."""
    from firmware_py.errors import PssError

    parser = argparse.ArgumentParser(prog="pss")
    add_controller_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["controller", *(sys.argv[1:] if argv is None else argv)])
    try:
        return run_controller(args)
    except PssError as exc:
        print(f"pss: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

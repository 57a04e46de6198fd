"""Operator tools on zenoh: ``pss record`` (to a JSON-lines file), ``pss command`` (the raw
mode query; ``pss mode`` and ``pss status`` are in :mod:`firmware_py.operator_mode`, ``pss
monitor`` in :mod:`firmware_py.monitor`) and ``pss plot`` (a record file to PNG).

Each opens a zenoh *client* session to the given endpoints (the controller's listening
endpoint, or a router) or with a site's TLS configuration (``--config``, from
``deploy/zenoh/site-client.json5``). ``record`` and ``monitor`` subscribe to
``pss/<site>/<unit>/**``; all of them always close the session (``finally``), so the
process never hangs at exit.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import threading
import time
from pathlib import Path
from typing import Any, TextIO

from firmware_py import monitor
from firmware_py.commands import COMMAND_MODES, COMMAND_WAIT_S
from firmware_py.errors import PssError
from firmware_py.stop_signals import stop_on_signals
from firmware_py.telemetry import zenoh_config

_ENDPOINT = re.compile(r"^[a-z][a-z0-9-]*/[^/\s]+$")
RETRY_MAX_S = 5.0
"""Longest wait between two connection attempts of a tool that waits (pss monitor), s."""


def check_endpoints(connect: list[str]) -> None:
    """Refuse an endpoint that is not ``PROTOCOL/ADDRESS`` (e.g. ``tcp/127.0.0.1:7447``)."""
    for ep in connect:
        proto, _, addr = ep.partition("/")
        if not _ENDPOINT.match(ep) or (proto in ("tcp", "udp", "tls") and ":" not in addr):
            raise PssError(
                f"--connect {ep!r}: not a zenoh endpoint; expected PROTOCOL/HOST:PORT, "
                "e.g. tcp/127.0.0.1:7447"
            )


def _config(connect: list[str], config_file: str | None) -> Any:
    import zenoh

    if config_file:
        try:
            return zenoh.Config.from_file(config_file)
        except Exception as exc:
            raise PssError(f"--config {config_file}: not a zenoh configuration: {exc}") from exc
    if not connect:
        raise PssError("--connect: give at least one zenoh endpoint, e.g. tcp/127.0.0.1:7447")
    check_endpoints(connect)
    return zenoh.Config.from_json5(json.dumps(zenoh_config(connect=connect)))


def client_session(
    connect: list[str],
    config_file: str | None = None,
    *,
    wait_until: float | None = -1.0,
    log: TextIO | None = None,
) -> Any:
    """A zenoh client session to ``connect`` or with the configuration file.

    ``wait_until`` is when to give up connecting (monotonic clock, s): ``-1`` (default)
    tries once; ``None`` waits for ever (until Ctrl-C); a tool that waits reports its
    attempts on ``log`` and returns None when the time ran out.

    Raises
    ------
    PssError
        A malformed endpoint or configuration, or (trying once) no connection.
    """
    import zenoh

    zcfg = _config(connect, config_file)
    where = ", ".join(connect) or config_file
    delay, attempt = 0.2, 0
    while True:
        attempt += 1
        try:
            return zenoh.open(zcfg)
        except Exception as exc:
            text = str(exc).split(" at /")[0]
            if "must be of the form" in text or wait_until == -1.0:
                raise PssError(f"cannot open a zenoh session to {where}: {text}") from exc
            if wait_until is not None and time.monotonic() + delay > wait_until:
                return None
            if (log is not None and attempt in (1, 2)) or attempt % 10 == 0:
                print(f"waiting for {where} (attempt {attempt}): {text}", file=log or sys.stderr)
            time.sleep(delay)
            delay = min(RETRY_MAX_S, delay * 2)


def selectors(site: str, units: list[str]) -> list[str]:
    """The subscriptions of the tools: ``pss/<site>/<unit>/**`` per unit (all units: ``*``)."""
    return [f"pss/{site}/{u}/**" for u in (units or ["*"])]


def add_operator_parsers(sub: Any) -> None:
    """Register ``pss record`` and ``pss monitor``."""
    rec = sub.add_parser(
        "record",
        help="record telemetry to a JSON-lines file",
        description="Subscribe to pss/<site>/<unit>/** and write one JSON "
        'object per sample: {"key", "t_rx_ns", "utc_ns", "payload"} (t_rx_ns: arrival, '
        "monotonic clock; utc_ns: arrival, UTC ns since the epoch). pss export turns the "
        "file into COMTRADE and CSV.",
    )
    rec.add_argument("--out", required=True, metavar="FILE", help="the JSON-lines file to write")
    rec.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="zenoh endpoint (repeatable), e.g. tcp/127.0.0.1:7447",
    )
    rec.add_argument(
        "--config",
        metavar="FILE",
        help="zenoh client configuration (TLS), e.g. from site-client.json5",
    )
    rec.add_argument("--site", default="*", help="site name (default: every site)")
    rec.add_argument(
        "--unit", action="append", default=[], metavar="U", help="unit (repeatable; default all)"
    )
    rec.add_argument("--duration", type=float, help="stop after this many seconds")
    rec.set_defaults(run=run_record)
    plot = sub.add_parser(
        "plot",
        help="plot a pss record file to PNG",
        description="One figure per unit: y and Vs from telemetry/fast, the identified "
        "mode's damping and α from telemetry/ident. Also a HIL plant capture (plant.npz, or "
        "the plant.npz.part journal a killed plant left): Δω, Vs at the AVR, command mode.",
    )
    plot.add_argument(
        "file", metavar="FILE", help="a pss record file (JSON lines) or a plant capture"
    )
    plot.add_argument("--out", metavar="DIR", default=".", help="output directory (default .)")
    plot.set_defaults(run=run_plot)
    mon = sub.add_parser(
        "monitor",
        help="live table of one or many units (80 columns; waits for units not up yet)",
        description=(monitor.__doc__ or "").split("\n\n")[0],
    )
    mon.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="zenoh endpoint (repeatable), e.g. tcp/127.0.0.1:7447",
    )
    mon.add_argument(
        "--config",
        metavar="FILE",
        help="zenoh client configuration (TLS), e.g. from site-client.json5",
    )
    mon.add_argument("--site", default="*", help="site name (default: every site)")
    mon.add_argument(
        "--unit", action="append", default=[], metavar="U", help="unit (repeatable; default all)"
    )
    mon.add_argument("--duration", type=float, help="stop after this many seconds")
    mon.add_argument(
        "--every",
        type=float,
        metavar="S",
        help="when not on a terminal: print the table every S seconds (default 5)",
    )
    mon.set_defaults(run=monitor.run_monitor)
    cmd = sub.add_parser(
        "command",
        help="change one unit's stabiliser mode (apss, cpss, off)",
        description="Query pss/<site>/<unit>/cmd with {\"mode\": MODE} and print the "
        "controller's answer (JSON). The controller applies it at its next cycle, logs it "
        "and publishes it on events with this tool's identity (its TLS certificate's name) "
        "and the UTC time. Exit 0 when applied, 1 when refused (busy, deadline passed), 2 on "
        "bad arguments or no answer (no controller there, or this identity may not command).",
    )
    cmd.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="zenoh endpoint (repeatable), e.g. tcp/127.0.0.1:7447",
    )
    cmd.add_argument(
        "--config",
        metavar="FILE",
        help="zenoh client configuration (TLS), e.g. from site-client.json5",
    )
    cmd.add_argument("--site", required=True, help="site name (no wildcards)")
    cmd.add_argument("--unit", required=True, help="unit number (no wildcards)")
    cmd.add_argument("--mode", required=True, choices=COMMAND_MODES, help="the mode to select")
    cmd.add_argument(
        "--timeout",
        type=float,
        default=2 * COMMAND_WAIT_S,
        metavar="S",
        help=f"wait this long for the answer (default {2 * COMMAND_WAIT_S:g} s)",
    )
    cmd.set_defaults(run=run_command)
    from firmware_py.operator_mode import add_mode_parsers

    add_mode_parsers(sub)


RECORD_CLOSE_TIMEOUT_S = 5.0
"""How long ``pss record`` waits for zenoh to undeclare and close after the record is
complete; beyond it the tool exits anyway (zenoh has had undeclare/close deadlocks with a
callback in flight, e.g. eclipse-zenoh/zenoh-python#434; CI saw `pss record` not exit within
60 s of Ctrl-C on a loaded machine)."""


def run_record(args: argparse.Namespace) -> int:
    """``pss record``: every sample, in arrival order, until --duration or Ctrl-C.

    The file is complete (flushed and closed) before zenoh is shut down; the shutdown gets
    :data:`RECORD_CLOSE_TIMEOUT_S` and the tool then exits whatever zenoh does.
    """
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    lock = threading.Lock()
    count = [0]
    stopping = [False]
    session = client_session(args.connect, args.config)
    subs: list[Any] = []
    try:
        with out.open("w", encoding="utf-8", buffering=1) as fh:  # a line is out once written

            def on_sample(s: Any) -> None:
                line = json.dumps(
                    {
                        "key": str(s.key_expr),
                        "t_rx_ns": time.monotonic_ns(),
                        "utc_ns": time.time_ns(),
                        "payload": json.loads(s.payload.to_bytes()),
                    }
                )
                with lock:
                    if stopping[0]:  # the file is being closed: samples after the end are not
                        return  # part of the record
                    fh.write(line + "\n")
                    count[0] += 1

            for sel in selectors(args.site, args.unit):
                subs.append(session.declare_subscriber(sel, on_sample))
            end = time.monotonic() + args.duration if args.duration else None
            stop = threading.Event()
            restore = stop_on_signals(stop)
            try:
                while not stop.wait(0.1) and (end is None or time.monotonic() < end):
                    pass
            except KeyboardInterrupt:
                pass
            finally:
                restore()
            with lock:
                stopping[0] = True
                fh.flush()
    except BaseException:
        _close_zenoh(subs, session)
        raise
    print(f"recorded {count[0]} samples to {out}", flush=True)
    if not _close_zenoh(subs, session):
        print(
            f"pss record: zenoh did not close within {RECORD_CLOSE_TIMEOUT_S:g} s; "
            "exiting anyway (the record is complete)",
            file=sys.stderr,
            flush=True,
        )
        if getattr(args, "hard_exit", True):
            # the stuck zenoh thread would hold the interpreter's exit too; the record file
            # is closed and stdout/stderr flushed, so nothing is lost
            os._exit(0)
    return 0


def _close_zenoh(subs: list[Any], session: Any) -> bool:
    """Undeclare ``subs`` and close ``session`` in a helper thread; whether it finished
    within :data:`RECORD_CLOSE_TIMEOUT_S` (if not, the daemon thread is left behind)."""

    def close() -> None:
        for sub in subs:
            sub.undeclare()
        session.close()

    worker = threading.Thread(target=close, name="zenoh-close", daemon=True)
    worker.start()
    worker.join(RECORD_CLOSE_TIMEOUT_S)
    return not worker.is_alive()


def run_command(args: argparse.Namespace) -> int:
    """``pss command``: one mode command, answered by the unit's controller.

    The query carries this session's id as ``source_info``, so that the controller can name
    the caller by the certificate of the link it came from.
    """
    import zenoh

    for name in ("site", "unit"):
        v = getattr(args, name)
        if not v or any(c in v for c in "/*?#$ "):
            raise PssError(f"--{name}: one plain name (no wildcards), got {v!r}")
    if not args.timeout > 0:
        raise PssError("--timeout must be > 0 seconds")
    key = f"pss/{args.site}/{args.unit}/cmd"
    session = client_session(args.connect, args.config)
    try:
        replies = list(
            session.get(
                key,
                payload=json.dumps({"mode": args.mode}).encode(),
                source_info=zenoh.SourceInfo(session.id, 0),
                timeout=args.timeout,
            )
        )
    finally:
        session.close()
    if not replies:
        raise PssError(
            f"no answer from {key} in {args.timeout:g} s: no controller there, "
            "or this identity may not command it"
        )
    reply = replies[0]
    if reply.ok is not None:
        print(reply.ok.payload.to_bytes().decode("utf-8", "replace"))
        return 0
    print(reply.err.payload.to_bytes().decode("utf-8", "replace"), file=sys.stderr)
    return 1


def run_plot(args: argparse.Namespace) -> int:
    """``pss plot``: PNG per unit from a ``pss record`` file (bad lines are counted and
    skipped) or from a HIL plant capture (``*.npz``, or the ``*.npz.part`` journal a killed
    plant left; needs the plant emulator, ``sim_hil``)."""
    if str(args.file).endswith((".npz", ".npz.part")):
        try:
            from sim_hil.hil.capture_plot import plot_capture
        except ImportError as exc:
            raise PssError(f"{args.file}: plant captures need the sim_hil package ({exc})") from exc
        for png in plot_capture(Path(args.file), Path(args.out)):
            print(f"wrote {png}")
        return 0
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(args.file)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise PssError(f"{path}: cannot read: {exc.strerror or exc}") from exc
    fast: dict[str, list[dict[str, Any]]] = {}
    ident: dict[str, list[dict[str, Any]]] = {}
    bad = 0
    for line in text.splitlines():
        try:
            rec = json.loads(line)
            key, payload = str(rec["key"]), rec["payload"]
            unit = "/".join(key.split("/")[1:3])
            if key.endswith("/telemetry/fast"):
                float(payload["t_ns"]), float(payload["y"]), float(payload["vs"])
                fast.setdefault(unit, []).append(payload)
            elif key.endswith("/telemetry/ident"):
                ident.setdefault(unit, []).append(payload)
        except (ValueError, KeyError, TypeError):
            bad += 1
    if not fast:
        raise PssError(f"{path}: no telemetry/fast samples ({bad} unreadable lines)")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for unit, samples in sorted(fast.items()):
        t0 = samples[0]["t_ns"]
        t = [(s["t_ns"] - t0) / 1e9 for s in samples]
        fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
        axes[0].plot(t, [s["y"] for s in samples], lw=0.9)
        axes[0].set_ylabel("controller input y")
        axes[1].plot(t, [s["vs"] for s in samples], lw=0.9, color="tab:red")
        axes[1].set_ylabel("Vs (pu)")
        ids = ident.get(unit, [])
        if ids:
            c0 = samples[0]["cycle"]
            ti = [(s["cycle"] - c0) / 20.0 for s in ids]
            axes[2].plot(ti, [s.get("mode_damping") for s in ids], label="identified ζ")
            axes[2].plot(ti, [s.get("alpha") for s in ids], label="α")
            axes[2].legend(fontsize=8)
        axes[2].set_xlabel("time (s)")
        axes[0].set_title(f"{unit}: {len(samples)} fast samples")
        for ax in axes:
            ax.grid(alpha=0.3)
        fig.tight_layout()
        png = out / f"{unit.replace('/', '-')}.png"
        fig.savefig(png, dpi=100)
        plt.close(fig)
        print(f"wrote {png}")
    if bad:
        print(f"skipped {bad} unreadable lines")
    return 0

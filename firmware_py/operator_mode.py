"""``pss mode``, ``pss commission`` and ``pss status``: an operator changes a unit's mode or
commissioning dither and reads its state.

Both open a zenoh client session with the site's client configuration (``--config``, TLS and
the operator's or viewer's certificate) or plain endpoints (``--connect``), like the other
operator tools.

``pss mode --site S --unit U apss|cpss|off [--reason TEXT]`` queries ``pss/S/U/cmd``. The
controller applies the mode at its next cycle, persists it with the caller's identity, the
reason and the UTC time (``operating_mode.path``), publishes it on ``events`` and answers.
A unit wildcard (``*``) needs ``--all``: one command then goes to every unit that answers.
When no answer comes, ``status`` is asked too, to say why: a unit that answers ``status``
but not ``cmd`` refused the command (the site's access-control list lets only operators
command), a unit that answers neither is not there.

``pss commission --site S --unit U on|off [--reason TEXT]`` turns the identifier's
commissioning dither (a PRBS of ±commissioning.dither_amplitude on the output) on or off.
The unit accepts "on" only in cpss or off mode (commission with the CPSS in service), stops
it by itself after commissioning.max_s and when the mode changes to apss, and never keeps
it across a restart. What the identifier learns is kept by its snapshot (written every
60 s and at shutdown).

``pss status --site S --unit U`` prints each unit's state, mode (and who set it), E2E
state, bus, limiter, version and last event; ``--json`` prints the whole status.

Exit codes: 0 done, 1 refused (by the unit or the access-control list), 2 bad arguments or
no unit answered.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from typing import Any

from firmware_py.commands import (
    COMMAND_MODES,
    COMMAND_WAIT_S,
    COMMISSION_VALUES,
    REASON_MAX_CHARS,
)
from firmware_py.errors import PssError

__all__ = ["add_mode_parsers", "format_status", "run_mode", "run_status"]

_BAD = "/?#$ "


def _connection_args(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--connect",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="zenoh endpoint (repeatable), e.g. tcp/127.0.0.1:7447",
    )
    p.add_argument(
        "--config",
        metavar="FILE",
        help="zenoh client configuration (TLS), rendered from deploy/zenoh/site-client.json5",
    )
    p.add_argument("--site", required=True, help="site name (the S of pss/S/U/...)")
    p.add_argument("--unit", required=True, help="unit number, or '*' with --all")
    p.add_argument(
        "--timeout",
        type=float,
        default=2 * COMMAND_WAIT_S,
        metavar="S",
        help=f"wait this long for answers (default {2 * COMMAND_WAIT_S:g} s)",
    )


def _command_args(p: argparse.ArgumentParser, key: str, reason_note: str) -> None:
    """What ``pss mode`` and ``pss commission`` share: --reason, --all, the connection, and
    :func:`run_mode` sending ``{key: value}``."""
    p.add_argument(
        "--reason",
        default="",
        help=f"why (one line, at most {REASON_MAX_CHARS} characters{reason_note})",
    )
    p.add_argument(
        "--all", action="store_true", help="required for a wildcard unit: command every unit"
    )
    _connection_args(p)
    p.set_defaults(run=run_mode, command_key=key)


def add_mode_parsers(sub: Any) -> None:
    """Register ``pss mode``, ``pss commission`` and ``pss status``."""
    doc = __doc__ or ""
    mode = sub.add_parser(
        "mode",
        help="set a unit's stabiliser mode (apss, cpss, off), persisted with who and why",
        description=doc.split("\n\n")[2].replace("``", ""),
    )
    mode.add_argument("mode", choices=COMMAND_MODES, help="the mode to select")
    _command_args(mode, "mode", "; kept with the mode")
    com = sub.add_parser(
        "commission",
        help="turn a unit's commissioning dither on or off (only in cpss or off mode)",
        description=doc.split("\n\n")[3].replace("``", ""),
    )
    com.add_argument("commission", choices=COMMISSION_VALUES, help="dither on or off")
    _command_args(com, "commission", "")
    status = sub.add_parser(
        "status",
        help="a unit's state, mode, bus, E2E and last event",
        description=doc.split("\n\n")[4].replace("``", ""),
    )
    status.add_argument("--json", action="store_true", help="print the full status as JSON")
    status.add_argument(
        "--all", action="store_true", help="required for a wildcard unit: every unit's status"
    )
    _connection_args(status)
    status.set_defaults(run=run_status)


def _check_names(args: argparse.Namespace) -> None:
    if not args.site or any(c in args.site for c in _BAD + "*"):
        raise PssError(f"--site: one plain name (no wildcards), got {args.site!r}")
    unit = args.unit
    if not unit or any(c in unit for c in _BAD) or ("*" in unit and unit != "*"):
        raise PssError(f"--unit: a unit number or '*', got {unit!r}")
    if unit == "*" and not args.all:
        raise PssError("--unit '*' addresses every unit of the site: add --all to mean it")
    if not args.timeout > 0:
        raise PssError("--timeout must be > 0 seconds")


def _get(session: Any, key: str, timeout: float, payload: bytes | None = None) -> list[Any]:
    import zenoh

    kwargs: dict[str, Any] = {"timeout": timeout}
    if payload is not None:
        kwargs["payload"] = payload
        kwargs["source_info"] = zenoh.SourceInfo(session.id, 0)
    return list(session.get(key, **kwargs))


def _unit_of(key: str) -> str:
    parts = key.split("/")
    return "/".join(parts[1:3]) if len(parts) >= 3 else key


def run_mode(args: argparse.Namespace) -> int:
    """``pss mode`` and ``pss commission``: one command per unit, the answers printed as
    JSON lines."""
    from firmware_py.operator_tools import client_session

    _check_names(args)
    if len(args.reason) > REASON_MAX_CHARS or any(c in args.reason for c in "\r\n"):
        raise PssError(f"--reason: one line of at most {REASON_MAX_CHARS} characters")
    base = f"pss/{args.site}/{args.unit}"
    key = getattr(args, "command_key", "mode")
    body: dict[str, str] = {key: getattr(args, key)}
    if args.reason:
        body["reason"] = args.reason
    session = client_session(args.connect, args.config)
    try:
        replies = _get(session, f"{base}/cmd", args.timeout, json.dumps(body).encode())
        status = [] if replies else _get(session, f"{base}/status", args.timeout)
    finally:
        session.close()
    if not replies:
        if status:
            units = ", ".join(sorted(_unit_of(str(r.ok.key_expr)) for r in status if r.ok))
            print(
                f"pss {key}: refused: {units} answered status but not the command: this "
                "identity may not command (only operators may, by the site's access-control "
                "list)",
                file=sys.stderr,
            )
            return 1
        raise PssError(
            f"no answer from {base} in {args.timeout:g} s: no controller there "
            "(check --site, --unit and the connection)"
        )
    refused = 0
    for r in replies:
        if r.ok is not None:
            print(r.ok.payload.to_bytes().decode("utf-8", "replace"))
        else:
            refused += 1
            text = r.err.payload.to_bytes().decode("utf-8", "replace")
            with contextlib.suppress(ValueError, AttributeError):
                text = str(json.loads(text).get("error", text))
            print(f"pss {key}: refused by the unit: {text}", file=sys.stderr)
    return 1 if refused else 0


def _fmt(v: Any, spec: str = "") -> str:
    if v is None:
        return "—"
    try:
        return format(v, spec)
    except (TypeError, ValueError):
        return str(v)


def format_status(unit: str, st: dict[str, Any]) -> str:
    """A human summary of one unit's ``status`` payload (at most 80 columns a line)."""
    om = st.get("operating_mode") or {}
    bus = st.get("bus") or {}
    counters = st.get("counters") or {}
    events = st.get("events") or []
    last = events[-1] if events else st.get("last_event")
    d = st.get("deadline") or {}
    lines = [
        f"{unit}: {st.get('state') or 'starting'}, mode {om.get('mode', '?')}"
        f" (set by {om.get('by', '?')} {om.get('utc', '')})".rstrip(),
    ]
    if om.get("reason"):
        lines.append(f"  reason: {om['reason']}"[:80])
    com = st.get("commissioning") or {}
    if com.get("dither"):
        lines.append(f"  commissioning dither on, {_fmt(com.get('left_s'), '.0f')} s left")
    bus_text = bus.get("state", "?")
    if bus.get("state") == "no bus":
        bus_text += f" ({bus.get('error', '')}; retry in {_fmt(bus.get('retry_in_s'), '.0f')} s)"
    lines += [
        f"  bus: {bus_text}"[:80],
        f"  E2E: {st.get('e2e_state', '?')}, limited: "
        f"{_fmt(st.get('limited'))}, cycles: {_fmt(counters.get('cycles'))}, "
        f"missed: {_fmt(d.get('missed'))}",
        f"  version {st.get('version', '?')}, config {st.get('config_hash', '?')}",
    ]
    if last:
        what = {k: v for k, v in last.items() if k not in ("cycle", "t_ns")}
        lines.append(f"  last event: {json.dumps(what, default=str)}"[:80])
    return "\n".join(lines)


def run_status(args: argparse.Namespace) -> int:
    """``pss status``: each answering unit's status."""
    from firmware_py.operator_tools import client_session

    _check_names(args)
    key = f"pss/{args.site}/{args.unit}/status"
    session = client_session(args.connect, args.config)
    try:
        replies = _get(session, key, args.timeout)
    finally:
        session.close()
    ok = [r for r in replies if r.ok is not None]
    if not ok:
        raise PssError(
            f"no answer from {key} in {args.timeout:g} s: no controller there, or it has no "
            "telemetry (telemetry.enabled)"
        )
    for r in sorted(ok, key=lambda r: str(r.ok.key_expr)):
        try:
            st = json.loads(r.ok.payload.to_bytes())
        except ValueError:
            st = {}
        if args.json:
            print(json.dumps({"unit": _unit_of(str(r.ok.key_expr)), **st}, default=str))
        else:
            print(format_status(_unit_of(str(r.ok.key_expr)), st))
    return 0

"""``pss monitor``: a live table of one or many units, plain text in 80 columns.

One row per unit: alive or dead (its liveliness token, or no sample for 2 s), state, mode,
E2E state, Vs, limiter, α, the identified mode (f, ζ), wake-up latency p99 and missed
cycles; under the table the last event of each unit. A unit that is not up yet is waited
for: the session is retried until it connects, and a unit appears when its first sample or
alive token arrives. On a terminal the table is redrawn in place four times a second;
otherwise (a pipe, a log) it is printed every ``--every`` seconds and at the end. No
third-party terminal library: this is a board and operator tool of the core install.
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Any, TextIO

from firmware_py.stop_signals import stop_on_signals

__all__ = ["UnitView", "render", "run_monitor"]

WIDTH = 80
DEAD_AFTER_NS = 2_000_000_000
"""A unit whose last sample is older than this is shown dead even without liveliness."""


@dataclass
class UnitView:
    """What the monitor knows of one unit."""

    alive: bool = False
    last_ns: int = 0
    state: str | None = None
    mode: str | None = None
    e2e: str | None = None
    vs: float | None = None
    limited: bool | None = None
    alpha: float | None = None
    f_hz: float | None = None
    zeta: float | None = None
    lat99_us: float | None = None
    missed: int | None = None
    bus: str | None = None
    last_event: dict[str, Any] = field(default_factory=dict)

    def on_sample(self, topic: str, p: dict[str, Any], now_ns: int) -> None:
        """Take one telemetry sample of the unit (``topic``: the key after the unit)."""
        self.last_ns = now_ns
        if topic == "telemetry/fast":
            self.state, self.mode = p.get("state"), p.get("mode")
            self.vs, self.limited = _num(p.get("vs")), p.get("limited")
        elif topic == "telemetry/ident":
            self.alpha = _num(p.get("alpha"))
            self.f_hz, self.zeta = _num(p.get("mode_freq_hz")), _num(p.get("mode_damping"))
        elif topic == "health":
            d = p.get("deadline") or {}
            self.lat99_us = _num((d.get("latency_us") or {}).get("p99"))
            self.missed = d.get("missed")
            self.e2e = p.get("e2e_state")
            self.bus = (p.get("bus") or {}).get("state")
        elif topic == "events":
            self.last_event = p


def _num(v: Any) -> float | None:
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else None


def _f(v: float | None, spec: str) -> str:
    return "—" if v is None else format(v, spec)


_COLS = (
    ("unit", 10),
    ("alive", 5),
    ("state", 8),
    ("mode", 8),
    ("E2E", 8),
    ("Vs pu", 7),
    ("lim", 3),
    ("α", 5),
    ("f Hz/ζ", 10),
    ("p99µs", 5),
)


def render(units: dict[str, UnitView], now_ns: int, title: str = "pss monitor") -> str:
    """The table and the last events as text, no line longer than :data:`WIDTH`."""
    head = " ".join(f"{name:<{w}}" for name, w in _COLS)
    lines = [f"{title}  {time.strftime('%H:%M:%S')}"[:WIDTH], head[:WIDTH]]
    if not units:
        lines.append("(waiting for units: none has sent a sample or an alive token yet)")
    events = []
    for name, u in sorted(units.items()):
        alive = u.alive and now_ns - u.last_ns <= DEAD_AFTER_NS
        state = "no bus" if u.bus == "no bus" and alive else str(u.state or "—")
        mode_fz = (
            f"{u.f_hz:.2f}/{u.zeta:.2f}" if u.f_hz is not None and u.zeta is not None else "—"
        )
        cells = (
            name,
            "alive" if alive else "DEAD",
            state,
            str(u.mode or "—"),
            str(u.e2e or "—"),
            _f(u.vs, "+.4f"),
            "—" if u.limited is None else ("yes" if u.limited else "no"),
            _f(u.alpha, ".2f"),
            mode_fz,
            _f(u.lat99_us, ".0f"),
        )
        row = " ".join(f"{str(c)[:w]:<{w}}" for c, (_, w) in zip(cells, _COLS, strict=True))
        lines.append(row.rstrip()[:WIDTH])
        if u.last_event:
            ev = {k: v for k, v in u.last_event.items() if k not in ("cycle", "t_ns")}
            events.append(f"  {name}: {json.dumps(ev, default=str)}"[:WIDTH])
    if events:
        lines += ["last events:", *events]
    return "\n".join(lines)


def run_monitor(args: argparse.Namespace, out: TextIO | None = None) -> int:
    """``pss monitor`` (see the module docstring)."""
    from firmware_py.operator_tools import client_session, selectors

    stream = out or sys.stdout
    if args.every is not None and not args.every > 0:
        from firmware_py.errors import PssError

        raise PssError("--every must be > 0 seconds")
    units: dict[str, UnitView] = {}
    lock = threading.Lock()

    def on_sample(s: Any) -> None:
        parts = str(s.key_expr).split("/")
        if len(parts) < 4:
            return
        try:
            p = json.loads(s.payload.to_bytes())
        except ValueError:
            return
        if not isinstance(p, dict):
            return
        with lock:
            u = units.setdefault(f"{parts[1]}/{parts[2]}", UnitView(alive=True))
            u.alive = True
            u.on_sample("/".join(parts[3:]), p, time.monotonic_ns())

    def on_alive(s: Any) -> None:
        parts = str(s.key_expr).split("/")
        if len(parts) >= 4:
            with lock:
                u = units.setdefault(f"{parts[1]}/{parts[2]}", UnitView())
                u.alive = str(s.kind) != "SampleKind.DELETE"
                u.last_ns = time.monotonic_ns() if u.alive else u.last_ns

    end = time.monotonic() + args.duration if args.duration else None
    session = client_session(args.connect, args.config, wait_until=end, log=sys.stderr)
    if session is None:  # --duration ran out while waiting
        print(render({}, time.monotonic_ns()), file=stream)
        return 0
    handles: list[Any] = []
    tty = stream.isatty()
    every = 0.25 if tty else (args.every or 5.0)
    try:
        for sel in selectors(args.site, args.unit):
            handles.append(session.declare_subscriber(sel, on_sample))
            handles.append(
                session.liveliness().declare_subscriber(
                    sel.replace("/**", "/alive"), on_alive, history=True
                )
            )
        next_draw = time.monotonic() + every
        stop = threading.Event()
        restore = stop_on_signals(stop)  # not KeyboardInterrupt: SIGINT may be inherited ignored
        try:
            while not stop.wait(0.05) and (end is None or time.monotonic() < end):
                if time.monotonic() >= next_draw:
                    next_draw += every
                    with lock:
                        text = render(units, time.monotonic_ns())
                    stream.write(("\x1b[H\x1b[2J" if tty else "") + text + "\n")
                    stream.flush()
        except KeyboardInterrupt:
            pass
        finally:
            restore()
    finally:
        for h in handles:
            h.undeclare()
        session.close()
    with lock:
        print(render(units, time.monotonic_ns()), file=stream)
    return 0

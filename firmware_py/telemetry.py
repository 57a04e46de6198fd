"""Operator telemetry: a bounded, never-blocking publisher with an in-memory twin and zenoh.

Keys, under ``pss/<site>/<unit>/``:

``telemetry/fast``
    every cycle: cycle, t_ns, y (measurement fed to the controller), vs, mode, state,
    limited.
``telemetry/ident``
    every ``ident_every`` cycles: θ's ARMA model (a1..b3), λ, α, the dominant mode's
    frequency and damping ratio, trace(P), prediction error.
``health``
    once a second: deadline statistics, overruns, missed cycles, the service counters.
``events``
    state and mode changes; every applied operator command with its caller and UTC time.
``status`` (queryable)
    the latest full snapshot with the resolved configuration and its hash.
``cmd`` (queryable)
    operator commands ``{"mode": "apss"|"cpss"|"off"}`` (:mod:`firmware_py.commands`):
    answered when the loop applied them, or with an error (invalid, busy, deadline passed).
``alive`` (liveliness token)
    present while the controller runs.

Publishing never delays the control loop: :meth:`TelemetryPublisher.offer` appends to a
bounded queue (a full queue drops the sample and counts it) and :meth:`flush`, called once
per cycle after the command is sent, puts at most ``max_per_flush`` items. The zenoh
publishers use ``CongestionControl.DROP``: a slow subscriber or a dead router costs dropped
samples, not time. They are not ``express``: with express, 20 units through one router lost
about 1 sample in 1000 (``benchmarks/fleet.py``, 10 s); batched, none, at lower latency.
Payloads are JSON (zenoh's own serializer encodes a plain int as int32).
"""

from __future__ import annotations

import cmath
import json
import logging
import math
import queue
import threading
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from firmware_py.commands import (
    CMD_MAX_BYTES,
    COMMAND_MODES,
    COMMAND_WAIT_S,
    CommandError,
    CommandRequest,
    CommandSlot,
    parse_command,
    parse_request,
)

__all__ = [
    "COMMAND_MODES",
    "COMMAND_WAIT_S",
    "LOOPBACK_PEER",
    "CommandRequest",
    "CommandSlot",
    "MemorySink",
    "TelemetryCounters",
    "TelemetryPublisher",
    "TelemetrySink",
    "ZenohSink",
    "dominant_mode",
    "parse_command",
    "zenoh_config",
]

_LOG = logging.getLogger(__name__)


def zenoh_config(
    *, connect: Sequence[str] = (), listen: Sequence[str] = ("tcp/127.0.0.1:0",)
) -> dict[str, Any]:
    """A zenoh configuration without multicast or gossip scouting: a client of ``connect``
    when given, else a peer listening on ``listen`` (loopback by default)."""
    scouting = {"multicast": {"enabled": False}, "gossip": {"enabled": False}}
    if connect:
        return {"mode": "client", "connect": {"endpoints": list(connect)}, "scouting": scouting}
    return {"mode": "peer", "listen": {"endpoints": list(listen)}, "scouting": scouting}


LOOPBACK_PEER = zenoh_config()
"""Default zenoh configuration: loopback only, no multicast scouting."""


class TelemetrySink(Protocol):
    """Where telemetry goes: a zenoh session, or memory in tests."""

    def put(self, key: str, payload: bytes) -> None:
        """Publish ``payload`` on ``key``; must not block."""

    def close(self) -> None:
        """Release everything (zenoh sessions must be closed, see the notes)."""


class MemorySink:
    """The in-memory twin: keeps the last ``maxlen`` (key, decoded payload) pairs."""

    def __init__(self, maxlen: int = 100_000) -> None:
        self.items: deque[tuple[str, dict[str, Any]]] = deque(maxlen=maxlen)
        self.closed = False

    def put(self, key: str, payload: bytes) -> None:
        self.items.append((key, json.loads(payload)))

    def close(self) -> None:
        self.closed = True

    def on(self, suffix: str) -> list[dict[str, Any]]:
        """Payloads published on keys ending in ``suffix``."""
        return [p for k, p in self.items if k.endswith(suffix)]


class ZenohSink:
    """A zenoh session: DROP (batched) publishers, the ``alive`` token, ``status`` and ``cmd``.

    Parameters
    ----------
    prefix:
        ``pss/<site>/<unit>``.
    config:
        zenoh configuration as a mapping, or the path of a JSON5 file (the site's TLS and
        access-control configuration); a loopback-only peer by default.
    status:
        Called by the ``status`` queryable (on zenoh's thread): returns the JSON text of the
        latest snapshot. The loop only swaps a prepared string, so no lock is needed.
    commands:
        The loop's :class:`~firmware_py.commands.CommandSlot`; with it, ``cmd`` is declared.
    command_deadline_s:
        A command's deadline after its query arrived, s.

    The ``cmd`` callback never waits: it checks the size (before reading the payload),
    parses, names the caller and hands the command to the slot, or answers an error at
    once. A replier thread (idle but for one wait per command) answers each accepted
    command when the loop applied it or, at its deadline, drops it and answers an error.
    """

    def __init__(
        self,
        prefix: str,
        config: dict[str, Any] | str | None = None,
        status: Callable[[], str] | None = None,
        commands: CommandSlot | None = None,
        command_deadline_s: float = COMMAND_WAIT_S,
    ) -> None:
        import zenoh

        self._zenoh = zenoh
        self.prefix = prefix
        zcfg = (
            zenoh.Config.from_file(config)
            if isinstance(config, str)
            else zenoh.Config.from_json5(json.dumps(config or LOOPBACK_PEER))
        )
        self.session: Any = zenoh.open(zcfg)
        self._pubs: dict[str, Any] = {}
        self._token: Any = self.session.liveliness().declare_token(f"{prefix}/alive")
        self._status = status
        self._queryable: Any = None
        if status is not None:
            self._queryable = self.session.declare_queryable(f"{prefix}/status", self._answer)
        self._commands = commands
        self._deadline_s = command_deadline_s
        self._replies: queue.SimpleQueue[tuple[CommandRequest, Any] | None] = queue.SimpleQueue()
        self._replier: threading.Thread | None = None
        self._cmd_queryable: Any = None
        if commands is not None:
            self._replier = threading.Thread(
                target=self._reply_loop, name=f"{prefix}/cmd replier", daemon=True
            )
            self._replier.start()
            self._cmd_queryable = self.session.declare_queryable(f"{prefix}/cmd", self._command)

    # -- cmd ---------------------------------------------------------------------------------
    def caller_of(self, query: Any) -> str:
        """Who sent ``query``: the TLS certificate's name (common name) when it can be told.

        zenoh 1.10 does not tell a queryable which link a query came in on. A query that
        carries ``source_info`` (``pss command`` sets its session's id there) names its
        session; the link to that session gives the certificate's name
        (``Link.auth_identifier``). Without it the name is known only when every connected
        link carries the same certificate name. Otherwise the result says what is known.
        ``source_info`` is the querier's claim: among authenticated clients it names, it
        does not prove (the access-control list, not this name, decides who may command).
        """
        links = list(self.session.info.links())
        si = query.source_info
        if si is not None:
            zid = str(si.source_id.zid)
            for link in links:
                if str(link.zid) == zid:
                    return str(link.auth_identifier) if link.auth_identifier else f"zid {zid}"
            return f"zid {zid} (not a direct link)"
        names = {str(link.auth_identifier) for link in links if link.auth_identifier}
        if len(names) == 1 and all(link.auth_identifier for link in links):
            return names.pop()
        if names:
            return f"unknown (one of {', '.join(sorted(names))})"
        return "unknown (no certificate)"

    def _command(self, query: Any) -> None:
        slot = self._commands
        assert slot is not None
        hand_over = False
        try:
            slot.count("received")
            payload = query.payload
            size = len(payload) if payload is not None else 0
            try:
                if size > CMD_MAX_BYTES:  # refused before the payload is copied or parsed
                    raise CommandError(f"command is {size} bytes; at most {CMD_MAX_BYTES}")
                kind, value, reason = parse_request(
                    payload.to_bytes() if payload is not None else None
                )
            except CommandError as exc:
                slot.count("invalid")
                self._reply_error(query, str(exc))
                return
            req = CommandRequest(
                value if kind == "mode" else "",
                caller=self.caller_of(query),
                deadline_s=self._deadline_s,
                reason=reason,
                commission=None if kind == "mode" else value == "on",
            )
            if not slot.submit(req):
                self._reply_error(query, "busy: another command is pending; try again")
                return
            self._replies.put((req, query))
            hand_over = True
        except Exception:  # never let an operator query hurt the process
            _LOG.exception("cmd query failed")
        finally:
            if not hand_over:
                query.drop()

    def _reply_error(self, query: Any, message: str) -> None:
        query.reply_err(json.dumps({"ok": False, "error": message}).encode())

    def _reply_loop(self) -> None:
        """Answer accepted commands in order: when applied, or at their deadline."""
        slot = self._commands
        assert slot is not None
        key = f"{self.prefix}/cmd"
        while (item := self._replies.get()) is not None:
            req, query = item
            try:
                if not req.done.wait(max(0.0, req.remaining_s())) and not req.cancel():
                    req.done.wait(COMMAND_WAIT_S)  # taken at the deadline: set within a cycle
                if req.outcome == "refused":
                    slot.count("refused")
                    self._reply_error(query, str(req.result.get("error", "refused")))
                elif req.outcome == "applied":
                    slot.count("applied")
                    if slot.persist is not None and req.commission is None:  # modes only
                        try:
                            slot.persist(req.result)
                            req.result["persisted"] = True
                        except Exception as exc:  # the mode is applied; say it is not kept
                            req.result["persisted"] = False
                            req.result["persist_error"] = str(exc)
                            _LOG.error("operator mode not persisted: %s", exc)
                    query.reply(key, json.dumps(req.result).encode())
                else:
                    slot.count("expired")
                    self._reply_error(query, "not applied before the query's deadline; dropped")
            except Exception:
                _LOG.exception("cmd reply failed")
            finally:
                query.drop()

    def _answer(self, query: Any) -> None:
        try:
            text = self._status() if self._status is not None else "{}"
            query.reply(f"{self.prefix}/status", text.encode())
        except Exception:  # never let an operator query hurt the process
            _LOG.exception("status query failed")
        finally:
            query.drop()

    # -- telemetry ---------------------------------------------------------------------------
    def put(self, key: str, payload: bytes) -> None:
        pub = self._pubs.get(key)
        if pub is None:
            z = self._zenoh
            pub = self.session.declare_publisher(
                key, congestion_control=z.CongestionControl.DROP, express=False
            )
            self._pubs[key] = pub
        pub.put(payload)

    def close(self) -> None:
        for pub in self._pubs.values():
            pub.undeclare()
        self._pubs.clear()
        if self._queryable is not None:
            self._queryable.undeclare()
        if self._cmd_queryable is not None:
            self._cmd_queryable.undeclare()
        if self._replier is not None:
            assert self._commands is not None
            self._commands.cancel_pending()  # the loop has stopped: answer it now
            self._replies.put(None)
            self._replier.join(COMMAND_WAIT_S + 1.0)
        self._token.undeclare()
        self.session.close()


@dataclass
class TelemetryCounters:
    """What the publisher did."""

    offered: int = 0
    published: int = 0
    dropped: int = 0
    """Samples dropped because the queue was full."""
    errors: int = 0
    """Puts that raised (counted, logged once)."""


def dominant_mode(a: tuple[float, float, float], h: float) -> tuple[float, float]:
    """Damped frequency ω_d/2π (Hz) and damping ratio of A's least damped complex pole pair.

    Each pole z of the identified A(z⁻¹) maps to s = ln(z)/h; NaN, NaN without a complex pair.
    """
    from firmware_py.poly import monic_cubic_roots

    best = (math.nan, math.nan)
    for z in monic_cubic_roots(*a):
        if z.imag <= 1e-9 or abs(z) <= 0.0:
            continue
        s = cmath.log(z) / h
        wn = abs(s)
        zeta = -s.real / wn if wn > 0 else math.nan
        if math.isnan(best[1]) or zeta < best[1]:
            best = (s.imag / (2 * math.pi), zeta)
    return best


class TelemetryPublisher:
    """Bounded queue in front of a :class:`TelemetrySink`; see the module docstring.

    Parameters
    ----------
    sink:
        Where samples go.
    prefix:
        ``pss/<site>/<unit>``.
    queue_max:
        Queue bound; a sample offered to a full queue is dropped and counted.
    max_per_flush:
        Items put per :meth:`flush`.
    """

    def __init__(
        self, sink: TelemetrySink, prefix: str, queue_max: int = 256, max_per_flush: int = 16
    ) -> None:
        self.sink = sink
        self.prefix = prefix
        self.queue_max = queue_max
        self.max_per_flush = max_per_flush
        self._queue: deque[tuple[str, dict[str, Any]]] = deque()
        self.counters = TelemetryCounters()
        self._error_logged = False

    def offer(self, topic: str, payload: dict[str, Any]) -> None:
        """Queue ``payload`` for ``<prefix>/<topic>``; never blocks, never raises."""
        self.counters.offered += 1
        if len(self._queue) >= self.queue_max:
            self.counters.dropped += 1
            return
        self._queue.append((topic, payload))

    def flush(self) -> int:
        """Put up to ``max_per_flush`` queued items; returns how many. Never raises."""
        n = 0
        q = self._queue
        while q and n < self.max_per_flush:
            topic, payload = q.popleft()
            try:
                data = json.dumps(payload, allow_nan=False, default=str).encode()
            except ValueError:
                data = json.dumps(_finite(payload), default=str).encode()
            try:
                self.sink.put(f"{self.prefix}/{topic}", data)
                self.counters.published += 1
            except Exception as exc:
                self.counters.errors += 1
                if not self._error_logged:
                    self._error_logged = True
                    _LOG.warning("telemetry put failed: %s (further failures only counted)", exc)
            n += 1
        return n

    def close(self) -> None:
        """Flush what fits, then close the sink (never raises)."""
        try:
            self.flush()
        finally:
            try:
                self.sink.close()
            except Exception as exc:
                _LOG.warning("telemetry close failed: %s", exc)


def _finite(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value

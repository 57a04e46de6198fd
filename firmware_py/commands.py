"""Operator commands: from a zenoh query on ``pss/<site>/<unit>/cmd`` to the control loop.

Two commands exist: ``{"mode": "apss"|"cpss"|"off"}`` (the output mode, persisted in the
mode file) and ``{"commission": "on"|"off"}`` (the identifier's PRBS commissioning dither,
:class:`firmware_py.config.CommissioningConfig`; never persisted, accepted only in ``cpss``
or ``off`` mode, stopped by a change to ``apss`` and after ``commissioning.max_s``), each
with an optional ``"reason"``.

The path is built so that no operator, however many or however fast, can upset the loop:

- a payload longer than :data:`CMD_MAX_BYTES` is refused before it is read, and one nested
  deeper than :data:`CMD_MAX_DEPTH` before it is parsed (:func:`parse_command`);
- at most one command is pending (:class:`CommandSlot`): a query that arrives while one
  waits is refused at once ("busy"), so a burst costs the loop nothing but one command per
  cycle;
- every command has a deadline (its query's: :data:`COMMAND_WAIT_S` after it arrived);
  one the loop has not taken by then is dropped, never applied later. The loop and the
  query's replier race for a per-request token (a non-blocking lock): whoever takes it
  decides, so a command is either applied and answered ``ok`` or dropped and answered with
  an error, never both;
- an applied command is logged and returned as an ``events`` payload with the caller's
  identity (:attr:`CommandRequest.caller`), the operator's reason and the UTC time; when
  the slot has a :attr:`CommandSlot.persist` hook (the service's mode file), the replier
  thread (never the loop) calls it before answering, and the answer says whether the mode
  was persisted.

The loop never blocks here: :meth:`CommandSlot.take` reads one reference and tries one
non-blocking lock. Bad commands are counted where they arrive (:class:`CommandCounters`).
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from datetime import UTC, datetime
from typing import Any

from firmware_py.errors import PssError

__all__ = [
    "CMD_MAX_BYTES",
    "CMD_MAX_DEPTH",
    "COMMAND_MODES",
    "COMMAND_WAIT_S",
    "COMMISSION_VALUES",
    "REASON_MAX_CHARS",
    "CommandCounters",
    "CommandError",
    "CommandRequest",
    "CommandSlot",
    "parse_command",
    "parse_command_fields",
    "parse_request",
    "utc_now",
]

_LOG = logging.getLogger("firmware_py.commands")

COMMAND_MODES = ("apss", "cpss", "off")
COMMISSION_VALUES = ("on", "off")
CMD_MAX_BYTES = 1024
"""Longest ``cmd`` payload read, bytes (a valid one is about 20)."""
CMD_MAX_DEPTH = 2
"""Deepest nesting of JSON arrays and objects parsed (a valid command has depth 1)."""
REASON_MAX_CHARS = 200
"""Longest operator reason kept (``{"mode": ..., "reason": TEXT}``), characters."""
COMMAND_WAIT_S = 1.0
"""A command's deadline after its query arrived, s (≫ one 50 ms period). The queryable
answers by then; a command not applied by then is dropped. Queriers should wait longer
(``pss command`` waits 2 s)."""


class CommandError(PssError, ValueError):
    """An operator command is malformed, too large, too deep or names an unknown mode."""


def _check_depth(data: bytes, limit: int) -> None:
    """Raise :class:`CommandError` when JSON arrays/objects in ``data`` nest beyond ``limit``.

    A linear scan that skips string contents (with their escapes); it reads no more than the
    (already size-capped) payload and allocates nothing.
    """
    depth = 0
    in_str = esc = False
    for b in data:
        if in_str:
            if esc:
                esc = False
            elif b == 0x5C:  # backslash
                esc = True
            elif b == 0x22:  # quote
                in_str = False
        elif b == 0x22:
            in_str = True
        elif b in (0x5B, 0x7B):  # [ {
            depth += 1
            if depth > limit:
                raise CommandError(f"command nested deeper than {limit} levels")
        elif b in (0x5D, 0x7D):
            depth -= 1


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise CommandError(f"duplicate key {k!r} in command")
        out[k] = v
    return out


def _no_constants(name: str) -> Any:
    raise CommandError(f"{name} is not allowed in a command")


def parse_command(payload: bytes | None) -> str:
    """Validate a mode command and return its mode (see :func:`parse_command_fields`)."""
    return parse_command_fields(payload)[0]


def parse_command_fields(payload: bytes | None) -> tuple[str, str]:
    """Validate a mode command ``{"mode": "apss"|"cpss"|"off", "reason": TEXT}`` (the reason
    is optional) and return ``(mode, reason)``; a commissioning command is an error here
    (:func:`parse_request` takes both)."""
    kind, value, reason = parse_request(payload)
    if kind != "mode":
        raise CommandError('expected exactly {"mode": ...} and optionally "reason"')
    return value, reason


def parse_request(payload: bytes | None) -> tuple[str, str, str]:
    """Validate a ``cmd`` payload and return ``(kind, value, reason)``: ``("mode", mode,
    reason)`` for ``{"mode": "apss"|"cpss"|"off"}``, ``("commission", "on"|"off", reason)``
    for ``{"commission": "on"|"off"}``, each with an optional ``"reason"``.

    Raises
    ------
    CommandError
        Empty, longer than :data:`CMD_MAX_BYTES`, nested deeper than :data:`CMD_MAX_DEPTH`,
        not UTF-8, not JSON, duplicate keys, not exactly one of ``mode`` and ``commission``
        (plus ``reason``), an unknown value, or a reason that is not a single line of at
        most :data:`REASON_MAX_CHARS` characters; the message says which.
    """
    if not payload:
        raise CommandError('empty command; expected {"mode": "apss"|"cpss"|"off"}')
    if len(payload) > CMD_MAX_BYTES:
        raise CommandError(f"command is {len(payload)} bytes; at most {CMD_MAX_BYTES}")
    _check_depth(payload, CMD_MAX_DEPTH)
    try:
        text = payload.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise CommandError(f"command is not UTF-8: {exc}") from None
    try:
        obj = json.loads(text, object_pairs_hook=_no_duplicates, parse_constant=_no_constants)
    except CommandError:
        raise
    except ValueError as exc:
        raise CommandError(f"command is not JSON: {exc}") from None
    kinds = [k for k in ("mode", "commission") if isinstance(obj, dict) and k in obj]
    if len(kinds) != 1 or not set(obj) <= {kinds[0], "reason"}:
        raise CommandError(
            'expected exactly {"mode": ...} or {"commission": "on"|"off"}, and optionally "reason"'
        )
    kind = kinds[0]
    value = obj[kind]
    allowed = COMMAND_MODES if kind == "mode" else COMMISSION_VALUES
    if not isinstance(value, str) or value not in allowed:
        raise CommandError(f"{kind} must be one of {list(allowed)}, got {value!r}")
    reason = obj.get("reason", "")
    if not isinstance(reason, str):
        raise CommandError(f"reason must be text, got {type(reason).__name__}")
    if len(reason) > REASON_MAX_CHARS or any(c in reason for c in "\r\n\x00"):
        raise CommandError(f"reason must be one line of at most {REASON_MAX_CHARS} characters")
    return kind, value, reason


def utc_now() -> str:
    """The current UTC time, ISO 8601 with milliseconds and a ``Z``."""
    return datetime.now(UTC).isoformat(timespec="milliseconds").replace("+00:00", "Z")


class CommandRequest:
    """One operator command handed from zenoh's thread to the control loop.

    Parameters
    ----------
    mode:
        ``apss``, ``cpss`` or ``off`` (already validated); "" for a commissioning command.
    caller:
        Who sent it: the TLS certificate's name when known (see
        :meth:`firmware_py.telemetry.ZenohSink.caller_of`), else a description.
    reason:
        The operator's reason (``pss mode --reason``), "" when none was given.
    deadline_s:
        Time from now (monotonic clock) after which it must not be applied, s.
    commission:
        None for a mode command; True/False for ``{"commission": "on"|"off"}`` (the dither).

    The loop takes it with :meth:`claim` and, once the mode is set, calls :meth:`applied`
    (or :meth:`refused` when the controller's state forbids it); the replier calls
    :meth:`cancel` at the deadline. Both try the same non-blocking token,
    so exactly one of them wins; :attr:`outcome` and :attr:`done` tell the result.
    """

    def __init__(
        self,
        mode: str,
        *,
        caller: str = "local",
        deadline_s: float = COMMAND_WAIT_S,
        reason: str = "",
        commission: bool | None = None,
    ):
        self.mode = mode
        self.commission = commission
        self.caller = caller
        self.reason = reason
        self.received_utc = utc_now()
        self.deadline_ns = time.monotonic_ns() + round(deadline_s * 1e9)
        self.done = threading.Event()
        self.result: dict[str, Any] = {}
        self.outcome: str | None = None
        """None while pending; ``claimed``, then ``applied`` or ``refused``; or ``expired``."""
        self._token = threading.Lock()

    @property
    def finished(self) -> bool:
        """Taken by the loop or dropped: no longer pending."""
        return self._token.locked()

    def remaining_s(self) -> float:
        """Time left to the deadline, s (negative when past)."""
        return (self.deadline_ns - time.monotonic_ns()) / 1e9

    def claim(self) -> bool:
        """The loop takes the command; False when it is taken, dropped or past its deadline
        (then it is dropped here). Never blocks."""
        if not self._token.acquire(blocking=False):
            return False
        if time.monotonic_ns() >= self.deadline_ns:
            self._expire()
            return False
        self.outcome = "claimed"
        return True

    def cancel(self) -> bool:
        """Drop the command unless the loop took it first; True when dropped here."""
        if not self._token.acquire(blocking=False):
            return False
        self._expire()
        return True

    def _expire(self) -> None:
        self.outcome = "expired"
        self.result = {
            "ok": False,
            "error": "not applied before the query's deadline; dropped",
            "caller": self.caller,
        }
        self.done.set()

    @property
    def what(self) -> str:
        """``mode`` or ``commission``: the key of the command (and of its result)."""
        return "mode" if self.commission is None else "commission"

    @property
    def value(self) -> str:
        """The commanded value: the mode, or ``on``/``off`` for the dither."""
        if self.commission is None:
            return self.mode
        return "on" if self.commission else "off"

    def applied(self, previous: str, cycle: int, **extra: Any) -> dict[str, Any]:
        """Record that the loop applied the command at ``cycle``; log it and return the
        ``events`` payload (``event: command``, mode or commission, previous, caller, UTC,
        and ``extra``)."""
        utc = utc_now()
        self.result = {
            "ok": True,
            self.what: self.value,
            "previous": previous,
            "cycle": cycle,
            "caller": self.caller,
            "reason": self.reason,
            "utc": utc,
            **extra,
        }
        self.outcome = "applied"
        _LOG.info(
            "operator command from %s: %s %s -> %s (cycle %d, %s)%s",
            self.caller,
            self.what,
            previous,
            self.value,
            cycle,
            utc,
            f": {self.reason}" if self.reason else "",
        )
        self.done.set()
        return {"event": "command", **{k: v for k, v in self.result.items() if k != "ok"}}

    def refused(self, message: str, cycle: int) -> None:
        """Record that the loop took the command at ``cycle`` and refused it (the
        controller's state forbids it: ``message`` says why); logged, nothing changed."""
        self.result = {"ok": False, "error": message, "caller": self.caller, "cycle": cycle}
        self.outcome = "refused"
        _LOG.warning(
            "operator command from %s refused: %s %s: %s",
            self.caller,
            self.what,
            self.value,
            message,
        )
        self.done.set()


@dataclass
class CommandCounters:
    """What arrived on the ``cmd`` queryable (counted by the zenoh side)."""

    received: int = 0
    invalid: int = 0
    """Refused: too large, too deep, not JSON, unknown mode (:class:`CommandError`)."""
    busy: int = 0
    """Refused because another command was pending."""
    expired: int = 0
    """Accepted but not applied before the deadline: dropped."""
    refused: int = 0
    """Taken by the loop and refused (a commissioning dither asked for in ``apss`` mode)."""
    applied: int = 0

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


class CommandSlot:
    """At most one pending operator command between zenoh's threads and the loop.

    :meth:`submit` (zenoh side, any thread) refuses a command while another is pending;
    :meth:`take` (the loop, once per cycle) returns the pending command if it is still
    before its deadline. ``bool(slot)`` is a cheap "anything pending?" for the loop.
    """

    def __init__(self, persist: Callable[[dict[str, Any]], None] | None = None) -> None:
        self._lock = threading.Lock()  # zenoh threads only; the loop never takes it
        self._pending: CommandRequest | None = None
        self.counters = CommandCounters()
        self.persist = persist
        """Called by the replier thread with an applied command's result before it answers
        (the service writes its mode file); an exception is reported in the answer
        (``persisted: false``, ``persist_error``), the mode stays applied."""

    def __bool__(self) -> bool:
        req = self._pending
        return req is not None and not req.finished

    def submit(self, req: CommandRequest) -> bool:
        """Make ``req`` the pending command; False (counted busy) while another is pending."""
        with self._lock:
            cur = self._pending
            if cur is not None and not cur.finished:
                self.counters.busy += 1
                return False
            self._pending = req
            return True

    def take(self) -> CommandRequest | None:
        """The pending command, claimed for the loop, or None. Never blocks."""
        req = self._pending
        if req is None or not req.claim():
            return None
        return req

    def cancel_pending(self) -> None:
        """Drop the pending command (the service is stopping)."""
        req = self._pending
        if req is not None:
            req.cancel()

    def count(self, name: str) -> None:
        """Add one to counter ``name`` (thread-safe among the zenoh threads)."""
        with self._lock:
            setattr(self.counters, name, getattr(self.counters, name) + 1)

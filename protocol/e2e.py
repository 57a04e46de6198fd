"""AUTOSAR E2E Profile 2 sequence handling: sender counter, receiver check and state machine.

Pure logic: no I/O, no clock. The CRC itself is computed and checked by
:mod:`protocol.codec`; this module judges the sequence of alive counters it reports.

Per reception cycle the receiver calls :meth:`E2EReceiver.update` once per frame that passed
the codec's checks (with its counter), once per frame that failed them (``crc_valid=False``:
:class:`~protocol.errors.E2ECrcError`, and also length or range errors, so that they count as
errors in the window), and once per period in which nothing arrived (``counter=None``). The
per-frame verdict (:class:`E2EStatus`) feeds a sliding window that drives :class:`E2EState`.

Why Profile 2: cantools ships its CRC (``cantools.autosar.end_to_end``), so the codec needs no
CRC code of its own and the tests check that helper against the CRC-8H2F definition; its
per-counter list of 16 Data IDs (in ``pss.dbc``) makes a frame replayed under another unit's
or frame's ID fail the CRC; and CRC and counter fit in the first 12 bits of an 8-byte frame.
Profile 1 would need its own CRC code (SAE J1850) and Data ID mode settings, and loses one
counter value (0..14).

Notes
-----
Counter check (the AUTOSAR ``E2E_P02Check`` decision on ``DeltaCounter``), with
``Δ = (received − last) mod 16``:

* ``Δ = 0`` → REPEATED; ``Δ = 1`` → OK; ``2 ≤ Δ ≤ max_delta_counter`` → OKSOMELOST
  (``Δ − 1`` frames lost); larger → WRONGSEQUENCE.
* Every CRC-valid frame becomes the new reference, so the check resynchronises on the frame
  after a jump. The reference starts at 15, so a sender that starts at 0 gives OK at once.
  This project's choice: the P02 INITIAL and SYNC statuses are not used, since the state
  machine's INIT window already covers start-up and resynchronisation.

Two senders (this project's addition; AUTOSAR has no such check): one sender's counters
follow one another, so a frame whose counter does not follow the previous frame but follows
(or repeats) one of the frames before it means a second sequence is interleaved with the
first; so does a REPEATED counter with a different payload. Each such frame is a *sequence
conflict*. ``conflict_limit`` conflicts within the last ``conflict_window`` frames put the
receiver into conflict: the state is forced to INVALID and no frame is usable until a whole
window passes without one. Below the limit, a frame that skips counters (OKSOMELOST) is not
usable while a conflict is in the window: that is what a second sender's frame looks like,
so at most its first frame, before any conflict, is ever used. A single sender produces a
conflict only by losing 13 or more frames in a row and then aliasing, at most one per gap:
over 20000 frames, none up to 35 % random loss, 0-2 entries at 50 %
(``tests/protocol/test_e2e_two_senders.py``).

State machine (``E2E_SMCheck``, with one window size for all states as in AUTOSAR R4.2; later
releases allow one per state): OK and OKSOMELOST count as *ok*, WRONGCRC as *error*;
REPEATED, WRONGSEQUENCE and NONEWDATA count as neither, as in AUTOSAR. With ``ok`` and
``err`` counted over the last ``window_size`` verdicts:

* NODATA → INIT on the first verdict that is not WRONGCRC or NONEWDATA (that verdict is not
  entered into the window);
* INIT → VALID when ``err ≤ max_error_init`` and ``ok ≥ min_ok_init``; INIT → INVALID when
  ``err > max_error_init``;
* VALID → INVALID when ``err > max_error_valid`` or ``ok < min_ok_valid``;
* INVALID → VALID when ``err ≤ max_error_invalid`` and ``ok ≥ min_ok_invalid``.

Examples
--------
>>> rx = E2EReceiver()
>>> [rx.update(c).state.name for c in (0, 1, 2)]
['INIT', 'INIT', 'VALID']
>>> rx.update(None).status.name, rx.update(4).status.name
('NONEWDATA', 'OKSOMELOST')
"""

from __future__ import annotations

import enum
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field, fields

from protocol.errors import ConfigError

__all__ = [
    "COUNTER_MODULUS",
    "E2ECheck",
    "E2ECheckConfig",
    "E2EReceiver",
    "E2EResult",
    "E2EState",
    "E2EStateMachine",
    "E2EStatus",
    "E2EWindowConfig",
    "SequenceCounter",
    "config_from_mapping",
]

COUNTER_MODULUS = 16
"""Profile 2 alive counters run 0..15."""

CONFLICT_LOOKBACK = 3
"""Frames remembered by the sequence-conflict check (the last one and two before it)."""


class E2EStatus(enum.Enum):
    """Verdict on one reception (AUTOSAR ``E2E_P02CheckStatusType``, without INITIAL/SYNC)."""

    OK = "ok"
    REPEATED = "repeated"
    OKSOMELOST = "oksomelost"
    WRONGSEQUENCE = "wrongsequence"
    WRONGCRC = "wrongcrc"
    NONEWDATA = "nonewdata"

    @property
    def is_ok(self) -> bool:
        """Counts as *ok* in the window (OK, OKSOMELOST): the data may be used."""
        return self in (E2EStatus.OK, E2EStatus.OKSOMELOST)

    @property
    def is_error(self) -> bool:
        """Counts as *error* in the window (WRONGCRC)."""
        return self is E2EStatus.WRONGCRC


class E2EState(enum.Enum):
    """Communication state from the window of verdicts (AUTOSAR ``E2E_SMStateType``)."""

    NODATA = "nodata"
    INIT = "init"
    VALID = "valid"
    INVALID = "invalid"


def _require_int(name: str, value: object, lo: int, hi: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ConfigError(name, f"must be an integer, got {value!r}")
    if not lo <= value <= hi:
        raise ConfigError(name, f"must be in {lo}..{hi}, got {value}")


@dataclass(frozen=True, slots=True)
class E2ECheckConfig:
    """Receiver counter check.

    Parameters
    ----------
    max_delta_counter:
        Largest counter step still accepted (OKSOMELOST for steps above 1), 1..15. The
        default 3 accepts up to two lost frames in a row.
    conflict_window:
        Frames over which sequence conflicts (two interleaved senders) are counted, 2..1024;
        the conflict also lasts until this many frames in a row are free of them.
    conflict_limit:
        Sequence conflicts within the window that mean two senders, 1..``conflict_window``;
        0 switches the check off.
    """

    max_delta_counter: int = 3
    conflict_window: int = 32
    conflict_limit: int = 2

    def __post_init__(self) -> None:
        _require_int("max_delta_counter", self.max_delta_counter, 1, COUNTER_MODULUS - 1)
        _require_int("conflict_window", self.conflict_window, 2, 1024)
        _require_int("conflict_limit", self.conflict_limit, 0, self.conflict_window)


@dataclass(frozen=True, slots=True)
class E2EWindowConfig:
    """Thresholds of the E2E state machine, in verdicts within the window.

    Defaults suit a 20 Hz measurement: four missing periods, or two CRC errors within four,
    make a VALID link INVALID; recovery needs three ok verdicts and no error in the window.

    Parameters
    ----------
    window_size:
        Number of most recent verdicts counted, 1..64.
    min_ok_init, max_error_init:
        INIT → VALID needs at least ``min_ok_init`` ok and at most ``max_error_init`` errors.
    min_ok_valid, max_error_valid:
        VALID stays VALID while ok ≥ ``min_ok_valid`` and errors ≤ ``max_error_valid``.
    min_ok_invalid, max_error_invalid:
        INVALID → VALID needs ok ≥ ``min_ok_invalid`` and errors ≤ ``max_error_invalid``.
    """

    window_size: int = 4
    min_ok_init: int = 2
    max_error_init: int = 1
    min_ok_valid: int = 1
    max_error_valid: int = 1
    min_ok_invalid: int = 3
    max_error_invalid: int = 0

    def __post_init__(self) -> None:
        _require_int("window_size", self.window_size, 1, 64)
        for f in fields(self):
            if f.name.startswith("min_ok_"):
                _require_int(f.name, getattr(self, f.name), 1, self.window_size)
            elif f.name.startswith("max_error_"):
                _require_int(f.name, getattr(self, f.name), 0, self.window_size - 1)


def config_from_mapping(
    data: Mapping[str, object], *, prefix: str = "e2e"
) -> tuple[E2ECheckConfig, E2EWindowConfig]:
    """Build both configs from one YAML mapping; errors name ``<prefix>.<field>``.

    Parameters
    ----------
    data:
        Keys are the field names of :class:`E2ECheckConfig` and :class:`E2EWindowConfig`;
        missing keys take the defaults.
    prefix:
        Dotted path of ``data`` in the configuration file.
    """
    known = {f.name for f in fields(E2ECheckConfig)} | {f.name for f in fields(E2EWindowConfig)}
    for key in data:
        if key not in known:
            raise ConfigError(f"{prefix}.{key}", f"unknown field; expected one of {sorted(known)}")
    check_keys = {f.name for f in fields(E2ECheckConfig)}
    try:
        check = E2ECheckConfig(**{k: v for k, v in data.items() if k in check_keys})  # type: ignore[arg-type]
        window = E2EWindowConfig(**{k: v for k, v in data.items() if k not in check_keys})  # type: ignore[arg-type]
    except ConfigError as exc:
        raise ConfigError(f"{prefix}.{exc.field}", exc.message) from None
    return check, window


class SequenceCounter:
    """Sender-side alive counter: 0, 1, …, 15, 0, …

    Parameters
    ----------
    start:
        First value returned by :meth:`next`, 0..15.
    """

    def __init__(self, start: int = 0) -> None:
        _require_int("start", start, 0, COUNTER_MODULUS - 1)
        self._next = start

    def next(self) -> int:
        """The counter for the frame about to be sent; advances by one."""
        value = self._next
        self._next = (value + 1) % COUNTER_MODULUS
        return value

    def peek(self) -> int:
        """The value the next call to :meth:`next` returns."""
        return self._next


class E2ECheck:
    """Receiver-side Profile 2 counter check, one verdict per reception.

    Parameters
    ----------
    config:
        Counter check settings.
    """

    def __init__(self, config: E2ECheckConfig | None = None) -> None:
        self.config = config if config is not None else E2ECheckConfig()
        self.last_counter = COUNTER_MODULUS - 1
        self._history: deque[tuple[int, bytes | None]] = deque(maxlen=CONFLICT_LOOKBACK)
        self.conflict = False
        """Whether the last :meth:`check` found a sequence conflict (see the module notes)."""

    def reset(self) -> None:
        """Forget the reference counter (as after start-up)."""
        self.last_counter = COUNTER_MODULUS - 1
        self._history.clear()
        self.conflict = False

    def check(
        self, counter: int | None, *, crc_valid: bool = True, payload: bytes | None = None
    ) -> E2EStatus:
        """Judge one reception.

        Parameters
        ----------
        counter:
            Alive counter of a received frame, 0..15, or ``None`` when no new frame arrived.
        crc_valid:
            ``False`` when a frame arrived but failed the CRC or another integrity check
            (length, range); ``counter`` is then ignored and may be ``None``.
        payload:
            The frame's bytes, to tell a duplicate (same bytes) from a second sender's frame
            with the same counter; ``None``: a REPEATED counter is never a conflict.

        Returns
        -------
        E2EStatus
            The verdict; :attr:`conflict` says whether the frame was a sequence conflict.
        """
        self.conflict = False
        if not crc_valid:
            return E2EStatus.WRONGCRC
        if counter is None:
            return E2EStatus.NONEWDATA
        if isinstance(counter, bool) or not 0 <= counter < COUNTER_MODULUS:
            raise ValueError(f"alive counter must be 0..15, got {counter!r}")
        delta = (counter - self.last_counter) % COUNTER_MODULUS
        self.last_counter = counter
        history = self._history
        max_delta = self.config.max_delta_counter
        if delta == 0:
            status = E2EStatus.REPEATED
            if payload is not None and history and history[-1][1] not in (None, payload):
                self.conflict = True
        elif delta == 1:
            status = E2EStatus.OK
        elif delta <= max_delta:
            status = E2EStatus.OKSOMELOST
        else:
            status = E2EStatus.WRONGSEQUENCE
            # Back to an older sequence: it follows (or repeats) a frame before the last one.
            for older, _ in list(history)[:-1]:
                if 1 <= (counter - older) % COUNTER_MODULUS <= max_delta:
                    self.conflict = True
                    break
        if not (status is E2EStatus.REPEATED and history and history[-1][1] == payload):
            history.append((counter, payload))  # a byte-identical duplicate is not a new frame
        return status


class E2EStateMachine:
    """AUTOSAR E2E state machine over a sliding window of verdicts.

    Parameters
    ----------
    config:
        Window size and thresholds.
    """

    def __init__(self, config: E2EWindowConfig | None = None) -> None:
        self.config = config if config is not None else E2EWindowConfig()
        self._window: deque[E2EStatus] = deque(maxlen=self.config.window_size)
        self.state = E2EState.NODATA

    def reset(self) -> None:
        """Back to NODATA with an empty window."""
        self._window.clear()
        self.state = E2EState.NODATA

    @property
    def ok_count(self) -> int:
        """Ok verdicts (OK, OKSOMELOST) in the window."""
        return sum(1 for s in self._window if s.is_ok)

    @property
    def error_count(self) -> int:
        """Error verdicts (WRONGCRC) in the window."""
        return sum(1 for s in self._window if s.is_error)

    def force_invalid(self) -> None:
        """INVALID now, with an empty window: VALID again only after ``min_ok_invalid`` ok."""
        self._window.clear()
        self.state = E2EState.INVALID

    def update(self, status: E2EStatus) -> E2EState:
        """Enter one verdict and return the new state."""
        cfg = self.config
        if self.state is E2EState.NODATA:
            if status not in (E2EStatus.WRONGCRC, E2EStatus.NONEWDATA):
                self.state = E2EState.INIT
            return self.state
        self._window.append(status)
        ok, err = self.ok_count, self.error_count
        if self.state is E2EState.INIT:
            if err <= cfg.max_error_init and ok >= cfg.min_ok_init:
                self.state = E2EState.VALID
            elif err > cfg.max_error_init:
                self.state = E2EState.INVALID
        elif self.state is E2EState.VALID:
            if err > cfg.max_error_valid or ok < cfg.min_ok_valid:
                self.state = E2EState.INVALID
        elif err <= cfg.max_error_invalid and ok >= cfg.min_ok_invalid:
            self.state = E2EState.VALID
        return self.state


@dataclass(frozen=True, slots=True)
class E2EResult:
    """Outcome of one :meth:`E2EReceiver.update`.

    Parameters
    ----------
    status:
        Verdict on this reception.
    state:
        Communication state after it.
    """

    status: E2EStatus
    state: E2EState
    conflict: bool = False
    """The receiver is in sequence conflict (two interleaved senders): nothing is usable."""
    suspect: bool = False
    """An OKSOMELOST frame while a sequence conflict is in the window: not used (a second
    sender's frames look like frames after a loss)."""

    @property
    def usable(self) -> bool:
        """The frame's data may be used: verdict ok, state VALID, no sequence conflict."""
        return (
            self.status.is_ok
            and self.state is E2EState.VALID
            and not self.conflict
            and not self.suspect
        )


@dataclass(eq=False)
class E2EReceiver:
    """Counter check and state machine for one received frame stream.

    Parameters
    ----------
    check_config:
        Counter check settings.
    window_config:
        State machine settings.
    """

    check_config: E2ECheckConfig = field(default_factory=E2ECheckConfig)
    window_config: E2EWindowConfig = field(default_factory=E2EWindowConfig)

    def __post_init__(self) -> None:
        self._check = E2ECheck(self.check_config)
        self._machine = E2EStateMachine(self.window_config)
        self._conflicts: deque[bool] = deque(maxlen=self.check_config.conflict_window)
        self.in_conflict = False
        """Two interleaved senders were detected and the window is not yet free of them."""
        self.conflict_frames = 0
        """Frames found to be sequence conflicts since start."""
        self.conflict_entries = 0
        """Times the receiver went into sequence conflict."""

    @property
    def state(self) -> E2EState:
        """Current communication state (INVALID while :attr:`in_conflict`)."""
        return self._machine.state

    def update(
        self, counter: int | None, *, crc_valid: bool = True, payload: bytes | None = None
    ) -> E2EResult:
        """Judge one reception and advance the state machine; see :meth:`E2ECheck.check`."""
        status = self._check.check(counter, crc_valid=crc_valid, payload=payload)
        limit = self.check_config.conflict_limit
        if limit and counter is not None and crc_valid:
            hit = self._check.conflict
            self._conflicts.append(hit)
            self.conflict_frames += hit
            n = sum(self._conflicts)
            if not self.in_conflict and n >= limit:
                self.in_conflict = True
                self.conflict_entries += 1
            elif self.in_conflict and n == 0 and len(self._conflicts) == self._conflicts.maxlen:
                self.in_conflict = False
        if self.in_conflict:
            self._machine.force_invalid()
            return E2EResult(status, E2EState.INVALID, True)
        suspect = status is E2EStatus.OKSOMELOST and any(self._conflicts)
        return E2EResult(status, self._machine.update(status), suspect=suspect)

    def reset(self) -> None:
        """Back to start-up: reference counter 15, state NODATA, no conflict."""
        self._check.reset()
        self._machine.reset()
        self._conflicts.clear()
        self.in_conflict = False

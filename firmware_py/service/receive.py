"""The loop's receive path: drain the bus without blocking, check every frame, keep the newest.

Per tick the loop calls :meth:`InputReceiver.drain` (``bus.recv(timeout=0)`` until it returns
``None`` or the time budget is spent), then :meth:`InputReceiver.end_tick`, which returns the
newest usable PSS_INPUT sample of this tick or ``None``. Each frame is stamped with the
monotonic clock when it is read and, on SocketCAN, also with when it entered the socket's
queue: the kernel's receive timestamp, which is wall-clock time, mapped to the monotonic
clock through the offset measured at the drain, and not used across a step of the wall
clock (:mod:`firmware_py.service.kernel_rx`; ``rx_clock_steps``). The sample's age is taken
from that arrival where the bus gives it, else from the read. The kernel's count of frames
it dropped because the queue was full is read once per drain (``rx_queue_drops``). Frames
are judged in this order:

1. error frame → counted (bus-off separately), otherwise ignored;
2. :meth:`protocol.codec.PssCodec.decode` with this unit: unknown, other-unit, length, CRC
   and range errors are counted by kind; length, CRC and range errors of this unit's
   PSS_INPUT also enter the E2E window as errors (``crc_valid=False``);
3. a good AVR_PSS_CMD of this unit that this service did not send (its bytes are not those
   of a recent command of ours, or it arrived as received rather than as our own echo) is a
   *foreign command*: a second controller or anyone else commands this unit's AVR; counted
   and reported to the loop, which goes to FAILSAFE. A PSS_STATUS of this unit is counted as
   unexpected;
4. a good PSS_INPUT enters the E2E counter check with its bytes (two interleaved senders are
   a sequence conflict: state INVALID, nothing usable, see :mod:`protocol.e2e`); its
   ``cmd_echo`` goes to the loop-delay monitor (:mod:`firmware_py.service.loopdelay`); it
   becomes this tick's candidate when the verdict is OK or OKSOMELOST and the E2E state is
   VALID.

A tick without any frame of the PSS_INPUT stream enters NONEWDATA (a timeout). The candidate
is returned only when the E2E state is still VALID at the end of the tick and the sample is
younger than the age limit when it is used (from its kernel arrival where there is one: a
sample that waited in the queue, behind a burst or a late tick, is as old as it is). After a
stall the loop drops the backlog
unjudged (:meth:`InputReceiver.discard`): those frames waited in the queue while the process
did not run, so their read time says nothing about their age.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import can

from firmware_py.errors import ProtocolError
from firmware_py.service.counters import ServiceCounters
from firmware_py.service.kernel_rx import AgeStats, KernelRx
from firmware_py.service.loopdelay import EchoFrame
from protocol.codec import PssCodec, default_codec
from protocol.e2e import (
    E2ECheckConfig,
    E2EReceiver,
    E2EResult,
    E2EState,
    E2EStatus,
    E2EWindowConfig,
)
from protocol.errors import (
    E2ECrcError,
    FrameLengthError,
    SignalRangeError,
    UnitMismatchError,
    UnknownFrameError,
)
from protocol.frames import AvrPssCmd, FrameKind, PssInput

__all__ = ["BUS_OFF_CLASS", "InputReceiver", "Sample"]

_LOG = logging.getLogger("firmware_py.service.receive")

BUS_OFF_CLASS = 0x40
"""SocketCAN error class bit ``CAN_ERR_BUSOFF`` in an error frame's ID."""


@dataclass(frozen=True, slots=True)
class Sample:
    """One usable measurement.

    Parameters
    ----------
    value:
        Decoded PSS_INPUT (ΔP, Δω, V_t in pu; NaN where the plant sent INVALID).
    counter:
        Its E2E alive counter.
    rx_ns:
        Monotonic time at which the service read it, ns.
    arrival_ns:
        Monotonic time at which it entered the socket's receive queue (the kernel's receive
        timestamp, on SocketCAN), ns; ``rx_ns`` where the bus does not say.
    kernel:
        ``arrival_ns`` is the kernel's.
    """

    value: PssInput
    counter: int
    rx_ns: int
    arrival_ns: int = -1
    kernel: bool = False

    def __post_init__(self) -> None:
        if self.arrival_ns < 0:
            object.__setattr__(self, "arrival_ns", self.rx_ns)


class InputReceiver:
    """Receive-side checks for one unit's PSS_INPUT stream.

    Parameters
    ----------
    unit:
        Generator unit served, 1..15.
    counters:
        Where events are counted.
    clock_ns:
        Monotonic clock, ns (the loop's clock).
    age_limit_ns:
        Oldest usable sample at the time of use, ns.
    codec:
        Frame codec; the packaged ``pss.dbc`` by default.
    check_config, window_config:
        E2E counter check and state machine settings.
    kernel_rx:
        Kernel receive timestamps and drop counts (:class:`~firmware_py.service.kernel_rx.
        KernelRx`); one on ``clock_ns`` and CLOCK_REALTIME by default, used where the bus is
        SocketCAN.
    """

    def __init__(
        self,
        unit: int,
        counters: ServiceCounters,
        clock_ns: Callable[[], int],
        age_limit_ns: int,
        *,
        codec: PssCodec | None = None,
        check_config: E2ECheckConfig | None = None,
        window_config: E2EWindowConfig | None = None,
        kernel_rx: KernelRx | None = None,
    ) -> None:
        self.unit = unit
        self.counters = counters
        self.codec = codec if codec is not None else default_codec()
        self._input_id = self.codec.database.spec(FrameKind.PSS_INPUT, unit).frame_id
        self.e2e = E2EReceiver(
            check_config if check_config is not None else E2ECheckConfig(),
            window_config if window_config is not None else E2EWindowConfig(),
        )
        self._clock_ns = clock_ns
        self.age_limit_ns = int(age_limit_ns)
        self._candidate: Sample | None = None
        self._stream_seen = False
        self._rx_error_logged = False
        self.last_status: E2EStatus | None = None
        self.emptied = True
        """The last :meth:`drain` read until the queue was empty (not cut by its budget)."""
        self.echoes: list[EchoFrame] = []
        """This tick's CRC-valid PSS_INPUT frames for the loop-delay monitor (the loop
        takes and clears them)."""
        self.foreign_commands = 0
        """Foreign AVR_PSS_CMD frames of this unit read in this tick (the loop clears it)."""
        self._own: dict[int, bytes] = {}
        self._conflict_entries = 0
        self.kernel_rx = kernel_rx if kernel_rx is not None else KernelRx(clock_ns)
        self.ages = AgeStats()
        """Ages of the samples used, at use (from the kernel arrival where there is one)."""

    @property
    def state(self) -> E2EState:
        """E2E state of the PSS_INPUT stream (INVALID during a sequence conflict)."""
        return self.e2e.state

    @property
    def in_conflict(self) -> bool:
        """Two interleaved PSS_INPUT senders for this unit (see :mod:`protocol.e2e`)."""
        return self.e2e.in_conflict

    def note_sent(self, msg: can.Message) -> None:
        """Remember the bytes of a command this service sent, so that its own frame coming
        back (``receive_own_messages``) is not taken for another sender's."""
        if msg.data:
            self._own[msg.data[1] & 0x0F] = bytes(msg.data)

    def drain(self, bus: can.BusABC, budget_end_ns: int) -> int:
        """Read every waiting frame without blocking, until none is left or the budget ends.

        Returns the number of frames read. A bus error ends the drain for this tick and is
        counted (logged once).
        """
        n = 0
        clock = self._clock_ns
        self.emptied = False
        krx = self.kernel_rx
        self._begin(bus)
        while True:
            try:
                msg = bus.recv(timeout=0)
            except (can.CanError, OSError, ValueError) as exc:
                self.counters.rx_bus_errors += 1
                if not self._rx_error_logged:
                    self._rx_error_logged = True
                    _LOG.warning("bus receive failed: %s (further failures only counted)", exc)
                break
            if msg is None:
                self.emptied = True
                break
            n += 1
            now = clock()
            self.accept(msg, now, krx.arrival_ns(msg, now) if krx.stamping else None)
            if now >= budget_end_ns:
                self.counters.rx_budget_exhausted += 1
                break
        return n

    def discard(self, bus: can.BusABC, budget_end_ns: int) -> int:
        """Read and drop, unjudged, every waiting frame until none is left or the budget ends
        (the backlog after a stall: faster than :meth:`drain`, nothing of it is used).

        Returns the number of frames dropped; :attr:`emptied` says whether the queue was
        emptied. The E2E counter check resynchronises on the first frame read afterwards.
        """
        n = 0
        clock = self._clock_ns
        self.emptied = False
        self._begin(bus)
        while True:
            try:
                msg = bus.recv(timeout=0)
            except (can.CanError, OSError, ValueError):
                self.counters.rx_bus_errors += 1
                break
            if msg is None:
                self.emptied = True
                break
            n += 1
            if clock() >= budget_end_ns:
                break
        self.counters.rx_frames += n
        return n

    def _begin(self, bus: can.BusABC) -> None:
        krx = self.kernel_rx
        steps = krx.clock_steps
        self.counters.rx_queue_drops += krx.begin(bus)
        self.counters.rx_clock_steps += krx.clock_steps - steps

    def accept(self, msg: can.Message, rx_ns: int, arrival_ns: int | None = None) -> None:
        """Judge one received frame (see the module docstring); never raises for bad input.

        ``rx_ns`` is when it was read, ``arrival_ns`` when it entered the socket's queue
        (monotonic ns; None where the bus does not say)."""
        c = self.counters
        c.rx_frames += 1
        if msg.is_error_frame:
            c.error_frames += 1
            if int(msg.arbitration_id) & BUS_OFF_CLASS:
                c.bus_off += 1
            return
        try:
            frame = self.codec.decode(msg, unit=self.unit)
        except UnitMismatchError:
            c.other_unit_frames += 1
            return
        except UnknownFrameError:
            c.unknown_frames += 1
            return
        except FrameLengthError:
            c.length_errors += 1
            self._stream_error(msg)
            return
        except E2ECrcError:
            c.crc_errors += 1
            self._stream_error(msg)
            return
        except SignalRangeError:
            c.range_errors += 1
            self._stream_error(msg)
            return
        except ProtocolError:
            c.protocol_errors += 1
            self._stream_error(msg)
            return
        if isinstance(frame.value, AvrPssCmd):
            if not msg.is_rx and self._own.get(frame.counter) == bytes(msg.data):
                c.own_echoes += 1  # our own frame back (receive_own_messages)
            else:
                c.foreign_commands += 1
                self.foreign_commands += 1
            return
        if frame.kind is not FrameKind.PSS_INPUT or not isinstance(frame.value, PssInput):
            c.unexpected_frames += 1
            return
        self._stream_seen = True
        res = self._update(frame.counter, True, bytes(msg.data))
        status = res.status
        if res.conflict:
            c.input_conflict_frames += 1
        else:
            self.echoes.append(EchoFrame(frame.value.cmd_echo, status is E2EStatus.OK, rx_ns))
        if status is E2EStatus.REPEATED:
            c.e2e_repeated += 1
        elif status is E2EStatus.OKSOMELOST:
            c.e2e_oksomelost += 1
        elif status is E2EStatus.WRONGSEQUENCE:
            c.e2e_wrongsequence += 1
        if res.usable:
            c.rx_samples += 1
            if arrival_ns is None:
                self._candidate = Sample(frame.value, frame.counter, rx_ns)
            else:
                self._candidate = Sample(frame.value, frame.counter, rx_ns, arrival_ns, True)

    def _stream_error(self, msg: can.Message) -> None:
        if int(msg.arbitration_id) == self._input_id and not msg.is_extended_id:
            self._stream_seen = True
            self._update(None, False)

    def _update(
        self, counter: int | None, crc_valid: bool, payload: bytes | None = None
    ) -> E2EResult:
        e2e = self.e2e
        before = e2e.state
        res = e2e.update(counter, crc_valid=crc_valid, payload=payload)
        self.last_status = res.status
        if res.state is E2EState.INVALID and before is not E2EState.INVALID:
            self.counters.e2e_invalid_entries += 1
        if e2e.conflict_entries != self._conflict_entries:
            self._conflict_entries = e2e.conflict_entries
            self.counters.input_conflicts += 1
            _LOG.warning(
                "unit %d: two interleaved PSS_INPUT streams (sequence conflict); input "
                "INVALID until a window of %d frames is free of them",
                self.unit,
                e2e.check_config.conflict_window,
            )
        return res

    def end_tick(self, now_ns: int) -> Sample | None:
        """Close the tick: NONEWDATA if the stream was silent; the usable sample or None.

        The age limit applies from the sample's kernel arrival when this tick's stamps stand
        (no wall-clock step while it was judged), else from its read time."""
        krx = self.kernel_rx
        steps = krx.clock_steps
        stamps_stand = krx.settle(self.emptied)
        self.counters.rx_clock_steps += krx.clock_steps - steps
        if not self._stream_seen:
            self.counters.timeouts += 1
            self._update(None, True)
        sample, self._candidate, self._stream_seen = self._candidate, None, False
        if sample is None:
            return None
        if self.e2e.state is not E2EState.VALID:
            return None
        kernel = sample.kernel and stamps_stand
        age = now_ns - (sample.arrival_ns if kernel else sample.rx_ns)
        if age > self.age_limit_ns:
            self.counters.stale_samples += 1
            return None
        self.ages.record(age, kernel)
        return sample

"""E2E Profile 2 verdicts and states for frame streams carried by real SocketCAN."""

from __future__ import annotations

import can
import pytest

from protocol.bus import unit_filters
from protocol.codec import PssCodec
from protocol.e2e import E2EReceiver, E2EResult, E2EState, E2EStatus, SequenceCounter
from protocol.errors import E2ECrcError, ProtocolError
from protocol.faults import FaultConfig, FaultInjectingBus
from protocol.frames import FrameKind, PssInput
from tests.vcan.conftest import VcanFactory
from tests.vcan.support import QUIET_S, recv_n

pytestmark = pytest.mark.vcan

S = E2EStatus
UNIT = 1


def _judge(receiver: E2EReceiver, codec: PssCodec, msg: can.Message) -> E2EResult:
    """The receive path of the controller: decode, then one E2E update per frame."""
    try:
        frame = codec.decode_as(msg, PssInput, unit=UNIT)
    except ProtocolError:
        return receiver.update(None, crc_valid=False)
    return receiver.update(frame.counter)


def test_lost_repeated_corrupted_blackout_and_crc_burst(vcan: VcanFactory, codec: PssCodec) -> None:
    plant = vcan()
    pss = vcan(filters=unit_filters(UNIT, [FrameKind.PSS_INPUT]))
    receiver = E2EReceiver()
    counter = SequenceCounter()

    def frame(k: int) -> can.Message:
        return codec.encode(PssInput(0.001 * k, 0.0, 1.0), unit=UNIT, counter=counter.next())

    # phase 1: twelve samples; #5 lost, #8 corrupted, #10 sent twice
    on_wire: list[can.Message] = []
    for k in range(12):
        msg = frame(k)
        if k == 5:
            continue
        if k == 8:
            msg.data[3] ^= 0x01
        on_wire.append(msg)
        if k == 10:
            on_wire.append(msg)
    for msg in on_wire:
        plant.send(msg)
    results = [_judge(receiver, codec, m) for m in recv_n(pss, len(on_wire))]
    assert [r.status for r in results] == [S.OK] * 5 + [
        S.OKSOMELOST,
        S.OK,
        S.WRONGCRC,
        S.OKSOMELOST,
        S.OK,
        S.REPEATED,
        S.OK,
    ]
    assert results[0].state is E2EState.INIT and results[2].state is E2EState.VALID
    assert all(r.state is E2EState.VALID for r in results[2:])
    with pytest.raises(E2ECrcError):
        codec.decode(on_wire[7])

    # phase 2: blackout; a period with nothing on the bus is NONEWDATA, four of them INVALID
    states = []
    for _ in range(4):
        assert pss.recv(timeout=QUIET_S) is None
        result = receiver.update(None)
        assert result.status is S.NONEWDATA
        states.append(result.state)
    assert states == [E2EState.VALID] * 3 + [E2EState.INVALID]

    # phase 3: a burst of two bad CRCs, then good frames; VALID again after the window clears
    burst = [frame(12), frame(13)]
    for msg in burst:
        msg.data[0] ^= 0xFF
    good = [frame(14 + k) for k in range(4)]  # counters 14, 15, 0, 1
    for msg in [*burst, *good]:
        plant.send(msg)
    results = [_judge(receiver, codec, m) for m in recv_n(pss, len(burst) + len(good))]
    assert [r.status for r in results] == [S.WRONGCRC, S.WRONGCRC, S.OKSOMELOST, S.OK, S.OK, S.OK]
    assert [r.state for r in results] == [E2EState.INVALID] * 5 + [E2EState.VALID]
    assert results[-1].usable and not any(r.usable for r in results[:-1])


def test_random_loss_through_the_fault_injector(vcan: VcanFactory, codec: PssCodec) -> None:
    """20 % loss on real SocketCAN: every lost frame is accounted for by the counter jumps."""
    inner = vcan()
    plant = FaultInjectingBus(inner, FaultConfig(drop=0.2), direction="send", seed=4)
    pss = vcan(filters=unit_filters(UNIT, [FrameKind.PSS_INPUT]))
    counter = SequenceCounter()
    n = 60
    for k in range(n):
        plant.send(codec.encode(PssInput(0.001 * k, 0.0, 1.0), unit=UNIT, counter=counter.next()))
    delivered = n - plant.stats.dropped
    assert 0 < plant.stats.dropped < n // 2
    frames = [codec.decode_as(m, PssInput, unit=UNIT) for m in recv_n(pss, delivered)]
    assert pss.recv(timeout=QUIET_S) is None
    last, lost = 15, 0
    receiver = E2EReceiver()
    verdicts = []
    for f in frames:
        lost += (f.counter - last) % 16 - 1
        last = f.counter
        verdicts.append(receiver.update(f.counter).status)
    assert lost + (n - 1 - last) % 16 == plant.stats.dropped  # trailing losses included
    assert S.OKSOMELOST in verdicts and S.WRONGCRC not in verdicts
    plant.shutdown()  # owns_inner: closes the socket too

"""The fault-injecting bus wrapper: drop, duplicate, corrupt CRC, delay; seeded and counted."""

from __future__ import annotations

from collections.abc import Callable

import can
import pytest

from firmware_py.errors import ConfigError
from protocol.codec import PssCodec
from protocol.errors import E2ECrcError
from protocol.faults import FaultConfig, FaultInjectingBus
from protocol.frames import PssInput


class FakeClock:
    """Monotonic nanoseconds under the test's control."""

    def __init__(self) -> None:
        self.now = 0

    def __call__(self) -> int:
        return self.now


def _frames(codec: PssCodec, n: int) -> list[can.Message]:
    return [codec.encode(PssInput(0.0, 0.0, 1.0), unit=1, counter=k % 16) for k in range(n)]


def _drain(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (msg := bus.recv(timeout=0)) is not None:
        out.append(msg)
    return out


def _pattern(codec: PssCodec, make: Callable[..., can.BusABC], seed: int) -> list[int]:
    faulty = FaultInjectingBus(make(), FaultConfig(drop=0.3), direction="send", seed=seed)
    peer = make()
    for i, msg in enumerate(_frames(codec, 50)):
        msg.arbitration_id = 0x101
        msg.data[2] = i
        faulty.send(msg)
    got = [m.data[2] for m in _drain(peer)]
    faulty.shutdown()
    return got


def test_drop_fraction_is_close_and_seeded(
    codec: PssCodec, virtual_bus: Callable[..., can.BusABC]
) -> None:
    faulty = FaultInjectingBus(virtual_bus(), FaultConfig(drop=0.2), direction="send", seed=7)
    peer = virtual_bus()
    for msg in _frames(codec, 1000):
        faulty.send(msg)
    received = len(_drain(peer))
    # binomial(1000, 0.8): mean 800, sd 12.6; ±60 is beyond 4.7 sd
    assert 740 <= received <= 860
    assert faulty.stats.seen == 1000
    assert faulty.stats.dropped == 1000 - received
    faulty.shutdown()


def test_same_seed_same_pattern(codec: PssCodec, virtual_bus: Callable[..., can.BusABC]) -> None:
    assert _pattern(codec, virtual_bus, 3) == _pattern(codec, virtual_bus, 3)
    assert _pattern(codec, virtual_bus, 3) != _pattern(codec, virtual_bus, 4)


def test_blackout_and_recovery_on_receive(
    codec: PssCodec, virtual_bus: Callable[..., can.BusABC]
) -> None:
    sender = virtual_bus()
    faulty = FaultInjectingBus(virtual_bus(), direction="receive")
    faulty.faults = FaultConfig(drop=1.0)
    for msg in _frames(codec, 5):
        sender.send(msg)
    assert faulty.recv(timeout=0.05) is None
    assert faulty.stats.dropped == 5
    faulty.faults = FaultConfig()
    for msg in _frames(codec, 3):
        sender.send(msg)
    assert len(_drain(faulty)) == 3
    faulty.shutdown()


def test_corrupted_crc_fails_the_e2e_check(
    codec: PssCodec, virtual_bus: Callable[..., can.BusABC]
) -> None:
    sender = virtual_bus()
    faulty = FaultInjectingBus(virtual_bus(), FaultConfig(corrupt_crc=1.0))
    original = _frames(codec, 1)[0]
    sender.send(original)
    msg = faulty.recv(timeout=1.0)
    assert msg is not None
    assert msg.data[0] == original.data[0] ^ 0xFF
    assert bytes(msg.data[1:]) == bytes(original.data[1:])
    with pytest.raises(E2ECrcError):
        codec.decode(msg)
    assert faulty.stats.corrupted == 1
    faulty.shutdown()


def test_duplicate(codec: PssCodec, virtual_bus: Callable[..., can.BusABC]) -> None:
    faulty = FaultInjectingBus(virtual_bus(), FaultConfig(duplicate=1.0), direction="send")
    peer = virtual_bus()
    faulty.send(_frames(codec, 1)[0])
    got = _drain(peer)
    assert len(got) == 2 and got[0].data == got[1].data
    assert faulty.stats.duplicated == 1
    faulty.shutdown()


def test_receive_delay_holds_frames_until_the_clock_passes(
    codec: PssCodec, virtual_bus: Callable[..., can.BusABC]
) -> None:
    clock = FakeClock()
    sender = virtual_bus()
    faulty = FaultInjectingBus(virtual_bus(), FaultConfig(delay_s=0.1), clock_ns=clock)
    sender.send(_frames(codec, 1)[0])
    assert faulty.recv(timeout=0.05) is None  # arrived, but held
    assert faulty.held == 1
    clock.now = 99_999_999
    assert faulty.recv(timeout=0) is None
    clock.now = 100_000_000
    assert faulty.recv(timeout=0) is not None
    assert faulty.stats.delayed == 1 and faulty.held == 0
    faulty.shutdown()


def test_send_delay_releases_on_later_calls(
    codec: PssCodec, virtual_bus: Callable[..., can.BusABC]
) -> None:
    clock = FakeClock()
    faulty = FaultInjectingBus(
        virtual_bus(), FaultConfig(delay_s=0.05), direction="send", clock_ns=clock
    )
    peer = virtual_bus()
    a, b = _frames(codec, 2)
    faulty.send(a)
    assert _drain(peer) == []
    clock.now = 50_000_000
    assert faulty.release_due() == 1
    faulty.send(b)
    assert [m.data for m in _drain(peer)] == [a.data]
    clock.now = 100_000_000
    faulty.recv(timeout=0)  # a receive call also releases due frames
    assert [m.data for m in _drain(peer)] == [b.data]
    faulty.shutdown()


def test_no_faults_is_transparent_both_ways(
    codec: PssCodec, virtual_bus: Callable[..., can.BusABC]
) -> None:
    faulty = FaultInjectingBus(virtual_bus())
    peer = virtual_bus()
    a, b = _frames(codec, 2)
    faulty.send(a)
    peer.send(b)
    assert [m.data for m in _drain(peer)] == [a.data]
    assert [m.data for m in _drain(faulty)] == [b.data]
    faulty.shutdown()


def test_shutdown_closes_an_owned_inner_bus(virtual_bus: Callable[..., can.BusABC]) -> None:
    inner = virtual_bus()
    with FaultInjectingBus(inner):
        pass
    with pytest.raises(can.CanOperationError):
        inner.send(can.Message(arbitration_id=1, data=b"", is_extended_id=False))
    kept = virtual_bus()
    FaultInjectingBus(kept, owns_inner=False).shutdown()
    kept.send(can.Message(arbitration_id=1, data=b"", is_extended_id=False))


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"drop": 1.5}, "drop"),
        ({"duplicate": -0.1}, "duplicate"),
        ({"corrupt_crc": "half"}, "corrupt_crc"),
        ({"delay_s": -1.0}, "delay_s"),
        ({"delay_s": float("inf")}, "delay_s"),
    ],
)
def test_fault_config_errors_name_the_field(kwargs: dict[str, object], field: str) -> None:
    with pytest.raises(ConfigError) as info:
        FaultConfig(**kwargs)  # type: ignore[arg-type]
    assert info.value.field == field


def test_direction_is_checked(virtual_bus: Callable[..., can.BusABC]) -> None:
    with pytest.raises(ConfigError):
        FaultInjectingBus(virtual_bus(), direction="both")  # type: ignore[arg-type]

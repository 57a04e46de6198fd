"""Bus factory on python-can's virtual interface, and a scripted exchange through it."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import can
import pytest

from firmware_py.errors import ConfigError
from protocol.bus import BusConfig, CanFilter, open_bus, unit_filters
from protocol.codec import PssCodec
from protocol.e2e import E2EReceiver, E2EState, E2EStatus, SequenceCounter
from protocol.errors import BusError, ProtocolError
from protocol.frames import AvrPssCmd, FrameKind, PssInput, PssMode


@pytest.fixture
def opened() -> Iterator[Callable[..., can.BusABC]]:
    buses: list[can.BusABC] = []

    def make(config: BusConfig, **kwargs: object) -> can.BusABC:
        bus = open_bus(config, **kwargs)  # type: ignore[arg-type]
        buses.append(bus)
        return bus

    yield make
    for bus in buses:
        bus.shutdown()


def test_virtual_bus_from_mapping_exchanges_frames(
    opened: Callable[..., can.BusABC], channel: str, codec: PssCodec
) -> None:
    cfg = BusConfig.from_mapping({"interface": "virtual", "channel": channel, "bitrate": 500_000})
    a, b = opened(cfg), opened(cfg)
    a.send(codec.encode(PssInput(0.1, 0.0, 1.0), unit=1, counter=0))
    msg = b.recv(timeout=1.0)
    assert msg is not None
    assert codec.decode(msg, unit=1).value == codec.decode(msg).value
    assert a.recv(timeout=0) is None  # no own messages by default


def test_receive_own_messages(opened: Callable[..., can.BusABC], channel: str) -> None:
    bus = opened(BusConfig("virtual", channel, receive_own_messages=True))
    bus.send(can.Message(arbitration_id=0x123, data=b"\x01", is_extended_id=False))
    own = bus.recv(timeout=1.0)
    assert own is not None and own.arbitration_id == 0x123


def test_unit_filters_pass_only_this_units_frames(
    opened: Callable[..., can.BusABC], channel: str, codec: PssCodec
) -> None:
    plant = opened(BusConfig("virtual", channel))
    controller = opened(
        BusConfig("virtual", channel), filters=unit_filters(3, [FrameKind.PSS_INPUT])
    )
    for unit in (2, 3, 4):
        plant.send(codec.encode(PssInput(0.0, 0.0, 1.0), unit=unit, counter=0))
    plant.send(codec.encode(AvrPssCmd(0.0, PssMode.OFF), unit=3, counter=0))
    plant.send(can.Message(arbitration_id=0x103, data=bytes(8), is_extended_id=True))
    got = []
    while (msg := controller.recv(timeout=0.05)) is not None:
        got.append(msg)
    assert [(m.arbitration_id, m.is_extended_id) for m in got] == [(0x103, False)]


def test_unit_filters_are_exact_matches() -> None:
    assert unit_filters(5, [FrameKind.PSS_INPUT, FrameKind.AVR_PSS_CMD]) == (
        CanFilter(0x105, 0x7FF, False),
        CanFilter(0x115, 0x7FF, False),
    )
    assert CanFilter(0x105).to_python_can() == {
        "can_id": 0x105,
        "can_mask": 0x7FF,
        "extended": False,
    }


def test_interface_options_are_passed_through(
    opened: Callable[..., can.BusABC], channel: str
) -> None:
    # virtual's preserve_timestamps keeps the sender's timestamp instead of the send time
    tx = opened(
        BusConfig.from_mapping(
            {"interface": "virtual", "channel": channel, "options": {"preserve_timestamps": True}}
        )
    )
    rx = opened(BusConfig("virtual", channel))
    tx.send(can.Message(timestamp=123.0, arbitration_id=0x100, data=b"", is_extended_id=False))
    msg = rx.recv(timeout=1.0)
    assert msg is not None and msg.timestamp == 123.0


def test_open_failure_is_a_bus_error() -> None:
    with pytest.raises(BusError, match="socketcan") as info:
        open_bus(BusConfig("socketcan", "pssnosuchcan9"))
    assert isinstance(info.value, OSError)


@pytest.mark.parametrize(
    ("data", "field"),
    [
        ({}, "bus.interface"),
        ({"interface": "udp_multicast"}, "bus.interface"),
        ({"interface": "nosuchinterface"}, "bus.interface"),
        ({"interface": "virtual", "bitrate": 0}, "bus.bitrate"),
        ({"interface": "virtual", "bitrate": "500k"}, "bus.bitrate"),
        ({"interface": "virtual", "channel": 1.5}, "bus.channel"),
        ({"interface": "virtual", "receive_own_messages": "yes"}, "bus.receive_own_messages"),
        ({"interface": "virtual", "filters": [{"can_id": 0x800}]}, "bus.filters[0].can_id"),
        ({"interface": "virtual", "filters": [{}]}, "bus.filters[0].can_id"),
        ({"interface": "virtual", "filters": [{"can_id": 1, "mask": 2}]}, "bus.filters[0].mask"),
        ({"interface": "virtual", "filters": "0x101"}, "bus.filters"),
        ({"interface": "virtual", "options": {"bitrate": 1}}, "bus.options.bitrate"),
        ({"interface": "virtual", "options": {"x": [1]}}, "bus.options.x"),
        ({"interface": "virtual", "options": []}, "bus.options"),
        ({"interface": "virtual", "chanel": "vcan0"}, "bus.chanel"),
    ],
)
def test_config_errors_name_the_field(data: dict[str, object], field: str) -> None:
    with pytest.raises(ConfigError) as info:
        BusConfig.from_mapping(data)
    assert info.value.field == field


def test_extended_filters() -> None:
    assert CanFilter(0x1ABCDEF, 0x1FFFFFFF, extended=True).extended
    with pytest.raises(ConfigError):
        CanFilter(0x1ABCDEF)


def test_scripted_exchange_over_the_virtual_bus(
    opened: Callable[..., can.BusABC], channel: str, codec: PssCodec
) -> None:
    """Plant sends 20 PSS_INPUT frames, one is lost, one repeated, one corrupted."""
    plant = opened(BusConfig("virtual", channel))
    pss = opened(BusConfig("virtual", channel), filters=unit_filters(1, [FrameKind.PSS_INPUT]))
    counter = SequenceCounter()
    sent: list[can.Message] = []
    for k in range(12):
        msg = codec.encode(PssInput(0.001 * k, 0.0, 1.0), unit=1, counter=counter.next())
        if k == 5:
            continue  # lost on the way
        if k == 8:
            msg.data[3] ^= 0x01  # corrupted on the way
        plant.send(msg)
        sent.append(msg)
        if k == 10:
            plant.send(msg)  # repeated
    receiver = E2EReceiver()
    verdicts: list[E2EStatus] = []
    states: list[E2EState] = []
    while (rx_msg := pss.recv(timeout=0.05)) is not None:
        try:
            frame = codec.decode(rx_msg, unit=1)
            result = receiver.update(frame.counter)
        except ProtocolError:
            result = receiver.update(0, crc_valid=False)
        verdicts.append(result.status)
        states.append(result.state)
    S = E2EStatus
    assert verdicts == [S.OK] * 5 + [
        S.OKSOMELOST,
        S.OK,
        S.WRONGCRC,
        S.OKSOMELOST,
        S.OK,
        S.REPEATED,
        S.OK,
    ]
    assert states[0] is E2EState.INIT and states[-1] is E2EState.VALID

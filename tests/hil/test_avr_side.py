"""The AVR side of the HIL plant enforces the CAN contract (issue 11, items 1-3).

In process, on the python-can ``virtual`` bus with the plant's own frame handler: a command
beyond the contracted Vs range is rejected and counted, never applied; two interleaved
command streams are INVALID (Vs 0); every PSS_INPUT echoes the counter of the last command
applied.
"""

from __future__ import annotations

from collections.abc import Iterator

import can
import pytest

from protocol.codec import default_codec
from protocol.e2e import E2EState, SequenceCounter
from protocol.frames import AvrPssCmd, PssInput, PssMode
from sim_hil.hil.plant import HilPlant, PlantRunConfig
from sim_hil.scenarios import scenario_from_mapping
from tests.e2e_support import with_crc

SC = {
    "name": "avr-side",
    "system": "smib",
    "operating_point": {"P": 0.97, "pf": 0.97},
    "duration_s": 1.0,
    "events": [],
}
CODEC = default_codec()
NOW = 1_000_000_000


@pytest.fixture
def rig() -> Iterator[tuple[HilPlant, can.BusABC]]:
    ch = f"avr-side-{id(object())}"
    plant_bus = can.Bus(interface="virtual", channel=ch, ignore_config=True)
    ctl_bus = can.Bus(interface="virtual", channel=ch, ignore_config=True)
    plant = HilPlant(
        scenario_from_mapping(SC), plant_bus, PlantRunConfig(), CODEC, clock_ns=lambda: NOW
    )
    yield plant, ctl_bus
    plant.close()
    ctl_bus.shutdown()


def _cmd(vs: float, counter: int) -> can.Message:
    return CODEC.encode(AvrPssCmd(vs, PssMode.APSS), unit=1, counter=counter)


def _feed(plant: HilPlant, msgs: list[can.Message]) -> None:
    for m in msgs:
        plant._handle(m, NOW)


def test_a_command_beyond_the_contracted_range_is_rejected_never_applied(
    rig: tuple[HilPlant, can.BusABC],
) -> None:
    plant, _ = rig
    _feed(plant, [_cmd(0.05, c) for c in range(4)])
    assert plant.applied_vs(NOW)["G1"] == pytest.approx(0.05, abs=2e-5)
    # Vs 0.3 pu (raw 15000) with a valid CRC: within the old ±0.5 pu, beyond the ±0.1 contract
    raw = (15000).to_bytes(2, "little", signed=True)
    payload = bytes([0, 0x20 | 4]) + raw + bytes(4)  # counter 4, mode APSS
    bad = can.Message(
        arbitration_id=0x111, data=with_crc(CODEC, 0x111, payload), is_extended_id=False
    )
    _feed(plant, [bad])
    side = plant.avr["G1"]
    assert side.counters.get("SignalRangeError") == 1
    assert plant.applied_vs(NOW)["G1"] == pytest.approx(0.05, abs=2e-5)  # not 0.3
    _feed(plant, [bad])  # a second one within the window: the stream is INVALID → Vs 0
    assert side.e2e.state is E2EState.INVALID
    assert plant.applied_vs(NOW)["G1"] == 0.0


def test_two_interleaved_command_streams_are_invalid_and_apply_zero(
    rig: tuple[HilPlant, can.BusABC],
) -> None:
    plant, _ = rig
    a, b = SequenceCounter(), SequenceCounter(start=7)
    _feed(plant, [_cmd(0.02, a.next()) for _ in range(5)])
    assert plant.applied_vs(NOW)["G1"] == pytest.approx(0.02, abs=2e-5)
    applied = []
    for _ in range(4):  # a second controller for unit 1, its own counter sequence
        for msg in (_cmd(0.02, a.next()), _cmd(-0.08, b.next())):
            _feed(plant, [msg])
            applied.append(plant.applied_vs(NOW)["G1"])
    side = plant.avr["G1"]
    assert side.e2e.in_conflict and side.counters.get("conflict_entries") == 1
    # The intruder's first frame looks like one after a lost frame (OKSOMELOST) and is
    # applied; the next ones are conflicts or suspect, and two conflicts make it INVALID: 0.
    assert applied[:3] == pytest.approx([0.02, -0.08, -0.08], abs=2e-5)
    assert applied[4:] == [0.0] * 4
    assert side.counters.get("OKSOMELOST") == 4
    _feed(plant, [_cmd(0.02, a.next()) for _ in range(10)])  # the intruder stopped: still 0
    assert plant.applied_vs(NOW)["G1"] == 0.0  # until a whole window is free of conflicts


def test_measurements_echo_the_counter_of_the_last_applied_command(
    rig: tuple[HilPlant, can.BusABC],
) -> None:
    plant, ctl = rig
    plant._send_measurements(0.0)
    first = CODEC.decode_as(ctl.recv(timeout=1.0), PssInput).value
    assert first.cmd_echo == 0
    _feed(plant, [_cmd(0.01, c) for c in range(6)])  # INIT takes two; the last applied: 5
    _feed(plant, [_cmd(0.01, 5)])  # a repeat is not applied (and changes nothing)
    plant._send_measurements(0.0)
    echoed = CODEC.decode_as(ctl.recv(timeout=1.0), PssInput).value
    assert echoed.cmd_echo == 5

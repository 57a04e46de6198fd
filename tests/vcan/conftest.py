"""Fixtures for the tests on real SocketCAN (``vcan0``); they apply to tests/vcan only.

Every test marked ``@pytest.mark.vcan`` goes through :func:`_vcan_gate`: it runs where the
interface is usable, fails where ``PSS_VCAN=1`` demanded it and it is not, and skips with the
reason otherwise (see :mod:`tests.vcan.gate`). ``scripts/vcan-vm.sh`` runs these tests in a VM
on a kernel without CAN. Timeouts are generous: Python in that VM is ~100 times slower.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator

import can
import pytest

from protocol.bus import BusConfig, CanFilter, OptionValue, open_bus
from protocol.codec import PssCodec, default_codec
from tests.vcan import gate


@pytest.fixture(scope="session")
def vcan_channel() -> str:
    """The SocketCAN interface under test (``vcan0`` unless ``PSS_VCAN_CHANNEL`` says)."""
    return gate.channel()


@pytest.fixture(scope="session")
def vcan_probe(vcan_channel: str) -> gate.Probe:
    """Whether the interface is usable, probed once per session."""
    return gate.probe_socketcan(vcan_channel)


def _apply_gate(probe: gate.Probe, channel: str) -> None:
    verdict, reason = gate.decide(probe, gate.required(), channel)
    if verdict is gate.Verdict.FAIL:
        pytest.fail(reason, pytrace=False)
    if verdict is gate.Verdict.SKIP:
        pytest.skip(reason)


@pytest.fixture(autouse=True)
def _vcan_gate(request: pytest.FixtureRequest, vcan_probe: gate.Probe, vcan_channel: str) -> None:
    if request.node.get_closest_marker("vcan") is None:
        return
    _apply_gate(vcan_probe, vcan_channel)


@pytest.fixture(scope="module")
def vcan_module(vcan_probe: gate.Probe, vcan_channel: str) -> str:
    """The gate for module-scoped fixtures (they are set up before the per-test gate): the
    channel when vcan is usable; skips or fails like :func:`_vcan_gate` otherwise."""
    _apply_gate(vcan_probe, vcan_channel)
    return vcan_channel


@pytest.fixture
def codec() -> PssCodec:
    """The codec for the packaged ``pss.dbc``."""
    return default_codec()


VcanFactory = Callable[..., can.BusABC]


@pytest.fixture
def vcan(vcan_channel: str) -> Iterator[VcanFactory]:
    """Factory of SocketCAN buses on the vcan interface, built through ``protocol.open_bus``.

    ``vcan(filters=..., receive_own_messages=..., **options)``; every bus it opened is shut
    down after the test (shutting one down twice is harmless).
    """
    opened: list[can.BusABC] = []

    def make(
        *,
        filters: Iterable[CanFilter] = (),
        receive_own_messages: bool = False,
        **options: OptionValue,
    ) -> can.BusABC:
        config = BusConfig(
            interface="socketcan",
            channel=vcan_channel,
            receive_own_messages=receive_own_messages,
            options=tuple(options.items()),
        )
        bus = open_bus(config, filters=filters)
        opened.append(bus)
        return bus

    yield make
    for bus in opened:
        bus.shutdown()

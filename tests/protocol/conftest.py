"""Fixtures for the protocol tests: the codec, and virtual buses that are always shut down."""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator
from typing import Any

import can
import pytest

from protocol.codec import PssCodec, default_codec

_channels = itertools.count()


@pytest.fixture
def codec() -> PssCodec:
    """The codec for the packaged ``pss.dbc``."""
    return default_codec()


@pytest.fixture
def channel(request: pytest.FixtureRequest) -> str:
    """A virtual-bus channel name no other test uses."""
    return f"protocol-test-{next(_channels)}-{request.node.name}"


@pytest.fixture
def virtual_bus(channel: str) -> Iterator[Callable[..., can.BusABC]]:
    """Factory of python-can ``virtual`` buses on this test's channel; all shut down after."""
    opened: list[can.BusABC] = []

    def make(**kwargs: Any) -> can.BusABC:
        bus = can.Bus(interface="virtual", channel=channel, ignore_config=True, **kwargs)
        opened.append(bus)
        return bus

    yield make
    for bus in opened:
        bus.shutdown()

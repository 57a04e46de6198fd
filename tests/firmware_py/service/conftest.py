"""A test rig for the service loop: a virtual bus pair, a fake clock and frame helpers."""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable, Iterator
from typing import Any

import can
import pytest

from firmware_py.service.clock import FakeClock
from firmware_py.service.config import ServiceConfig, service_config_from_mapping
from firmware_py.service.loop import ControllerService
from firmware_py.service.sdnotify import SdNotifier
from protocol.codec import default_codec
from protocol.e2e import SequenceCounter
from protocol.frames import AvrPssCmd, DecodedFrame, FrameKind, PssInput, PssStatus

_channels = itertools.count()

_HAS_ECHO = "cmd_echo" in {f.name for f in dataclasses.fields(PssInput)}

PERIOD_NS = 50_000_000
T0_NS = 1_000_000_000


class Rig:
    """The service under test on a virtual bus, with a plant-side bus to talk to it."""

    def __init__(self, channel: str, overrides: dict[str, Any], notifier: SdNotifier | None):
        data: dict[str, Any] = {"bus": {"interface": "virtual", "channel": channel}}
        data.update(overrides)
        self.config: ServiceConfig = service_config_from_mapping(data)
        self.codec = default_codec()
        self.ctl_bus = can.Bus(interface="virtual", channel=channel, ignore_config=True)
        self.plant = can.Bus(interface="virtual", channel=channel, ignore_config=True)
        self.clock = FakeClock(start_ns=T0_NS)
        self.service = ControllerService(
            self.config,
            self.ctl_bus,
            clock=self.clock,
            notifier=notifier if notifier is not None else SdNotifier(environ={}),
        )
        self.counter = SequenceCounter()
        self.received: list[DecodedFrame[Any]] = []
        self.k = 0
        self.echo = 0
        """The plant side's CmdEcho: the counter of the last command it read (an ideal AVR)."""
        self.echoing = True
        """Update :attr:`echo` from the commands read (False: a frozen echo)."""

    def close(self) -> None:
        self.ctl_bus.shutdown()
        self.plant.shutdown()

    # -- plant side --------------------------------------------------------------------------
    def signal(self, k: int) -> PssInput:
        """A plant-like input: Δω oscillating at 1 Hz with 5e-4 pu amplitude."""
        return PssInput(0.01 * math.sin(0.3 * k), 5e-4 * math.sin(2 * math.pi * k / 20), 1.0)

    def send_input(
        self, value: PssInput | None = None, *, unit: int | None = None, counter: int | None = None
    ) -> int:
        """Send one PSS_INPUT frame; returns its counter."""
        c = self.counter.next() if counter is None else counter
        v = value if value is not None else self.signal(self.k)
        if _HAS_ECHO:  # (so that the rig also runs against pss.dbc 1.0, for before/after)
            v = dataclasses.replace(v, cmd_echo=self.echo)
        self.plant.send(self.codec.encode(v, unit=unit or self.config.unit, counter=c))
        return c

    def send_raw(self, arbitration_id: int, data: bytes, **kwargs: Any) -> None:
        self.plant.send(
            can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False, **kwargs)
        )

    def collect(self) -> list[DecodedFrame[Any]]:
        """Decode everything the service sent since the last call."""
        out = []
        while (msg := self.plant.recv(timeout=0)) is not None:
            frame = self.codec.decode(msg, unit=self.config.unit)
            out.append(frame)
            if self.echoing and frame.kind is FrameKind.AVR_PSS_CMD:
                self.echo = frame.counter
        self.received.extend(out)
        return out

    # -- driving -----------------------------------------------------------------------------
    def cycle(self, send: bool = True) -> list[DecodedFrame[Any]]:
        """Optionally send one input frame, run one cycle, return what the service sent."""
        if send:
            self.send_input()
        self.k += 1
        self.service.run_cycle()
        return self.collect()

    def cycles(self, n: int, send: bool = True) -> list[DecodedFrame[Any]]:
        out: list[DecodedFrame[Any]] = []
        for _ in range(n):
            out.extend(self.cycle(send))
        return out


def commands(frames: list[DecodedFrame[Any]]) -> list[DecodedFrame[AvrPssCmd]]:
    return [f for f in frames if f.kind is FrameKind.AVR_PSS_CMD]


def statuses(frames: list[DecodedFrame[Any]]) -> list[DecodedFrame[PssStatus]]:
    return [f for f in frames if f.kind is FrameKind.PSS_STATUS]


def last_cmd(frames: list[DecodedFrame[Any]]) -> AvrPssCmd:
    cmds = commands(frames)
    assert cmds, "no AVR_PSS_CMD sent"
    value = cmds[-1].value
    assert isinstance(value, AvrPssCmd)
    return value


@pytest.fixture
def channel(request: pytest.FixtureRequest) -> str:
    """A virtual-bus channel name no other test uses."""
    return f"service-test-{next(_channels)}-{request.node.name}"


@pytest.fixture
def make_rig(channel: str) -> Iterator[Callable[..., Rig]]:
    """Factory of rigs (config overrides as keyword arguments); buses shut down after."""
    rigs: list[Rig] = []

    def make(notifier: SdNotifier | None = None, **overrides: Any) -> Rig:
        rig = Rig(f"{channel}-{len(rigs)}", overrides, notifier)
        rigs.append(rig)
        return rig

    yield make
    for rig in rigs:
        rig.close()

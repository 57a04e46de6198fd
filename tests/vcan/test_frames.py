"""Codec frames cross real SocketCAN byte for byte, with the kernel's loopback semantics."""

from __future__ import annotations

import math
import subprocess
import sys

import can
import pytest

from protocol.codec import PssCodec
from protocol.frames import (
    AvrPssCmd,
    CommandFlags,
    FrameValue,
    PssInput,
    PssMode,
    PssState,
    PssStatus,
)
from tests.vcan.conftest import VcanFactory
from tests.vcan.support import QUIET_S, RX_TIMEOUT_S, recv_expected, recv_n, same_frame

pytestmark = pytest.mark.vcan

VALUES: list[FrameValue] = [
    PssInput(delta_p=0.0123, delta_omega=-2.5e-4, v_t=1.0312),
    PssInput(delta_p=-3.2767, delta_omega=0.032767, v_t=0.0),
    PssInput(delta_p=math.nan, delta_omega=0.0, v_t=1.0),  # INVALID raw value on the wire
    AvrPssCmd(vs=-0.04321, mode=PssMode.APSS, flags=CommandFlags(ident_frozen=True)),
    AvrPssCmd(vs=0.0, mode=PssMode.FAILSAFE, flags=CommandFlags(input_lost=True, ramping=True)),
    PssStatus(PssState.RUNNING, PssMode.APSS, alpha=0.75, forgetting_factor=0.98, overrun_count=3),
]


def _same_value(a: FrameValue, b: FrameValue) -> bool:
    """Equal, with NaN equal to NaN (the dataclasses compare NaN fields as unequal)."""
    return repr(a) == repr(b)


def test_codec_frames_arrive_byte_exact_and_decode(vcan: VcanFactory, codec: PssCodec) -> None:
    plant, controller = vcan(), vcan()
    sent: list[can.Message] = []
    for i, value in enumerate(VALUES):
        for unit, counter in ((1, i), (7, 15), (15, (3 * i) % 16)):
            msg = codec.encode(value, unit=unit, counter=counter)
            plant.send(msg)
            sent.append(msg)
    received = recv_n(controller, len(sent))
    for rx, tx in zip(received, sent, strict=True):
        assert same_frame(rx, tx), f"sent {tx}, received {rx}"
        assert rx.channel == controller.channel
        assert not rx.is_rx  # see test_is_rx_is_false_for_every_frame_on_vcan
        frame, expected = codec.decode(rx), codec.decode(tx)
        assert (frame.kind, frame.unit, frame.counter) == (
            expected.kind,
            expected.unit,
            expected.counter,
        )
        assert _same_value(frame.value, expected.value)
    assert plant.recv(timeout=QUIET_S) is None, "the sender received its own frames"


def test_both_directions_on_one_interface(vcan: VcanFactory, codec: PssCodec) -> None:
    plant, controller = vcan(), vcan()
    measurement = codec.encode(PssInput(0.02, 1e-4, 1.01), unit=2, counter=4)
    plant.send(measurement)
    assert same_frame(recv_expected(controller, "PSS_INPUT"), measurement)
    command = codec.encode(AvrPssCmd(0.011, PssMode.APSS), unit=2, counter=4)
    controller.send(command)
    assert same_frame(recv_expected(plant, "AVR_PSS_CMD"), command)


def test_every_socket_sees_a_frame_and_own_messages_come_back_only_on_request(
    vcan: VcanFactory, codec: PssCodec
) -> None:
    sender = vcan(receive_own_messages=True)
    quiet_sender = vcan()  # receive_own_messages False (the default)
    listeners = [vcan(), vcan()]
    msg = codec.encode(PssInput(0.001, 0.0, 1.0), unit=3, counter=0)
    sender.send(msg)
    own = recv_expected(sender, "the sender's own frame")
    assert same_frame(own, msg)
    for listener in [*listeners, quiet_sender]:
        got = recv_expected(listener, "the frame at another socket")
        assert same_frame(got, msg)
    other = codec.encode(PssInput(0.002, 0.0, 1.0), unit=3, counter=1)
    quiet_sender.send(other)
    assert same_frame(recv_expected(sender, "another socket's frame"), other)
    for listener in listeners:
        assert same_frame(recv_expected(listener), other)
    assert quiet_sender.recv(timeout=QUIET_S) is None


def test_without_local_loopback_no_other_socket_sees_the_frame(
    vcan: VcanFactory, codec: PssCodec
) -> None:
    silent = vcan(local_loopback=False)
    normal, listener = vcan(), vcan()
    silent.send(codec.encode(PssInput(0.1, 0.0, 1.0), unit=4, counter=0))
    sentinel = codec.encode(PssInput(0.2, 0.0, 1.0), unit=4, counter=1)
    normal.send(sentinel)
    first = recv_expected(listener, "the sentinel")
    assert same_frame(first, sentinel), "a frame sent without local loopback reached a socket"


_CHILD = """
import socket, struct, sys
s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
s.bind((sys.argv[1],))
for arg in sys.argv[2:]:
    can_id, data = arg.split(":")
    payload = bytes.fromhex(data)
    s.send(struct.pack("=IB3x8s", int(can_id, 16), len(payload), payload))
s.close()
"""


def test_frames_from_another_process_arrive(
    vcan: VcanFactory, codec: PssCodec, vcan_channel: str
) -> None:
    """Two processes on one host see each other's frames (CAN_RAW_LOOPBACK, on by default)."""
    controller = vcan()
    frames = [codec.encode(PssInput(0.01 * k, 0.0, 1.0), unit=5, counter=k) for k in range(5)]
    args = [f"{m.arbitration_id:x}:{bytes(m.data).hex()}" for m in frames]
    subprocess.run(
        [sys.executable, "-I", "-c", _CHILD, vcan_channel, *args],
        check=True,
        timeout=30 * RX_TIMEOUT_S,
    )
    for rx, tx in zip(recv_n(controller, len(frames)), frames, strict=True):
        assert same_frame(rx, tx)
        assert codec.decode_as(rx, PssInput, unit=5).counter == codec.decode(tx).counter


def test_is_rx_is_false_for_every_frame_on_vcan(vcan: VcanFactory, codec: PssCodec) -> None:
    """python-can's ``is_rx`` cannot tell own frames from others' on vcan.

    It is ``not MSG_DONTROUTE``, and the kernel sets MSG_DONTROUTE on every frame that
    originated on this host: on vcan that is every frame, own echo or another socket's. A
    receiver that must ignore its own transmissions leaves ``receive_own_messages`` off.
    """
    sender = vcan(receive_own_messages=True)
    listener = vcan()
    msg = codec.encode(PssInput(0.0, 0.0, 1.0), unit=1, counter=0)
    sender.send(msg)
    own, other = recv_expected(sender), recv_expected(listener)
    assert same_frame(own, msg) and same_frame(other, msg)
    assert (own.is_rx, other.is_rx) == (False, False)

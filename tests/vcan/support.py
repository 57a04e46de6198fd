"""Helpers for the vcan tests: relaxed timeouts and receive loops that need no sleeps."""

from __future__ import annotations

import os

import can

__all__ = ["QUIET_S", "RX_TIMEOUT_S", "recv_expected", "recv_n", "same_frame"]

RX_TIMEOUT_S = float(os.environ.get("PSS_VCAN_RX_TIMEOUT", "10"))
"""Longest wait for a frame that must arrive (the VM is ~100x slower than the host)."""
QUIET_S = float(os.environ.get("PSS_VCAN_QUIET", "0.5"))
"""How long a bus must stay silent to show that a frame did not arrive.

Absence is shown with a sentinel where possible: frames from one socket arrive in order, so a
frame that did not come before the sentinel was dropped. This wait is only for what is left.
"""


def recv_expected(bus: can.BusABC, what: str = "a frame") -> can.Message:
    """The next frame, which must arrive within :data:`RX_TIMEOUT_S`."""
    msg = bus.recv(timeout=RX_TIMEOUT_S)
    assert msg is not None, f"{what} did not arrive within {RX_TIMEOUT_S} s on {bus.channel_info}"
    return msg


def recv_n(bus: can.BusABC, n: int) -> list[can.Message]:
    """Exactly the next ``n`` frames, each within :data:`RX_TIMEOUT_S`."""
    return [recv_expected(bus, f"frame {i + 1} of {n}") for i in range(n)]


def same_frame(rx: can.Message, tx: can.Message) -> bool:
    """Identifier, format, length and payload bytes equal (timestamps and direction aside)."""
    return (
        rx.arbitration_id == tx.arbitration_id
        and rx.is_extended_id == tx.is_extended_id
        and rx.is_remote_frame == tx.is_remote_frame
        and rx.is_error_frame == tx.is_error_frame
        and rx.is_fd == tx.is_fd
        and rx.dlc == tx.dlc
        and bytes(rx.data) == bytes(tx.data)
    )

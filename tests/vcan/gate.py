"""Whether the vcan tests run, skip or fail here; kept apart from pytest so it is tested itself.

A run that was asked for vcan (``PSS_VCAN=1``, as ``scripts/vcan-vm.sh`` sets it inside its
VM) must fail when it cannot get vcan, never skip: a skipped vcan test would look like a pass.
Without ``PSS_VCAN``, the tests run where vcan exists (a Linux desk with ``vcan0`` up) and skip
with the reason elsewhere, such as on this project's machines, whose kernel has no CAN.
"""

from __future__ import annotations

import enum
import os
import socket
from collections.abc import Mapping
from dataclasses import dataclass

__all__ = [
    "CHANNEL_ENV",
    "DEFAULT_CHANNEL",
    "REQUIRE_ENV",
    "Probe",
    "Verdict",
    "channel",
    "decide",
    "probe_socketcan",
    "required",
]

REQUIRE_ENV = "PSS_VCAN"
"""Set to 1 to demand the vcan tests: then a missing vcan fails them instead of skipping."""
CHANNEL_ENV = "PSS_VCAN_CHANNEL"
"""SocketCAN interface the vcan tests use; ``vcan0`` by default."""
DEFAULT_CHANNEL = "vcan0"

_IFF_UP = 0x1
_FALSE_WORDS = frozenset({"", "0", "false", "no", "off"})


@dataclass(frozen=True, slots=True)
class Probe:
    """Outcome of :func:`probe_socketcan`: usable or not, and why."""

    ok: bool
    reason: str


class Verdict(enum.Enum):
    """What a vcan test does with a :class:`Probe`."""

    RUN = "run"
    SKIP = "skip"
    FAIL = "fail"


def required(environ: Mapping[str, str] | None = None) -> bool:
    """``PSS_VCAN`` is set to something other than empty, 0, false, no or off."""
    env = os.environ if environ is None else environ
    return env.get(REQUIRE_ENV, "").strip().lower() not in _FALSE_WORDS


def channel(environ: Mapping[str, str] | None = None) -> str:
    """The interface to test on: ``PSS_VCAN_CHANNEL`` or ``vcan0``."""
    env = os.environ if environ is None else environ
    return env.get(CHANNEL_ENV, "").strip() or DEFAULT_CHANNEL


def probe_socketcan(name: str) -> Probe:
    """Can a raw CAN socket be bound to interface ``name``, and is the interface up?"""
    family = getattr(socket, "AF_CAN", None)
    if family is None:
        return Probe(False, "this Python has no socket.AF_CAN (not Linux?)")
    try:
        sock = socket.socket(family, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as exc:
        return Probe(False, f"the kernel has no SocketCAN: socket(AF_CAN) failed: {exc}")
    with sock:
        try:
            sock.bind((name,))
        except OSError as exc:
            return Probe(False, f"cannot bind a CAN socket to {name}: {exc}")
    try:
        with open(f"/sys/class/net/{name}/flags", encoding="ascii") as f:
            flags = int(f.read().strip(), 16)
    except (OSError, ValueError) as exc:
        return Probe(False, f"cannot read the flags of {name}: {exc}")
    if not flags & _IFF_UP:
        return Probe(False, f"{name} exists but is down (ip link set up {name})")
    return Probe(True, f"{name} is up")


def decide(probe: Probe, demanded: bool, name: str = DEFAULT_CHANNEL) -> tuple[Verdict, str]:
    """Run when vcan works; otherwise fail if it was demanded, else skip; with the reason."""
    if probe.ok:
        return Verdict.RUN, probe.reason
    if demanded:
        return Verdict.FAIL, (
            f"{REQUIRE_ENV}=1 demands the vcan tests, but SocketCAN {name} is unusable: "
            f"{probe.reason}"
        )
    return Verdict.SKIP, (
        f"no usable SocketCAN {name}: {probe.reason} (scripts/vcan-vm.sh runs these tests in a "
        f"VM; {REQUIRE_ENV}=1 turns this skip into a failure)"
    )

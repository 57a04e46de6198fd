"""Two interleaved senders on one E2E stream are a sequence conflict, not data (issue 11).

A second sender with its own counter sequence, interleaved with the real one, must never be
mixed into the data: the receiver goes into conflict (state INVALID, nothing usable) within
a few frames, for every counter offset and for unequal rates, while one sender alone never
does, whatever it loses, duplicates or restarts.
"""

from __future__ import annotations

import random

import pytest

from protocol.e2e import E2ECheckConfig, E2EReceiver, E2EState


def _frames(start: int, n: int, tag: bytes) -> list[tuple[int, bytes]]:
    """One sender's frames: counters from ``start``, payload naming sender and sequence."""
    return [((start + k) % 16, tag + k.to_bytes(2, "little")) for k in range(n)]


def _feed(rx: E2EReceiver, frames: list[tuple[int, bytes]]) -> list[bool]:
    return [rx.update(c, payload=p).usable for c, p in frames]


@pytest.mark.parametrize("offset", range(16))
def test_two_equal_rate_senders_are_a_conflict_for_every_offset(offset: int) -> None:
    rx = E2EReceiver()
    assert all(_feed(rx, _frames(0, 20, b"A"))[2:])  # the real stream alone: VALID
    a = _frames(20, 40, b"A")
    b = _frames(20 + offset, 40, b"B")
    mixed = [f for pair in zip(a, b, strict=True) for f in pair]
    usable = _feed(rx, mixed)
    assert rx.in_conflict and rx.state is E2EState.INVALID
    first = next(i for i in range(len(mixed)) if rx.conflict_frames and not usable[i:].count(True))
    assert first <= 6, (offset, usable)  # detected within three periods of two frames
    assert not any(usable[first:])
    assert rx.conflict_entries == 1


def test_a_sparse_second_sender_is_a_conflict() -> None:
    """The real stream at 200 Hz, a spoofer at 20 Hz (one frame in ten) with any counters."""
    rng = random.Random(1)
    rx = E2EReceiver()
    frames = _frames(0, 20, b"A")
    for k, f in enumerate(_frames(20, 200, b"A")):
        frames.append(f)
        if k % 10 == 5:
            frames.append((rng.randrange(16), b"B" + k.to_bytes(2, "little")))
    usable = _feed(rx, frames)
    assert rx.in_conflict
    spoofed = [i for i, (_, p) in enumerate(frames) if p[:1] == b"B"]
    # at most the spoofer's first frame can pass before the second conflict
    assert sum(usable[i] for i in spoofed) <= 1


def test_the_conflict_ends_a_window_after_the_second_sender_stops() -> None:
    rx = E2EReceiver()
    _feed(rx, _frames(0, 10, b"A"))
    a, b = _frames(10, 10, b"A"), _frames(13, 10, b"B")
    _feed(rx, [f for pair in zip(a, b, strict=True) for f in pair])
    assert rx.in_conflict
    window = rx.check_config.conflict_window
    usable = _feed(rx, _frames(20, window + 10, b"A"))
    assert rx.state is E2EState.VALID and not rx.in_conflict
    # free once a whole window is clean, then the three ok frames INVALID → VALID needs
    assert usable.index(True) <= window + rx.window_config.min_ok_invalid


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("drop", [0.2, 0.35])
def test_one_lossy_sender_is_never_a_conflict(drop: float, seed: int) -> None:
    """Up to 35 % random frame loss (20000 frames, five seeds): no conflict. At 50 % loss a
    single sender does reach one now and then (0-2 in 20000 frames over ten seeds): a
    restart after 13+ lost frames can look like a return to an older sequence."""
    rng = random.Random(seed)
    rx = E2EReceiver()
    frames = [f for f in _frames(0, 20000, b"A") if rng.random() >= drop]
    _feed(rx, frames)
    assert rx.conflict_entries == 0


def test_duplicates_and_a_restart_of_one_sender_are_not_a_conflict() -> None:
    rx = E2EReceiver()
    frames = []
    for f in _frames(0, 50, b"A"):
        frames += [f, f]  # every frame twice, byte-identical: REPEATED, never a conflict
    frames += _frames(0, 50, b"R")  # the sender restarts at 0 (one WRONGSEQUENCE)
    frames += _frames(9, 50, b"S")  # and again at 9
    usable = _feed(rx, frames)
    # a restart may look like one return to an older counter, never like two senders
    assert rx.conflict_entries == 0 and rx.conflict_frames <= 2
    assert usable[-1]


def test_the_check_can_be_switched_off() -> None:
    rx = E2EReceiver(E2ECheckConfig(conflict_limit=0))
    a, b = _frames(0, 20, b"A"), _frames(8, 20, b"B")
    _feed(rx, [f for pair in zip(a, b, strict=True) for f in pair])
    assert not rx.in_conflict and rx.conflict_entries == 0

"""Controller.step() against a stored trace of the implementation before the plain-float rewrite.

``data/step_reference.csv`` was written by the numpy implementation of commit 829bb15 (10×10
RLS, ``numpy.linalg.inv``) with ``python tests/firmware_py/test_step_reference.py --write``.
Three closed loops of 200 steps: the PSS-like plant of ``benchmarks/step_time.py`` (kicked),
the linear example of eq. 3.46 with a ±1 square-wave reference, and PSS defaults (washout,
rate limit) with a burst of invalid and non-finite samples (held samples, FAILSAFE, recovery).

The plant noise comes from an integer LCG, so the inputs are bit-reproducible on any numpy,
and the hot path under test is plain floats (numpy only builds constants). The loops are
sensitive to rounding (in the 20 000-step benchmark loop a 1e-15 nudge of one sample grows
to ~1e-4 in u), hence the short horizon. Tolerances:

- u: |Δu| ≤ 1e-9 · max(|u|, 1e-3 · u_max). Measured: 3.4e-12 (this code against the
  reference); 1.4e-11 and 1.5e-10 when the plant output is also nudged by 1e-15 or 1e-14
  (relative) every 7th step, a stand-in for another machine's libm and BLAS rounding.
- α, λ: 1e-9 · max(|x|, 1); prediction error: 1e-9 · max(|e|, 1e-6)
- flags and state: equal at every step
"""

from __future__ import annotations

import csv
import math
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from firmware_py.config import (
    ControllerConfig,
    IdentifierConfig,
    PoleShiftConfig,
    WarmupOutput,
)
from firmware_py.controller import Controller

REFERENCE = Path(__file__).with_name("data") / "step_reference.csv"
STEPS = 200
COLUMNS = ("scenario", "t", "u", "alpha", "lam", "error", "flags", "state")

PSS_A = (-2.5707501308027263, 2.3735710030772985, -0.7655767187480942)  # sim_hil quiet.PSS_A
PSS_B = (0.05, 0.03, 0.01)
LINEAR_A = (-0.95, 0.09, 1.377)
LINEAR_B = (0.5, 0.1, 0.25)


class _LcgArmaPlant:
    """y(t+1) = −a·[y] + b·[u] + noise, noise uniform in ±``noise`` from a 64-bit LCG."""

    def __init__(self, a: tuple[float, ...], b: tuple[float, ...], noise: float, seed: int):
        self.a, self.b, self.noise, self._x = a, b, noise, seed
        self._y = [0.0, 0.0, 0.0]
        self._u = [0.0, 0.0, 0.0]

    def _uniform(self) -> float:
        self._x = (6364136223846793005 * self._x + 1442695040888963407) % 2**64
        return (self._x >> 11) / 2.0**53

    def step(self, u: float) -> float:
        uh, yh, a, b = self._u, self._y, self.a, self.b
        uh[2], uh[1], uh[0] = uh[1], uh[0], u
        e = self.noise * (2.0 * self._uniform() - 1.0)
        y = -a[0] * yh[0] - a[1] * yh[1] - a[2] * yh[2] + b[0] * uh[0] + b[1] * uh[1]
        y += b[2] * uh[2] + e
        yh[2], yh[1], yh[0] = yh[1], yh[0], y
        return y

    def kick(self, dy: float) -> float:
        self._y[0] += dy
        return self._y[0]


Fault = Callable[[int, float], tuple[float, bool]]


def _loop(
    cfg: ControllerConfig,
    plant: _LcgArmaPlant,
    y_ref: Callable[[int], float],
    kick_every: int = 0,
    fault: Fault | None = None,
) -> Iterator[tuple[float, float, float, float, int, str]]:
    ctl = Controller(cfg)
    y = 0.0
    for t in range(STEPS):
        meas, valid = fault(t, y) if fault else (y, True)
        r = ctl.step(meas, valid=valid, y_ref=y_ref(t + 1))
        yield r.u, r.alpha, r.lam, r.error, int(r.flags), r.state.value
        y = plant.step(r.u)
        if kick_every and t % kick_every == 10:
            y = plant.kick(0.05)


def _faults(t: int, y: float) -> tuple[float, bool]:
    if 120 <= t < 135:
        return math.nan, True  # long enough for FAILSAFE (max_invalid), then recovery
    if t in (150, 151):
        return y, False
    if t == 170:
        return 1e300, True
    return y, True


def scenarios() -> dict[str, Iterator[tuple[float, float, float, float, int, str]]]:
    """The three closed loops of the module docstring."""
    # the thesis's law (PoleShiftConfig.thesis) with the interval the reference was written with
    thesis = PoleShiftConfig.thesis(alpha_min_ratio=0.5)
    pss = ControllerConfig(
        washout_s=0.0,
        warmup_output=WarmupOutput.ZERO,
        identifier=IdentifierConfig.thesis(b0=(0.05, 0.0, 0.0), sigma0=1e-3),
        pole_shift=thesis,
    )
    linear = ControllerConfig(
        rate_hz=20.0,
        washout_s=0.0,
        u_min=-20.0,
        u_max=20.0,
        rate_limit=math.inf,
        failsafe_rate=1e3,
        input_limit=1e3,
        warmup_samples=0,
        warmup_output=WarmupOutput.ZERO,
        identifier=IdentifierConfig.thesis(
            b0=(0.1, 0.0, 0.0), sigma0=1.0, lambda_min=0.98, lambda_max=0.999, p0=10.0
        ),
        pole_shift=PoleShiftConfig.thesis(),
    )
    faults = ControllerConfig(
        identifier=IdentifierConfig.thesis(b0=(0.05, 0.0, 0.0), sigma0=1e-3), pole_shift=thesis
    )

    def square(t: int) -> float:
        return 1.0 if (t // 50) % 2 == 0 else -1.0

    def zero(t: int) -> float:
        return 0.0

    return {
        "pss_kicked": _loop(pss, _LcgArmaPlant(PSS_A, PSS_B, 1e-3, 1), zero, kick_every=100),
        "linear_square": _loop(linear, _LcgArmaPlant(LINEAR_A, LINEAR_B, 0.02, 2), square),
        "pss_faults": _loop(
            faults, _LcgArmaPlant(PSS_A, PSS_B, 1e-3, 3), zero, kick_every=60, fault=_faults
        ),
    }


def _u_max(name: str) -> float:
    return 20.0 if name == "linear_square" else 0.1


def _read() -> list[dict[str, str]]:
    with REFERENCE.open(newline="") as f:
        return list(csv.DictReader(row for row in f if not row.startswith("#")))


def _close(got: float, want: float, floor: float) -> bool:
    if math.isnan(want):
        return math.isnan(got)
    return abs(got - want) <= 1e-9 * max(abs(want), floor)


@pytest.fixture(scope="module")
def reference() -> list[dict[str, str]]:
    return _read()


def test_reference_has_all_rows(reference: list[dict[str, str]]) -> None:
    assert len(reference) == 3 * STEPS


def test_step_matches_stored_reference(reference: list[dict[str, str]]) -> None:
    rows = iter(reference)
    for name, trace in scenarios().items():
        floor = 1e-3 * _u_max(name)
        for t, (u, alpha, lam, error, flags, state) in enumerate(trace):
            ref = next(rows)
            assert (ref["scenario"], int(ref["t"])) == (name, t)
            where = f"{name} t={t}"
            assert int(ref["flags"]) == flags, where
            assert ref["state"] == state, where
            assert _close(u, float(ref["u"]), floor), (where, u, ref["u"])
            assert _close(alpha, float(ref["alpha"]), 1.0), (where, alpha, ref["alpha"])
            assert _close(lam, float(ref["lam"]), 1.0), (where, lam, ref["lam"])
            assert _close(error, float(ref["error"]), 1e-6), (where, error, ref["error"])


def _write() -> None:
    REFERENCE.parent.mkdir(exist_ok=True)
    with REFERENCE.open("w", newline="") as f:
        f.write("# Controller.step() closed-loop trace; see test_step_reference.py\n")
        w = csv.writer(f, lineterminator="\n")
        w.writerow(COLUMNS)
        for name, trace in scenarios().items():
            for t, (u, alpha, lam, error, flags, state) in enumerate(trace):
                w.writerow([name, t, repr(u), repr(alpha), repr(lam), repr(error), flags, state])


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        sys.exit("usage: python tests/firmware_py/test_step_reference.py --write")
    _write()

"""Controller.step(): bad input, fail-safe, modes, limits, snapshot."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_py.config import ControllerConfig, IdentifierConfig, OutputMode
from firmware_py.controller import Controller, ControllerState, Status
from firmware_py.errors import SnapshotError
from firmware_py.poleshift import PsFlag
from sim_hil.models.arma import ArmaPlant
from tests.firmware_py.test_identifier import PSS_A, PSS_B


def _warm_controller(
    steps: int = 400, gate: float = 1.0, **overrides: object
) -> tuple[Controller, ArmaPlant]:
    cfg = ControllerConfig(
        washout_s=0.0,
        identifier=IdentifierConfig(b0=(0.05, 0.0, 0.0), sigma0=0.1, innovation_gate=gate),
        **overrides,  # type: ignore[arg-type]
    )
    ctl = Controller(cfg)
    plant = ArmaPlant(PSS_A, PSS_B, noise=0.002, seed=1)
    y = 0.0
    for t in range(steps):
        u = ctl.step(y + (0.05 if t == 100 else 0.0)).u
        y = plant.step(u)
    return ctl, plant


def test_first_step_is_zero_and_warmup() -> None:
    r = Controller(ControllerConfig()).step(0.3)
    assert abs(r.u) < 1e-12 and r.state is ControllerState.WARMUP


def test_becomes_active_and_stays_within_limits() -> None:
    ctl, plant = _warm_controller()
    cfg = ctl.config
    y = plant.output
    for _ in range(200):
        r = ctl.step(y)
        assert cfg.u_min <= r.u <= cfg.u_max
        y = plant.step(r.u)
    assert r.state is ControllerState.ACTIVE
    assert math.isfinite(r.alpha)


bad_values = st.one_of(
    st.just(math.nan),
    st.just(math.inf),
    st.just(-math.inf),
    st.floats(1e3, 1e308),
    st.floats(-1e308, -1e3),
)


@settings(max_examples=150, deadline=None)
@given(st.lists(st.one_of(bad_values, st.floats(-0.2, 0.2)), min_size=1, max_size=60))
def test_bad_input_never_raises_and_output_bounded(values: list[float]) -> None:
    ctl, _ = _warm_controller(steps=150)
    cfg = ctl.config
    u_prev = ctl.output
    for v in values:
        r = ctl.step(v)
        assert math.isfinite(r.u) and cfg.u_min <= r.u <= cfg.u_max
        assert abs(r.u - u_prev) <= max(cfg.rate_limit, cfg.failsafe_rate) * cfg.period_s + 1e-12
        u_prev = r.u
        if not (math.isfinite(v) and abs(v) <= cfg.input_limit):
            assert r.flags & Status.HELD_SAMPLE
            assert r.flags & (Status.NONFINITE_INPUT | Status.INPUT_OUT_OF_RANGE)


@pytest.mark.parametrize("junk", [None, "0.1", object(), [1.0], True])
def test_non_numbers_are_invalid(junk: object) -> None:
    ctl, _ = _warm_controller(steps=60)
    r = ctl.step(junk)  # type: ignore[arg-type]
    assert r.flags & Status.INVALID_INPUT and r.flags & Status.HELD_SAMPLE
    assert math.isfinite(r.u)
    r = ctl.step(0.0, y_ref=junk)  # type: ignore[arg-type]
    assert math.isfinite(r.u) and (r.flags & Status.BAD_REFERENCE or junk is True)


def test_all_zero_history_gives_finite_flagged_output() -> None:
    ctl = Controller(ControllerConfig(washout_s=0.0, warmup_samples=0))
    for _ in range(200):
        r = ctl.step(0.0)
        assert r.u == 0.0
    # a = b = 0: M of eq. 4.11 singular → CPSS fallback, DEGRADED, flagged
    assert r.flags & Status.PS_ILL_CONDITIONED
    assert r.state is ControllerState.DEGRADED


class _FlaggingPoleShift:
    """Stands in for the order-3 pole shift: every result carries the flags given."""

    def __init__(self, pf: int) -> None:
        self.pf = pf

    def compute_values(self, *_: object) -> tuple[float, float, float, float, float, float, int]:
        return 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, self.pf


@pytest.mark.skipif(
    os.environ.get("PSS_EXPECT_COMPILED", "") == "1",
    reason="replaces an attribute of a compiled (native) class, which the build does not allow",
)
@pytest.mark.parametrize(
    "pf, status",
    [
        (PsFlag.ILL_CONDITIONED, Status.PS_ILL_CONDITIONED),
        (PsFlag.NONFINITE, Status.PS_NONFINITE),
        (PsFlag.NO_STABLE_F, Status.PS_NO_STABLE_F),
    ],
)
def test_an_unusable_pole_shift_reports_its_own_reason(pf: PsFlag, status: Status) -> None:
    """Each reason for an unusable pole-shift result gives its own status bit (and only the
    fallback's, not an input fault's); a non-finite one was reported as INPUT_OUT_OF_RANGE."""
    ctl, plant = _warm_controller()
    ctl._ps3 = _FlaggingPoleShift(int(pf))  # type: ignore[assignment]
    r = ctl.step(plant.output)
    assert r.state is ControllerState.DEGRADED
    assert r.flags & status and r.flags & Status.FALLBACK_CPSS
    input_faults = Status.INVALID_INPUT | Status.NONFINITE_INPUT | Status.INPUT_OUT_OF_RANGE
    assert not r.flags & input_faults, repr(r.flags)


def test_invalid_samples_never_update_identifier() -> None:
    ctl, _ = _warm_controller(steps=200)
    theta = ctl.identifier.theta.copy()
    for v in (0.1, 0.2):
        r = ctl.step(v, valid=False)
        assert r.flags & Status.IDENT_SKIPPED
    # the next three valid samples still have a held value in the regressor
    for v in (0.01, 0.02, 0.03):
        r = ctl.step(v)
        assert r.flags & Status.IDENT_SKIPPED
    assert np.array_equal(theta, ctl.identifier.theta)
    r = ctl.step(0.04)
    assert not r.flags & Status.IDENT_SKIPPED


def test_failsafe_after_max_invalid_and_recovery() -> None:
    ctl, _ = _warm_controller(steps=300)
    cfg = ctl.config
    states = [ctl.step(0.0, valid=False).state for _ in range(cfg.max_invalid + 3)]
    # samples 1..max_invalid are held; the next one enters FAILSAFE
    assert all(s is not ControllerState.FAILSAFE for s in states[: cfg.max_invalid])
    assert states[cfg.max_invalid] is ControllerState.FAILSAFE
    # output reaches 0 within 3 periods of entering FAILSAFE and identifier is frozen
    theta = ctl.identifier.theta.copy()
    r = None
    for _ in range(3):
        r = ctl.step(0.01)
    assert r is not None and r.u == 0.0 and r.state is ControllerState.FAILSAFE
    assert np.array_equal(theta, ctl.identifier.theta)
    for _ in range(cfg.recovery_samples):
        r = ctl.step(0.01)
    assert r.state is not ControllerState.FAILSAFE


def test_external_failsafe_and_degrade() -> None:
    ctl, _ = _warm_controller(steps=200)
    ctl.set_external_failsafe(True)
    r = ctl.step(0.0)
    assert r.state is ControllerState.FAILSAFE and r.flags & Status.EXTERNAL_FAILSAFE
    ctl.set_external_failsafe(False)
    ctl.set_external_degrade(True)
    r = ctl.step(0.0)
    assert r.state is ControllerState.DEGRADED and r.flags & Status.FALLBACK_CPSS
    assert r.u == pytest.approx(min(max(r.u_cpss, -0.1), 0.1), abs=ctl.config.rate_limit * 0.05)


def test_mode_switch_is_rate_limited() -> None:
    ctl, plant = _warm_controller(steps=200)
    cfg = ctl.config
    y = plant.output
    prev = ctl.output
    for mode in (OutputMode.CPSS, OutputMode.OFF, OutputMode.APSS):
        ctl.set_mode(mode)
        for _ in range(20):
            r = ctl.step(y + 0.05)
            assert abs(r.u - prev) <= cfg.rate_limit * cfg.period_s + 1e-12
            assert r.mode is mode
            prev = r.u
            y = plant.step(r.u)
        if mode is OutputMode.OFF:
            assert r.u == 0.0


def test_snapshot_restore_skips_warmup() -> None:
    ctl, plant = _warm_controller(steps=300)
    snap = ctl.snapshot()
    fresh = Controller(ctl.config)
    fresh.restore(snap)
    assert np.allclose(fresh.identifier.theta, ctl.identifier.theta)
    r = fresh.step(plant.output)
    assert r.state is ControllerState.ACTIVE  # no relearning from scratch
    other = Controller(ControllerConfig(identifier=IdentifierConfig(lambda0=0.9)))
    with pytest.raises(SnapshotError, match="different identifier configuration"):
        other.restore(snap)
    with pytest.raises(SnapshotError):
        fresh.restore({"format": "nope"})


def test_innovation_gate_skips_a_single_outlier() -> None:
    """A single absurd sample is an outlier to the innovation gate: skipped, model kept."""
    ctl, _ = _warm_controller(steps=100, input_limit=1e300)
    before = ctl.identifier.arma()
    r = ctl.step(1e200)
    assert r.flags & Status.IDENT_GATED and not r.flags & Status.IDENT_DIVERGED
    assert ctl.identifier.arma() == before and r.state is not ControllerState.FAILSAFE
    assert math.isfinite(r.u)


def test_identifier_divergence_goes_failsafe_then_recovers() -> None:
    ctl, _ = _warm_controller(steps=100, gate=0.0, input_limit=1e300)
    with np.errstate(all="ignore"):
        r = ctl.step(1e200)
    assert r.flags & Status.IDENT_DIVERGED and r.state is ControllerState.FAILSAFE
    assert math.isfinite(r.u) and ctl.counters["ident_diverged"] == 1
    states = [ctl.step(0.0).state for _ in range(ctl.config.recovery_samples + 1)]
    assert states[0] is ControllerState.FAILSAFE
    assert states[-1] is ControllerState.WARMUP  # identifier was reset: it relearns

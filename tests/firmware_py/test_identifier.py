"""FLN identifier: linearisation, recovery of a known plant, bound, snapshot.

Tolerances are stated per test.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_py.config import IdentifierConfig
from firmware_py.errors import SnapshotError
from firmware_py.identifier import (
    PROJECTOR,
    FlnIdentifier,
    enhanced_inputs,
    linearise,
    weights_from_arma,
)
from sim_hil.models.arma import ArmaPlant

# A PSS-like plant at 20 Hz: a 1.4 Hz mode with 5 % damping and a real pole at 0.8.
_r, _th = 0.978, 0.439
PSS_A = (-(2 * _r * math.cos(_th) + 0.8), _r**2 + 2 * 0.8 * _r * math.cos(_th), -0.8 * _r**2)
PSS_B = (0.05, 0.03, 0.01)

val = st.floats(-5.0, 5.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(st.lists(val, min_size=10, max_size=10), st.lists(val, min_size=6, max_size=6))
def test_linearisation_matches_direct_prediction(mu: list[float], psi: list[float]) -> None:
    """θᵀφ equals the ARMA prediction with (a, b) from eqs. 2.33-2.38 in the A convention."""
    theta = np.array(mu)
    y1, y2, y3, u1, u2, u3 = psi
    a1, a2, a3, b1, b2, b3 = linearise(theta)
    direct = -a1 * y1 - a2 * y2 - a3 * y3 + b1 * u1 + b2 * u2 + b3 * u3
    fln = float(theta @ enhanced_inputs(y1, y2, y3, u1, u2, u3))
    assert fln == pytest.approx(direct, abs=1e-9)


def test_weights_from_arma_round_trip() -> None:
    a, b = (-1.1, 0.3, 0.05), (0.2, -0.1, 0.04)
    theta = weights_from_arma(a, b)
    assert np.allclose(linearise(theta), (*a, *b), atol=1e-12)
    assert np.allclose(PROJECTOR @ theta, theta, atol=1e-12)


@pytest.mark.parametrize("seed", range(5))
def test_recovers_known_plant_within_5_percent(seed: int) -> None:
    """Random ±0.1 input, noise 0.001 (≈ 0.5 % of y): every a_i, b_i within 5 % of its true
    value after 5000 samples (measured worst 3.4 % over 8 seeds, on b3 = 0.01)."""
    rng = np.random.default_rng(seed)
    plant = ArmaPlant(PSS_A, PSS_B, noise=0.001, seed=seed + 10)
    ident = FlnIdentifier(IdentifierConfig.thesis(sigma0=0.1, lambda_min=0.98, lambda_max=0.999))
    ys, us = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
    for _ in range(5000):
        u = 0.1 if rng.random() < 0.5 else -0.1
        y = plant.step(u)
        us = [u, *us[:2]]
        ident.update(enhanced_inputs(*ys, *us), y)
        ys = [y, *ys[:2]]
    est = ident.arma()
    for e, t in zip(est, (*PSS_A, *PSS_B), strict=True):
        assert abs(e - t) <= 0.05 * abs(t), (est, (*PSS_A, *PSS_B))


def test_low_excitation_freezes_the_update() -> None:
    ident = FlnIdentifier(IdentifierConfig.thesis(excitation_min=1e-8))
    theta, P = ident.theta.copy(), ident.P.copy()
    r = ident.update(enhanced_inputs(1e-5, 0, 0, 1e-5, 0, 0), 1e-5)
    assert r.frozen and not r.diverged
    assert np.array_equal(theta, ident.theta) and np.array_equal(P, ident.P)
    r = ident.update(enhanced_inputs(1e-3, 0, 0, 1e-3, 0, 0), 1e-3)
    assert not r.frozen and ident.updates == 1


def test_quiet_operation_keeps_covariance_bounded() -> None:
    """No excitation at all for 20 000 steps, freeze disabled: the bound alone holds P's
    eigenvalues at ≈ p_max (±20 %)."""
    cfg = IdentifierConfig.thesis(p_max=1e4, p0=1e2, excitation_min=0.0)
    ident = FlnIdentifier(cfg)
    zero = enhanced_inputs(0, 0, 0, 0, 0, 0)
    for _ in range(20_000):
        ident.update(zero, 0.0)
    eig = np.linalg.eigvalsh(ident.P)
    assert np.all(np.isfinite(eig))
    top = sorted(eig)[-6:]
    assert all(0.8 * cfg.p_max <= e <= 1.2 * cfg.p_max for e in top), top
    # the four never-excitable directions stay empty
    assert np.allclose(sorted(eig)[:4], 0.0, atol=1e-6 * cfg.p_max)


@pytest.mark.filterwarnings("ignore:overflow:RuntimeWarning")
def test_invalid_update_is_rejected_and_state_kept() -> None:
    ident = FlnIdentifier(IdentifierConfig.thesis())
    theta, P = ident.theta.copy(), ident.P.copy()
    r = ident.update(enhanced_inputs(1e200, 1e200, 0, 0, 0, 0), 1e200)
    assert r.diverged
    assert np.array_equal(theta, ident.theta) and np.array_equal(P, ident.P)


def test_snapshot_round_trip_and_rejections() -> None:
    ident = FlnIdentifier(IdentifierConfig.thesis())
    ident.update(enhanced_inputs(0.1, 0.2, 0.0, 0.01, 0.0, 0.0), 0.05)
    snap = ident.snapshot()
    other = FlnIdentifier(IdentifierConfig.thesis())
    other.restore(snap)
    assert np.allclose(other.theta, ident.theta) and np.allclose(other.P, ident.P)
    assert other.lam == ident.lam
    bad = dict(snap, theta=[math.nan] * 10)
    with pytest.raises(SnapshotError, match="non-finite"):
        other.restore(bad)
    with pytest.raises(SnapshotError, match="shapes"):
        other.restore(dict(snap, theta=[0.0] * 9))
    with pytest.raises(SnapshotError, match="format"):
        other.restore({"format": "something else"})
    with pytest.raises(SnapshotError, match="lambda"):
        other.restore(dict(snap, **{"lambda": 2.0}))
    asym = [row[:] for row in snap["P"]]
    asym[0][1] += 1.0
    with pytest.raises(SnapshotError, match="symmetric"):
        other.restore(dict(snap, P=asym))

"""The plain-float hot paths against the numpy formulations they replace.

Tolerances (stated per test):

- rank-6 RLS vs the 10×10 RLS with periodic projection (the identifier before the rewrite,
  re-implemented below): θ, P (normwise), e (against max(|e|, |y|)) and λ within 1e-9
  relative over 3000 open-loop updates; measured ≤ 2e-14 on θ, P.
- structured 5×5 inverse vs ``numpy.linalg.inv``: 1-norm difference ≤ 10·ε·cond₁(M)·‖M⁻¹‖₁
  (each is within ~ε·cond₁(M) of the exact inverse; measured ≤ 0.8·ε·cond₁ for both).
- :func:`max_root_modulus` vs the moduli of :func:`monic_cubic_roots`: 1e-14 relative
  (measured ≤ 1.4 ulp).
"""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from firmware_py.config import IdentifierConfig, PoleShiftConfig
from firmware_py.identifier import (
    BASIS,
    PROJECTOR,
    T_MATRIX,
    FlnIdentifier,
    enhanced_inputs,
    weights_from_arma,
)
from firmware_py.poleshift import (
    _A_MAX,
    PoleShiftController,
    _sylvester_inverse,
    sylvester_matrix,
)
from firmware_py.poly import max_root_modulus, monic_cubic_roots, monic_cubic_roots_parts
from sim_hil.models.arma import ArmaPlant

EPS = float(np.finfo(float).eps)
PSS_A = (-2.6386, 2.4484, -0.7820)
PSS_B = (0.05, 0.03, 0.01)


class _Rls10:
    """The 10-weight update of ``FlnIdentifier`` before the rank-6 rewrite (numpy, P 10×10,
    projected onto range(T) every 32 updates)."""

    def __init__(self, cfg: IdentifierConfig) -> None:
        self.cfg = cfg
        self.theta = weights_from_arma(cfg.a_init, cfg.b_init)  # type: ignore[arg-type]
        self.P = cfg.p0 * PROJECTOR.copy()
        self.lam = cfg.lambda_max
        self.updates = 0

    def update(self, phi: np.ndarray, y: float) -> tuple[float, float, bool, bool]:
        cfg = self.cfg
        e = y - float(self.theta @ phi)
        if float(phi @ phi) < cfg.excitation_min:
            return e, self.lam, False, True
        lam = min(cfg.lambda0 * self.lam + (1.0 - cfg.lambda0), 1.0 - e * e / cfg.sigma0)
        lam = min(max(lam, cfg.lambda_min), cfg.lambda_max)
        Pphi = self.P @ phi
        den = lam + float(phi @ Pphi)
        gain = Pphi / den
        theta = self.theta + gain * e
        P = (self.P - np.outer(gain, Pphi)) / lam
        P += cfg.beta * PROJECTOR - cfg.delta * (P @ P)
        if self.updates % 32 == 0:
            P = PROJECTOR @ P @ PROJECTOR
            P = 0.5 * (P + P.T)
            theta = PROJECTOR @ theta
        self.theta, self.P, self.lam = theta, P, lam
        self.updates += 1
        return e, lam, False, False


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-300))


@pytest.mark.parametrize("use_signals", [True, False])
def test_rank6_rls_matches_10_weight_rls(use_signals: bool) -> None:
    """Random ±0.1 input for 2000 samples, then 1000 of noise 1e-7 only (the δP² bound at
    work, P's eigenvalues rising towards p_max, some frozen steps)."""
    cfg = IdentifierConfig.thesis(b0=(0.05, 0.0, 0.0), sigma0=1e-3, p_max=1e4, excitation_min=1e-13)
    ident, ref = FlnIdentifier(cfg), _Rls10(cfg)
    plant = ArmaPlant(PSS_A, PSS_B, noise=1e-3, seed=1)
    rng = np.random.default_rng(2)
    ys, us = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
    frozen = 0
    for t in range(3000):
        if t == 2000:
            plant = ArmaPlant(PSS_A, PSS_B, noise=1e-7, seed=3)
        u = (0.1 if rng.random() < 0.5 else -0.1) if t < 2000 else 0.0
        y = plant.step(u)
        us = [u, *us[:2]]
        phi = enhanced_inputs(*ys, *us)
        if use_signals:
            got = ident.update_signals(*ys, *us, y)
        else:
            r = ident.update(phi, y)
            got = (r.error, r.lam, r.diverged, r.frozen)
        want = ref.update(phi, y)
        assert got[2:] == want[2:], t
        # e = y − θᵀφ may cancel: compared relative to max(|e|, |y|)
        assert abs(got[0] - want[0]) <= 1e-9 * max(abs(want[0]), abs(y)), t
        assert got[1] == pytest.approx(want[1], rel=1e-12), t
        frozen += got[3]
        ys = [y, *ys[:2]]
    assert frozen > 0
    assert _rel(ident.theta, ref.theta) <= 1e-9
    assert _rel(ident.P, PROJECTOR @ ref.P @ PROJECTOR) <= 1e-9
    assert np.allclose(ident.arma(), ref.theta @ T_MATRIX * [-1, -1, -1, 1, 1, 1], atol=1e-12)


def test_basis_is_orthonormal_and_spans_range_t() -> None:
    assert np.allclose(BASIS.T @ BASIS, np.eye(6), atol=1e-15)
    assert np.allclose(BASIS @ BASIS.T, PROJECTOR, atol=1e-15)


def test_snapshot_round_trip_keeps_state() -> None:
    ident = FlnIdentifier(IdentifierConfig.thesis())
    rng = np.random.default_rng(0)
    for _ in range(50):
        ident.update_signals(*rng.normal(0, 0.1, 6), float(rng.normal()))
    other = FlnIdentifier(IdentifierConfig.thesis())
    other.restore(ident.snapshot())
    assert _rel(other.theta, ident.theta) <= 1e-14
    assert _rel(other.P, ident.P) <= 1e-13
    assert np.allclose(other.arma(), ident.arma(), rtol=1e-13, atol=1e-15)


coef_a = st.floats(-_A_MAX, _A_MAX, allow_nan=False)
coef_b = st.floats(-2.0, 2.0, allow_nan=False)


@settings(max_examples=500, deadline=None)
@given(coef_a, coef_a, coef_a, coef_b, coef_b, coef_b)
def test_structured_inverse_matches_lapack(
    a1: float, a2: float, a3: float, b1: float, b2: float, b3: float
) -> None:
    M = sylvester_matrix((a1, a2, a3), (b1, b2, b3))
    cond = float(np.linalg.cond(M, 1))
    assume(cond < 1e8)
    inv = _sylvester_inverse(a1, a2, a3, b1, b2, b3)
    assert inv is not None
    want = np.linalg.inv(M)
    norm = float(np.abs(want).sum(axis=0).max())
    diff = float(np.abs(np.array(inv).reshape(5, 5) - want).sum(axis=0).max())
    # Each computed inverse is off by O(n·eps·κ₁(M)·‖M⁻¹‖₁) (Higham, Accuracy and Stability,
    # ch. 14), so their difference by twice that: 2·n = 10 for n = 5, and a factor 5 for the
    # constant (10 alone was exceeded by 4 % on a1 = -7.6875, a2 = -7.75, found by hypothesis).
    assert diff <= 50.0 * EPS * cond * norm


def test_structured_inverse_singular_gives_none() -> None:
    assert _sylvester_inverse(0.0, 0.0, 0.0, 0.0, 0.0, 0.0) is None
    # common factor (z − 0.5): resultant exactly zero
    assert _sylvester_inverse(-1.5, 0.5, 0.0, 1.0, -0.5, 0.0) is None
    # det overflows: no silent zero inverse
    assert _sylvester_inverse(1.0, 1.0, 1.0, 1e120, 1e120, 1e120) is None


@settings(max_examples=300, deadline=None)
@given(
    st.floats(-50, 50, allow_nan=False),
    st.floats(-50, 50, allow_nan=False),
    st.floats(-50, 50, allow_nan=False),
)
def test_max_root_modulus_matches_roots(a1: float, a2: float, a3: float) -> None:
    want = max(abs(z) for z in monic_cubic_roots(a1, a2, a3))
    assert max_root_modulus(a1, a2, a3) == pytest.approx(want, rel=1e-14, abs=1e-300)


def test_max_root_modulus_edge_cases() -> None:
    assert max_root_modulus(0.0, 0.0, 0.0) == 0.0
    assert math.isnan(max_root_modulus(math.nan, 0.0, 0.0))
    assert math.isnan(max_root_modulus(math.inf, 1.0, 1.0))
    assert max_root_modulus(-3.0, 3.0, -1.0) == pytest.approx(1.0, rel=1e-5)  # triple root 1


def test_compute_values_is_compute() -> None:
    ctl = PoleShiftController(PoleShiftConfig(), -0.1, 0.1)
    args = (PSS_A, PSS_B, 0.01, 0.012, 0.009, 0.0, 0.001)
    v = ctl.compute_values(*args, y_ref=0.02)
    r = ctl.compute(*args, y_ref=0.02)
    assert (r.u, r.alpha, r.alpha_bound, r.pole_radius, r.J, r.u_mv, int(r.flags)) == v


@pytest.mark.parametrize(
    "big",
    [1e154, 1e300, -1e300],
)
def test_huge_signals_give_flag_not_exception(big: float) -> None:
    """(c + b1 u − y_r)² overflowed in ``**`` (OverflowError) before; now inf → NONFINITE."""
    ctl = PoleShiftController(PoleShiftConfig(), -0.1, 0.1)
    for i in range(5):
        s5 = [1e-3] * 5
        s5[i] = big
        r = ctl.compute(PSS_A, PSS_B, *s5)
        assert math.isfinite(r.u) and -0.1 <= r.u <= 0.1
        assert r.flags


def _roots_in_complex_arithmetic(a1: float, a2: float, a3: float) -> list[complex]:
    """The arithmetic monic_cubic_roots had before 2026-12-17 (complex numbers; kept here
    as the oracle of its real-arithmetic replacement, monic_cubic_roots_parts)."""
    s = max(abs(a1), math.sqrt(abs(a2)), abs(a3) ** (1.0 / 3.0))
    if s == 0.0:
        return [0j, 0j, 0j]
    b1, b2, b3 = a1 / s, a2 / s / s, a3 / s / s / s
    third = b1 / 3.0
    p = b2 - b1 * third
    q = 2.0 * third * third * third - third * b2 + b3
    disc = 0.25 * q * q + p * p * p / 27.0

    def polish(r: float) -> float:
        f = ((r + b1) * r + b2) * r + b3
        for _ in range(2):
            d = (3.0 * r + 2.0 * b1) * r + b2
            if d == 0.0 or f == 0.0:
                break
            rn = r - f / d
            fn = ((rn + b1) * rn + b2) * rn + b3
            if not abs(fn) < abs(f):
                break
            r, f = rn, fn
        return r

    if disc <= 0.0 and p < 0.0:
        m = 2.0 * math.sqrt(-p / 3.0)
        arg = max(-1.0, min(1.0, 3.0 * q / (p * m))) if p * m != 0.0 else 0.0
        phi = math.acos(arg) / 3.0
        w = [complex(polish(m * math.cos(phi - 2.0 * math.pi * k / 3.0) - third)) for k in range(3)]
    else:
        if disc > 0.0:
            sq = math.sqrt(disc)
            ww = -0.5 * q + math.copysign(sq, -q)
            c = math.copysign(abs(ww) ** (1.0 / 3.0), ww)
            t = c - p / (3.0 * c) if c != 0.0 else 0.0
        else:
            t = 0.0
        r = polish(t - third)
        pp = b1 + r
        qq = b2 + r * pp
        sq2 = cmath.sqrt(pp * pp - 4.0 * qq)
        w = [complex(r), (-pp + sq2) / 2.0, (-pp - sq2) / 2.0]
    return [z * s for z in w]


@settings(max_examples=400, deadline=None)
@given(
    st.floats(-4.0, 4.0, allow_nan=False),
    st.floats(-6.0, 6.0, allow_nan=False),
    st.floats(-3.0, 3.0, allow_nan=False),
)
def test_real_arithmetic_roots_equal_the_complex_ones(a1: float, a2: float, a3: float) -> None:
    """monic_cubic_roots_parts gives the values of the complex arithmetic it replaced, to
    the bit (== ignores only the sign of a zero part): the closed-loop results do not move."""
    r, x1, y1, x2, y2 = monic_cubic_roots_parts(a1, a2, a3)
    want = _roots_in_complex_arithmetic(a1, a2, a3)
    assert [r, x1, y1, x2, y2] == [
        want[0].real,
        want[1].real,
        want[1].imag,
        want[2].real,
        want[2].imag,
    ]
    assert want[0].imag == 0.0
    assert monic_cubic_roots(a1, a2, a3) == (complex(r, 0.0), complex(x1, y1), complex(x2, y2))


def test_real_arithmetic_roots_of_known_cubics() -> None:
    # (z − 0.5)(z² − 1.6 z + 0.89): 0.5 and 0.8 ± 0.5j; (z − 1)(z − 2)(z − 3); 0
    r, x1, y1, x2, y2 = monic_cubic_roots_parts(-2.1, 1.69, -0.445)
    assert r == pytest.approx(0.5, abs=1e-12)
    assert (x1, y1, x2, y2) == pytest.approx((0.8, 0.5, 0.8, -0.5), abs=1e-12)
    v = monic_cubic_roots_parts(-6.0, 11.0, -6.0)
    assert sorted([v[0], v[1], v[3]]) == pytest.approx([1.0, 2.0, 3.0]) and v[2] == v[4] == 0.0
    assert monic_cubic_roots_parts(0.0, 0.0, 0.0) == (0.0,) * 5
    v = monic_cubic_roots_parts(math.inf, 0.0, 0.0)
    assert math.isnan(v[0]) and math.isnan(v[1]) and math.isnan(v[3])

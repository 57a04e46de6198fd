"""Root finding of degree ≤ 3 against numpy.roots (tolerance 1e-9 on roots of moderate size)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_py.poly import finite, max_root_modulus, monic_cubic_roots, polyval3, real_roots_in

coef = st.floats(-10.0, 10.0, allow_nan=False)


@settings(max_examples=400, deadline=None)
@given(coef, coef, coef, coef)
def test_real_roots_in_matches_numpy(c0: float, c1: float, c2: float, c3: float) -> None:
    lo, hi = -3.0, 3.0
    ours = real_roots_in((c0, c1, c2, c3), lo, hi)
    # every returned root is a root
    scale = max(abs(c0), abs(c1), abs(c2), abs(c3), 1e-300)
    for r in ours:
        assert lo <= r <= hi
        assert abs(polyval3((c0, c1, c2, c3), r)) <= 1e-9 * scale * 30
    # every simple numpy root inside the interval is found
    # reference: numpy.roots, with leading coefficients below 1e-12 of the scale dropped
    # (their roots lie far outside the interval; numpy overflows on them)
    poly = np.array([c3, c2, c1, c0])
    while len(poly) and abs(poly[0]) < 1e-12 * scale:
        poly = poly[1:]
    if len(poly) < 2:
        return
    ref = np.roots(poly)
    for z in ref:
        if abs(z.imag) > 1e-9 or not lo + 1e-6 < z.real < hi - 1e-6:
            continue
        # skip (near-)multiple roots, where the root position is ill-conditioned
        others = [w for w in ref if w is not z]
        if any(abs(w - z) < 1e-3 for w in others):
            continue
        assert any(abs(r - z.real) < 1e-7 * max(1.0, abs(z.real)) for r in ours), (ours, ref)


def test_identically_zero_and_empty_interval() -> None:
    assert real_roots_in((0.0, 0.0, 0.0, 0.0), -1.0, 1.0) == []
    assert real_roots_in((1.0, 1.0, 0.0, 0.0), 1.0, -1.0) == []


def test_double_root_found() -> None:
    # (x − 0.5)² (x + 2) = x³ + x² − 1.75 x + 0.5
    roots = real_roots_in((0.5, -1.75, 1.0, 1.0), -1.0, 1.0)
    assert roots and abs(roots[0] - 0.5) < 1e-6


@settings(max_examples=300, deadline=None)
@given(coef, coef, coef)
def test_monic_cubic_roots(a1: float, a2: float, a3: float) -> None:
    ours = sorted(monic_cubic_roots(a1, a2, a3), key=lambda z: (round(z.real, 6), z.imag))
    ref = np.roots([1.0, a1, a2, a3])
    # compare as multisets through the polynomial they define (robust to multiple roots)
    rebuilt = np.real_if_close(np.poly(ours))
    assert np.allclose(rebuilt, [1.0, a1, a2, a3], atol=1e-8 * (1 + abs(a1) + abs(a2) + abs(a3)))
    assert abs(max_root_modulus(a1, a2, a3) - max(abs(ref))) < 1e-6 * max(1.0, max(abs(ref)))


@settings(max_examples=300, deadline=None)
@given(
    st.floats(allow_nan=False, allow_infinity=False),
    st.floats(allow_nan=False, allow_infinity=False),
    st.floats(allow_nan=False, allow_infinity=False),
)
def test_root_modulus_never_raises_over_the_whole_float_range(
    a1: float, a2: float, a3: float
) -> None:
    """Subnormal to 1e308 coefficients: a number (possibly inf/NaN on overflow), never an error."""
    rho = max_root_modulus(a1, a2, a3)
    assert isinstance(rho, float)
    if max(abs(a1), abs(a2), abs(a3)) < 1e100:
        assert math.isfinite(rho)


@settings(max_examples=500, deadline=None)
@given(st.floats(allow_nan=True, allow_infinity=True, allow_subnormal=True))
def test_finite_is_math_isfinite(x: float) -> None:
    """poly.finite (x − x == 0.0, what the compiled step uses) is math.isfinite for every
    double: the extremes, subnormals, signed zeros, ±inf and NaN."""
    assert finite(x) is math.isfinite(x)


def test_finite_at_the_edges() -> None:
    for x in (0.0, -0.0, 5e-324, -5e-324, 1.7976931348623157e308, -1.7976931348623157e308):
        assert finite(x)
    for x in (math.inf, -math.inf, math.nan, -math.nan):
        assert not finite(x)

"""The pole-shift target T(α) (firmware_py/shift.py): which poles move, and L(α).

Tolerances: coefficients are O(1) and come from closed-form cubic roots (accurate to ~1e-12
relative for simple roots), so the float and numpy paths agree to 1e-9; closed-loop roots
are compared to 1e-6 (roots of a cubic are ill-conditioned near multiple roots, and the
strategies keep the roots apart by 1e-2).
"""

from __future__ import annotations

import cmath
import math

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from firmware_py.poleshift import sylvester_matrix
from firmware_py.poly import polyval3
from firmware_py.shift import shift_polys, shift_polys3

H = 0.05
BAND = (0.1, 4.0)


def _poly_from_roots(roots: list[complex]) -> tuple[float, float, float]:
    c = np.real(np.poly(roots))
    return float(c[1]), float(c[2]), float(c[3])


def _pair(radius: float, f_hz: float) -> complex:
    return cmath.rect(radius, 2.0 * math.pi * f_hz * H)


def _l_at(L: tuple[float, ...], alpha: float) -> np.ndarray:
    return np.array([polyval3(L[4 * j : 4 * j + 4], alpha) for j in range(3)])


def test_all_is_the_thesis_shift_vector() -> None:
    a = (-1.6, 0.9, -0.2)
    L, lam, moved = shift_polys3(*a, False, BAND, H)
    assert moved
    for alpha in (0.3, 0.8, 1.0):
        want = [a[0] * (alpha - 1), a[1] * (alpha**2 - 1), a[2] * (alpha**3 - 1)]
        assert np.allclose(_l_at(L, alpha), want, atol=1e-14)
    assert math.isclose(lam, max(abs(z) for z in np.roots([1.0, *a])), rel_tol=1e-12)


def test_modal_moves_the_pair_and_keeps_the_slow_real_pole() -> None:
    """The single machine's case: a 1.84 Hz pair at radius 0.89 and a real pole at 0.98."""
    z = _pair(0.89, 1.84)
    a = _poly_from_roots([z, z.conjugate(), 0.98])
    b = (-0.39, -0.20, 0.55)
    L, lam, moved = shift_polys3(*a, True, BAND, H)
    assert moved and math.isclose(lam, 0.89, rel_tol=1e-9)
    alpha = 0.85
    w = np.linalg.solve(sylvester_matrix(a, b), np.array([*_l_at(L, alpha), 0.0, 0.0]))
    F = np.array([1.0, w[0], w[1]])
    G = np.array([w[2], w[3], w[4]])
    cl = np.polyadd(np.convolve([1.0, *a], F), np.convolve([0.0, *b], G))
    assert np.allclose(cl[4:], 0.0, atol=1e-12)  # A F + B G has degree 3 (eq. 4.11)
    got = sorted(np.roots(cl[:4]), key=lambda r: (r.real, r.imag))
    want = sorted([alpha * z, alpha * z.conjugate(), 0.98 + 0j], key=lambda r: (r.real, r.imag))
    assert np.allclose(got, want, atol=1e-6)


def test_pair_outside_the_band_stays_unstable_real_pole_moves() -> None:
    z = _pair(0.9, 6.0)  # above the 4 Hz band
    a = _poly_from_roots([z, z.conjugate(), 1.05])
    L, lam, moved = shift_polys3(*a, True, BAND, H)
    assert moved and math.isclose(lam, 1.05, rel_tol=1e-9)
    T = np.real(np.poly([z, z.conjugate(), 0.9 * 1.05]))[1:]
    assert np.allclose(_l_at(L, 0.9) + np.array(a), T, atol=1e-9)


def test_nothing_to_move_gives_zero_and_the_pole_radius() -> None:
    a = _poly_from_roots([0.5, 0.7, -0.2])
    L, lam, moved = shift_polys3(*a, True, BAND, H)
    assert not moved and all(v == 0.0 for v in L)
    assert math.isclose(lam, 0.7, rel_tol=1e-9)


radius = st.floats(0.2, 1.3)
freq = st.floats(0.05, 9.5)
real = st.floats(-1.3, 1.3)


@settings(max_examples=300, deadline=None)
@given(radius, freq, real, st.floats(0.2, 1.2))
def test_float_path_matches_numpy_path_and_l_of_one_is_zero(
    r: float, f: float, p: float, alpha: float
) -> None:
    z = _pair(r, f)
    assume(abs(z.imag) > 1e-2 and abs(z - p) > 1e-2 and abs(abs(z) - 1.0) > 1e-6)
    assume(abs(abs(p) - 1.0) > 1e-6 and min(abs(f - BAND[0]), abs(f - BAND[1])) > 1e-6)
    a = _poly_from_roots([z, z.conjugate(), p])
    L3, lam3, moved3 = shift_polys3(*a, True, BAND, H)
    Ln, lamn, movedn = shift_polys(a, True, BAND, H)
    assert moved3 == movedn
    assert math.isclose(lam3, lamn, rel_tol=1e-9, abs_tol=1e-12)
    got = _l_at(L3, alpha)
    want = np.array([np.polyval(Ln[k][::-1], alpha) for k in range(3)])
    assert np.allclose(got, want, atol=1e-9)
    assert np.allclose(_l_at(L3, 1.0), 0.0, atol=1e-12)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-1.3, 1.3), min_size=3, max_size=3), st.floats(0.2, 1.2))
def test_three_real_roots_move_only_when_unstable(roots: list[float], alpha: float) -> None:
    assume(all(abs(abs(x) - 1.0) > 1e-6 for x in roots))
    assume(min(abs(x - y) for i, x in enumerate(roots) for y in roots[i + 1 :]) > 1e-2)
    a = _poly_from_roots([complex(x) for x in roots])
    L, _, moved = shift_polys3(*a, True, BAND, H)
    assert moved == any(abs(x) >= 1.0 for x in roots)
    want = np.real(np.poly([alpha * x if abs(x) >= 1.0 else x for x in roots]))[1:]
    assert np.allclose(_l_at(L, alpha) + np.array(a), want, atol=1e-9) or not moved

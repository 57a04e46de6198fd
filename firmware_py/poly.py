"""Real roots and root moduli of polynomials of degree ≤ 3, in plain floats.

The pole-shift controller needs, every sampling period, the real roots of a few cubics in α
(eq. 4.15) inside an interval and the largest root modulus of A(z⁻¹) (eq. 4.21). ``numpy.roots``
costs tens of microseconds per call (an eigenvalue problem); these routines cost a few and do
not divide by a leading coefficient that may be tiny, so degenerate cubics (k3 ≈ 0) need no
special case.

Method: the derivative's real roots (closed form, a quadratic) split the interval into
monotone pieces; a piece whose end values differ in sign holds exactly one root, found by
Newton's method safeguarded by bisection. Roots are accurate to ``ROOT_XTOL`` in the
argument (absolute) or to an exact zero of the polynomial value.

Coefficients are in ascending order: ``c = (c0, c1, c2, c3)`` means c0 + c1 x + c2 x² + c3 x³.
"""

from __future__ import annotations

import cmath
import math
from collections.abc import Sequence

ROOT_XTOL = 1e-13
"""Absolute tolerance on a root's position (the bracket width at which iteration stops)."""

_MAX_ITER = 100


def polyval3(c: Sequence[float], x: float) -> float:
    """Evaluate c0 + c1 x + c2 x² + c3 x³ by Horner's rule."""
    return ((c[3] * x + c[2]) * x + c[1]) * x + c[0]


def _dpolyval3(c: Sequence[float], x: float) -> float:
    return (3.0 * c[3] * x + 2.0 * c[2]) * x + c[1]


def critical_points(c: Sequence[float], lo: float, hi: float) -> list[float]:
    """Real roots of the derivative c1 + 2 c2 x + 3 c3 x² strictly inside (lo, hi), sorted."""
    qa, qb, qc = 3.0 * c[3], 2.0 * c[2], c[1]
    out: list[float] = []
    scale = max(abs(qa), abs(qb), abs(qc))
    if scale == 0.0:
        return out
    if abs(qa) <= 1e-14 * scale:
        if qb != 0.0:
            out.append(-qc / qb)
    else:
        disc = qb * qb - 4.0 * qa * qc
        if disc >= 0.0:
            # Numerically stable quadratic formula (no cancellation).
            sq = math.sqrt(disc)
            q = -0.5 * (qb + math.copysign(sq, qb))
            out.append(q / qa)
            if q != 0.0:
                out.append(qc / q)
    return sorted(x for x in out if lo < x < hi)


def _root_in_bracket(c: Sequence[float], lo: float, hi: float, flo: float) -> float:
    """The single root in [lo, hi] of a polynomial monotone there, with f(lo) = flo."""
    x = 0.5 * (lo + hi)
    for _ in range(_MAX_ITER):
        fx = polyval3(c, x)
        if fx == 0.0:
            return x
        if (fx < 0.0) == (flo < 0.0):
            lo, flo = x, fx
        else:
            hi = x
        if hi - lo <= ROOT_XTOL:
            break
        d = _dpolyval3(c, x)
        xn = x - fx / d if d != 0.0 else lo - 1.0
        # Newton step only while it stays strictly inside the bracket; else bisect.
        x = xn if lo < xn < hi else 0.5 * (lo + hi)
    return x


def real_roots_in(c: Sequence[float], lo: float, hi: float) -> list[float]:
    """Real roots of c0 + c1 x + c2 x² + c3 x³ in the closed interval [lo, hi], sorted.

    A root of even multiplicity (a touch without a sign change) is returned when it sits at
    a critical point where the polynomial is zero to within 1e-14 of the coefficient scale.
    An identically zero polynomial has no isolated roots and returns ``[]``.
    """
    if not lo <= hi:
        return []
    pts = [lo, *critical_points(c, lo, hi), hi]
    vals = [polyval3(c, x) for x in pts]
    scale = max(abs(c[0]), abs(c[1]), abs(c[2]), abs(c[3]))
    if scale == 0.0:
        return []
    roots: list[float] = []
    for i in range(len(pts) - 1):
        a, b = pts[i], pts[i + 1]
        fa, fb = vals[i], vals[i + 1]
        if fa == 0.0:
            roots.append(a)
        elif fb != 0.0 and (fa < 0.0) != (fb < 0.0):
            roots.append(_root_in_bracket(c, a, b, fa))
    if vals[-1] == 0.0:
        roots.append(hi)
    # Tangent (double) roots at interior critical points.
    tol = 1e-14 * scale
    for x, fx in zip(pts[1:-1], vals[1:-1], strict=True):
        if fx != 0.0 and abs(fx) <= tol:
            roots.append(x)
    roots.sort()
    return roots


def monic_cubic_roots(a1: float, a2: float, a3: float) -> tuple[complex, complex, complex]:
    """The three roots of z³ + a1 z² + a2 z + a3 (the poles of A(z⁻¹), eq. 4.2).

    One real root is found by bracketing (a monic cubic changes sign on [−B, B] with the
    Cauchy bound B = 1 + max|a_i|), the other two from the deflated quadratic.
    """
    c = (a3, a2, a1, 1.0)
    bound = 1.0 + max(abs(a1), abs(a2), abs(a3))
    real = real_roots_in(c, -bound, bound)
    r = max(real, key=abs) if real else 0.0  # deflate by the largest: backward stable
    # z³ + a1 z² + a2 z + a3 = (z − r)(z² + p z + q)
    p = a1 + r
    q = a2 + r * p
    disc = cmath.sqrt(p * p - 4.0 * q)
    z1 = (-p + disc) / 2.0
    z2 = (-p - disc) / 2.0
    return complex(r), z1, z2


def max_root_modulus(a1: float, a2: float, a3: float) -> float:
    """Largest |z| over the roots of z³ + a1 z² + a2 z + a3 (λ of eq. 4.21)."""
    return max(abs(z) for z in monic_cubic_roots(a1, a2, a3))

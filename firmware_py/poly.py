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

import math
from collections.abc import Sequence
from typing import Final

ROOT_XTOL: Final = 1e-13
"""Absolute tolerance on a root's position (the bracket width at which iteration stops)."""

_MAX_ITER: Final = 100


def finite(x: float) -> bool:
    """``math.isfinite(x)``: x − x is +0.0 for every finite double and NaN for ±inf and NaN.

    The compiled build has no native ``math.isfinite`` (each call was a lookup of the
    function in the ``math`` module, a boxed float and a Python call); this compiles to one
    subtraction and one comparison. Exact: IEEE 754 gives x − x = +0 for finite x."""
    return x - x == 0.0


def polyval3(c: Sequence[float], x: float) -> float:
    """Evaluate c0 + c1 x + c2 x² + c3 x³ by Horner's rule."""
    return ((c[3] * x + c[2]) * x + c[1]) * x + c[0]


def _dpolyval3(c: Sequence[float], x: float) -> float:
    return (3.0 * c[3] * x + 2.0 * c[2]) * x + c[1]


def critical_points(c: Sequence[float], lo: float, hi: float) -> list[float]:
    """Real roots of the derivative c1 + 2 c2 x + 3 c3 x² strictly inside (lo, hi), sorted."""
    qa, qb, qc = 3.0 * c[3], 2.0 * c[2], c[1]
    scale = max(max(abs(qa), abs(qb)), abs(qc))  # nested: the compiled build's native max
    if scale == 0.0:
        return []
    if abs(qa) <= 1e-14 * scale:
        if qb != 0.0:
            x = -qc / qb
            return [x] if lo < x < hi else []
        return []
    disc = qb * qb - 4.0 * qa * qc
    if not disc >= 0.0:
        return []
    # Numerically stable quadratic formula (no cancellation).
    sq = math.sqrt(disc)
    q = -0.5 * (qb + math.copysign(sq, qb))
    x1 = q / qa
    if q == 0.0:
        return [x1] if lo < x1 < hi else []
    x2 = qc / q
    in1, in2 = lo < x1 < hi, lo < x2 < hi
    if in1 and in2:
        return [x1, x2] if x1 <= x2 else [x2, x1]
    if in1:
        return [x1]
    return [x2] if in2 else []


def root_in_bracket(c: Sequence[float], lo: float, hi: float, flo: float) -> float:
    """The single root in [lo, hi] of a polynomial monotone there, with f(lo) = flo ≠ 0.

    Newton's method safeguarded by bisection; stops at a bracket width of ``ROOT_XTOL``.
    """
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
    scale = max(max(max(abs(c[0]), abs(c[1])), abs(c[2])), abs(c[3]))
    if scale == 0.0:
        return []
    roots: list[float] = []
    for i in range(len(pts) - 1):
        a, b = pts[i], pts[i + 1]
        fa, fb = vals[i], vals[i + 1]
        if fa == 0.0:
            roots.append(a)
        elif fb != 0.0 and (fa < 0.0) != (fb < 0.0):
            roots.append(root_in_bracket(c, a, b, fa))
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

    Closed form on the scaled cubic: trigonometric when all three roots are real (each
    polished by two Newton steps), else Cardano's real root (polished) and the complex pair
    from the deflated quadratic. Accurate to ~1e-12
    relative for simple roots; a multiple root is accurate to about the square (double) or
    cube (triple) root of machine precision, as for any method. The arithmetic is
    :func:`monic_cubic_roots_parts`'s; this returns its parts as complex numbers.
    """
    r, x1, y1, x2, y2 = monic_cubic_roots_parts(a1, a2, a3)
    return complex(r, 0.0), complex(x1, y1), complex(x2, y2)


def monic_cubic_roots_parts(
    a1: float, a2: float, a3: float
) -> tuple[float, float, float, float, float]:
    """:func:`monic_cubic_roots` in real arithmetic: ``(r, x1, y1, x2, y2)``, the roots
    r, x1 + j y1 and x2 + j y2 (y1 = −y2 ≠ 0 for a complex pair; y1 = y2 = 0 with three real
    roots, r first). The controller's hot path (no complex objects, which a compiled build
    boxes); the same values as the complex arithmetic it replaced, up to the sign of a zero
    part (tests/firmware_py/test_fast_paths.py)."""
    # Scale z = s·w so the coefficients are O(1): no underflow or overflow in p³, q².
    s = _cubic_scale(a1, a2, a3)
    if not finite(s):
        return math.nan, math.nan, 0.0, math.nan, 0.0
    if s == 0.0:
        return 0.0, 0.0, 0.0, 0.0, 0.0
    # divide step by step: s·s·s may underflow to 0 when s is tiny
    r, x1, y1, x2, y2 = _monic_cubic_roots_scaled(a1 / s, a2 / s / s, a3 / s / s / s)
    return r * s, x1 * s, y1 * s, x2 * s, y2 * s


def _cubic_scale(a1: float, a2: float, a3: float) -> float:
    """max(|a1|, √|a2|, ∛|a3|): the roots' scale. ``math.pow`` is ``**`` for a base ≥ 0 (the
    same C ``pow``), typed float, so the compiled build calls it natively."""
    return max(max(abs(a1), math.sqrt(abs(a2))), math.pow(abs(a3), 1.0 / 3.0))


def _polish(a1: float, a2: float, a3: float, r: float) -> float:
    """Up to two Newton steps on the cubic, each kept only if it reduces |f| (near a multiple
    root the derivative vanishes and a plain step would jump away)."""
    f = ((r + a1) * r + a2) * r + a3
    for _ in range(2):
        d = (3.0 * r + 2.0 * a1) * r + a2
        if d == 0.0 or f == 0.0:
            break
        rn = r - f / d
        fn = ((rn + a1) * rn + a2) * rn + a3
        if not abs(fn) < abs(f):
            break
        r, f = rn, fn
    return r


def _monic_cubic_roots_scaled(
    a1: float, a2: float, a3: float
) -> tuple[float, float, float, float, float]:
    third = a1 / 3.0
    p = a2 - a1 * third  # depressed cubic t³ + p t + q, z = t − a1/3
    q = 2.0 * third * third * third - third * a2 + a3
    disc = 0.25 * q * q + p * p * p / 27.0
    if disc <= 0.0 and p < 0.0:
        # three real roots, trigonometric form: no deflation (a near-double root would
        # make deflation inaccurate)
        m = 2.0 * math.sqrt(-p / 3.0)
        arg = max(-1.0, min(1.0, 3.0 * q / (p * m))) if p * m != 0.0 else 0.0
        phi = math.acos(arg) / 3.0
        r0 = _polish(a1, a2, a3, m * math.cos(phi) - third)
        r1 = _polish(a1, a2, a3, m * math.cos(phi - 2.0 * math.pi / 3.0) - third)
        r2 = _polish(a1, a2, a3, m * math.cos(phi - 2.0 * math.pi * 2 / 3.0) - third)
        return r0, r1, 0.0, r2, 0.0
    if disc > 0.0:
        sq = math.sqrt(disc)
        w = -0.5 * q + math.copysign(sq, -q)  # no cancellation
        c = math.copysign(math.pow(abs(w), 1.0 / 3.0), w)
        t = c - p / (3.0 * c) if c != 0.0 else 0.0
    else:
        t = 0.0  # p ≥ 0 and disc ≤ 0: p = q = 0, a triple root
    r = _polish(a1, a2, a3, t - third)
    # one real root and a complex pair: z³ + a1 z² + a2 z + a3 = (z − r)(z² + pp z + qq)
    pp = a1 + r
    qq = a2 + r * pp
    d = pp * pp - 4.0 * qq
    if d >= 0.0:  # the quadratic's roots are real too
        sq2 = math.sqrt(d)
        return r, (-pp + sq2) / 2.0, 0.0, (-pp - sq2) / 2.0, 0.0
    sq2 = math.sqrt(-d)
    return r, -pp / 2.0, sq2 / 2.0, -pp / 2.0, -sq2 / 2.0


def max_root_modulus(a1: float, a2: float, a3: float) -> float:
    """Largest |z| over the roots of z³ + a1 z² + a2 z + a3 (λ of eq. 4.21).

    The roots of :func:`monic_cubic_roots_parts` before its final scaling (so no complex
    number): agrees with ``max(abs(z) for z in monic_cubic_roots(a1, a2, a3))`` to a few ulp
    (the same accuracy, ~1e-12 relative for simple roots).
    """
    s = _cubic_scale(a1, a2, a3)
    if not finite(s):
        return math.nan
    if s == 0.0:
        return 0.0
    # the moduli of the scaled roots, then the scale: |r|·s and hypot(x, y)·s are what the
    # closed form gave before it shared _monic_cubic_roots_scaled (hypot(x, 0) = |x|)
    r, x1, y1, x2, y2 = _monic_cubic_roots_scaled(a1 / s, a2 / s / s, a3 / s / s / s)
    return s * max(max(abs(r), math.hypot(x1, y1)), math.hypot(x2, y2))


# -- any degree (the order-n path; numpy allowed) -------------------------------------------


def polyval(c: Sequence[float], x: float) -> float:
    """Evaluate c0 + c1 x + … + c_m x^m (ascending coefficients) by Horner's rule."""
    v = 0.0
    for ci in reversed(c):
        v = v * x + ci
    return v


def _dpolyval(c: Sequence[float], x: float) -> float:
    v = 0.0
    for i in range(len(c) - 1, 0, -1):
        v = v * x + i * c[i]
    return v


def critical_points_any(c: Sequence[float], lo: float, hi: float) -> list[float]:
    """Real roots of the derivative of c (any degree) strictly inside (lo, hi), sorted.

    Degree ≤ 3 uses :func:`critical_points`; higher degrees the eigenvalues of the
    derivative's companion matrix (``numpy.roots``), keeping roots whose imaginary part is
    below 1e-9·(1 + |root|) (a tangency that rounding splits into a close complex pair is
    taken as real).
    """
    if len(c) <= 4:
        cc = [*c, 0.0, 0.0, 0.0, 0.0][:4]
        return critical_points(cc, lo, hi)
    import numpy as np

    d = [i * c[i] for i in range(len(c) - 1, 0, -1)]  # descending, for numpy.roots
    while d and d[0] == 0.0:
        d = d[1:]
    if len(d) <= 1:
        return []
    out = sorted(
        float(z.real)
        for z in np.roots(d)
        if abs(z.imag) <= 1e-9 * (1.0 + abs(z)) and lo < z.real < hi
    )
    return out


def root_in_bracket_any(c: Sequence[float], lo: float, hi: float, flo: float) -> float:
    """:func:`root_in_bracket` for any degree (the same safeguarded Newton iteration)."""
    x = 0.5 * (lo + hi)
    for _ in range(_MAX_ITER):
        fx = polyval(c, x)
        if fx == 0.0:
            return x
        if (fx < 0.0) == (flo < 0.0):
            lo, flo = x, fx
        else:
            hi = x
        if hi - lo <= ROOT_XTOL:
            break
        d = _dpolyval(c, x)
        xn = x - fx / d if d != 0.0 else lo - 1.0
        x = xn if lo < xn < hi else 0.5 * (lo + hi)
    return x

"""The pole-shift target: which poles move, and L(α) of eq. 4.11 as polynomials in α.

The thesis shifts every pole of the identified A radially by α (eq. 4.10)::

    A F + B G = T(α),   T(α) = A(α z⁻¹)                         ("all")

so the right-hand side of eq. 4.11 is L(α) = [a1(α − 1), a2(α² − 1), a3(α³ − 1), 0, 0]ᵀ.

Modal shift ("modal", the product's default) factors A = A_s · A_k into the poles that move
and the poles that stay, and places the closed loop at::

    T(α) = A_s(α z⁻¹) · A_k(z⁻¹)

A_s holds the oscillatory poles whose frequency lies in the electromechanical band
(``modal_band_hz``) and every pole with |p| ≥ 1; A_k the rest (real poles, and oscillatory
poles outside the band). Why: the identified speed and ΔP models have a slow real pole near
z = 1 (flux, exciter and governor dynamics; the washout) that a zero near z = 1 almost
cancels (Vs has no steady-state effect on speed against an infinite bus). Shifting that pole,
as A(α z⁻¹) does, needs a large, unstable controller: with the single machine's true
third-order model at α = 0.9 the controller polynomial F has a root at 2.2 and G gains of 4-6,
against 0.31 and 0.3 when only the 1.84 Hz pair moves (docs/apss.md). The
closed-loop poles are still α·p for the moved poles and the others are the plant's own, so
the stability bound of eq. 4.21 applies to the moved poles: λ is their largest modulus.

Every coefficient t_k of T(α) is a polynomial in α of degree ≤ n, so L_k(α) = t_k(α) − a_k is
too, and u(α) = Xᵀ M⁻¹ L(α) keeps the form of eq. 4.15 (a polynomial in α).

Representation: L is a tuple of n polynomials in α, each as ascending coefficients; for order
3 a flat 12-tuple (L1 c0..c3, L2 c0..c3, L3 c0..c3) in plain floats (the hot path).
"""

from __future__ import annotations

import cmath
import math
from collections.abc import Sequence
from typing import Final

import numpy as np

from firmware_py.poly import max_root_modulus, monic_cubic_roots_parts

Poly4 = tuple[float, float, float, float]
Shift12 = tuple[
    float, float, float, float, float, float, float, float, float, float, float, float
]  # fmt: skip

_TWO_PI: Final = 2.0 * math.pi
_ZERO12: Shift12 = (0.0,) * 12  # not Final: mypyc 2.4 leaves a Final RTuple from `*` unset


UNIT_EDGE: Final = 1.0 - 1e-9
"""|p| from which a pole counts as on or outside the unit circle (moves under 'modal'). Not
1.0: the closed-form roots (order 3) and numpy's eigenvalues (order n) put a pole that lies
exactly on the circle (e.g. A = 1 + z⁻¹ + z⁻² + z⁻³: −1 and ±j) a few 1e-16 either side."""


def pole_moves(z: complex, modal: bool, band: tuple[float, float], h: float) -> bool:
    """Whether pole ``z`` moves under the shift (module docstring); ``h`` the period, s."""
    if not modal or abs(z) >= UNIT_EDGE:
        return True
    if z.imag == 0.0:
        return False
    f = abs(cmath.phase(z)) / (_TWO_PI * h)
    return band[0] <= f <= band[1]


def _mul4(p: Poly4, q: Poly4) -> Poly4:
    """Product of two polynomials in α, truncated to degree 3 (the products here have ≤ 3)."""
    p0, p1, p2, p3 = p
    q0, q1, q2, q3 = q
    return (
        p0 * q0,
        p0 * q1 + p1 * q0,
        p0 * q2 + p1 * q1 + p2 * q0,
        p0 * q3 + p1 * q2 + p2 * q1 + p3 * q0,
    )


def _term(c: float, moves: bool, power: int) -> Poly4:
    """c·α^power if the pole moves, else the constant c."""
    if not moves:
        return (c, 0.0, 0.0, 0.0)
    if power == 1:
        return (0.0, c, 0.0, 0.0)
    return (0.0, 0.0, c, 0.0)


def shift_polys3(
    a1: float, a2: float, a3: float, modal: bool, band: tuple[float, float], h: float
) -> tuple[Shift12, float, bool]:
    """L(α) of the shift for A = 1 + a1 z⁻¹ + a2 z⁻² + a3 z⁻³, in plain floats.

    Returns (L, λ, moved): L as a flat 12-tuple (module docstring), λ the largest modulus of
    the poles that move (eq. 4.21; every pole's when none moves) and whether any pole moves.
    With ``modal`` false this is the thesis's L(α) exactly and λ the largest pole modulus.

    With one real root r and a pair z, z̄ (A = (1 + p1 z⁻¹ + p2 z⁻²)(1 − r z⁻¹), p1 = −2 Re z,
    p2 = |z|²), the cases in closed form: the pair moves, r stays::

        L1 = p1 (α − 1),   L2 = p2 (α² − 1) − r p1 (α − 1),   L3 = −r p2 (α² − 1)

    r moves, the pair stays: L_k = r c_k (1 − α) with c = (1, p1, p2); both: the thesis's
    L(α). Three real roots go through the general product (:func:`_product3`).
    """
    if not modal:
        lam = max_root_modulus(a1, a2, a3)
        return (-a1, a1, 0.0, 0.0, -a2, 0.0, a2, 0.0, -a3, 0.0, 0.0, a3), lam, True
    r, x, yi, x2, y2 = monic_cubic_roots_parts(a1, a2, a3)
    if yi == 0.0 or yi != -y2:
        return _product3((r, x, x2), a1, a2, a3, band, h)
    p2 = x * x + yi * yi
    p1 = -2.0 * x
    zmod = math.sqrt(p2)
    f = abs(math.atan2(yi, x)) / (_TWO_PI * h)
    pair_moves = zmod >= UNIT_EDGE or band[0] <= f <= band[1]
    real_moves = abs(r) >= UNIT_EDGE
    if pair_moves and real_moves:
        lam = max(zmod, abs(r))
        return (-a1, a1, 0.0, 0.0, -a2, 0.0, a2, 0.0, -a3, 0.0, 0.0, a3), lam, True
    if pair_moves:
        rp1 = r * p1
        rp2 = r * p2
        return (
            -p1, p1, 0.0, 0.0,
            rp1 - p2, -rp1, p2, 0.0,
            rp2, 0.0, -rp2, 0.0,
        ), zmod, True  # fmt: skip
    if real_moves:
        rp1 = r * p1
        rp2 = r * p2
        return (r, -r, 0.0, 0.0, rp1, -rp1, 0.0, 0.0, rp2, -rp2, 0.0, 0.0), abs(r), True
    return _ZERO12, max(zmod, abs(r)), False


def _product3(
    real: tuple[float, float, float],
    a1: float,
    a2: float,
    a3: float,
    band: tuple[float, float],
    h: float,
) -> tuple[Shift12, float, bool]:
    """:func:`shift_polys3` for three real roots: T = Π (1 − c_i z⁻¹), c_i = α r_i if r_i
    moves (|r_i| ≥ 1) else r_i."""
    lam = 0.0
    c: list[Poly4] = []
    for r in real:
        rm = pole_moves(complex(r), True, band, h)
        if rm:
            lam = max(lam, abs(r))
        c.append(_term(r, rm, 1))
    if lam == 0.0:
        return _ZERO12, max(abs(r) for r in real), False
    ca, cb, cc = c
    s1 = tuple(x + y + z for x, y, z in zip(ca, cb, cc, strict=True))
    ab, ac, bc = _mul4(ca, cb), _mul4(ca, cc), _mul4(cb, cc)
    s2 = tuple(x + y + z for x, y, z in zip(ab, ac, bc, strict=True))
    s3 = _mul4(ab, cc)
    return (
        -s1[0] - a1, -s1[1], -s1[2], -s1[3],
        s2[0] - a2, s2[1], s2[2], s2[3],
        -s3[0] - a3, -s3[1], -s3[2], -s3[3],
    ), lam, True  # fmt: skip


def shift_polys(
    a: Sequence[float] | np.ndarray, modal: bool, band: tuple[float, float], h: float
) -> tuple[np.ndarray, float, bool]:
    """L(α) for any order n: an (n, n + 1) array, row k−1 the ascending α-coefficients of L_k.

    Returns (L, λ, moved) as :func:`shift_polys3` (numpy; the order-n path).
    """
    av = np.asarray(a, dtype=np.float64)
    n = av.shape[0]
    roots = np.roots(np.concatenate(([1.0], av)))
    T = np.zeros((n + 1, n + 1))  # T[k, d]: coefficient of z⁻ᵏ α^d
    T[0, 0] = 1.0
    lam = 0.0
    any_moved = False  # not lam > 0: with shift 'all' poles at the origin move too (λ = 0)
    done = np.zeros(n, dtype=bool)
    for i, z in enumerate(roots):
        if done[i]:
            continue
        done[i] = True
        if abs(z.imag) > 1e-12 * max(1.0, abs(z)):
            # its conjugate: the nearest unused root to z̄
            j = min(
                (k for k in range(n) if not done[k]), key=lambda k: abs(roots[k] - np.conj(z))
            )
            done[j] = True
            moves = pole_moves(complex(z), modal, band, h)
            fac = np.zeros((3, 3))  # fac[k, d]: 1 − 2 Re z α z⁻¹ + |z|² α² z⁻²
            fac[0, 0] = 1.0
            fac[1, 1 if moves else 0] = -2.0 * z.real
            fac[2, 2 if moves else 0] = abs(z) ** 2
        else:
            moves = pole_moves(complex(z.real), modal, band, h)
            fac = np.zeros((2, 2))
            fac[0, 0] = 1.0
            fac[1, 1 if moves else 0] = -z.real
        if moves:
            any_moved = True
            lam = max(lam, float(abs(z)))
        new = np.zeros_like(T)
        for k in range(fac.shape[0]):
            for d in range(fac.shape[1]):
                if fac[k, d] != 0.0:
                    new[k:, d:] += fac[k, d] * T[: n + 1 - k, : n + 1 - d]
        T = new
    if not any_moved:
        return np.zeros((n, n + 1)), float(np.max(np.abs(roots))), False
    L = T[1:].copy()
    L[:, 0] -= av
    return L, lam, True

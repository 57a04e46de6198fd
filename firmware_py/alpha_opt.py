"""Choosing α: the exact constrained optimum of a criterion quadratic in u over sets of α.

Every criterion the pole-shift controller offers is J = D (u − u_t)² + const in the control
u, with D > 0 and the target u_t (the minimum-variance control of eq. 4.20, its weighted
variant, or the predictive target of :mod:`firmware_py.poleshift`), and u = u(α) is a
polynomial in α (eq. 4.15). So the constrained optimum over an interval of α is the u(α)
nearest u_t within the output limits (eq. 4.22), and over several intervals the best of
their optima. The admissible α form one interval (the stability bound of eq. 4.21, cut to
the α slew window) or, with the controller-pole guard, the parts of it where F is stable.

Tie-breaking: every α that reaches the same u gives the same J; the one nearest the previous
α is taken, which keeps α continuous (with no previous α, the one nearest the interval's
upper end, the smallest shift).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from typing import Final

from firmware_py.poly import critical_points, polyval3, real_roots_in, root_in_bracket

LIMITED: Final = 8
"""The optimum lay outside [u_min, u_max]; the limit is the output (PsFlag.LIMITED)."""
UNREACHABLE: Final = 16
"""No α of the set reaches the limits: u is the nearer limit (PsFlag.UNREACHABLE)."""

CritFn = Callable[[Sequence[float], float, float], list[float]]
ValFn = Callable[[Sequence[float], float], float]
RootFn = Callable[[Sequence[float], float, float, float], float]


def alpha_window(lo: float, hi: float, prev: float, slew: float) -> tuple[float, float]:
    """[lo, hi] cut to [prev − slew, prev + slew]; the nearer end of [lo, hi] if they miss.

    The stability interval always wins: when it moved away from ``prev`` by more than
    ``slew`` (a new model), α jumps to its nearer end. A NaN ``prev`` (no previous α) or an
    infinite ``slew`` leaves [lo, hi] as it is.
    """
    if not (slew < math.inf and prev == prev):
        return lo, hi
    wlo, whi = max(lo, prev - slew), min(hi, prev + slew)
    if wlo <= whi:
        return wlo, whi
    x = hi if prev > hi else lo
    return x, x


def exact_on(
    k: Sequence[float],
    target: float,
    lo: float,
    hi: float,
    prev: float,
    u_min: float,
    u_max: float,
    crit: CritFn = critical_points,
    val: ValFn = polyval3,
    root: RootFn = root_in_bracket,
) -> tuple[float, float, int, float]:
    """Optimum over α ∈ [lo, hi] of the criterion with target ``target`` (module docstring).

    ``k`` are the ascending coefficients of u(α); ``crit``, ``val`` and ``root`` the
    polynomial helpers for its degree (cubic by default). Returns (u, α, flags, miss): the
    output within the limits, the α that gives it (for an UNREACHABLE result: the α whose u
    is nearest the limits), LIMITED/UNREACHABLE bits, and ``miss`` = |u − target| (inf when
    UNREACHABLE), the quantity that ranks intervals.
    """
    # the cubic helpers called by name when they are the ones given: the compiled build then
    # calls them natively, not through the Python call protocol (~1 µs of the step)
    cubic = crit is critical_points and val is polyval3 and root is root_in_bracket
    inner = (critical_points(k, lo, hi) if cubic else crit(k, lo, hi)) if hi > lo else None
    pts = [lo] if inner is None else [lo, *inner, hi]
    vals = [polyval3(k, x) for x in pts] if cubic else [val(k, x) for x in pts]
    reach_lo = reach_hi = vals[0]  # min(vals), max(vals), as a loop the compiled build runs
    for v in vals:  # natively (the same comparisons: a value replaces only if < or >)
        if v < reach_lo:
            reach_lo = v
        if v > reach_hi:
            reach_hi = v
    feas_lo, feas_hi = max(reach_lo, u_min), min(reach_hi, u_max)
    flags = 0
    if feas_lo <= feas_hi:
        u_star = min(feas_hi, max(feas_lo, target))
        if target > u_max or target < u_min:
            flags = LIMITED
        aim = u_star
        miss = abs(u_star - target)
    else:
        # No α reaches the limits: the nearer limit is the output (sec. 3.2.6.2).
        flags = UNREACHABLE | LIMITED
        u_star = u_max if reach_lo > u_max else u_min
        aim = reach_lo if reach_lo > u_max else reach_hi
        miss = math.inf
    if len(pts) == 1:
        return u_star, lo, flags, miss
    # α*: the root of u(α) = aim on the monotone piece nearest the previous α.
    ref = prev if prev == prev else hi
    best_i, best_d = -1, math.inf
    for i in range(len(pts) - 1):
        va, vb = vals[i], vals[i + 1]
        if (va <= aim <= vb) or (vb <= aim <= va):
            pa, pb = pts[i], pts[i + 1]
            d = 0.0 if pa <= ref <= pb else min(abs(ref - pa), abs(ref - pb))
            if d < best_d:
                best_i, best_d = i, d
    if best_i < 0:  # unreachable by construction; nearest sampled point as a guard
        j = min(range(len(pts)), key=lambda i: abs(vals[i] - aim))
        return u_star, pts[j], flags, miss
    pa, pb = pts[best_i], pts[best_i + 1]
    fa, fb = vals[best_i] - aim, vals[best_i + 1] - aim
    flat = 1e-12 * max(1.0, abs(aim))
    if abs(fa) <= flat and abs(fb) <= flat:
        # u does not depend on α over this (monotone) piece, to rounding: the α nearest the
        # previous one, so a tie is broken the same way on every path (hot and order-n)
        alpha = min(pb, max(pa, ref))
    elif fa == 0.0:
        alpha = pa
    elif fb == 0.0:
        alpha = pb
    else:
        shifted = [k[0] - aim, *k[1:]]
        alpha = root_in_bracket(shifted, pa, pb, fa) if cubic else root(shifted, pa, pb, fa)
    return u_star, alpha, flags, miss


def best_over(
    intervals: Sequence[tuple[float, float]],
    k: Sequence[float],
    target: float,
    prev: float,
    u_min: float,
    u_max: float,
    crit: CritFn = critical_points,
    val: ValFn = polyval3,
    root: RootFn = root_in_bracket,
) -> tuple[float, float, int, float]:
    """:func:`exact_on` over the union of ``intervals`` (non-empty): the smallest miss.

    Equal misses (within 1e-12 of the output scale) go to the α nearest ``prev``; when every
    interval is UNREACHABLE, the one whose u comes nearest the limits.
    """
    best: tuple[float, float, int, float] | None = None
    best_key = (math.inf, math.inf)
    scale = 1e-12 * max(abs(u_min), abs(u_max), 1e-300)
    ref = prev if prev == prev else intervals[-1][1]
    for lo, hi in intervals:
        res = exact_on(k, target, lo, hi, prev, u_min, u_max, crit, val, root)
        u, alpha, _, miss = res
        if miss == math.inf:
            # rank an unreachable interval by how far its nearest u lies from the limit
            gap = abs(val(k, alpha) - u)
            key = (math.inf, gap)
        else:
            key = (miss, abs(alpha - ref))
        if best is None or key[0] < best_key[0] - scale or (
            abs(key[0] - best_key[0]) <= scale and key[1] < best_key[1]
        ):
            best, best_key = res, key
    assert best is not None
    return best


def admissible_cubic(
    conds: Sequence[Sequence[float]], lo: float, hi: float, margin: float = 1e-9
) -> list[tuple[float, float]]:
    """The parts of [lo, hi] where every cubic in ``conds`` is > 0, as closed intervals.

    Each sub-interval between consecutive roots is tested at its midpoint and shrunk by
    ``margin``·(1 + |end|) at ends that are roots (so F's root stays strictly inside the
    guard radius). A degenerate [x, x] is tested at x.
    """
    if hi <= lo:
        ok = all(polyval3(c, lo) > 0.0 for c in conds)
        return [(lo, lo)] if ok else []
    cuts = {lo, hi}
    for c in conds:
        cuts.update(real_roots_in(c, lo, hi))
    edges = sorted(cuts)
    out: list[tuple[float, float]] = []
    for p, q in itertools.pairwise(edges):
        mid = 0.5 * (p + q)
        if all(polyval3(c, mid) > 0.0 for c in conds):
            if out and out[-1][1] == p:
                out[-1] = (out[-1][0], q)
            else:
                out.append((p, q))
    shrunk = []
    for p, q in out:
        p2 = p if p == lo else p + margin * (1.0 + abs(p))
        q2 = q if q == hi else q - margin * (1.0 + abs(q))
        if p2 <= q2:
            shrunk.append((p2, q2))
    return shrunk

"""Self-optimising pole-shift control of a third-order ARMA plant (thesis Chapter 3 and 4.2.4).

With F = 1 + f1 z⁻¹ + f2 z⁻² and G = g0 + g1 z⁻¹ + g2 z⁻², the pole-shift identity
A F + B G = A(α z⁻¹) (eq. 4.10) is the 5×5 linear system M w = L(α) of eq. 4.11 for
w = [f1 f2 g0 g1 g2]ᵀ. The control u(t) = Xᵀ M⁻¹ L(α) (eq. 4.13), with
X = [−u(t−1), −u(t−2), −y(t), −y(t−1), −y(t−2)]ᵀ (eq. 4.14), is a cubic in α (eq. 4.15)::

    u(α) = k0 + k1 α + k2 α² + k3 α³,   k0 = Xᵀ M⁻¹ L(0),  kj = r_j a_j,  r = M⁻ᵀ X

An optional reference feed-forward H y_r with H = A(α)|_{z=1} / B(1) (standard pole-placement
reference term; not in the thesis, see ``shared/notes/identifier-and-pole-shift.md``) keeps
u cubic in α: k0 += y_r/B(1), kj += a_j y_r/B(1).

The one-step prediction ŷ(t+1) = Xᵀβ + b1 u (eq. 4.17, β = [−b2, −b3, a1, a2, a3]ᵀ) makes the
criterion J(α) = (ŷ(t+1) − y_r)² (eq. 4.20) equal to b1² (u(α) − u_mv)² with the
minimum-variance control u_mv = (y_r − Xᵀβ)/b1.

Opt-in control weighting (``effort_weight`` ρ_u, ``increment_weight`` ρ_Δ; both 0 by default,
which is the thesis's criterion): J(α) = (ŷ(t+1) − y_r)² + ρ_u u(α)² + ρ_Δ (u(α) − u(t−1))²,
the generalised minimum-variance weighting (Clarke and Gawthrop). J is then
(b1² + ρ_u + ρ_Δ)(u − u_w)² + const with u_w = (b1² u_mv + ρ_Δ u(t−1))/(b1² + ρ_u + ρ_Δ), so
both optimisers work as below with u_w in place of u_mv. Why: at 20 Hz the sampled
Vs → Δω plant has a zero outside the unit circle on the negative real axis (≈ −1.4 in an
open-loop fit of the single machine; b2/b1 ≈ 2.3 in the identified models), and u_mv, which
inverts B, then contains ≈ −(b2/b1)·u(t−1): the unweighted α choice alternates the output's
sign from sample to sample (``benchmarks/apss_chatter.py``). ρ_Δ of the order of |b1 b2|
cancels that term. The reported J and u_mv stay the unweighted ones.

Constraints: |α| ≤ α_s = (1 − σ)/λ (eqs. 4.21 and 3.27, λ the largest pole modulus of A),
further capped by ``alpha_cap``; u_min ≤ u ≤ u_max (eq. 4.22). The interval's lower end is
``alpha_min_ratio``·α_s: −1 gives the thesis's symmetric interval. On a lightly damped
PSS-like plant with |u| ≤ 0.1 the symmetric interval let the exact one-step optimum drive
the loop into a limit cycle at the output limits (``sim_hil/studies/quiet.py``'s plant,
kicked by 0.05: y RMS 0.73 against 0.041 open loop); with α ≥ 0.5·α_s the same kick gives
y RMS 0.020 and IAE 0.099 against the open loop's 0.44. The product default is 0.92
(docs/apss.md, "Results"), with α moving at most ``alpha_slew`` (0.01) from one period to
the next (``alpha_opt.alpha_window``).

Predictive criterion (``criterion: predictive``, the product default; docs/apss.md)
    J(α) = Σ_{j=N1..N2} (ŷ(t+j) − y_r)² + ρ_u u² + ρ_Δ (u − u(t−1))², with u(t) held over
    the horizon: ŷ(t+j) = f_j + s_j u, f_j the model's free response (u(t+i) = 0, i ≥ 0) and
    s_j its response to a held unit step (:meth:`PoleShiftController._horizon`). J is
    D (u − u_t)² + const with D = Σ s_j² + ρ_u + ρ_Δ and
    u_t = (ρ_Δ u(t−1) − Σ s_j (f_j − y_r)) / D, so the exact optimiser below works with u_t
    in place of u_mv. N1 = N2 = 1 is eq. 4.20 (s_1 = b1, f_1 = Xᵀβ). The one-step target
    inverts B's sampling zero (≈ −1.47 at 20 Hz on the machine models); over 3 steps it
    does not.
Which poles move (``shift``; :mod:`firmware_py.shift`)
    'all' is A(αz⁻¹) of eq. 4.10; 'modal' (default) moves only the oscillatory poles in
    ``modal_band_hz`` and any pole with |p| ≥ 1, so L(α) is of T(α) = Π_moved (1 − αp z⁻¹)
    Π_rest (1 − p z⁻¹) − A, still a cubic in α at order 3, and λ of eq. 4.21 is the largest
    modulus of the moved poles.
Controller-pole guard (``f_root_max``, default 1.0)
    An α whose F = 1 + f1 z⁻¹ + f2 z⁻² has a root of modulus ≥ ρ_F is never used: Jury's
    conditions on F(ρ_F w) are cubics in α (:meth:`PoleShiftController._guard_polys`), their
    common positive spans within the α window are found exactly (``alpha_opt.admissible_cubic``)
    and the optimum is taken over them. None: NO_STABLE_F (the controller outputs the CPSS),
    or with ``no_stable_f: unguarded`` the unguarded optimum, flagged F_UNGUARDED.

Exact optimiser (default)
    u(α) is continuous on [−α_s, α_s], so the reachable controls form an interval
    [U_lo, U_hi] whose ends lie at the interval ends or at real roots of u'(α) (a quadratic).
    The constrained optimum is u* = clamp(u_mv, max(U_lo, u_min), min(U_hi, u_max)) and α* a
    root of u(α) = u* (one cubic, found on monotone pieces): J(α*) is the global minimum of
    eq. 4.20 under eqs. 4.21-4.22. If no α meets the limits, the nearer limit is the output
    (section 3.2.6.2). Root tolerance: :data:`firmware_py.poly.ROOT_XTOL` in α.
Newton (``optimizer: newton``)
    The damped iteration of eq. 4.27 from α0, projected onto the stability interval; the
    result is then limited as in section 3.2.6.2. It can stop at a local minimum.

Numerics: the hot path (:meth:`PoleShiftController.compute_values`) runs in plain floats.
M⁻¹ (needed whole for the 1-norm condition number) comes from a block elimination on M's
structure (:func:`_sylvester_inverse`), or from LAPACK when some |a_i| > :data:`_A_MAX`;
λ of eq. 4.21 from :func:`firmware_py.poly.max_root_modulus` (closed-form cubic).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Final, cast

import numpy as np
import numpy.typing as npt

from firmware_py.alpha_opt import admissible_cubic, alpha_window, best_over, exact_on
from firmware_py.config import PoleShiftConfig
from firmware_py.poly import finite, polyval3, real_roots_in
from firmware_py.shift import Shift12, shift_polys3

FloatArray = npt.NDArray[np.float64]
Triple = tuple[float, float, float]

ALPHA_CEILING: Final = 100.0
"""Hard bound on |α| whatever λ and ``alpha_cap`` say: with A ≈ 1 (λ → 0) eq. 4.21 allows any
α, but L(α) and u(α) grow as α³ and nothing useful lies out there."""


class PsFlag(enum.IntFlag):
    """Why a pole-shift result is degraded (0: all good)."""

    NONE = 0
    ILL_CONDITIONED = 1
    """M singular or its condition number above the limit (A, B nearly share a root)."""
    B1_SMALL = 2
    """|b1| too small: the MV criterion is undefined, the fixed fallback α was used."""
    NONFINITE = 4
    """A non-finite number appeared; the output is 0."""
    LIMITED = 8
    """The optimum lay outside [u_min, u_max]; the limit is the output (sec. 3.2.6.2)."""
    UNREACHABLE = 16
    """No α in the stability interval reaches the limits: u is the limit, not u(α)."""
    NO_FEEDFORWARD = 32
    """|B(1)| too small for the reference feed-forward; it was left out."""
    NO_MODE = 64
    """Modal shift: the model has no pole to move (no oscillatory pole in the band, none
    unstable); u(α) does not depend on α and is the feed-forward alone (0 for a PSS)."""
    NO_STABLE_F = 128
    """No admissible α gives a controller polynomial F within the guard radius; the output
    is 0 and the caller falls back (the controller uses the CPSS)."""
    F_UNGUARDED = 256
    """As NO_STABLE_F, with ``no_stable_f: unguarded``: the unguarded optimum is the output
    (its F has a root beyond ``f_root_max``)."""


# Plain ints for the hot path (IntFlag arithmetic costs about a microsecond per operation).
# Final: constants to the compiled build, not reads of the module's dictionary.
_ILL: Final = int(PsFlag.ILL_CONDITIONED)
_B1_SMALL: Final = int(PsFlag.B1_SMALL)
_NONFINITE: Final = int(PsFlag.NONFINITE)
_LIMITED: Final = int(PsFlag.LIMITED)
_UNREACHABLE: Final = int(PsFlag.UNREACHABLE)
_NO_FF: Final = int(PsFlag.NO_FEEDFORWARD)
_NO_MODE: Final = int(PsFlag.NO_MODE)
_NO_STABLE_F: Final = int(PsFlag.NO_STABLE_F)
_F_UNGUARDED: Final = int(PsFlag.F_UNGUARDED)


@dataclass(frozen=True, slots=True)
class PoleShiftResult:
    """One pole-shift computation.

    Attributes
    ----------
    u:
        Control u(t) within [u_min, u_max], units of u.
    alpha:
        Chosen pole-shift factor α*.
    alpha_bound:
        α_s: the stability interval is [−α_s, α_s].
    pole_radius:
        λ of eq. 4.21, the largest pole modulus of the identified A.
    J:
        Criterion (ŷ(t+1) − y_r)² at the output, units of y².
    u_mv:
        Unconstrained minimum-variance control (NaN when b1 ≈ 0).
    flags:
        :class:`PsFlag` bits.
    """

    u: float
    alpha: float
    alpha_bound: float
    pole_radius: float
    J: float
    u_mv: float
    flags: PsFlag


def sylvester_matrix(a: tuple[float, float, float], b: tuple[float, float, float]) -> FloatArray:
    """M of eq. 4.11 for A = 1 + a1 z⁻¹ + a2 z⁻² + a3 z⁻³, B = b1 z⁻¹ + b2 z⁻² + b3 z⁻³."""
    a1, a2, a3 = a
    b1, b2, b3 = b
    return np.array(
        [
            [1.0, 0.0, b1, 0.0, 0.0],
            [a1, 1.0, b2, b1, 0.0],
            [a2, a1, b3, b2, b1],
            [a3, a2, 0.0, b3, b2],
            [0.0, a3, 0.0, 0.0, b3],
        ]
    )


Inverse25 = tuple[
    float, float, float, float, float, float, float, float, float, float, float, float, float,
    float, float, float, float, float, float, float, float, float, float, float, float,
]  # fmt: skip
"""A 5×5 matrix, row by row."""


def _sylvester_inverse(
    a1: float, a2: float, a3: float, b1: float, b2: float, b3: float
) -> Inverse25 | None:
    """M⁻¹ of eq. 4.11 in plain floats, row by row; ``None`` when M is singular or overflows.

    :func:`_sylvester_inverse_parts` without its flag (the hot path calls that one).
    """
    ok, inv = _sylvester_inverse_parts(a1, a2, a3, b1, b2, b3)
    return inv if ok else None


_NAN25: Inverse25 = (math.nan,) * 25  # not Final: mypyc 2.4 leaves a Final RTuple from `*` unset


def _sylvester_inverse_parts(
    a1: float, a2: float, a3: float, b1: float, b2: float, b3: float
) -> tuple[bool, Inverse25]:
    """``(True, M⁻¹)`` of eq. 4.11 in plain floats, row by row; ``(False, NaNs)`` when M is
    singular or overflows. A fixed-size tuple of floats and no ``None``: the compiled build
    then passes it unboxed (an optional tuple is 25 float objects and a tuple per call).

    Block elimination on M's structure: with the unknowns split as f = [f1, f2] and
    g = [g0, g1, g2] and the equations as rows 1-2 and 3-5,

        M = [[A, B], [C, D]],   A = [[1, 0], [a1, 1]]   (unit lower triangular, A⁻¹ exact)
        Q = A⁻¹ B = [[b1, 0, 0], [e, b1, 0]],  e = b2 − a1 b1
        R = C A⁻¹ = [[a2 − a1², a1], [a3 − a1 a2, a2], [−a1 a3, a3]]
        S = D − C Q  (3×3 Schur complement; det M = det S, the resultant of A and B)
        M⁻¹ = [[A⁻¹ − Q L, −Q S⁻¹], [L, S⁻¹]],   L = −S⁻¹ R

    and S⁻¹ = adj(S)/det S. The pivots of the first two columns are the unit diagonal of A
    (no pivoting), so against LAPACK's partially pivoted LU the rounding error carries an
    extra factor of up to ~max(1, |a_i|)²; it is used only for |a_i| ≤ :data:`_A_MAX`, where
    its 1-norm error is below ε·cond₁(M) like LAPACK's (measured, see :data:`_A_MAX`; the
    agreement with ``numpy.linalg.inv`` is tested in ``tests/firmware_py/test_fast_paths.py``).
    Cost: about 100 multiplications, no numpy call.
    """
    e = b2 - a1 * b1
    s11 = b3 - a2 * b1 - a1 * e
    s12 = e
    s13 = b1
    s21 = -a3 * b1 - a2 * e
    s22 = b3 - a2 * b1
    s23 = b2
    s31 = -a3 * e
    s32 = -a3 * b1
    s33 = b3
    # cofactors of S (c_ij of s_ij)
    c11 = s22 * s33 - s23 * s32
    c12 = s23 * s31 - s21 * s33
    c13 = s21 * s32 - s22 * s31
    det = s11 * c11 + s12 * c12 + s13 * c13
    if not (det != 0.0 and finite(det)):
        return False, _NAN25
    inv_det = 1.0 / det
    # S⁻¹ = adj(S)/det, adj(S)_ij = c_ji
    t11 = c11 * inv_det
    t21 = c12 * inv_det
    t31 = c13 * inv_det
    t12 = (s13 * s32 - s12 * s33) * inv_det
    t22 = (s11 * s33 - s13 * s31) * inv_det
    t32 = (s12 * s31 - s11 * s32) * inv_det
    t13 = (s12 * s23 - s13 * s22) * inv_det
    t23 = (s13 * s21 - s11 * s23) * inv_det
    t33 = (s11 * s22 - s12 * s21) * inv_det
    # R = C A⁻¹ (first column; the second is a1, a2, a3)
    r11 = a2 - a1 * a1
    r21 = a3 - a1 * a2
    r31 = -a1 * a3
    # L = −S⁻¹ R (rows g0, g1, g2; columns: equations 1-2)
    l11 = -(t11 * r11 + t12 * r21 + t13 * r31)
    l12 = -(t11 * a1 + t12 * a2 + t13 * a3)
    l21 = -(t21 * r11 + t22 * r21 + t23 * r31)
    l22 = -(t21 * a1 + t22 * a2 + t23 * a3)
    l31 = -(t31 * r11 + t32 * r21 + t33 * r31)
    l32 = -(t31 * a1 + t32 * a2 + t33 * a3)
    # rows f1, f2: A⁻¹ − Q L (A⁻¹ = [[1, 0], [−a1, 1]]) and −Q S⁻¹
    return True, (
        1.0 - b1 * l11, -b1 * l12, -b1 * t11, -b1 * t12, -b1 * t13,
        -a1 - e * l11 - b1 * l21, 1.0 - e * l12 - b1 * l22,
        -(e * t11 + b1 * t21), -(e * t12 + b1 * t22), -(e * t13 + b1 * t23),
        l11, l12, t11, t12, t13,
        l21, l22, t21, t22, t23,
        l31, l32, t31, t32, t33,
    )  # fmt: skip


_A_MAX: Final = 8.0
"""Largest |a_i| for which :func:`_sylvester_inverse` is used; beyond it, LAPACK's pivoted LU.

Measured against exact rational inverses (1500 random M with cond₁ < 1e8): for max|a_i| < 10
the structured inverse's 1-norm error stays below 0.8·ε·cond₁(M), as LAPACK's does (≤ 0.8);
for |a_i| ≫ 10 the unpivoted unit-triangular block lets it grow to ~700·ε·cond₁(M)."""


def _lu_inverse(
    a1: float, a2: float, a3: float, b1: float, b2: float, b3: float
) -> Inverse25 | None:
    """M⁻¹ by ``numpy.linalg.inv`` (partially pivoted LU), row by row; ``None`` if singular."""
    try:
        Minv = np.linalg.inv(sylvester_matrix((a1, a2, a3), (b1, b2, b3)))
    except np.linalg.LinAlgError:
        return None
    return cast(Inverse25, tuple(float(v) for v in Minv.ravel()))


def shift_vector(a: tuple[float, float, float], alpha: float) -> FloatArray:
    """L(α) of eq. 4.11: [a1(α − 1), a2(α² − 1), a3(α³ − 1), 0, 0]."""
    a1, a2, a3 = a
    a_sq = alpha * alpha  # products, not **: an overflow gives inf instead of raising
    return np.array([a1 * (alpha - 1.0), a2 * (a_sq - 1.0), a3 * (a_sq * alpha - 1.0), 0.0, 0.0])


def solve_fg(
    a: tuple[float, float, float], b: tuple[float, float, float], alpha: float
) -> tuple[FloatArray, FloatArray]:
    """F = [1, f1, f2] and G = [g0, g1, g2] solving A F + B G = A(α z⁻¹) (eqs. 4.10-4.12).

    Raises ``numpy.linalg.LinAlgError`` when M is singular (A and B share a root).
    """
    w = np.linalg.solve(sylvester_matrix(a, b), shift_vector(a, alpha))
    return np.array([1.0, w[0], w[1]]), np.array([w[2], w[3], w[4]])


class PoleShiftController:
    """Computes u(t) each period from the identified a, b and the recent signals (order 3).

    Parameters
    ----------
    config:
        Criterion, shift, interval, guards and numerical limits.
    u_min, u_max:
        Control limits of eq. 4.22, units of u.
    period_s:
        Sampling period h, s: the modal shift selects poles by frequency.

    Notes
    -----
    Per call: M⁻¹ (eq. 4.11) and its condition number; L(α) of the shift
    (:mod:`firmware_py.shift`); u(α) = Σ_j r_j L_j(α) (eq. 4.15, r = M⁻ᵀ X); the criterion's
    target u_t; the exact optimum over α ∈ [α_lo, α_s] cut to the slew window
    (:mod:`firmware_py.alpha_opt`); the controller-pole guard on F(α). See the module
    docstring for the criteria.
    """

    def __init__(
        self, config: PoleShiftConfig, u_min: float, u_max: float, period_s: float = 0.05
    ) -> None:
        self.config = config
        self.u_min = u_min
        self.u_max = u_max
        self.period_s = period_s
        self._modal = config.shift == "modal"
        self._predictive = config.criterion == "predictive"
        self._guard = math.isfinite(config.f_root_max)
        self._unguarded = config.no_stable_f == "unguarded"
        # the numbers of the configuration that every period reads, as attributes of this
        # class: the configuration dataclass is not compiled, and each of its reads from the
        # compiled step is a generic attribute lookup (the configuration is fixed here)
        self._max_condition = config.max_condition
        self._modal_band_hz = config.modal_band_hz
        self._feedforward = config.reference_feedforward
        self._b1_min = config.b1_min
        self._sigma = config.sigma
        self._alpha_cap = config.alpha_cap
        self._effort_weight = config.effort_weight
        self._increment_weight = config.increment_weight
        self._alpha_min_ratio = config.alpha_min_ratio
        self._alpha_fallback = config.alpha_fallback
        self._use_newton = config.optimizer == "newton"
        self._alpha_slew = config.alpha_slew
        self._f_root_max = config.f_root_max
        self._horizon_start = config.horizon_start
        self._horizon_end = config.horizon
        self._alpha_prev = math.nan
        # a, b, α, L of the last successful computation (_has_last): not an Optional, which the
        # compiled build would store as 18 boxed floats in 4 tuples at every period
        self._last: tuple[Triple, Triple, float, Shift12] = (
            (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, (0.0,) * 12
        )
        self._has_last = False

    def reset(self) -> None:
        """Forget the previous α (the slew window and tie-breaking start afresh)."""
        self._alpha_prev = math.nan

    def compute(
        self,
        a: tuple[float, float, float],
        b: tuple[float, float, float],
        y0: float,
        y1: float,
        y2: float,
        u1: float,
        u2: float,
        y_ref: float = 0.0,
    ) -> PoleShiftResult:
        """Control for time t from y(t)=y0, y(t−1)=y1, y(t−2)=y2, u(t−1)=u1, u(t−2)=u2.

        ``y_ref`` is y_r(t+1) (held over the horizon). Never raises: numerical trouble gives
        u = 0 and a flag.
        """
        u, alpha, alpha_s, rho, J, u_mv, flags = self.compute_values(
            a, b, y0, y1, y2, u1, u2, y_ref
        )
        return PoleShiftResult(u, alpha, alpha_s, rho, J, u_mv, PsFlag(flags))

    def compute_values(
        self,
        a: tuple[float, float, float],
        b: tuple[float, float, float],
        y0: float,
        y1: float,
        y2: float,
        u1: float,
        u2: float,
        y_ref: float = 0.0,
    ) -> tuple[float, float, float, float, float, float, int]:
        """:meth:`compute` as a plain tuple (u, alpha, alpha_bound, pole_radius, J, u_mv, flags).

        The controller's hot path: no result object, flags as an int of :class:`PsFlag` bits.
        """
        flags = 0
        a1, a2, a3 = a
        b1, b2, b3 = b
        # one sum: any NaN or ±inf (or an overflow) makes it non-finite
        if not finite(a1 + a2 + a3 + b1 + b2 + b3 + y0 + y1 + y2 + u1 + u2 + y_ref):
            return self._safe(_NONFINITE)
        if abs(a1) <= _A_MAX and abs(a2) <= _A_MAX and abs(a3) <= _A_MAX:
            ok, inv = _sylvester_inverse_parts(a1, a2, a3, b1, b2, b3)
        else:
            lu = _lu_inverse(a1, a2, a3, b1, b2, b3)
            ok, inv = (False, _NAN25) if lu is None else (True, lu)
        if not ok:
            return self._safe(_ILL)
        (m11, m12, m13, m14, m15, m21, m22, m23, m24, m25, m31, m32, m33, m34, m35,
         m41, m42, m43, m44, m45, m51, m52, m53, m54, m55) = inv  # fmt: skip
        # 1-norm condition number; M's column sums are 1 + Σ|a| (columns 1-2) and Σ|b|
        norm_m = max(1.0 + abs(a1) + abs(a2) + abs(a3), abs(b1) + abs(b2) + abs(b3))
        # the largest column sum, two at a time (the compiled build's max is native for two)
        norm_inv = abs(m11) + abs(m21) + abs(m31) + abs(m41) + abs(m51)
        norm_inv = max(norm_inv, abs(m12) + abs(m22) + abs(m32) + abs(m42) + abs(m52))
        norm_inv = max(norm_inv, abs(m13) + abs(m23) + abs(m33) + abs(m43) + abs(m53))
        norm_inv = max(norm_inv, abs(m14) + abs(m24) + abs(m34) + abs(m44) + abs(m54))
        norm_inv = max(norm_inv, abs(m15) + abs(m25) + abs(m35) + abs(m45) + abs(m55))
        cond = norm_m * norm_inv
        if not (finite(cond) and cond <= self._max_condition):
            return self._safe(_ILL)

        # L(α) of the shift (eq. 4.11; module firmware_py.shift) and λ of eq. 4.21
        L, rho, moved = shift_polys3(a1, a2, a3, self._modal, self._modal_band_hz, self.period_s)
        if not moved:
            flags |= _NO_MODE
        l10, l11, l12, l13, l20, l21, l22, l23, l30, l31, l32, l33 = L
        # r_j: j-th term of Xᵀ M⁻¹ (eq. 4.15), X = [−u(t−1), −u(t−2), −y(t), −y(t−1), −y(t−2)]
        r1 = -(m11 * u1 + m21 * u2 + m31 * y0 + m41 * y1 + m51 * y2)
        r2 = -(m12 * u1 + m22 * u2 + m32 * y0 + m42 * y1 + m52 * y2)
        r3 = -(m13 * u1 + m23 * u2 + m33 * y0 + m43 * y1 + m53 * y2)
        k = [
            r1 * l10 + r2 * l20 + r3 * l30,
            r1 * l11 + r2 * l21 + r3 * l31,
            r1 * l12 + r2 * l22 + r3 * l32,
            r1 * l13 + r2 * l23 + r3 * l33,
        ]
        if self._feedforward and y_ref != 0.0:
            b_sum = b1 + b2 + b3
            if abs(b_sum) > self._b1_min:
                # H y_r with H = T(α)|z=1 / B(1), T(1) = 1 + Σ_j (a_j + L_j(α))
                h = y_ref / b_sum
                k[0] += h * (1.0 + a1 + a2 + a3 + l10 + l20 + l30)
                k[1] += h * (l11 + l21 + l31)
                k[2] += h * (l12 + l22 + l32)
                k[3] += h * (l13 + l23 + l33)
            else:
                flags |= _NO_FF

        alpha_s = min(
            min((1.0 - self._sigma) / rho if rho > 0.0 else math.inf, self._alpha_cap),
            ALPHA_CEILING,
        )
        # Xᵀβ of eq. 4.17 = b2 u(t−1) + b3 u(t−2) − a1 y(t) − a2 y(t−1) − a3 y(t−2)
        c = b2 * u1 + b3 * u2 - a1 * y0 - a2 * y1 - a3 * y2
        u_mv = (y_ref - c) / b1 if abs(b1) >= self._b1_min else math.nan
        rho_u, rho_d = self._effort_weight, self._increment_weight
        # the criterion's target u_t and curvature D (J = D (u − u_t)² + const)
        if self._predictive:
            s_ff, s_sf, s_ss = self._horizon(a1, a2, a3, b1, b2, b3, y0, y1, y2, u1, u2, y_ref)
            small = s_ss < self._b1_min * self._b1_min
            if not small:
                target = (rho_d * u1 - s_sf) / (s_ss + rho_u + rho_d)
        else:
            small = abs(b1) < self._b1_min
            if not small:
                bb = b1 * b1
                target = (bb * u_mv + rho_d * u1) / (bb + rho_u + rho_d)

        lo = self._alpha_min_ratio * alpha_s
        prev = self._alpha_prev
        if small:
            flags |= _B1_SMALL
            alpha = max(lo, min(alpha_s, self._alpha_fallback))
            u = polyval3(k, alpha)
            if u > self.u_max or u < self.u_min:
                u = min(self.u_max, max(self.u_min, u))
                flags |= _LIMITED
            if self._guard and not self._f_stable(inv, L, alpha):
                if not self._unguarded:
                    return self._safe(flags | _NO_STABLE_F)
                flags |= _F_UNGUARDED
        elif self._use_newton:
            u, alpha, f = self._newton(k, b1, c, y_ref, alpha_s, u1)
            flags |= f
        else:
            wlo, whi = alpha_window(lo, alpha_s, prev, self._alpha_slew)
            u, alpha, f, _ = exact_on(k, target, wlo, whi, prev, self.u_min, self.u_max)
            if self._guard and not f & _UNREACHABLE and not self._f_stable(inv, L, alpha):
                g = self._guard_polys(inv, L)
                spans = admissible_cubic(g, wlo, whi)
                if not spans and (wlo, whi) != (lo, alpha_s):
                    spans = admissible_cubic(g, lo, alpha_s)  # stability beats smoothness
                if spans:
                    u, alpha, f, _ = best_over(spans, k, target, prev, self.u_min, self.u_max)
                elif self._unguarded:
                    f |= _F_UNGUARDED  # no_stable_f 'unguarded': keep the unguarded optimum
                else:
                    return self._safe(flags | _NO_STABLE_F)
            flags |= f

        if self._predictive:
            J = s_ff + (2.0 * s_sf + s_ss * u) * u  # Σ (f_j + s_j u − y_r)²
        else:
            d = c + b1 * u - y_ref
            J = d * d  # a product, not **: an overflow gives inf instead of raising
        if not (finite(u) and finite(alpha) and finite(J)):
            return self._safe(flags | _NONFINITE)
        self._alpha_prev = alpha
        self._last = (a, b, alpha, L)
        self._has_last = True
        return u, alpha, alpha_s, rho, J, u_mv, flags

    def _horizon(
        self,
        a1: float,
        a2: float,
        a3: float,
        b1: float,
        b2: float,
        b3: float,
        y0: float,
        y1: float,
        y2: float,
        u1: float,
        u2: float,
        y_ref: float,
    ) -> tuple[float, float, float]:
        """Σ (f_j − y_r)², Σ s_j (f_j − y_r) and Σ s_j² over j = N1 … N2 (module docstring):
        f_j the free response ŷ(t+j) with u(t+i) = 0 for i ≥ 0, s_j the response to a unit
        u(t) = u(t+1) = … held, both by running the model forward."""
        n1, n2 = self._horizon_start, self._horizon_end
        bsum = b1 + b2 + b3
        s_ff = s_sf = s_ss = 0.0
        fa, fb, fc = y2, y1, y0  # f_{j−3}, f_{j−2}, f_{j−1} (the measured past at j = 1)
        sa = sb = sc = 0.0
        ua, ub = u2, u1  # past u entering the free response at j = 1, 2
        for j in range(1, n2 + 1):
            fn = -a1 * fc - a2 * fb - a3 * fa + b2 * ub + b3 * ua
            ua, ub = ub, 0.0
            # s_j = −a1 s_{j−1} − a2 s_{j−2} − a3 s_{j−3} + (b1 + … + b_min(j,3))
            sn = -a1 * sc - a2 * sb - a3 * sa + (b1 if j == 1 else b1 + b2 if j == 2 else bsum)
            fa, fb, fc = fb, fc, fn
            sa, sb, sc = sb, sc, sn
            if j >= n1:
                d = fn - y_ref
                s_ff += d * d
                s_sf += sn * d
                s_ss += sn * sn
        return s_ff, s_sf, s_ss

    def _guard_polys(self, inv: Inverse25, L: Shift12) -> list[list[float]]:
        """g1..g3 > 0 ⇔ both roots of F = 1 + f1 z⁻¹ + f2 z⁻² lie within radius ρ_F:
        ρ² − f2 > 0 and ρ ± f1 + f2/ρ > 0 (Jury's test on F(ρ w)), as cubics in α."""
        rf = self._f_root_max
        m11, m12, m13 = inv[0], inv[1], inv[2]
        m21, m22, m23 = inv[5], inv[6], inv[7]
        f1 = [m11 * L[d] + m12 * L[4 + d] + m13 * L[8 + d] for d in range(4)]
        f2 = [m21 * L[d] + m22 * L[4 + d] + m23 * L[8 + d] for d in range(4)]
        g1 = [-f2[0] + rf * rf, -f2[1], -f2[2], -f2[3]]
        g2 = [rf + f2[0] / rf - f1[0], *(f2[d] / rf - f1[d] for d in range(1, 4))]
        g3 = [rf + f2[0] / rf + f1[0], *(f2[d] / rf + f1[d] for d in range(1, 4))]
        return [g1, g2, g3]

    def _f_stable(self, inv: Inverse25, L: Shift12, alpha: float) -> bool:
        """Whether F(α) has both roots strictly within radius ``f_root_max`` (Jury's test)."""
        rf = self._f_root_max
        x2 = alpha * alpha
        x3 = x2 * alpha
        lv1 = L[0] + L[1] * alpha + L[2] * x2 + L[3] * x3
        lv2 = L[4] + L[5] * alpha + L[6] * x2 + L[7] * x3
        lv3 = L[8] + L[9] * alpha + L[10] * x2 + L[11] * x3
        f1 = inv[0] * lv1 + inv[1] * lv2 + inv[2] * lv3
        f2 = inv[5] * lv1 + inv[6] * lv2 + inv[7] * lv3
        return rf * rf - f2 > 0.0 and rf + f2 / rf - abs(f1) > 0.0

    @property
    def last_w(self) -> tuple[float, float, float, float, float]:
        """w = [f1, f2, g0, g1, g2] of the last successful computation (zeros before one)."""
        if not self._has_last:
            return (0.0, 0.0, 0.0, 0.0, 0.0)
        a, b, alpha, L = self._last
        lv = [polyval3(L[4 * j : 4 * j + 4], alpha) for j in range(3)]
        w = np.linalg.solve(sylvester_matrix(a, b), np.array([*lv, 0.0, 0.0]))
        return (float(w[0]), float(w[1]), float(w[2]), float(w[3]), float(w[4]))

    # -- optimisers ------------------------------------------------------------------------
    def _newton(
        self, k: list[float], b1: float, c: float, y_ref: float, alpha_s: float, u1: float
    ) -> tuple[float, float, int]:
        cfg = self.config
        alpha0 = cfg.newton_alpha0
        lo = cfg.alpha_min_ratio * alpha_s
        alpha = max(lo, min(alpha_s, alpha0))
        eta = cfg.newton_eta
        rho_u, rho_d = cfg.effort_weight, cfg.increment_weight
        weighted = rho_u > 0.0 or rho_d > 0.0
        curv = b1 * b1 + rho_u + rho_d  # ½ ∂²J/∂u²
        for _ in range(cfg.newton_max_iter):
            q0 = polyval3(k, alpha)  # u(α)                         (eq. 4.24)
            q1 = b1 * (c + b1 * q0 - y_ref)  # ½ ∂J/∂u
            q2 = k[1] + (2.0 * k[2] + 3.0 * k[3] * alpha) * alpha  # ∂u/∂α
            q3 = 2.0 * k[2] + 6.0 * k[3] * alpha  # ∂²u/∂α²
            if weighted:  # the control-weighting terms of J (effort_weight, increment_weight)
                q1 += rho_u * q0 + rho_d * (q0 - u1)
                den = curv * q2 * q2 + q1 * q3 + eta
            else:
                den = b1 * b1 * q2 * q2 + q1 * q3 + eta
            if not den > 0.0:
                break  # not locally convex: stop where we are (thesis gives no rule)
            step = (q2 * q1 + eta * (alpha - alpha0)) / den  # eq. 4.27
            new = max(lo, min(alpha_s, alpha - step))
            done = abs(new - alpha) < cfg.newton_tol
            alpha = new
            if done:
                break
        u = polyval3(k, alpha)
        flags = 0
        if u > self.u_max or u < self.u_min:
            flags |= _LIMITED
            limit = self.u_max if u > self.u_max else self.u_min
            roots = real_roots_in([k[0] - limit, k[1], k[2], k[3]], lo, alpha_s)
            if roots:
                alpha = min(roots, key=lambda x: abs(x - alpha))
            else:
                flags |= _UNREACHABLE
            u = limit
        return u, alpha, flags

    @staticmethod
    def _safe(flags: int) -> tuple[float, float, float, float, float, float, int]:
        return (0.0, math.nan, math.nan, math.nan, math.nan, math.nan, flags)

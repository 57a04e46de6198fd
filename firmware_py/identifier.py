"""FLN identifier: ten enhanced inputs, RLS with a variable forgetting factor, ARMA linearisation.

Sign convention (the only one used in this package)
---------------------------------------------------
The plant is the third-order ARMA model of eqs. 4.1-4.3::

    A(z⁻¹) y(t) = B(z⁻¹) u(t) + e(t)
    A = 1 + a1 z⁻¹ + a2 z⁻² + a3 z⁻³,      B = b1 z⁻¹ + b2 z⁻² + b3 z⁻³
    y(t) = −a1 y(t−1) − a2 y(t−2) − a3 y(t−3) + b1 u(t−1) + b2 u(t−2) + b3 u(t−3) + e(t)

The FLN of eq. 2.24 predicts y(t) from ten inputs (time shifted by one against the thesis's
x1 = y(t) predicting y(t+1))::

    φ(t) = [y1, y2, y3, u1, u2, u3, y1−y2, y2−y3, u1−u2, u2−u3]ᵀ,   yk = y(t−k), uk = u(t−k)
    ŷ(t) = θᵀ φ(t),   θ = [μ1 … μ10]ᵀ

The partial derivatives of eqs. 2.33-2.38 are ∂ŷ/∂y1 = μ1 + μ7, ∂ŷ/∂y2 = μ2 − μ7 + μ8, … and
in the A convention the minus signs appear (``shared/notes/identifier-and-pole-shift.md``)::

    a1 = −(μ1 + μ7)   a2 = −(μ2 − μ7 + μ8)   a3 = −(μ3 − μ8)
    b1 =   μ4 + μ9    b2 =   μ5 − μ9 + μ10   b3 =   μ6 − μ10

Covariance bound
----------------
φ = T ψ with ψ = [y1, y2, y3, u1, u2, u3] and a fixed 10×6 matrix T, so the regressor has
rank 6 and plain RLS with λ < 1 inflates P without bound along the four directions it never
sees, and along every direction during quiet operation (covariance wind-up). Measures:

1. **Rank-6 coordinates.** θ and P are kept in the column space of T by construction: with
   an orthonormal basis W of range(T) (10×6, WᵀW = I, W Wᵀ = Π = T (TᵀT)⁻¹ Tᵀ), the state
   is c and S (6×6, symmetric) with θ = W c and P = W S Wᵀ. In these coordinates the
   regressor is z = Wᵀ φ = R ψ (R = Wᵀ T, the upper-triangular Cholesky factor of TᵀT), and
   every step of the 10-weight update below maps exactly to the same step on (c, S, z):
   θᵀφ = cᵀz, φᵀPφ = zᵀSz, Π → I, P² → S², trace P = trace S, ‖θ‖ = ‖c‖. The four
   never-excitable directions are absent, so nothing needs projecting away, and the update
   runs in plain floats (no numpy call per step). :attr:`FlnIdentifier.theta` and
   :attr:`FlnIdentifier.P` give the 10-weight view.
2. **Eigenvalue bound (EFRA-style, Salgado, Goodwin & Middleton 1988).** After the RLS update
   of eq. 2.26, P ← P + β Π − δ P². Along an unexcited direction an eigenvalue p then evolves
   as p/λ − δ p² and settles at p* = (1/λ − 1)/δ. δ is set so that p* = ``p_max`` at
   λ = λ_max (quiet operation, where λ sits at λ_max); the worst case, λ held at λ_min, is
   p_max·(1/λ_min − 1)/(1/λ_max − 1). Along excited directions δ P² is negligible and the
   update is the thesis's. β keeps P from collapsing to zero under persistent excitation.

3. **Freeze without excitation.** With φᵀφ below ``excitation_min`` there is no update at
   all: during long quiet periods the data identify only noise, and a model that drifted
   there answers the next real disturbance badly (the "bursting" of adaptive control).

Innovation gate (not in the thesis)
-----------------------------------
An update whose a-priori error is an outlier, e² > γ·m² + ε (m² the running mean of y² over
``innovation_window`` samples, before this one; ε = ``excitation_min``), is skipped, at most
``innovation_gate_max`` times in a row. A fault, a line switching or a torque step is a jump
the model cannot predict: the first samples after it carry an error as large as y itself
and, with the variable forgetting factor driven to λ_min by that error (eq. 2.30), they
rewrite θ within a few updates. On the five-machine fault study that destroyed the
commissioned model of every unit (b1 changed sign) and made the APSS worse than no PSS
(speed IAE 1.21 [1.02, 1.37] × no PSS over seeds 0-4); with the gate (γ = 1, 20 samples)
0.56 [0.48, 0.68] (docs/apss.md). A persistent change is learnt after the
longest run of skips.

The forgetting factor follows eqs. 2.28-2.31: λ(t) = min{λ0 λ(t−1) + (1 − λ0), 1 − e²/Σ0},
clamped to [λ_min, λ_max].

Numerics: the rank-6 form is the same algorithm as the 10×10 one it replaced (which projected
P back onto range(T) every 32 updates). From the same state one controller step of the two
agrees to ~1e-14 in u (``tests/firmware_py/equivalence_check.py``); against the 10×10 update
θ and P agree to 1e-9 (measured ~1e-14) over 3000 updates (``test_fast_paths.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Final, cast

import numpy as np
import numpy.typing as npt

from firmware_py.config import IdentifierConfig
from firmware_py.errors import SnapshotError
from firmware_py.poly import finite

FloatArray = npt.NDArray[np.float64]
Arma = tuple[float, float, float, float, float, float]
Sym6 = tuple[
    float, float, float, float, float, float, float, float, float, float, float,
    float, float, float, float, float, float, float, float, float, float,
]  # fmt: skip
"""The upper triangle of a symmetric 6×6 matrix, row by row (s11 … s16, s22 … s26, … s66)."""

N_WEIGHTS = 10
N_ARMA = 6
SNAPSHOT_FORMAT = "fln-apss-identifier/1"

# φ = T ψ, ψ = [y1, y2, y3, u1, u2, u3]  (eq. 2.24)
_T = np.zeros((N_WEIGHTS, N_ARMA))
_T[:6, :6] = np.eye(6)
_T[6, 0], _T[6, 1] = 1.0, -1.0
_T[7, 1], _T[7, 2] = 1.0, -1.0
_T[8, 3], _T[8, 4] = 1.0, -1.0
_T[9, 4], _T[9, 5] = 1.0, -1.0
T_MATRIX: FloatArray = _T
"""The fixed map from the six plain inputs ψ to the ten enhanced inputs φ (eq. 2.24)."""

PROJECTOR: FloatArray = _T @ np.linalg.solve(_T.T @ _T, _T.T)
"""Π = T (TᵀT)⁻¹ Tᵀ, the orthogonal projector onto the regressor's column space."""

# TᵀT is block diagonal with two copies of K3 = [[2, −1, 0], [−1, 3, −1], [0, −1, 2]] (the
# y and u columns of T touch disjoint rows). Its Cholesky factor K3 = R3ᵀ R3:
# (Final: constants to the compiled build, not reads of the module's dictionary)
_R11: Final = math.sqrt(2.0)
_R12: Final = -1.0 / math.sqrt(2.0)
_R22: Final = math.sqrt(2.5)
_R23: Final = -1.0 / math.sqrt(2.5)
_R33: Final = math.sqrt(1.6)
_R = np.zeros((N_ARMA, N_ARMA))
for _o in (0, 3):
    _R[_o, _o], _R[_o, _o + 1] = _R11, _R12
    _R[_o + 1, _o + 1], _R[_o + 1, _o + 2] = _R22, _R23
    _R[_o + 2, _o + 2] = _R33
BASIS: FloatArray = _T @ np.linalg.inv(_R)
"""W = T R⁻¹: an orthonormal basis of range(T) (10×6); θ = W c, P = W S Wᵀ, z = Wᵀφ = R ψ."""

# [a1 a2 a3 b1 b2 b3] = S Tᵀ θ with S = diag(−1, −1, −1, 1, 1, 1)   (eqs. 2.33-2.38)
_LINEARISE: FloatArray = np.diag([-1.0, -1.0, -1.0, 1.0, 1.0, 1.0]) @ _T.T
_UPPER = np.triu_indices(N_ARMA)


def enhanced_inputs(y1: float, y2: float, y3: float, u1: float, u2: float, u3: float) -> FloatArray:
    """The ten FLN inputs φ of eq. 2.24 from the last three outputs and inputs."""
    return np.array([y1, y2, y3, u1, u2, u3, y1 - y2, y2 - y3, u1 - u2, u2 - u3])


def linearise(theta: FloatArray) -> Arma:
    """ARMA parameters (a1, a2, a3, b1, b2, b3) from the FLN weights (eqs. 2.33-2.38)."""
    p = _LINEARISE @ theta
    return (float(p[0]), float(p[1]), float(p[2]), float(p[3]), float(p[4]), float(p[5]))


def weights_from_arma(a: tuple[float, float, float], b: tuple[float, float, float]) -> FloatArray:
    """The minimum-norm weights θ in the column space of T that linearise to ``a``, ``b``."""
    d = np.array([-a[0], -a[1], -a[2], b[0], b[1], b[2]])
    # Tᵀ θ = d with θ = T c  →  (TᵀT) c = d
    return np.asarray(_T @ np.linalg.solve(_T.T @ _T, d), dtype=np.float64)


def _arma_of(c: tuple[float, float, float, float, float, float]) -> Arma:
    """(a1, a2, a3, b1, b2, b3) of θ = W c: Tᵀθ = Rᵀc (eqs. 2.33-2.38, signs as above)."""
    c1, c2, c3, c4, c5, c6 = c
    return (
        -(_R11 * c1),
        -(_R12 * c1 + _R22 * c2),
        -(_R23 * c2 + _R33 * c3),
        _R11 * c4,
        _R12 * c4 + _R22 * c5,
        _R23 * c5 + _R33 * c6,
    )


def _sym_to_array(s: Sym6) -> FloatArray:
    out = np.empty((N_ARMA, N_ARMA))
    out[_UPPER] = s
    out.T[_UPPER] = s
    return out


@dataclass(frozen=True, slots=True)
class UpdateResult:
    """What one identifier update did.

    Attributes
    ----------
    error:
        A-priori prediction error e(t) = y(t) − θᵀφ(t) (eq. 2.29), in units of y.
    lam:
        Forgetting factor λ(t) used for this update (eqs. 2.30-2.31).
    diverged:
        True when the update produced a non-finite or out-of-bound state; the previous state
        was kept.
    frozen:
        True when the regressor carried too little excitation (φᵀφ < ``excitation_min``): no
        update was made.
    """

    error: float
    lam: float
    diverged: bool
    frozen: bool = False


class FlnIdentifier:
    """On-line FLN identifier of a third-order ARMA plant (thesis Chapter 2).

    Parameters
    ----------
    config:
        Forgetting-factor law (λ0, Σ0, λ_min, λ_max), initial covariance and the bound
        constants (β, δ).

    Notes
    -----
    Update law, per valid sample (eqs. 2.25-2.31)::

        e = y − θᵀφ
        λ = clamp(min(λ0 λ_prev + 1 − λ0, 1 − e²/Σ0), λ_min, λ_max)
        G = P φ / (λ + φᵀ P φ)
        θ ← θ + G e
        P ← (P − G φᵀ P) / λ
        P ← P + β Π − δ P²

    computed in the rank-6 coordinates of the module docstring (θ = W c, P = W S Wᵀ,
    z = Wᵀφ), where it reads the same with c, S, z and I in place of θ, P, φ and Π.

    Examples
    --------
    >>> from firmware_py.config import IdentifierConfig
    >>> ident = FlnIdentifier(IdentifierConfig())
    >>> r = ident.update(enhanced_inputs(0.0, 0.0, 0.0, 1.0, 0.0, 0.0), 0.5)
    >>> round(r.error, 3)
    0.5
    """

    def __init__(self, config: IdentifierConfig) -> None:
        self.config = config
        self._delta = config.delta
        self._beta = config.beta
        self._p_trace_max = config.p_trace_limit
        self._theta_sq_max = config.theta_limit**2
        self._gamma = config.innovation_gate
        self._gate_a = 1.0 / config.innovation_window
        self._gate_max = config.innovation_gate_max
        # the rest of what every update reads, as attributes (a compiled class reads its own
        # natively; the configuration dataclass is not compiled)
        self._excitation_min = config.excitation_min  # also the innovation gate's floor
        self._lambda0 = config.lambda0
        self._sigma0 = config.sigma0
        self._lambda_min = config.lambda_min
        self._lambda_max = config.lambda_max
        self.gated = 0
        """Updates skipped by the innovation gate since construction."""
        self.last_gated = False
        """Whether the last update was skipped by the innovation gate."""
        self.reset()

    # -- state -----------------------------------------------------------------------------
    def reset(self) -> None:
        """Return to the configured initial weights and covariance."""
        cfg = self.config
        a, b = cfg.a_init, cfg.b_init
        self._set_theta(weights_from_arma((a[0], a[1], a[2]), (b[0], b[1], b[2])))
        p0 = float(cfg.p0)
        self._S: Sym6 = (
            p0, 0.0, 0.0, 0.0, 0.0, 0.0, p0, 0.0, 0.0, 0.0, 0.0,
            p0, 0.0, 0.0, 0.0, p0, 0.0, 0.0, p0, 0.0, p0,
        )  # fmt: skip
        self.lam: float = cfg.lambda_max
        self.updates: int = 0
        self._ms = 0.0  # running mean of y² (innovation gate)
        self._skips = 0  # consecutive gated updates

    def _set_theta(self, theta: FloatArray) -> None:
        c = BASIS.T @ theta  # θ's component in range(T); θ = W c when θ lies there
        self._c = (float(c[0]), float(c[1]), float(c[2]), float(c[3]), float(c[4]), float(c[5]))
        self._arma = _arma_of(self._c)

    @property
    def theta(self) -> FloatArray:
        """The FLN weights θ = [μ1 … μ10] (eq. 2.24), a fresh array (10,)."""
        return np.asarray(BASIS @ np.array(self._c), dtype=np.float64)

    @property
    def P(self) -> FloatArray:
        """The RLS covariance P (10×10, symmetric, in range(T)), a fresh array."""
        return np.asarray(BASIS @ _sym_to_array(self._S) @ BASIS.T, dtype=np.float64)

    def arma(self) -> Arma:
        """The current linearised model (a1, a2, a3, b1, b2, b3)."""
        return self._arma

    def predict(self, phi: FloatArray) -> float:
        """One-step prediction ŷ(t) = θᵀ φ(t)."""
        return float(self.theta @ phi)

    # -- update ----------------------------------------------------------------------------
    def update(self, phi: FloatArray, y: float) -> UpdateResult:
        """Train on one valid sample: regressor ``phi`` (eq. 2.24) and observed output ``y``.

        Never raises on numerical trouble: a non-finite or out-of-bound result is discarded,
        the previous state kept and ``diverged`` set.
        """
        z = BASIS.T @ phi
        e, lam, diverged, frozen = self._update(
            float(z[0]),
            float(z[1]),
            float(z[2]),
            float(z[3]),
            float(z[4]),
            float(z[5]),
            y,
            float(phi @ phi),
        )
        return UpdateResult(e, lam, diverged, frozen)

    def update_signals(
        self, y1: float, y2: float, y3: float, u1: float, u2: float, u3: float, y: float
    ) -> tuple[float, float, bool, bool]:
        """:meth:`update` with φ = ``enhanced_inputs(y1, y2, y3, u1, u2, u3)``, in plain floats.

        Returns (error, lam, diverged, frozen) as in :class:`UpdateResult` (the controller's
        hot path: no array and no result object).
        """
        # z = R ψ (R block diagonal, two copies of R3); φᵀφ = ψᵀ TᵀT ψ = ‖z‖²
        z1 = _R11 * y1 + _R12 * y2
        z2 = _R22 * y2 + _R23 * y3
        z3 = _R33 * y3
        z4 = _R11 * u1 + _R12 * u2
        z5 = _R22 * u2 + _R23 * u3
        z6 = _R33 * u3
        excitation = z1 * z1 + z2 * z2 + z3 * z3 + z4 * z4 + z5 * z5 + z6 * z6
        return self._update(z1, z2, z3, z4, z5, z6, y, excitation)

    def _update(
        self,
        z1: float,
        z2: float,
        z3: float,
        z4: float,
        z5: float,
        z6: float,
        y: float,
        excitation: float,
    ) -> tuple[float, float, bool, bool]:
        """The update law of the class Notes on (c, S) with z = Wᵀφ; unrolled for speed."""
        c1, c2, c3, c4, c5, c6 = self._c
        e = y - (c1 * z1 + c2 * z2 + c3 * z3 + c4 * z4 + c5 * z5 + c6 * z6)
        ms = self._ms
        yy = y * y
        if yy < 1e300:  # an absurd sample does not poison the running mean (NaN fails too)
            self._ms = ms + self._gate_a * (yy - ms)
        if (
            self._gamma > 0.0
            and e * e > self._gamma * ms + self._excitation_min
            and self._skips < self._gate_max
        ):
            self._skips += 1
            self.gated += 1
            self.last_gated = True
            return e, self.lam, False, True
        self._skips = 0
        self.last_gated = False
        if excitation < self._excitation_min:
            return e, self.lam, False, True
        lam0 = self._lambda0
        lam = min(lam0 * self.lam + (1.0 - lam0), 1.0 - e * e / self._sigma0)
        lam = min(max(lam, self._lambda_min), self._lambda_max)
        (
            s11, s12, s13, s14, s15, s16, s22, s23, s24, s25, s26,
            s33, s34, s35, s36, s44, s45, s46, s55, s56, s66,
        ) = self._S  # fmt: skip
        # S z and the denominator λ + zᵀ S z (eq. 2.26)
        v1 = s11 * z1 + s12 * z2 + s13 * z3 + s14 * z4 + s15 * z5 + s16 * z6
        v2 = s12 * z1 + s22 * z2 + s23 * z3 + s24 * z4 + s25 * z5 + s26 * z6
        v3 = s13 * z1 + s23 * z2 + s33 * z3 + s34 * z4 + s35 * z5 + s36 * z6
        v4 = s14 * z1 + s24 * z2 + s34 * z3 + s44 * z4 + s45 * z5 + s46 * z6
        v5 = s15 * z1 + s25 * z2 + s35 * z3 + s45 * z4 + s55 * z5 + s56 * z6
        v6 = s16 * z1 + s26 * z2 + s36 * z3 + s46 * z4 + s56 * z5 + s66 * z6
        den = lam + (z1 * v1 + z2 * v2 + z3 * v3 + z4 * v4 + z5 * v5 + z6 * v6)
        if not (den > 0.0 and finite(den)):
            return e, self.lam, True, False
        # gain G = S z / den; c ← c + G e (eq. 2.25)
        g1 = v1 / den
        g2 = v2 / den
        g3 = v3 / den
        g4 = v4 / den
        g5 = v5 / den
        g6 = v6 / den
        c1, c2, c3 = c1 + g1 * e, c2 + g2 * e, c3 + g3 * e
        c4, c5, c6 = c4 + g4 * e, c5 + g5 * e, c6 + g6 * e
        # Q = (S − G (S z)ᵀ) / λ (eq. 2.26), upper triangle
        q11 = (s11 - g1 * v1) / lam
        q12 = (s12 - g1 * v2) / lam
        q13 = (s13 - g1 * v3) / lam
        q14 = (s14 - g1 * v4) / lam
        q15 = (s15 - g1 * v5) / lam
        q16 = (s16 - g1 * v6) / lam
        q22 = (s22 - g2 * v2) / lam
        q23 = (s23 - g2 * v3) / lam
        q24 = (s24 - g2 * v4) / lam
        q25 = (s25 - g2 * v5) / lam
        q26 = (s26 - g2 * v6) / lam
        q33 = (s33 - g3 * v3) / lam
        q34 = (s34 - g3 * v4) / lam
        q35 = (s35 - g3 * v5) / lam
        q36 = (s36 - g3 * v6) / lam
        q44 = (s44 - g4 * v4) / lam
        q45 = (s45 - g4 * v5) / lam
        q46 = (s46 - g4 * v6) / lam
        q55 = (s55 - g5 * v5) / lam
        q56 = (s56 - g5 * v6) / lam
        q66 = (s66 - g6 * v6) / lam
        # S ← Q + β I − δ Q²: the eigenvalue bound (module docstring, measure 2)
        beta, delta = self._beta, self._delta
        n11 = q11 + (
            beta - delta * (q11 * q11 + q12 * q12 + q13 * q13 + q14 * q14 + q15 * q15 + q16 * q16)
        )
        n12 = q12 - delta * (q11 * q12 + q12 * q22 + q13 * q23 + q14 * q24 + q15 * q25 + q16 * q26)
        n13 = q13 - delta * (q11 * q13 + q12 * q23 + q13 * q33 + q14 * q34 + q15 * q35 + q16 * q36)
        n14 = q14 - delta * (q11 * q14 + q12 * q24 + q13 * q34 + q14 * q44 + q15 * q45 + q16 * q46)
        n15 = q15 - delta * (q11 * q15 + q12 * q25 + q13 * q35 + q14 * q45 + q15 * q55 + q16 * q56)
        n16 = q16 - delta * (q11 * q16 + q12 * q26 + q13 * q36 + q14 * q46 + q15 * q56 + q16 * q66)
        n22 = q22 + (
            beta - delta * (q12 * q12 + q22 * q22 + q23 * q23 + q24 * q24 + q25 * q25 + q26 * q26)
        )
        n23 = q23 - delta * (q12 * q13 + q22 * q23 + q23 * q33 + q24 * q34 + q25 * q35 + q26 * q36)
        n24 = q24 - delta * (q12 * q14 + q22 * q24 + q23 * q34 + q24 * q44 + q25 * q45 + q26 * q46)
        n25 = q25 - delta * (q12 * q15 + q22 * q25 + q23 * q35 + q24 * q45 + q25 * q55 + q26 * q56)
        n26 = q26 - delta * (q12 * q16 + q22 * q26 + q23 * q36 + q24 * q46 + q25 * q56 + q26 * q66)
        n33 = q33 + (
            beta - delta * (q13 * q13 + q23 * q23 + q33 * q33 + q34 * q34 + q35 * q35 + q36 * q36)
        )
        n34 = q34 - delta * (q13 * q14 + q23 * q24 + q33 * q34 + q34 * q44 + q35 * q45 + q36 * q46)
        n35 = q35 - delta * (q13 * q15 + q23 * q25 + q33 * q35 + q34 * q45 + q35 * q55 + q36 * q56)
        n36 = q36 - delta * (q13 * q16 + q23 * q26 + q33 * q36 + q34 * q46 + q35 * q56 + q36 * q66)
        n44 = q44 + (
            beta - delta * (q14 * q14 + q24 * q24 + q34 * q34 + q44 * q44 + q45 * q45 + q46 * q46)
        )
        n45 = q45 - delta * (q14 * q15 + q24 * q25 + q34 * q35 + q44 * q45 + q45 * q55 + q46 * q56)
        n46 = q46 - delta * (q14 * q16 + q24 * q26 + q34 * q36 + q44 * q46 + q45 * q56 + q46 * q66)
        n55 = q55 + (
            beta - delta * (q15 * q15 + q25 * q25 + q35 * q35 + q45 * q45 + q55 * q55 + q56 * q56)
        )
        n56 = q56 - delta * (q15 * q16 + q25 * q26 + q35 * q36 + q45 * q46 + q55 * q56 + q56 * q66)
        n66 = q66 + (
            beta - delta * (q16 * q16 + q26 * q26 + q36 * q36 + q46 * q46 + q56 * q56 + q66 * q66)
        )
        # trace P and ‖θ‖² catch overflow on the diagonal and in θ (bounds as configured);
        # the off-diagonal sum is added so that any non-finite element is caught too
        trace = n11 + n22 + n33 + n44 + n55 + n66
        theta_sq = c1 * c1 + c2 * c2 + c3 * c3 + c4 * c4 + c5 * c5 + c6 * c6
        off = (
            n12 + n13 + n14 + n15 + n16 + n23 + n24 + n25 + n26
            + n34 + n35 + n36 + n45 + n46 + n56
        )  # fmt: skip
        if not (
            finite(trace + theta_sq + off)
            and 0.0 < trace <= self._p_trace_max
            and theta_sq <= self._theta_sq_max
        ):
            return e, self.lam, True, False
        self._S = (
            n11, n12, n13, n14, n15, n16, n22, n23, n24, n25, n26,
            n33, n34, n35, n36, n44, n45, n46, n55, n56, n66,
        )  # fmt: skip
        self._c = (c1, c2, c3, c4, c5, c6)
        self._arma = _arma_of(self._c)
        self.lam = lam
        self.updates += 1
        return e, lam, False, False

    # -- snapshot --------------------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        """The identifier state (θ, P, λ) as plain JSON-serialisable data."""
        return {
            "format": SNAPSHOT_FORMAT,
            "theta": [float(v) for v in self.theta],
            "P": [[float(v) for v in row] for row in self.P],
            "lambda": float(self.lam),
            "updates": int(self.updates),
        }

    def restore(self, snap: dict[str, Any]) -> None:
        """Load a state written by :meth:`snapshot`; raises :class:`SnapshotError` if invalid."""
        if not isinstance(snap, dict) or snap.get("format") != SNAPSHOT_FORMAT:
            raise SnapshotError(f"not an identifier snapshot of format {SNAPSHOT_FORMAT!r}")
        try:
            theta = np.asarray(snap["theta"], dtype=np.float64)
            P = np.asarray(snap["P"], dtype=np.float64)
            lam = float(snap["lambda"])
            updates = int(snap.get("updates", 0))
        except (KeyError, TypeError, ValueError) as exc:
            raise SnapshotError(f"malformed identifier snapshot: {exc}") from exc
        if theta.shape != (N_WEIGHTS,) or P.shape != (N_WEIGHTS, N_WEIGHTS):
            raise SnapshotError(
                f"snapshot shapes theta {theta.shape}, P {P.shape}; expected (10,), (10, 10)"
            )
        if not (np.isfinite(theta).all() and np.isfinite(P).all() and math.isfinite(lam)):
            raise SnapshotError("snapshot holds non-finite numbers")
        if not np.allclose(P, P.T, rtol=1e-9, atol=1e-12 * max(1.0, float(np.abs(P).max()))):
            raise SnapshotError("snapshot covariance P is not symmetric")
        if float(np.trace(P)) > self._p_trace_max or (np.diag(P) < 0.0).any():
            raise SnapshotError("snapshot covariance P is outside the configured bound")
        if not self.config.lambda_min <= lam <= self.config.lambda_max:
            raise SnapshotError(
                f"snapshot lambda {lam} outside [{self.config.lambda_min}, "
                f"{self.config.lambda_max}]"
            )
        # θ ← Π θ and P ← Π sym(P) Π, held as c = Wᵀθ and S = Wᵀ sym(P) W
        S = BASIS.T @ (0.5 * (P + P.T)) @ BASIS
        S = 0.5 * (S + S.T)
        self._set_theta(theta)
        self._S = cast(Sym6, tuple(float(v) for v in S[_UPPER]))
        self.lam = lam
        self.updates = updates

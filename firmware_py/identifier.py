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

1. **Projection.** P is kept in the column space of T: P ← Π P Π with Π = T (TᵀT)⁻¹ Tᵀ
   (and θ ← Π θ), every 32 updates (in exact arithmetic the update never leaves it).
   Predictions and a, b depend on θ only through Tᵀθ, so this changes no output; it
   removes the four directions that can never be excited.
2. **Eigenvalue bound (EFRA-style, Salgado, Goodwin & Middleton 1988).** After the RLS update
   of eq. 2.26, P ← P + β Π − δ P². Along an unexcited direction an eigenvalue p then evolves
   as p/λ − δ p² and settles at p* = (1/λ − 1)/δ. δ is set so that p* = ``p_max`` at
   λ = λ_max (quiet operation, where λ sits at λ_max); the worst case, λ held at λ_min, is
   p_max·(1/λ_min − 1)/(1/λ_max − 1). Along excited directions δ P² is negligible and the
   update is the thesis's. β keeps P from collapsing to zero under persistent excitation.

3. **Freeze without excitation.** With φᵀφ below ``excitation_min`` there is no update at
   all: during long quiet periods the data identify only noise, and a model that drifted
   there answers the next real disturbance badly (the "bursting" of adaptive control).

The forgetting factor follows eqs. 2.28-2.31: λ(t) = min{λ0 λ(t−1) + (1 − λ0), 1 − e²/Σ0},
clamped to [λ_min, λ_max].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from firmware_py.config import IdentifierConfig
from firmware_py.errors import SnapshotError

FloatArray = npt.NDArray[np.float64]

N_WEIGHTS = 10
N_ARMA = 6
SNAPSHOT_FORMAT = "fln-apss-identifier/1"
_PROJECT_EVERY = 32
"""Re-projection period, in updates. In exact arithmetic P stays in range(T) by itself (φ
always lies there); the projection only sweeps out rounding leaks, which the δP² term
bounds anyway, so it need not cost two matrix products every step."""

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

# [a1 a2 a3 b1 b2 b3] = S Tᵀ θ with S = diag(−1, −1, −1, 1, 1, 1)   (eqs. 2.33-2.38)
_LINEARISE: FloatArray = np.diag([-1.0, -1.0, -1.0, 1.0, 1.0, 1.0]) @ _T.T


def enhanced_inputs(y1: float, y2: float, y3: float, u1: float, u2: float, u3: float) -> FloatArray:
    """The ten FLN inputs φ of eq. 2.24 from the last three outputs and inputs."""
    return np.array([y1, y2, y3, u1, u2, u3, y1 - y2, y2 - y3, u1 - u2, u2 - u3])


def linearise(theta: FloatArray) -> tuple[float, float, float, float, float, float]:
    """ARMA parameters (a1, a2, a3, b1, b2, b3) from the FLN weights (eqs. 2.33-2.38)."""
    p = _LINEARISE @ theta
    return (float(p[0]), float(p[1]), float(p[2]), float(p[3]), float(p[4]), float(p[5]))


def weights_from_arma(a: tuple[float, float, float], b: tuple[float, float, float]) -> FloatArray:
    """The minimum-norm weights θ in the column space of T that linearise to ``a``, ``b``."""
    d = np.array([-a[0], -a[1], -a[2], b[0], b[1], b[2]])
    # Tᵀ θ = d with θ = T c  →  (TᵀT) c = d
    return np.asarray(_T @ np.linalg.solve(_T.T @ _T, d), dtype=np.float64)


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
        P ← Π (P + β Π − δ P²) Π,   symmetrised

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
        self._beta_pi = config.beta * PROJECTOR
        self._p_trace_max = config.p_trace_limit
        self._theta_sq_max = config.theta_limit**2
        self.reset()

    # -- state -----------------------------------------------------------------------------
    def reset(self) -> None:
        """Return to the configured initial weights and covariance."""
        cfg = self.config
        self.theta: FloatArray = weights_from_arma(cfg.a0, cfg.b0)
        self.P: FloatArray = cfg.p0 * PROJECTOR.copy()
        self.lam: float = cfg.lambda_max
        self.updates: int = 0

    def arma(self) -> tuple[float, float, float, float, float, float]:
        """The current linearised model (a1, a2, a3, b1, b2, b3)."""
        return linearise(self.theta)

    def predict(self, phi: FloatArray) -> float:
        """One-step prediction ŷ(t) = θᵀ φ(t)."""
        return float(self.theta @ phi)

    # -- update ----------------------------------------------------------------------------
    def update(self, phi: FloatArray, y: float) -> UpdateResult:
        """Train on one valid sample: regressor ``phi`` (eq. 2.24) and observed output ``y``.

        Never raises on numerical trouble: a non-finite or out-of-bound result is discarded,
        the previous state kept and ``diverged`` set.
        """
        cfg = self.config
        theta, P = self.theta, self.P
        e = y - float(theta @ phi)
        if float(phi @ phi) < cfg.excitation_min:
            return UpdateResult(e, self.lam, False, True)
        lam = min(cfg.lambda0 * self.lam + (1.0 - cfg.lambda0), 1.0 - e * e / cfg.sigma0)
        lam = min(max(lam, cfg.lambda_min), cfg.lambda_max)
        Pphi = P @ phi
        den = lam + float(phi @ Pphi)
        if not (den > 0.0 and math.isfinite(den)):
            return UpdateResult(e, self.lam, True)
        gain = Pphi / den
        theta_new = theta + gain * e
        P_new = (P - np.outer(gain, Pphi)) / lam
        P_new += self._beta_pi - self._delta * (P_new @ P_new)
        if self.updates % _PROJECT_EVERY == 0:
            # rounding hygiene: back into range(T), and symmetric
            P_new = PROJECTOR @ P_new @ PROJECTOR
            P_new = 0.5 * (P_new + P_new.T)
            theta_new = PROJECTOR @ theta_new
            if not np.isfinite(P_new).all():
                return UpdateResult(e, self.lam, True)
        # Every step: trace and ‖θ‖² catch overflow on the diagonal and in θ; a non-finite
        # off-diagonal element reaches θ (through P φ) at the next update and is caught then.
        trace = float(np.trace(P_new))
        theta_sq = float(theta_new @ theta_new)
        if not (
            math.isfinite(trace + theta_sq)
            and 0.0 < trace <= self._p_trace_max
            and theta_sq <= self._theta_sq_max
        ):
            return UpdateResult(e, self.lam, True)
        self.theta = theta_new
        self.P = P_new
        self.lam = lam
        self.updates += 1
        return UpdateResult(e, lam, False)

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
        self.theta = PROJECTOR @ theta
        self.P = PROJECTOR @ (0.5 * (P + P.T)) @ PROJECTOR
        self.lam = lam
        self.updates = updates

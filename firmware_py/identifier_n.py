"""The FLN identifier for any ARMA order n (numpy): the order-3 identifier generalised.

Model (the sign convention of :mod:`firmware_py.identifier`)::

    A(z⁻¹) y(t) = B(z⁻¹) u(t) + e(t),  A = 1 + a1 z⁻¹ + … + a_n z⁻ⁿ,  B = b1 z⁻¹ + … + b_n z⁻ⁿ

FLN enhanced inputs (eq. 2.24 generalised): the n past outputs and inputs and their n − 1
first differences each, 4n − 2 inputs::

    φ(t) = [y1 … yn, u1 … un, y1 − y2, …, y(n−1) − yn, u1 − u2, …, u(n−1) − un]ᵀ = T ψ

with ψ = [y1 … yn, u1 … un] (yk = y(t−k)). Collecting terms (eqs. 2.33-2.38 generalised),
Tᵀθ = [−a1 … −an, b1 … bn]. For n = 3 this is exactly the thesis's ten inputs and the
module :mod:`firmware_py.identifier` (which runs the same update in unrolled plain floats).

The regressor has rank 2n; the state is held in the coordinates of an orthonormal basis of
its column space (θ = W c, P = W S Wᵀ, z = Wᵀφ = R ψ with R the Cholesky factor of TᵀT), and
the update law, the eigenvalue bound, the excitation freeze and the innovation gate are those
of :class:`~firmware_py.identifier.FlnIdentifier`, term for term (tested to 1e-12 against it
for n = 3).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import numpy.typing as npt

from firmware_py.config import IdentifierConfig
from firmware_py.errors import SnapshotError

FloatArray = npt.NDArray[np.float64]
SNAPSHOT_FORMAT = "fln-apss-identifier-n/1"


def fln_matrix(n: int) -> FloatArray:
    """T of φ = T ψ for order n: (4n − 2) × 2n (module docstring)."""
    T = np.zeros((4 * n - 2, 2 * n))
    T[: 2 * n, : 2 * n] = np.eye(2 * n)
    row = 2 * n
    for block in (0, n):
        for k in range(n - 1):
            T[row, block + k], T[row, block + k + 1] = 1.0, -1.0
            row += 1
    return T


class FlnIdentifierN:
    """On-line FLN identifier of an order-n ARMA plant (module docstring).

    Parameters
    ----------
    config:
        As :class:`~firmware_py.identifier.FlnIdentifier`; ``config.order`` is n.
    """

    def __init__(self, config: IdentifierConfig) -> None:
        self.config = config
        self.order = n = config.order
        self._T = fln_matrix(n)
        self._R = np.linalg.cholesky(self._T.T @ self._T).T  # upper: TᵀT = Rᵀ R
        self._W = self._T @ np.linalg.inv(self._R)
        self._delta = config.delta
        self._beta = config.beta
        self._p_trace_max = config.p_trace_limit
        self._theta_sq_max = config.theta_limit**2
        self._gamma = config.innovation_gate
        self._gate_a = 1.0 / config.innovation_window
        self._gate_floor = config.excitation_min
        self._gate_max = config.innovation_gate_max
        self.gated = 0
        self.last_gated = False
        self.reset()

    def reset(self) -> None:
        """Return to the configured initial model and covariance."""
        cfg = self.config
        d = np.concatenate((-np.asarray(cfg.a_init), np.asarray(cfg.b_init)))
        self._c: FloatArray = np.linalg.solve(self._R.T, d)  # Rᵀ c = Tᵀθ
        self._S: FloatArray = float(cfg.p0) * np.eye(2 * self.order)
        self.lam = cfg.lambda_max
        self.updates = 0
        self._ms = 0.0
        self._skips = 0
        self._arma = self._arma_of(self._c)

    def _arma_of(self, c: FloatArray) -> tuple[float, ...]:
        d = self._R.T @ c
        n = self.order
        return tuple(float(-v) for v in d[:n]) + tuple(float(v) for v in d[n:])

    def arma(self) -> tuple[float, ...]:
        """(a1 … a_n, b1 … b_n)."""
        return self._arma

    @property
    def theta(self) -> FloatArray:
        """The FLN weights θ (4n − 2,)."""
        return np.asarray(self._W @ self._c, dtype=np.float64)

    @property
    def P(self) -> FloatArray:
        """The RLS covariance in the weight space ((4n − 2) × (4n − 2))."""
        return np.asarray(self._W @ self._S @ self._W.T, dtype=np.float64)

    def update_vec(
        self, ypast: FloatArray, upast: FloatArray, y: float
    ) -> tuple[float, float, bool, bool]:
        """Train on y(t) with ``ypast`` = [y(t−1) … y(t−n)], ``upast`` = [u(t−1) … u(t−n)].

        Returns (error, λ, diverged, frozen) as :meth:`FlnIdentifier.update_signals`.
        """
        cfg = self.config
        z = self._R @ np.concatenate((ypast, upast))
        e = float(y - self._c @ z)
        ms = self._ms
        yy = y * y
        if yy < 1e300:
            self._ms = ms + self._gate_a * (yy - ms)
        if (
            self._gamma > 0.0
            and e * e > self._gamma * ms + self._gate_floor
            and self._skips < self._gate_max
        ):
            self._skips += 1
            self.gated += 1
            self.last_gated = True
            return e, self.lam, False, True
        self._skips = 0
        self.last_gated = False
        if float(z @ z) < cfg.excitation_min:
            return e, self.lam, False, True
        lam = min(cfg.lambda0 * self.lam + (1.0 - cfg.lambda0), 1.0 - e * e / cfg.sigma0)
        lam = min(max(lam, cfg.lambda_min), cfg.lambda_max)
        S = self._S
        v = S @ z
        den = lam + float(z @ v)
        if not (den > 0.0 and math.isfinite(den)):
            return e, self.lam, True, False
        g = v / den
        c = self._c + g * e
        Q = (S - np.outer(g, v)) / lam
        Q = 0.5 * (Q + Q.T)
        Sn = Q + self._beta * np.eye(2 * self.order) - self._delta * (Q @ Q)
        trace = float(np.trace(Sn))
        if not (
            np.all(np.isfinite(Sn))
            and np.all(np.isfinite(c))
            and 0.0 < trace <= self._p_trace_max
            and float(c @ c) <= self._theta_sq_max
        ):
            return e, self.lam, True, False
        self._S = Sn
        self._c = c
        self._arma = self._arma_of(c)
        self.lam = lam
        self.updates += 1
        return e, lam, False, False

    def snapshot(self) -> dict[str, Any]:
        """The state as plain JSON-serialisable data."""
        return {
            "format": SNAPSHOT_FORMAT,
            "order": self.order,
            "c": [float(v) for v in self._c],
            "S": [[float(v) for v in row] for row in self._S],
            "lambda": float(self.lam),
            "updates": int(self.updates),
        }

    def restore(self, snap: dict[str, Any]) -> None:
        """Load a :meth:`snapshot`; raises :class:`SnapshotError` and changes nothing if bad."""
        if not isinstance(snap, dict) or snap.get("format") != SNAPSHOT_FORMAT:
            raise SnapshotError(f"not an identifier snapshot of format {SNAPSHOT_FORMAT!r}")
        m = 2 * self.order
        try:
            if int(snap["order"]) != self.order:
                raise SnapshotError(f"snapshot order {snap['order']}, identifier {self.order}")
            c = np.asarray(snap["c"], dtype=np.float64)
            S = np.asarray(snap["S"], dtype=np.float64)
            lam = float(snap["lambda"])
            updates = int(snap.get("updates", 0))
        except (KeyError, TypeError, ValueError) as exc:
            raise SnapshotError(f"malformed identifier snapshot: {exc}") from exc
        if c.shape != (m,) or S.shape != (m, m):
            raise SnapshotError(f"snapshot shapes c {c.shape}, S {S.shape}; expected ({m},)")
        if not (np.isfinite(c).all() and np.isfinite(S).all() and math.isfinite(lam)):
            raise SnapshotError("snapshot holds non-finite numbers")
        if not np.allclose(S, S.T, rtol=1e-9, atol=1e-12 * max(1.0, float(np.abs(S).max()))):
            raise SnapshotError("snapshot covariance is not symmetric")
        if float(np.trace(S)) > self._p_trace_max or (np.diag(S) < 0.0).any():
            raise SnapshotError("snapshot covariance is outside the configured bound")
        if not self.config.lambda_min <= lam <= self.config.lambda_max:
            raise SnapshotError(f"snapshot lambda {lam} outside the configured range")
        self._c = c
        self._S = 0.5 * (S + S.T)
        self._arma = self._arma_of(c)
        self.lam = lam
        self.updates = updates

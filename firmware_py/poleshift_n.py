"""Pole-shift control of an order-n ARMA model (numpy): :mod:`firmware_py.poleshift` generalised.

With F = 1 + f1 z⁻¹ + … + f_{n−1} z^{−(n−1)} and G = g0 + … + g_{n−1} z^{−(n−1)}, the identity
A F + B G = T(α) (eq. 4.10, T of :mod:`firmware_py.shift`) is the (2n − 1)-square Sylvester
system M w = L(α) (eq. 4.11 generalised) for w = [f1 … f_{n−1}, g0 … g_{n−1}], and the control
u(t) = Xᵀ M⁻¹ L(α) with X = [−u(t−1) … −u(t−n+1), −y(t) … −y(t−n+1)] (eqs. 4.13-4.14) is a
polynomial of degree ≤ n in α (eq. 4.15). The criteria, the α interval, the slew window and
the exact optimiser are those of the order-3 controller (:mod:`firmware_py.alpha_opt`) with
the polynomial helpers of any degree.

Controller-pole guard: F has degree n − 1, so the admissible α are not given by a few
cubic inequalities as for n = 3. The optimum over the whole window is checked first (F's
roots by ``numpy.roots``); if F is not stable there, the window is scanned at
:data:`GUARD_GRID` points, each run of admissible points becomes an interval whose ends are
refined by bisection to 1e-6 in α, and the optimum is taken over those intervals. Bounded
time: at most GUARD_GRID + 40 root computations.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt

from firmware_py.alpha_opt import UNREACHABLE, alpha_window, best_over, exact_on
from firmware_py.config import PoleShiftConfig
from firmware_py.poleshift import ALPHA_CEILING, PsFlag
from firmware_py.poly import critical_points_any, polyval, root_in_bracket_any
from firmware_py.shift import shift_polys

FloatArray = npt.NDArray[np.float64]
GUARD_GRID = 33
"""Points of the scan of the α window when the unconstrained optimum has an unstable F."""

_ILL = int(PsFlag.ILL_CONDITIONED)
_B1_SMALL = int(PsFlag.B1_SMALL)
_NONFINITE = int(PsFlag.NONFINITE)
_LIMITED = int(PsFlag.LIMITED)
_NO_FF = int(PsFlag.NO_FEEDFORWARD)
_NO_MODE = int(PsFlag.NO_MODE)
_NO_STABLE_F = int(PsFlag.NO_STABLE_F)
_F_UNGUARDED = int(PsFlag.F_UNGUARDED)


def sylvester_matrix_n(
    a: Sequence[float] | FloatArray, b: Sequence[float] | FloatArray
) -> FloatArray:
    """M of eq. 4.11 for order n: column i of f_i holds A shifted by i, of g_i B shifted by i."""
    n = len(a)
    m = 2 * n - 1
    A = np.concatenate(([1.0], np.asarray(a, dtype=np.float64)))
    B = np.concatenate(([0.0], np.asarray(b, dtype=np.float64)))
    M = np.zeros((m, m))
    for i in range(1, n):  # f_i multiplies z⁻ⁱ A: rows k = i … i + n
        for j in range(n + 1):
            if 1 <= i + j <= m:
                M[i + j - 1, i - 1] = A[j]
    for i in range(n):  # g_i multiplies z⁻ⁱ B
        for j in range(n + 1):
            if 1 <= i + j <= m:
                M[i + j - 1, n - 1 + i] = B[j]
    return M


class PoleShiftControllerN:
    """Computes u(t) from an order-n model (module docstring).

    Parameters
    ----------
    config, u_min, u_max, period_s:
        As :class:`~firmware_py.poleshift.PoleShiftController`.
    order:
        n ≥ 2.
    """

    def __init__(
        self, config: PoleShiftConfig, u_min: float, u_max: float, period_s: float, order: int
    ) -> None:
        if order < 2:
            raise ValueError(f"order must be ≥ 2, got {order}")
        self.config = config
        self.u_min = u_min
        self.u_max = u_max
        self.period_s = period_s
        self.order = order
        self._modal = config.shift == "modal"
        self._guard = math.isfinite(config.f_root_max)
        self._unguarded = config.no_stable_f == "unguarded"
        self._alpha_prev = math.nan
        self._last_w: FloatArray | None = None

    def reset(self) -> None:
        """Forget the previous α."""
        self._alpha_prev = math.nan

    @property
    def last_w(self) -> tuple[float, ...]:
        """w = [f1 … f_{n−1}, g0 … g_{n−1}] of the last successful computation."""
        if self._last_w is None:
            return (0.0,) * (2 * self.order - 1)
        return tuple(float(v) for v in self._last_w)

    def compute_values(
        self,
        a: Sequence[float],
        b: Sequence[float],
        yh: Sequence[float],
        uh: Sequence[float],
        y_ref: float = 0.0,
    ) -> tuple[float, float, float, float, float, float, int]:
        """(u, alpha, alpha_bound, pole_radius, J, u_mv, flags) for time t.

        ``yh`` = [y(t) … y(t−n+1)], ``uh`` = [u(t−1) … u(t−n+1)] (at least n − 1 values).
        Never raises.
        """
        cfg = self.config
        n = self.order
        av = np.asarray(a, dtype=np.float64)
        bv = np.asarray(b, dtype=np.float64)
        y = np.asarray(yh[:n], dtype=np.float64)
        u = np.asarray(uh[: n - 1], dtype=np.float64)
        if not (np.isfinite(av).all() and np.isfinite(bv).all() and np.isfinite(y).all()) or not (
            np.isfinite(u).all() and math.isfinite(y_ref)
        ):
            return _safe(_NONFINITE)
        M = sylvester_matrix_n(av, bv)
        try:
            Minv: FloatArray = np.asarray(np.linalg.inv(M), dtype=np.float64)
        except np.linalg.LinAlgError:
            return _safe(_ILL)
        cond = float(np.abs(M).sum(axis=0).max() * np.abs(Minv).sum(axis=0).max())
        if not (math.isfinite(cond) and cond <= cfg.max_condition):
            return _safe(_ILL)
        flags = 0
        Lp, rho, moved = shift_polys(av, self._modal, cfg.modal_band_hz, self.period_s)
        if not moved:
            flags |= _NO_MODE
        X = np.concatenate((-u, -y))
        r = X @ Minv[:, :n]  # the terms of Xᵀ M⁻¹ that meet L's n rows
        k = r @ Lp  # u(α), ascending coefficients (degree ≤ n)
        if cfg.reference_feedforward and y_ref != 0.0:
            b_sum = float(bv.sum())
            if abs(b_sum) > cfg.b1_min:
                ff = Lp.sum(axis=0)
                ff[0] += 1.0 + float(av.sum())
                k = k + (y_ref / b_sum) * ff
            else:
                flags |= _NO_FF
        kl = [float(v) for v in k]
        alpha_s = min(
            (1.0 - cfg.sigma) / rho if rho > 0.0 else math.inf, cfg.alpha_cap, ALPHA_CEILING
        )
        # free response f_j and unit-step response s_j of the model over the horizon
        c1 = float(-av @ y + bv[1:] @ u) if n > 1 else 0.0  # Xᵀβ: ŷ(t+1) with u(t) = 0
        b1 = float(bv[0])
        u_mv = (y_ref - c1) / b1 if abs(b1) >= cfg.b1_min else math.nan
        rho_u, rho_d = cfg.effort_weight, cfg.increment_weight
        u1 = float(uh[0]) if n > 1 else 0.0
        if cfg.criterion == "predictive":
            s_ff, s_sf, s_ss = _horizon_sums(av, bv, y, u, y_ref, cfg.horizon_start, cfg.horizon)
            small = s_ss < cfg.b1_min * cfg.b1_min
            target = (rho_d * u1 - s_sf) / (s_ss + rho_u + rho_d) if not small else 0.0
        else:
            s_ff = s_sf = s_ss = 0.0
            small = abs(b1) < cfg.b1_min
            bb = b1 * b1
            target = (bb * u_mv + rho_d * u1) / (bb + rho_u + rho_d) if not small else 0.0
        lo = cfg.alpha_min_ratio * alpha_s
        prev = self._alpha_prev
        helpers = (critical_points_any, polyval, root_in_bracket_any)
        if small:
            flags |= _B1_SMALL
            alpha = max(lo, min(alpha_s, cfg.alpha_fallback))
            out = polyval(kl, alpha)
            if out > self.u_max or out < self.u_min:
                out = min(self.u_max, max(self.u_min, out))
                flags |= _LIMITED
            if self._guard and not self._f_stable(Minv, Lp, alpha):
                if not self._unguarded:
                    return _safe(flags | _NO_STABLE_F)
                flags |= _F_UNGUARDED
        else:
            wlo, whi = alpha_window(lo, alpha_s, prev, cfg.alpha_slew)
            out, alpha, f, _ = exact_on(
                kl, target, wlo, whi, prev, self.u_min, self.u_max, *helpers
            )
            if self._guard and not f & UNREACHABLE and not self._f_stable(Minv, Lp, alpha):
                spans = self._admissible(Minv, Lp, wlo, whi)
                if not spans and (wlo, whi) != (lo, alpha_s):
                    spans = self._admissible(Minv, Lp, lo, alpha_s)
                if spans:
                    out, alpha, f, _ = best_over(
                        spans, kl, target, prev, self.u_min, self.u_max, *helpers
                    )
                elif self._unguarded:
                    f |= _F_UNGUARDED
                else:
                    return _safe(flags | _NO_STABLE_F)
            flags |= f
        if cfg.criterion == "predictive":
            J = s_ff + (2.0 * s_sf + s_ss * out) * out
        else:
            d = c1 + b1 * out - y_ref
            J = d * d
        if not (math.isfinite(out) and math.isfinite(alpha) and math.isfinite(J)):
            return _safe(flags | _NONFINITE)
        self._alpha_prev = alpha
        self._last_w = Minv @ _l_at(Lp, alpha)
        return out, alpha, alpha_s, rho, J, u_mv, flags

    def _f_stable(self, Minv: FloatArray, Lp: FloatArray, alpha: float) -> bool:
        w = Minv[: self.order - 1] @ _l_at(Lp, alpha)
        if self.order == 2:
            return abs(float(w[0])) < self.config.f_root_max
        return bool(np.max(np.abs(np.roots(np.concatenate(([1.0], w))))) < self.config.f_root_max)

    def _admissible(
        self, Minv: FloatArray, Lp: FloatArray, lo: float, hi: float
    ) -> list[tuple[float, float]]:
        """Intervals of [lo, hi] where F is stable: a grid scan refined by bisection."""
        if hi <= lo:
            return [(lo, lo)] if self._f_stable(Minv, Lp, lo) else []
        grid = np.linspace(lo, hi, GUARD_GRID)
        ok = [self._f_stable(Minv, Lp, float(x)) for x in grid]
        spans: list[tuple[float, float]] = []
        i = 0
        while i < len(grid):
            if not ok[i]:
                i += 1
                continue
            j = i
            while j + 1 < len(grid) and ok[j + 1]:
                j += 1
            p, q = float(grid[i]), float(grid[j])
            if i > 0:
                p = self._edge(Minv, Lp, float(grid[i - 1]), p)
            if j + 1 < len(grid):
                q = self._edge(Minv, Lp, float(grid[j + 1]), q)
            spans.append((min(p, q), max(p, q)))
            i = j + 1
        return spans

    def _edge(self, Minv: FloatArray, Lp: FloatArray, bad: float, good: float) -> float:
        """Bisection between an inadmissible and an admissible α to 1e-6: the admissible end."""
        for _ in range(20):
            if abs(good - bad) <= 1e-6:
                break
            mid = 0.5 * (good + bad)
            if self._f_stable(Minv, Lp, mid):
                good = mid
            else:
                bad = mid
        return good


def _l_at(Lp: FloatArray, alpha: float) -> FloatArray:
    """The vector L(α) of eq. 4.11 (length 2n − 1) from its polynomial rows."""
    n = Lp.shape[0]
    powers = alpha ** np.arange(Lp.shape[1])
    out = np.zeros(2 * n - 1)
    out[:n] = Lp @ powers
    return out


def _horizon_sums(
    a: FloatArray, b: FloatArray, y: FloatArray, u: FloatArray, y_ref: float, n1: int, n2: int
) -> tuple[float, float, float]:
    """Σ (f_j − y_r)², Σ s_j (f_j − y_r), Σ s_j² over j = N1 … N2 (order n; see poleshift)."""
    n = a.shape[0]
    ys = list(y[::-1])  # y(t−n+1) … y(t)
    us = [*u[::-1].tolist(), 0.0]  # u(t−n+1) … u(t−1), then u(t) = 0 (free response)
    ss = [0.0] * n
    uu = [*([0.0] * (n - 1)), 1.0]  # the unit step from u(t) on
    s_ff = s_sf = s_ss = 0.0
    for j in range(1, n2 + 1):
        fn = -sum(a[i] * ys[-1 - i] for i in range(n)) + sum(
            b[i] * us[-1 - i] for i in range(n) if len(us) - 1 - i >= 0
        )
        sn = -sum(a[i] * ss[-1 - i] for i in range(n)) + sum(b[i] * uu[-1 - i] for i in range(n))
        ys.append(fn)
        ss.append(sn)
        us.append(0.0)
        uu.append(1.0)
        if j >= n1:
            d = fn - y_ref
            s_ff += d * d
            s_sf += sn * d
            s_ss += sn * sn
    return s_ff, s_sf, s_ss


def _safe(flags: int) -> tuple[float, float, float, float, float, float, int]:
    return (0.0, math.nan, math.nan, math.nan, math.nan, math.nan, flags)

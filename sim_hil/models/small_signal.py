"""Numerical linearisation and modal analysis of a plant's derivative function.

``A = ∂f/∂x`` by central finite differences around an equilibrium, then eigenvalues,
eigenvectors and participation factors ``p_ki = |v_ki · w_ik|`` (right eigenvector ``v_i``,
left eigenvector ``w_i`` = row ``i`` of ``V⁻¹``), normalised to sum to one per mode.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from sim_hil.blocks import FloatArray


def numerical_jacobian(
    f: Callable[[FloatArray], FloatArray], x0: FloatArray, rel_step: float = 1e-6
) -> FloatArray:
    """Central-difference Jacobian of ``f`` at ``x0``; shape ``(n, n)``, ``A[i, j] = ∂f_i/∂x_j``.

    The step for state ``j`` is ``rel_step · max(1, |x0_j|)``, so the truncation error is
    ``O(step²)`` and round-off ``O(ε/step)``, both about 1e-10 relative for the default.
    """
    n = x0.shape[0]
    A = np.empty((n, n))
    for j in range(n):
        h = rel_step * max(1.0, abs(float(x0[j])))
        xp = x0.copy()
        xm = x0.copy()
        xp[j] += h
        xm[j] -= h
        A[:, j] = (f(xp) - f(xm)) / (2.0 * h)
    return A


@dataclass(frozen=True)
class Mode:
    """One eigenvalue (upper half-plane member of a complex pair) of a linearised plant.

    Attributes
    ----------
    eigenvalue:
        λ = σ + jω_d, s⁻¹.
    freq_hz:
        Damped frequency ω_d/(2π), Hz.
    damping_ratio:
        ζ = −σ/|λ| (1 for a real stable eigenvalue).
    participation:
        Normalised participation factor per state name.
    """

    eigenvalue: complex
    freq_hz: float
    damping_ratio: float
    participation: dict[str, float]


def modes(A: FloatArray, state_names: Sequence[str]) -> list[Mode]:
    """All modes of ``A`` (one per complex pair, imaginary part ≥ 0), fastest first."""
    lam, V = np.linalg.eig(A)
    W = np.linalg.inv(V)
    out: list[Mode] = []
    for i in np.argsort(-np.abs(lam)):
        li = complex(lam[i])
        if li.imag < 0.0:
            continue
        p = np.abs(V[:, i] * W[i, :])
        total = float(p.sum())
        part = {n: float(v) / total for n, v in zip(state_names, p, strict=True)}
        mag = abs(li)
        zeta = -li.real / mag if mag > 0.0 else math.nan
        out.append(Mode(li, li.imag / (2.0 * math.pi), zeta, part))
    return out


def electromechanical_mode(
    A: FloatArray,
    state_names: Sequence[str],
    mechanical_states: Sequence[str] = ("delta", "omega"),
    band_hz: tuple[float, float] = (0.1, 5.0),
) -> Mode:
    """The oscillatory mode in ``band_hz`` with the largest participation of ``mechanical_states``.

    Raises
    ------
    ValueError
        If no oscillatory mode lies in the band.
    """
    candidates = [m for m in modes(A, state_names) if band_hz[0] <= m.freq_hz <= band_hz[1]]
    if not candidates:
        raise ValueError(f"no oscillatory mode between {band_hz[0]} and {band_hz[1]} Hz")
    return max(candidates, key=lambda m: sum(m.participation[s] for s in mechanical_states))

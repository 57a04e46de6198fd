"""Electromechanical modes of a linearised multi-machine plant, with per-machine participation.

From the state matrix ``A`` (s⁻¹) and its state names (``"G1.delta"``, ``"G1.omega"``, ...):
eigenvalues ``λ = σ ± jω_d``, right eigenvectors ``v`` and left eigenvectors ``w`` (rows of
``V⁻¹``), participation factors ``p_si = |v_si w_is|`` normalised to one per mode
(:mod:`~sim_hil.models.small_signal`). A mode is *electromechanical* when it oscillates in
``band_hz`` and the rotor states (δ, ω of every machine) hold at least ``min_mechanical``
of its participation. Its participation per machine is that machine's δ + ω share of the
rotor participation; its *mode shape* is the speed entries of ``v``, scaled so that the
largest is 1 (machines with opposite phase swing against each other).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sim_hil.blocks import FloatArray


@dataclass(frozen=True)
class ElectromechanicalMode:
    """One electromechanical mode (upper half-plane eigenvalue of a complex pair).

    Attributes
    ----------
    eigenvalue:
        λ = σ + jω_d, s⁻¹.
    freq_hz:
        ω_d / 2π, Hz.
    damping_ratio:
        ζ = −σ/|λ|.
    participation:
        Machine name → share of the rotor-state participation (sums to 1).
    shape:
        Machine name → speed entry of the right eigenvector, largest magnitude 1.
    mechanical_share:
        Fraction of the mode's total participation held by rotor states.
    kind:
        From the mode shape, counting machines whose speed entry is at least
        ``significant`` (0.3) of the largest: ``"local"`` when one machine swings alone
        (against a system that barely moves), ``"inter-machine"`` when two single machines
        swing against each other, ``"inter-area"`` when a group of two or more swings
        against another machine or group, ``"common"`` when all swinging machines are in
        phase.
    """

    eigenvalue: complex
    freq_hz: float
    damping_ratio: float
    participation: dict[str, float]
    shape: dict[str, complex]
    mechanical_share: float
    kind: str


def electromechanical_modes(
    A: FloatArray,
    state_names: Sequence[str],
    machines: Sequence[str],
    band_hz: tuple[float, float] = (0.05, 4.0),
    min_mechanical: float = 0.2,
    significant: float = 0.3,
) -> list[ElectromechanicalMode]:
    """Electromechanical modes of ``A`` (shape ``(m, m)``), slowest first.

    Parameters
    ----------
    A:
        State matrix, s⁻¹.
    state_names:
        ``m`` names; machine ``u``'s rotor states are ``f"{u}.delta"`` and ``f"{u}.omega"``.
    machines:
        Machine names.
    band_hz:
        Frequency band of the modes searched, Hz.
    min_mechanical:
        Minimum rotor-state share of the participation.
    significant:
        Smallest mode-shape magnitude (largest = 1) that counts a machine as swinging.
    """
    index = {name: i for i, name in enumerate(state_names)}
    rotor = {u: [index[f"{u}.delta"], index[f"{u}.omega"]] for u in machines}
    lam, V = np.linalg.eig(A)
    W = np.linalg.inv(V)
    found: list[ElectromechanicalMode] = []
    for i in range(lam.size):
        li = complex(lam[i])
        f = li.imag / (2.0 * math.pi)
        if not band_hz[0] <= f <= band_hz[1]:
            continue
        p = np.abs(V[:, i] * W[i, :])
        p = p / p.sum()
        per = {u: float(p[idx].sum()) for u, idx in rotor.items()}
        mech = sum(per.values())
        if mech < min_mechanical:
            continue
        part = {u: v / mech for u, v in per.items()}
        speeds = np.array([V[index[f"{u}.omega"], i] for u in machines])
        speeds = speeds / speeds[np.argmax(np.abs(speeds))]
        shape = {u: complex(s) for u, s in zip(machines, speeds, strict=True)}
        found_kind = _kind(shape, significant)
        found.append(
            ElectromechanicalMode(
                eigenvalue=li,
                freq_hz=f,
                damping_ratio=-li.real / abs(li),
                participation=part,
                shape=shape,
                mechanical_share=mech,
                kind=found_kind,
            )
        )
    return sorted(found, key=lambda m: m.freq_hz)


def _kind(shape: dict[str, complex], significant: float) -> str:
    """Classify a mode shape (see :class:`ElectromechanicalMode`)."""
    moving = [u for u, s in shape.items() if abs(s) >= significant]
    if len(moving) == 1:
        return "local"
    ref = max(moving, key=lambda u: abs(shape[u]))
    same = [u for u in moving if (shape[u] / shape[ref]).real >= 0.0]
    other = [u for u in moving if u not in same]
    if not other:
        return "common"
    if len(same) == 1 and len(other) == 1:
        return "inter-machine"
    return "inter-area"

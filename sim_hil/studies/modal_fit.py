"""Modal estimation from time responses: damped sinusoids fitted by the matrix pencil method.

The post-disturbance speed deviations of several machines (channels) are modelled over a
window of ``N`` samples, step ``Δt``, as one sum of damped exponentials shared by every
channel,

    y_c[k] = Σ_i R_ci z_i^k,   z_i = exp(λ_i Δt),   λ_i = σ_i + jω_i,   k = 0 … N−1,

which is exactly the free response of a linear system (plus a constant, z = 1, for a step
to a new equilibrium). The poles ``z_i`` are estimated by the matrix pencil method (Hua and
Sarkar, IEEE Trans. ASSP 38(5), 1990) on the multi-channel signal: the Hankel matrices of
the channels, ``Y_c[i, j] = y_c[i + j]`` with pencil parameter ``L = N/2`` (the noise
optimum lies between N/3 and N/2), are stacked one above the other, ``Y = [Y_1; …; Y_C]``
(shape ``C(N−L) × (L+1)``), so that every channel constrains the same poles. With the
``M`` dominant right singular vectors ``V_M`` of ``Y``, the poles are the eigenvalues of
``V_1⁺ V_2`` (``V_1``, ``V_2``: ``V_M`` without its last / first row). The residues ``R``
follow by linear least squares on the Vandermonde matrix of the poles.

Model order ``M`` (:func:`matrix_pencil`): the number of singular values above
``max(sv_rel · s_1, noise_factor · median(s))``, capped at ``max_order``. ``sv_rel`` (1e-4,
80 dB) is the floor for noise-free simulation data; the median of the singular values
estimates the noise floor of a noisy record (with ``M ≪ L`` most singular values are
noise), and ``noise_factor`` = 3 keeps the order out of it. For a linear response, orders
beyond the true one are harmless: the extra poles fit noise or numerical residue with
small energy and are dropped by the energy threshold. A response shaped by limiters or an
adapting controller has no true order; the extra poles then come as close clusters or as
cancelling pairs, which :meth:`ModalFit.merge` and the energy bound below deal with.

Naming (:func:`match_modes`): each pole goes to the reference mode (e.g. an eigenvalue of
the linearised plant) within ±30 % in frequency whose shape it resembles most (modal
assurance criterion ≥ 0.7); the poles of one reference are merged into one mode.

Energy threshold (:meth:`ModalFit.present`, :func:`match_modes`): a mode (a conjugate
pair, or several merged poles) is *present* when its energy share is at least
``energy_min`` (1 %) of the window's signal energy ``Σ_c Σ_k y_c[k]²``. The share is the
energy of its contribution ``Σ_c Σ_k |2 Re(R_ci z_i^k)|²``, bounded by the energy of the
record's projection onto that contribution (:meth:`ModalFit.share`): an over-fitted
non-linear response can hold poles with large contributions that cancel each other, and
they must not count as large modes.

Tolerances (``tests/sim_hil/test_modal_fit.py``): on three 5-channel damped sinusoids
(0.64, 1.02, 1.38 Hz, ζ 0.033-0.080) plus an offset and a slow real exponential, 9 s at
20 Hz, with white noise at 25 dB SNR, the frequencies are recovered within 1 % and the
damping ratios within 0.01 absolute over 20 seeds (largest errors over 50 seeds: 0.27 %
and 0.0034; at 20 dB, 0.5 % and 0.009); on the free response of the linearised
five-machine plant after torque impulses (no noise, all of its modes in the signal) the
electromechanical eigenvalues are recovered within 0.1 % in frequency and 0.001 in ζ
(observed: 2e-5). A fitted ζ is a property of the window: with limiters active (the
stabilisers' ±0.1 pu) or an adapting controller the response is not that of one linear
system, and the fit gives the damping that the window shows (the residual and
:attr:`FittedMode.spread` say how well).

Cost: one SVD of a (5·90)×91 matrix and small least-squares problems, 10-60 ms per
20 Hz, 9 s, five-channel window.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]

SV_REL = 1e-4
"""Singular-value floor relative to the largest (noise-free data), see the module docstring."""
NOISE_FACTOR = 3.0
"""Order cut-off above the median singular value (the noise floor of a noisy record)."""
MAX_ORDER = 40
"""Largest model order (number of poles, real or complex) fitted."""
PENCIL_SPAN_S = 12.0
"""Longest span of the pencil parameter L (columns of the Hankel matrix − 1), s: L =
min(N/2, PENCIL_SPAN_S/Δt). Up to 2·12 = 24 s windows this is the usual L = N/2 (every
study scenario is ≤ 20 s: their fits are unchanged); past it the SVD costs O(N·L²),
linear in the window's length, instead of O(N³). 12 s holds ≥ 2 periods of the slowest
mode of the 0.2-2 Hz band."""
ENERGY_MIN = 0.01
"""Smallest energy share (of the window's signal energy) of a mode reported as present."""
BAND_HZ = (0.1, 4.0)
"""Frequency band of the electromechanical modes reported by :func:`fit_modes`, Hz."""


def pencil_cap(dt: float) -> int:
    """The largest pencil parameter L for sample spacing ``dt`` (:data:`PENCIL_SPAN_S`)."""
    return max(4, round(PENCIL_SPAN_S / dt))


@dataclass(frozen=True)
class PencilFit:
    """Poles and residues of a multi-channel matrix pencil fit.

    Attributes
    ----------
    z:
        Discrete poles, shape ``(M,)`` (complex; conjugate pairs for real data).
    residues:
        ``R``, shape ``(M, C)``: ``y_c[k] ≈ Σ_i R[i, c] z_i^k``.
    singular_values:
        Of the stacked Hankel matrix, descending.
    order:
        ``M``, the number of poles kept.
    residual:
        ‖y − ŷ‖ / ‖y‖ (Frobenius, over the window and the channels).
    """

    z: ComplexArray
    residues: ComplexArray
    singular_values: FloatArray
    order: int
    residual: float


def matrix_pencil(
    y: FloatArray,
    order: int | None = None,
    *,
    sv_rel: float = SV_REL,
    noise_factor: float = NOISE_FACTOR,
    max_order: int = MAX_ORDER,
    max_l: int | None = None,
) -> PencilFit:
    """Multi-channel matrix pencil fit of ``y`` (shape ``(N, C)``, equal sample spacing).

    Parameters
    ----------
    y:
        Samples, one column per channel (any unit; the fit is linear in ``y``).
    order:
        Model order ``M``; ``None`` selects it from the singular values (module docstring).
    sv_rel, noise_factor, max_order:
        Order selection: singular values above ``max(sv_rel·s_1, noise_factor·median(s))``,
        at most ``max_order`` of them.
    max_l:
        Largest pencil parameter L (``None``: L = N/2; :func:`pencil_cap` for the span of
        :data:`PENCIL_SPAN_S`).

    Raises
    ------
    ValueError
        If ``y`` is not two-dimensional with at least 8 finite samples per channel.
    """
    y = np.asarray(y, dtype=np.float64)
    if y.ndim == 1:
        y = y[:, None]
    if y.ndim != 2 or y.shape[0] < 8 or not np.all(np.isfinite(y)):
        raise ValueError(f"y must be (N ≥ 8, C) and finite, got shape {y.shape}")
    n, _ = y.shape
    L = n // 2 if max_l is None else max(1, min(n // 2, max_l))
    rows = n - L
    # stacked Hankel matrices: block c, row i, column j holds y[i + j, c]
    idx = np.arange(rows)[:, None] + np.arange(L + 1)[None, :]
    Y = np.concatenate([y[idx, c] for c in range(y.shape[1])], axis=0)
    # the right singular vectors and the singular values of Y are those of its QR factor R
    # ((L+1) × (L+1)): the SVD of the tall Y would also form its left vectors, which the
    # pencil does not use (2-2.3× the time for Y of 1700-6800 rows)
    _, s, Vh = np.linalg.svd(np.linalg.qr(Y, mode="r"))
    if order is None:
        floor = max(sv_rel * float(s[0]), noise_factor * float(np.median(s)))
        order = int(np.count_nonzero(s > floor))
    order = max(1, min(order, max_order, L))
    V = Vh[:order].T  # (L+1, M), the dominant right singular vectors
    z = np.linalg.eigvals(np.linalg.lstsq(V[:-1], V[1:], rcond=None)[0]).astype(np.complex128)
    Z = z[None, :] ** np.arange(n)[:, None]  # Vandermonde, (N, M)
    R = np.linalg.lstsq(Z, y.astype(np.complex128), rcond=None)[0].astype(np.complex128)
    fit = (Z @ R).real
    norm = float(np.linalg.norm(y))
    residual = float(np.linalg.norm(y - fit)) / norm if norm > 0.0 else 0.0
    return PencilFit(z, R, s, order, residual)


@dataclass(frozen=True)
class FittedMode:
    """One oscillatory mode identified in a response window.

    Attributes
    ----------
    freq_hz:
        Damped frequency ω/2π, Hz.
    damping_ratio:
        ζ = −σ/|λ| (negative: growing).
    sigma:
        Real part σ of λ = ln(z)/Δt, s⁻¹.
    energy_share:
        Share of the window's signal energy (all channels) in this mode
        (:meth:`ModalFit.share`): for well separated modes, the energy of its
        reconstructed contribution; never above one.
    shape:
        Channel name → complex residue of the upper-half-plane pole, largest magnitude 1
        (the mode shape as seen in the measured signals).
    amplitude:
        Channel name → amplitude 2|R_ci| at the window's start (unit of ``y``).
    poles:
        Number of pencil poles merged into this mode (1: a single pole, see
        :meth:`ModalFit.merge`).
    spread:
        Merged modes: relative residual of the single damped sinusoid fitted to the sum of
        the merged poles' contributions (0 for a single pole; large when the window shows
        a frequency or damping that changes with time).
    """

    freq_hz: float
    damping_ratio: float
    sigma: float
    energy_share: float
    shape: dict[str, complex]
    amplitude: dict[str, float]
    poles: int = 1
    spread: float = 0.0


POLE_FLOOR = 1e-3
"""Energy share below which a pencil pole is dropped as numerical residue."""


def _mode(
    z: complex, r: ComplexArray, dt: float, channels: Sequence[str], share: float
) -> FittedMode:
    lam = complex(np.log(z)) / dt
    ref = r[int(np.argmax(np.abs(r)))]
    return FittedMode(
        freq_hz=lam.imag / (2.0 * math.pi),
        damping_ratio=-lam.real / abs(lam),
        sigma=lam.real,
        energy_share=share,
        shape={c: complex(v / ref) for c, v in zip(channels, r, strict=True)},
        amplitude={c: 2.0 * float(abs(v)) for c, v in zip(channels, r, strict=True)},
    )


@dataclass(frozen=True, eq=False)
class ModalFit:
    """Result of :func:`fit_modes`: the oscillatory poles found in a window.

    Attributes
    ----------
    poles:
        Oscillatory pencil poles in the band with an energy share ≥ :data:`POLE_FLOOR`,
        slowest first (use :meth:`present` for those above the reporting threshold).
    window_s:
        (start, end) of the fitted samples, s.
    order:
        Model order of the pencil fit.
    residual:
        Relative residual of the whole fit (see :class:`PencilFit`); a few 1e-3 for the
        free response of a linear plant, more for a response shaped by limiters or by an
        adapting controller.
    channels:
        Channel names, in the column order of ``y``.
    dt:
        Sample spacing, s.
    samples:
        The fitted samples ``y``, shape ``(n, C)``.
    vandermonde:
        ``Z[k, i] = z_i^k`` over every pencil pole, shape ``(n, M)``.
    residues:
        The pencil fit's residues, shape ``(M, C)``.
    columns:
        Per entry of :attr:`poles`, the columns of ``Z`` of its pole and of its conjugate.
    """

    poles: tuple[FittedMode, ...]
    window_s: tuple[float, float]
    order: int
    residual: float
    channels: tuple[str, ...]
    dt: float
    samples: FloatArray
    vandermonde: ComplexArray
    residues: ComplexArray
    columns: tuple[tuple[int, int], ...]

    def present(self, energy_min: float = ENERGY_MIN) -> list[FittedMode]:
        """The poles whose energy share is at least ``energy_min``."""
        return [m for m in self.poles if m.energy_share >= energy_min]

    def contribution(self, indices: Sequence[int]) -> FloatArray:
        """Reconstructed contribution of the poles ``indices`` (into :attr:`poles`), (n, C)."""
        cols = [c for i in indices for c in dict.fromkeys(self.columns[i])]
        return np.asarray((self.vandermonde[:, cols] @ self.residues[cols]).real, np.float64)

    def share(self, indices: Sequence[int]) -> float:
        """Energy share of the poles ``indices`` (into :attr:`poles`) taken together.

        The smaller of (a) the energy of their reconstructed contribution and (b) the
        energy of the record's least-squares projection onto their contributions (each
        pole's shape across the channels fixed, a free complex amplitude per pole), both
        over Σ_c Σ_k y_c[k]². For well separated modes the two agree; (b) bounds the share
        of poles whose large contributions cancel each other or a real pole (an
        over-fitted non-linear response), (a) that of a weak mode next to a strong one
        with a similar shape.
        """
        y = self.samples
        total = float(np.sum(y**2))
        if total == 0.0:
            return 0.0
        c = self.contribution(indices)
        own = float(np.sum(c**2)) / total
        cols: list[FloatArray] = []
        for i in indices:
            j = self.columns[i][0]
            q = (self.vandermonde[:, j : j + 1] * self.residues[j][None, :]).ravel()
            cols += [q.real, q.imag]
        B = np.column_stack(cols)
        yv = y.ravel()
        p = B @ np.linalg.lstsq(B, yv, rcond=None)[0]
        return min(own, float(p @ p) / total)

    def merge(self, indices: Sequence[int]) -> FittedMode:
        """One mode from the poles ``indices`` (into :attr:`poles`), as the window shows it.

        The poles' contributions are summed and one damped sinusoid (a pencil fit of order
        2 on the sum) is fitted to it: a single pole comes back unchanged; a cluster of
        close poles (a mode whose frequency or damping drifts over the window, or that a
        high-order fit split) becomes its least-squares single-mode equivalent, with the
        misfit in :attr:`FittedMode.spread`; its energy share is the cluster's
        :meth:`share`.
        """
        if not indices:
            raise ValueError("merge needs at least one pole")
        if len(indices) == 1:
            return self.poles[indices[0]]
        share = self.share(indices)
        pf = matrix_pencil(self.contribution(indices), order=2, max_l=pencil_cap(self.dt))
        up = [i for i, zi in enumerate(pf.z) if zi.imag > 0.0]
        if not up:  # the sum looks aperiodic: keep its strongest pole
            best = max(indices, key=lambda i: self.poles[i].energy_share)
            return replace(self.poles[best], energy_share=share, poles=len(indices), spread=1.0)
        k = up[0]
        mode = _mode(complex(pf.z[k]), pf.residues[k], self.dt, self.channels, share)
        return replace(mode, poles=len(indices), spread=pf.residual)


def fit_modes(
    t: FloatArray,
    y: FloatArray,
    channels: Sequence[str],
    window_s: tuple[float, float],
    *,
    band_hz: tuple[float, float] = BAND_HZ,
    order: int | None = None,
) -> ModalFit:
    """Oscillatory poles of ``y`` (shape ``(len(t), C)``) over ``window_s`` (s, both ends in).

    ``t`` (s) must be equally spaced. See the module docstring for the method and the order
    selection; :meth:`ModalFit.present` applies the energy threshold and :func:`match_modes`
    names the modes after reference (small-signal) modes.

    Raises
    ------
    ValueError
        If shapes disagree or the window holds fewer than 8 samples.

    Examples
    --------
    >>> t = np.arange(0.0, 10.0, 0.05)
    >>> y = np.exp(-0.4 * t) * np.cos(2 * np.pi * 1.2 * t)
    >>> m = fit_modes(t, y[:, None], ["G1"], (0.0, 10.0)).present()[0]
    >>> f"{m.freq_hz:.4f} Hz, ζ = {m.damping_ratio:.4f}"
    '1.2000 Hz, ζ = 0.0530'
    """
    t = np.asarray(t, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if y.ndim == 1:
        y = y[:, None]
    if y.shape != (t.size, len(channels)):
        raise ValueError(f"y has shape {y.shape}, expected ({t.size}, {len(channels)})")
    sel = (t >= window_s[0] - 1e-9) & (t <= window_s[1] + 1e-9)
    if np.count_nonzero(sel) < 8:
        raise ValueError(f"window {window_s} holds fewer than 8 samples")
    tw, yw = t[sel], y[sel]
    dt = float(tw[1] - tw[0])
    fit = matrix_pencil(yw, order, max_l=pencil_cap(dt))
    Z = fit.z[None, :] ** np.arange(tw.size)[:, None]
    base = ModalFit((), (0.0, 0.0), 0, 0.0, tuple(channels), dt, yw, Z, fit.residues, ())
    found: list[tuple[complex, int, int]] = []
    for i, zi in enumerate(fit.z):
        f = float(np.angle(zi)) / (2.0 * math.pi * dt)
        if zi.imag > 0.0 and band_hz[0] <= f <= band_hz[1]:
            j = int(np.argmin(np.abs(fit.z - np.conj(zi))))
            found.append((complex(zi), i, j))
    cols = tuple((i, j) for _, i, j in found)
    base = replace(base, columns=cols)
    poles = []
    for k, (zi, i, j) in enumerate(found):
        share = base.share([k])
        if share >= POLE_FLOOR:
            poles.append((_mode(zi, fit.residues[i], dt, channels, share), (i, j)))
    poles.sort(key=lambda mc: mc[0].freq_hz)
    return replace(
        base,
        poles=tuple(m for m, _ in poles),
        window_s=(float(tw[0]), float(tw[-1])),
        order=fit.order,
        residual=fit.residual,
        columns=tuple(c for _, c in poles),
    )


def mac(a: Sequence[complex] | ComplexArray, b: Sequence[complex] | ComplexArray) -> float:
    """Modal assurance criterion |aᴴb|² / (‖a‖²‖b‖²) of two mode shapes, in [0, 1]."""
    u = np.asarray(a, dtype=np.complex128)
    v = np.asarray(b, dtype=np.complex128)
    den = float(np.vdot(u, u).real * np.vdot(v, v).real)
    return float(abs(np.vdot(u, v)) ** 2 / den) if den > 0.0 else 0.0


@dataclass(frozen=True)
class ReferenceMode:
    """A mode to look for, e.g. an eigenvalue of the linearised plant.

    Attributes
    ----------
    name:
        Label used in reports.
    freq_hz:
        Its frequency, Hz.
    shape:
        Channel name → complex mode-shape entry in the measured signals (any scaling).
    """

    name: str
    freq_hz: float
    shape: dict[str, complex]


FREQ_TOL = 0.3
"""A pole matches a reference mode only within ±30 % of its frequency (stabilisers move
modes by tens of per cent; the five-machine modes are 0.64-1.38 Hz, the closest pair 3 %
apart, which the shape tells apart)."""
MAC_MIN = 0.7
"""Smallest modal assurance criterion for a pole to match a reference mode. The matches of
stabilised five-machine runs have MAC 0.8-1.0; a 0.50 Hz mode in which G3 swings alone
against the rest has MAC 0.59 with the 0.64 Hz inter-area mode and is a different mode."""
CLUSTER_FREQ = 0.1
"""Unmatched poles within 10 % in frequency and MAC ≥ :data:`CLUSTER_MAC` are one mode."""
CLUSTER_MAC = 0.8


@dataclass(frozen=True)
class MatchedModes:
    """Modes of a window named after reference modes (:func:`match_modes`).

    Attributes
    ----------
    matched:
        Reference name → the window's mode (merged over its poles), or ``None`` when it is
        not excited (no pole, or an energy share below the threshold).
    mac:
        Reference name → MAC of the matched mode's shape with the reference's (NaN: none).
    others:
        Present modes that match no reference, slowest first.
    """

    matched: dict[str, FittedMode | None]
    mac: dict[str, float]
    others: list[FittedMode]


def match_modes(
    fit: ModalFit,
    refs: Sequence[ReferenceMode],
    *,
    freq_tol: float = FREQ_TOL,
    mac_min: float = MAC_MIN,
    energy_min: float = ENERGY_MIN,
) -> MatchedModes:
    """Assign each pole of ``fit`` to the reference mode it resembles most.

    A pole is a candidate for reference ``r`` when ``|f − f_r| ≤ freq_tol·f_r`` and its
    shape's MAC with ``r.shape`` is at least ``mac_min``; it goes to the candidate of the
    highest MAC. The poles of one reference are merged (:meth:`ModalFit.merge`); the merged
    mode is reported when its energy share is at least ``energy_min``. The remaining poles
    are clustered (neighbours in frequency within :data:`CLUSTER_FREQ`, shapes with MAC ≥
    :data:`CLUSTER_MAC`), merged, and reported under ``others`` above the same threshold.
    """
    ch = fit.channels
    vec = [np.array([p.shape[c] for c in ch]) for p in fit.poles]
    groups: dict[str, list[int]] = {r.name: [] for r in refs}
    rest: list[int] = []
    for i, p in enumerate(fit.poles):
        best, best_mac = "", mac_min
        for r in refs:
            if abs(p.freq_hz - r.freq_hz) > freq_tol * r.freq_hz:
                continue
            m = mac(vec[i], [r.shape[c] for c in ch])
            if m >= best_mac:
                best, best_mac = r.name, m
        if best:
            groups[best].append(i)
        else:
            rest.append(i)
    matched: dict[str, FittedMode | None] = {}
    macs: dict[str, float] = {}
    for r in refs:
        idx = groups[r.name]
        mode = fit.merge(idx) if idx else None
        if mode is not None and mode.energy_share < energy_min:
            mode = None
        matched[r.name] = mode
        macs[r.name] = (
            mac([mode.shape[c] for c in ch], [r.shape[c] for c in ch]) if mode else math.nan
        )
    clusters: list[list[int]] = []
    for i in rest:  # poles are sorted by frequency
        last = clusters[-1][-1] if clusters else -1
        if (
            last >= 0
            and fit.poles[i].freq_hz <= (1.0 + CLUSTER_FREQ) * fit.poles[last].freq_hz
            and mac(vec[i], vec[last]) >= CLUSTER_MAC
        ):
            clusters[-1].append(i)
        else:
            clusters.append([i])
    others = [m for m in (fit.merge(c) for c in clusters) if m.energy_share >= energy_min]
    return MatchedModes(matched, macs, sorted(others, key=lambda m: m.freq_hz))


__all__ = [
    "FittedMode",
    "MatchedModes",
    "ModalFit",
    "PencilFit",
    "ReferenceMode",
    "fit_modes",
    "mac",
    "match_modes",
    "matrix_pencil",
]

"""Output chatter of a stabiliser: how much its sampled output Vs alternates.

On the output record u(t) at the controller rate (20 Hz, Nyquist 10 Hz):

``d2``
    mean |u(t) − 2u(t−1) + u(t−2)|, pu: a sample-to-sample alternation of amplitude A gives
    4A, a 1.5 Hz sinusoid of amplitude A about 0.35A.
``hf_rms``
    RMS of u's spectral content above :data:`HF_HZ` (FFT of u minus its mean), pu.
``flip``
    share of steps where the increment Δu changes sign with |Δu| > 1e-3 pu both times.

Used by ``benchmarks/apss_chatter.py`` and the operating-envelope sweeps
(:mod:`sim_hil.studies.envelope`).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

HF_HZ = 5.0
"""Lower edge of the band counted by ``hf_rms``, Hz."""
FLIP_MIN_PU = 1e-3
"""Smallest |Δu| (pu) that counts for ``flip``."""


def second_difference(u: npt.ArrayLike) -> float:
    """``d2``: mean |u(t) − 2u(t−1) + u(t−2)| of the record ``u`` (pu); 0 below 3 samples."""
    x = np.asarray(u, dtype=np.float64)
    if x.size < 3:
        return 0.0
    return float(np.mean(np.abs(np.diff(x, 2))))


def chatter(u: npt.ArrayLike, rate_hz: float) -> dict[str, float]:
    """The three chatter metrics of the module docstring for one output record ``u`` (pu)
    sampled at ``rate_hz``."""
    x = np.asarray(u, dtype=np.float64)
    if x.size < 3:
        return {"d2": 0.0, "hf_rms": 0.0, "flip": 0.0}
    d1 = np.diff(x)
    xc = x - np.mean(x)
    spec = np.fft.rfft(xc)
    f = np.fft.rfftfreq(len(xc), 1.0 / rate_hz)
    spec[f < HF_HZ] = 0.0
    hf = np.fft.irfft(spec, len(xc))
    big = np.abs(d1) > FLIP_MIN_PU
    flips = (d1[1:] * d1[:-1] < 0) & big[1:] & big[:-1]
    return {
        "d2": second_difference(x),
        "hf_rms": float(np.sqrt(np.mean(hf * hf))),
        "flip": float(np.mean(flips)),
    }


__all__ = ["FLIP_MIN_PU", "HF_HZ", "chatter", "second_difference"]

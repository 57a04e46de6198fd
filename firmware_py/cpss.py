"""Digital conventional PSS: IEEE 421.5 PSS1A (thesis Appendix B.4/B.5) at the controller rate.

Block order (``shared/notes/ieee-421-5.md``)::

    ΔP → 1/(1+sT6) → K_S → sT5/(1+sT5) → 1/(1+A1 s+A2 s²) → (1+sT1)/(1+sT2) → (1+sT3)/(1+sT4)
       → clamp(V_STMIN, V_STMAX) → Vs

Each block is discretised by Tustin with pre-warping at ``prewarp_hz`` (1 Hz by default, the
middle of the 0.2-2 Hz electromechanical band on a log scale). Tustin keeps the phase of
the lead-lags, which is what a PSS is tuned for. With T2, T4, T6 of 5-10 ms against a 50 ms
period the fast poles map near z = −0.4…−0.7: they ring at Nyquist for a few samples after a
step, which is the price of any 20 Hz implementation of these constants. Measured agreement
with the continuous transfer function is recorded in ``tests/firmware_py/test_cpss.py``.
"""

from __future__ import annotations

import cmath
import math

from firmware_py.config import CpssConfig
from firmware_py.dsp import Section, lag, lead_lag, tustin_constant, washout


class DigitalPSS1A:
    """PSS1A as a cascade of Tustin sections.

    Parameters
    ----------
    config:
        PSS1A constants (K_S, T1..T6, A1, A2, V_STMAX, V_STMIN) and the pre-warp frequency.
    h:
        Sampling period, s.

    Examples
    --------
    >>> from firmware_py.config import CpssConfig
    >>> pss = DigitalPSS1A(CpssConfig(), h=0.05)
    >>> pss.step(0.0)
    0.0
    """

    def __init__(self, config: CpssConfig, h: float) -> None:
        self.config = config
        self.h = h
        p = config.prewarp_hz
        c = tustin_constant(h, p)
        sections: list[Section] = [lag(config.T6, h, config.KS, p)]
        wo = washout(config.T5, h, p)
        if wo is not None:
            sections.append(wo)
        if config.A1 != 0.0 or config.A2 != 0.0:
            sections.append(Section.second_order((0.0, 0.0, 1.0), (config.A2, config.A1, 1.0), c))
        sections.append(lead_lag(config.T1, config.T2, h, p))
        sections.append(lead_lag(config.T3, config.T4, h, p))
        self.sections = sections
        self.saturated = False
        self._vst_min = config.VSTMIN  # read at every step: a compiled class's own attribute
        self._vst_max = config.VSTMAX

    def step(self, dp: float) -> float:
        """Advance one period with input ΔP (pu); returns Vs (pu), clamped."""
        x = dp
        for s in self.sections:
            x = s.step(x)
        lo, hi = self._vst_min, self._vst_max
        self.saturated = not lo <= x <= hi
        return min(hi, max(lo, x))

    def reset(self, dp: float = 0.0) -> None:
        """Steady state for a constant input ΔP (the washout makes the output 0)."""
        x = dp
        for s in self.sections:
            s.reset(x)
            x = s.dc_gain * x
        self.saturated = False

    def frequency_response(self, f_hz: float) -> complex:
        """Linear (unclamped) discrete response H(e^{jωh}) at ``f_hz``."""
        z = cmath.exp(1j * 2.0 * math.pi * f_hz * self.h)
        out = complex(1.0)
        for s in self.sections:
            out *= s.response(z)
        return out


def pss1a_continuous_response(config: CpssConfig, f_hz: float) -> complex:
    """The continuous PSS1A transfer function H(jω) (linear part, no clamp)."""
    s = 1j * 2.0 * math.pi * f_hz
    H = config.KS / (1.0 + s * config.T6)
    H *= s * config.T5 / (1.0 + s * config.T5)
    H /= 1.0 + config.A1 * s + config.A2 * s * s
    H *= (1.0 + s * config.T1) / (1.0 + s * config.T2)
    H *= (1.0 + s * config.T3) / (1.0 + s * config.T4)
    return complex(H)

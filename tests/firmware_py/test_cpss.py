"""Digital PSS1A against the continuous transfer function (thesis data, 20 Hz).

Stated tolerances (measured margins in the comments):

* frequency response, 0.1-2 Hz (the electromechanical band): |H_d|/|H| within 5 %, phase
  within 3° (measured: ≤ +3 % and ≤ 1°);
* 3-5 Hz: magnitude within 50 %, phase within 10° (measured +11 % at 3 Hz, +45 % and −4° at
  5 Hz: the PSS1A has a high-frequency gain of K_S·T1·T3/(T2·T4) = 100·K_S up to ~16 Hz,
  above the 10 Hz Nyquist frequency, and Tustin compresses that region towards Nyquist);
* step response at the sample instants t ≥ 0.6 s: within 2 % of the continuous peak
  (measured 1.2 % at 0.6 s, < 0.1 % from 1 s). Before
  that the digital response rings at Nyquist (poles of T2, T4, T6 map to z ≈ −0.43…−0.67;
  errors up to 28 % of the peak in the first samples, 10 % at 0.25 s), which no 20 Hz
  Tustin image of 5-10 ms time constants avoids. Raising those constants to h/2 removes
  the ringing but costs 18° of phase at 1 Hz, the wrong trade for a PSS.
"""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest
from scipy import signal

from firmware_py.config import CpssConfig
from firmware_py.cpss import DigitalPSS1A, pss1a_continuous_response

H = 0.05


def _continuous_tf(cfg: CpssConfig) -> signal.TransferFunction:
    num = np.polymul(np.polymul([cfg.KS * cfg.T5, 0.0], [cfg.T1, 1.0]), [cfg.T3, 1.0])
    den = np.polymul(
        np.polymul([cfg.T6, 1.0], [cfg.T5, 1.0]), np.polymul([cfg.T2, 1.0], [cfg.T4, 1.0])
    )
    return signal.TransferFunction(num, den)


@pytest.mark.parametrize(
    "f, mag_tol, ph_tol",
    [
        *[(f, 0.05, 3.0) for f in (0.1, 0.2, 0.5, 1.0, 1.5, 2.0)],
        *[(f, 0.50, 10.0) for f in (3.0, 4.0, 5.0)],
    ],
)
def test_frequency_response(f: float, mag_tol: float, ph_tol: float) -> None:
    cfg = CpssConfig()
    d = DigitalPSS1A(cfg, H).frequency_response(f)
    c = pss1a_continuous_response(cfg, f)
    assert abs(abs(d) / abs(c) - 1.0) <= mag_tol
    dphase = math.degrees(cmath.phase(d / c))
    assert abs(dphase) <= ph_tol


def test_continuous_reference_agrees_with_scipy() -> None:
    cfg = CpssConfig()
    _, resp = signal.freqresp(_continuous_tf(cfg), w=[2 * math.pi * 1.0])
    assert resp[0] == pytest.approx(pss1a_continuous_response(cfg, 1.0), rel=1e-9)


def test_step_response_matches_at_samples() -> None:
    cfg = CpssConfig(VSTMAX=10.0, VSTMIN=-10.0)  # linear range: no clamp
    pss = DigitalPSS1A(cfg, H)
    n = 200
    yd = np.array([pss.step(1.0) for _ in range(n)])
    t = np.arange(n) * H
    _, yc = signal.step(_continuous_tf(cfg), T=np.linspace(0, t[-1], 20001))
    yc_s = np.interp(t, np.linspace(0, t[-1], 20001), yc)
    peak = np.max(np.abs(yc))
    late = t >= 0.6 - 1e-9
    assert np.max(np.abs(yd[late] - yc_s[late])) <= 0.02 * peak


def test_washout_gives_zero_steady_state_and_clamp() -> None:
    pss = DigitalPSS1A(CpssConfig(), H)
    out = [pss.step(1.0) for _ in range(2000)]
    assert abs(out[-1]) < 1e-6
    assert max(out) == pytest.approx(0.1)  # 100× high-frequency gain × K_S saturates
    pss.reset(0.3)
    assert pss.step(0.3) == pytest.approx(0.0, abs=1e-12)


def test_second_order_filter_section() -> None:
    """A1, A2 ≠ 0 adds 1/(1 + A1 s + A2 s²); check its response at 1 Hz to 3 %."""
    cfg = CpssConfig(A1=0.02, A2=0.001)
    d = DigitalPSS1A(cfg, H).frequency_response(1.0)
    c = pss1a_continuous_response(cfg, 1.0)
    assert abs(d / c - 1.0) < 0.03

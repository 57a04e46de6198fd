"""Why the APSS struggles on five machines: a third-order model of one unit's speed.

The pole-shift law of the firmware (``firmware_py.poleshift.solve_fg``), frozen with the best
third-order ARMA model of G3's Vs → washout(ω0·Δω) path, closes a loop on the linearised
five-machine plant (20 Hz, zero-order hold, the runner's 3 s Tustin washout). Even with
that model, which is fitted by least squares to noise-free data of the true plant (an
"oracle" the on-line identifier cannot beat), the law damps what the model holds (G3's
1.38 Hz local mode) and takes damping from what it does not (the 0.64 Hz inter-area mode,
in which G3 also swings): spill-over into unmodelled modes. The study's mode table shows
the same pattern (``pss study run mm-g3-step --pss none,apss``).

Tolerances: the ARX fit uses 20 000 samples of white-noise input with no other noise, so
its parameters are deterministic to rounding; the damping ratios are compared with margins
of 0.01 or more (the effects are 0.02-0.3).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from firmware_py.poleshift import solve_fg
from firmware_py.poly import max_root_modulus
from sim_hil.models.multimachine import MultiMachinePlant
from sim_hil.studies.runner import OMEGA0

H = 0.05  # controller period, s
WASHOUT_S = 3.0  # the five-machine runner's APSS washout
pytestmark = pytest.mark.slow


def _discrete_plant(unit: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    plant = MultiMachinePlant()
    A, names = plant.linearise()
    keep = [plant.state_names.index(n) for n in names]
    x0 = plant.x
    k = plant.names.index(unit)
    e = np.zeros(plant.n)
    e[k] = 1e-6
    B = (plant.derivative(x0, e)[keep] - plant.derivative(x0, -e)[keep]) / 2e-6
    n = len(names)
    M = expm(np.block([[A, B[:, None]], [np.zeros((1, n + 1))]]) * H)
    C = np.zeros(n)
    C[names.index(f"{unit}.omega")] = OMEGA0
    return M[:n, :n], M[:n, n], C, list(names)


def _closed_loop_modes(
    Ad: np.ndarray, Bd: np.ndarray, C: np.ndarray, law: tuple[float, ...] | None
) -> list[complex]:
    """s-plane eigenvalues of plant + washout + u = −(G/F) y (``law`` = f1, f2, g0, g1, g2)."""
    c = 2.0 * WASHOUT_S / H
    p, q = -(1.0 - c) / (1.0 + c), c / (1.0 + c)
    n = Ad.shape[0]

    def step(s: np.ndarray) -> np.ndarray:
        x, (r_prev, y1, y2, u1, u2) = s[:n], s[n:]
        r = C @ x
        y = p * y1 + q * (r - r_prev)
        u = 0.0
        if law is not None:
            f1, f2, g0, g1, g2 = law
            u = -f1 * u1 - f2 * u2 - g0 * y - g1 * y1 - g2 * y2
        return np.concatenate([Ad @ x + Bd * u, [r, y, y1, u, u1]])

    T = np.column_stack([step(col) for col in np.eye(n + 5)])
    z = np.linalg.eigvals(T)
    return [complex(np.log(v)) / H for v in z if abs(v) > 1e-9]


def _mode_near(lams: list[complex], f_hz: float, tol: float) -> tuple[float, float]:
    """(f, ζ) of the least damped eigenvalue within ``tol`` Hz of ``f_hz``."""
    cand = [lam for lam in lams if abs(lam.imag / (2 * math.pi) - f_hz) <= tol]
    lam = min(cand, key=lambda v: -v.real / abs(v))
    return lam.imag / (2 * math.pi), -lam.real / abs(lam)


def _oracle_arx(Ad: np.ndarray, Bd: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c = 2.0 * WASHOUT_S / H
    p, q = -(1.0 - c) / (1.0 + c), c / (1.0 + c)
    N = 20_000
    u = 0.01 * np.random.default_rng(0).standard_normal(N)
    y = np.zeros(N)
    x = np.zeros(Ad.shape[0])
    r_prev = yw = 0.0
    for k in range(N):
        r = float(C @ x)
        yw = p * yw + q * (r - r_prev)
        r_prev = r
        y[k] = yw
        x = Ad @ x + Bd * u[k]
    Phi = np.column_stack([-y[2:-1], -y[1:-2], -y[:-3], u[2:-1], u[1:-2], u[:-3]])
    th = np.linalg.lstsq(Phi, y[3:], rcond=None)[0]
    return th[:3], th[3:]


def test_third_order_model_of_g3_damps_its_local_mode_and_spills_into_the_inter_area_mode() -> None:
    Ad, Bd, C, _ = _discrete_plant("G3")
    open_loop = _closed_loop_modes(Ad, Bd, C, None)
    f_ia, z_ia = _mode_near(open_loop, 0.635, 0.05)
    f_g3, z_g3 = _mode_near(open_loop, 1.382, 0.02)
    assert (f_ia, z_ia) == (pytest.approx(0.635, abs=0.005), pytest.approx(0.043, abs=0.003))
    assert (f_g3, z_g3) == (pytest.approx(1.382, abs=0.005), pytest.approx(0.080, abs=0.003))

    a, b = _oracle_arx(Ad, Bd, C)
    poles = np.roots([1.0, *a])
    osc = poles[np.argmax(poles.imag)]
    # the model holds one oscillatory pair, G3's local mode (1.31 Hz, |z| 0.96)
    assert np.angle(osc) / (2 * math.pi * H) == pytest.approx(1.31, abs=0.05)
    alpha_s = min((1.0 - 0.1) / max_root_modulus(*a), 1.0)
    for frac in (0.75, 0.9):  # the pole-shift factors the APSS uses in an event
        F, G = solve_fg(tuple(a), tuple(b), frac * alpha_s)
        lams = _closed_loop_modes(Ad, Bd, C, (F[1], F[2], G[0], G[1], G[2]))
        # G3's local mode is moved up and damped: at 1.2-2 Hz only G5's (untouched) local
        # mode is left below ζ 0.3
        weak = [
            (v.imag / (2 * math.pi), -v.real / abs(v))
            for v in lams
            if 1.2 <= v.imag / (2 * math.pi) <= 2.0 and -v.real / abs(v) < 0.3
        ]
        assert weak == [(pytest.approx(1.344, abs=0.005), pytest.approx(0.083, abs=0.003))]
        # ... and the inter-area mode loses about half its damping
        _, z = _mode_near(lams, 0.65, 0.08)
        assert z < z_ia - 0.015

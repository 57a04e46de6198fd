"""The order-n identifier and pole shift (numpy) against the order-3 hot path, and order 4-6.

Tolerances: the order-3 hot path and the numpy path evaluate the same formulas in another
order, so identifier states agree to 1e-10 relative over 500 updates (both accumulate
rounding). Single pole-shift results: α within 2e-6 and u within 1e-5 relative (to
max(|u|, 1e-6)). Two causes, both by design: where the controller-pole guard cuts the α
window, the numpy path finds the admissible ends by bisection to 1e-6 in α (the hot path
solves the Jury cubics exactly); and the modal shift splits A's poles by closed-form roots
in the hot path and by companion-matrix eigenvalues in numpy (L(α) ~1e-12 apart, ~1e-8 near a
multiple root; hypothesis found u 1.3e-6 apart at a = (−1.125, 0.5, −1.25)).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from firmware_py.config import ControllerConfig, IdentifierConfig, PoleShiftConfig
from firmware_py.controller import Controller, ControllerState
from firmware_py.identifier import FlnIdentifier
from firmware_py.identifier_n import FlnIdentifierN, fln_matrix
from firmware_py.poleshift import PoleShiftController, sylvester_matrix
from firmware_py.poleshift_n import PoleShiftControllerN, sylvester_matrix_n
from sim_hil.models.arma import ArmaPlant


def test_fln_matrix_of_order_three_is_eq_2_24() -> None:
    from firmware_py.identifier import T_MATRIX

    assert np.array_equal(fln_matrix(3), T_MATRIX)


def test_sylvester_matrix_of_order_three_is_eq_4_11() -> None:
    a, b = (-1.6, 0.9, -0.2), (0.05, 0.03, -0.01)
    assert np.array_equal(sylvester_matrix_n(a, b), sylvester_matrix(a, b))


@pytest.mark.parametrize("gate", [0.0, 1.0])
def test_identifier_n_of_order_three_matches_the_hot_path(gate: float) -> None:
    cfg = IdentifierConfig(b0=(0.05, 0.0, 0.0), sigma0=1e-2, innovation_gate=gate)
    fast, gen = FlnIdentifier(cfg), FlnIdentifierN(cfg)
    rng = np.random.default_rng(4)
    ys = [0.0, 0.0, 0.0]
    us = [0.0, 0.0, 0.0]
    for t in range(500):
        y = 0.8 * ys[0] - 0.3 * ys[1] + 0.05 * us[0] + 0.01 * rng.standard_normal()
        if t == 250:
            y += 0.5  # an outlier for the gate
        ef = fast.update_signals(*ys, *us, y)
        eg = gen.update_vec(np.array(ys), np.array(us), y)
        assert ef[2:] == eg[2:]  # diverged, frozen
        assert ef[0] == pytest.approx(eg[0], rel=1e-9, abs=1e-12)
        ys = [y, *ys[:2]]
        us = [float(rng.normal(0, 0.1)), *us[:2]]
    assert np.allclose(fast.arma(), gen.arma(), rtol=1e-10, atol=1e-12)
    assert np.allclose(fast.P, gen.P, rtol=1e-9, atol=1e-9 * np.abs(fast.P).max())
    assert fast.updates == gen.updates and fast.gated == gen.gated


def _signed(lo: float, hi: float, zero: bool) -> st.SearchStrategy[float]:
    # magnitudes drawn in [lo, hi] with either sign (and exact zeros if asked): generating
    # valid coefficients directly instead of filtering keeps Hypothesis's filter health check
    # quiet (CI saw 50 of 57 draws rejected when |b1| > 1e-3 and |a_i| > 1e-9 were assume()s)
    mag = st.floats(lo, hi, allow_nan=False)
    signed = st.tuples(mag, st.booleans()).map(lambda t: -t[0] if t[1] else t[0])
    return st.one_of(st.just(0.0), signed) if zero else signed


# denormal-scale coefficients put the poles at ~1e-100, where the two root finders may
# disagree on whether a pair is complex: |a_i| is 0 or at least 1e-9
par = _signed(1e-9, 2.0, zero=True)
b_lead = _signed(1e-3, 1.0, zero=False)
sig = st.floats(-1.0, 1.0, allow_nan=False)
signals = st.lists(st.floats(-1.0, 1.0, allow_nan=False), min_size=5, max_size=5)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(par, par, par, b_lead, sig, sig, signals, st.sampled_from(["modal", "all"]))
def test_pole_shift_n_of_order_three_matches_the_hot_path(
    a1: float, a2: float, a3: float, b1: float, b2: float, b3: float, s5: list[float], shift: str
) -> None:
    a, b = (a1, a2, a3), (b1, b2, b3)
    # near-common roots of A and B (an ill-conditioned eq. 4.11 system) are the only filter
    assume(np.linalg.cond(sylvester_matrix(a, b)) < 1e4)
    cfg = PoleShiftConfig(shift=shift, alpha_slew=math.inf)
    ps3 = PoleShiftController(cfg, -0.5, 0.5, 0.05)
    psn = PoleShiftControllerN(cfg, -0.5, 0.5, 0.05, 3)
    y0, y1, y2, u1, u2 = s5
    r3 = ps3.compute_values(a, b, y0, y1, y2, u1, u2)
    rn = psn.compute_values(a, b, [y0, y1, y2], [u1, u2])
    assert r3[6] == rn[6]  # flags
    assert rn[0] == pytest.approx(r3[0], rel=1e-5, abs=1e-5 * max(abs(r3[0]), 1e-6))
    if math.isfinite(r3[1]):
        assert abs(rn[1] - r3[1]) <= 2e-6


@pytest.mark.parametrize("order", [4, 5, 6])
def test_higher_orders_identify_and_control_a_plant_with_two_modes(order: int) -> None:
    """A fourth-order plant with a 0.6 Hz and a 1.4 Hz mode (20 Hz), kicked every 25 s: the
    order-n controller learns it (median |prediction error| within 3× the 1e-3 noise; the
    kicks themselves are unpredictable) and keeps a stable, bounded closed loop."""
    h = 0.05
    poles = []
    for f, zeta in ((0.6, 0.04), (1.4, 0.08)):
        w = 2 * math.pi * f
        p = np.exp(complex(-zeta * w, w * math.sqrt(1 - zeta * zeta)) * h)
        poles += [p, p.conjugate()]
    A = np.real(np.poly(poles))
    a = tuple(float(v) for v in A[1:])
    b = (0.02, 0.015, -0.005, 0.001)
    cfg = ControllerConfig(
        washout_s=0.0,
        warmup_samples=100,
        identifier=IdentifierConfig(order=order, b0=(0.02,) + (0.0,) * (order - 1)),
        pole_shift=PoleShiftConfig(),
    )
    ctl = Controller(cfg)
    plant = _ArmaN(a, b, noise=1e-3, seed=2)
    ctl.set_mode(cfg.mode)
    y = 0.0
    errors = []
    for t in range(3000):
        r = ctl.step(y)
        assert math.isfinite(r.u) and cfg.u_min <= r.u <= cfg.u_max
        if t > 1500 and math.isfinite(r.error):
            errors.append(abs(r.error))
        y = plant.step(r.u) + (0.2 if t % 500 == 0 else 0.0)
    assert r.state is ControllerState.ACTIVE
    assert len(r.arma) == 2 * order
    assert float(np.median(errors)) < 3e-3


class _ArmaN:
    """y(t) = −Σ a_i y(t−i) + Σ b_i u(t−i) + e(t) for any order (tests only)."""

    def __init__(self, a: tuple[float, ...], b: tuple[float, ...], noise: float, seed: int):
        self.a, self.b = np.array(a), np.array(b)
        self.y = np.zeros(len(a))
        self.u = np.zeros(len(b))
        self.rng = np.random.default_rng(seed)
        self.noise = noise

    def step(self, u: float) -> float:
        self.u = np.roll(self.u, 1)
        self.u[0] = u
        yn = float(-self.a @ self.y + self.b @ self.u + self.noise * self.rng.standard_normal())
        self.y = np.roll(self.y, 1)
        self.y[0] = yn
        return yn


def test_arma_plant_helper_matches_the_order_three_plant() -> None:
    a, b = (-1.2, 0.5, -0.1), (0.3, 0.1, 0.05)
    p3, pn = ArmaPlant(a, b, 0.0), _ArmaN(a, b, 0.0, 0)
    for k in range(50):
        u = math.sin(0.3 * k)
        assert p3.step(u) == pytest.approx(pn.step(u), abs=1e-12)

"""Small-signal analysis of the SMIB plant: the electromechanical mode per operating point.

The reference here is an independent third-order model (δ, ω, E'_q; algebraic stator and
network; the same ST1A) written from the textbook equations, not from the plant's code.
With the damper windings of the seventh-order model disabled the two must agree; with them
the seventh-order model is better damped (B.5's dampers have T''_d0 ≈ 23 ms, T''_q0 ≈ 75 ms).
"""

from __future__ import annotations

import cmath
import dataclasses
import math

import numpy as np
import pytest

from sim_hil.models.exciter.st1a import THESIS_ST1A
from sim_hil.models.governor.thesis_governor import ThesisGovernorParams
from sim_hil.models.machine.seventh_order import THESIS_MACHINE, SeventhOrderMachineParams
from sim_hil.models.network.two_line import THESIS_NETWORK, TwoLineNetworkParams
from sim_hil.models.operating_point import (
    THESIS_OPERATING_POINTS,
    OperatingPoint,
    solve_power_flow,
)
from sim_hil.models.pss.pss1a import THESIS_PSS1A
from sim_hil.models.small_signal import Mode, electromechanical_mode, numerical_jacobian
from sim_hil.models.smib import PssInput, SmibParams, SmibPlant

OPS = sorted(THESIS_OPERATING_POINTS)
NO_GOVERNOR = ThesisGovernorParams(a=0.0, b=0.0)
NO_DAMPERS = dataclasses.replace(THESIS_MACHINE, rkd=50.0, rkq=50.0)  # damper currents ≈ 0
STIFF_STEP = 1e-6  # the no-damper variant is too stiff for the default step; linearised only
NETWORKS = {"per-circuit": THESIS_NETWORK, "total": TwoLineNetworkParams.from_total(0.05, 0.06)}


def em_mode(params: SmibParams, op: OperatingPoint) -> Mode:
    plant = SmibPlant(params, op)
    A, names = plant.linearise()
    return electromechanical_mode(A, names)


def third_order_mode(op: OperatingPoint, net: TwoLineNetworkParams,
                     m: SeventhOrderMachineParams = THESIS_MACHINE,
                     KA: float = THESIS_ST1A.KA, Kd: float | None = None) -> tuple[float, float]:
    """(frequency Hz, damping ratio) of a flux-decay model with the thesis ST1A (no limits)."""
    w0 = m.omega0
    xdp = m.xd - m.xmd**2 / m.xf
    td0p = m.xf / (w0 * m.rf)
    kd = m.Kd if Kd is None else Kd
    ze = net.z_equivalent
    vt_ph, i_ph, v_inf = solve_power_flow(op, ze)
    e = THESIS_ST1A

    def network(delta: float, eqp: float) -> tuple[float, float, float, float]:
        # v = V_inf (sin δ, cos δ) + Z_e i
        # v_d = x_q i_q − r_a i_d,  v_q = E'_q − x'_d i_d − r_a i_q
        a = np.array([[ze.real + m.ra, -ze.imag - m.xq], [ze.imag + xdp, ze.real + m.ra]])
        b = np.array([-v_inf * math.sin(delta), eqp - v_inf * math.cos(delta)])
        i_d, i_q = np.linalg.solve(a, b)
        return i_d, i_q, m.xq * i_q - m.ra * i_d, eqp - xdp * i_d - m.ra * i_q

    delta0 = cmath.phase(vt_ph + complex(m.ra, m.xq) * i_ph)
    rot = 1j * cmath.exp(-1j * delta0)
    i0, v0 = rot * i_ph, rot * vt_ph
    eqp0 = v0.imag + xdp * i0.real + m.ra * i0.imag
    efd0 = eqp0 + (m.xd - xdp) * i0.real
    i_d, i_q, v_d, v_q = network(delta0, eqp0)
    tm = v_d * i_d + v_q * i_q + m.ra * (i_d**2 + i_q**2)
    vref = abs(v0) + efd0 / KA

    def f(x: np.ndarray) -> np.ndarray:
        delta, omega, eqp, vc, xll = (float(v) for v in x)
        i_d, i_q, v_d, v_q = network(delta, eqp)
        vi = vref - vc
        efd = KA * (xll + e.TC / e.TB * (vi - xll))
        te = v_d * i_d + v_q * i_q + m.ra * (i_d**2 + i_q**2)
        return np.array([w0 * omega, (tm + kd * w0 * omega - te) / (2 * m.H),
                         (efd - eqp - (m.xd - xdp) * i_d) / td0p,
                         (math.hypot(v_d, v_q) - vc) / e.TR, (vi - xll) / e.TB])

    x0 = np.array([delta0, 0.0, eqp0, abs(v0), efd0 / KA])
    assert np.max(np.abs(f(x0))) < 1e-10
    lam = np.linalg.eigvals(numerical_jacobian(f, x0))
    osc = [complex(v) for v in lam if v.imag > 2 * math.pi * 0.5]
    assert len(osc) == 1
    return osc[0].imag / (2 * math.pi), -osc[0].real / abs(osc[0])


@pytest.mark.parametrize("net", sorted(NETWORKS))
@pytest.mark.parametrize("name", OPS)
def test_without_dampers_matches_independent_third_order_model(name: str, net: str) -> None:
    op = THESIS_OPERATING_POINTS[name]
    mode = em_mode(SmibParams(machine=NO_DAMPERS, governor=NO_GOVERNOR,
                              network=NETWORKS[net], max_step=STIFF_STEP), op)
    f_ref, zeta_ref = third_order_mode(op, NETWORKS[net])
    assert 1.3 < f_ref < 1.6  # the notes' cross-check band, about 1.3-1.5 Hz
    assert mode.freq_hz == pytest.approx(f_ref, abs=0.005)
    assert mode.damping_ratio == pytest.approx(zeta_ref, abs=0.002)


@pytest.mark.parametrize("name", OPS)
def test_classical_swing_frequency(name: str) -> None:
    """Constant field voltage, no dampers, no damping: f ≈ √(ω0 K1 / 2H) / 2π within 2 %.

    K1 = ∂T_e/∂δ at constant E'_q, from the independent model's network solution.
    """
    op = THESIS_OPERATING_POINTS[name]
    m = dataclasses.replace(NO_DAMPERS, Kd=0.0)
    ka = 1e-2
    mode = em_mode(SmibParams(machine=m, governor=NO_GOVERNOR, max_step=STIFF_STEP,
                              exciter=dataclasses.replace(THESIS_ST1A, KA=ka)), op)
    f3, _ = third_order_mode(op, THESIS_NETWORK, m=m, KA=ka, Kd=0.0)
    ze = THESIS_NETWORK.z_equivalent
    vt_ph, i_ph, v_inf = solve_power_flow(op, ze)
    xdp = m.xd - m.xmd**2 / m.xf
    delta0 = cmath.phase(vt_ph + complex(m.ra, m.xq) * i_ph)
    rot = 1j * cmath.exp(-1j * delta0)
    eqp = (rot * vt_ph).imag + xdp * (rot * i_ph).real + m.ra * (rot * i_ph).imag

    def te(delta: float) -> float:
        a = np.array([[ze.real + m.ra, -ze.imag - m.xq], [ze.imag + xdp, ze.real + m.ra]])
        i_d, i_q = np.linalg.solve(a, [-v_inf * math.sin(delta), eqp - v_inf * math.cos(delta)])
        return float((m.xq * i_q - m.ra * i_d) * i_d + (eqp - xdp * i_d - m.ra * i_q) * i_q
                     + m.ra * (i_d**2 + i_q**2))

    k1 = (te(delta0 + 1e-6) - te(delta0 - 1e-6)) / 2e-6
    f_classical = math.sqrt(m.omega0 * k1 / (2 * m.H)) / (2 * math.pi)
    assert mode.freq_hz == pytest.approx(f_classical, rel=0.02)
    assert mode.freq_hz == pytest.approx(f3, abs=0.005)


# Reported values (thesis data, per-circuit lines, literal B.8 governor); see the module doc.
EXPECTED_OPEN_LOOP = {
    "fault": (1.695, 0.227),
    "leading-pf": (1.697, 0.224),
    "light-load": (1.692, 0.228),
    "normal-load": (1.838, 0.193),
    "voltage-step": (1.770, 0.229),
}


@pytest.mark.parametrize("name", OPS)
def test_open_loop_electromechanical_mode(name: str) -> None:
    mode = em_mode(SmibParams(), THESIS_OPERATING_POINTS[name])
    f_hz, zeta = EXPECTED_OPEN_LOOP[name]
    assert mode.freq_hz == pytest.approx(f_hz, abs=0.005)
    assert mode.damping_ratio == pytest.approx(zeta, abs=0.002)
    assert mode.participation["delta"] + mode.participation["omega"] > 0.5


@pytest.mark.parametrize("name", OPS)
def test_thesis_cpss_damps_the_mode_with_a_speed_input(name: str) -> None:
    """Sign check of K_S on the linearised plant, speed input dδ/dt (rad/s)."""
    op = THESIS_OPERATING_POINTS[name]
    base = em_mode(SmibParams(), op).damping_ratio
    plus = em_mode(SmibParams(pss=THESIS_PSS1A), op)
    minus = em_mode(SmibParams(pss=dataclasses.replace(THESIS_PSS1A, KS=-0.02)), op)
    assert plus.damping_ratio > base + 0.03
    assert minus.damping_ratio < base - 0.03
    A, _ = SmibPlant(SmibParams(pss=THESIS_PSS1A), op).linearise()
    assert np.max(np.linalg.eigvals(A).real) < 0.0


@pytest.mark.parametrize("name", OPS)
def test_thesis_cpss_on_power_input_hardly_changes_damping(name: str) -> None:
    """With ΔP_e as input the thesis PSS1A adds synchronising, not damping, torque."""
    op = THESIS_OPERATING_POINTS[name]
    base = em_mode(SmibParams(), op)
    for ks in (0.02, -0.02):
        mode = em_mode(SmibParams(pss=dataclasses.replace(THESIS_PSS1A, KS=ks),
                                  pss_input=PssInput.POWER), op)
        assert abs(mode.damping_ratio - base.damping_ratio) < 0.002
        assert abs(mode.freq_hz - base.freq_hz) > 0.005

"""Small-signal analysis of the five-machine plant: modes, CPSS sign checks, linearisation.

Reported modes at operating point #1 without PSS (frequency, damping ratio, participation):

    0.635 Hz  ζ 0.043  inter-area     G2 0.52, G4 0.29, G1 0.10 (G2, G3, G5 against G1, G4)
    1.022 Hz  ζ 0.033  inter-machine  G1 0.60, G4 0.39
    1.344 Hz  ζ 0.084  local          G5 0.91
    1.382 Hz  ζ 0.080  local          G3 0.90
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.linalg import expm

from sim_hil.models.multimachine import (
    CPSS_LARGE,
    THESIS_CPSS,
    THESIS_MULTIMACHINE,
    ElectromechanicalMode,
    MultiMachineParams,
    MultiMachinePlant,
)
from sim_hil.models.smib import PssInput

SETS = {  # the CPSS sets of the thesis's studies
    "G3": ("G3",),
    "G1-G3": ("G1", "G2", "G3"),
    "coordination": ("G2", "G4", "G5"),
    "all": ("G1", "G2", "G3", "G4", "G5"),
}


def with_cpss(names: tuple[str, ...]) -> MultiMachineParams:
    return THESIS_MULTIMACHINE.with_cpss(**{n: THESIS_CPSS[n] for n in names})


def em_modes(params: MultiMachineParams) -> list[ElectromechanicalMode]:
    return MultiMachinePlant(params).electromechanical_modes()


def dominant(mode: ElectromechanicalMode) -> str:
    return max(mode.participation, key=mode.participation.__getitem__)


@pytest.fixture(scope="module")
def open_loop() -> list[ElectromechanicalMode]:
    return em_modes(THESIS_MULTIMACHINE)


def test_open_loop_has_four_lightly_damped_electromechanical_modes(
    open_loop: list[ElectromechanicalMode],
) -> None:
    print()
    for m in open_loop:
        part = ", ".join(f"{k} {v:.2f}" for k, v in m.participation.items())
        print(f"{m.freq_hz:.3f} Hz  ζ {m.damping_ratio:.3f}  {m.kind:13s} {part}")
    assert [m.kind for m in open_loop] == ["inter-area", "inter-machine", "local", "local"]
    assert [dominant(m) for m in open_loop] == ["G2", "G1", "G5", "G3"]
    expected = [(0.635, 0.043), (1.022, 0.033), (1.344, 0.084), (1.382, 0.080)]
    for m, (f, z) in zip(open_loop, expected, strict=True):
        assert m.freq_hz == pytest.approx(f, abs=0.005)
        assert m.damping_ratio == pytest.approx(z, abs=0.003)
        assert sum(m.participation.values()) == pytest.approx(1.0)
    inter_area = open_loop[0]
    # G2 (with G3 and G5 behind bus 6) swings against G1 and G4 (buses 7 and 8)
    ref = inter_area.shape["G2"]
    assert all((inter_area.shape[u] / ref).real > 0 for u in ("G3", "G5"))
    assert all((inter_area.shape[u] / ref).real < 0 for u in ("G1", "G4"))


def test_one_zero_eigenvalue_and_every_other_mode_stable() -> None:
    """No infinite bus: rotating every rotor together changes nothing (λ = 0)."""
    A, _ = MultiMachinePlant().linearise()
    lam = np.linalg.eigvals(A)
    near_zero = np.abs(lam) < 1e-6
    assert near_zero.sum() == 1
    assert lam[~near_zero].real.max() < -0.1


def test_linearisation_predicts_a_small_torque_step() -> None:
    """Nonlinear response to a 1e-4 pu torque step on G3 against exp(At) of the Jacobian."""
    p = MultiMachinePlant()
    A, names = p.linearise()
    keep = [p.state_names.index(n) for n in names]
    x0 = p.x
    dtm = 1e-4
    p.step_torque("G3", dtm)
    b = (p.derivative(x0) - MultiMachinePlant().derivative(x0))[keep]
    i_w3 = names.index("G3.omega")
    n = len(names)
    # augmented system [A b; 0 0] gives the step response without inverting the singular A
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n], aug[:n, n] = A, b
    e0 = np.zeros(n + 1)
    e0[n] = 1.0
    worst, peak = 0.0, 0.0
    for k in range(1, 61):
        p.step(0.05)
        lin = (expm(aug * 0.05 * k) @ e0)[i_w3]
        worst = max(worst, abs(p.x[p.state_names.index("G3.omega")] - lin))
        peak = max(peak, abs(lin))
    assert peak > 1e-7
    assert worst < 0.01 * peak


def exciter_to_torque_phase(unit: str, f_hz: float) -> float:
    """Phase (deg) of ΔT_e/ΔV_s of one unit with every rotor held (δ, ω, governor removed)."""
    p = MultiMachinePlant()
    k = p.names.index(unit)
    A, names = p.linearise()
    keep = [p.state_names.index(s) for s in names]
    elec = [j for j, s in enumerate(names) if s.split(".")[1] not in ("delta", "omega", "x_g")]
    x0 = p.x
    eps = 1e-6

    def te(x: np.ndarray, vs: np.ndarray) -> float:
        p.vs_external = vs
        return float(p.signals(x)["Te"][k])

    vs = np.zeros(5)
    vs[k] = eps
    B = ((p.derivative(x0, vs) - p.derivative(x0))[keep] / eps)[elec]
    D = (te(x0, vs) - te(x0, np.zeros(5))) / eps
    C = np.zeros(len(elec))
    for j, idx in enumerate(elec):
        xp = x0.copy()
        xp[keep[idx]] += eps
        C[j] = (te(xp, np.zeros(5)) - te(x0, np.zeros(5))) / eps
    s = 2j * math.pi * f_hz
    Ae = A[np.ix_(elec, elec)]
    G = C @ np.linalg.solve(s * np.eye(len(elec)) - Ae, B) + D
    return math.degrees(float(np.angle(G)))


@pytest.mark.parametrize("unit", ["G1", "G3"])
def test_exciter_to_torque_phase_lags_by_about_170_degrees(unit: str) -> None:
    """Why the CPSS works on ΔP_e and not on speed: two long lags (T'_d0, T''_d0)."""
    for f in (0.6, 1.0, 1.4):
        assert -178.0 < exciter_to_torque_phase(unit, f) < -155.0


def test_cpss_sign_checked_on_the_linearised_plant() -> None:
    """Eq. 4.29 on G1, G2: K_S = −0.3 on ΔP_e damps, +0.3 destabilises."""
    good = em_modes(THESIS_MULTIMACHINE.with_cpss(G1=CPSS_LARGE, G2=CPSS_LARGE))
    bad_pss = dataclasses.replace(CPSS_LARGE, KS=0.3)
    bad = em_modes(THESIS_MULTIMACHINE.with_cpss(G1=bad_pss, G2=bad_pss))
    assert min(m.damping_ratio for m in bad) < -0.3
    # the 0.6-1.1 Hz modes are well damped now ...
    assert all(m.damping_ratio > 0.15 for m in good if 0.5 < m.freq_hz < 1.2)
    # ... but a 0.27 Hz mode is left at ζ ≈ 0.006 (documented shortfall of eq. 4.29 data)
    slow = [m for m in good if m.freq_hz < 0.4]
    assert len(slow) == 1 and 0.0 < slow[0].damping_ratio < 0.02
    # a speed input cannot be compensated: the same block on dδ/dt does not help
    speed = dataclasses.replace(CPSS_LARGE, KS=0.03)
    units = tuple(dataclasses.replace(u, pss=speed, pss_input=PssInput.SPEED)
                  if u.name in ("G1", "G2") else u for u in THESIS_MULTIMACHINE.units)
    on_speed = em_modes(dataclasses.replace(THESIS_MULTIMACHINE, units=units))
    assert min(m.damping_ratio for m in on_speed) < 0.035


def test_g3_cpss_damps_the_g3_local_mode(open_loop: list[ElectromechanicalMode]) -> None:
    before = next(m for m in open_loop if m.kind == "local" and dominant(m) == "G3")
    after = next(m for m in em_modes(with_cpss(SETS["G3"])) if dominant(m) == "G3")
    assert before.damping_ratio < 0.09
    assert after.damping_ratio > 0.14


@pytest.mark.parametrize("name", sorted(SETS))
def test_every_study_cpss_set_is_stable(name: str) -> None:
    modes = em_modes(with_cpss(SETS[name]))
    print(f"\n{name}: " + ", ".join(f"{m.freq_hz:.2f} Hz ζ {m.damping_ratio:.3f}" for m in modes))
    assert min(m.damping_ratio for m in modes) > 0.0

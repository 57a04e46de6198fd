"""The matrix pencil modal estimator (sim_hil/studies/modal_fit.py).

Tolerances, and why:

* noise-free single and multiple damped sinusoids: f to 1e-6 relative, ζ to 1e-6 absolute
  (the pencil is exact for a sum of exponentials; only round-off is left);
* five channels, three modes (0.64/1.02/1.38 Hz, ζ 0.043/0.033/0.080) plus an offset and a
  slow real exponential, 9 s at 20 Hz, white noise at 25 dB SNR (noise RMS 5.6 % of the
  signal RMS), 20 seeds: f within 1 % and ζ within 0.01 absolute. Over 50 seeds the
  largest errors are 0.27 % and 0.0034 (standard deviation of ζ ≤ 0.0013), so the bounds
  hold with a margin of about 3× and are far below the stabilisers' effects (Δζ of 0.05
  and more) that the study reports;
* free response of the linearised five-machine plant after torque impulses (no noise; the
  plant's other ~50 modes are in the signal, the fit keeps 14 poles): f within 0.1 %, ζ
  within 0.001, MAC ≥ 0.99 against the eigenvectors (observed errors ≤ 2e-5).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from sim_hil.models.multimachine import MultiMachinePlant
from sim_hil.studies.modal_fit import (
    ReferenceMode,
    fit_modes,
    mac,
    match_modes,
    matrix_pencil,
    pencil_cap,
)

DT = 0.05
T = np.arange(0.0, 9.0 + 1e-9, DT)
CH = ["G1", "G2", "G3", "G4", "G5"]
MODES = [(0.64, 0.043), (1.02, 0.033), (1.38, 0.080)]
AMPS = np.array([[1.0, 0.5, 0.2, 0.8, 0.3], [0.3, 1.0, 0.1, 0.6, 0.2], [0.2, 0.1, 1.0, 0.1, 0.7]])


def damped(f: float, zeta: float, t: np.ndarray, phase: float = 0.0) -> np.ndarray:
    w = 2.0 * math.pi * f
    sigma = -zeta * w / math.sqrt(1.0 - zeta**2)  # ω is the damped frequency
    out: np.ndarray = np.exp(sigma * t) * np.cos(w * t + phase)
    return out


def synthetic(rng: np.random.Generator, snr_db: float | None) -> np.ndarray:
    y = np.zeros((T.size, len(CH)))
    phases = rng.uniform(-math.pi, math.pi, (len(MODES), len(CH)))
    for (f, z), amp, ph in zip(MODES, AMPS, phases, strict=True):
        for c in range(len(CH)):
            y[:, c] += amp[c] * damped(f, z, T, ph[c])
    y += 0.3 * np.exp(-0.5 * T)[:, None] + 0.1  # a slow real mode and a new equilibrium
    if snr_db is not None:
        rms = math.sqrt(float(np.mean(y**2)))
        y += rng.standard_normal(y.shape) * rms * 10.0 ** (-snr_db / 20.0)
    return y


def test_single_damped_sinusoid_is_exact() -> None:
    y = 2.0 * damped(1.2, 0.05, T, 0.3)
    (m,) = fit_modes(T, y[:, None], ["a"], (0.0, 9.0)).present()
    assert m.freq_hz == pytest.approx(1.2, rel=1e-6)
    assert m.damping_ratio == pytest.approx(0.05, abs=1e-6)
    assert m.amplitude["a"] == pytest.approx(2.0, rel=1e-6)
    assert m.energy_share == pytest.approx(1.0, abs=1e-6)


def test_growing_oscillation_has_negative_damping() -> None:
    y = damped(0.8, -0.02, T)
    (m,) = fit_modes(T, y[:, None], ["a"], (0.0, 9.0)).present()
    assert m.damping_ratio == pytest.approx(-0.02, abs=1e-6)


def test_noise_free_sum_of_modes_is_exact() -> None:
    y = synthetic(np.random.default_rng(1), None)
    fit = fit_modes(T, y, CH, (0.0, 9.0))
    assert fit.residual < 1e-8
    found = fit.present()
    assert len(found) == 3
    for m, (f, z) in zip(found, MODES, strict=True):
        assert m.freq_hz == pytest.approx(f, rel=1e-6)
        assert m.damping_ratio == pytest.approx(z, abs=1e-6)


@pytest.mark.parametrize("seed", range(20))
def test_noisy_sum_of_modes_within_tolerance(seed: int) -> None:
    y = synthetic(np.random.default_rng(seed), snr_db=25.0)
    found = fit_modes(T, y, CH, (0.0, 9.0)).present()
    assert len(found) == 3, [(m.freq_hz, m.energy_share) for m in found]
    for m, (f, z) in zip(found, MODES, strict=True):
        assert m.freq_hz == pytest.approx(f, rel=0.01)
        assert m.damping_ratio == pytest.approx(z, abs=0.01)


def test_pencil_cap_leaves_windows_up_to_24_s_unchanged() -> None:
    """L = N/2 up to 2·PENCIL_SPAN_S: every study window (≤ 20 s) is fitted as before."""
    t = np.arange(0.0, 24.0 + 1e-9, DT)  # 481 samples: N/2 = 240 = the cap at 20 Hz
    y = np.zeros((t.size, 2))
    y[:, 0] = damped(0.64, 0.043, t) + 0.5 * damped(1.38, 0.08, t, 1.0)
    y[:, 1] = 0.3 * damped(0.64, 0.043, t, 0.4) + damped(1.38, 0.08, t)
    assert pencil_cap(DT) == 240
    a, b = matrix_pencil(y), matrix_pencil(y, max_l=pencil_cap(DT))
    assert np.array_equal(a.z, b.z) and np.array_equal(a.singular_values, b.singular_values)


@pytest.mark.parametrize("seed", range(3))
def test_pencil_cap_on_a_long_noisy_window(seed: int, monkeypatch: pytest.MonkeyPatch) -> None:
    """80 s at 20 Hz (L capped at 240 of 800): the modes within the noisy fit's tolerance
    (rel 0.01 on f, 0.01 on ζ) and within 2e-3 of the uncapped fit's."""
    import sim_hil.studies.modal_fit as mf

    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 80.0 + 1e-9, DT)
    modes = ((0.3, 0.01), (1.1, 0.02))
    y = np.zeros((t.size, 2))
    for (f, z), amp in zip(modes, ((1.0, 0.4), (0.5, 1.0)), strict=True):
        for c in range(2):
            y[:, c] += amp[c] * damped(f, z, t, rng.uniform(-math.pi, math.pi))
    y += rng.standard_normal(y.shape) * 0.02
    capped = fit_modes(t, y, ["a", "b"], (0.0, 80.0)).present()
    monkeypatch.setattr(mf, "PENCIL_SPAN_S", 1e9)  # L = N/2, as before the cap
    full = fit_modes(t, y, ["a", "b"], (0.0, 80.0)).present()
    assert len(capped) == len(full) == 2, [(m.freq_hz, m.energy_share) for m in capped]
    for m, u, (f, z) in zip(capped, full, modes, strict=True):
        assert m.freq_hz == pytest.approx(f, rel=0.01)
        assert m.damping_ratio == pytest.approx(z, abs=0.01)
        assert m.freq_hz == pytest.approx(u.freq_hz, abs=2e-3)
        assert m.damping_ratio == pytest.approx(u.damping_ratio, abs=2e-3)


def test_white_noise_holds_no_mode() -> None:
    for seed in range(5):
        y = np.random.default_rng(seed).standard_normal((T.size, len(CH)))
        assert fit_modes(T, y, CH, (0.0, 9.0)).present() == []


def test_energy_threshold_drops_a_weak_mode() -> None:
    strong = damped(1.0, 0.05, T)
    weak = 0.05 * damped(0.5, 0.05, T)  # about 0.3 % of the energy
    fit = fit_modes(T, (strong + weak)[:, None], ["a"], (0.0, 9.0))
    assert [round(m.freq_hz, 3) for m in fit.present()] == [1.0]
    assert [round(m.freq_hz, 3) for m in fit.present(energy_min=1e-3)] == [0.5, 1.0]


def test_window_selects_samples() -> None:
    y = np.where(T < 3.0, 0.0, damped(1.1, 0.07, T - 3.0))
    fit = fit_modes(T, y[:, None], ["a"], (3.0, 9.0))
    assert fit.window_s == pytest.approx((3.0, 9.0))
    (m,) = fit.present()
    assert m.freq_hz == pytest.approx(1.1, rel=1e-6)
    with pytest.raises(ValueError, match="fewer than 8"):
        fit_modes(T, y[:, None], ["a"], (3.0, 3.2))
    with pytest.raises(ValueError, match="shape"):
        fit_modes(T, y[:, None], ["a", "b"], (0.0, 9.0))


def test_explicit_order_and_singular_values() -> None:
    y = damped(1.0, 0.05, T) + damped(1.5, 0.1, T)
    fit = matrix_pencil(y[:, None], order=4)
    assert fit.order == 4 and fit.residual < 1e-9
    assert np.all(np.diff(fit.singular_values) <= 0.0)
    with pytest.raises(ValueError):
        matrix_pencil(np.array([[1.0, math.nan]] * 10))


def test_merge_of_a_split_mode_gives_one_equivalent_mode() -> None:
    """Two close poles with the same shape (a drifting mode): one mode between them."""
    y = damped(1.40, 0.05, T) + damped(1.46, 0.05, T)
    fit = fit_modes(T, np.column_stack([y, 0.5 * y]), ["a", "b"], (0.0, 9.0))
    assert len(fit.poles) == 2
    merged = fit.merge([0, 1])
    assert merged.poles == 2 and 1.40 < merged.freq_hz < 1.46
    assert merged.spread > 0.01 and merged.energy_share == pytest.approx(1.0, abs=0.05)
    assert fit.merge([0]) is fit.poles[0]


def test_mac() -> None:
    assert mac([1, 2j], [2, 4j]) == pytest.approx(1.0)
    assert mac([1, 0], [0, 1]) == 0.0
    assert mac([0, 0], [1, 1]) == 0.0


def test_match_modes_by_shape_when_frequencies_are_close() -> None:
    """Two modes 3 % apart (as G3's and G5's local modes) told apart by their shapes."""
    y = np.column_stack(
        [damped(1.38, 0.08, T), 0.1 * damped(1.38, 0.08, T) + 0.6 * damped(1.34, 0.08, T)]
    )
    refs = [
        ReferenceMode("G3", 1.382, {"G3": 1.0, "G5": 0.1}),
        ReferenceMode("G5", 1.344, {"G3": 0.0, "G5": 1.0}),
        ReferenceMode("slow", 0.3, {"G3": 1.0, "G5": 1.0}),
    ]
    m = match_modes(fit_modes(T, y, ["G3", "G5"], (0.0, 9.0)), refs)
    g3, g5 = m.matched["G3"], m.matched["G5"]
    assert g3 is not None and g3.freq_hz == pytest.approx(1.38, rel=1e-4)
    assert g5 is not None and g5.freq_hz == pytest.approx(1.34, rel=1e-4)
    assert m.matched["slow"] is None and math.isnan(m.mac["slow"])
    assert m.others == []


def test_unmatched_mode_is_reported_as_other() -> None:
    y = damped(0.25, 0.02, T) + damped(1.0, 0.05, T)
    m = match_modes(
        fit_modes(T, y[:, None], ["a"], (0.0, 9.0)), [ReferenceMode("r", 1.0, {"a": 1.0})]
    )
    assert m.matched["r"] is not None
    assert [round(o.freq_hz, 3) for o in m.others] == [0.25]


@pytest.fixture(scope="module")
def linear_five_machine() -> tuple[np.ndarray, list[tuple[float, float, dict[str, complex]]]]:
    """Free response (COI-relative speeds) of the linearised five-machine plant, no PSS.

    x' = A x (A: ``MultiMachinePlant().linearise()``, the matrix of ``pss study modes``)
    after torque impulses on the machines (speed kicks J_i/2H_i, J = (1, 0, 1, −1, 1) pu·s
    · 1e-2), which excite all four electromechanical modes and every other mode of the
    plant; sampled exactly, x_{k+1} = e^{AΔt} x_k.
    """
    plant = MultiMachinePlant()
    A, names = plant.linearise()
    H = np.array([u.machine.H for u in plant.params.units])
    iw = [names.index(f"{u}.omega") for u in plant.names]
    x = np.zeros(len(names))
    x[iw] = 1e-2 * np.array([1.0, 0.0, 1.0, -1.0, 1.0]) / (2.0 * H)
    expected = []
    for m in plant.electromechanical_modes():
        s = np.array([m.shape[u] for u in plant.names])
        s = s - (s @ H) / H.sum()
        expected.append((m.freq_hz, m.damping_ratio, dict(zip(plant.names, s, strict=True))))
    Ad = expm(A * DT)
    ys = []
    for _ in T:
        ys.append(x[iw])
        x = Ad @ x
    y = np.array(ys)
    return y - (y @ H / H.sum())[:, None], expected


def test_linearised_five_machine_modes_are_recovered(
    linear_five_machine: tuple[np.ndarray, list[tuple[float, float, dict[str, complex]]]],
) -> None:
    """The fitted modes are the eigenvalues (observed errors ≤ 2e-5 in f/f and in ζ)."""
    y, expected = linear_five_machine
    fit = fit_modes(T, y, CH, (0.0, 9.0))
    assert fit.residual < 1e-3
    refs = [ReferenceMode(f"{f:.3f}", f, shape) for f, _, shape in expected]
    m = match_modes(fit, refs)
    assert m.others == []
    for r, (f, z, _) in zip(refs, expected, strict=True):
        got = m.matched[r.name]
        assert got is not None, r.name
        assert got.freq_hz == pytest.approx(f, rel=1e-3)
        assert got.damping_ratio == pytest.approx(z, abs=1e-3)
        assert m.mac[r.name] >= 0.99

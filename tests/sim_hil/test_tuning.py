"""The practitioners' tuning of the fixed stabilisers (sim_hil/studies/tuning.py).

- The fitted phase compensation is within 10° of the GEP phase lag at every frequency of the
  band (the issue's acceptance), and the tuning reaches ζ ≥ 0.10 for the local mode.
- The closed loop that the gain scan uses (plant linearised without the stabiliser, the
  stabiliser's own state space closed around it) has the eigenvalues of the plant with the
  tuned stabiliser *inside* it, linearised as a whole: the two paths share only the block
  code. Tolerance 1e-5 relative on the electromechanical eigenvalues (both are central
  differences with 1e-6 steps, about 1e-8 each).
- GEP has the shape the method relies on: its phase lag grows with frequency and its
  magnitude falls (the exciter's and the field's lags).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from sim_hil.models.operating_point import THESIS_OPERATING_POINTS
from sim_hil.models.pss.pss1a import PSS1AParams
from sim_hil.models.pss.pss2b import PSS2BParams, for_machine
from sim_hil.models.smib import PssInput, SmibParams, SmibPlant
from sim_hil.studies import tuning as T


@pytest.fixture(scope="module")
def lin() -> T.LinearPlant:
    return T.linearise(SmibPlant(SmibParams(), THESIS_OPERATING_POINTS["normal-load"]))


def _base(kind: str) -> PSS1AParams | PSS2BParams:
    H = SmibParams().machine.H
    return PSS1AParams(T5=10.0) if kind == "pss1a" else for_machine(PSS2BParams(), H)


@pytest.fixture(scope="module", params=["pss1a", "pss2b"])
def tuned(request: pytest.FixtureRequest, lin: T.LinearPlant) -> T.Tuning:
    kind = request.param
    return T.tune(
        lin,
        "G1",
        _base(kind),
        "speed" if kind == "pss1a" else "dual",
        "normal-load",
        T.BAND_SMIB_HZ,
    )


def test_phase_compensation_within_10_degrees_over_the_band(
    tuned: T.Tuning, lin: T.LinearPlant
) -> None:
    H = lin.H[0]
    gep = np.array(tuned.gep_phase_deg)
    comp = np.array(tuned.compensation_deg)
    err = (comp + gep + 180.0) % 360.0 - 180.0
    assert len(err) == T.N_FREQ
    assert np.max(np.abs(err)) <= 10.0, err
    assert tuned.max_phase_error_deg == pytest.approx(float(np.max(np.abs(err))))
    # and it is the stored stabiliser's own phase, not a copy of the target
    again = T.compensation_phase(
        tuned.params, "speed" if tuned.kind == "pss1a" else "dual", H, tuned.freqs_hz
    )
    np.testing.assert_allclose(again, comp, atol=1e-9)


def test_tuned_gain_damps_the_local_mode(tuned: T.Tuning) -> None:
    """ζ ≥ 0.10 at the tuning point (the issue's acceptance). The PSS1A's gain rule stops at
    ζ = 0.3 (1/3 K_inst would give more), to the bisection's 0.1 % of the gain; the PSS2B's
    local-mode damping peaks at 0.29 (measured), so it takes the gain of the peak."""
    before = min(m["damping_ratio"] for m in tuned.modes_before)
    if tuned.kind == "pss1a":
        assert tuned.gain_rule == "damping"
        assert tuned.local_mode["damping_ratio"] == pytest.approx(T.ZETA_TARGET, abs=0.002)
    else:
        assert tuned.gain_rule == "max-damping"
        assert 0.2 < tuned.local_mode["damping_ratio"] < T.ZETA_TARGET
    assert tuned.local_mode["damping_ratio"] > before
    assert min(m["damping_ratio"] for m in tuned.modes_after) >= 0.10
    assert abs(tuned.gain) <= abs(tuned.instability_gain) * T.GAIN_FRACTION * (1 + 1e-9)


def test_gep_lags_and_falls_with_frequency(lin: T.LinearPlant) -> None:
    g = T.gep(lin, "G1", [0.1, 1.0, 10.0])
    phase = np.degrees(np.angle(g))
    assert phase[0] > phase[1] > phase[2]
    assert phase[2] < -90.0
    assert abs(g[2]) < abs(g[0])


def _em(A: np.ndarray) -> np.ndarray:
    lam = np.linalg.eigvals(A)
    f = np.abs(lam.imag) / (2 * np.pi)
    return np.sort_complex(lam[(f > 0.5) & (f < 3.0) & (lam.imag > 0)])


@pytest.mark.parametrize("kind", ["pss1a", "pss1a-power", "pss2b"])
def test_closed_loop_equals_the_plant_with_the_stabiliser_inside(
    lin: T.LinearPlant, kind: str
) -> None:
    if kind == "pss2b":
        params: PSS1AParams | PSS2BParams = for_machine(
            PSS2BParams(KS1=2.0, T1=0.3, T2=0.05, T3=0.2, T4=0.04), lin.H[0]
        )
        pss_input, plant_input = "dual", PssInput.SPEED
    elif kind == "pss1a":
        params = PSS1AParams(T5=10.0, KS=0.01, T1=0.5, T2=0.05, T3=0.1, T4=0.02)
        pss_input, plant_input = "speed", PssInput.SPEED
    else:
        params = PSS1AParams(T5=3.0, KS=-0.5, T1=0.2, T2=0.05, T3=0.1, T4=0.02)
        pss_input, plant_input = "power", PssInput.POWER
    A_cl = T.closed_loop(lin, {"G1": T.stabiliser_ss(params, pss_input)})
    inside = SmibPlant(
        dataclasses.replace(SmibParams(pss=params), pss_input=plant_input),
        THESIS_OPERATING_POINTS["normal-load"],
    )
    A_in = T.linearise(inside).A
    a, b = _em(A_cl), _em(A_in)
    assert len(a) == len(b) >= 1
    np.testing.assert_allclose(a, b, rtol=1e-5)
    # the stabiliser moved the mode: the check is not of the plant against itself
    assert not np.allclose(a, _em(lin.A), rtol=1e-3)


def test_the_lead_lag_fit_survives_an_optimiser_that_wanders_off() -> None:
    """PSS2B at smib-weak-tie's P 0.9, x_E 0.05 (a point of the weak-tie envelope): the
    fit's optimiser tried a log time constant whose exp overflows; the stage values are now
    clipped before the exp (this raised OverflowError before the fix)."""
    from sim_hil.scenarios import NAMED
    from sim_hil.studies.envelope import point_scenario
    from sim_hil.studies.stabilisers import tunings_of

    sc = point_scenario(NAMED["smib-weak-tie"], {"P": 0.9, "x_E": 0.05}, 0)
    (t,) = tunings_of(sc, "pss2b")
    assert t.max_phase_error_deg <= 10.0
    assert t.local_mode["damping_ratio"] >= 0.10

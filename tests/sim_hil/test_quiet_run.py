"""The 1 h version of the quiet-operation benchmark (the 24 h one is benchmarks/quiet_run.py)."""

from __future__ import annotations

import math

import pytest

from sim_hil.studies.quiet import QuietRunResult, run_quiet_then_disturb


@pytest.fixture(scope="module", params=["product", "thesis"])
def one_hour(request: pytest.FixtureRequest) -> QuietRunResult:
    """One hour under each pole-shift law (the identifier is the same)."""
    return run_quiet_then_disturb(1.0, law=request.param)


@pytest.fixture(scope="module")
def one_hour_thesis() -> QuietRunResult:
    return run_quiet_then_disturb(1.0, law="thesis")


@pytest.mark.slow
def test_quiet_hour_keeps_everything_finite_and_bounded(one_hour: QuietRunResult) -> None:
    r = one_hour
    assert r.all_finite
    # covariance bounded: the largest eigenvalue settles at p_max (±20 %), never runs away
    assert r.max_eig_p_end_quiet <= 1.2 * r.p_bound
    assert math.isfinite(r.max_trace_p) and r.max_trace_p <= 10 * 1.2 * r.p_bound
    assert r.u_max_abs <= 0.1 + 1e-12
    assert r.state_after == "active"


@pytest.mark.slow
def test_quiet_hour_reconverges_within_two_seconds(one_hour: QuietRunResult) -> None:
    """Re-convergence is judged on the model's predictions (module docstring of quiet.py);
    measured 1.45 s (product law) and below 1 s (thesis law)."""
    assert one_hour.reconverge_s <= 2.0


@pytest.mark.slow
def test_thesis_law_data_pin_the_new_model(one_hour_thesis: QuietRunResult) -> None:
    """Under the thesis's law (an active output) every a_i, b_i lands within 5 % of the new
    plant's (measured < 0.5 %). The product law moves only the oscillatory poles and its
    output is gentler; its closed-loop data pin the predictions (the test above) but not
    every parameter: measured b1 47 % and b3 59 % off after 10 s, a1..a3 within 5.5 %."""
    from sim_hil.studies.quiet import NEW_A, NEW_B

    for est, true in zip(one_hour_thesis.final_arma, (*NEW_A, *NEW_B), strict=True):
        assert abs(est - true) <= 0.05 * abs(true)


@pytest.mark.slow
def test_quiet_hour_is_quiet_and_mostly_frozen(one_hour: QuietRunResult) -> None:
    """The loop really is quiet (y within 20 × the 1e-6 noise; measured 1.0e-5 product law,
    below 1e-5 thesis law) and the identifier frozen."""
    assert one_hour.y_rms_end_quiet < 2e-5
    assert one_hour.frozen_fraction_quiet > 0.9

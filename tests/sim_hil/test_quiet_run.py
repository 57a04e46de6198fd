"""The 1 h version of the quiet-operation benchmark (the 24 h one is benchmarks/quiet_run.py)."""

from __future__ import annotations

import math

import pytest

from sim_hil.studies.quiet import QuietRunResult, run_quiet_then_disturb


@pytest.fixture(scope="module")
def one_hour() -> QuietRunResult:
    return run_quiet_then_disturb(1.0)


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
    assert one_hour.reconverge_s <= 2.0
    # and the model is the new plant's: every a_i, b_i within 5 % (measured < 0.5 %)
    from sim_hil.studies.quiet import NEW_A, NEW_B

    for est, true in zip(one_hour.final_arma, (*NEW_A, *NEW_B), strict=True):
        assert abs(est - true) <= 0.05 * abs(true)


@pytest.mark.slow
def test_quiet_hour_is_quiet_and_mostly_frozen(one_hour: QuietRunResult) -> None:
    """The loop really is quiet (y at the noise level) and the identifier frozen."""
    assert one_hour.y_rms_end_quiet < 1e-5
    assert one_hour.frozen_fraction_quiet > 0.9

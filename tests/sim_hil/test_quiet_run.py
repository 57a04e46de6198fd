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
@pytest.mark.xfail(
    strict=True,
    reason="measured shortfall: the model re-converges 3-6 s after the disturbance, not 2 s "
    "(closed-loop data after one kick; see the issue note)",
)
def test_quiet_hour_reconverges_within_two_seconds(one_hour: QuietRunResult) -> None:
    assert one_hour.reconverge_s <= 2.0

"""The IAE budget of the single-machine studies (sim_hil/studies/iae_budget.py)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from sim_hil.scenarios import scenario_from_mapping
from sim_hil.studies import iae_budget as ib
from sim_hil.studies.runner import run_smib
from sim_hil.studies.smib_modal import SmibRunResult

W_N = 2 * math.pi * 1.8


def _coth_iae(zeta: float) -> float:
    """Continuous-time IAE of e^{−σt} sin(ω_d t)/ω_d (unit initial slope) × ω_n²."""
    return 1.0 / math.tanh(math.pi * zeta / (2.0 * math.sqrt(1.0 - zeta * zeta)))


@pytest.mark.parametrize("zeta", [0.1, 0.5, 1.0, 2.0])
def test_second_order_solves_its_equation(zeta: float) -> None:
    t = np.linspace(0.0, 3.0, 30001)
    x = ib.second_order(t, 0.3, -2.0, W_N, zeta)
    dt = t[1] - t[0]
    v = np.gradient(x, dt)
    a = np.gradient(v, dt)
    # central differences: O(dt²) ≈ 1e-6 relative to the terms (ω_n² x ~ 40)
    assert np.max(np.abs((a + 2 * zeta * W_N * v + W_N**2 * x)[5:-5])) < 1e-2
    assert x[0] == pytest.approx(0.3, abs=1e-12)
    xe = ib.second_order(np.array([-1e-6, 1e-6]), 0.3, -2.0, W_N, zeta)
    assert (xe[1] - xe[0]) / 2e-6 == pytest.approx(-2.0, rel=1e-6)


def test_ideal_iae_halves_at_the_closed_form_zeta() -> None:
    """Fine sampling, long window: the sum matches coth(πζ/2√(1−ζ²))/ω_n² within 0.1 %."""
    wm = ib.WindowMode(0.0, 0.0, 60.0, W_N, 0.193, 1.8, 0.0, 1.0)
    h = 1e-4
    for zeta in (0.193, 0.4, 0.8):
        assert ib.mode_iae(wm, zeta, h) * W_N**2 == pytest.approx(_coth_iae(zeta), rel=1e-3)
    # ζ₀ = 0.193 → IAE halved at ζ ≈ 0.40 (closed form: 0.403)
    half = 0.5 * _coth_iae(0.193)
    lo, hi = 0.193, 0.99
    while hi - lo > 1e-5:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _coth_iae(mid) > half else (lo, mid)
    assert hi == pytest.approx(0.403, abs=1e-3)


def test_delayed_response_is_continuous_and_untouched_before_t1() -> None:
    t = np.linspace(0.0, 3.0, 3001)
    t1 = 0.5 / 1.8
    x0 = ib.second_order(t, 0.0, 1.0, W_N, 0.2)
    x = ib.delayed_second_order(t, 0.0, 1.0, W_N, 0.2, 1.0, t1)
    before = t < t1
    np.testing.assert_array_equal(x[before], x0[before])
    k = int(np.argmax(~before))
    assert abs(x[k] - x0[k]) < 2e-6  # one 1 ms step into the new damping
    assert np.max(np.abs(x[t > 1.5])) < 0.05 * np.max(np.abs(x0[t > 1.5]))


SMALL = {
    "name": "smib-small-step",
    "system": "smib",
    "operating_point": {"P": 0.97, "pf": 0.97},
    "duration_s": 6.0,
    "events": [{"t": 0.5, "kind": "torque_step", "delta": 0.005}],
}


def test_no_pss_mode_and_counterfactual_on_a_small_step() -> None:
    sc = scenario_from_mapping(SMALL)
    r = run_smib(sc, "none")
    assert isinstance(r, SmibRunResult)
    (wm,) = ib.no_pss_modes(r, sc)
    (ref,) = r.references
    assert wm.zeta0 == pytest.approx(ref.damping_ratio, abs=1e-3)  # smib_modal's tolerance
    assert wm.t_first == wm.t_d == 0.5 and wm.t_end == 6.0
    # initial swing: Δω' = ΔT/(2H) = 0.005/8 just after the step (H = 4 s); the mode takes
    # most of it (observed 0.00067, the rest in the slow real modes), its displacement is
    # small against v0/ω_n
    assert wm.v0 == pytest.approx(0.005 / 8.0, rel=0.1)
    assert abs(wm.x0) < 0.2 * wm.v0 / wm.omega_n
    # re-damping to its own ζ gives the record back exactly
    np.testing.assert_allclose(ib.counterfactual(r, [wm], [wm.zeta0]), r.domega, atol=1e-15)
    np.testing.assert_array_equal(ib.counterfactual(r, [wm], [None]), r.domega)


def test_budget_json(tmp_path: Path) -> None:
    short = {**SMALL, "events": [{"t": 0.5, "kind": "torque_step", "delta": 0.05}]}
    path = tmp_path / "budget.json"
    sc_file = tmp_path / "sc.yaml"
    sc_file.write_text(json.dumps(short))  # YAML is a superset of JSON
    assert ib.main([str(sc_file), "--commission", "2", "--json", str(path)]) == 0
    (b,) = json.loads(path.read_text())["budgets"]
    assert set(b["runs"]) == {"none", "cpss", "apss"}
    assert b["runs"]["none"]["iae_change"] == 0.0
    for r in b["runs"].values():
        assert 0.0 < r["first_swing_share"] < 1.0
    assert b["zeta_50_mode"] is not None and b["zeta_50_mode"] > b["damping_ratio_linear"]
    assert -1.0 < b["best_cut_damping"] <= b["best_cut_after_first_swing"] <= 0.0
    assert b["runs"]["cpss"]["cut_at_fitted_zeta"] < 0.0
    md = ib.markdown([b])
    assert md.count("\n") == 2 and "smib-small-step" in md

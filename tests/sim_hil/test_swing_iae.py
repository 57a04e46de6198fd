"""``iae_swing``: the part of the speed IAE that is swing, not the rotor's move to its new angle."""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest

from sim_hil.scenarios import NAMED
from sim_hil.studies.runner import run_smib, swing_iae

H = 0.05
T = np.arange(0.0, 12.0, H)


def _scenario(*times: float) -> SimpleNamespace:
    return SimpleNamespace(plant_events=[SimpleNamespace(t=x) for x in times])


def test_a_drift_that_keeps_its_sign_has_no_swing() -> None:
    dw = -np.exp(-T / 2.0)
    assert swing_iae(T, dw, _scenario(1.0)) == pytest.approx(0.0, abs=1e-15)


def test_a_whole_number_of_periods_is_all_swing() -> None:
    # 1 Hz over 12 s: ∫ sin = 0 on each piece cut at whole seconds, so swing = IAE
    dw = np.sin(2 * math.pi * T)
    iae = float(np.sum(np.abs(dw)) * H)
    assert swing_iae(T, dw, _scenario(1.0, 6.0)) == pytest.approx(iae, rel=1e-9)


def test_pieces_are_cut_at_the_events() -> None:
    # negative until 6 s, positive after: no swing in either piece, all swing as one piece
    dw = np.where(T < 6.0, -1e-4, 1e-4)
    assert swing_iae(T, dw, _scenario(1.0, 6.0)) == pytest.approx(0.0, abs=1e-15)
    assert swing_iae(T, dw, _scenario(1.0)) == pytest.approx(2 * 5.0 * 1e-4, rel=1e-9)


def test_columns_are_summed_and_bounded_by_the_iae() -> None:
    rng = np.random.default_rng(3)
    dw = rng.normal(size=(len(T), 5)) * 1e-3
    sc = _scenario(1.0, 1.1, 6.0)
    total = swing_iae(T, dw, sc)
    assert total == pytest.approx(sum(swing_iae(T, dw[:, j], sc) for j in range(5)), rel=1e-12)
    assert 0.0 < total <= float(np.sum(np.abs(dw)) * H)


def test_the_voltage_reference_step_is_an_angle_move() -> None:
    """docs/apss.md: in smib-voltage-step the speed does not change sign after the step up,
    so the speed IAE there is the rotor-angle move (|Δδ|/ω0), which damping cannot reduce;
    the swing is 0.15 % of it (measured with no PSS and with the CPSS)."""
    sc = NAMED["smib-voltage-step"]
    for pss in ("none", "cpss"):
        m = run_smib(sc, pss).metrics
        assert 0.0 < m["iae_swing"] < 0.005 * m["iae_domega"], (pss, m)


def test_the_voltage_reference_step_rewards_a_slow_approach_to_the_new_angle() -> None:
    """Why no stabiliser gets below no PSS on smib-voltage-step's speed IAE (docs/apss.md).

    The step up held for 40 s (no step back): with no PSS the rotor has made 95.9 % of its
    final angle move by 6 s, the scenario's step back. The IAE of the piece 1-6 s is that
    move, so a stabiliser that brings the machine to its new angle faster (the CPSS: 96.2 %)
    scores higher, and only one that slows the approach could score lower. Measured
    2026-12-17; the bounds leave 1 % either side.
    """
    base = NAMED["smib-voltage-step"]
    held = dataclasses.replace(base, duration_s=41.0, events=base.events[:1])
    assert [e.t for e in held.plant_events] == [1.0]
    done = {}
    for pss in ("none", "cpss"):
        r = run_smib(held, pss)
        ang = np.cumsum(r.domega) * H  # ∫Δω dt, pu·s
        i1, i6 = round(1.0 / H), round(6.0 / H)
        done[pss] = (ang[i6] - ang[i1]) / (ang[-1] - ang[i1])
    assert 0.94 < done["none"] < 0.97, done
    assert done["cpss"] > done["none"], done

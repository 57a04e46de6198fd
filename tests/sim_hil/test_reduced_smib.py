"""The light plant: the single machine reduced to a third-order ARMA model at 20 Hz.

It stands in for the thesis plant where that cannot keep real time (the vcan VM), so it must
keep what a stabiliser acts on: the electromechanical mode, the no-PSS response to the
scenario's torque steps, and what the firmware's CPSS makes of it.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from firmware_py.config import OutputMode
from firmware_py.controller import Controller
from firmware_py.errors import ScenarioError, SimulationError
from sim_hil.hil.light_adapter import ReducedSmibAdapter
from sim_hil.hil.plant_adapter import SmibAdapter, make_adapter, operating_point
from sim_hil.hil.twin import commission_units, compare_units, run_baseline, run_twin
from sim_hil.models.reduced_smib import (
    NORMAL_LOAD_MODEL,
    NORMAL_LOAD_MODEL_10HZ,
    ReducedSmibUnit,
    fit_reduced_smib,
)
from sim_hil.models.small_signal import electromechanical_mode
from sim_hil.scenarios import LIGHT_NAMED, NAMED, resolve, scenario_from_mapping
from sim_hil.studies.runner import apss_config, compute_metrics, run_lockstep

ARMA = LIGHT_NAMED["arma-normal-load"]
SMIB = NAMED["smib-normal-load"]
H = 0.05


def test_the_stored_model_is_the_fit() -> None:
    """Deterministic for its seed; 1e-9 relative for another BLAS's rounding."""
    fit = fit_reduced_smib()
    for name in ("a", "b", "c"):
        np.testing.assert_allclose(getattr(fit, name), getattr(NORMAL_LOAD_MODEL, name), rtol=1e-9)
    assert abs(sum(NORMAL_LOAD_MODEL.c)) < 1e-15


def test_the_stored_10hz_model_is_the_fit() -> None:
    """The vcan HIL's model: the same 200 s of excitation sampled at 10 Hz."""
    fit = fit_reduced_smib(rate_hz=10.0, periods=2000)
    for name in ("a", "b", "c"):
        np.testing.assert_allclose(
            getattr(fit, name), getattr(NORMAL_LOAD_MODEL_10HZ, name), rtol=1e-9
        )
    assert NORMAL_LOAD_MODEL_10HZ.rate_hz == 10.0


@pytest.mark.parametrize(
    "model, f_tol",
    [(NORMAL_LOAD_MODEL, 0.01), (NORMAL_LOAD_MODEL_10HZ, 0.02)],
    ids=["20Hz", "10Hz"],
)
def test_its_mode_is_the_machine_s(model: object, f_tol: float) -> None:
    """Frequency within 1 % at 20 Hz, 2 % at 10 Hz (measured −1.3 %: a 1.8 Hz mode sampled
    at 5.5 samples a cycle), ζ within 0.02."""
    A, names = SmibAdapter(operating_point(SMIB), "none").plant.linearise()
    lin = electromechanical_mode(A, names)
    f, zeta = model.mode()  # type: ignore[attr-defined]
    assert abs(f / lin.freq_hz - 1) < f_tol
    assert abs(zeta - lin.damping_ratio) < 0.02
    assert all(abs(p) < 1 for p in model.poles())  # type: ignore[attr-defined]


def _iae(plant: object, mode: str | None) -> float:
    ctls = {}
    if mode is not None:
        ctls["G1"] = Controller(dataclasses.replace(apss_config("speed"), mode=OutputMode(mode)))
    n = round(SMIB.duration_s / H)
    rec = run_lockstep(plant, ctls, "speed", H, n, SMIB.plant_events, "t")  # type: ignore[arg-type]
    return compute_metrics(rec.t, rec.signals["domega"][:, 0], rec.signals["vs"][:, 0], SMIB)[
        "iae_domega"
    ]


def test_the_cpss_does_to_it_what_it_does_to_the_machine() -> None:
    """No-PSS IAE within 20 %; the digital CPSS's IAE ratio within 0.03 (0.79 vs 0.81)."""
    light = lambda: make_adapter(ARMA, ["G1"], "none")  # noqa: E731
    machine = lambda: SmibAdapter(operating_point(SMIB), "none")  # noqa: E731
    none_l, none_m = _iae(light(), None), _iae(machine(), None)
    assert abs(none_l / none_m - 1) < 0.2
    ratio_l, ratio_m = _iae(light(), "cpss") / none_l, _iae(machine(), "cpss") / none_m
    assert ratio_l < 0.9 and abs(ratio_l - ratio_m) < 0.03


def test_load_noise_is_seeded_per_unit() -> None:
    sc = scenario_from_mapping(
        {
            "name": "n",
            "system": "arma",
            "operating_point": {"load_noise_pu": 0.002},
            "duration_s": 1.0,
            "seed": 4,
            "pss_units": ["G1", "G2"],
            "events": [],
        }
    )
    runs = []
    for _ in range(2):
        p = make_adapter(sc, ["G1", "G2"])
        for _ in range(20):
            p.step(H, {})
        runs.append({u: s.domega for u, s in p.outputs().items()})
    assert runs[0] == runs[1] and runs[0]["G1"] != runs[0]["G2"] and runs[0]["G1"] != 0.0


def test_bad_use_is_a_typed_error() -> None:
    with pytest.raises(ScenarioError, match="CPSS"):
        ReducedSmibAdapter(ARMA, ["G1"], "cpss")
    bad = dataclasses.replace(ARMA, operating_point={"P": 1.0})
    with pytest.raises(ScenarioError, match=r"operating_point\.P"):
        ReducedSmibAdapter(bad, ["G1"])
    with pytest.raises(SimulationError, match="period"):
        ReducedSmibAdapter(ARMA, ["G1"]).step(0.005, {})
    with pytest.raises(ValueError):
        ReducedSmibUnit(NORMAL_LOAD_MODEL, load_noise_pu=-1.0)
    assert resolve("arma-normal-load") == [ARMA]
    assert ARMA not in resolve("all")


def test_the_twin_of_itself_matches_exactly() -> None:
    """compare_units on a 'capture' made by the twin itself: zero deviations, ratios as the
    lock-step gives them."""
    cfg = apss_config("speed")
    cfgs = {"G1": dataclasses.replace(cfg, mode=OutputMode.CPSS)}
    snaps = commission_units(ARMA, cfg, ["G1"], 2.0)
    twin = run_twin(ARMA, cfgs, snaps)
    base = run_baseline(ARMA, ["G1"], 20.0)
    cap = {
        "t": twin.t,
        "G1.domega": twin.signals["domega"][:, 0],
        "G1.vs_applied": twin.signals["vs"][:, 0],
    }
    u = compare_units(ARMA, cap, {"G1": "cpss"}, twin, base)["G1"]
    assert u["domega_max_dev_pu"] == 0.0 and u["iae_hil_vs_lockstep"] == 0.0
    assert 0.7 < u["iae_ratio_vs_none"] < 0.9

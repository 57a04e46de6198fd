"""Commissioning on a weak tie: the unit is commissioned with the CPSS in service.

At P = 0.9 pu, x_E = 0.8 pu (smib-weak-tie's grid) the open-loop local mode is unstable
(ζ ≈ −0.07; no PSS loses synchronism in the 12 s scenario). Commissioned in OFF mode, the
unit swung out during the 60 s of commissioning and the APSS then lost synchronism too
(seed 0: IAE 2.39 pu·s against the CPSS's 0.0039); commissioned in CPSS mode with the dither
it damps the mode better than the CPSS (IAE 0.00083). The test asserts the outcome, not the
mode: no loss of synchronism and an IAE no worse than the CPSS's.
"""

from __future__ import annotations

from dataclasses import replace

from sim_hil.scenarios import resolve
from sim_hil.studies.dispatch import runner_for
from sim_hil.studies.envelope import point_scenario
from sim_hil.studies.envelope_point import run_fields


def test_apss_commissioned_at_an_unstable_weak_tie_point_beats_the_cpss() -> None:
    sc = replace(point_scenario(resolve("smib-weak-tie")[0], {"P": 0.9, "x_E": 0.8}, 0), seed=0)
    run = runner_for(sc)
    cpss = run_fields(run(sc, "cpss", input_signal="speed", commission_s=0.0), sc.system)
    apss = run_fields(run(sc, "apss", input_signal="speed", commission_s=60.0), sc.system)
    assert not cpss["lost_sync"]
    assert not apss["lost_sync"], apss
    assert apss["share_degraded"] < 0.5, apss
    assert apss["iae_domega"] <= cpss["iae_domega"], (apss["iae_domega"], cpss["iae_domega"])

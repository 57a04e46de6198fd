"""The supervisor on the five-machine case that needed it (issue 23): a +0.03 pu V_ref step on
G1 with the APSS on G3 alone (mm-lib-vref-g1-on-g3, commissioning seed 1).

Without the supervisor the APSS reads the system's frequency change as G3's swing, holds
V_s near −0.05 pu for seconds and G3 slips a pole at 9.4 s (the test fails so on the code
before the supervisor). With it, the running mean of the APSS output crosses a quarter of
the limit, the output is handed over to the CPSS (DEGRADED), no machine slips, and every
change of V_s stays within the rate limit (bumpless).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from firmware_py.config import SupervisorConfig
from sim_hil.scenarios import LIBRARY
from sim_hil.studies.dispatch import runner_for
from sim_hil.studies.results import loss_of_synchronism
from sim_hil.studies.runner import apss_config


def test_the_supervisor_keeps_g3_in_step_after_a_remote_vref_step() -> None:
    sc = dataclasses.replace(LIBRARY["mm-lib-vref-g1-on-g3"], seed=1)
    run = runner_for(sc)
    base = apss_config("speed")
    off = run(
        sc, "apss", config=dataclasses.replace(base, supervisor=SupervisorConfig(enabled=False))
    )
    assert set(loss_of_synchronism(off)) == {"G3"}
    on = run(sc, "apss", config=base)  # the default: supervisor on
    assert base.supervisor.enabled
    assert loss_of_synchronism(on) == {}
    degraded = [i for i, s in enumerate(on.states) if s == "degraded"]
    assert degraded and degraded[0] * base.period_s < 9.0  # handed over before the slip was
    du = np.abs(np.diff(on.unit_vs["G3"]))
    assert float(np.max(du)) <= base.rate_limit * base.period_s + 1e-12
    none = run(sc, "none")
    assert on.metrics["iae_domega"] < off.metrics["iae_domega"]
    assert on.metrics["iae_domega"] < 3.0 * none.metrics["iae_domega"]


def test_a_small_lasting_bias_is_handed_over_before_g3_drifts_out() -> None:
    """mm-lib-vref-g2-on-g1-g3, seed 1: after a V_ref step at G2 the five machines'
    frequency falls for seconds and G3's APSS answers with V_s ≈ −0.02 pu, held. Through
    ST1A's high gain that lowers G3's field until G3 drifts out of step at 12.4 s, without
    a swing: its angle from the centre of inertia creeps from 11° to 155° in 10 s. With the
    running mean over 2 s at a quarter of the limit (the settings before) the bias trigger
    fires at 12 s, too late; over 10 s at a tenth (the defaults) it hands over in time."""
    sc = dataclasses.replace(LIBRARY["mm-lib-vref-g2-on-g1-g3"], seed=1)
    run = runner_for(sc)
    base = apss_config("speed")
    before = dataclasses.replace(
        base, supervisor=dataclasses.replace(base.supervisor, bias_periods=40, bias_fraction=0.25)
    )
    assert set(loss_of_synchronism(run(sc, "apss", config=before))) == {"G3"}
    on = run(sc, "apss", config=base)
    assert loss_of_synchronism(on) == {}
    du = np.abs(np.diff(on.unit_vs["G3"]))
    assert float(np.max(du)) <= base.rate_limit * base.period_s + 1e-12
    assert not loss_of_synchronism(run(sc, "none"))

"""The five-machine disturbance library and loss of synchronism as a result.

- The library's cases and families: every case in exactly one layout family, the layouts'
  units as documented, every fault cleared within 150 ms, the disturbances at each machine.
- ``loss_of_synchronism``: a five-machine angle past 180° from the centre of inertia, and
  the single machine's angle past 180° from its initial value, with the first time.
- A library fault with the tuned fixed stabilisers runs through the study runner and
  reports (no) loss of synchronism per run in the JSON.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware_py.errors import ScenarioError
from sim_hil.scenarios import FAMILIES, LIBRARY, LIBRARY_LAYOUTS, NAMED, UNITS, resolve
from sim_hil.studies.dispatch import runner_for
from sim_hil.studies.results import RunResult, loss_of_synchronism


def test_the_library_has_every_disturbance_on_every_layout() -> None:
    assert len(LIBRARY) >= 30
    assert not set(LIBRARY) & set(NAMED)  # not in 'all'
    layout_families = [f"mm-library-{lay}" for lay in LIBRARY_LAYOUTS]
    assert sorted(n for f in layout_families for n in FAMILIES[f]) == sorted(LIBRARY)
    assert FAMILIES["mm-library"] == list(LIBRARY)
    for layout, (units, fixed) in LIBRARY_LAYOUTS.items():
        for name in FAMILIES[f"mm-library-{layout}"]:
            sc = LIBRARY[name]
            assert sc.system == "five-machine"
            assert list(sc.pss_units) == units and list(sc.fixed_cpss_units) == fixed
    kinds = {(e.kind, e.params.get("unit")) for sc in LIBRARY.values() for e in sc.events}
    for u in UNITS:
        assert ("torque_step", u) in kinds and ("vref_step", u) in kinds
    locations = set()
    for sc in LIBRARY.values():
        faults = [e for e in sc.events if e.kind == "fault"]
        for f in faults:
            locations.add(f.params["location"])
            opened = next(e for e in sc.events if e.kind == "open_line")
            assert 0.0 < opened.t - f.t <= 0.150 + 1e-9
    assert len(locations) >= 3
    assert any(sc.operating_point.get("line_out") for sc in LIBRARY.values())


def test_families_resolve_by_one_word_and_unknown_names_list_them() -> None:
    assert [s.name for s in resolve("mm-library-g3")] == FAMILIES["mm-library-g3"]
    assert resolve("mm-lib-vref-g1-on-g3")[0].description.startswith("+0.03 pu V_ref on G1")
    with pytest.raises(ScenarioError, match="mm-library"):
        resolve("mm-libary")


def _run(t: np.ndarray, delta: np.ndarray, all_delta: dict[str, np.ndarray]) -> RunResult:
    z = np.zeros_like(t)
    return RunResult("x", "none", t, z, delta, z, z, z, z, [], 0.0, all_delta=all_delta)


def test_loss_of_synchronism_names_the_machine_and_the_time() -> None:
    t = np.arange(0.0, 5.0, 0.05)
    slipping = np.radians(np.where(t < 2.0, 30.0, 30.0 + 400.0 * (t - 2.0)))
    mm = _run(t, slipping, {"G1": np.radians(10.0 + 0 * t), "G3": slipping})
    lost = loss_of_synchronism(mm)
    assert set(lost) == {"G3"}
    assert lost["G3"] == pytest.approx(t[np.argmax(np.degrees(slipping) > 180.0)])
    # the single machine: from its initial angle (here 60°, so 239° is 179° away: held)
    held = np.radians(60.0 + np.minimum(179.0, 100.0 * t))
    assert loss_of_synchronism(_run(t, held, {})) == {}
    assert loss_of_synchronism(_run(t, held + np.radians(2.0) * (t > 4.0), {}))["G1"] > 4.0
    # a diverged (non-finite) angle is a loss too
    bad = held.copy()
    bad[50] = math.nan
    assert loss_of_synchronism(_run(t, bad, {}))["G1"] == pytest.approx(t[50])


def test_a_library_fault_runs_with_the_tuned_stabilisers() -> None:
    sc = LIBRARY["mm-lib-fault-mid-150ms-on-g1-g3"]
    run = runner_for(sc)
    none = run(sc, "none")
    for kind in ("pss1a-tuned", "pss2b"):
        r = run(sc, kind)
        data = r.as_json()
        assert data["lost_sync"] == {}
        assert [t["unit"] for t in data["tunings"]] == ["G1", "G2", "G3"]
        # three tuned units damp the fault's swings (measured 0.33 and 0.55 x no PSS)
        assert r.metrics["iae_domega"] < 0.8 * none.metrics["iae_domega"]


def test_the_fixed_cpss_of_the_other_units_is_counted_once_in_the_tuning() -> None:
    """With the thesis CPSS on G1, G2, G4, G5 (layout g3-fixed) the linearised plant has an
    unstable 0.27 Hz mode (σ ≈ +0.006 1/s) that the tuned PSS1A on G3 stabilises. Before the
    fix the tuning closed those CPSS a second time around a plant that already held them,
    found no stable gain and fell back to the least unstable one."""
    from sim_hil.studies.stabilisers import tunings_of

    (t,) = tunings_of(LIBRARY["mm-lib-torque-g1-on-g3-fixed"], "pss1a-tuned")
    assert t.gain_rule != "least-unstable"
    slow = [m for m in t.modes_before if 0.2 < m["freq_hz"] < 0.35]
    assert slow and min(m["damping_ratio"] for m in slow) < 0.0
    assert all(m["damping_ratio"] > 0.0 for m in t.modes_after)

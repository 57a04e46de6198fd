"""The fixed stabilisers a utility would run, tuned for a scenario: ``pss1a-tuned``, ``pss2b``.

Beside ``none``, ``cpss`` (the thesis's PSS1A with the thesis's settings, kept so the thesis's
results stay reproducible) and ``apss``, the studies compare:

``pss1a-tuned``
    IEEE 421.5 PSS1A, no T6 and no torsional filter (A1 = A2 = 0), with its two lead-lags and
    its gain tuned by :func:`sim_hil.studies.tuning.tune` (GEP phase compensation; gain =
    1/3 K_inst or less, where the local mode reaches ζ = 0.3), on the speed input (ω0·Δω,
    rad/s; washout T5 = 10 s) on both systems. On the five machines the units' GEP lags
    157-175° over 0.5-2.5 Hz, which two lead-lag stages of at most 20:1 lead only to within
    54° (the tuning prints it), and the gain for ζ = 0.3 is 800-2400 pu/pu. The ΔP_e input
    (the thesis CPSS's there) needs 90° less lead and is compensated to 0.3-1.3°, but it
    sees every mechanical-power change as a swing: measured 2026-12-25 (speed IAE / no PSS,
    seed 0), power input against speed input: mm-g3-step 1.32 against 1.00, mm-three-apss
    1.59 against 0.34, mm-fault 0.51 against 0.21. A practitioner takes the speed input.
``pss2b``
    IEEE 421.5-2016 PSS2B, dual input (Δω and ΔP_e), with the typical manufacturer filters of
    :class:`~sim_hil.models.pss.pss2b.PSS2BParams` (washouts 10 s, T7 = 10 s, ramp-tracking
    filter T8 = 0.5 s, T9 = 0.1 s, M = 5, N = 1), KS2 = T7/(2H) of its machine, and its three
    lead-lags and KS1 tuned by the same method.

**Where they are tuned.** At the scenario's own operating point (single machine: its load,
power factor, tie and governor; five machines: case 1 of thesis C.6 at its ``load_scale`` and
``line_out``), before any event, with the other units' fixed stabilisers (``fixed_cpss_units``:
the thesis CPSS) in place. That is the best a fixed stabiliser commissioned for that point can
do, so it is the stricter measuring stick for an adaptive one. On the five machines the
stabilised units (``pss_units``) are tuned one after the other in their listed order, each with
the ones before it in service (sequential tuning, as commissioning engineers do it), on the
five-machine band :data:`~sim_hil.studies.tuning.BAND_FIVE_MACHINE_HZ`.

Tunings are cached per (stabiliser, operating point) in the process; :func:`tunings_of`
returns them for the tables and the JSON.
"""

from __future__ import annotations

import dataclasses
import threading
from collections.abc import Mapping

from firmware_py.errors import ConfigError
from sim_hil.hil.plant_adapter import cpss_of, five_machine_case, operating_point
from sim_hil.models.multimachine import MultiMachinePlant
from sim_hil.models.multimachine_params import MultiMachineParams
from sim_hil.models.pss.pss1a import PSS1AParams
from sim_hil.models.pss.pss2b import PSS2BParams, for_machine
from sim_hil.models.smib import PssInput, SmibParams, SmibPlant
from sim_hil.scenarios import Scenario
from sim_hil.studies.tuning import (
    BAND_FIVE_MACHINE_HZ,
    BAND_SMIB_HZ,
    StabiliserSS,
    Tuning,
    linearise,
    stabiliser_ss,
    tune,
)

__all__ = [
    "FIXED_KINDS",
    "FixedStabiliser",
    "fixed_stabilisers",
    "tunings_of",
    "with_fixed",
]

FIXED_KINDS = ("pss1a-tuned", "pss2b")
"""The tuned fixed stabilisers (module docstring)."""

PSS1A_BASE = PSS1AParams(T5=10.0, T6=0.0, A1=0.0, A2=0.0)
"""The PSS1A that the tuning shapes on the speed input: washout 10 s, no transducer lag,
no torsional filter."""

FixedStabiliser = tuple[PSS1AParams | PSS2BParams, PssInput]
"""A unit's fixed stabiliser and the input its plant feeds it (a PSS2B ignores it: dual)."""

_cache: dict[str, list[Tuning]] = {}
_lock = threading.Lock()


def _key(scenario: Scenario, kind: str) -> str:
    units = scenario.pss_units if scenario.system == "five-machine" else ("G1",)
    fixed = scenario.fixed_cpss_units if scenario.system == "five-machine" else ()
    return repr((kind, scenario.system, sorted(scenario.operating_point.items()), units, fixed))


def tunings_of(scenario: Scenario, kind: str) -> list[Tuning]:
    """The tuning of stabiliser ``kind`` (one of :data:`FIXED_KINDS`) for each unit of
    ``scenario`` that gets it, tuned at its operating point (module docstring; cached).

    Raises
    ------
    ConfigError
        For an unknown kind, or when no gain stabilises the linearised plant.
    """
    if kind not in FIXED_KINDS:
        raise ConfigError("pss", f"{kind!r} is not a tuned fixed stabiliser {list(FIXED_KINDS)}")
    if scenario.tune_at is not None:  # tuned at another operating point (Scenario.tune_at)
        op = dict(scenario.tune_at)
        where = "tune_at " + ", ".join(f"{k}={v}" for k, v in sorted(op.items()))
        there = dataclasses.replace(scenario, name=where, operating_point=op, tune_at=None)
        # the cache may hold it under the name of a scenario of that operating point
        return [dataclasses.replace(t, tuned_at=where) for t in tunings_of(there, kind)]
    key = _key(scenario, kind)
    with _lock:
        hit = _cache.get(key)
    if hit is not None:
        return hit
    out = _tune_smib(scenario, kind) if scenario.system == "smib" else _tune_mm(scenario, kind)
    with _lock:
        _cache[key] = out
    return out


def _tune_smib(scenario: Scenario, kind: str) -> list[Tuning]:
    params = SmibParams()
    plant = SmibPlant(params, operating_point(scenario))
    base: PSS1AParams | PSS2BParams = (
        PSS1A_BASE if kind == "pss1a-tuned" else for_machine(PSS2BParams(), params.machine.H)
    )
    pss_input = "speed" if kind == "pss1a-tuned" else "dual"
    return [tune(linearise(plant), "G1", base, pss_input, scenario.name, BAND_SMIB_HZ)]


def _tune_mm(scenario: Scenario, kind: str) -> list[Tuning]:
    params = five_machine_case(scenario)
    base_fixed = {u: (p, PssInput.POWER) for u, p in cpss_of(scenario, "apss").items() if p}
    lin = linearise(MultiMachinePlant(with_fixed(params, base_fixed)))
    H = {u.name: u.machine.H for u in params.units}
    # the thesis CPSS of fixed_cpss_units is inside the linearised plant; ``others`` holds
    # only the units tuned before this one
    others: dict[str, StabiliserSS] = {}
    out: list[Tuning] = []
    for unit in scenario.pss_units:
        base: PSS1AParams | PSS2BParams = (
            PSS1A_BASE if kind == "pss1a-tuned" else for_machine(PSS2BParams(), H[unit])
        )
        pss_input = "speed" if kind == "pss1a-tuned" else "dual"
        t = tune(lin, unit, base, pss_input, scenario.name, BAND_FIVE_MACHINE_HZ, others=others)
        others[unit] = stabiliser_ss(t.params, pss_input)
        out.append(t)
    return out


def fixed_stabilisers(scenario: Scenario, kind: str) -> dict[str, FixedStabiliser]:
    """Unit → (tuned parameters, plant input) of stabiliser ``kind`` for ``scenario``."""
    return {
        t.unit: (t.params, PssInput.SPEED if t.pss_input != "power" else PssInput.POWER)
        for t in tunings_of(scenario, kind)
    }


def with_fixed(
    params: MultiMachineParams, fixed: Mapping[str, FixedStabiliser]
) -> MultiMachineParams:
    """``params`` with each named unit's fixed stabiliser and its input set."""
    known = {u.name for u in params.units}
    for name in fixed:
        if name not in known:
            raise ConfigError("plant.units", f"no unit named {name!r}")
    units = tuple(
        dataclasses.replace(u, pss=fixed[u.name][0], pss_input=fixed[u.name][1])
        if u.name in fixed
        else u
        for u in params.units
    )
    return dataclasses.replace(params, units=units)

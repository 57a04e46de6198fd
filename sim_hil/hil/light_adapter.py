"""The light plant as a plant adapter: system ``arma`` of the scenarios.

Each stabilised unit is an independent copy of the single machine reduced to a third-order
ARMA model at the controller rate (:mod:`sim_hil.models.reduced_smib`), stepped once per
controller period: the plant for places too slow for the thesis plant in real time (the
software-emulated VM of the vcan tests). Scenario fields::

    system: arma
    operating_point: {model: smib-normal-load, load_noise_pu: 0.0}
    pss_units: [G1, G2]          # independent machines, one controller each
    events:
      - {t: 1.0, kind: torque_step, unit: G1, delta: 0.05}

``model`` names the reduced model: ``smib-normal-load`` (sampled at 20 Hz) or
``smib-normal-load-10hz`` (the same machine at 10 Hz); the controllers of ``pss hil`` run at
the model's rate (:func:`model_rate_hz`). ``load_noise_pu``
is the σ of a random ΔT_m deviation redrawn every period on every unit (the ambient load;
unit i's sequence is seeded from the scenario's ``seed`` and i, so a HIL run and its
lock-step twin see the same noise). Only ``torque_step`` events act on this plant.

The adapter steps by whole controller periods only: :meth:`ReducedSmibAdapter.step` with
another ``dt`` raises (a HIL plant process runs it with ``plant_rate_hz = rate_hz``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from firmware_py.errors import ScenarioError, SimulationError
from sim_hil.models.reduced_smib import (
    NORMAL_LOAD_MODEL,
    NORMAL_LOAD_MODEL_10HZ,
    ReducedSmibModel,
    ReducedSmibUnit,
)
from sim_hil.scenarios import ARMA_MODELS, Event, Scenario, check_arma_operating_point

__all__ = ["MODELS", "LightSignals", "ReducedSmibAdapter", "model_rate_hz"]

MODELS: dict[str, ReducedSmibModel] = {
    "smib-normal-load": NORMAL_LOAD_MODEL,
    "smib-normal-load-10hz": NORMAL_LOAD_MODEL_10HZ,
}
"""Reduced models by name (the scenario's ``operating_point.model``, :data:`ARMA_MODELS`)."""

_NAN = math.nan


def model_rate_hz(scenario: Scenario) -> float:
    """The sampling rate of the reduced model an ``arma`` scenario names, Hz (the rate its
    controllers must run at)."""
    op = dict(scenario.operating_point)
    check_arma_operating_point(op, f"{scenario.name}: operating_point")
    return MODELS[str(op.get("model", ARMA_MODELS[0]))].rate_hz


@dataclass(frozen=True, slots=True)
class LightSignals:
    """One unit's signals (the :class:`~sim_hil.hil.plant_adapter.UnitSignals` protocol);
    what the reduced model does not have is NaN."""

    domega: float
    delta: float
    Vs: float
    Pe: float = _NAN
    Vt: float = _NAN
    Efd: float = _NAN


class ReducedSmibAdapter:
    """The reduced single machine, one per unit in ``units`` (see the module docstring).

    Parameters
    ----------
    scenario:
        A scenario of system ``arma``.
    units:
        The stabilised units (machine names ``G1`` …).
    pss:
        ``none`` or ``apss`` (no stabiliser inside the plant; the HIL's controllers are
        outside). ``cpss`` raises: the reduced model has no continuous PSS1A inside, the
        firmware's CPSS is run instead (``pss hil --pss cpss``).
    """

    def __init__(self, scenario: Scenario, units: list[str], pss: str = "apss") -> None:
        if pss == "cpss":
            raise ScenarioError(
                f"{scenario.name}: the light plant has no CPSS inside; run the controller in "
                "CPSS mode instead (pss hil --pss cpss)"
            )
        op = dict(scenario.operating_point)
        check_arma_operating_point(op, f"{scenario.name}: operating_point")
        name = op.get("model", ARMA_MODELS[0])
        noise = op.get("load_noise_pu", 0.0)
        if not units:
            raise ScenarioError(f"{scenario.name}: the arma system needs at least one unit")
        self.model = MODELS[name]
        self.units = {
            u: ReducedSmibUnit(self.model, float(noise), seed=(scenario.seed, i))
            for i, u in enumerate(units)
        }
        self.names: tuple[str, ...] = tuple(units)

    def apply(self, event: Event) -> None:
        """A ``torque_step`` on its unit; any other plant event raises ScenarioError."""
        if event.kind != "torque_step":
            raise ScenarioError(f"event kind {event.kind!r} not supported by the arma system")
        self.step_torque(str(event.params.get("unit", "G1")), float(event.params["delta"]))

    def step_torque(self, unit: str, delta_tm: float) -> None:
        """Change unit ``unit``'s scheduled torque by ``delta_tm`` pu."""
        if unit not in self.units:
            raise ScenarioError(f"torque step on {unit}, which is not a unit of this plant")
        self.units[unit].torque += delta_tm

    def step(self, dt: float, vs: dict[str, float]) -> None:
        """One controller period holding Vs per unit (pu; missing units get 0)."""
        if abs(dt - self.model.period_s) > 1e-9:
            raise SimulationError(
                f"the arma plant steps by its period {self.model.period_s} s only, got {dt} s "
                "(run it with plant_rate_hz = rate_hz)"
            )
        for name, unit in self.units.items():
            unit.step(float(vs.get(name, 0.0)))

    def outputs(self) -> Mapping[str, LightSignals]:
        """Signals of every unit."""
        return {n: LightSignals(u.domega, u.delta, u.vs) for n, u in self.units.items()}

    def measurements(self) -> dict[str, tuple[float, float, float]]:
        """(ΔP_e, Δω, V_t) per unit: ΔP_e and V_t at their steady state (0, 1 pu)."""
        return {n: (0.0, u.domega, 1.0) for n, u in self.units.items()}

    def record(self) -> dict[str, float]:
        """Signals for the capture; the unmodelled ones are NaN."""
        out: dict[str, float] = {}
        for n, u in self.units.items():
            out.update(
                {
                    f"{n}.domega": u.domega,
                    f"{n}.delta": u.delta,
                    f"{n}.vs": u.vs,
                    f"{n}.tm": u.tm,
                    f"{n}.pe": _NAN,
                    f"{n}.vt": _NAN,
                    f"{n}.efd": _NAN,
                }
            )
        return out

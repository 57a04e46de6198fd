"""One interface over the single-machine and five-machine plants.

Both users drive a plant only through :class:`PlantAdapter`: the study runners' lock-step
loop (:func:`sim_hil.studies.runner.run_lockstep`) and the HIL plant process
(:mod:`sim_hil.hil.plant`). The adapter owns what differs between the systems: building the
plant for a scenario and a stabiliser choice, applying the scenario's events, and reading
the signals per unit name (the single machine is unit ``G1``).

The stabiliser choice ``pss`` (``none``, ``cpss``, ``apss``; see
:mod:`sim_hil.studies.runner`) decides only which units carry the continuous CPSS inside
the plant; the APSS is outside, its Vs handed to :meth:`PlantAdapter.step`. A tuned fixed
stabiliser (``pss1a-tuned``, ``pss2b``) is passed in as ``fixed`` (unit → parameters and
input), tuned by :mod:`sim_hil.studies.stabilisers`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Protocol

from firmware_py.errors import ScenarioError
from sim_hil.models.multimachine import MultiMachinePlant
from sim_hil.models.multimachine_cases import five_machine_params
from sim_hil.models.multimachine_params import THESIS_CPSS, MachineOutputs, MultiMachineParams
from sim_hil.models.operating_point import OperatingPoint
from sim_hil.models.pss.pss1a import THESIS_PSS1A, PSS1AParams
from sim_hil.models.pss.pss2b import PSS2BParams
from sim_hil.models.smib import PssInput, SmibOutputs, SmibParams, SmibPlant
from sim_hil.scenarios import (
    Event,
    Scenario,
    check_five_machine_operating_point,
    smib_operating_point,
)


class UnitSignals(Protocol):
    """One unit's signals at one instant (pu, rad)."""

    @property
    def domega(self) -> float:
        """Speed deviation Δω, pu."""

    @property
    def delta(self) -> float:
        """Rotor angle, rad."""

    @property
    def Pe(self) -> float:
        """Terminal active power, pu."""

    @property
    def Vt(self) -> float:
        """Terminal voltage magnitude, pu."""

    @property
    def Efd(self) -> float:
        """Field voltage, pu."""

    @property
    def Vs(self) -> float:
        """Stabilising signal at the AVR summing junction (CPSS plus external), pu."""


class PlantAdapter(Protocol):
    """What the study runners and the HIL process need from a plant."""

    @property
    def names(self) -> tuple[str, ...]:
        """Every machine of the plant, in unit order."""

    def apply(self, event: Event) -> None:
        """Apply a plant event now."""

    def step_torque(self, unit: str, delta_tm: float) -> None:
        """Change unit ``unit``'s mechanical torque reference by ``delta_tm`` pu."""

    def step(self, dt: float, vs: dict[str, float]) -> None:
        """Advance ``dt`` s holding Vs per unit name (pu; missing units get 0)."""

    def outputs(self) -> Mapping[str, UnitSignals]:
        """Signals of every machine, by name, at the present state."""

    def measurements(self) -> dict[str, tuple[float, float, float]]:
        """(ΔP_e pu, Δω pu, V_t pu) per stabilised unit."""

    def record(self) -> dict[str, float]:
        """Signals for the capture, keyed ``UNIT.signal``."""


def operating_point(scenario: Scenario) -> OperatingPoint:
    """The scenario's single-machine operating point, tie and governor included
    (:func:`sim_hil.scenarios.smib_operating_point`); bad fields raise ScenarioError."""
    return smib_operating_point(scenario.operating_point, f"{scenario.name}: operating_point")


def apply_smib_event(plant: SmibPlant, ev: Event) -> None:
    """Apply a scenario event to the single machine."""
    if ev.kind == "torque_step":
        plant.step_torque(ev.params["delta"])
    elif ev.kind == "vref_step":
        plant.step_vref(ev.params["delta"])
    elif ev.kind == "fault":
        plant.apply_fault(location=ev.params["location"])
    elif ev.kind == "open_line":
        plant.open_line1()
    elif ev.kind == "reclose_line":
        plant.reclose_line1()
    else:  # pragma: no cover - scenario validation rejects unknown kinds
        raise ScenarioError(f"event kind {ev.kind!r} not supported by the single machine")


FixedStabilisers = Mapping[str, tuple[PSS1AParams | PSS2BParams, PssInput]]
"""Unit → a fixed stabiliser and the input its plant feeds it (a tuned PSS1A or a PSS2B:
:mod:`sim_hil.studies.stabilisers`)."""


def multimachine_plant(
    scenario: Scenario, pss: str, fixed: FixedStabilisers | None = None
) -> MultiMachinePlant:
    """The five machines of ``scenario`` with the CPSS units of stabiliser choice ``pss``.

    ``none``: no CPSS; ``cpss``: CPSS on ``pss_units`` and ``fixed_cpss_units``; ``apss``
    (and any other choice): CPSS on ``fixed_cpss_units`` only. ``fixed`` then puts its
    stabilisers on its units (a tuned fixed stabiliser on ``pss_units``). The operating point
    is case 1 of C.6 with the scenario's ``load_scale`` and ``line_out``
    (:mod:`sim_hil.models.multimachine_cases`); bad fields raise ScenarioError, a case
    without a power-flow solution ConfigError.
    """
    params = five_machine_case(scenario).with_cpss(**cpss_of(scenario, pss))
    if fixed:
        units = tuple(
            replace(u, pss=fixed[u.name][0], pss_input=fixed[u.name][1]) if u.name in fixed else u
            for u in params.units
        )
        params = replace(params, units=units)
    return MultiMachinePlant(params)


def five_machine_case(scenario: Scenario) -> MultiMachineParams:
    """The five-machine plant data (no CPSS) of the scenario's operating point."""
    op = scenario.operating_point
    check_five_machine_operating_point(op, f"{scenario.name}: operating_point")
    return five_machine_params(float(op.get("load_scale", 1.0)), op.get("line_out"))


def cpss_of(scenario: Scenario, pss: str) -> dict[str, PSS1AParams | None]:
    """The CPSS per unit of stabiliser choice ``pss`` (see :func:`multimachine_plant`)."""
    cpss_units = () if pss == "none" else tuple(scenario.fixed_cpss_units)
    if pss == "cpss":
        cpss_units += tuple(scenario.pss_units)
    return {u: THESIS_CPSS[u] for u in cpss_units}


def apply_multimachine_event(plant: MultiMachinePlant, ev: Event) -> None:
    """Apply a scenario event to the five machines."""
    if ev.kind == "torque_step":
        plant.step_torque(ev.params["unit"], ev.params["delta"])
    elif ev.kind == "vref_step":
        plant.step_vref(ev.params["unit"], ev.params["delta"])
    elif ev.kind == "fault":
        plant.apply_fault(location=ev.params["location"])
    elif ev.kind == "open_line":
        plant.open_line()
    elif ev.kind == "reclose_line":
        plant.reclose_line()
    else:  # pragma: no cover - validated by the scenario loader
        raise ScenarioError(f"event kind {ev.kind!r} not supported by the five-machine system")


class SmibAdapter:
    """The single machine (unit name G1), with the thesis's PSS1A inside if ``pss`` is cpss."""

    names: tuple[str, ...] = ("G1",)

    def __init__(
        self, op: OperatingPoint, pss: str = "apss", fixed: FixedStabilisers | None = None
    ) -> None:
        if fixed and "G1" in fixed:
            params = SmibParams(pss=fixed["G1"][0], pss_input=fixed["G1"][1])
        else:
            params = SmibParams(pss=THESIS_PSS1A if pss == "cpss" else None)
        self.plant = SmibPlant(params, op)
        self._pe0 = self.plant.equilibrium.Pe
        self._last: SmibOutputs | None = None
        """The outputs :meth:`step` returned, until an event changes them (see _outputs)."""

    def _outputs(self) -> SmibOutputs:
        # step() returns the outputs at its final state, the same numbers outputs() would
        # compute again (one more evaluation of the plant per call); an event invalidates them
        if self._last is None:
            self._last = self.plant.outputs()
        return self._last

    def apply(self, event: Event) -> None:
        self._last = None
        apply_smib_event(self.plant, event)

    def step_torque(self, unit: str, delta_tm: float) -> None:
        self._last = None
        self.plant.step_torque(delta_tm)

    def step(self, dt: float, vs: dict[str, float]) -> None:
        self._last = None
        self._last = self.plant.step(dt, vs.get("G1", 0.0))

    def outputs(self) -> Mapping[str, UnitSignals]:
        return {"G1": self._outputs()}

    def measurements(self) -> dict[str, tuple[float, float, float]]:
        out = self._outputs()
        return {"G1": (out.Pe - self._pe0, out.domega, out.Vt)}

    def record(self) -> dict[str, float]:
        o = self._outputs()
        return {
            "G1.domega": o.domega,
            "G1.pe": o.Pe,
            "G1.vt": o.Vt,
            "G1.delta": o.delta,
            "G1.efd": o.Efd,
            "G1.vs": o.Vs,
        }


class MultiMachineAdapter:
    """The five machines; ``units`` are the stabilised ones, CPSS units as ``pss`` says."""

    def __init__(
        self,
        scenario: Scenario,
        units: list[str],
        pss: str = "apss",
        fixed: FixedStabilisers | None = None,
    ) -> None:
        self.plant: MultiMachinePlant = multimachine_plant(scenario, pss, fixed)
        self._pe0 = {u.name: u.P for u in self.plant.equilibrium.units}
        self.units = units
        self._last: Mapping[str, MachineOutputs] | None = None
        """The outputs :meth:`step` returned, until an event changes them (see _outputs)."""

    @property
    def names(self) -> tuple[str, ...]:
        return self.plant.names

    def _outputs(self) -> Mapping[str, MachineOutputs]:
        # as SmibAdapter._outputs: step()'s outputs, not one more evaluation per call
        if self._last is None:
            self._last = self.plant.outputs().machines
        return self._last

    def apply(self, event: Event) -> None:
        self._last = None
        apply_multimachine_event(self.plant, event)

    def step_torque(self, unit: str, delta_tm: float) -> None:
        self._last = None
        self.plant.step_torque(unit, delta_tm)

    def step(self, dt: float, vs: dict[str, float]) -> None:
        self._last = None
        self._last = self.plant.step(dt, vs).machines

    def outputs(self) -> Mapping[str, UnitSignals]:
        return self._outputs()

    def measurements(self) -> dict[str, tuple[float, float, float]]:
        out = self._outputs()
        return {u: (out[u].Pe - self._pe0[u], out[u].domega, out[u].Vt) for u in self.units}

    def record(self) -> dict[str, float]:
        out = self._outputs()
        values: dict[str, float] = {}
        for name in self.plant.names:
            m = out[name]
            values.update(
                {
                    f"{name}.domega": m.domega,
                    f"{name}.pe": m.Pe,
                    f"{name}.vt": m.Vt,
                    f"{name}.delta": m.delta,
                    f"{name}.efd": m.Efd,
                    f"{name}.vs": m.Vs,
                }
            )
        return values


def make_adapter(scenario: Scenario, units: list[str], pss: str = "apss") -> PlantAdapter:
    """The adapter for the scenario's system; ``units`` are the stabilised units.

    ``pss`` is the stabiliser choice that decides the CPSS units inside the plant (the
    module docstring); the HIL process runs the APSS, the default.
    """
    if scenario.system == "smib":
        if units != ["G1"]:
            raise ScenarioError(f"{scenario.name}: the single machine has one unit, G1")
        return SmibAdapter(operating_point(scenario), pss)
    if scenario.system == "five-machine":
        return MultiMachineAdapter(scenario, units, pss)
    if scenario.system == "arma":  # the light plant (sim_hil.hil.light_adapter)
        from sim_hil.hil.light_adapter import ReducedSmibAdapter

        return ReducedSmibAdapter(scenario, units, pss)
    raise ScenarioError(f"{scenario.name}: system {scenario.system!r} has no HIL plant")

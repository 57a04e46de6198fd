"""One interface over the single-machine and five-machine plants for the HIL process."""

from __future__ import annotations

from typing import Protocol

from firmware_py.errors import ScenarioError
from sim_hil.models.multimachine import MultiMachinePlant
from sim_hil.models.smib import SmibParams, SmibPlant
from sim_hil.scenarios import Event, Scenario
from sim_hil.studies.runner import _apply_smib_event, operating_point


class PlantAdapter(Protocol):
    """What the HIL process needs from a plant."""

    def apply(self, event: Event) -> None:
        """Apply a plant event now."""

    def step(self, dt: float, vs: dict[str, float]) -> None:
        """Advance ``dt`` s holding Vs per unit name (pu)."""

    def measurements(self) -> dict[str, tuple[float, float, float]]:
        """(ΔP_e pu, Δω pu, V_t pu) per stabilised unit."""

    def record(self) -> dict[str, float]:
        """Signals for the capture, keyed ``UNIT.signal``."""


class SmibAdapter:
    """The single machine (unit name G1)."""

    def __init__(self, scenario: Scenario) -> None:
        self.plant = SmibPlant(SmibParams(), operating_point(scenario))
        self._pe0 = self.plant.equilibrium.Pe

    def apply(self, event: Event) -> None:
        _apply_smib_event(self.plant, event)

    def step(self, dt: float, vs: dict[str, float]) -> None:
        self.plant.step(dt, vs.get("G1", 0.0))

    def measurements(self) -> dict[str, tuple[float, float, float]]:
        out = self.plant.outputs()
        return {"G1": (out.Pe - self._pe0, out.domega, out.Vt)}

    def record(self) -> dict[str, float]:
        o = self.plant.outputs()
        return {
            "G1.domega": o.domega,
            "G1.pe": o.Pe,
            "G1.vt": o.Vt,
            "G1.delta": o.delta,
            "G1.efd": o.Efd,
            "G1.vs": o.Vs,
        }


class MultiMachineAdapter:
    """The five machines; stabilised units get Vs, CPSS units as the scenario says."""

    def __init__(self, scenario: Scenario, units: list[str]) -> None:
        from sim_hil.studies.runner_mm import _apply, _pe0, _plant

        self.plant: MultiMachinePlant = _plant(scenario, "apss")
        self._apply = _apply
        self._pe0 = _pe0(self.plant)
        self.units = units

    def apply(self, event: Event) -> None:
        self._apply(self.plant, event)

    def step(self, dt: float, vs: dict[str, float]) -> None:
        self.plant.step(dt, vs)

    def measurements(self) -> dict[str, tuple[float, float, float]]:
        out = self.plant.outputs()
        return {u: (out[u].Pe - self._pe0[u], out[u].domega, out[u].Vt) for u in self.units}

    def record(self) -> dict[str, float]:
        out = self.plant.outputs()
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


def make_adapter(scenario: Scenario, units: list[str]) -> PlantAdapter:
    """The adapter for the scenario's system."""
    if scenario.system == "smib":
        if units != ["G1"]:
            raise ScenarioError(f"{scenario.name}: the single machine has one unit, G1")
        return SmibAdapter(scenario)
    if scenario.system == "five-machine":
        return MultiMachineAdapter(scenario, units)
    raise ScenarioError(f"{scenario.name}: system {scenario.system!r} has no HIL plant")

"""Data and signal records of the five-machine plant (:mod:`sim_hil.models.multimachine`).

Unit data (Appendix C.2-C.4 per generator, the CPSS of eq. 4.29 and the one chosen for the
small units), the plant parameters, and the frozen records the plant returns: outputs per
unit and the solved initial operating point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from firmware_py.errors import ConfigError
from sim_hil.blocks import FloatArray
from sim_hil.models.exciter.st1a import THESIS_ST1A, ST1AParams
from sim_hil.models.governor.thesis_governor import ThesisGovernorParams
from sim_hil.models.machine.fifth_order import THESIS_MACHINES, FifthOrderMachineParams
from sim_hil.models.network.five_machine import (
    THESIS_NETWORK,
    THESIS_SCHEDULE,
    FiveMachineNetworkParams,
    GeneratorSchedule,
)
from sim_hil.models.pss.pss1a import PSS1AParams
from sim_hil.models.pss.pss2b import PSS2BParams
from sim_hil.models.smib import PssInput

MAX_STEP_LIMIT = 0.02
"""Upper bound on :attr:`MultiMachineParams.max_step`, s."""

THESIS_GOVERNORS: dict[str, ThesisGovernorParams] = {
    "G1": ThesisGovernorParams(a=-0.00015, b=-0.015, Tg=0.25),
    "G2": ThesisGovernorParams(a=-0.00015, b=-0.015, Tg=0.25),
    "G3": ThesisGovernorParams(a=-0.00133, b=-0.17, Tg=0.25),
    "G4": ThesisGovernorParams(a=-0.00015, b=-0.015, Tg=0.25),
    "G5": ThesisGovernorParams(a=-0.00133, b=-0.17, Tg=0.25),
}
"""Governor data of thesis C.4 (input dδ/dt in electrical rad/s)."""

CPSS_LARGE = PSS1AParams(KS=-0.3, T1=0.07, T2=0.03, T3=0.07, T4=0.03, T5=0.3, T6=0.0)
"""CPSS of eq. 4.29 for G1 and G2, input ΔP_e (``PssInput.POWER``).

Eq. 4.29 gives K_S = 0.3, T1 = T3 = 0.07 s, T2 = T4 = 0.03 s, T5 = 0.3 s; T6, A1, A2 are not
given (0) and the output limits are B.5's ±0.1 pu. The sign is the accelerating-power
convention: K_S = 0.3 on −ΔP_e, i.e. ``KS = −0.3`` on the ΔP_e input of this plant. Checked
on the linearised plant (``tests/sim_hil/test_five_machine_modes.py``): K_S = +0.3 on ΔP_e
makes the plant unstable (ζ = −0.50 at 0.28 Hz); −0.3 on G1 and G2 moves the 0.64 Hz
inter-area mode (ζ = 0.043) to 0.58 and 0.77 Hz modes with ζ ≈ 0.33-0.36 and raises the
1.02 Hz G1-G4 mode from ζ = 0.033 to 0.17, **but leaves a 0.27 Hz mode (G2, G1 rotors with
their fields and the CPSS washouts) at ζ = 0.006**. The exciter-to-torque phase of these
machines is −160° to −174° at 0.6-1.4 Hz (T'_d0 and the long T''_d0 = 0.614 s both lag), so
a speed input cannot be compensated by two lead stages; on −ΔP_e (90° ahead of speed) the
eq. 4.29 lead of about 70° is what is needed."""

CPSS_G4 = PSS1AParams(KS=-0.05, T1=0.07, T2=0.03, T3=0.07, T4=0.03, T5=0.3, T6=0.0)
"""CPSS chosen for G4 (the thesis gives none): the eq. 4.29 block at 1/6 of its gain.

At the full K_S = −0.3 a second large unit's CPSS destabilises the 0.27 Hz mode: with CPSS
on G2, G4, G5 (the coordination study) ζ = −0.045 at 0.26 Hz. With −0.05 that set has its
least-damped mode at ζ = 0.059 (1.03 Hz)."""

CPSS_SMALL = PSS1AParams(KS=-2.0, T1=0.07, T2=0.03, T3=0.07, T4=0.03, T5=0.3, T6=0.0)
"""CPSS chosen for the small units G3 and G5, input ΔP_e.

The thesis's G3 transfer function is missing from the text ("a CPSS with the following
transfer function [44] was installed on G3:" is followed by nothing; [44] is Kundur's
textbook). Kundur's two-area speed-input PSS (K = 20 pu/pu, T_W = 10 s, 0.05/0.02 s and
3.0/5.4 s) lowers the damping of G3's local mode here (exciter-to-torque phase −170°), so
this project uses the eq. 4.29 block on ΔP_e with the gain raised to K_S = −2.0 for the
smaller machine (G3's exciter-to-torque gain is about 1/8 of G1's): G3's local mode
(1.38 Hz) goes from ζ = 0.080 to 0.155, the other modes barely change."""

THESIS_CPSS: dict[str, PSS1AParams] = {
    "G1": CPSS_LARGE,
    "G2": CPSS_LARGE,
    "G3": CPSS_SMALL,
    "G4": CPSS_G4,
    "G5": CPSS_SMALL,
}
"""The CPSS of each unit when a study installs one, all with input ΔP_e."""


@dataclass(frozen=True)
class UnitParams:
    """One generating unit: machine, exciter, governor and optional continuous PSS.

    Attributes
    ----------
    name:
        Unit name (``"G1"``), used in outputs, state names and events.
    pss_input:
        Input of the CPSS: ``POWER`` (ΔP_e, pu, the thesis's multi-machine choice) or
        ``SPEED`` (dδ/dt, rad/s), see :class:`~sim_hil.models.smib.PssInput`.
    """

    name: str
    machine: FifthOrderMachineParams
    governor: ThesisGovernorParams
    exciter: ST1AParams = THESIS_ST1A
    pss: PSS1AParams | PSS2BParams | None = None
    pss_input: PssInput = PssInput.POWER

    def __post_init__(self) -> None:
        if not (isinstance(self.name, str) and self.name and "." not in self.name):
            raise ConfigError("unit.name", f"must be non-empty and without '.', got {self.name!r}")
        try:
            PssInput(self.pss_input)
        except ValueError:
            raise ConfigError(
                f"units.{self.name}.pss_input",
                f"must be one of {[m.value for m in PssInput]}, got {self.pss_input!r}",
            ) from None


THESIS_UNITS: tuple[UnitParams, ...] = tuple(
    UnitParams(name=n, machine=THESIS_MACHINES[n], governor=THESIS_GOVERNORS[n])
    for n in ("G1", "G2", "G3", "G4", "G5")
)
"""The five units of Appendix C without CPSS."""


@dataclass(frozen=True)
class MultiMachineParams:
    """Data of the five-machine plant; defaults are Appendix C without any CPSS.

    Attributes
    ----------
    units:
        One per generator, in bus order (unit ``k`` at bus ``k + 1``).
    network:
        Lines, loads and the switched 3-6 circuit.
    schedule:
        Generator terminal voltages and angles the initialisation holds (C.6).
    max_step:
        Largest RK4 step, s, ``0 < max_step ≤ 0.02``.
    """

    units: tuple[UnitParams, ...] = THESIS_UNITS
    network: FiveMachineNetworkParams = THESIS_NETWORK
    schedule: GeneratorSchedule = THESIS_SCHEDULE
    max_step: float = 0.01

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_step) and 0.0 < self.max_step <= MAX_STEP_LIMIT):
            raise ConfigError(
                "plant.max_step", f"must be in (0, {MAX_STEP_LIMIT}] s, got {self.max_step}"
            )
        n = self.network.n_generators
        if len(self.units) != n or len(self.schedule.V) != n:
            raise ConfigError("plant.units", f"need {n} units and {n} scheduled generators")
        names = [u.name for u in self.units]
        if len(set(names)) != n or not all(names):
            raise ConfigError("plant.units", f"unit names must be unique and non-empty: {names}")

    def with_cpss(self, **pss: PSS1AParams | PSS2BParams | None) -> MultiMachineParams:
        """A copy with the given fixed stabiliser per unit name, e.g.
        ``with_cpss(G1=CPSS_LARGE)`` (a PSS1A on the unit's ``pss_input``, or a PSS2B)."""
        known = {u.name for u in self.units}
        for name in pss:
            if name not in known:
                raise ConfigError("plant.units", f"no unit named {name!r}")
        units = tuple(replace(u, pss=pss[u.name]) if u.name in pss else u for u in self.units)
        return replace(self, units=units)


THESIS_MULTIMACHINE = MultiMachineParams()
"""Appendix C plant at operating point #1, no CPSS."""


@dataclass(frozen=True)
class MachineOutputs:
    """One unit's signals (pu on the system base, angles rad)."""

    Pe: float
    """Terminal active power."""
    Qe: float
    """Terminal reactive power."""
    Te: float
    """Air-gap torque."""
    domega: float
    """Speed deviation Δω."""
    Vt: float
    """Terminal voltage magnitude."""
    delta: float
    """Rotor (q-axis) angle in the synchronous frame of the initial G1 bus angle."""
    Efd: float
    """Exciter output E_FD."""
    Vs: float
    """Total supplementary signal at the AVR summing junction (CPSS + external)."""


@dataclass(frozen=True)
class MultiMachineOutputs:
    """Plant signals at time ``t`` (s), per unit name."""

    t: float
    machines: dict[str, MachineOutputs]

    def __getitem__(self, name: str) -> MachineOutputs:
        return self.machines[name]


@dataclass(frozen=True)
class UnitEquilibrium:
    """Initial steady state of one unit (pu, rad)."""

    name: str
    P: float
    Q: float
    V: float
    delta_terminal: float
    delta: float
    Efd: float
    Tm: float
    Vref: float


@dataclass(frozen=True)
class MultiMachineEquilibrium:
    """The solved operating point and the initial state vector."""

    units: tuple[UnitEquilibrium, ...]
    x: FloatArray = field(repr=False)

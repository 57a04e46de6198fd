"""Fifth-order (subtransient) synchronous machine of thesis Appendix C.1, data of C.2.

States per machine, in this order: rotor angle δ (rad), speed deviation ω (pu), transient
q-axis EMF e'_q, subtransient EMFs e''_q and e''_d (pu). The stator and the network are
algebraic (no stator transients). The class is vectorised: every method takes and returns
NumPy arrays with one element per machine, so a five-machine plant evaluates all machines
with one call.

Conventions
-----------
Per unit on the system base of the data, time in seconds, ω0 = 2π·60 rad/s, generator
convention (stator current positive *out* of the machine). Complex dq quantities are
``f = f_d + j f_q`` with q leading d by 90°, as in :mod:`~sim_hil.models.machine.seventh_order`:
a synchronous-frame phasor F reads ``f = j e^{−jδ} F`` in the rotor frame
(:func:`network_to_dq`, :func:`dq_to_network`).

Equations (C.1-C.5)::

    dδ/dt        = ω0 ω                                                  (C.1)
    2H dω/dt     = T_m + g + K_d dδ/dt − T_e                              (C.2)
    T'_d0 de'_q/dt  = E_FD − e'_q − (x_d − x'_d) i_d                      (C.3)
    T''_d0 de''_q/dt = e'_q − e''_q − (x'_d − x''_d) i_d                  (C.4, see Notes)
    T''_q0 de''_d/dt = −e''_d + (x_q − x''_q) i_q                         (C.5)

    stator:  v_d = e''_d − r_a i_d + x''_q i_q,   v_q = e''_q − r_a i_q − x''_d i_d
    T_e = v_d i_d + v_q i_q + r_a |i|²  (= e''_d i_d + e''_q i_q + (x''_q − x''_d) i_d i_q)
    I_FD = e'_q + (x_d − x'_d) i_d   (field current on the exciter base, for the K_C term)

In complex form the stator is ``v = e'' + α i + β ī`` with ``α = −r_a − j(x''_d + x''_q)/2``
and ``β = j(x''_q − x''_d)/2`` (:meth:`FifthOrderMachine.stator_coefficients`): a source
``e'' + β ī`` behind the constant impedance ``r_a + j(x''_d + x''_q)/2``, which is what the
network reduces to its internal nodes; ``β ī`` is the subtransient saliency.

Notes
-----
Eq. C.4 as printed in the thesis text is garbled:
``T''_d0 de''_q/dt = [e'_q − (x'_d − x''_d) i_d − e''_q] + T''_d0 de'_q/dt + T''_d0 de'_q/dt``
(the same extra term twice, so it cannot be read as printed). This module uses the standard
subtransient model without that term (the bracket alone, as in Kundur §5.7 and PSAT's
fifth-order model without the T_AA correction). The bracket is exactly the standard
right-hand side. A ``+ a T''_d0 de'_q/dt`` term is what Sauer & Pai's subtransient model
gives when written in e''_q, with ``a = (x''_d − x_ls)/(x'_d − x_ls)`` (x_ls, the leakage
reactance, is not in C.2), so the printed term is probably that one with its coefficient
lost. ``c4_coupling`` adds it; 0, the default, is the standard model. It leaves the
equilibrium unchanged but not the dynamics: with the long T''_d0 = 0.614 s of C.2 the standard
model's exciter-to-torque phase is about −170° at 0.6-1.4 Hz, and with ``a = 0.79``
(x_ls = 0) about −75° to −90°. Which CPSS input and sign damps depends on it
(:mod:`sim_hil.models.multimachine_params`).

C.2 gives no stator resistance, no K_d and no x'_q: ``ra`` and ``Kd`` default to 0 and the
q axis has one (subtransient) rotor circuit, hence five states.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np
import numpy.typing as npt

from firmware_py.errors import ConfigError
from sim_hil.blocks import FloatArray
from sim_hil.jit import jitable
from sim_hil.models.machine.seventh_order import OMEGA0

ComplexArray = npt.NDArray[np.complex128]

STATE_NAMES: tuple[str, ...] = ("delta", "omega", "eqp", "eqpp", "edpp")


@dataclass(frozen=True)
class FifthOrderMachineParams:
    """Machine data of thesis C.2 (defaults: G1). Reactances pu on the system base, times s.

    Attributes
    ----------
    xd, xq:
        Synchronous reactances, pu, ``xd > xdp`` and ``xq > xqpp``.
    xdp:
        d-axis transient reactance x'_d, pu, ``xd > xdp > xdpp``.
    xdpp, xqpp:
        Subtransient reactances x''_d and x''_q, pu, ``> 0``.
    Td0p, Td0pp, Tq0pp:
        Open-circuit time constants T'_d0, T''_d0, T''_q0, s, ``> 0`` with ``Td0pp < Td0p``.
    H:
        Inertia constant, s (on the system base), ``> 0``.
    ra:
        Stator resistance, pu, ``≥ 0`` (C.2 gives none: 0).
    Kd:
        Damping coefficient on dδ/dt, pu torque per electrical rad/s (eq. C.2; C.2 gives no
        value: 0). Negative damps, as in :mod:`~sim_hil.models.machine.seventh_order`.
    c4_coupling:
        Coefficient ``a`` of an optional ``+ a T''_d0 de'_q/dt`` term in eq. C.4, ``0 ≤ a < 1``
        (module docstring, Notes). 0, the default, is the standard model.
    omega0:
        Rated angular frequency, rad/s, ``> 0``.
    """

    xd: float = 0.1026
    xq: float = 0.0658
    xdp: float = 0.0339
    xdpp: float = 0.0269
    xqpp: float = 0.0335
    Td0p: float = 5.67
    Td0pp: float = 0.614
    Tq0pp: float = 0.723
    H: float = 80.0
    ra: float = 0.0
    Kd: float = 0.0
    c4_coupling: float = 0.0
    omega0: float = OMEGA0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value):
                raise ConfigError(f"machine.{f.name}", f"must be finite, got {value!r}")
        for name in ("xdpp", "xqpp", "Td0p", "Td0pp", "Tq0pp", "H", "omega0"):
            if getattr(self, name) <= 0.0:
                raise ConfigError(f"machine.{name}", f"must be > 0, got {getattr(self, name)}")
        if self.ra < 0.0:
            raise ConfigError("machine.ra", f"must be >= 0, got {self.ra}")
        if not 0.0 <= self.c4_coupling < 1.0:
            raise ConfigError("machine.c4_coupling", f"must be in [0, 1), got {self.c4_coupling}")
        for big, small in (("xd", "xdp"), ("xdp", "xdpp"), ("xq", "xqpp"), ("Td0p", "Td0pp")):
            if getattr(self, big) <= getattr(self, small):
                raise ConfigError(
                    f"machine.{big}",
                    f"must exceed {small} = {getattr(self, small)}, got {getattr(self, big)}",
                )


_SMALL = {"xd": 1.026, "xq": 0.658, "xdp": 0.339, "xdpp": 0.269, "xqpp": 0.335, "H": 10.0}
THESIS_MACHINES: dict[str, FifthOrderMachineParams] = {
    "G1": FifthOrderMachineParams(),
    "G2": FifthOrderMachineParams(),
    "G3": FifthOrderMachineParams(**_SMALL),
    "G4": FifthOrderMachineParams(),
    "G5": FifthOrderMachineParams(**_SMALL),
}
"""Thesis C.2, per generator. G1, G2, G4 are the large units (H = 80 s, reactances ten
times smaller than those of G3 and G5 on the common base)."""


def network_to_dq(F: ComplexArray, delta: FloatArray) -> ComplexArray:
    """Rotor-frame ``f = f_d + j f_q = j e^{−jδ} F`` of synchronous-frame phasors F (pu)."""
    result: ComplexArray = 1j * np.exp(-1j * delta) * F
    return result


def dq_to_network(f: ComplexArray, delta: FloatArray) -> ComplexArray:
    """Synchronous-frame phasor ``F = −j e^{jδ} f`` of rotor-frame quantities f (pu)."""
    result: ComplexArray = -1j * np.exp(1j * delta) * f
    return result


@dataclass(frozen=True)
class MachineSteadyState:
    """One machine set at synchronous speed (arrays, one element per machine).

    Attributes
    ----------
    delta:
        Rotor angle of the q axis in the synchronous frame, rad.
    eqp, eqpp, edpp:
        EMFs e'_q, e''_q, e''_d, pu.
    Efd:
        Field voltage E_FD that holds them, pu.
    Te:
        Air-gap torque (= the mechanical torque T_m at equilibrium), pu.
    i_d, i_q:
        Stator current in the rotor frame, pu.
    """

    delta: FloatArray
    eqp: FloatArray
    eqpp: FloatArray
    edpp: FloatArray
    Efd: FloatArray
    Te: FloatArray
    i_d: FloatArray
    i_q: FloatArray


class FifthOrderMachine:
    """Eqs. C.1-C.5 for a set of machines (see the module docstring).

    Parameters
    ----------
    params:
        One parameter set per machine; array attributes (``xd``, ``H``, ...) follow their order.
    """

    state_names = STATE_NAMES

    def __init__(self, params: Sequence[FifthOrderMachineParams]) -> None:
        if not params:
            raise ConfigError("machine", "need at least one machine")
        self.params = tuple(params)

        def col(name: str) -> FloatArray:
            return np.array([getattr(p, name) for p in self.params], dtype=float)

        self.xd, self.xq, self.xdp = col("xd"), col("xq"), col("xdp")
        self.xdpp, self.xqpp, self.ra = col("xdpp"), col("xqpp"), col("ra")
        self.Td0p, self.Td0pp, self.Tq0pp = col("Td0p"), col("Td0pp"), col("Tq0pp")
        self.H, self.Kd, self.omega0 = col("H"), col("Kd"), col("omega0")
        self.c4_coupling = col("c4_coupling")

    def stator_coefficients(self) -> tuple[ComplexArray, ComplexArray]:
        """``(α, β)`` of the stator ``v = e'' + α i + β ī`` in the rotor frame, pu.

        ``−α = r_a + j(x''_d + x''_q)/2`` is the impedance behind which the network sees the
        machine's internal node; ``β = j(x''_q − x''_d)/2`` is the saliency term.
        """
        alpha = np.asarray(-self.ra - 0.5j * (self.xdpp + self.xqpp), dtype=np.complex128)
        beta = np.asarray(0.5j * (self.xqpp - self.xdpp), dtype=np.complex128)
        return alpha, beta

    def field_current(self, eqp: FloatArray, i_d: FloatArray) -> FloatArray:
        """Field current on the exciter base ``I_FD = e'_q + (x_d − x'_d) i_d``, pu."""
        result: FloatArray = eqp + (self.xd - self.xdp) * i_d
        return result

    def derivatives(
        self,
        omega: FloatArray,
        eqp: FloatArray,
        eqpp: FloatArray,
        edpp: FloatArray,
        i_d: FloatArray,
        i_q: FloatArray,
        Efd: FloatArray,
        Tm_total: FloatArray,
        Te: FloatArray,
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """State derivatives ``(dδ, dω, de'_q, de''_q, de''_d)``/dt (rad/s, pu/s), arrays.

        Machine by machine, :func:`fifth_order_derivatives` (the one definition of C.1-C.5).

        Parameters
        ----------
        omega, eqp, eqpp, edpp:
            States (pu).
        i_d, i_q:
            Stator current in the rotor frame (pu), from the network solution.
        Efd:
            Field voltage (pu), from the exciter.
        Tm_total:
            Mechanical torque including the governor's ``g`` (pu).
        Te:
            Air-gap torque (pu).
        """
        args = np.broadcast_arrays(omega, eqp, eqpp, edpp, i_d, i_q, Efd, Tm_total, Te)
        rows = [
            fifth_order_derivatives(p, *(float(a[k]) for a in args))
            for k, p in enumerate(self.params)
        ]
        d = np.array(rows, dtype=float).T
        return d[0], d[1], d[2], d[3], d[4]

    def steady_state(self, V: ComplexArray, current: ComplexArray) -> MachineSteadyState:
        """States at synchronous speed for terminal phasors V and I (synchronous frame, pu).

        The q axis lies on ``V + (r_a + j x_q) I``, which makes the q-axis equations hold with
        ``e''_d = (x_q − x''_q) i_q``; the d-axis EMFs follow from C.3-C.4 with zero
        derivatives.
        """
        delta = np.angle(V + (self.ra + 1j * self.xq) * current)
        v = network_to_dq(V, delta)
        i = network_to_dq(current, delta)
        i_d, i_q = i.real, i.imag
        edpp = (self.xq - self.xqpp) * i_q
        eqpp = v.imag + self.ra * i_q + self.xdpp * i_d
        eqp = eqpp + (self.xdp - self.xdpp) * i_d
        efd = eqp + (self.xd - self.xdp) * i_d
        te = (v * np.conj(i)).real + self.ra * np.abs(i) ** 2
        return MachineSteadyState(
            delta=delta, eqp=eqp, eqpp=eqpp, edpp=edpp, Efd=efd, Te=te, i_d=i_d, i_q=i_q
        )


@jitable
def fifth_order_derivatives(
    p: FifthOrderMachineParams,
    omega: float,
    eqp: float,
    eqpp: float,
    edpp: float,
    i_d: float,
    i_q: float,
    efd: float,
    tm_total: float,
    te: float,
) -> tuple[float, float, float, float, float]:
    """Eqs. C.1-C.5 for one machine: ``(dδ, dω, de'_q, de''_q, de''_d)``/dt (rad/s, pu/s).

    ``p`` is the machine's data or its :func:`sim_hil.jit.mirror`; ``tm_total`` includes the
    governor's ``g``; ``i_d``, ``i_q`` come from the network solution, ``efd`` from the
    exciter, ``te`` is the air-gap torque (module docstring).
    """
    delta_dot = p.omega0 * omega
    domega = (tm_total + p.Kd * delta_dot - te) / (2.0 * p.H)
    deqp = (efd - eqp - (p.xd - p.xdp) * i_d) / p.Td0p
    deqpp = (eqp - eqpp - (p.xdp - p.xdpp) * i_d) / p.Td0pp + p.c4_coupling * deqp
    dedpp = ((p.xq - p.xqpp) * i_q - edpp) / p.Tq0pp
    return delta_dot, domega, deqp, deqpp, dedpp

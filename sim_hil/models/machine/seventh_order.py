"""Seventh-order synchronous machine with stator transients (thesis Appendix B.1).

States, in this order: rotor angle δ (rad), speed deviation ω (pu), stator flux linkages
λ_d, λ_q, field flux λ_f, damper fluxes λ_kd, λ_kq (pu).

Conventions
-----------
Per unit on the machine rating, reciprocal (x_ad) base for the rotor windings, time in
seconds, ω0 = 2π·60 rad/s. Generator convention: stator currents positive *out* of the
machine. Complex dq quantities are written ``f = f_d + j f_q`` (q leads d by 90°), so a
synchronous-frame phasor F relates to the rotor frame by ``f = j e^{−jδ} F`` and an
infinite bus of voltage V on the real axis reads ``v_d = V sin δ``, ``v_q = V cos δ``.

Flux linkages (``[λ_d, λ_f, λ_kd] = M_d [−i_d, i_f, i_kd]``, ``[λ_q, λ_kq] = M_q [−i_q, i_kq]``)::

    λ_d  = −x_d i_d + x_md i_f + x_md i_kd        λ_q  = −x_q i_q + x_mq i_kq
    λ_f  = −x_md i_d + x_f i_f + x_md i_kd        λ_kq = −x_mq i_q + x_kq i_kq
    λ_kd = −x_md i_d + x_md i_f + x_kd i_kd

Dynamics (eqs. B.1-B.7 with the ω0 factor that per-unit time in seconds needs, which
gives T'_d0 = x_f/(ω0 r_f) ≈ 4.0 s)::

    dδ/dt    = ω0 ω                                                  (B.1)
    dω/dt    = (T_m + g + K_d dδ/dt − T_e) / (2H)                   (B.2, K_d term as C.2)
    dλ_d/dt  = ω0 (e_d + r_a i_d + (1 + ω) λ_q)                     (B.3)
    dλ_q/dt  = ω0 (e_q + r_a i_q − (1 + ω) λ_d)                     (B.4)
    dλ_f/dt  = ω0 (e_f − r_f i_f),   e_f = (r_f / x_md) E_FD        (B.5)
    dλ_kd/dt = −ω0 r_kd i_kd                                         (B.6)
    dλ_kq/dt = −ω0 r_kq i_kq                                         (B.7)
    T_e      = λ_d i_q − λ_q i_d

``E_FD`` is the exciter output on the non-reciprocal base (E_FD = x_md i_f at steady state,
the open-circuit terminal voltage it would produce); ``I_FD = x_md i_f`` on the same base.
``K_d`` multiplies dδ/dt in rad/s as in eq. C.2; the thesis's K_d = −0.0027 therefore adds a
*positive* damping torque of −K_d ω0 ≈ 1.02 pu torque per pu speed.

At fixed rotor fluxes the stator looks like the subtransient reactances ``x''_d = 1/N_d[0,0]``
and ``x''_q = 1/N_q[0,0]`` (``N = M^{-1}``): :func:`machine_stator_source` returns
the currents and the terms ``h`` of ``di/dt = ω0 (h − e/x'')`` per axis, which is all a network
model needs to solve for the terminal voltage.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np

from firmware_py.errors import ConfigError
from sim_hil.jit import jitable

OMEGA0 = 2.0 * math.pi * 60.0
"""Rated electrical angular frequency, rad/s (60 Hz system)."""

STATE_NAMES: tuple[str, ...] = ("delta", "omega", "lam_d", "lam_q", "lam_f", "lam_kd", "lam_kq")


@dataclass(frozen=True)
class SeventhOrderMachineParams:
    """Machine data of thesis Appendix B.5; reactances and resistances in pu, H in s.

    Attributes
    ----------
    ra, rf, rkd, rkq:
        Stator, field and damper resistances, pu, ``≥ 0`` (rf, rkd, rkq ``> 0``).
    xd, xq:
        Synchronous reactances, pu.
    xmd, xmq:
        Magnetising (mutual) reactances, pu, ``0 < xmd < xd`` and ``0 < xmq < xq``.
    xf, xkd, xkq:
        Self reactances of field and damper windings, pu, each ``>`` its mutual reactance.
    H:
        Inertia constant, s (MW·s/MVA), ``> 0``.
    Kd:
        Damping coefficient on dδ/dt (pu torque per rad/s), eq. C.2. Negative damps.
    omega0:
        Rated angular frequency, rad/s.
    """

    ra: float = 0.007
    H: float = 4.0
    rf: float = 0.00089
    rkd: float = 0.023
    rkq: float = 0.023
    xd: float = 1.24
    xf: float = 1.33
    xkd: float = 1.15
    xmd: float = 1.126
    xq: float = 0.743
    xkq: float = 0.652
    xmq: float = 0.626
    Kd: float = -0.0027
    omega0: float = OMEGA0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value):
                raise ConfigError(f"machine.{f.name}", f"must be finite, got {value!r}")
        for name in ("H", "rf", "rkd", "rkq", "xmd", "xmq", "omega0"):
            if getattr(self, name) <= 0.0:
                raise ConfigError(f"machine.{name}", f"must be > 0, got {getattr(self, name)}")
        if self.ra < 0.0:
            raise ConfigError("machine.ra", f"must be >= 0, got {self.ra}")
        for own, mutual in (
            ("xd", "xmd"),
            ("xf", "xmd"),
            ("xkd", "xmd"),
            ("xq", "xmq"),
            ("xkq", "xmq"),
        ):
            if getattr(self, own) <= getattr(self, mutual):
                raise ConfigError(
                    f"machine.{own}",
                    f"must exceed {mutual} = {getattr(self, mutual)} (positive leakage),"
                    f" got {getattr(self, own)}",
                )

    @property
    def Td0_prime(self) -> float:
        """Open-circuit transient time constant x_f/(ω0 r_f), s."""
        return self.xf / (self.omega0 * self.rf)

    @property
    def xd_prime(self) -> float:
        """Transient reactance x_d − x_md²/x_f, pu."""
        return self.xd - self.xmd**2 / self.xf


THESIS_MACHINE = SeventhOrderMachineParams()
"""Machine data of thesis Appendix B.5."""


class SeventhOrderMachine:
    """Flux-linkage machine of eqs. B.1-B.7 with precomputed inverse inductance matrices.

    Parameters
    ----------
    params:
        Machine data.

    Attributes
    ----------
    Nd, Nq:
        Inverses of the d-axis (3×3) and q-axis (2×2) inductance matrices, as nested tuples.
    xd_pp, xq_pp:
        Subtransient reactances ``1/Nd[0][0]`` and ``1/Nq[0][0]``, pu.
    """

    state_names = STATE_NAMES

    def __init__(self, params: SeventhOrderMachineParams = THESIS_MACHINE) -> None:
        p = params
        self.params = p
        Md = np.array([[p.xd, p.xmd, p.xmd], [p.xmd, p.xf, p.xmd], [p.xmd, p.xmd, p.xkd]])
        Mq = np.array([[p.xq, p.xmq], [p.xmq, p.xkq]])
        Nd = np.linalg.inv(Md)
        Nq = np.linalg.inv(Mq)
        self.Nd: tuple[tuple[float, ...], ...] = tuple(tuple(float(v) for v in r) for r in Nd)
        self.Nq: tuple[tuple[float, ...], ...] = tuple(tuple(float(v) for v in r) for r in Nq)
        self.xd_pp = 1.0 / self.Nd[0][0]
        self.xq_pp = 1.0 / self.Nq[0][0]
        self.ef_per_efd = p.rf / p.xmd
        self.k = MachineKernel(
            self.Nd, self.Nq, self.ef_per_efd, p.ra, p.rf, p.rkd, p.rkq, p.omega0
        )
        """The numbers of the right-hand side, for the module functions (and a compiled kernel)."""

    def currents(
        self, lam_d: float, lam_q: float, lam_f: float, lam_kd: float, lam_kq: float
    ) -> tuple[float, float, float, float, float]:
        """Winding currents ``(i_d, i_q, i_f, i_kd, i_kq)`` in pu from the flux linkages."""
        return machine_currents(self.k, lam_d, lam_q, lam_f, lam_kd, lam_kq)

    def steady_state(
        self, e_d: float, e_q: float, i_d: float, i_q: float
    ) -> tuple[tuple[float, float, float, float, float], float, float]:
        """Flux linkages at synchronous speed for terminal voltage and current in dq (pu).

        The dq frame must already be aligned with the rotor (q axis on ``E + (r_a + jx_q) I``),
        which is what makes the q-axis damper current zero.

        Returns
        -------
        ((λ_d, λ_q, λ_f, λ_kd, λ_kq), E_FD, T_e):
            Fluxes (pu), exciter output E_FD = x_md i_f (pu) and air-gap torque (pu).
        """
        p = self.params
        lam_d = e_q + p.ra * i_q
        lam_q = -(e_d + p.ra * i_d)
        i_f = (lam_d + p.xd * i_d) / p.xmd
        lam_f = -p.xmd * i_d + p.xf * i_f
        lam_kd = -p.xmd * i_d + p.xmd * i_f
        lam_kq = -p.xmq * i_q
        te = lam_d * i_q - lam_q * i_d
        return (lam_d, lam_q, lam_f, lam_kd, lam_kq), p.xmd * i_f, te


class MachineKernel(NamedTuple):
    """What :func:`machine_currents` and the other right-hand-side functions need."""

    Nd: tuple[tuple[float, ...], ...]
    Nq: tuple[tuple[float, ...], ...]
    ef_per_efd: float
    ra: float
    rf: float
    rkd: float
    rkq: float
    omega0: float


@jitable
def machine_currents(
    k: MachineKernel, lam_d: float, lam_q: float, lam_f: float, lam_kd: float, lam_kq: float
) -> tuple[float, float, float, float, float]:
    """Winding currents ``(i_d, i_q, i_f, i_kd, i_kq)`` in pu from the flux linkages."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = k.Nd
    (b00, b01), (b10, b11) = k.Nq
    i_d = -(a00 * lam_d + a01 * lam_f + a02 * lam_kd)
    i_f = a10 * lam_d + a11 * lam_f + a12 * lam_kd
    i_kd = a20 * lam_d + a21 * lam_f + a22 * lam_kd
    i_q = -(b00 * lam_q + b01 * lam_kq)
    i_kq = b10 * lam_q + b11 * lam_kq
    return i_d, i_q, i_f, i_kd, i_kq


@jitable
def machine_stator_source(
    k: MachineKernel,
    omega: float,
    lam_d: float,
    lam_q: float,
    i_d: float,
    i_q: float,
    i_f: float,
    i_kd: float,
    i_kq: float,
    efd: float,
) -> tuple[float, float, float, float, float]:
    """Rotor flux derivatives and the stator's current-derivative source terms.

    Returns
    -------
    (dlam_f, dlam_kd, dlam_kq, h_d, h_q):
        Rotor flux derivatives (pu/s, eqs. B.5-B.7) and ``h`` such that
        ``di_d/dt = ω0 (h_d − e_d/x''_d)`` and ``di_q/dt = ω0 (h_q − e_q/x''_q)``
        for terminal voltage ``e`` (pu).
    """
    w0 = k.omega0
    Nd0 = k.Nd[0]
    Nq0 = k.Nq[0]
    dlam_f = w0 * (k.ef_per_efd * efd - k.rf * i_f)
    dlam_kd = -w0 * k.rkd * i_kd
    dlam_kq = -w0 * k.rkq * i_kq
    sp = 1.0 + omega
    h_d = -Nd0[0] * (k.ra * i_d + sp * lam_q) - (Nd0[1] * dlam_f + Nd0[2] * dlam_kd) / w0
    h_q = -Nq0[0] * (k.ra * i_q - sp * lam_d) - Nq0[1] * dlam_kq / w0
    return dlam_f, dlam_kd, dlam_kq, h_d, h_q


@jitable
def machine_stator_derivatives(
    k: MachineKernel,
    omega: float,
    lam_d: float,
    lam_q: float,
    i_d: float,
    i_q: float,
    e_d: float,
    e_q: float,
) -> tuple[float, float]:
    """``(dλ_d/dt, dλ_q/dt)`` in pu/s for terminal voltage ``(e_d, e_q)`` (eqs. B.3-B.4)."""
    sp = 1.0 + omega
    return (
        k.omega0 * (e_d + k.ra * i_d + sp * lam_q),
        k.omega0 * (e_q + k.ra * i_q - sp * lam_d),
    )

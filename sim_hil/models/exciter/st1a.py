"""IEEE Std 421.5 type ST1A static exciter (thesis Appendix B.2, data of B.5).

Block diagram order (load compensation R_C = X_C = 0, PSS signal at the summing junction)::

    V_C:  T_R dV_C/dt = V_T − V_C                            (transducer; T_R = 0 → V_C = V_T)
    V_ERR = V_REF − V_C − V_F + V_S
    V_I   = clamp(V_ERR, V_IMIN, V_IMAX)
    y_1   = (1 + sT_C)/(1 + sT_B) V_I                          (T_B = 0 → unity)
    y_2   = (1 + sT_C1)/(1 + sT_B1) y_1                        (T_B1 = 0 → unity)
    V_A:  T_A dV_A/dt = K_A y_2 − V_A, non-windup [V_AMIN, V_AMAX]
          (T_A = 0 → V_A = clamp(K_A y_2, V_AMIN, V_AMAX))
    V_5   = V_A − K_LR max(I_FD − I_LR, 0)
    E_FD  = clamp(min(max(V_5, V_UEL), V_OEL), V_T V_RMIN, V_T V_RMAX − K_C I_FD)
    V_F   = sK_F/(1 + sT_F) V_A                               (K_F ≠ 0 needs T_A > 0)

States, in this order: ``v_c``, ``x_ll1``, ``x_ll2``, ``v_a``, ``x_f`` (all pu). A state whose
block is bypassed by the data (T_R = 0, T_B = 0, T_B1 = 0, T_A = 0, K_F = 0) keeps a zero
derivative and is listed by :meth:`ST1A.inactive_states`.

The rate feedback is taken from V_A rather than E_FD: E_FD depends on V_T through the
ceiling, and V_T on E_FD through the field, so feeding back E_FD would be an algebraic loop.
The two agree whenever the ceiling is not active, and the thesis data has K_F = 0 anyway.

The ceiling depends on V_T, which the plant knows only after the network solution, so the
model is split in :meth:`ST1A.regulator` (everything up to V_5), :meth:`ST1A.ceiling` and
:meth:`ST1A.derivatives`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

from firmware_py.errors import ConfigError
from sim_hil.blocks import (
    clamp,
    lead_lag_derivative,
    lead_lag_output,
    nonwindup_lag_derivative,
    washout_derivative,
    washout_output,
)
from sim_hil.jit import jitable, mirror_type

STATE_NAMES: tuple[str, ...] = ("v_c", "x_ll1", "x_ll2", "v_a", "x_f")


@dataclass(frozen=True)
class ST1AParams:
    """ST1A data; defaults are thesis B.5. Voltages pu, time constants s, gains pu/pu.

    Attributes
    ----------
    TR:
        Voltage transducer time constant, s, ``≥ 0``.
    VIMAX, VIMIN:
        Voltage-error limits, pu, ``VIMIN ≤ VIMAX``.
    TC, TB, TC1, TB1:
        Lead-lag time constants, s, ``≥ 0``; ``TB = 0`` requires ``TC = 0`` (same for TB1).
    KA, TA:
        Regulator gain (pu/pu, ``> 0``) and time constant (s, ``≥ 0``).
    VAMAX, VAMIN:
        Regulator output limits, pu, ``VAMIN ≤ VAMAX``.
    VRMAX, VRMIN:
        Exciter ceiling factors (multiplied by V_T), pu, ``VRMIN ≤ VRMAX``.
    KC:
        Rectifier loading factor (commutating reactance), pu, ``≥ 0``.
    KF, TF:
        Rate feedback gain (pu, ``≥ 0``) and time constant (s, ``> 0`` if ``KF > 0``).
    KLR, ILR:
        Field current limiter gain (pu, ``≥ 0``) and pickup (pu).
    VOEL, VUEL:
        Over- and under-excitation limiter signals (constant here), pu, ``VUEL ≤ VOEL``.
    """

    TR: float = 0.04
    VIMAX: float = 9999.0
    VIMIN: float = -9999.0
    TC: float = 1.0
    TB: float = 10.0
    TC1: float = 0.0
    TB1: float = 0.0
    KA: float = 190.0
    TA: float = 0.0
    VAMAX: float = 9999.0
    VAMIN: float = -9999.0
    VRMAX: float = 7.8
    VRMIN: float = -6.7
    KC: float = 0.08
    KF: float = 0.0
    TF: float = 1.0
    KLR: float = 0.0
    ILR: float = 0.0
    VOEL: float = 999.0
    VUEL: float = -999.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value):
                raise ConfigError(f"exciter.{f.name}", f"must be finite, got {value!r}")
        for name in ("TR", "TC", "TB", "TC1", "TB1", "TA", "TF", "KC", "KF", "KLR"):
            if getattr(self, name) < 0.0:
                raise ConfigError(f"exciter.{name}", f"must be >= 0, got {getattr(self, name)}")
        if self.KA <= 0.0:
            raise ConfigError("exciter.KA", f"must be > 0, got {self.KA}")
        for lo, hi in (
            ("VIMIN", "VIMAX"),
            ("VAMIN", "VAMAX"),
            ("VRMIN", "VRMAX"),
            ("VUEL", "VOEL"),
        ):
            if getattr(self, lo) > getattr(self, hi):
                raise ConfigError(
                    f"exciter.{lo}",
                    f"{lo} = {getattr(self, lo)} exceeds {hi} = {getattr(self, hi)}",
                )
        for tc, tb in (("TC", "TB"), ("TC1", "TB1")):
            if getattr(self, tb) == 0.0 and getattr(self, tc) != 0.0:
                raise ConfigError(
                    f"exciter.{tb}",
                    f"{tb} = 0 makes the lead-lag unity gain, so {tc} must be 0 too,"
                    f" got {tc} = {getattr(self, tc)}",
                )
        if self.KF > 0.0 and self.TF == 0.0:
            raise ConfigError("exciter.TF", "must be > 0 when KF > 0")
        if self.KF > 0.0 and self.TA == 0.0:
            raise ConfigError(
                "exciter.KF", "rate feedback with TA = 0 is an algebraic loop; set TA > 0"
            )


THESIS_ST1A = ST1AParams()
"""ST1A data of thesis B.5."""

ST1AParamsMirror = mirror_type(ST1AParams, __name__)
"""ST1AParams as a named tuple of floats, for a compiled kernel (:func:`sim_hil.jit.mirror`)."""


class ST1A:
    """ST1A exciter on float states (see module docstring for the block diagram)."""

    state_names = STATE_NAMES

    def __init__(self, params: ST1AParams = THESIS_ST1A) -> None:
        self.params = params

    def inactive_states(self) -> tuple[str, ...]:
        """Names of states whose block the data bypasses (their derivative is always 0)."""
        p = self.params
        flags = (p.TR == 0.0, p.TB == 0.0, p.TB1 == 0.0, p.TA == 0.0, p.KF == 0.0)
        return tuple(n for n, off in zip(STATE_NAMES, flags, strict=True) if off)

    def regulator(
        self, x: Sequence[float], vt: float, vref: float, vs: float, ifd: float
    ) -> tuple[float, float, float, float, float]:
        """Regulator chain up to the ceiling.

        Parameters
        ----------
        x:
            The five exciter states (pu).
        vt:
            Terminal voltage magnitude, pu (used only when ``T_R = 0``).
        vref, vs:
            Voltage reference and supplementary (PSS) signal, pu.
        ifd:
            Field current on the exciter base, pu.

        Returns
        -------
        (v5, v_i, y1, y2, va):
            Signal before the V_T-dependent ceiling, the inputs of the two lead-lags and of
            the regulator lag, and V_A (input of the rate feedback), for :meth:`derivatives`.
        """
        return st1a_regulator(self.params, x, vt, vref, vs, ifd)

    def ceiling(self, v5: float, vt: float, ifd: float) -> float:
        """``E_FD = clamp(V_5, V_T V_RMIN, V_T V_RMAX − K_C I_FD)``, pu."""
        return st1a_ceiling(self.params, v5, vt, ifd)

    def derivatives(
        self, x: Sequence[float], vt: float, v_i: float, y1: float, y2: float, va: float
    ) -> tuple[float, float, float, float, float]:
        """State derivatives (pu/s) in state order, from :meth:`regulator`'s signals."""
        return st1a_derivatives(self.params, x, vt, v_i, y1, y2, va)

    def steady_state(self, efd: float, ifd: float, vt: float) -> tuple[list[float], float]:
        """States and V_REF (pu) that hold ``E_FD = efd`` with V_S = 0 and all derivatives 0.

        Raises
        ------
        ConfigError
            If ``efd`` lies outside the ceiling at this V_T and I_FD, or a limit would clip
            the steady-state signals (naming the limiting field).
        """
        p = self.params
        lo, hi = vt * p.VRMIN, vt * p.VRMAX - p.KC * ifd
        if not (lo <= efd <= hi):
            raise ConfigError(
                "exciter.VRMAX" if efd > hi else "exciter.VRMIN",
                f"the operating point needs E_FD = {efd:.4f} pu, outside the ceiling"
                f" [{lo:.4f}, {hi:.4f}] pu at V_T = {vt:.4f}, I_FD = {ifd:.4f}",
            )
        if not (p.VUEL <= efd <= p.VOEL):
            raise ConfigError("exciter.VOEL", f"E_FD = {efd:.4f} pu is outside [VUEL, VOEL]")
        va = efd + (p.KLR * max(ifd - p.ILR, 0.0) if p.KLR > 0.0 else 0.0)
        if not (p.VAMIN <= va <= p.VAMAX):
            raise ConfigError("exciter.VAMAX", f"V_A = {va:.4f} pu is outside [VAMIN, VAMAX]")
        y = va / p.KA
        if not (p.VIMIN <= y <= p.VIMAX):
            raise ConfigError("exciter.VIMAX", f"V_I = {y:.6f} pu is outside [VIMIN, VIMAX]")
        vref = vt + y
        # rate-feedback state tracks V_A so V_F = 0
        return [vt, y, y, va, va], vref


@jitable
def st1a_regulator(
    p: ST1AParams, x: Sequence[float], vt: float, vref: float, vs: float, ifd: float
) -> tuple[float, float, float, float, float]:
    """:meth:`ST1A.regulator` on data ``p`` (the dataclass, or its :func:`~sim_hil.jit.mirror`)."""
    vc = x[0] if p.TR > 0.0 else vt
    if p.TA > 0.0:
        va = clamp(x[3], p.VAMIN, p.VAMAX)
        vf = (p.KF / p.TF) * washout_output(x[4], va) if p.KF > 0.0 else 0.0
        v_i = clamp(vref - vc - vf + vs, p.VIMIN, p.VIMAX)
        y1 = lead_lag_output(x[1], v_i, p.TC, p.TB)
        y2 = lead_lag_output(x[2], y1, p.TC1, p.TB1)
    else:
        v_i = clamp(vref - vc + vs, p.VIMIN, p.VIMAX)
        y1 = lead_lag_output(x[1], v_i, p.TC, p.TB)
        y2 = lead_lag_output(x[2], y1, p.TC1, p.TB1)
        va = clamp(p.KA * y2, p.VAMIN, p.VAMAX)
    v5 = va - p.KLR * max(ifd - p.ILR, 0.0) if p.KLR > 0.0 else va
    return clamp(v5, p.VUEL, p.VOEL), v_i, y1, y2, va


@jitable
def st1a_ceiling(p: ST1AParams, v5: float, vt: float, ifd: float) -> float:
    """:meth:`ST1A.ceiling` on data ``p``."""
    return clamp(v5, vt * p.VRMIN, vt * p.VRMAX - p.KC * ifd)


@jitable
def st1a_derivatives(
    p: ST1AParams, x: Sequence[float], vt: float, v_i: float, y1: float, y2: float, va: float
) -> tuple[float, float, float, float, float]:
    """:meth:`ST1A.derivatives` on data ``p``."""
    d_vc = (vt - x[0]) / p.TR if p.TR > 0.0 else 0.0
    d_ll1 = lead_lag_derivative(x[1], v_i, p.TB) if p.TB > 0.0 else 0.0
    d_ll2 = lead_lag_derivative(x[2], y1, p.TB1) if p.TB1 > 0.0 else 0.0
    d_va = nonwindup_lag_derivative(x[3], y2, p.KA, p.TA, p.VAMIN, p.VAMAX) if p.TA > 0.0 else 0.0
    d_xf = washout_derivative(x[4], va, p.TF) if p.KF > 0.0 else 0.0
    return d_vc, d_ll1, d_ll2, d_va, d_xf

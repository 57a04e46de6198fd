"""IEEE Std 421.5 type PSS1A stabilizer, continuous time (thesis Appendix B.4, data of B.5).

Block diagram order::

    V_SI → 1/(1 + sT6) → K_S → sT5/(1 + sT5) → 1/(1 + A1 s + A2 s²)
         → (1 + sT1)/(1 + sT2) → (1 + sT3)/(1 + sT4) → clamp(V_STMIN, V_STMAX) → V_S

States, in this order (all pu of the input unit times the gain where it applies)::

    x6   T6 dx6/dt = V_SI − x6                           (T6 = 0 → x6 = V_SI, inactive)
    xw   T5 dxw/dt = K_S x6 − xw,  w = K_S x6 − xw       (washout output w)
    xa1, xa2                                              (A-filter, z = xa1)
         A2 > 0:  dxa1/dt = xa2,  A2 dxa2/dt = w − xa1 − A1 xa2
         A2 = 0, A1 > 0:  A1 dxa1/dt = w − xa1            (xa2 inactive)
         A1 = A2 = 0:  z = w                              (both inactive)
    xl1  T2 dxl1/dt = z − xl1,  y1 = xl1 + (T1/T2)(z − xl1)
    xl2  T4 dxl2/dt = y1 − xl2, y2 = xl2 + (T3/T4)(y1 − xl2)
    V_S = clamp(y2, V_STMIN, V_STMAX)

At steady state with a constant input every state downstream of the washout is zero and
V_S = 0; :meth:`PSS1A.steady_state` gives the states for a constant input V_SI0.

What V_SI is, and so the unit and sign of K_S, is the plant's choice
(:class:`sim_hil.models.smib.PssInput`): on the linearised single-machine plant the thesis
data damps the electromechanical mode with a speed input dδ/dt (rad/s) and K_S = +0.02, and
does nothing useful with a ΔP_e input of either sign (``tests/sim_hil/test_smib_modes.py``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

from firmware_py.errors import ConfigError
from sim_hil.blocks import (
    clamp,
    lag_derivative,
    lead_lag_derivative,
    lead_lag_output,
    washout_derivative,
    washout_output,
)
from sim_hil.jit import jitable, mirror_type

STATE_NAMES: tuple[str, ...] = ("x6", "xw", "xa1", "xa2", "xl1", "xl2")


@dataclass(frozen=True)
class PSS1AParams:
    """PSS1A data; defaults are thesis B.5 (single machine, input ΔP).

    Attributes
    ----------
    KS:
        Stabilizer gain, pu output per pu input (sign matters, see module docstring).
    T1, T2, T3, T4:
        Lead-lag time constants, s, ``≥ 0``; ``T2 = 0`` requires ``T1 = 0`` (same T4/T3).
    T5:
        Washout time constant, s, ``> 0``.
    T6:
        Input transducer time constant, s, ``≥ 0``.
    A1, A2:
        Filter coefficients of ``1/(1 + A1 s + A2 s²)``, s and s², ``≥ 0``.
    VSTMAX, VSTMIN:
        Output limits, pu, ``VSTMIN ≤ VSTMAX``.
    """

    KS: float = 0.02
    T1: float = 0.1
    T2: float = 0.01
    T3: float = 0.1
    T4: float = 0.01
    T5: float = 2.85
    T6: float = 0.005
    A1: float = 0.0
    A2: float = 0.0
    VSTMAX: float = 0.1
    VSTMIN: float = -0.1

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value):
                raise ConfigError(f"pss.{f.name}", f"must be finite, got {value!r}")
        for name in ("T1", "T2", "T3", "T4", "T6", "A1", "A2"):
            if getattr(self, name) < 0.0:
                raise ConfigError(f"pss.{name}", f"must be >= 0, got {getattr(self, name)}")
        if self.T5 <= 0.0:
            raise ConfigError("pss.T5", f"washout time constant must be > 0, got {self.T5}")
        for num, den in (("T1", "T2"), ("T3", "T4")):
            if getattr(self, den) == 0.0 and getattr(self, num) != 0.0:
                raise ConfigError(
                    f"pss.{den}",
                    f"{den} = 0 makes the lead-lag unity gain, so {num} must be 0 too,"
                    f" got {num} = {getattr(self, num)}",
                )
        if self.VSTMIN > self.VSTMAX:
            raise ConfigError(
                "pss.VSTMIN", f"VSTMIN = {self.VSTMIN} exceeds VSTMAX = {self.VSTMAX}"
            )


THESIS_PSS1A = PSS1AParams()
"""PSS1A data of thesis B.5."""

PSS1AParamsMirror = mirror_type(PSS1AParams, __name__)
"""PSS1AParams as a named tuple of floats, for a compiled kernel (:func:`sim_hil.jit.mirror`)."""


class PSS1A:
    """PSS1A on float states (see module docstring for the state equations)."""

    state_names = STATE_NAMES

    def __init__(self, params: PSS1AParams = THESIS_PSS1A) -> None:
        self.params = params

    def inactive_states(self) -> tuple[str, ...]:
        """Names of states whose block the data bypasses (their derivative is always 0)."""
        p = self.params
        flags = (
            p.T6 == 0.0,
            False,
            p.A1 == 0.0 and p.A2 == 0.0,
            p.A2 == 0.0,
            p.T2 == 0.0,
            p.T4 == 0.0,
        )
        return tuple(n for n, off in zip(STATE_NAMES, flags, strict=True) if off)

    def signals(self, x: Sequence[float], u6: float) -> tuple[float, float, float, float]:
        """Output and internal signals ``(V_S, w, z, y1)`` (pu) for transducer output ``u6``.

        ``u6`` is the state ``x6`` when ``T6 > 0`` (then V_S depends on the states only,
        which lets a plant compute V_S before it knows the present input) and ``V_SI``
        when ``T6 = 0``.
        """
        return pss1a_signals(self.params, x, u6)

    def derivatives(
        self, x: Sequence[float], vsi: float, u6: float, w: float, z: float, y1: float
    ) -> tuple[float, float, float, float, float, float]:
        """The six state derivatives (pu/s) from the input and :meth:`signals`' values."""
        return pss1a_derivatives(self.params, x, vsi, u6, w, z, y1)

    def evaluate(
        self, x: Sequence[float], vsi: float
    ) -> tuple[float, tuple[float, float, float, float, float, float]]:
        """Output ``V_S`` (pu) and the six state derivatives (pu/s) for input ``vsi`` (pu)."""
        u6 = x[0] if self.params.T6 > 0.0 else vsi
        vs, w, z, y1 = self.signals(x, u6)
        return vs, self.derivatives(x, vsi, u6, w, z, y1)

    def steady_state(self, vsi0: float) -> list[float]:
        """States (pu) with all derivatives zero and V_S = 0 for a constant input ``vsi0``."""
        return [vsi0, self.params.KS * vsi0, 0.0, 0.0, 0.0, 0.0]


@jitable
def pss1a_signals(
    p: PSS1AParams, x: Sequence[float], u6: float
) -> tuple[float, float, float, float]:
    """:meth:`PSS1A.signals` on data ``p`` (the dataclass or its mirror)."""
    uw = p.KS * u6
    w = washout_output(x[1], uw)
    z = x[2] if (p.A2 > 0.0 or p.A1 > 0.0) else w
    y1 = lead_lag_output(x[4], z, p.T1, p.T2)
    y2 = lead_lag_output(x[5], y1, p.T3, p.T4)
    return clamp(y2, p.VSTMIN, p.VSTMAX), w, z, y1


@jitable
def pss1a_derivatives(
    p: PSS1AParams, x: Sequence[float], vsi: float, u6: float, w: float, z: float, y1: float
) -> tuple[float, float, float, float, float, float]:
    """:meth:`PSS1A.derivatives` on data ``p``."""
    d6 = lag_derivative(x[0], vsi, 1.0, p.T6) if p.T6 > 0.0 else 0.0
    dw = washout_derivative(x[1], p.KS * u6, p.T5)
    if p.A2 > 0.0:
        da1 = x[3]
        da2 = (w - x[2] - p.A1 * x[3]) / p.A2
    elif p.A1 > 0.0:
        da1 = lag_derivative(x[2], w, 1.0, p.A1)
        da2 = 0.0
    else:
        da1, da2 = 0.0, 0.0
    dl1 = lead_lag_derivative(x[4], z, p.T2) if p.T2 > 0.0 else 0.0
    dl2 = lead_lag_derivative(x[5], y1, p.T4) if p.T4 > 0.0 else 0.0
    return d6, dw, da1, da2, dl1, dl2

"""IEEE Std 421.5-2016 type PSS2B dual-input stabilizer, continuous time.

The industry's default stabiliser: speed and electrical power combined into an *equivalent
speed* from the integral of accelerating power, so that a change of mechanical power (a
torque step, a governor moving) produces almost no output while the rotor's oscillation
does. Block diagram order (inputs are deviations from the operating point)::

    input 1:  V_SI1 = Δω (pu) → clamp(VSI1MIN, VSI1MAX) → sTW1/(1 + sTW1) → sTW2/(1 + sTW2)
              → 1/(1 + sT6)                                                   = A
    input 2:  V_SI2 = ΔP_e (pu, the machine's base of H) → clamp(VSI2MIN, VSI2MAX)
              → sTW3/(1 + sTW3) → sTW4/(1 + sTW4) → KS2/(1 + sT7)               = B
    C = A + KS3·B
    ramp-tracking filter: R = [(1 + sT8)/(1 + sT9)^M]^N · C
    V_ST = clamp( (1 + sT1)/(1 + sT2) · (1 + sT3)/(1 + sT4) · (1 + sT10)/(1 + sT11)
                  · KS1·(R − B),  VSTMIN, VSTMAX )

With ``KS2 = T7/(2H)`` and ``KS3 = 1``, B ≈ ∫ΔP_e dt/(2H) over the band where T7 and the
washouts act like an integrator, and C ≈ ∫ΔP_m dt/(2H): the mechanical power, which moves
slowly, so the ramp-tracking filter (unit gain at DC, zero steady-state error to a ramp when
T8 = M·T9) passes it while cutting its torsional and noise content; R − B is then the
equivalent speed ∫(ΔP_m − ΔP_e) dt/(2H). (Same structure in OpenIPSL ``PSS2A/PSS2B``,
Dynawo ``BasePss2``, PowerGrids ``IEEE_PSS2A``; this project's plants have no torsional
modes, so the filter's job here is the mechanical-power rejection only.)

States, in this order (:data:`STATE_NAMES`; 19 in all, a bypassed block's state keeps a
zero derivative and is listed by :meth:`PSS2B.inactive_states`)::

    w1, w2   washout states of input 1   (TW2 = 0: bypassed)
    x6       lag T6                       (T6 = 0: bypassed, A = the washout output)
    w3, w4   washout states of input 2   (TW4 = 0: bypassed)
    x7       lag KS2/(1 + sT7)            (T7 > 0 always: it keeps V_ST free of ΔP_e's
                                           feed-through, which would be an algebraic loop)
    r1..r10  the ramp-tracking filter, M·N ≤ 10 blocks: per stage a lead-lag (T8, T9) and
             M − 1 lags (T9); M = 0 or T9 = 0: the filter is bypassed (R = C)
    l1, l2, l3  the lead-lags T1/T2, T3/T4, T10/T11 (lag time 0: bypassed)

Every block is a :mod:`sim_hil.blocks` block (washout, lag, lead-lag, clamp). At steady state
with constant inputs every state is zero and V_ST = 0 (the inputs are deviations).

V_ST depends on the states and on Δω only (a plant state), not on ΔP_e, so a plant computes
it before its network solution (:func:`pss2b_output`) and the derivatives of the power branch
after it (:func:`pss2b_power_derivatives`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any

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

RAMP_MAX = 10
"""Most blocks of the ramp-tracking filter (M·N)."""

STATE_NAMES: tuple[str, ...] = (
    "w1",
    "w2",
    "x6",
    "w3",
    "w4",
    "x7",
    *(f"r{k + 1}" for k in range(RAMP_MAX)),
    "l1",
    "l2",
    "l3",
)
N_STATES = len(STATE_NAMES)


@dataclass(frozen=True)
class PSS2BParams:
    """PSS2B data (IEEE 421.5 symbols). Time constants s, gains pu/pu, limits pu.

    Defaults are typical manufacturer settings for the filters (TW1 = TW2 = TW3 = T7 = 10 s,
    TW4 = 0, T8 = 0.5 s, T9 = 0.1 s, M = 5, N = 1: the ramp-tracking filter of a hydro or
    steam unit without torsional concerns); the gain and lead-lags are placeholders that
    :mod:`sim_hil.models.pss.tuning` sets for a plant, and ``KS2 = T7/(2H)`` belongs to the
    machine (the default is for H = 4 s, the single machine of thesis Appendix B).

    Attributes
    ----------
    TW1, TW2, TW3, TW4:
        Washout time constants, s; TW1, TW3 ``> 0``, TW2, TW4 ``≥ 0`` (0: bypassed).
    T6:
        Speed transducer lag, s, ``≥ 0`` (0: bypassed).
    T7:
        Power integrator lag, s, ``> 0``.
    KS2:
        Gain of the power branch, ``T7/(2H)`` for the integral of accelerating power, pu·s
        per pu of power (> 0).
    KS3:
        Gain of the power branch into the ramp-tracking filter (1 for an equivalent speed).
    T8, T9:
        Ramp-tracking filter lead and lag, s, ``≥ 0``; T9 = 0 bypasses the filter.
    M, N:
        Ramp-tracking filter orders, integers ``≥ 0`` with ``M·N ≤ 10``; M = 0 or N = 0
        bypasses the filter.
    KS1:
        Stabiliser gain, pu output per pu speed.
    T1, T2, T3, T4, T10, T11:
        Lead-lag time constants, s, ``≥ 0``; a lag of 0 needs its lead to be 0 (unity).
    VSI1MAX, VSI1MIN, VSI2MAX, VSI2MIN:
        Input limits on Δω and ΔP_e, pu.
    VSTMAX, VSTMIN:
        Output limits, pu.
    """

    TW1: float = 10.0
    TW2: float = 10.0
    T6: float = 0.0
    TW3: float = 10.0
    TW4: float = 0.0
    T7: float = 10.0
    KS2: float = 10.0 / 8.0
    KS3: float = 1.0
    T8: float = 0.5
    T9: float = 0.1
    M: int = 5
    N: int = 1
    KS1: float = 10.0
    T1: float = 0.15
    T2: float = 0.025
    T3: float = 0.15
    T4: float = 0.025
    T10: float = 0.0
    T11: float = 0.0
    VSI1MAX: float = 0.1
    VSI1MIN: float = -0.1
    VSI2MAX: float = 2.0
    VSI2MIN: float = -2.0
    VSTMAX: float = 0.1
    VSTMIN: float = -0.1

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("M", "N"):
                if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                    raise ConfigError(f"pss2b.{f.name}", f"must be an integer >= 0, got {value!r}")
                continue
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ConfigError(f"pss2b.{f.name}", f"must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ConfigError(f"pss2b.{f.name}", f"must be finite, got {value!r}")
        if self.M * self.N > RAMP_MAX:
            raise ConfigError(
                "pss2b.M", f"M·N = {self.M * self.N} exceeds the {RAMP_MAX} blocks modelled"
            )
        for name in ("TW1", "TW3", "T7"):
            if getattr(self, name) <= 0.0:
                raise ConfigError(f"pss2b.{name}", f"must be > 0, got {getattr(self, name)}")
        for name in ("TW2", "TW4", "T6", "T8", "T9", "T1", "T2", "T3", "T4", "T10", "T11"):
            if getattr(self, name) < 0.0:
                raise ConfigError(f"pss2b.{name}", f"must be >= 0, got {getattr(self, name)}")
        for num, den in (("T1", "T2"), ("T3", "T4"), ("T10", "T11")):
            if getattr(self, den) == 0.0 and getattr(self, num) != 0.0:
                raise ConfigError(
                    f"pss2b.{den}",
                    f"{den} = 0 makes the lead-lag unity gain, so {num} must be 0 too,"
                    f" got {num} = {getattr(self, num)}",
                )
        for hi, lo in (("VSI1MAX", "VSI1MIN"), ("VSI2MAX", "VSI2MIN"), ("VSTMAX", "VSTMIN")):
            if getattr(self, lo) > getattr(self, hi):
                raise ConfigError(
                    f"pss2b.{lo}", f"{lo} = {getattr(self, lo)} exceeds {hi} = {getattr(self, hi)}"
                )

    @property
    def ramp_blocks(self) -> int:
        """Blocks of the ramp-tracking filter in use (0: bypassed)."""
        return self.M * self.N if self.T9 > 0.0 else 0


PSS2BParamsMirror = mirror_type(PSS2BParams, __name__)
"""PSS2BParams as a named tuple of floats, for a compiled kernel (:func:`sim_hil.jit.mirror`)."""


def for_machine(params: PSS2BParams, H: float) -> PSS2BParams:
    """``params`` with ``KS2 = T7/(2H)`` for a machine of inertia constant ``H`` (s, on the
    base of its power signal)."""
    from dataclasses import replace

    if not (math.isfinite(H) and H > 0.0):
        raise ConfigError("pss2b.H", f"inertia constant must be finite and > 0, got {H}")
    return replace(params, KS2=params.T7 / (2.0 * H))


class PSS2B:
    """PSS2B on float states (see the module docstring for the block diagram)."""

    state_names = STATE_NAMES

    def __init__(self, params: PSS2BParams) -> None:
        self.params = params

    def inactive_states(self) -> tuple[str, ...]:
        """Names of states whose block the data bypasses (their derivative is always 0)."""
        p = self.params
        off = {
            "w2": p.TW2 == 0.0,
            "x6": p.T6 == 0.0,
            "w4": p.TW4 == 0.0,
            "l1": p.T2 == 0.0,
            "l2": p.T4 == 0.0,
            "l3": p.T11 == 0.0,
        }
        for k in range(RAMP_MAX):
            off[f"r{k + 1}"] = k >= p.ramp_blocks
        return tuple(n for n in STATE_NAMES if off.get(n, False))

    def evaluate(self, x: Sequence[float], vsi1: float, vsi2: float) -> tuple[float, list[float]]:
        """Output V_ST (pu) and the 19 state derivatives (pu/s) for inputs Δω, ΔP_e (pu)."""
        dx = [0.0] * N_STATES
        vs = pss2b_output(self.params, x, 0, vsi1, dx)
        pss2b_power_derivatives(self.params, x, 0, vsi2, dx)
        return vs, dx

    def steady_state(self) -> list[float]:
        """States at rest (every input deviation zero): all zero, V_ST = 0."""
        return [0.0] * N_STATES


@jitable
def pss2b_output(p: Any, x: Any, o: int, vsi1: float, dx: Any) -> float:
    """V_ST (pu) of the PSS2B whose 19 states start at ``x[o]``, for speed input ``vsi1``.

    Also writes the derivatives of every state except the power branch's (w3, w4, x7: see
    :func:`pss2b_power_derivatives`) into ``dx[o:o + 19]``. ``p`` is :class:`PSS2BParams`
    or its mirror.
    """
    # input 1: limiter, two washouts, lag T6
    u = clamp(vsi1, p.VSI1MIN, p.VSI1MAX)
    y = washout_output(x[o], u)
    dx[o] = washout_derivative(x[o], u, p.TW1)
    if p.TW2 > 0.0:
        dx[o + 1] = washout_derivative(x[o + 1], y, p.TW2)
        y = washout_output(x[o + 1], y)
    else:
        dx[o + 1] = 0.0
    if p.T6 > 0.0:
        dx[o + 2] = lag_derivative(x[o + 2], y, 1.0, p.T6)
        a = x[o + 2]
    else:
        dx[o + 2] = 0.0
        a = y
    b = x[o + 5]  # the power branch's lag output
    c = a + p.KS3 * b
    # ramp-tracking filter: per stage a lead-lag (T8, T9) then M - 1 lags (T9)
    m = int(p.M)
    nb = int(p.M * p.N) if p.T9 > 0.0 else 0
    r = c
    for k in range(RAMP_MAX):
        i = o + 6 + k
        if k < nb:
            if k % m == 0:
                dx[i] = lead_lag_derivative(x[i], r, p.T9)
                r = lead_lag_output(x[i], r, p.T8, p.T9)
            else:
                dx[i] = lag_derivative(x[i], r, 1.0, p.T9)
                r = x[i]
        else:
            dx[i] = 0.0
    # gain and the three lead-lags
    z = p.KS1 * (r - b)
    i = o + 6 + RAMP_MAX
    if p.T2 > 0.0:
        dx[i] = lead_lag_derivative(x[i], z, p.T2)
    else:
        dx[i] = 0.0
    z = lead_lag_output(x[i], z, p.T1, p.T2)
    if p.T4 > 0.0:
        dx[i + 1] = lead_lag_derivative(x[i + 1], z, p.T4)
    else:
        dx[i + 1] = 0.0
    z = lead_lag_output(x[i + 1], z, p.T3, p.T4)
    if p.T11 > 0.0:
        dx[i + 2] = lead_lag_derivative(x[i + 2], z, p.T11)
    else:
        dx[i + 2] = 0.0
    z = lead_lag_output(x[i + 2], z, p.T10, p.T11)
    return clamp(z, p.VSTMIN, p.VSTMAX)


@jitable
def pss2b_power_derivatives(p: Any, x: Any, o: int, vsi2: float, dx: Any) -> None:
    """Derivatives of the power branch (w3, w4, x7) for power input ``vsi2`` (ΔP_e, pu),
    into ``dx[o + 3:o + 6]``."""
    u = clamp(vsi2, p.VSI2MIN, p.VSI2MAX)
    y = washout_output(x[o + 3], u)
    dx[o + 3] = washout_derivative(x[o + 3], u, p.TW3)
    if p.TW4 > 0.0:
        dx[o + 4] = washout_derivative(x[o + 4], y, p.TW4)
        y = washout_output(x[o + 4], y)
    else:
        dx[o + 4] = 0.0
    dx[o + 5] = lag_derivative(x[o + 5], y, p.KS2, p.T7)


__all__ = [
    "N_STATES",
    "PSS2B",
    "RAMP_MAX",
    "STATE_NAMES",
    "PSS2BParams",
    "PSS2BParamsMirror",
    "for_machine",
    "pss2b_output",
    "pss2b_power_derivatives",
]

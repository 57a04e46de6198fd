"""Continuous-time control blocks shared by the plant models (lag, lead-lag, washout, limiter).

Each block is a pair of plain functions rather than an object: a *derivative* function
``dx/dt = f(x, u)`` and, where the block has direct feed-through, an *output* function
``y = g(x, u)``. A plant model keeps every block state in one flat state vector and calls
these functions inside its derivative routine, so there is no per-block object, attribute
lookup or allocation in the integrator's hot path.

The linear blocks (:func:`lag_derivative`, :func:`lead_lag_derivative`,
:func:`lead_lag_output`, :func:`washout_derivative`, :func:`washout_output`) use arithmetic
only, so the same function evaluates one block on Python floats (fastest for a single
machine) or many blocks at once on NumPy arrays (one element per machine). The nonlinear
blocks have a scalar form (:func:`clamp`, :func:`nonwindup_lag_derivative`) and an array
form (:func:`clamp_array`, :func:`nonwindup_lag_derivative_array`).

Time constants are in seconds and must be positive where a block divides by them; the
parameter dataclasses of the models validate that once, so these functions do not check.

Notes
-----
Block forms follow IEEE Std 421.5 (lag, lead-lag, washout, non-windup limits), as also used
by ANDES and OpenIPSL. The non-windup lag is the standard's "non-windup limit": the state
is held at a limit while the derivative points outward and leaves it as soon as the input
reverses, with no reset delay.

The scalar functions are marked :func:`sim_hil.jit.jitable`: a compiled plant kernel
compiles them from this source (interpreted, the mark changes nothing).
"""

from __future__ import annotations

import math
from typing import Any, TypeVar

import numpy as np
import numpy.typing as npt

from sim_hil.jit import jitable

FloatArray = npt.NDArray[np.float64]
Signal = TypeVar("Signal", float, FloatArray)
"""A block signal: one float, or a float array with one element per block instance."""

__all__ = [
    "FloatArray",
    "Signal",
    "clamp",
    "clamp_array",
    "lag_derivative",
    "lead_lag_derivative",
    "lead_lag_output",
    "nonwindup_lag_derivative",
    "nonwindup_lag_derivative_array",
    "washout_derivative",
    "washout_output",
]


@jitable
def lag_derivative(x: Signal, u: Signal, K: float, T: float) -> Signal:
    """First-order lag ``K / (1 + sT)``: state derivative.

    Parameters
    ----------
    x:
        State, which is also the output ``y = x`` (unit of ``K·u``).
    u:
        Input.
    K:
        Gain (output unit per input unit).
    T:
        Time constant in s, ``T > 0``.

    Returns
    -------
    dx/dt, per second.

    Notes
    -----
    ``T dx/dt = K u − x``, ``y = x``. Step response from rest: ``y(t) = K(1 − e^{−t/T})``.
    """
    return (K * u - x) / T


@jitable
def lead_lag_derivative(x: Signal, u: Signal, TB: float) -> Signal:
    """Lead-lag ``(1 + sT_C) / (1 + sT_B)``: state derivative.

    Parameters
    ----------
    x:
        State (unit of ``u``).
    u:
        Input.
    TB:
        Denominator (lag) time constant in s, ``TB > 0``. A model whose ``T_B = 0`` treats
        the block as unity gain and never calls this.

    Notes
    -----
    ``T_B dx/dt = u − x``; output ``y = x + (T_C/T_B)(u − x)`` (:func:`lead_lag_output`).
    At steady state ``x = u = y``. Step response from rest:
    ``y(t) = 1 − (1 − T_C/T_B) e^{−t/T_B}``.
    """
    return (u - x) / TB


@jitable
def lead_lag_output(x: Signal, u: Signal, TC: float, TB: float) -> Signal:
    """Lead-lag ``(1 + sT_C) / (1 + sT_B)``: output ``y = x + (T_C/T_B)(u − x)``.

    ``T_B = 0`` means unity gain (``y = u``); the parameter validation of every model
    rejects ``T_B = 0`` with ``T_C ≠ 0``.
    """
    if TB == 0.0:
        return u
    return x + (TC / TB) * (u - x)


@jitable
def washout_derivative(x: Signal, u: Signal, T: float) -> Signal:
    """Washout ``sT / (1 + sT)``: state derivative.

    Parameters
    ----------
    x:
        State: a low-pass copy of the input (unit of ``u``).
    u:
        Input (for ``K·sT/(1 + sT)`` pass ``K·u``).
    T:
        Time constant in s, ``T > 0``.

    Notes
    -----
    ``T dx/dt = u − x``; output ``y = u − x`` (:func:`washout_output`). Step response from
    rest: ``y(t) = e^{−t/T}``. At steady state ``x = u`` and ``y = 0``. The rate feedback
    ``sK/(1 + sT)`` is this block with input ``(K/T)·u``.
    """
    return (u - x) / T


@jitable
def washout_output(x: Signal, u: Signal) -> Signal:
    """Washout ``sT / (1 + sT)``: output ``y = u − x``."""
    return u - x


@jitable
def clamp(u: float, lo: float, hi: float) -> float:
    """Static limiter: ``y = min(max(u, lo), hi)`` for ``lo ≤ hi`` (floats)."""
    if u < lo:
        return lo
    if u > hi:
        return hi
    return u


def clamp_array(u: FloatArray, lo: FloatArray | float, hi: FloatArray | float) -> FloatArray:
    """Static limiter on arrays: element-wise ``min(max(u, lo), hi)``, shape of ``u``."""
    return np.minimum(np.maximum(u, lo), hi)


@jitable
def nonwindup_lag_derivative(x: float, u: float, K: float, T: float, lo: float, hi: float) -> float:
    """First-order lag ``K / (1 + sT)`` with non-windup limits ``[lo, hi]``: derivative.

    Parameters
    ----------
    x:
        State; the block output is ``clamp(x, lo, hi)``.
    u:
        Input.
    K, T:
        Gain and time constant (s, ``T > 0``).
    lo, hi:
        Output limits, ``lo ≤ hi``.

    Notes
    -----
    ``f = (K u − x)/T``; ``dx/dt = 0`` if (``x ≥ hi`` and ``f > 0``) or (``x ≤ lo`` and
    ``f < 0``), else ``f``. Unlike a lag followed by a limiter, the state never winds up
    beyond the limit, so it leaves the limit as soon as ``K u`` comes back inside.
    A fixed-step integrator can overshoot a limit by one step; the output clamp hides that.
    """
    f = (K * u - x) / T
    if (x >= hi and f > 0.0) or (x <= lo and f < 0.0):
        return 0.0
    return f


def nonwindup_lag_derivative_array(
    x: FloatArray,
    u: FloatArray,
    K: FloatArray | float,
    T: FloatArray | float,
    lo: FloatArray | float,
    hi: FloatArray | float,
) -> FloatArray:
    """Array form of :func:`nonwindup_lag_derivative`: one element per block, shape of ``x``."""
    f = (K * u - x) / T
    held = ((x >= hi) & (f > 0.0)) | ((x <= lo) & (f < 0.0))
    return np.where(held, 0.0, f)


@jitable
def rk4_stage(xt: Any, x: Any, c: float, k: Any) -> None:
    """``xt = x + c k`` element by element: a classical RK4 stage's state (lists or arrays)."""
    for i in range(len(x)):
        xt[i] = x[i] + c * k[i]


@jitable
def rk4_combine(x: Any, k1: Any, k2: Any, k3: Any, k4: Any, h6: float) -> bool:
    """``x += h6 (k1 + 2 k2 + 2 k3 + k4)`` in place (``h6 = h/6``); False if a state is not
    finite (NaN and inf propagate through the sum, so one check per step is enough)."""
    total = 0.0
    for i in range(len(x)):
        c = k2[i]
        d = k3[i]
        v = x[i] + h6 * (k1[i] + c + c + d + d + k4[i])
        x[i] = v
        total += v
    return math.isfinite(total)

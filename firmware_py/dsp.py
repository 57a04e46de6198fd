"""Discrete-time blocks for the controller: first- and second-order sections by Tustin.

Each continuous block H(s) is mapped by the bilinear transform with optional pre-warping,
s → c (1 − z⁻¹)/(1 + z⁻¹), c = ω_p / tan(ω_p h / 2) (c = 2/h without pre-warping), which
keeps stability, maps DC exactly and the frequency ω_p exactly, and compresses the rest of
the axis by ω_d = (2/h)·tan(ω h/2)·(…). The difference equation of a section is the direct
form II transposed, which is well behaved for the low orders used here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


def tustin_constant(h: float, prewarp_hz: float = 0.0) -> float:
    """c of s = c (z − 1)/(z + 1): 2/h, or ω_p/tan(ω_p h/2) pre-warped at ``prewarp_hz``."""
    if prewarp_hz <= 0.0:
        return 2.0 / h
    wp = 2.0 * math.pi * prewarp_hz
    if wp * h / 2.0 >= math.pi / 2.0:
        raise ValueError(f"pre-warp frequency {prewarp_hz} Hz is at or above Nyquist")
    return wp / math.tan(wp * h / 2.0)


@dataclass(slots=True)
class Section:
    """A discrete section y = (b0 + b1 z⁻¹ + b2 z⁻²)/(1 + a1 z⁻¹ + a2 z⁻²) x (DF-II transposed).

    Attributes
    ----------
    b0, b1, b2, a1, a2:
        Coefficients; a first-order section has b2 = a2 = 0.
    s1, s2:
        Internal states.
    """

    b0: float
    b1: float
    b2: float
    a1: float
    a2: float
    s1: float = 0.0
    s2: float = 0.0

    @classmethod
    def first_order(cls, n1: float, n0: float, d1: float, d0: float, c: float) -> Section:
        """Tustin image of (n1 s + n0)/(d1 s + d0)."""
        den = d1 * c + d0
        return cls((n1 * c + n0) / den, (n0 - n1 * c) / den, 0.0, (d0 - d1 * c) / den, 0.0)

    @classmethod
    def second_order(
        cls, n: tuple[float, float, float], d: tuple[float, float, float], c: float
    ) -> Section:
        """Tustin image of (n2 s² + n1 s + n0)/(d2 s² + d1 s + d0); tuples are (x2, x1, x0)."""
        n2, n1, n0 = n
        d2, d1, d0 = d
        cc = c * c
        den = d2 * cc + d1 * c + d0
        return cls(
            (n2 * cc + n1 * c + n0) / den,
            (2.0 * n0 - 2.0 * n2 * cc) / den,
            (n2 * cc - n1 * c + n0) / den,
            (2.0 * d0 - 2.0 * d2 * cc) / den,
            (d2 * cc - d1 * c + d0) / den,
        )

    @property
    def dc_gain(self) -> float:
        """H(z = 1)."""
        return (self.b0 + self.b1 + self.b2) / (1.0 + self.a1 + self.a2)

    def step(self, x: float) -> float:
        """Advance one sample with input ``x``; returns the output."""
        y = self.b0 * x + self.s1
        self.s1 = self.b1 * x - self.a1 * y + self.s2
        self.s2 = self.b2 * x - self.a2 * y
        return y

    def reset(self, x: float = 0.0) -> None:
        """Set the states to the steady state for a constant input ``x``."""
        y = self.dc_gain * x
        self.s2 = self.b2 * x - self.a2 * y
        self.s1 = self.b1 * x - self.a1 * y + self.s2

    def response(self, z: complex) -> complex:
        """H(z) at a complex point (for frequency responses)."""
        zi = 1.0 / z
        return (self.b0 + self.b1 * zi + self.b2 * zi * zi) / (
            1.0 + self.a1 * zi + self.a2 * zi * zi
        )


def washout(T: float, h: float, prewarp_hz: float = 0.0) -> Section | None:
    """Tustin washout sT/(1 + sT); ``None`` for T = 0 (no washout, pass-through)."""
    if T == 0.0:
        return None
    return Section.first_order(T, 0.0, T, 1.0, tustin_constant(h, prewarp_hz))


def lag(T: float, h: float, gain: float = 1.0, prewarp_hz: float = 0.0) -> Section:
    """Tustin lag K/(1 + sT); T = 0 gives a pure gain."""
    return Section.first_order(0.0, gain, T, 1.0, tustin_constant(h, prewarp_hz))


def lead_lag(T_num: float, T_den: float, h: float, prewarp_hz: float = 0.0) -> Section:
    """Tustin lead-lag (1 + s T_num)/(1 + s T_den)."""
    return Section.first_order(T_num, 1.0, T_den, 1.0, tustin_constant(h, prewarp_hz))

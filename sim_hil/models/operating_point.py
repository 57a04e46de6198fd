"""Single-machine operating points and their power-flow solution.

An operating point is the generator's terminal active power P, its power factor (lagging =
the generator delivers reactive power) and either the terminal voltage V_t or the
infinite-bus voltage V_∞:

* **V_t given** (the default, and how the thesis states its cases): the infinite-bus voltage
  is *chosen* so that V_t is as given, ``V_∞ = V_t − Z_eq I`` with ``I = conj(S / V_t)``.
  This always has a solution; the infinite bus then sits at whatever voltage the case needs
  (about 0.96-1.0 pu for the thesis cases).
* **V_∞ given**: V_t follows from the two-bus power flow
  ``|V_t|⁴ − (2 Re c + V_∞²)|V_t|² + |c|² = 0``, ``c = Z_eq (P − jQ)``; the high-voltage root
  is taken, and a negative discriminant (beyond the transfer limit) is reported as an error
  naming ``operating_point.P``.

Phasors are returned in the synchronous frame with V_∞ on the positive real axis.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass

from firmware_py.errors import ConfigError


@dataclass(frozen=True)
class OperatingPoint:
    """Steady operating point of the single machine.

    Attributes
    ----------
    P:
        Terminal active power, pu on the machine base, ``> 0``.
    pf:
        Power factor magnitude, ``0 < pf ≤ 1``.
    leading:
        ``False`` for a lagging power factor (Q > 0 delivered), ``True`` for leading (Q < 0).
    Vt:
        Terminal voltage magnitude, pu; give exactly one of ``Vt`` and ``V_inf``.
    V_inf:
        Infinite-bus voltage magnitude, pu.
    """

    P: float
    pf: float
    leading: bool = False
    Vt: float | None = 1.0
    V_inf: float | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.P) and self.P > 0.0):
            raise ConfigError("operating_point.P", f"must be finite and > 0 pu, got {self.P}")
        if not (math.isfinite(self.pf) and 0.0 < self.pf <= 1.0):
            raise ConfigError("operating_point.pf", f"must be in (0, 1], got {self.pf}")
        if (self.Vt is None) == (self.V_inf is None):
            raise ConfigError("operating_point.Vt", "give exactly one of Vt and V_inf")
        for name in ("Vt", "V_inf"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and 0.0 < v <= 2.0):
                raise ConfigError(f"operating_point.{name}", f"must be in (0, 2] pu, got {v}")

    @property
    def Q(self) -> float:
        """Terminal reactive power, pu (positive for a lagging power factor)."""
        q = self.P * math.tan(math.acos(self.pf))
        return -q if self.leading else q


def solve_power_flow(op: OperatingPoint, z_eq: complex) -> tuple[complex, complex, float]:
    """Terminal voltage and current phasors and V_∞ for ``op`` behind impedance ``z_eq``.

    Parameters
    ----------
    op:
        The operating point.
    z_eq:
        Impedance from the terminal to the infinite bus, pu.

    Returns
    -------
    (V_t, I, V_inf):
        Terminal voltage and current phasors (pu, V_∞ on the real axis) and V_∞ (pu).

    Raises
    ------
    ConfigError
        ``operating_point.P`` if there is no power-flow solution with the given V_∞.
    """
    s_conj = complex(op.P, -op.Q)
    if op.Vt is not None:
        vt_mag = op.Vt
    else:
        assert op.V_inf is not None
        c = z_eq * s_conj
        bq = 2.0 * c.real + op.V_inf**2
        disc = bq * bq - 4.0 * abs(c) ** 2
        if disc < 0.0:
            raise ConfigError(
                "operating_point.P",
                f"no power-flow solution: P = {op.P} pu at pf {op.pf}"
                f" {'lead' if op.leading else 'lag'} cannot be sent into V_inf = {op.V_inf} pu"
                f" through {z_eq:.4f} pu",
            )
        vt_mag = math.sqrt((bq + math.sqrt(disc)) / 2.0)
    vt = complex(vt_mag, 0.0)
    i = s_conj / vt.conjugate()
    v_inf = vt - z_eq * i
    if abs(v_inf) < 1e-3:
        raise ConfigError(
            "operating_point.P", f"no power-flow solution: V_inf would be {abs(v_inf):.2e} pu"
        )
    rot = cmath.exp(-1j * cmath.phase(v_inf))
    return vt * rot, i * rot, abs(v_inf)


THESIS_OPERATING_POINTS: dict[str, OperatingPoint] = {
    "normal-load": OperatingPoint(P=0.97, pf=0.97),
    "light-load": OperatingPoint(P=0.5, pf=0.9378),
    "voltage-step": OperatingPoint(P=0.6, pf=0.95, Vt=1.05),
    "leading-pf": OperatingPoint(P=0.7, pf=0.96, leading=True),
    "fault": OperatingPoint(P=0.5, pf=0.93),
}
"""Operating points of thesis §4.3 (V_t = 1.0 pu where the thesis gives none)."""

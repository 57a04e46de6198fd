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

Two further fields describe the conditions the machine runs under, not its loading; both
default to the thesis's data, so a point that leaves them out is the thesis plant:

* ``tie``: the external system, two parallel circuits (:class:`TwoLineNetworkParams`);
  ``None`` keeps the plant's own network (B.5: r = 0.05, x = 0.06 pu *per circuit*, i.e.
  r_E + jx_E = 0.025 + j0.03 pu with both in service). A weak system is a larger x_E.
* ``governor``: ``False`` holds the mechanical torque constant (a unit on its load limit,
  or a blocked governor), the usual assumption of small-signal studies. The thesis
  governor read literally (eq. B.8, a 1.6 % droop behind 0.25 s) adds a damping torque
  through the turbine that a real unit does not give at 1-2 Hz: it is what keeps the local
  mode's ζ above 0.11 on any tie (``docs/envelope.md``).
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass

from firmware_py.errors import ConfigError
from sim_hil.models.network.two_line import TwoLineNetworkParams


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
    tie:
        The two parallel circuits to the infinite bus; ``None``: the plant's own data.
    governor:
        ``True``: the plant's governor acts; ``False``: constant mechanical torque.
    """

    P: float
    pf: float
    leading: bool = False
    Vt: float | None = 1.0
    V_inf: float | None = None
    tie: TwoLineNetworkParams | None = None
    governor: bool = True

    def __post_init__(self) -> None:
        for name in ("P", "pf", "Vt", "V_inf"):
            v = getattr(self, name)
            if (v is not None or name in ("P", "pf")) and (
                isinstance(v, bool) or not isinstance(v, int | float)
            ):
                raise ConfigError(f"operating_point.{name}", f"must be a number, got {v!r}")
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
        for name in ("leading", "governor"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(
                    f"operating_point.{name}", f"must be true or false, got {getattr(self, name)!r}"
                )
        if self.tie is not None and not isinstance(self.tie, TwoLineNetworkParams):
            raise ConfigError(
                "operating_point.tie", f"must be TwoLineNetworkParams, got {self.tie!r}"
            )

    @property
    def Q(self) -> float:
        """Terminal reactive power, pu (positive for a lagging power factor)."""
        q = self.P * math.tan(math.acos(self.pf))
        return -q if self.leading else q


TIE_BASES = ("per_circuit", "total")
"""How ``x_E`` and ``r_E`` of a scenario are read: the data of each of the two identical
circuits, or the equivalent of both in parallel (half the per-circuit values)."""
X_E_TOTAL_MAX = 2.0
"""Largest tie reactance accepted, pu on the machine base, both circuits in parallel."""
R_E_TOTAL_MAX = 1.0
"""Largest tie resistance accepted, pu, both circuits in parallel."""


def tie_network(x_E: float, r_E: float, basis: str) -> TwoLineNetworkParams:  # noqa: N803
    """The two circuits for a tie of reactance ``x_E`` and resistance ``r_E`` (pu).

    ``basis`` is ``per_circuit`` (each circuit is ``r_E + jx_E``) or ``total`` (the two
    in parallel are ``r_E + jx_E``: each circuit is twice that). Bounds, on the total:
    ``0 < x_E ≤ 2`` pu and ``0 ≤ r_E ≤ 1`` pu; errors name ``operating_point.x_E`` etc.
    """
    if basis not in TIE_BASES:
        raise ConfigError(
            "operating_point.tie", f"must be one of {list(TIE_BASES)}, got {basis!r}"
        )
    for name, v in (("x_E", x_E), ("r_E", r_E)):
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ConfigError(f"operating_point.{name}", f"must be a finite number, got {v!r}")
    k = 0.5 if basis == "per_circuit" else 1.0
    if not 0.0 < k * x_E <= X_E_TOTAL_MAX:
        raise ConfigError(
            "operating_point.x_E",
            f"must give 0 < x_E (total) <= {X_E_TOTAL_MAX} pu, got {x_E} ({basis})",
        )
    if not 0.0 <= k * r_E <= R_E_TOTAL_MAX:
        raise ConfigError(
            "operating_point.r_E",
            f"must give 0 <= r_E (total) <= {R_E_TOTAL_MAX} pu, got {r_E} ({basis})",
        )
    if basis == "per_circuit":
        return TwoLineNetworkParams(r_line=float(r_E), x_line=float(x_E))
    return TwoLineNetworkParams.from_total(float(r_E), float(x_E))


def tie_total(tie: TwoLineNetworkParams) -> tuple[float, float]:
    """``(r_E, x_E)`` of the two circuits in parallel, pu."""
    z = tie.z_equivalent
    return z.real, z.imag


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

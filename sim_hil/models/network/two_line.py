"""Two parallel RL lines from the machine terminal to an infinite bus, with line transients.

With stator transients in the machine the line currents are dynamic too. Every quantity is
in the machine's rotor dq frame (``f = f_d + j f_q``, see
:mod:`sim_hil.models.machine.seventh_order`), which rotates at ``(1 + ω) ω0``, so a series
branch ``r + jx`` carrying current ``i`` from node a to node b obeys::

    (x/ω0) di/dt = e_a − e_b − r i − j (1 + ω) x i

The two lines meet the machine at the terminal T. Only inductive branches meet there, so
Kirchhoff's current law ties the currents together: the machine current ``i_m`` (a function of
the machine fluxes) equals the sum of the line currents, and line 2 carries the remainder
``i_m − i_1`` instead of having a state. Requiring ``di_m/dt`` from the machine
(``ω0 (h − e_T/x'')`` per axis) to equal the sum of the line current derivatives gives the
terminal voltage in closed form, per axis::

    e_T (1/x'' + Σ_k 1/x_k) = h + Σ_k w_k / x_k,
    w_k = e_far,k + r_k i_k + j (1 + ω) x_k i_k        (k over every branch at T)

Topologies (:class:`LineTopology`), with the two line-current state slots ``a`` and ``b``:

``NORMAL``
    Both lines T–B in service; slot a is line 1's current, slot b tracks slot a.
``FAULTED``
    Three-phase fault to ground through ``R_f`` at fraction α of line 1 from T: slot a is the
    T–F section (α(r + jx)), slot b the F–B section ((1 − α)(r + jx)); ``e_F = R_f (i_a − i_b)``.
``LINE1_OPEN``
    Line 1 open at both ends: slots a and b are zero, line 2 carries the machine current.

Opening line 1 forces its currents to zero. The machine and line 2 are then in series, and
the flux linkage of that loop (``λ_s − x_2 i_2``) is conserved across the switching instant
(rotor fluxes are unchanged), which :meth:`TwoLineNetwork.open_line1_flux_jump` returns.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass
from enum import IntEnum
from typing import NamedTuple

from firmware_py.errors import ConfigError
from sim_hil.jit import jitable

STATE_NAMES: tuple[str, ...] = ("i_a_d", "i_a_q", "i_b_d", "i_b_q")


class LineTopology(IntEnum):
    """Network configuration, see the module docstring."""

    NORMAL = 0
    FAULTED = 1
    LINE1_OPEN = 2


@dataclass(frozen=True)
class TwoLineNetworkParams:
    """Series impedance of *each* of the two identical parallel circuits, pu on the machine base.

    The thesis (B.5) lists ``r_t = 0.05``, ``x_t = 0.06`` without saying whether that is per
    circuit or the total of the two in parallel. This project reads it **per circuit**: the
    fault study opens one line, so the data is most naturally the line data, and both
    readings put the electromechanical mode in the same band (see :func:`from_total`).

    Attributes
    ----------
    r_line, x_line:
        Resistance (``≥ 0``) and reactance (``> 0``) of one circuit, pu.
    """

    r_line: float = 0.05
    x_line: float = 0.06

    def __post_init__(self) -> None:
        if not (math.isfinite(self.r_line) and self.r_line >= 0.0):
            raise ConfigError("network.r_line", f"must be finite and >= 0, got {self.r_line}")
        if not (math.isfinite(self.x_line) and self.x_line > 0.0):
            raise ConfigError("network.x_line", f"must be finite and > 0, got {self.x_line}")

    @classmethod
    def from_total(cls, r_total: float, x_total: float) -> TwoLineNetworkParams:
        """Two equal circuits whose parallel combination is ``r_total + j x_total``."""
        return cls(r_line=2.0 * r_total, x_line=2.0 * x_total)

    @property
    def z_equivalent(self) -> complex:
        """Impedance T–B with both circuits in service, pu."""
        return complex(self.r_line, self.x_line) / 2.0


THESIS_NETWORK = TwoLineNetworkParams()
"""B.5 line data, read as per circuit."""


@dataclass(frozen=True)
class FaultSpec:
    """A three-phase-to-ground fault on line 1.

    Attributes
    ----------
    location:
        Fraction of line 1 from the machine terminal to the fault, ``0 < location < 1``.
    resistance:
        Fault resistance, pu, ``≥ 0`` (0 = bolted fault).
    """

    location: float = 0.5
    resistance: float = 0.0

    def __post_init__(self) -> None:
        if not (0.0 < self.location < 1.0):
            raise ConfigError("fault.location", f"must be in (0, 1), got {self.location}")
        if not (math.isfinite(self.resistance) and self.resistance >= 0.0):
            raise ConfigError("fault.resistance", f"must be >= 0, got {self.resistance}")


class TwoLineNetwork:
    """Terminal-voltage solution and line-current derivatives for :class:`LineTopology`."""

    state_names = STATE_NAMES

    def __init__(self, params: TwoLineNetworkParams = THESIS_NETWORK) -> None:
        self.params = params
        self.topology = LineTopology.NORMAL
        self.fault = FaultSpec()

    def steady_state_currents(self, e_t: complex, v_inf: complex) -> tuple[complex, complex]:
        """Phasor currents of line 1 and line 2 (T→B) at synchronous speed, ``NORMAL``."""
        z = complex(self.params.r_line, self.params.x_line)
        i = (e_t - v_inf) / z
        return i, i

    def kernel(self) -> LineKernel:
        """The numbers of :func:`network_evaluate` for the present topology and fault."""
        p = self.params
        return LineKernel(
            p.r_line, p.x_line, int(self.topology), self.fault.location, self.fault.resistance
        )

    def open_line1_flux_jump(
        self, i_ad: float, i_aq: float, xd_pp: float, xq_pp: float
    ) -> tuple[float, float]:
        """Stator flux step ``(Δλ_d, Δλ_q)`` (pu) that conserves the machine–line-2 loop flux.

        When line 1's terminal-side current ``i_a`` is forced to zero, conservation of
        ``λ_s − x_2 i_2`` with ``Δi_m = −Δλ/x''`` gives ``Δλ = x_2 x''/(x'' + x_2) · i_a`` per axis.
        """
        x2 = self.params.x_line
        return x2 * xd_pp / (xd_pp + x2) * i_ad, x2 * xq_pp / (xq_pp + x2) * i_aq


class LineKernel(NamedTuple):
    """What :func:`network_evaluate` needs: line data, topology (an int) and the fault."""

    r_line: float
    x_line: float
    topology: int
    location: float
    resistance: float


_NORMAL = int(LineTopology.NORMAL)
_LINE1_OPEN = int(LineTopology.LINE1_OPEN)


@jitable
def network_evaluate(
    k: LineKernel,
    omega0: float,
    omega: float,
    y_d: float,
    y_q: float,
    h_d: float,
    h_q: float,
    i_md: float,
    i_mq: float,
    i_ad: float,
    i_aq: float,
    i_bd: float,
    i_bq: float,
    vb_d: float,
    vb_q: float,
) -> tuple[float, float, float, float, float, float]:
    """Terminal voltage and line-current derivatives for the present topology.

    ``k`` is :meth:`TwoLineNetwork.kernel`: the line data, topology and fault.

    Parameters
    ----------
    omega0, omega:
        Rated frequency (rad/s) and speed deviation (pu) of the dq frame.
    y_d, y_q:
        Machine inverse subtransient reactances ``1/x''_d``, ``1/x''_q`` (pu).
    h_d, h_q:
        Machine source terms (``machine_stator_source`` of the machine module).
    i_md, i_mq:
        Machine current (pu).
    i_ad, i_aq, i_bd, i_bq:
        Line-current states (slots a and b), pu.
    vb_d, vb_q:
        Infinite-bus voltage in dq, pu.

    Returns
    -------
    (e_d, e_q, di_ad, di_aq, di_bd, di_bq):
        Terminal voltage (pu) and slot derivatives (pu/s).
    """
    sp = 1.0 + omega
    r = k.r_line
    x = k.x_line
    topo = k.topology
    if topo == _LINE1_OPEN:
        w_d = vb_d + r * i_md - sp * x * i_mq
        w_q = vb_q + r * i_mq + sp * x * i_md
        e_d = (h_d + w_d / x) / (y_d + 1.0 / x)
        e_q = (h_q + w_q / x) / (y_q + 1.0 / x)
        return e_d, e_q, 0.0, 0.0, 0.0, 0.0
    # line 2 (the slack branch, T -> B) carries i_m - i_a
    i2d = i_md - i_ad
    i2q = i_mq - i_aq
    w2d = vb_d + r * i2d - sp * x * i2q
    w2q = vb_q + r * i2q + sp * x * i2d
    if topo == _NORMAL:
        ra_, xa = r, x
        fa_d, fa_q = vb_d, vb_q
    else:
        alpha = k.location
        ra_, xa = alpha * r, alpha * x
        rf = k.resistance
        fa_d = rf * (i_ad - i_bd)
        fa_q = rf * (i_aq - i_bq)
    wad = fa_d + ra_ * i_ad - sp * xa * i_aq
    waq = fa_q + ra_ * i_aq + sp * xa * i_ad
    s = 1.0 / xa + 1.0 / x
    e_d = (h_d + wad / xa + w2d / x) / (y_d + s)
    e_q = (h_q + waq / xa + w2q / x) / (y_q + s)
    kk = omega0 / xa
    di_ad = kk * (e_d - wad)
    di_aq = kk * (e_q - waq)
    if topo == _NORMAL:
        return e_d, e_q, di_ad, di_aq, di_ad, di_aq
    xb = (1.0 - k.location) * x
    rb = (1.0 - k.location) * r
    kb = omega0 / xb
    di_bd = kb * (fa_d - vb_d - rb * i_bd + sp * xb * i_bq)
    di_bq = kb * (fa_q - vb_q - rb * i_bq - sp * xb * i_bd)
    return e_d, e_q, di_ad, di_aq, di_bd, di_bq


def phasor_to_dq(f: complex, delta: float) -> tuple[float, float]:
    """Synchronous-frame phasor → rotor dq components: ``f_dq = j e^{−jδ} F``."""
    g = 1j * cmath.exp(-1j * delta) * f
    return g.real, g.imag

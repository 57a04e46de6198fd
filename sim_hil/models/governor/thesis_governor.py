"""Speed governor of thesis eq. B.8: ``g(s) = [a + b/(1 + sT_g)] · dδ/dt``.

The governor torque ``g`` (pu on the machine base) adds to the mechanical torque in the
swing equation (eq. B.2: ``2H dω/dt = T_m + g − T_e``). Its input is dδ/dt in electrical
rad/s (``dδ/dt = ω0 ω``, eq. B.1), read literally. With the thesis data (a = −0.00133,
b = −0.17) both terms oppose a speed rise, i.e. the negative coefficients give negative
feedback: the static part is ``a ω0 ≈ −0.50`` pu torque per pu speed and the lagged part
``b ω0 ≈ −64`` pu/pu (a 1.6 % droop) behind T_g = 0.25 s.

State: ``x_g`` (pu torque), ``T_g dx_g/dt = b · dδ/dt − x_g``; output ``g = a · dδ/dt + x_g``.
At synchronous speed ``x_g = g = 0``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from firmware_py.errors import ConfigError
from sim_hil.blocks import lag_derivative
from sim_hil.jit import jitable, mirror_type

STATE_NAMES: tuple[str, ...] = ("x_g",)


@dataclass(frozen=True)
class ThesisGovernorParams:
    """Governor data of eq. B.8; defaults are thesis B.5 (single machine).

    Attributes
    ----------
    a:
        Direct gain, pu torque per electrical rad/s.
    b:
        Lagged gain, pu torque per electrical rad/s.
    Tg:
        Governor time constant, s, ``> 0``.
    """

    a: float = -0.00133
    b: float = -0.17
    Tg: float = 0.25

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value):
                raise ConfigError(f"governor.{f.name}", f"must be finite, got {value!r}")
        if self.Tg <= 0.0:
            raise ConfigError("governor.Tg", f"must be > 0, got {self.Tg}")


THESIS_GOVERNOR = ThesisGovernorParams()
"""Governor data of thesis B.5."""

ThesisGovernorParamsMirror = mirror_type(ThesisGovernorParams, __name__)
"""The governor data as a named tuple of floats (:func:`sim_hil.jit.mirror`)."""


class ThesisGovernor:
    """Eq. B.8 governor on a float state."""

    state_names = STATE_NAMES

    def __init__(self, params: ThesisGovernorParams = THESIS_GOVERNOR) -> None:
        self.params = params

    def evaluate(self, x_g: float, delta_dot: float) -> tuple[float, float]:
        """Governor torque ``g`` (pu) and ``dx_g/dt`` (pu/s) for ``delta_dot`` in rad/s."""
        return governor_evaluate(self.params, x_g, delta_dot)


@jitable
def governor_evaluate(p: ThesisGovernorParams, x_g: float, delta_dot: float) -> tuple[float, float]:
    """:meth:`ThesisGovernor.evaluate` on data ``p`` (the dataclass or its mirror)."""
    return p.a * delta_dot + x_g, lag_derivative(x_g, delta_dot, p.b, p.Tg)

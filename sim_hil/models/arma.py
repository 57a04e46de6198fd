"""Third-order ARMA test plant A(z⁻¹) y(t) = B(z⁻¹) u(t) + e(t) (thesis eq. 3.28)."""

from __future__ import annotations

import numpy as np

from firmware_py.poly import monic_cubic_roots

LINEAR_EXAMPLE_A = (-0.95, 0.09, 1.377)
"""a1..a3 of the linear example of eq. 3.46 (open-loop poles −0.85 and 0.9 ± j0.9)."""
LINEAR_EXAMPLE_B = (0.5, 0.1, 0.25)
"""b1..b3 of eq. 3.46."""


class ArmaPlant:
    """y(t) = −a1 y(t−1) − a2 y(t−2) − a3 y(t−3) + b1 u(t−1) + b2 u(t−2) + b3 u(t−3) + e(t).

    Parameters
    ----------
    a, b:
        (a1, a2, a3) and (b1, b2, b3), the sign convention of :mod:`firmware_py.identifier`.
    noise:
        Standard deviation of the white noise e(t), units of y.
    seed:
        Seed of the noise generator (numpy PCG64).
    """

    def __init__(
        self,
        a: tuple[float, float, float],
        b: tuple[float, float, float],
        noise: float = 0.0,
        seed: int = 0,
    ) -> None:
        if noise < 0.0:
            raise ValueError(f"noise must be ≥ 0, got {noise}")
        self.a = a
        self.b = b
        self.noise = noise
        self._rng = np.random.default_rng(seed)
        self._y = [0.0, 0.0, 0.0]
        self._u = [0.0, 0.0, 0.0]

    @property
    def output(self) -> float:
        """The newest output y(t)."""
        return self._y[0]

    def step(self, u: float) -> float:
        """Apply u(t), advance to t+1 and return y(t+1)."""
        uh, yh = self._u, self._y
        uh[2], uh[1], uh[0] = uh[1], uh[0], u
        a1, a2, a3 = self.a
        b1, b2, b3 = self.b
        e = float(self._rng.normal(0.0, self.noise)) if self.noise > 0.0 else 0.0
        y = -a1 * yh[0] - a2 * yh[1] - a3 * yh[2] + b1 * uh[0] + b2 * uh[1] + b3 * uh[2] + e
        yh[2], yh[1], yh[0] = yh[1], yh[0], y
        return y

    def kick(self, dy: float) -> float:
        """Add ``dy`` to the current output y(t) (an impulse in e(t)); returns the new y(t).

        The kick enters the plant's own history, so it excites the dynamics that follow.
        """
        self._y[0] += dy
        return self._y[0]

    def poles(self) -> list[complex]:
        """Roots of z³ + a1 z² + a2 z + a3 (the open-loop poles)."""
        return list(monic_cubic_roots(*self.a))

    def zeros(self) -> list[complex]:
        """Roots of b1 z² + b2 z + b3 (the open-loop zeros); none if b1 = 0."""
        b1, b2, b3 = self.b
        if b1 == 0.0:
            return [complex(-b3 / b2)] if b2 != 0.0 else []
        return [complex(r) for r in np.roots([b1, b2, b3])]

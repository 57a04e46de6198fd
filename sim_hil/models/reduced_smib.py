"""The light plant: the single machine reduced to a third-order ARMA model at the controller rate.

The thesis plant (:mod:`sim_hil.models.smib`, a 7th-order machine with its exciter and
governor, integrated at 2.5 ms) costs far more per step than a slow place can afford: in the
software-emulated VM where the vcan tests run, Python is about 100 times slower and the
plant cannot keep up with real time. This model is what the HIL runs there instead, at the
real 20 Hz period, so that the controller service keeps its deployed configuration, period
and deadlines. It is the third-order ARMA plant of thesis eq. 3.28 (:class:`ArmaPlant`) from
the stabilising signal Vs to the speed deviation Δω, plus the same three-sample structure for
the mechanical torque ΔT_m as a disturbance input::

    Δω(t) = − a1 Δω(t−1) − a2 Δω(t−2) − a3 Δω(t−3)
            + b1 Vs(t−1)  + b2 Vs(t−2)  + b3 Vs(t−3)
            + c1 ΔT_m(t−1) + c2 ΔT_m(t−2) + c3 ΔT_m(t−3)

(Δω in pu, Vs and ΔT_m in pu, t in controller periods; Vs and ΔT_m are held over a period,
as the AVR and the turbine hold them). The coefficients are fitted to the thesis plant
itself (:func:`fit_reduced_smib`): the nonlinear single machine at the smib-normal-load
operating point, stepped at its own 2.5 ms with Vs and ΔT_m held per period, excited for
200 s by a random ±0.01 pu telegraph signal on Vs (a new sign with probability 1/2 each
period) and random ΔT_m steps (probability 0.05 per period, σ 0.01 pu), sampled at 20 Hz; a
least-squares fit of the equation error with c1 + c2 + c3 = 0 (a torque step leaves no
standing speed deviation: the infinite bus holds the frequency). The fitted model keeps
what a stabiliser acts on:

- its electromechanical mode is 1.831 Hz, ζ 0.180, against 1.825 Hz, ζ 0.195 of the
  linearised machine (``tests/sim_hil/test_reduced_smib.py`` holds it to 1 % and 0.02);
  the third pole (0.965, s = −0.71/s) is the slow field-flux and governor response;
- after the smib-normal-load torque steps its no-PSS speed IAE is within 20 % of the
  machine's, and the firmware's digital CPSS (the thesis PSS1A on the speed input) cuts it
  by the same fraction (0.79 against 0.81 in the lock-step runs; the test holds the
  difference to 0.03).

It is not the machine: ΔP_e, V_t, E_fd are not modelled (the HIL sends ΔP = 0 and
V_t = 1 pu, their steady state, and records them as NaN), the model is linear (no limits of
the exciter, no large-signal effects) and it is valid near its operating point only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_hil.models.arma import ArmaPlant

__all__ = [
    "FIT_PERIODS",
    "FIT_SEED",
    "NORMAL_LOAD_MODEL",
    "NORMAL_LOAD_MODEL_10HZ",
    "OMEGA0",
    "ReducedSmibModel",
    "ReducedSmibUnit",
    "fit_reduced_smib",
]

OMEGA0 = 2.0 * math.pi * 60.0
"""Electrical rad/s per pu of speed (60 Hz system, as the single machine)."""
FIT_PERIODS = 4000
"""Periods of excitation for the fit (200 s at 20 Hz)."""
FIT_SEED = 1
"""Seed of the fit's excitation."""


@dataclass(frozen=True, slots=True)
class ReducedSmibModel:
    """Coefficients of the reduced single machine (see the module docstring).

    Attributes
    ----------
    a:
        a1..a3 of A(z⁻¹) = 1 + a1 z⁻¹ + a2 z⁻² + a3 z⁻³ (the sign convention of
        :mod:`firmware_py.identifier`).
    b:
        b1..b3: Vs (pu) to Δω (pu).
    c:
        c1..c3: ΔT_m (pu) to Δω (pu); c1 + c2 + c3 = 0.
    rate_hz:
        The sampling rate the coefficients hold for, Hz.
    source:
        The scenario whose operating point the model was fitted at.
    """

    a: tuple[float, float, float]
    b: tuple[float, float, float]
    c: tuple[float, float, float]
    rate_hz: float = 20.0
    source: str = "smib-normal-load"

    def __post_init__(self) -> None:
        for name in ("a", "b", "c"):
            v = getattr(self, name)
            if len(v) != 3 or not all(math.isfinite(x) for x in v):
                raise ValueError(f"{name} must be three finite numbers, got {v!r}")
        if not self.rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {self.rate_hz!r}")

    @property
    def period_s(self) -> float:
        """Sampling period, s."""
        return 1.0 / self.rate_hz

    def poles(self) -> list[complex]:
        """Roots of z³ + a1 z² + a2 z + a3."""
        return ArmaPlant(self.a, self.b).poles()

    def mode(self) -> tuple[float, float]:
        """(frequency Hz, damping ratio) of the oscillatory pole pair, through s = ln(z)/h."""
        z = max(self.poles(), key=lambda p: p.imag)
        if z.imag <= 0.0:
            raise ValueError("the model has no oscillatory pole pair")
        s = complex(np.log(z)) / self.period_s
        return s.imag / (2.0 * math.pi), -s.real / abs(s)


NORMAL_LOAD_MODEL = ReducedSmibModel(
    a=(-2.4761260454499543, 2.268972727514544, -0.7824505162141266),
    b=(-0.0010503426976675723, -0.0005836849588933823, 0.0014666462117651768),
    c=(0.005668625376628905, -0.010763007005992281, 0.005094381629363376),
)
"""The smib-normal-load machine (0.97 pu at 0.97 pf lag) at 20 Hz: :func:`fit_reduced_smib`
with its defaults (``tests/sim_hil/test_reduced_smib.py`` re-fits it)."""

NORMAL_LOAD_MODEL_10HZ = ReducedSmibModel(
    a=(-1.638756402592537, 1.2773709435318403, -0.6147198494004285),
    b=(-0.004233555620098528, -0.0007302900304756443, 0.004597147431130266),
    c=(0.008934596294623343, -0.016547865051213306, 0.007613268756589964),
    rate_hz=10.0,
)
"""The same machine sampled at 10 Hz: ``fit_reduced_smib(rate_hz=10.0, periods=2000)`` (the
same 200 s of excitation; mode 1.814 Hz, ζ 0.198). For controllers run at 10 Hz, the rate
the vcan HIL tests use in the software-emulated VM, where a 20 Hz cycle's work does not fit
its period whenever the host is busy (docs/hil.md)."""


class ReducedSmibUnit:
    """One machine of the light plant, stepped once per period.

    Parameters
    ----------
    model:
        The coefficients.
    load_noise_pu:
        σ of the ambient load: a random ΔT_m deviation, redrawn every period, pu (0: none).
    seed:
        Seed of the load noise (numpy PCG64; a tuple of integers is a seed sequence's entropy).
    """

    def __init__(
        self, model: ReducedSmibModel, load_noise_pu: float = 0.0, seed: int | tuple[int, ...] = 0
    ) -> None:
        if not load_noise_pu >= 0.0:
            raise ValueError(f"load_noise_pu must be ≥ 0, got {load_noise_pu!r}")
        self.model = model
        self.load_noise_pu = load_noise_pu
        self._arma = ArmaPlant(model.a, model.b)
        self._rng = np.random.default_rng(seed)
        self._tm_hist = [0.0, 0.0, 0.0]
        self.torque = 0.0
        """Scheduled ΔT_m (the sum of the torque steps so far), pu."""
        self.tm = 0.0
        """ΔT_m of the last period (scheduled + load noise), pu."""
        self.vs = 0.0
        """Vs of the last period, pu."""
        self.delta = 0.0
        """Rotor angle deviation ∫ω0·Δω dt (rectangle rule), rad."""

    @property
    def domega(self) -> float:
        """The newest speed deviation Δω(t), pu."""
        return self._arma.output

    def step(self, vs: float) -> float:
        """Hold ``vs`` (pu) and the torque over one period; return Δω(t+1), pu."""
        noise = 0.0
        if self.load_noise_pu:
            noise = self.load_noise_pu * float(self._rng.standard_normal())
        self.tm = self.torque + noise
        h = self._tm_hist
        h[2], h[1], h[0] = h[1], h[0], self.tm
        self.vs = vs
        self.delta += OMEGA0 * self._arma.output * self.model.period_s
        self._arma.step(vs)
        c1, c2, c3 = self.model.c
        return self._arma.kick(c1 * h[0] + c2 * h[1] + c3 * h[2])


def fit_reduced_smib(
    scenario_name: str = "smib-normal-load",
    rate_hz: float = 20.0,
    periods: int = FIT_PERIODS,
    seed: int = FIT_SEED,
) -> ReducedSmibModel:
    """Fit the reduced model to the single machine at ``scenario_name``'s operating point.

    See the module docstring for the excitation and the fit. Deterministic for a seed (about
    5 s here for the defaults).
    """
    from sim_hil.hil.plant_adapter import SmibAdapter, operating_point
    from sim_hil.scenarios import NAMED

    plant = SmibAdapter(operating_point(NAMED[scenario_name]), "none")
    h = 1.0 / rate_hz
    rng = np.random.default_rng(seed)
    vs = np.zeros(periods)
    tm = np.zeros(periods)
    dw = np.zeros(periods + 1)
    torque = 0.0
    for k in range(periods):
        if rng.random() < 0.5:
            vs[k] = 0.01 * (1.0 if rng.random() < 0.5 else -1.0)
        elif k:
            vs[k] = vs[k - 1]
        if rng.random() < 0.05:
            new = 0.01 * float(rng.standard_normal())
            plant.step_torque("G1", new - torque)
            torque = new
        tm[k] = torque
        dw[k] = plant.measurements()["G1"][1]
        plant.step(h, {"G1": float(vs[k])})
    dw[periods] = plant.measurements()["G1"][1]
    # equation error, c3 = −c1 − c2: columns (tm(k−1) − tm(k−3)) and (tm(k−2) − tm(k−3))
    rows = np.arange(3, periods + 1)
    X = np.column_stack(
        [
            -dw[rows - 1],
            -dw[rows - 2],
            -dw[rows - 3],
            vs[rows - 1],
            vs[rows - 2],
            vs[rows - 3],
            tm[rows - 1] - tm[rows - 3],
            tm[rows - 2] - tm[rows - 3],
        ]
    )
    th, *_ = np.linalg.lstsq(X, dw[rows], rcond=None)
    c1, c2 = float(th[6]), float(th[7])
    return ReducedSmibModel(
        a=(float(th[0]), float(th[1]), float(th[2])),
        b=(float(th[3]), float(th[4]), float(th[5])),
        c=(c1, c2, -c1 - c2),
        rate_hz=rate_hz,
        source=scenario_name,
    )

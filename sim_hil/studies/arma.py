"""Lock-step studies of the controller on third-order ARMA plants (thesis section 3.2.8).

The controller and the plant alternate: at step t the controller sees y(t) and returns u(t);
the plant applies u(t) and produces y(t+1). No clock is involved, so a study runs as fast as
the arithmetic allows.

Metrics (also written as JSON):

``rms_tracking_error``
    sqrt(mean((y(t) − y_r(t))²)) over steps t ≥ 100 (the first 100 are warm-up).
``max_abs_output``
    max |u(t)| over the run: the controller's output, which must stay within its limits.
``closed_loop_stable``
    True when the output stayed finite and the final controller (F, G at the last step)
    closes a stable loop on the *true* plant: every root of A F + B G inside the unit circle.
``open_loop_poles``
    Roots of the true A, as [re, im] pairs.
``alpha_mean``
    Mean pole-shift factor over the steps where the pole shift ran.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from firmware_py import fileio
from firmware_py.config import ControllerConfig, IdentifierConfig, PoleShiftConfig, WarmupOutput
from firmware_py.controller import Controller
from firmware_py.errors import ConfigError
from sim_hil.models.arma import LINEAR_EXAMPLE_A, LINEAR_EXAMPLE_B, ArmaPlant

FloatArray = npt.NDArray[np.float64]
TRACKING_START = 100


@dataclass(frozen=True)
class Reference:
    """Output reference: ``zero`` or a ±1 square wave with a half period in samples."""

    kind: str = "square"
    half_period: int = 50

    @classmethod
    def parse(cls, text: str) -> Reference:
        """Parse ``zero`` or ``square:HALF_PERIOD`` (samples)."""
        t = text.strip().lower()
        if t == "zero":
            return cls("zero", 0)
        if t.startswith("square:"):
            try:
                hp = int(t.split(":", 1)[1])
            except ValueError:
                raise ConfigError(
                    "reference", f"half period must be an integer: {text!r}"
                ) from None
            if hp < 1:
                raise ConfigError("reference", f"half period must be ≥ 1, got {hp}")
            return cls("square", hp)
        raise ConfigError("reference", f"expected 'zero' or 'square:HALF_PERIOD', got {text!r}")

    def at(self, t: int) -> float:
        """y_r(t)."""
        if self.kind == "zero":
            return 0.0
        return 1.0 if (t // self.half_period) % 2 == 0 else -1.0


def arma_study_controller_config() -> ControllerConfig:
    """Controller settings for ARMA studies: no washout, wide limits, immediate APSS.

    The identifier starts from b1 = 0.1 (a prior that only fixes the sign of the input gain):
    with all-zero parameters M of eq. 4.11 is singular and no control, hence no excitation,
    would ever come out. p0 = 10 keeps the first model updates gentle: on the unstable plant
    of eq. 3.46 with |u| ≤ 20, p0 = 1000 let the first, poor models drive u into its limits
    where no control can recover the state (1 seed in 20 diverged; with p0 = 10, none of 100).
    """
    return ControllerConfig(
        rate_hz=20.0,
        washout_s=0.0,
        u_min=-20.0,
        u_max=20.0,
        rate_limit=math.inf,
        failsafe_rate=1e3,
        input_limit=1e3,
        warmup_samples=0,
        warmup_output=WarmupOutput.ZERO,
        # no innovation gate: the ARMA plants' noise is the white equation error the thesis's
        # RLS assumes (no unmeasured jumps), and the gate would slow the first learning
        identifier=IdentifierConfig(
            b0=(0.1, 0.0, 0.0),
            sigma0=1.0,
            lambda_min=0.98,
            lambda_max=0.999,
            p0=10.0,
            innovation_gate=0.0,
        ),
        # the thesis's law (one-step criterion, symmetric interval) with the F guard, α slewed
        # by at most 0.05 a period (the free α of eq. 4.21 switching every period drove
        # stable plants with a zero outside the unit circle into ±limit cycles: 3 of 46 random
        # plants, 0 with the slew) and the reference followed after 20 identifier updates
        # (a square wave met by the prior b1 = 0.1 put u at its limits and an unstable plant
        # out of reach: 12 of 164 random minimum-phase runs diverged, 3 with the delay)
        pole_shift=PoleShiftConfig.thesis(
            f_root_max=1.0, no_stable_f="unguarded", alpha_slew=0.05, reference_after=20
        ),
    )


@dataclass
class ArmaStudyResult:
    """Time series and metrics of one ARMA study."""

    a: tuple[float, float, float]
    b: tuple[float, float, float]
    y: FloatArray
    y_ref: FloatArray
    u: FloatArray
    alpha: FloatArray
    arma: FloatArray
    final_fg: tuple[FloatArray, FloatArray]
    closed_loop_poles: list[complex]
    open_loop_poles: list[complex]
    open_loop_zeros: list[complex]
    metrics: dict[str, Any] = field(default_factory=dict)


def _closed_loop_poles(
    a: tuple[float, float, float], b: tuple[float, float, float], F: FloatArray, G: FloatArray
) -> list[complex]:
    A = np.array([1.0, *a])
    B = np.array([0.0, *b])
    char = np.polyadd(np.convolve(A, F), np.convolve(B, G))  # coefficients of z⁰ … z⁻⁵
    char = np.trim_zeros(char, "b")
    return [complex(r) for r in np.roots(char)] if len(char) > 1 else []


def run_arma_study(
    a: tuple[float, float, float],
    b: tuple[float, float, float],
    noise: float = 0.02,
    reference: Reference | None = None,
    steps: int = 1000,
    seed: int = 0,
    config: ControllerConfig | None = None,
    start_at_limit: int = 0,
) -> ArmaStudyResult:
    """Run the controller against ``ArmaPlant(a, b, noise, seed)`` for ``steps`` samples.

    ``start_at_limit``: before the controller's first sample the plant is driven for this many
    periods at the controller's upper output limit, as by a wound-up earlier controller; the
    controller starts from its prior with its own history at zero, so its first outputs are
    at the limits too.
    """
    if steps <= TRACKING_START:
        raise ConfigError("steps", f"must be > {TRACKING_START}, got {steps}")
    ref = reference or Reference()
    cfg = config or arma_study_controller_config()
    ctl = Controller(cfg)
    plant = ArmaPlant(a, b, noise, seed)
    if start_at_limit < 0:
        raise ConfigError("start_at_limit", f"must be ≥ 0, got {start_at_limit}")
    for _ in range(start_at_limit):
        plant.step(cfg.u_max)
    y_log = np.zeros(steps)
    r_log = np.zeros(steps)
    u_log = np.zeros(steps)
    al_log = np.full(steps, np.nan)
    th_log = np.zeros((steps, 6))
    y = plant.output
    finite = True
    for t in range(steps):
        res = ctl.step(y, y_ref=ref.at(t + 1))
        y_log[t], r_log[t], u_log[t], al_log[t] = y, ref.at(t), res.u, res.alpha
        th_log[t] = res.arma
        y = plant.step(res.u)
        if not math.isfinite(y) or abs(y) > 1e12:
            finite = False
            y_log[t + 1 :] = np.nan
            break
    w = ctl.pole_shift.last_w
    F = np.array([1.0, w[0], w[1]])
    G = np.array([w[2], w[3], w[4]])
    cl = _closed_loop_poles(a, b, F, G)
    ol = plant.poles()
    err = (y_log - r_log)[TRACKING_START:]
    ran = al_log[np.isfinite(al_log)]
    metrics = {
        "rms_tracking_error": float(np.sqrt(np.mean(err**2))) if finite else math.inf,
        "max_abs_output": float(np.max(np.abs(u_log))),
        "closed_loop_stable": bool(finite and cl and max(abs(p) for p in cl) < 1.0),
        "open_loop_poles": [[p.real, p.imag] for p in ol],
        "alpha_mean": float(np.mean(ran)) if ran.size else math.nan,
        "steps": int(steps),
    }
    return ArmaStudyResult(
        a, b, y_log, r_log, u_log, al_log, th_log, (F, G), cl, ol, plant.zeros(), metrics
    )


def run_linear_example(seed: int = 0, steps: int = 1000) -> ArmaStudyResult:
    """The linear example of eq. 3.46 with 2 % noise and a ±1 square wave (Figs 3.2-3.3)."""
    return run_arma_study(
        LINEAR_EXAMPLE_A, LINEAR_EXAMPLE_B, 0.02, Reference("square", 50), steps, seed
    )


def write_json(result: ArmaStudyResult, path: str | Path) -> None:
    """Write the metrics as JSON (the documented keys; a non-finite number is written null)."""
    fileio.write_json(path, result.metrics)

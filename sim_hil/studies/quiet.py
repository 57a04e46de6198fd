"""Long quiet operation followed by a disturbance: does the identifier survive and re-converge?

Scenario (all at 20 Hz, lock-step):

1. **Learning**, 60 s: a PSS-like ARMA plant (a 1.4 Hz mode with 5 % damping and a real pole,
   :data:`PSS_A`, :data:`PSS_B`) under the APSS, kicked every 10 s (0.05 added to the plant's
   output state, so the kick excites its dynamics).
2. **Quiet**, ``hours`` of operation with white noise of 1e-6 pu only and no excitation: the
   phase in which plain RLS with λ < 1 winds its covariance up.
3. **Disturbance** at the end of the quiet phase: the plant moves to a new operating point
   (the mode goes to 1.2 Hz, 3 % damping, input gain +30 %) and an output impulse of 0.05 pu
   kicks it.

Re-convergence (the time reported as ``reconverge_s``) is the first time after the
disturbance from which the identified model's *one-step prediction of the new plant* stays
good: the RMS, over a 0.5 s window, of (model prediction − true noise-free plant
prediction) is below 10 % of the RMS of y in the same window, for the rest of the record.
This judges the model on the data the controller actually sees, which is what the pole-shift
law uses, rather than on parameter values that closed-loop data need not pin down.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from firmware_py.config import ControllerConfig, IdentifierConfig, PoleShiftConfig, WarmupOutput
from firmware_py.controller import Controller, ControllerState, Status
from sim_hil.models.arma import ArmaPlant


def _mode_plant(
    f_hz: float, zeta: float, real_pole: float, h: float = 0.05
) -> tuple[float, float, float]:
    """a1..a3 of a plant with one oscillatory mode (f_hz, zeta) and one real pole."""
    wn = 2 * math.pi * f_hz
    s = complex(-zeta * wn, wn * math.sqrt(1 - zeta * zeta))
    z = np.exp(s * h)
    coeffs = np.real(np.poly([z, z.conjugate(), real_pole]))
    return float(coeffs[1]), float(coeffs[2]), float(coeffs[3])


PSS_A = _mode_plant(1.4, 0.05, 0.8)
PSS_B = (0.05, 0.03, 0.01)
NEW_A = _mode_plant(1.2, 0.03, 0.8)
NEW_B = (0.065, 0.039, 0.013)

FS = 20.0
LEARN_S = 60.0
AFTER_S = 10.0
WINDOW_S = 0.5


@dataclass(frozen=True)
class QuietRunResult:
    """Outcome of :func:`run_quiet_then_disturb`."""

    hours: float
    steps: int
    all_finite: bool
    max_trace_p: float
    max_eig_p_end_quiet: float
    y_rms_end_quiet: float
    frozen_fraction_quiet: float
    p_bound: float
    reconverge_s: float
    final_arma: tuple[float, ...]
    u_max_abs: float
    state_after: str

    def as_dict(self) -> dict[str, object]:
        """Plain data for JSON."""
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


def quiet_controller_config(law: str = "product") -> ControllerConfig:
    """PSS defaults, except: no washout (the ARMA output is already ΔP) and a b1 prior.

    ``law``: ``product`` (the default pole-shift law) or ``thesis``
    (:meth:`~firmware_py.config.PoleShiftConfig.thesis` with α ≥ 0.5 α_s).
    """
    if law not in ("product", "thesis"):
        raise ValueError(f"law must be 'product' or 'thesis', got {law!r}")
    return ControllerConfig(
        washout_s=0.0,
        warmup_output=WarmupOutput.ZERO,
        identifier=IdentifierConfig(b0=(0.05, 0.0, 0.0), sigma0=1e-3),
        pole_shift=(
            PoleShiftConfig() if law == "product" else PoleShiftConfig.thesis(alpha_min_ratio=0.5)
        ),
    )


def run_quiet_then_disturb(
    hours: float, seed: int = 0, progress_every: int = 0, law: str = "product"
) -> QuietRunResult:
    """Run the scenario in the module docstring; ``hours`` of quiet operation.

    ``progress_every`` > 0 prints a progress line every that many steps; ``law`` as in
    :func:`quiet_controller_config`.
    """
    cfg = quiet_controller_config(law)
    ctl = Controller(cfg)
    plant = ArmaPlant(PSS_A, PSS_B, noise=1e-6, seed=seed)
    n_learn = int(LEARN_S * FS)
    n_quiet = int(hours * 3600 * FS)
    n_after = int(AFTER_S * FS)
    y = 0.0
    finite = True
    max_trace = 0.0
    u_max = 0.0
    tail = max(1, min(n_quiet, int(600 * FS)))  # the last 10 minutes of the quiet phase
    y_sq = 0.0
    frozen = 0
    for t in range(n_learn + n_quiet):
        r = ctl.step(y)
        if t >= n_learn:
            frozen += bool(r.flags & Status.IDENT_LOW_EXCITATION)
            if t >= n_learn + n_quiet - tail:
                y_sq += y * y
        u_max = max(u_max, abs(r.u))
        if not math.isfinite(r.u):
            finite = False
        y = plant.step(r.u)
        if t < n_learn and t % 200 == 20:
            y = plant.kick(0.05)
        if t % 1000 == 0:
            tr = float(np.trace(ctl.identifier.P))
            finite &= math.isfinite(tr)
            max_trace = max(max_trace, tr)
        if progress_every and (t + 1) % progress_every == 0:
            print(f"  quiet run: {(t + 1) / FS / 3600:.2f} h simulated", flush=True)
    eig_end = float(np.max(np.linalg.eigvalsh(ctl.identifier.P)))
    # Disturbance: new operating point and a kick.
    plant.a, plant.b = NEW_A, NEW_B
    y = plant.kick(0.05)
    ys: list[float] = []
    errs: list[float] = []
    a_new, b_new = NEW_A, NEW_B
    for _ in range(n_after):
        # histories before this step: y(t−1..t−3) and u(t−1..t−3)
        y1, y2, y3 = ctl._y[0], ctl._y[1], ctl._y[2]
        u1, u2, u3 = ctl._u[0], ctl._u[1], ctl._u[2]
        r = ctl.step(y)
        u_max = max(u_max, abs(r.u))
        finite &= math.isfinite(r.u) and all(math.isfinite(v) for v in r.arma)
        # the model's a-priori prediction of y(t) against the true plant's (noise-free) one
        true_pred = (
            -a_new[0] * y1
            - a_new[1] * y2
            - a_new[2] * y3
            + b_new[0] * u1
            + b_new[1] * u2
            + b_new[2] * u3
        )
        errs.append(y - r.error - true_pred if math.isfinite(r.error) else math.inf)
        ys.append(y)
        y = plant.step(r.u)
    tr = float(np.trace(ctl.identifier.P))
    finite &= math.isfinite(tr)
    max_trace = max(max_trace, tr)
    w = int(WINDOW_S * FS)
    e = np.asarray(errs)
    yy = np.asarray(ys)
    good = np.zeros(n_after - w + 1, dtype=bool)
    for i in range(n_after - w + 1):
        seg_e, seg_y = e[i : i + w], yy[i : i + w]
        rms_y = float(np.sqrt(np.mean(seg_y**2)))
        good[i] = bool(np.all(np.isfinite(seg_e))) and (
            float(np.sqrt(np.mean(seg_e**2))) <= 0.1 * rms_y + 1e-5
        )
    reconverge = math.inf
    for i in range(len(good)):
        if good[i:].all():
            reconverge = (i + w) / FS
            break
    return QuietRunResult(
        hours=hours,
        steps=n_learn + n_quiet + n_after,
        all_finite=finite,
        max_trace_p=max_trace,
        max_eig_p_end_quiet=eig_end,
        y_rms_end_quiet=math.sqrt(y_sq / tail),
        frozen_fraction_quiet=frozen / max(1, n_quiet),
        p_bound=cfg.identifier.p_max,
        reconverge_s=reconverge,
        final_arma=tuple(float(v) for v in ctl.identifier.arma()),
        u_max_abs=u_max,
        state_after=r.state.value if r.state is not ControllerState.ACTIVE else "active",
    )

"""Exact vs Newton optimiser and the α interval's lower end on the PSS-like ARMA plant.

Usage: python benchmarks/alpha_interval.py

Plant of sim_hil/studies/quiet.py with noise 1e-4, kicked by 0.05 every 30 s, 150 s in all;
the metrics are over the 29 s after the last kick. This is the measurement behind the
default ``pole_shift.alpha_min_ratio = 0.5`` (README, "Deviations").
"""

from __future__ import annotations

import dataclasses

import numpy as np

from firmware_py.config import ControllerConfig
from firmware_py.controller import Controller
from sim_hil.models.arma import ArmaPlant
from sim_hil.studies.quiet import PSS_A, PSS_B, quiet_controller_config

STEPS = 3000
KICK_EVERY = 600
LAST = slice(2420, 3000)


def _run(cfg: ControllerConfig | None) -> tuple[np.ndarray, np.ndarray]:
    ctl = Controller(cfg) if cfg is not None else None
    plant = ArmaPlant(PSS_A, PSS_B, noise=1e-4, seed=0)
    y, ys, us = 0.0, np.zeros(STEPS), np.zeros(STEPS)
    for t in range(STEPS):
        u = ctl.step(y).u if ctl is not None else 0.0
        y = plant.step(u)
        if t % KICK_EVERY == 20:
            y = plant.kick(0.05)
        ys[t], us[t] = y, u
    return ys, us


def _row(label: str, ys: np.ndarray, us: np.ndarray) -> None:
    y, u = ys[LAST], us[LAST]
    print(
        f"{label:26s} y RMS {np.sqrt(np.mean(y**2)):.4f}  peak {np.max(np.abs(y)):.3f}  "
        f"IAE {np.sum(np.abs(y)) * 0.05:.4f}  at limit {np.mean(np.abs(u) > 0.0999):.0%}"
    )


def main() -> None:
    base = quiet_controller_config()
    for ratio in (-1.0, 0.0, 0.5):
        for opt in ("exact", "newton"):
            ps = dataclasses.replace(base.pole_shift, alpha_min_ratio=ratio, optimizer=opt)
            _row(f"{opt} ratio={ratio:+.1f}", *_run(dataclasses.replace(base, pole_shift=ps)))
    _row("open loop (no PSS)", *_run(None))


if __name__ == "__main__":
    main()

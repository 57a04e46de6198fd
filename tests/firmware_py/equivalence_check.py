"""Script check: Controller.step() now vs the numpy implementation before the plain-float rewrite.

Usage: python tests/firmware_py/equivalence_check.py [--rev 829bb15] [--sensitivity]

Not a pytest test: it needs the git history. The package ``firmware_py`` at ``--rev`` is
extracted to a temporary directory as ``firmware_py_ref`` and run side by side with the
working tree's ``firmware_py``.

State-synchronised one-step comparison: the reference controller runs each closed loop;
before every step the current controller is loaded with the reference's whole state
(identifier θ and P, the latter projected onto the rank-6 form; λ; histories; washout and
CPSS states; counters; the pole shift's previous α), and both take the same input. A
difference is then what one step of the new code computes differently, not the loop's
amplification of it: these loops are chaotic at the rounding level (``--sensitivity``
shows the reference against itself with one sample nudged by 1e-15).

Pass: at every step flags and state equal and |Δu| ≤ 1e-9 · max(|u|, 1e-3 · u_max).
Exit status 1 otherwise.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import math
import subprocess
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from firmware_py import config as ncfg
from firmware_py.controller import Controller
from firmware_py.identifier import BASIS
from sim_hil.models.arma import LINEAR_EXAMPLE_A, LINEAR_EXAMPLE_B, ArmaPlant
from sim_hil.studies.arma import Reference, arma_study_controller_config
from sim_hil.studies.quiet import PSS_A, PSS_B, quiet_controller_config

REPO = Path(__file__).resolve().parents[2]
_UPPER = np.triu_indices(6)


def load_reference(rev: str, into: Path) -> ModuleType:
    """``firmware_py.controller`` at git revision ``rev``, importable as ``firmware_py_ref``."""
    pkg = into / "firmware_py_ref"
    pkg.mkdir()
    names = subprocess.run(
        ["git", "-C", str(REPO), "ls-tree", "--name-only", rev, "firmware_py/"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.split()
    for name in names:
        if not name.endswith(".py"):
            continue
        text = subprocess.run(
            ["git", "-C", str(REPO), "show", f"{rev}:{name}"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout
        (pkg / Path(name).name).write_text(text.replace("firmware_py", "firmware_py_ref"))
    sys.path.insert(0, str(into))
    return importlib.import_module("firmware_py_ref.controller")


def sync(new: Controller, ref: Any) -> None:
    """Load ``new`` with the state of the reference controller ``ref``."""
    for k in (
        "cycle",
        "_primed",
        "_raw",
        "_clean",
        "_n_invalid",
        "_n_valid",
        "_failsafe",
        "_external_degrade",
    ):
        setattr(new, k, getattr(ref, k))
    new._y, new._u, new.counters = list(ref._y), list(ref._u), dict(ref.counters)
    if ref._washout is not None and new._washout is not None:
        new._washout.s1, new._washout.s2 = ref._washout.s1, ref._washout.s2
    for sn, so in zip(new.cpss.sections, ref.cpss.sections, strict=True):
        sn.s1, sn.s2 = so.s1, so.s2
    new.cpss.saturated = ref.cpss.saturated
    ri, ni = ref.identifier, new.identifier
    ni._set_theta(ri.theta)
    S = BASIS.T @ (0.5 * (ri.P + ri.P.T)) @ BASIS
    ni._S = tuple(float(v) for v in (0.5 * (S + S.T))[_UPPER])
    ni.lam, ni.updates = ri.lam, ri.updates
    new.pole_shift._alpha_prev = ref.pole_shift._alpha_prev


Fault = Callable[[float, bool, float], tuple[Any, bool, float]]


@dataclasses.dataclass
class Case:
    name: str
    config: ncfg.ControllerConfig
    plant: Callable[[], ArmaPlant]
    steps: int
    kick_every: int = 100
    kick_at: int = 10
    reference: Reference | None = None
    faults: dict[int, Fault] = dataclasses.field(default_factory=dict)


def _bad(v: Any) -> Fault:
    return lambda m, ok, yr: (v, ok, yr)


def cases() -> list[Case]:
    pss = quiet_controller_config()
    newton = dataclasses.replace(
        pss, pole_shift=dataclasses.replace(pss.pole_shift, optimizer="newton")
    )
    faults: dict[int, Fault] = {
        500: _bad(math.nan),
        700: _bad(math.inf),
        701: _bad(-math.inf),
        900: _bad(1e300),
        1100: lambda m, ok, yr: (m, False, yr),
        1300: lambda m, ok, yr: (m, ok, math.nan),
        1500: _bad(True),
        1700: _bad("x"),
    }
    faults.update({t: _bad(math.nan) for t in range(2000, 2030)})
    narrow = dataclasses.replace(arma_study_controller_config(), u_min=-0.5, u_max=0.5)
    tight = dataclasses.replace(
        pss, identifier=dataclasses.replace(pss.identifier, theta_limit=1.9)
    )
    out = [
        Case("benchmark loop, exact", pss, lambda: ArmaPlant(PSS_A, PSS_B, 1e-3, 0), 20_400),
        Case("benchmark loop, newton", newton, lambda: ArmaPlant(PSS_A, PSS_B, 1e-3, 0), 5_000),
    ]
    for seed in range(4):
        out.append(
            Case(
                f"linear example, seed {seed}",
                arma_study_controller_config(),
                lambda seed=seed: ArmaPlant(LINEAR_EXAMPLE_A, LINEAR_EXAMPLE_B, 0.02, seed),
                1000,
                kick_every=0,
                reference=Reference("square", 50),
            )
        )
    out += [
        Case(
            "quiet, noise 1e-6 (frozen)",
            pss,
            lambda: ArmaPlant(PSS_A, PSS_B, 1e-6, 3),
            4000,
            kick_every=200,
            kick_at=20,
        ),
        Case(
            "PSS defaults + bad samples",
            ncfg.ControllerConfig(),
            lambda: ArmaPlant(PSS_A, PSS_B, 1e-3, 1),
            4000,
            faults=faults,
        ),
        Case(
            "narrow limits ±0.5",
            narrow,
            lambda: ArmaPlant((-1.6, 0.9, -0.2), (0.05, 0.03, -0.01), 0.02, 7),
            2000,
            kick_every=0,
            reference=Reference("square", 40),
        ),
        Case("θ bound hit, resets", tight, lambda: ArmaPlant(PSS_A, PSS_B, 1e-3, 8), 3000),
    ]
    return out


def shadow(ref_ctl: Any, case: Case) -> dict[str, float]:
    """Run ``case`` on the reference controller, stepping the new one from synced states."""
    ref = ref_ctl.Controller(
        ref_ctl.from_mapping(ref_ctl.ControllerConfig, ncfg.to_mapping(case.config))
    )
    new = Controller(case.config)
    plant = case.plant()
    floor = 1e-3 * case.config.u_max
    st = {"du": 0.0, "rel": 0.0, "dalpha": 0.0, "flags": 0.0, "state": 0.0}
    y = 0.0
    for t in range(case.steps):
        meas: Any = y
        valid, yr = True, case.reference.at(t + 1) if case.reference else 0.0
        if t in case.faults:
            meas, valid, yr = case.faults[t](meas, valid, yr)
        sync(new, ref)
        ro = ref.step(meas, valid=valid, y_ref=yr)
        rn = new.step(meas, valid=valid, y_ref=yr)
        du = abs(ro.u - rn.u)
        st["du"] = max(st["du"], du)
        st["rel"] = max(st["rel"], du / max(abs(ro.u), floor))
        if math.isnan(ro.alpha) != math.isnan(rn.alpha):
            st["dalpha"] = math.inf
        elif not math.isnan(ro.alpha):
            st["dalpha"] = max(st["dalpha"], abs(ro.alpha - rn.alpha))
        st["flags"] += int(ro.flags) != int(rn.flags)
        st["state"] += ro.state.value != rn.state.value
        y = plant.step(ro.u)
        if case.kick_every and t % case.kick_every == case.kick_at:
            y = plant.kick(0.05)
    return st


def sensitivity(ref_ctl: Any, eps: float) -> float:
    """max |Δu| of the reference benchmark loop against itself with y(137) nudged by ``eps``."""
    cfg = ref_ctl.from_mapping(ref_ctl.ControllerConfig, ncfg.to_mapping(quiet_controller_config()))
    runs = []
    for nudge in (0.0, eps):
        ctl, plant, y, us = ref_ctl.Controller(cfg), ArmaPlant(PSS_A, PSS_B, 1e-3, 0), 0.0, []
        for t in range(20_400):
            if t == 137:
                y *= 1.0 + nudge
            u = ctl.step(y).u
            us.append(u)
            y = plant.step(u)
            if t % 100 == 10:
                y = plant.kick(0.05)
        runs.append(np.array(us))
    return float(np.abs(runs[0] - runs[1]).max())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--rev", default="829bb15", help="git revision of the reference code")
    ap.add_argument("--sensitivity", action="store_true", help="also run the nudge experiment")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        ref_ctl = load_reference(args.rev, Path(tmp))
        ref_ctl.from_mapping = importlib.import_module("firmware_py_ref.config").from_mapping
        print(f"reference: firmware_py at {args.rev}; one-step comparison, synced state")
        print(f"{'case':30s} {'steps':>6s} {'max|Δu|':>9s} {'rel':>9s} {'max|Δα|':>9s} flags state")
        ok = True
        for case in cases():
            st = shadow(ref_ctl, case)
            print(
                f"{case.name:30s} {case.steps:6d} {st['du']:9.2e} {st['rel']:9.2e} "
                f"{st['dalpha']:9.2e} {int(st['flags']):5d} {int(st['state']):5d}"
            )
            ok &= st["rel"] <= 1e-9 and st["flags"] == 0 and st["state"] == 0
        if args.sensitivity:
            for eps in (1e-15, 1e-13):
                print(
                    f"reference vs itself, y(137) nudged by {eps:g}: "
                    f"max |Δu| over 20 400 steps {sensitivity(ref_ctl, eps):.2e} pu"
                )
    print("PASS" if ok else "FAIL", "(|Δu| ≤ 1e-9·max(|u|, 1e-3·u_max), flags and state equal)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())

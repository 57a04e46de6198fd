"""The C anchor of benchmarks/step_time.py computes what Controller.step computes (issue 13).

``benchmarks/anchors/controller_step.c`` is a plain-C port of the order-3 APSS step; the
benchmark times it beside the Python step, so it must do the same work. Here both run from
the same initial state on the same measurements: the Python controller closes the loop on
the plant, and the C port is fed the same y sequence (open-loop replay, so a difference
cannot feed back into the plant). Per step the outputs must agree to
``1e-9·max(|u|, 1e-3·u_max)``, and the status flags and state exactly. Measured (gcc 12,
x86-64, glibc): bit for bit (max |Δu| = 0) on the benchmark's configuration and every other
case but one; the thesis's law on the PSS-like plant differs by at most 2.8e-15 in u (1.5e-12
of the scale), since λ of its shift 'all' comes through math.hypot, which CPython computes
itself and the port takes from libm. The tolerance leaves room for a compiler or libm that
rounds differently.

Skipped, with the reason, when the machine has no C compiler.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import math
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
import pytest

from firmware_py.config import ControllerConfig, WarmupOutput
from firmware_py.controller import Controller
from sim_hil.models.arma import LINEAR_EXAMPLE_A, LINEAR_EXAMPLE_B, ArmaPlant
from sim_hil.studies.quiet import PSS_A, PSS_B, quiet_controller_config

ROOT = Path(__file__).resolve().parents[2]


def _load_driver() -> ModuleType:
    name = "fln_apss_c_anchor"
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(
        name, ROOT / "benchmarks" / "anchors" / "c_controller.py"
    )
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


drv = _load_driver()
if drv.find_compiler() is None:
    pytest.skip(
        "no C compiler ($CC, cc, gcc or clang): the C anchor cannot be built",
        allow_module_level=True,
    )

REL_TOL = 1e-9
"""Per step |u_py − u_c| ≤ REL_TOL·max(|u_py|, 1e-3·u_max)."""


def _ps(cfg: ControllerConfig, **changes: Any) -> ControllerConfig:
    return dataclasses.replace(cfg, pole_shift=dataclasses.replace(cfg.pole_shift, **changes))


def _replay(
    cfg: ControllerConfig,
    a: tuple[float, float, float] = PSS_A,
    b: tuple[float, float, float] = PSS_B,
    steps: int = 1500,
    invalid_every: int = 0,
    c_config: ControllerConfig | None = None,
) -> dict[str, Any]:
    """Python in closed loop on the ARMA plant of benchmarks/step_time.py (noise 1e-3,
    kicked by 0.05 every 100 steps); the C port fed the same (y, valid) sequence."""
    ctl = Controller(cfg)
    cport = drv.CController(c_config or cfg)
    plant = ArmaPlant(a, b, noise=1e-3, seed=0)
    y = 0.0
    u_py = np.empty(steps)
    u_c = np.empty(steps)
    flag_diff = state_diff = unported = active = 0
    for t in range(steps):
        valid = not (invalid_every and t > 100 and t % invalid_every < 5)
        r = ctl.step(y, valid)
        c = cport.step(y, valid)
        u_py[t], u_c[t] = r.u, c.u
        flag_diff += int(r.flags) != (c.flags & ~drv.UNPORTED)
        state_diff += r.state.value != c.state
        unported += bool(c.flags & drv.UNPORTED)
        active += c.state == "active"
        y = plant.step(r.u)
        if t % 100 == 10:
            y = plant.kick(0.05)
    scale = np.maximum(np.abs(u_py), 1e-3 * cfg.u_max)
    err = np.abs(u_py - u_c)
    return {
        "max_abs": float(err.max()),
        "worst_ratio": float((err / scale).max()),
        "flag_diff": flag_diff,
        "state_diff": state_diff,
        "unported": unported,
        "active": active,
    }


def _assert_agrees(res: dict[str, Any]) -> None:
    assert res["unported"] == 0, res
    assert res["worst_ratio"] <= REL_TOL, res
    assert res["flag_diff"] == 0, res
    assert res["state_diff"] == 0, res


def test_the_benchmark_configuration_agrees() -> None:
    """step_time.py's configuration (quiet_controller_config, order 3, exact): ≥ 500 ACTIVE
    steps, u within REL_TOL (measured: identical)."""
    res = _replay(quiet_controller_config(), steps=2000)
    assert res["active"] >= 500, res
    _assert_agrees(res)


@pytest.mark.parametrize(
    ("label", "cfg", "plant", "invalid_every"),
    [
        # the guard's fallback (_guard_polys, admissible_cubic, best_over) several hundred
        # times in 1500 steps; the one-step criterion of eq. 4.20
        (
            "guard",
            _ps(
                quiet_controller_config(),
                f_root_max=0.6,
                criterion="thesis",
                alpha_min_ratio=-1.0,
                alpha_slew=math.inf,
            ),
            (PSS_A, PSS_B),
            0,
        ),
        (
            "guard-unguarded",
            _ps(quiet_controller_config(), f_root_max=0.3, no_stable_f="unguarded"),
            (PSS_A, PSS_B),
            0,
        ),
        # three real poles: shift.py's _product3 and NO_MODE
        ("real-poles", quiet_controller_config(), ((-1.5, 0.62, -0.08), PSS_B), 0),
        # washout, CPSS during warm-up, bursts of invalid samples (held, FAILSAFE, recovery)
        (
            "washout-invalid",
            dataclasses.replace(
                quiet_controller_config(), washout_s=3.0, warmup_output=WarmupOutput.CPSS
            ),
            (PSS_A, PSS_B),
            400,
        ),
        # the unstable linear example: identifier divergence, reset and FAILSAFE
        ("diverges", quiet_controller_config(), (LINEAR_EXAMPLE_A, LINEAR_EXAMPLE_B), 0),
        ("product-defaults", ControllerConfig(), (PSS_A, PSS_B), 0),
        # the thesis's law: shift 'all' (max_root_modulus), one-step criterion, no guard
        ("thesis-law", quiet_controller_config("thesis"), (PSS_A, PSS_B), 0),
        (
            "thesis-law-real-poles",
            quiet_controller_config("thesis"),
            ((-1.5, 0.62, -0.08), PSS_B),
            0,
        ),
    ],
)
def test_other_branches_agree(
    label: str,
    cfg: ControllerConfig,
    plant: tuple[tuple[float, float, float], tuple[float, float, float]],
    invalid_every: int,
) -> None:
    """Branches of the port that the benchmark's run does not reach agree as well."""
    res = _replay(cfg, plant[0], plant[1], invalid_every=invalid_every)
    _assert_agrees(res)


def test_the_comparison_sees_a_small_difference() -> None:
    """The check is sharp: a C port whose σ of eq. 3.27 is off by one part in 1e6 fails it."""
    cfg = quiet_controller_config()
    wrong = _ps(cfg, sigma=cfg.pole_shift.sigma * (1.0 + 1e-6))
    res = _replay(cfg, steps=1000, c_config=wrong)
    assert res["worst_ratio"] > REL_TOL, res


@pytest.mark.parametrize(
    "cfg",
    [
        _ps(
            quiet_controller_config(),
            optimizer="newton",
            criterion="thesis",
            shift="all",
            f_root_max=math.inf,
        ),
        dataclasses.replace(
            quiet_controller_config(),
            identifier=dataclasses.replace(
                quiet_controller_config().identifier, order=4, b0=(0.05, 0.0, 0.0, 0.0)
            ),
        ),
    ],
    ids=["newton", "order-4"],
)
def test_paths_left_out_are_refused(cfg: ControllerConfig) -> None:
    """A configuration the port does not cover is refused, not run wrongly."""
    with pytest.raises(drv.UnsupportedConfig):
        drv.CController(cfg)

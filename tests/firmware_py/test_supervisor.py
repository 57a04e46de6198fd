"""The supervisor (``config.supervisor``, docs/apss.md "Supervisor"): the APSS is handed over
to its fallback when its own output says it is not damping, and comes back.

- Configuration: bad values name their field.
- No mode to shift: on a plant without an oscillatory pole the controller is never ACTIVE
  with ``PS_NO_MODE`` (output 0) for more than ``no_mode_periods`` in a row; without the
  supervisor it is (24 periods measured, seed 3).
- Growth and the doubling hold: with the identifier held at its model with b's sign
  flipped, on a lightly damped plant, the APSS drives the oscillation up every time it is
  back; each time the growth trigger hands over, and each hold is twice the one before, up to
  ``hold_max_periods``.
- The five-machine case that made this necessary (tests/sim_hil/test_supervisor_grid.py), and
  wrong models forced on the plants of the studies (tests/sim_hil/test_supervisor_wrong_model.py).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from firmware_py.config import ControllerConfig, SupervisorConfig, WarmupOutput, from_mapping
from firmware_py.controller import Controller, ControllerState, Status
from firmware_py.errors import ConfigError
from sim_hil.models.arma import ArmaPlant
from sim_hil.studies.forced_model import ForcedController


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"limit_periods": 0}, "supervisor.limit_periods"),
        ({"bias_fraction": 0.0}, "supervisor.bias_fraction"),
        ({"bias_fraction": 1.5}, "supervisor.bias_fraction"),
        ({"bias_periods": 0}, "supervisor.bias_periods"),
        ({"return_periods": 0}, "supervisor.return_periods"),
        ({"growth_ratio": 1.0}, "supervisor.growth_ratio"),
        ({"growth_half_cycles": 0}, "supervisor.growth_half_cycles"),
        ({"growth_output_fraction": 1.5}, "supervisor.growth_output_fraction"),
        ({"hold_max_periods": 0}, "supervisor.hold_max_periods"),
    ],
)
def test_bad_settings_name_the_field(changes: dict[str, float], field: str) -> None:
    with pytest.raises(ConfigError) as err:
        SupervisorConfig(**changes)  # type: ignore[arg-type]
    assert err.value.field == field


def test_fallback_from_yaml_is_checked() -> None:
    cfg = from_mapping(ControllerConfig, {"supervisor": {"fallback": "zero"}})
    assert cfg.supervisor.fallback is WarmupOutput.ZERO
    with pytest.raises(ConfigError) as err:
        from_mapping(ControllerConfig, {"supervisor": {"fallback": "apss"}})
    assert err.value.field == "supervisor.fallback"


def _real_poles_run(enabled: bool) -> tuple[list[bool], list[ControllerState], list[bool], int]:
    c = np.real(np.poly([0.6, 0.4, 0.2]))  # no oscillatory pole: nothing to shift
    plant = ArmaPlant((float(c[1]), float(c[2]), float(c[3])), (0.3, 0.1, 0.05), 0.02, seed=3)
    ctl = Controller(ControllerConfig(supervisor=SupervisorConfig(enabled=enabled)))
    no_mode, states, handed = [], [], []
    u_prev = 0.0
    for _ in range(1500):
        r = ctl.step(plant.output)
        no_mode.append(bool(r.flags & Status.PS_NO_MODE))
        states.append(r.state)
        handed.append(bool(r.flags & Status.SUPERVISOR))
        assert abs(r.u - u_prev) <= ctl.config.rate_limit * ctl.config.period_s + 1e-12
        u_prev = r.u
        plant.step(r.u)
    return no_mode, states, handed, ctl.counters["supervisor_handovers"]


def _longest_active_no_mode(no_mode: list[bool], states: list[ControllerState]) -> int:
    runs = [
        len(list(g))
        for key, g in itertools.groupby(zip(no_mode, states, strict=True))
        if key == (True, ControllerState.ACTIVE)
    ]
    return max(runs, default=0)


def test_never_active_without_a_mode_for_longer_than_the_bound() -> None:
    bound = SupervisorConfig().no_mode_periods
    no_mode, states, handed, handovers = _real_poles_run(enabled=True)
    assert _longest_active_no_mode(no_mode, states) <= bound
    assert handovers >= 1 and any(handed)
    # handed over means DEGRADED, and it came back to ACTIVE afterwards
    assert all(s is ControllerState.DEGRADED for s, h in zip(states, handed, strict=True) if h)
    last = max(i for i, h in enumerate(handed) if h)
    assert ControllerState.ACTIVE in states[last + 1 :]
    # without the supervisor the same run sits ACTIVE at 0 output for longer
    no_mode0, states0, handed0, _ = _real_poles_run(enabled=False)
    assert _longest_active_no_mode(no_mode0, states0) > bound
    assert not any(handed0)


def test_a_model_with_b_flipped_is_handed_over_each_time_and_the_hold_doubles() -> None:
    r, th = 0.97, 2.0 * math.pi / 20.0  # a 1 Hz pair of radius 0.97 at 20 Hz, and 0.5
    c = np.real(np.poly([r * np.exp(1j * th), r * np.exp(-1j * th), 0.5]))
    plant = ArmaPlant((float(c[1]), float(c[2]), float(c[3])), (0.3, 0.1, 0.05), 0.02, seed=3)
    sv = SupervisorConfig(enabled=True)
    # from 20 s on the identifier holds its model with b's sign flipped
    ctl = ForcedController(ControllerConfig(supervisor=sv), "b", from_s=20.0)
    handed: list[bool] = []
    for _ in range(6000):
        res = ctl.step(plant.output)
        assert math.isfinite(res.u)
        handed.append(bool(res.flags & Status.SUPERVISOR))
        plant.step(res.u)
    assert not any(handed[:400])  # the right model is never handed over
    stretches = [len(list(g)) for key, g in itertools.groupby(handed) if key]
    assert ctl.counters["supervisor_growth"] == len(stretches) >= 4
    assert ctl.supervisor_reason == "growth"
    for k, n in enumerate(stretches[:-1]):  # the last may be cut by the end of the run
        assert n >= min(sv.hold_periods * 2**k, sv.hold_max_periods)
    assert max(stretches[:-1]) <= sv.hold_max_periods + 400  # bounded: hold + a clean 2 s wait
    # back ACTIVE, the APSS drives the oscillation up again within 2 s each time
    active = [len(list(g)) for key, g in itertools.groupby(handed[400:]) if not key]
    assert max(active) <= 40

"""The supervisor (``config.supervisor``, docs/apss.md "Supervisor"): the APSS is handed over
to its fallback when its own output says it is not damping, and comes back.

- Configuration: bad values name their field.
- No mode to shift: on a plant without an oscillatory pole the controller is never ACTIVE
  with ``PS_NO_MODE`` (output 0) for more than ``no_mode_periods`` in a row; without the
  supervisor it is (24 periods measured, seed 3).
- The five-machine case that made this necessary (tests/sim_hil/test_supervisor_grid.py).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from firmware_py.config import ControllerConfig, SupervisorConfig, WarmupOutput, from_mapping
from firmware_py.controller import Controller, ControllerState, Status
from firmware_py.errors import ConfigError
from sim_hil.models.arma import ArmaPlant


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"limit_periods": 0}, "supervisor.limit_periods"),
        ({"bias_fraction": 0.0}, "supervisor.bias_fraction"),
        ({"bias_fraction": 1.5}, "supervisor.bias_fraction"),
        ({"bias_periods": 0}, "supervisor.bias_periods"),
        ({"return_periods": 0}, "supervisor.return_periods"),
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

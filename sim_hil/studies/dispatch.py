"""Which study runner runs a scenario: :func:`runner_for`.

Apart from :mod:`sim_hil.studies.runner` (the single machine and the lock-step loop) and
:mod:`sim_hil.studies.runner_mm` (the five machines, built on the first), so that neither of
them has to import the other back.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

from firmware_py.errors import ScenarioError
from sim_hil.scenarios import Scenario
from sim_hil.studies.oracle import ORACLE_KINDS, iae_runner, oracle_scale
from sim_hil.studies.results import RunResult
from sim_hil.studies.runner import PSS_KINDS, run_smib
from sim_hil.studies.runner_mm import run_multimachine

__all__ = ["PSS_KINDS", "Runner", "runner_for"]

Runner = Callable[..., RunResult]


def runner_for(scenario: Scenario) -> Runner:
    """The run function for the scenario's system (``smib`` or ``five-machine``).

    Raises
    ------
    ScenarioError
        For a system no runner handles.
    """
    if scenario.system == "smib":
        return _with_oracles(run_smib)
    if scenario.system == "five-machine":
        return _with_oracles(run_multimachine)
    raise ScenarioError(f"{scenario.name}: system {scenario.system!r} is not supported yet")


def _with_oracles(base: Runner) -> Runner:
    """``base`` that also runs ``oracle-pss1a``/``oracle-pss2b``: the oracle's search
    (:func:`sim_hil.studies.oracle.oracle_scale`, cached), then the tuned stabiliser with
    the best gain, labelled with the oracle's name."""

    def run(scenario: Scenario, pss: str, *args: Any, **kwargs: Any) -> RunResult:
        if pss not in ORACLE_KINDS:
            return base(scenario, pss, *args, **kwargs)
        # the oracle is the best fixed stabiliser of this operating point: tuned at it
        scenario = dataclasses.replace(scenario, tune_at=None)
        kind, scale = oracle_scale(scenario, pss, iae_runner(base))
        res = base(
            scenario, kind, *args, gain_scale=scale * kwargs.pop("gain_scale", 1.0), **kwargs
        )
        res.pss = pss
        return res

    return run

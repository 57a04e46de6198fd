"""The oracle: the best fixed gain of a tuned stabiliser for one scenario (``pss study tune``).

A fixed stabiliser is tuned once, at commissioning. The oracle retunes it for every scenario:
with the lead-lags of :mod:`sim_hil.studies.stabilisers` (tuned at the scenario's operating
point), it searches the gain that minimises the scenario's speed IAE (``iae_domega``) by
running the scenario. That is the "retuned at every operating point and for every
disturbance" stabiliser that no fixed PSS can be in service and that an adaptive one
promises to approach.

Search (bounded, on a log scale of the gain): the tuned gain times each of :data:`GRID`
(1/16 … 16 in steps of 2), then a golden-section search for :data:`REFINE_STEPS` steps
between the best grid point's neighbours. A run that loses synchronism or diverges counts as
an infinite IAE. The result is never worse than any grid point (it is the minimum over
everything evaluated, the grid included). Tolerance: the golden section narrows the bracket
(a factor 4 in gain) by 0.618 per step, to about 2 % of the gain after 10 steps.

The runs are serial in the calling process (13-21 runs of 0.05-1 s: Dask's start-up would
cost more than it saves; ``pss study run`` and the envelope already spread whole runs over
workers). The oracle's stabilisers ``oracle-pss1a`` and ``oracle-pss2b`` in ``pss study
run`` search once per scenario and run with the best gain (cached in the process).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from firmware_py.errors import ConfigError, SimulationError
from sim_hil.scenarios import Scenario

__all__ = [
    "GRID",
    "ORACLE_KINDS",
    "REFINE_STEPS",
    "OracleResult",
    "iae_runner",
    "oracle",
    "oracle_scale",
]

GRID: tuple[float, ...] = tuple(2.0**k for k in range(-4, 5))
"""Multiples of the tuned gain tried first (1/16 … 16)."""
REFINE_STEPS = 10
ORACLE_KINDS = {"oracle-pss1a": "pss1a-tuned", "oracle-pss2b": "pss2b"}
"""Oracle stabiliser → the tuned stabiliser whose gain it searches."""

_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


@dataclass
class OracleResult:
    """The oracle's search for one scenario (JSON-able by :meth:`as_json`)."""

    scenario: str
    kind: str
    """``pss1a-tuned`` or ``pss2b``."""
    scale: float
    """The best multiple of the tuned gain."""
    iae: float
    evaluations: list[tuple[float, float]] = field(default_factory=list)
    """(multiple of the tuned gain, speed IAE; inf: lost synchronism or diverged), in the
    order run."""
    tuned_iae: float = math.nan
    """The IAE at the tuned gain (multiple 1)."""
    tunings: list[dict[str, Any]] = field(default_factory=list)
    """The tuned settings the multiple applies to (one per unit)."""

    def as_json(self) -> dict[str, Any]:
        def fin(v: float) -> float | None:
            return v if math.isfinite(v) else None

        return {
            "scenario": self.scenario,
            "kind": self.kind,
            "scale": self.scale,
            "iae": fin(self.iae),
            "tuned_iae": fin(self.tuned_iae),
            "evaluations": [[s, fin(v)] for s, v in self.evaluations],
            "tunings": self.tunings,
        }


def iae_runner(runner: Callable[..., Any]) -> Callable[[Scenario, str, float], float]:
    """The oracle's ``run`` from a study runner (``run_smib``, ``run_multimachine``): the
    speed IAE of one run, infinite if it lost synchronism or diverged."""
    from sim_hil.studies.results import loss_of_synchronism

    def run(scenario: Scenario, kind: str, scale: float) -> float:
        try:
            r = runner(scenario, kind, gain_scale=scale)
        except SimulationError:
            return math.inf
        return math.inf if loss_of_synchronism(r) else float(r.metrics["iae_domega"])

    return run


def oracle(
    scenario: Scenario,
    kind: str,
    run: Callable[[Scenario, str, float], float],
    grid: Sequence[float] = GRID,
    refine: int = REFINE_STEPS,
    progress: Callable[[float, float], None] | None = None,
) -> OracleResult:
    """Search the gain multiple of stabiliser ``kind`` (``pss1a-tuned``, ``pss2b``) that
    minimises ``scenario``'s speed IAE (module docstring). ``run(scenario, kind, scale)``
    returns the IAE of one run (:func:`iae_runner` of the scenario's study runner);
    ``progress(scale, iae)`` is called after each.

    Raises
    ------
    ConfigError
        For an unknown kind, an empty grid, a non-positive multiple or ``refine < 0``.
    """
    if kind not in ORACLE_KINDS.values():
        raise ConfigError("pss", f"the oracle tunes {sorted(ORACLE_KINDS.values())}, got {kind!r}")
    scales = sorted(float(s) for s in grid)
    if not scales or scales[0] <= 0.0 or not all(math.isfinite(s) for s in scales):
        raise ConfigError("oracle.grid", f"needs positive finite multiples, got {list(grid)}")
    if refine < 0:
        raise ConfigError("oracle.refine", f"must be >= 0, got {refine}")
    evaluate = run
    seen: dict[float, float] = {}

    def f(scale: float) -> float:
        if scale not in seen:
            seen[scale] = evaluate(scenario, kind, scale)
            if progress is not None:
                progress(scale, seen[scale])
        return seen[scale]

    values = [f(s) for s in scales]
    i = min(range(len(scales)), key=lambda k: values[k])
    if refine and len(scales) > 1:
        lo = math.log(scales[max(0, i - 1)])
        hi = math.log(scales[min(len(scales) - 1, i + 1)])
        a, b = hi - _GOLDEN * (hi - lo), lo + _GOLDEN * (hi - lo)
        fa, fb = f(math.exp(a)), f(math.exp(b))
        for _ in range(refine - 2):
            if fa <= fb:
                hi, b, fb = b, a, fa
                a = hi - _GOLDEN * (hi - lo)
                fa = f(math.exp(a))
            else:
                lo, a, fa = a, b, fb
                b = lo + _GOLDEN * (hi - lo)
                fb = f(math.exp(b))
    best = min(seen, key=lambda s: seen[s])
    from sim_hil.studies.stabilisers import tunings_of

    return OracleResult(
        scenario=scenario.name,
        kind=kind,
        scale=best,
        iae=seen[best],
        evaluations=list(seen.items()),
        tuned_iae=seen.get(1.0, math.nan),
        tunings=[t.as_json() for t in tunings_of(scenario, kind)],
    )


_cache: dict[str, OracleResult] = {}
_lock = threading.Lock()


def oracle_scale(
    scenario: Scenario, oracle_kind: str, run: Callable[[Scenario, str, float], float]
) -> tuple[str, float]:
    """(tuned kind, best gain multiple) of ``oracle-pss1a``/``oracle-pss2b`` for
    ``scenario``, searched with ``run`` once per scenario and process."""
    kind = ORACLE_KINDS[oracle_kind]
    from sim_hil.scenarios import scenario_to_mapping

    key = repr((kind, scenario_to_mapping(scenario)))
    with _lock:
        hit = _cache.get(key)
    if hit is None:
        hit = oracle(scenario, kind, run)
        with _lock:
            _cache[key] = hit
    return kind, hit.scale

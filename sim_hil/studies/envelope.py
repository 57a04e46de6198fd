"""Operating-envelope sweeps: which operating points, and the sweep's definition.

A sweep is a base scenario (its plant, disturbance and duration) evaluated at many
operating points, each with the stabilisers ``pss`` (``none``, ``cpss``, ``apss``) and, for
the APSS, ``seeds`` commissioning seeds (scenario seed + 0 … N−1; the no-PSS and CPSS runs
do not depend on the seed and run once). A point is a mapping axis → value that replaces
fields of the base scenario's ``operating_point``:

single machine (:data:`SMIB_AXES`)
    ``P``, ``pf``, ``Q`` (replaces ``pf``/``leading``), ``Vt``, ``x_E`` and ``r_E`` (pu,
    **total**: both circuits in parallel; a base scenario without a tie starts from the
    thesis's 0.025 + j0.03 pu), ``governor`` (true/false).
five machines (:data:`MM_AXES`)
    ``load_scale`` (0.5-1.5), ``line_out`` (``none`` or a line, e.g. ``3-6``).

Points come from a grid (:func:`parse_axis`: ``P=0.3:1.0:8`` is 8 values from 0.3 to 1.0,
``line_out=none,3-6`` a list; the grid is the product, the first axis varying slowest) or a
YAML/JSON list of mappings (:func:`load_points_file`). The evaluation of one point is
:func:`sim_hil.studies.envelope_point.evaluate_point`; running the points on Dask and
resuming is :mod:`sim_hil.studies.envelope_run`.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from firmware_py.config import load_yaml
from firmware_py.errors import ConfigError
from sim_hil.models.operating_point import tie_total
from sim_hil.scenarios import (
    Scenario,
    scenario_from_mapping,
    scenario_to_mapping,
    smib_operating_point,
)

SMIB_AXES = ("P", "pf", "Q", "Vt", "x_E", "r_E", "governor")
MM_AXES = ("load_scale", "line_out")
BOOL_AXES = frozenset({"governor"})
TEXT_AXES = frozenset({"line_out"})
DEFAULT_GRIDS: dict[str, tuple[str, ...]] = {
    "smib": ("P=0.3:1.0:8", "x_E=0.05:0.8:8"),
    "five-machine": ("load_scale=0.8:1.2:5", "line_out=none,3-6"),
}
"""The grid of a sweep that names none (``pss study envelope SCENARIO``)."""
MAX_POINTS = 10_000
"""Most operating points in one sweep."""
MAX_AXIS_VALUES = 1000
MAX_SEEDS = 100

PointValue = float | bool | str | None


def axes_of(system: str) -> tuple[str, ...]:
    """The axes a sweep of ``system`` (``smib`` or ``five-machine``) can vary."""
    return SMIB_AXES if system == "smib" else MM_AXES


def _value(axis: str, text: str) -> PointValue:
    t = text.strip()
    if axis in BOOL_AXES:
        if t.lower() not in ("true", "false"):
            raise ConfigError(f"--grid {axis}", f"must be true or false, got {t!r}")
        return t.lower() == "true"
    if axis in TEXT_AXES:
        return None if t.lower() in ("none", "") else t
    try:
        v = float(t)
    except ValueError:
        raise ConfigError(f"--grid {axis}", f"not a number: {t!r}") from None
    if not math.isfinite(v):
        raise ConfigError(f"--grid {axis}", f"must be finite, got {t!r}")
    return v


def parse_axis(text: str, system: str) -> tuple[str, list[PointValue]]:
    """``AXIS=START:STOP:NUM`` (NUM values, both ends in) or ``AXIS=V1,V2,...``."""
    axis, sep, spec = text.partition("=")
    axis = axis.strip()
    if not sep or not spec.strip():
        raise ConfigError("--grid", f"expected AXIS=START:STOP:NUM or AXIS=V1,V2,..., got {text!r}")
    if axis not in axes_of(system):
        raise ConfigError(
            "--grid", f"unknown axis {axis!r} for {system} (axes: {', '.join(axes_of(system))})"
        )
    if ":" in spec:
        parts = spec.split(":")
        if len(parts) != 3 or axis in BOOL_AXES | TEXT_AXES:
            raise ConfigError(f"--grid {axis}", f"expected START:STOP:NUM, got {spec!r}")
        a, b = (_value(axis, p) for p in parts[:2])
        try:
            num = int(parts[2])
        except ValueError:
            raise ConfigError(
                f"--grid {axis}", f"NUM must be an integer, got {parts[2]!r}"
            ) from None
        if not 1 <= num <= MAX_AXIS_VALUES:
            raise ConfigError(f"--grid {axis}", f"NUM must be in [1, {MAX_AXIS_VALUES}], got {num}")
        assert isinstance(a, float) and isinstance(b, float)
        values: list[PointValue] = (
            [a] if num == 1 else [round(a + (b - a) * k / (num - 1), 12) for k in range(num)]
        )
    else:
        values = [_value(axis, p) for p in spec.split(",")]
        if len(values) > MAX_AXIS_VALUES:
            raise ConfigError(f"--grid {axis}", f"at most {MAX_AXIS_VALUES} values")
    return axis, values


def grid_points(axes: Sequence[tuple[str, Sequence[PointValue]]]) -> list[dict[str, PointValue]]:
    """The product of the axes, the first axis varying slowest."""
    names = [a for a, _ in axes]
    if len(set(names)) != len(names):
        raise ConfigError("--grid", f"an axis is given twice: {names}")
    n = math.prod(len(v) for _, v in axes)
    if n > MAX_POINTS:
        raise ConfigError("--grid", f"{n} points; at most {MAX_POINTS}")
    return [
        dict(zip(names, combo, strict=True)) for combo in itertools.product(*(v for _, v in axes))
    ]


def load_points_file(path: str | Path, system: str) -> list[dict[str, PointValue]]:
    """A YAML (or JSON) file ``points: [{AXIS: VALUE, ...}, ...]`` (or the bare list)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(str(p), f"cannot read: {exc.strerror or exc}") from exc
    if text.lstrip().startswith("["):
        try:
            data: Any = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ConfigError(str(p), f"not valid JSON: {exc}") from exc
    else:
        data = load_yaml(p).get("points")
    if not isinstance(data, list) or not data:
        raise ConfigError(f"{p}: points", "must be a non-empty list of mappings")
    if len(data) > MAX_POINTS:
        raise ConfigError(f"{p}: points", f"at most {MAX_POINTS} points, got {len(data)}")
    out: list[dict[str, PointValue]] = []
    for i, item in enumerate(data):
        if not isinstance(item, Mapping) or not item:
            raise ConfigError(f"{p}: points[{i}]", "must be a non-empty mapping")
        point: dict[str, PointValue] = {}
        for k, v in item.items():
            if k not in axes_of(system):
                raise ConfigError(
                    f"{p}: points[{i}].{k}", f"unknown axis (axes: {', '.join(axes_of(system))})"
                )
            if k in BOOL_AXES:
                if not isinstance(v, bool):
                    raise ConfigError(f"{p}: points[{i}].{k}", f"must be true or false, got {v!r}")
            elif k in TEXT_AXES:
                if v is not None and not isinstance(v, str):
                    raise ConfigError(f"{p}: points[{i}].{k}", f"must be a string, got {v!r}")
                v = None if v in (None, "none") else v
            elif isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ConfigError(f"{p}: points[{i}].{k}", f"must be a finite number, got {v!r}")
            else:
                v = float(v)
            point[k] = v
        out.append(point)
    return out


def point_operating_point(base: Scenario, values: Mapping[str, PointValue]) -> dict[str, Any]:
    """The base scenario's ``operating_point`` with the point's values put in."""
    op = dict(base.operating_point)
    if base.system != "smib":
        for k, v in values.items():
            if k == "line_out" and v is None:
                op.pop("line_out", None)
            else:
                op[k] = v
        return op
    if "x_E" in values or "r_E" in values:
        tie = smib_operating_point(op, f"{base.name}: operating_point").tie
        r_e, x_e = tie_total(tie) if tie is not None else (0.025, 0.03)
        op.update({"x_E": x_e, "r_E": r_e, "tie": "total"})
    if "Q" in values:
        op.pop("pf", None)
        op.pop("leading", None)
    if "pf" in values:
        op.pop("Q", None)
    op.update(values)
    return op


def point_scenario(base: Scenario, values: Mapping[str, PointValue], index: int) -> Scenario:
    """The base scenario at one operating point, named ``<base>-p<index>``.

    Raises
    ------
    ScenarioError
        If the point's values are not a valid operating point (names the field).
    """
    data = scenario_to_mapping(base)
    data["operating_point"] = point_operating_point(base, values)
    data["name"] = f"{base.name[:50]}-p{index}"
    return scenario_from_mapping(data, source=f"point {index}")


@dataclass(frozen=True)
class PointTask:
    """One operating point of a sweep: what a worker evaluates (picklable, small).

    Attributes
    ----------
    index:
        Position in the sweep's point list, from 0.
    values:
        The point's axis values, as ``(axis, value)`` pairs.
    base:
        The base scenario (plant, disturbance, duration, seed).
    pss:
        Stabilisers to run.
    seeds:
        APSS commissioning seeds (base seed + 0 … seeds − 1).
    commission_s:
        APSS commissioning time before each run, s.
    timeout_s:
        Wall-time budget of the whole point, s (runs still to do after it are recorded as
        ``timeout``).
    """

    index: int
    values: tuple[tuple[str, PointValue], ...]
    base: Scenario
    pss: tuple[str, ...]
    seeds: int
    commission_s: float
    timeout_s: float

    @property
    def point(self) -> dict[str, PointValue]:
        """The axis values as a mapping."""
        return dict(self.values)


@dataclass(frozen=True)
class SweepSpec:
    """Everything that decides a sweep's results (the journal refuses to mix two specs).

    ``axes`` are the axes named by the grid (or found in the points file), in order; they
    are the table's point columns and the default heatmap axes.
    """

    base: Scenario
    points: tuple[tuple[tuple[str, PointValue], ...], ...]
    axes: tuple[str, ...]
    pss: tuple[str, ...]
    seeds: int
    commission_s: float
    timeout_s: float

    def __post_init__(self) -> None:
        if not self.points:
            raise ConfigError("envelope.points", "no operating points")
        if len(self.points) > MAX_POINTS:
            raise ConfigError("envelope.points", f"at most {MAX_POINTS}, got {len(self.points)}")
        from sim_hil.studies.runner import PSS_KINDS

        if not self.pss or any(p not in PSS_KINDS for p in self.pss):
            raise ConfigError(
                "--pss", f"a non-empty subset of {', '.join(PSS_KINDS)}; got {self.pss}"
            )
        if len(set(self.pss)) != len(self.pss):
            raise ConfigError("--pss", f"a stabiliser is given twice: {self.pss}")
        if not 1 <= self.seeds <= MAX_SEEDS:
            raise ConfigError("--seeds", f"must be in [1, {MAX_SEEDS}], got {self.seeds}")
        if not (math.isfinite(self.commission_s) and 0.0 <= self.commission_s <= 3600.0):
            raise ConfigError("--commission", f"must be in [0, 3600] s, got {self.commission_s}")
        if not (math.isfinite(self.timeout_s) and self.timeout_s > 0.0):
            raise ConfigError("--timeout", f"must be finite and > 0 s, got {self.timeout_s}")

    @classmethod
    def build(
        cls,
        base: Scenario,
        points: Sequence[Mapping[str, PointValue]],
        pss: Sequence[str],
        seeds: int,
        commission_s: float = 60.0,
        timeout_s: float = 600.0,
    ) -> SweepSpec:
        """A spec from point mappings; ``axes`` in order of first appearance."""
        axes = tuple(dict.fromkeys(k for p in points for k in p))
        return cls(
            base,
            tuple(tuple(p.items()) for p in points),
            axes,
            tuple(pss),
            seeds,
            commission_s,
            timeout_s,
        )

    def tasks(self) -> list[PointTask]:
        """One task per point."""
        return [
            PointTask(i, v, self.base, self.pss, self.seeds, self.commission_s, self.timeout_s)
            for i, v in enumerate(self.points)
        ]

    def as_json(self) -> dict[str, Any]:
        """The spec as JSON (the journal's header); ``timeout_s`` is not part of the hash."""
        return {
            "base": scenario_to_mapping(self.base),
            "points": [dict(p) for p in self.points],
            "axes": list(self.axes),
            "pss": list(self.pss),
            "seeds": self.seeds,
            "commission_s": self.commission_s,
            "apss_config": apss_config_text(self.base),
        }

    def digest(self) -> str:
        """SHA-256 of the canonical JSON of :meth:`as_json` (16 hex digits)."""
        text = json.dumps(self.as_json(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def apss_config_text(base: Scenario) -> str:
    """The resolved APSS configuration the runners use for ``base`` (its ``repr``): part of
    the sweep's identity, so a resumed sweep never mixes two controllers' results."""
    if base.system == "smib":
        from sim_hil.studies.runner import apss_config

        return repr(apss_config("speed"))
    from sim_hil.studies.runner_mm import mm_apss_config

    return repr(mm_apss_config("speed"))


def check_points(spec: SweepSpec) -> None:
    """Validate every point's fields now (ScenarioError naming the point and the field) —
    a point without a power-flow solution is not an error here, only a bad value is."""
    for t in spec.tasks():
        point_scenario(t.base, t.point, t.index)


__all__ = [
    "DEFAULT_GRIDS",
    "MM_AXES",
    "SMIB_AXES",
    "PointTask",
    "SweepSpec",
    "axes_of",
    "check_points",
    "grid_points",
    "load_points_file",
    "parse_axis",
    "point_scenario",
]

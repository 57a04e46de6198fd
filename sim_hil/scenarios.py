"""Scenarios: a plant, an operating point and a seeded, time-stamped list of events.

Named scenarios reproduce the thesis's studies (§4.3, §4.4); a scenario can also be given as
a YAML file with the same fields::

    name: my-torque-step
    system: smib                     # smib | five-machine | arma
    operating_point: {P: 0.97, pf: 0.97, leading: false, Vt: 1.0}
    duration_s: 12
    seed: 0
    events:
      - {t: 1.0, kind: torque_step, delta: 0.05}
      - {t: 6.0, kind: torque_step, delta: -0.05}

Event kinds: ``torque_step`` (``delta``, pu; five machines: also ``unit``, e.g. ``G3``),
``vref_step`` (the same), ``fault`` (``location``: 0..1 along the line, default 0.5; single
machine: line 1; five machines: one circuit of the double line 3-6), ``open_line`` (clears
the fault by opening that line or circuit), ``reclose_line``; and, acted on only by the HIL
transport (the plant's measurement frames): ``bus_drop`` (``fraction``, ``duration``),
``bus_blackout`` (``duration``), ``bus_corrupt`` (``fraction`` of CRCs, ``duration``),
``bus_delay`` (``delay_s``, ``duration``).

Single-machine ``operating_point`` fields: ``P`` (pu), ``pf`` and ``leading`` (default
false), or instead of both ``Q`` (pu, negative: leading); ``Vt``
(default 1.0) or ``V_inf``; the tie ``x_E``, ``r_E`` and ``tie`` (``per_circuit`` or
``total``: how x_E and r_E are read), all three or none (none: the thesis's B.5 circuits,
r = 0.05, x = 0.06 pu each); ``governor`` (default true; false: constant mechanical torque).
See :mod:`sim_hil.models.operating_point`.

Five-machine scenarios also name the stabilised units: ``pss_units`` get the stabiliser under
study (CPSS or APSS) and ``fixed_cpss_units`` keep a CPSS whenever any stabiliser is in
(the coordination study); their ``operating_point`` is ``{case: 1}`` (Appendix C.6), with
optional ``load_scale`` (0.5-1.5: every load admittance and the scheduled generation of
G2-G5 times this, G1 the slack) and ``line_out`` (a line ``"a-b"`` out of service before
the run; only one 3-6 circuit leaves every machine connected), see
:mod:`sim_hil.models.multimachine_cases`.
System ``arma`` is the light plant for slow places (:mod:`sim_hil.hil.light_adapter`: each
of ``pss_units`` an independent single machine reduced to a third-order ARMA model, torque
steps only); its named scenarios (:data:`LIGHT_NAMED`) are found by name but are not part
of ``all``, the thesis's studies.

Limits: ``name`` is 1-64 characters of ``A-Z a-z 0-9 . _ -``, starting with a letter or
digit and without ``..`` (it names files under ``--plot`` and ``--workdir``);
``duration_s`` at most :data:`MAX_DURATION_S`; at most :data:`MAX_EVENTS` events; booleans
must be YAML booleans (``leading: "no"`` is an error, not true). Every error names the
field, e.g. ``events[1].kind``.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from firmware_py.config import load_yaml
from firmware_py.errors import ConfigError, ScenarioError
from sim_hil.models.network.five_machine import line_index
from sim_hil.models.operating_point import OperatingPoint, tie_network

SYSTEMS = ("smib", "five-machine", "arma")
MULTI_UNIT_SYSTEMS = frozenset({"five-machine", "arma"})

MAX_DURATION_S = 3600.0
"""Longest scenario, s (a lock-step run of that length takes about a minute)."""
MAX_EVENTS = 1000
"""Most events in one scenario."""
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")
"""A scenario name: safe as a file name (no path separator, no leading dot)."""
SMIB_OP_FIELDS = ("P", "pf", "Q", "leading", "Vt", "V_inf", "x_E", "r_E", "tie", "governor")
MM_OP_FIELDS = ("case", "load_scale", "line_out")
ARMA_OP_FIELDS = ("model", "load_noise_pu")
ARMA_MODELS = ("smib-normal-load", "smib-normal-load-10hz")
"""The light plant's reduced models by name (:data:`sim_hil.hil.light_adapter.MODELS`)."""
ARMA_NOISE_MAX_PU = 0.1
LOAD_SCALE_RANGE = (0.5, 1.5)

UNITS = ("G1", "G2", "G3", "G4", "G5")

EVENT_FIELDS: dict[str, dict[str, float | str | None]] = {
    # kind: {parameter: default (None = required)}; "unit" is a machine name (five machines)
    "torque_step": {"delta": None, "unit": "G1"},
    "vref_step": {"delta": None, "unit": "G1"},
    "fault": {"location": 0.5},
    "open_line": {},
    "reclose_line": {},
    # Bus faults: act on the HIL transport only (ignored by the offline runner), on the
    # plant's measurement frames, for `duration` s from `t`.
    "bus_drop": {"fraction": None, "duration": None},
    "bus_blackout": {"duration": None},
    "bus_corrupt": {"fraction": None, "duration": None},
    "bus_delay": {"delay_s": None, "duration": None},
}
BUS_FAULTS = frozenset({"bus_drop", "bus_blackout", "bus_corrupt", "bus_delay"})
"""Event kinds that only the HIL transport acts on."""


@dataclass(frozen=True)
class Event:
    """One event at time ``t`` (s)."""

    t: float
    kind: str
    params: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Scenario:
    """A study case: plant, operating point, duration and events."""

    name: str
    system: str
    operating_point: Mapping[str, Any]
    duration_s: float
    events: tuple[Event, ...]
    seed: int = 0
    description: str = ""
    pss_units: tuple[str, ...] = ("G1",)
    fixed_cpss_units: tuple[str, ...] = ()
    tune_at: Mapping[str, Any] | None = None
    """The operating point the tuned fixed stabilisers (``pss1a-tuned``, ``pss2b``) are
    tuned at; None: this scenario's own. The oracles always search at the scenario's own."""

    @property
    def plant_events(self) -> tuple[Event, ...]:
        """The events that act on the plant (bus faults excluded)."""
        return tuple(e for e in self.events if e.kind not in BUS_FAULTS)

    @property
    def first_event_s(self) -> float:
        """Time of the first plant event (0 if there is none)."""
        ev = self.plant_events
        return ev[0].t if ev else 0.0

    @property
    def last_event_s(self) -> float:
        """Time of the last plant event (0 if there is none)."""
        ev = self.plant_events
        return ev[-1].t if ev else 0.0


def _num(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ScenarioError(f"{where}: must be a finite number, got {value!r}")
    return float(value)


def _bool(value: Any, where: str) -> bool:
    if not isinstance(value, bool):
        raise ScenarioError(f"{where}: must be true or false, got {value!r}")
    return value


def smib_operating_point(op: Mapping[str, Any], where: str = "operating_point") -> OperatingPoint:
    """The single-machine operating point of a scenario's ``operating_point`` mapping.

    Fields as in the module docstring; every error is a ScenarioError naming the field
    (``where`` is its prefix, e.g. ``my.yaml: operating_point``).
    """
    for key in op:
        if key not in SMIB_OP_FIELDS:
            raise ScenarioError(
                f"{where}.{key}: unknown field (known: {', '.join(SMIB_OP_FIELDS)})"
            )
    if "P" not in op:
        raise ScenarioError(f"{where}.P: missing")
    P = _num(op["P"], f"{where}.P")
    if "Q" in op:
        for key in ("pf", "leading"):
            if key in op:
                raise ScenarioError(f"{where}.{key}: give either Q or pf/leading, not both")
        Q = _num(op["Q"], f"{where}.Q")
        pf = P / math.hypot(P, Q) if P > 0.0 else 1.0
        leading = Q < 0.0
    else:
        if "pf" not in op:
            raise ScenarioError(f"{where}.pf: missing (or give Q instead of pf and leading)")
        pf = _num(op["pf"], f"{where}.pf")
        leading = _bool(op.get("leading", False), f"{where}.leading")
    governor = _bool(op.get("governor", True), f"{where}.governor")
    v_inf = _num(op["V_inf"], f"{where}.V_inf") if "V_inf" in op else None
    vt = _num(op["Vt"], f"{where}.Vt") if "Vt" in op else (None if v_inf is not None else 1.0)
    given = [k for k in ("x_E", "r_E", "tie") if k in op]
    tie = None
    try:
        if given:
            missing = [k for k in ("x_E", "r_E", "tie") if k not in op]
            if missing:
                raise ScenarioError(
                    f"{where}.{missing[0]}: missing (x_E, r_E and tie go together; tie says"
                    " whether x_E and r_E are per_circuit or total)"
                )
            x_e = _num(op["x_E"], f"{where}.x_E")
            r_e = _num(op["r_E"], f"{where}.r_E")
            tie = tie_network(x_e, r_e, op["tie"])
        return OperatingPoint(
            P=P, pf=pf, leading=leading, Vt=vt, V_inf=v_inf, tie=tie, governor=governor
        )
    except ConfigError as exc:
        field_name = exc.field.removeprefix("operating_point.")
        raise ScenarioError(f"{where}.{field_name}: {exc.message}") from None


def check_five_machine_operating_point(op: Mapping[str, Any], where: str) -> None:
    """Validate a five-machine ``operating_point`` (module docstring); ScenarioError if bad."""
    for key in op:
        if key not in MM_OP_FIELDS:
            raise ScenarioError(f"{where}.{key}: unknown field (known: {', '.join(MM_OP_FIELDS)})")
    case = op.get("case", 1)
    if isinstance(case, bool) or case != 1:
        raise ScenarioError(f"{where}.case: only case 1 (Appendix C.6) is available, got {case!r}")
    if "load_scale" in op:
        s = _num(op["load_scale"], f"{where}.load_scale")
        lo, hi = LOAD_SCALE_RANGE
        if not lo <= s <= hi:
            raise ScenarioError(f"{where}.load_scale: must be in [{lo}, {hi}], got {s}")
    line = op.get("line_out")
    if line is not None:
        if not isinstance(line, str):
            raise ScenarioError(f"{where}.line_out: must be a line name like '3-6', got {line!r}")
        try:
            line_index(line)
        except ConfigError as exc:
            raise ScenarioError(f"{where}.line_out: {exc.message}") from None


def check_arma_operating_point(op: Mapping[str, Any], where: str) -> None:
    """Validate a light-plant ``operating_point`` (:mod:`sim_hil.hil.light_adapter`):
    ``model`` one of :data:`ARMA_MODELS`, ``load_noise_pu`` in [0, 0.1] pu; ScenarioError
    naming the field if bad."""
    for key in op:
        if key not in ARMA_OP_FIELDS:
            raise ScenarioError(
                f"{where}.{key}: unknown field of the arma system "
                f"(known: {', '.join(ARMA_OP_FIELDS)})"
            )
    name = op.get("model", ARMA_MODELS[0])
    if name not in ARMA_MODELS:
        raise ScenarioError(f"{where}.model: must be one of {list(ARMA_MODELS)}, got {name!r}")
    noise = op.get("load_noise_pu", 0.0)
    if (
        isinstance(noise, bool)
        or not isinstance(noise, int | float)
        or not 0 <= noise <= ARMA_NOISE_MAX_PU
    ):
        raise ScenarioError(
            f"{where}.load_noise_pu: must be a number in [0, {ARMA_NOISE_MAX_PU}] pu, got {noise!r}"
        )


def scenario_from_mapping(data: Mapping[str, Any], source: str = "scenario") -> Scenario:
    """Validate and build a :class:`Scenario`; errors name the field."""
    known = {
        "name",
        "system",
        "operating_point",
        "duration_s",
        "events",
        "seed",
        "description",
        "pss_units",
        "fixed_cpss_units",
        "tune_at",
    }
    for key in data:
        if key not in known:
            raise ScenarioError(
                f"{source}: {key}: unknown field (known: {', '.join(sorted(known))})"
            )
    for key in ("name", "system", "operating_point", "duration_s", "events"):
        if key not in data:
            raise ScenarioError(f"{source}: {key}: missing")
    name = data["name"]
    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name) or ".." in name:
        raise ScenarioError(
            f"{source}: name: must be 1-64 characters of A-Z a-z 0-9 . _ -, starting with a"
            f" letter or digit, without '..' (it names output files), got {name!r}"
        )
    system = data["system"]
    if system not in SYSTEMS:
        raise ScenarioError(f"{source}: system: must be one of {list(SYSTEMS)}, got {system!r}")
    op = data["operating_point"]
    _check_operating_point(op, system, f"{source}: operating_point")
    tune_at = data.get("tune_at")
    if tune_at is not None:
        if system == "arma":
            raise ScenarioError(f"{source}: tune_at: the arma system has no fixed stabilisers")
        _check_operating_point(tune_at, system, f"{source}: tune_at")
    duration = _num(data["duration_s"], f"{source}: duration_s")
    if not 0.0 < duration <= MAX_DURATION_S:
        raise ScenarioError(
            f"{source}: duration_s: must be in (0, {MAX_DURATION_S:g}] s, got {duration}"
        )
    seed = data.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ScenarioError(f"{source}: seed: must be an integer, got {seed!r}")
    raw_events = data["events"]
    if not isinstance(raw_events, list):
        raise ScenarioError(f"{source}: events: must be a list")
    if len(raw_events) > MAX_EVENTS:
        raise ScenarioError(f"{source}: events: at most {MAX_EVENTS} events, got {len(raw_events)}")
    events: list[Event] = []
    for i, ev in enumerate(raw_events):
        where = f"{source}: events[{i}]"
        if not isinstance(ev, Mapping):
            raise ScenarioError(f"{where}: must be a mapping")
        kind = ev.get("kind")
        if kind not in EVENT_FIELDS:
            raise ScenarioError(
                f"{where}.kind: unknown event {kind!r} (known: {', '.join(EVENT_FIELDS)})"
            )
        t = _num(ev.get("t"), f"{where}.t")
        if not 0.0 <= t <= duration:
            raise ScenarioError(f"{where}.t: must be within [0, duration_s = {duration}], got {t}")
        spec = EVENT_FIELDS[kind]
        params: dict[str, Any] = {}
        for key, value in ev.items():
            if key in ("t", "kind"):
                continue
            if key not in spec:
                raise ScenarioError(f"{where}.{key}: not a parameter of {kind!r}")
            if key == "unit":
                allowed = UNITS if system in MULTI_UNIT_SYSTEMS else ("G1",)
                if value not in allowed:
                    raise ScenarioError(
                        f"{where}.unit: must be one of {list(allowed)}, got {value!r}"
                    )
                params[key] = value
            else:
                params[key] = _num(value, f"{where}.{key}")
        for key, default in spec.items():
            if key not in params:
                if default is None:
                    raise ScenarioError(f"{where}.{key}: missing (required by {kind!r})")
                params[key] = default
        if kind == "fault" and not 0.0 < params["location"] < 1.0:
            raise ScenarioError(f"{where}.location: must be in (0, 1), got {params['location']}")
        if "fraction" in params and not 0.0 <= params["fraction"] <= 1.0:
            raise ScenarioError(f"{where}.fraction: must be in [0, 1], got {params['fraction']}")
        for key in ("duration", "delay_s"):
            if key in params and params[key] < 0.0:
                raise ScenarioError(f"{where}.{key}: must be ≥ 0 s, got {params[key]}")
        events.append(Event(t, kind, params))
    for i in range(1, len(events)):
        if events[i].t < events[i - 1].t:
            raise ScenarioError(f"{source}: events[{i}].t: events must be in time order")
    unit_lists: dict[str, tuple[str, ...]] = {}
    list_defaults: tuple[tuple[str, list[str]], ...] = (
        ("pss_units", ["G1"]),
        ("fixed_cpss_units", []),
    )
    for key, default_units in list_defaults:
        value = data.get(key, default_units)
        allowed = UNITS if system in MULTI_UNIT_SYSTEMS else ("G1",)
        if not isinstance(value, list) or any(v not in allowed for v in value):
            raise ScenarioError(
                f"{source}: {key}: must be a list of {list(allowed)}, got {value!r}"
            )
        unit_lists[key] = tuple(value)
    if set(unit_lists["pss_units"]) & set(unit_lists["fixed_cpss_units"]):
        raise ScenarioError(f"{source}: fixed_cpss_units: overlaps pss_units")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise ScenarioError(f"{source}: description: must be a string")
    return Scenario(
        name,
        system,
        dict(op),
        duration,
        tuple(events),
        seed,
        description,
        unit_lists["pss_units"],
        unit_lists["fixed_cpss_units"],
        None if tune_at is None else dict(tune_at),
    )


def _check_operating_point(op: Any, system: str, where: str) -> None:
    if not isinstance(op, Mapping):
        raise ScenarioError(f"{where}: must be a mapping")
    if system == "smib":
        smib_operating_point(op, where)
    elif system == "arma":
        check_arma_operating_point(op, where)
    else:
        check_five_machine_operating_point(op, where)


def scenario_to_mapping(scenario: Scenario) -> dict[str, Any]:
    """The fields of ``scenario`` as :func:`scenario_from_mapping` reads them (JSON-able)."""
    return {
        "name": scenario.name,
        "system": scenario.system,
        "operating_point": dict(scenario.operating_point),
        "duration_s": scenario.duration_s,
        "events": [{"t": e.t, "kind": e.kind, **dict(e.params)} for e in scenario.events],
        "seed": scenario.seed,
        "description": scenario.description,
        "pss_units": list(scenario.pss_units),
        "fixed_cpss_units": list(scenario.fixed_cpss_units),
    } | ({} if scenario.tune_at is None else {"tune_at": dict(scenario.tune_at)})


def load_scenario_file(path: str | Path) -> Scenario:
    """Read a scenario from YAML."""
    try:
        data = load_yaml(path)
    except ConfigError as exc:
        raise ScenarioError(str(exc)) from exc
    return scenario_from_mapping(data, source=str(path))


def _smib(
    name: str, op: dict[str, Any], duration: float, events: list[dict[str, Any]], description: str
) -> Scenario:
    return scenario_from_mapping(
        {
            "name": name,
            "system": "smib",
            "operating_point": op,
            "duration_s": duration,
            "events": events,
            "description": description,
        },
        source=name,
    )


RETURN_S = 6.0
"""Torque and voltage-reference steps of the thesis 'return to initial conditions'; the text
does not say when: here 5 s after the step, at 6 s."""

NAMED: dict[str, Scenario] = {
    s.name: s
    for s in (
        _smib(
            "smib-normal-load",
            {"P": 0.97, "pf": 0.97},
            12.0,
            [
                {"t": 1.0, "kind": "torque_step", "delta": 0.05},
                {"t": RETURN_S, "kind": "torque_step", "delta": -0.05},
            ],
            "§4.3.1: 0.97 pu at 0.97 pf lag, +0.05 pu torque at 1 s, back at 6 s",
        ),
        _smib(
            "smib-light-load",
            {"P": 0.5, "pf": 0.9378},
            12.0,
            [
                {"t": 1.0, "kind": "torque_step", "delta": 0.15},
                {"t": RETURN_S, "kind": "torque_step", "delta": -0.15},
            ],
            "§4.3.2: 0.5 pu at 0.9378 pf lag, +0.15 pu torque at 1 s, back at 6 s",
        ),
        _smib(
            "smib-voltage-step",
            {"P": 0.6, "pf": 0.95, "Vt": 1.05},
            12.0,
            [
                {"t": 1.0, "kind": "vref_step", "delta": 0.02},
                {"t": RETURN_S, "kind": "vref_step", "delta": -0.02},
            ],
            "§4.3.3: 0.6 pu at 0.95 pf lag, Vt 1.05 pu, +0.02 pu Vref at 1 s, back at 6 s",
        ),
        _smib(
            "smib-leading-pf",
            {"P": 0.7, "pf": 0.96, "leading": True},
            10.0,
            [{"t": 1.0, "kind": "torque_step", "delta": 0.2}],
            "§4.3.4: 0.7 pu at 0.96 pf lead, +0.2 pu torque at 1 s (no return in the text)",
        ),
        _smib(
            "smib-fault",
            {"P": 0.5, "pf": 0.93},
            10.0,
            [{"t": 1.0, "kind": "fault", "location": 0.5}, {"t": 1.05, "kind": "open_line"}],
            "§4.3.5: 0.5 pu at 0.93 pf lag, three-phase fault mid line 1 at 1 s, "
            "cleared after 50 ms by opening the line",
        ),
    )
}


WEAK_TIE: dict[str, Any] = {"x_E": 0.6, "r_E": 0.025, "tie": "total", "governor": False}
"""The weak system of the weak-tie cases: x_E = 0.6 pu with both circuits in service (20
times the thesis's 0.03), the thesis's resistance (0.025 pu total), constant mechanical
torque (``docs/envelope.md`` says why the governor is out)."""

for _s in (
    _smib(
        "smib-weak-tie",
        {"P": 1.0, "pf": 0.95, **WEAK_TIE},
        12.0,
        [
            {"t": 1.0, "kind": "torque_step", "delta": 0.05},
            {"t": RETURN_S, "kind": "torque_step", "delta": -0.05},
        ],
        "weak tie, heavy load: 1.0 pu at 0.95 pf lag, x_E 0.6 pu total, no governor; "
        "+0.05 pu torque at 1 s, back at 6 s (open loop ζ < 0)",
    ),
    _smib(
        "smib-weak-light",
        {"P": 0.5, "pf": 0.95, **WEAK_TIE},
        12.0,
        [
            {"t": 1.0, "kind": "torque_step", "delta": 0.15},
            {"t": RETURN_S, "kind": "torque_step", "delta": -0.15},
        ],
        "weak tie, light load: 0.5 pu at 0.95 pf lag, x_E 0.6 pu total, no governor; "
        "+0.15 pu torque at 1 s, back at 6 s",
    ),
    _smib(
        "smib-weak-fault",
        {"P": 0.7, "pf": 0.95, **WEAK_TIE, "x_E": 0.4},
        12.0,
        [{"t": 1.0, "kind": "fault", "location": 0.5}, {"t": 1.05, "kind": "open_line"}],
        "weak tie, fault: 0.7 pu at 0.95 pf lag, x_E 0.4 pu total (0.8 per circuit), no "
        "governor; three-phase fault mid line 1 at 1 s, cleared after 50 ms by opening it "
        "(the post-fault tie is x_E 0.8 pu)",
    ),
):
    NAMED[_s.name] = _s


def _mm(
    name: str,
    events: list[dict[str, Any]],
    pss_units: list[str],
    description: str,
    fixed: list[str] | None = None,
    duration: float = 20.0,
    operating_point: dict[str, Any] | None = None,
) -> Scenario:
    return scenario_from_mapping(
        {
            "name": name,
            "system": "five-machine",
            "operating_point": operating_point or {"case": 1},
            "duration_s": duration,
            "events": events,
            "pss_units": pss_units,
            "fixed_cpss_units": fixed or [],
            "description": description,
        },
        source=name,
    )


_G3_STEP = [
    {"t": 1.0, "kind": "torque_step", "unit": "G3", "delta": -0.10},
    {"t": 10.0, "kind": "torque_step", "unit": "G3", "delta": 0.10},
]

for _s in (
    _mm(
        "mm-g3-step",
        _G3_STEP,
        ["G3"],
        "§4.4.2.1: −0.10 pu torque on G3 at 1 s, back at 10 s; stabiliser on G3",
    ),
    _mm(
        "mm-three-apss",
        _G3_STEP,
        ["G1", "G2", "G3"],
        "§4.4.2.2: the same disturbance, stabilisers on G1, G2, G3",
    ),
    _mm(
        "mm-coordination",
        _G3_STEP,
        ["G1", "G3"],
        "§4.4.2.3: the same disturbance, stabiliser under study on G1 and G3, CPSS on G2, G4, G5",
        fixed=["G2", "G4", "G5"],
    ),
    _mm(
        "mm-fault",
        [
            {"t": 1.0, "kind": "fault", "location": 0.5},
            {"t": 1.05, "kind": "open_line"},
            {"t": 11.0, "kind": "reclose_line"},
        ],
        ["G1", "G2", "G3"],
        "§4.4.2.4: fault mid one 3-6 circuit at 1 s, removed after 50 ms, restored at 11 s; "
        "stabilisers on G1, G2, G3",
    ),
    _mm(
        "mm-g3-step-heavy",
        _G3_STEP,
        ["G3"],
        "mm-g3-step at 120 % load (every load and the G2-G5 schedule × 1.2, G1 the slack)",
        operating_point={"case": 1, "load_scale": 1.2},
    ),
    _mm(
        "mm-g3-step-n1",
        _G3_STEP,
        ["G3"],
        "mm-g3-step with one 3-6 circuit out of service from the start (N-1)",
        operating_point={"case": 1, "line_out": "3-6"},
    ),
):
    NAMED[_s.name] = _s


UNITS = ("G1", "G2", "G3", "G4", "G5")

LIBRARY_LAYOUTS: dict[str, tuple[list[str], list[str]]] = {
    "g3": (["G3"], []),
    "g3-fixed": (["G3"], ["G1", "G2", "G4", "G5"]),
    "g1-g3": (["G1", "G2", "G3"], []),
    "all": (list(UNITS), []),
}
"""Where the five-machine library puts the stabiliser under study (``pss_units``) and the
thesis CPSS (``fixed_cpss_units``): on G3 alone; on G3 with the thesis CPSS on the other
four; on G1-G3; on all five."""

FAULT_CASES: tuple[tuple[str, float, float, bool], ...] = (
    ("near3", 0.05, 0.150, False),
    ("near3", 0.05, 0.100, True),
    ("mid", 0.5, 0.150, False),
    ("mid", 0.5, 0.100, True),
    ("near6", 0.95, 0.150, False),
    ("near6", 0.95, 0.050, True),
)
"""The library's three-phase faults: (location name, fraction of the 3-6 circuit from bus 3,
clearing time s, reclosed at 11 s). The 3-6 double circuit is the only line of thesis C.5
whose loss leaves every machine connected (the others are radial), so the faults are along it."""


def library_disturbances() -> dict[str, tuple[list[dict[str, Any]], dict[str, Any], str]]:
    """Disturbance name → (events, operating point, description) of the library."""
    out: dict[str, tuple[list[dict[str, Any]], dict[str, Any], str]] = {}
    case1: dict[str, Any] = {"case": 1}
    for u in UNITS:
        out[f"torque-{u.lower()}"] = (
            [
                {"t": 1.0, "kind": "torque_step", "unit": u, "delta": -0.10},
                {"t": 10.0, "kind": "torque_step", "unit": u, "delta": 0.10},
            ],
            case1,
            f"−0.10 pu torque on {u} at 1 s, back at 10 s",
        )
        out[f"vref-{u.lower()}"] = (
            [
                {"t": 1.0, "kind": "vref_step", "unit": u, "delta": 0.03},
                {"t": 10.0, "kind": "vref_step", "unit": u, "delta": -0.03},
            ],
            case1,
            f"+0.03 pu V_ref on {u} at 1 s, back at 10 s",
        )
    for loc, frac, tc, reclose in FAULT_CASES:
        events: list[dict[str, Any]] = [
            {"t": 1.0, "kind": "fault", "location": frac},
            {"t": round(1.0 + tc, 6), "kind": "open_line"},
        ]
        if reclose:
            events.append({"t": 11.0, "kind": "reclose_line"})
        name = f"fault-{loc}-{round(tc * 1000)}ms" + ("-reclose" if reclose else "")
        out[name] = (
            events,
            case1,
            f"three-phase fault on a 3-6 circuit {frac:g} of its length from bus 3 at 1 s,"
            f" cleared after {round(tc * 1000)} ms by opening it"
            + (", reclosed at 11 s" if reclose else ", left open"),
        )
    out["n1-torque-g3"] = (
        [
            {"t": 1.0, "kind": "torque_step", "unit": "G3", "delta": -0.10},
            {"t": 10.0, "kind": "torque_step", "unit": "G3", "delta": 0.10},
        ],
        {"case": 1, "line_out": "3-6"},
        "N-1 (one 3-6 circuit out from the start): −0.10 pu torque on G3 at 1 s, back at 10 s",
    )
    out["n1-vref-g1"] = (
        [
            {"t": 1.0, "kind": "vref_step", "unit": "G1", "delta": 0.03},
            {"t": 10.0, "kind": "vref_step", "unit": "G1", "delta": -0.03},
        ],
        {"case": 1, "line_out": "3-6"},
        "N-1 (one 3-6 circuit out from the start): +0.03 pu V_ref on G1 at 1 s, back at 10 s",
    )
    return out


def _library() -> dict[str, Scenario]:
    out: dict[str, Scenario] = {}
    for dist, (events, op, text) in library_disturbances().items():
        for layout, (units, fixed) in LIBRARY_LAYOUTS.items():
            where = f"stabiliser under study on {', '.join(units)}" + (
                f", thesis CPSS on {', '.join(fixed)}" if fixed else ""
            )
            sc = _mm(
                f"mm-lib-{dist}-on-{layout}",
                events,
                units,
                f"{text}; {where}",
                fixed,
                operating_point=op,
            )
            out[sc.name] = sc
    return out


LIBRARY: dict[str, Scenario] = _library()
"""The five-machine disturbance library (docs/studies.md, "Five-machine library"): every
disturbance of :func:`library_disturbances` with every layout of :data:`LIBRARY_LAYOUTS`,
named ``mm-lib-<disturbance>-on-<layout>``. Not in ``all``; families by one word
(:data:`FAMILIES`)."""

FAMILIES: dict[str, list[str]] = {
    "mm-library": list(LIBRARY),
    **{
        f"mm-library-{layout}": [f"mm-lib-{d}-on-{layout}" for d in library_disturbances()]
        for layout in LIBRARY_LAYOUTS
    },
}
"""Scenario families: ``mm-library`` (every library case) and ``mm-library-<layout>``."""


LIGHT_NAMED: dict[str, Scenario] = {
    s.name: s
    for s in (
        scenario_from_mapping(
            {
                "name": "arma-normal-load",
                "system": "arma",
                "operating_point": {"model": "smib-normal-load"},
                "duration_s": 12.0,
                "events": [
                    {"t": 1.0, "kind": "torque_step", "delta": 0.05},
                    {"t": RETURN_S, "kind": "torque_step", "delta": -0.05},
                ],
                "description": "smib-normal-load's torque steps on the light plant (the "
                "single machine reduced to a third-order ARMA model at 20 Hz)",
            },
            source="arma-normal-load",
        ),
    )
}
"""Scenarios of the light plant (system ``arma``), for HIL runs where the thesis plant cannot
keep real time; by name only, not in ``all``."""


def resolve(name_or_path: str) -> list[Scenario]:
    """A named scenario, ``all`` (the thesis's studies), a library case or family
    (:data:`LIBRARY`, :data:`FAMILIES`), or a YAML file path."""
    if name_or_path == "all":
        return list(NAMED.values())
    if name_or_path in NAMED:
        return [NAMED[name_or_path]]
    if name_or_path in LIGHT_NAMED:
        return [LIGHT_NAMED[name_or_path]]
    if name_or_path in LIBRARY:
        return [LIBRARY[name_or_path]]
    if name_or_path in FAMILIES:
        return [LIBRARY[n] for n in FAMILIES[name_or_path]]
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") or p.exists():
        return [load_scenario_file(p)]
    raise ScenarioError(
        f"unknown scenario {name_or_path!r} (named: {', '.join([*NAMED, *LIGHT_NAMED])}, "
        f"'all', the families {', '.join(FAMILIES)} (their cases mm-lib-…), or a YAML file)"
    )

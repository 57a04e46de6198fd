"""Offline study runner: plant + the firmware ``Controller`` in lock-step, faster than real time.

The plant integrates with its own fixed step (2.5 ms for the single machine); every
sampling period h = 1/rate (50 ms at 20 Hz) the runner samples the measurement, calls the
same :class:`~firmware_py.controller.Controller` the real-time service runs, and holds its
output Vs for the next period (sample and hold). One loop, :func:`run_lockstep` (and
:func:`commission_lockstep` for the commissioning), serves both systems through the plant
interface of :mod:`sim_hil.hil.plant_adapter`; :func:`run_smib` here and
:func:`sim_hil.studies.runner_mm.run_multimachine` build the plant and the controllers
and turn the record into results.

Stabilisers compared (``pss``):

``none``
    No supplementary signal.
``cpss``
    The thesis's conventional PSS1A (Appendix B.5 data), continuous, inside the plant, on
    the speed input (see :class:`sim_hil.models.smib.PssInput` for why).
``pss1a-tuned``, ``pss2b``
    Fixed stabilisers tuned the way practitioners tune them (phase compensation of GEP,
    gain from the gain margin), at the scenario's own operating point, continuous, inside
    the plant: :mod:`sim_hil.studies.stabilisers`. The result's ``tunings`` hold the
    settings.
``oracle-pss1a``, ``oracle-pss2b``
    The same with the gain that minimises this scenario's speed IAE, found by running it
    (:mod:`sim_hil.studies.oracle`): the retuned-for-every-case bound no fixed PSS reaches.
``apss``
    The FLN + pole-shift controller with the study configuration (:func:`apss_config`, one
    for both systems). Its input is ``input_signal``: ``speed`` (default, ω0·Δω in rad/s) or
    ``dp`` (ΔP_e in pu, the thesis's choice). Before the scenario the identifier is
    commissioned (:func:`commission_lockstep`): the controller runs for ``commission_s`` on
    a copy of the plant at the same operating point in CPSS mode with the commissioning
    dither on (CPSS, not OFF: at a weak-tie operating point without a stabiliser the local
    mode is unstable and the unit would swing out during commissioning; the dither is the
    excitation that keeps the closed-loop model identifiable; a PRBS of
    ±``commissioning.dither_amplitude``, each unit its own sequence),
    while the plant is disturbed by seeded random torque noise (σ = 0.002 pu, new value
    every period, the ambient load noise); its identifier snapshot is restored into a fresh
    controller for the scenario, as a restarted controller would be. The commissioning seed
    (the scenario's ``seed``) picks both the torque noise and the PRBS sequences.

Metrics (computed from the Δω samples at the controller rate; Δω in pu):

``iae_domega``
    ∫|Δω| dt over the whole run, pu·s.
``iae_swing``
    The part of ``iae_domega`` that is swing, not the rotor's move to its new angle: the
    run cut at its events (:func:`swing_iae`), Σ over the pieces of ∫|Δω| dt − |∫Δω dt|,
    pu·s. |∫Δω dt| over a piece is |Δδ|/ω0, the rotor-angle change over it, which a
    stabiliser whose output washes out cannot change once the transient has settled; a speed
    that does not change sign inside a piece (a slow drift to the new angle, as after the
    voltage-reference step) contributes 0. Damping acts on this part only.
``settling_time_s``
    From the last event to the last time |Δω| exceeds 5 % of its peak over the run (0 if it
    never does after the last event).
``overshoot_pct``
    After the first event: 100·|second extremum| / |first extremum| of Δω (the second is
    of opposite sign); NaN without a second extremum before the next event.
``damping_ratio``
    From the logarithmic decrement of the first two same-sign peaks of Δω after the first
    event, ζ = δ/√(4π² + δ²); NaN with fewer than two peaks before the next event.
``max_abs_u``
    max |Vs| at the AVR summing junction (CPSS or APSS output), pu.

Modes: the result is a :class:`~sim_hil.studies.smib_modal.SmibRunResult`, with the
electromechanical mode fitted to Δω after each disturbance (:mod:`.smib_modal`).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from firmware_py.config import (
    ControllerConfig,
    InputSignal,
    OutputMode,
    PoleShiftConfig,
    SupervisorConfig,
)
from firmware_py.controller import Controller, StepResult
from firmware_py.errors import ConfigError, SimulationError
from sim_hil.hil.plant_adapter import FixedStabilisers, PlantAdapter, SmibAdapter
from sim_hil.hil.plant_adapter import operating_point as operating_point  # the studies' name
from sim_hil.models.operating_point import OperatingPoint
from sim_hil.models.pss.pss1a import PSS1AParams
from sim_hil.models.pss.pss2b import PSS2BParams
from sim_hil.scenarios import Event, Scenario
from sim_hil.studies.results import FloatArray as FloatArray
from sim_hil.studies.results import RunResult as RunResult
from sim_hil.studies.results import unit_chatter as unit_chatter

PSS_KINDS = ("none", "cpss", "pss1a-tuned", "pss2b", "oracle-pss1a", "oracle-pss2b", "apss")
INPUT_SIGNALS = ("speed", "dp")
OMEGA0 = 2.0 * math.pi * 60.0
COMMISSION_NOISE_PU = 0.002
COMMISSION_S = 60.0
"""Commissioning time of the studies, s (the identifier's memory at λ_max = 0.999 is 50 s)."""


SIGNALS = ("domega", "delta", "pe", "vt", "efd", "vs")
"""The signals :func:`run_lockstep` records per machine (pu; ``delta`` in rad)."""


@dataclass
class LockstepRecord:
    """What :func:`run_lockstep` recorded: one row per controller period (``t``, s, from 0
    to n·h), one column per machine (``names``) in each of :data:`SIGNALS`."""

    t: FloatArray
    names: tuple[str, ...]
    signals: dict[str, FloatArray]
    states: list[str]
    """Per period: the controllers' states, comma separated in controller order."""
    wall_s: float


def _step_controllers(
    plant: PlantAdapter, controllers: Mapping[str, Controller], speed: bool
) -> dict[str, StepResult]:
    """Sample every controller's unit (ω0·Δω rad/s if ``speed``, else ΔP_e pu) and step it."""
    meas = plant.measurements()
    return {u: c.step(OMEGA0 * meas[u][1] if speed else meas[u][0]) for u, c in controllers.items()}


def run_lockstep(
    plant: PlantAdapter,
    controllers: Mapping[str, Controller],
    signal: str,
    h: float,
    n: int,
    events: Sequence[Event],
    label: str,
) -> LockstepRecord:
    """Run ``plant`` for ``n`` controller periods of ``h`` s with ``controllers`` in lock-step.

    Each period: the events due by its start (1e-9 s tolerance) are applied, every
    controller samples its unit's ``signal`` (``speed`` or ``dp``) and its output Vs is
    held over the period (sample and hold; none: Vs = 0), the plant integrates ``h`` s, and
    every machine's signals are recorded. A SimulationError is re-raised prefixed
    ``label``. ``wall_s`` times the loop and the recording.
    """
    pending = list(events)
    names = plant.names
    t_log: FloatArray = np.arange(n + 1, dtype=np.float64) * h
    logs = {k: np.zeros((n + 1, len(names))) for k in SIGNALS}
    dw, delta, pe, vt, efd, vs_log = (logs[k] for k in SIGNALS)
    states: list[str] = []

    def record(i: int) -> None:
        out = plant.outputs()
        for j, name in enumerate(names):
            m = out[name]
            dw[i, j], delta[i, j], pe[i, j] = m.domega, m.delta, m.Pe
            vt[i, j], efd[i, j], vs_log[i, j] = m.Vt, m.Efd, m.Vs

    speed = signal == "speed"
    t0 = time.perf_counter()
    record(0)
    vs: dict[str, float] = {}
    for i in range(n):
        t = i * h
        while pending and pending[0].t <= t + 1e-9:
            plant.apply(pending.pop(0))
        if controllers:
            res = _step_controllers(plant, controllers, speed)
            vs = {u: r.u for u, r in res.items()}
            states.append(",".join(r.state.value for r in res.values()))
        try:
            plant.step(h, vs)
        except SimulationError as exc:
            raise SimulationError(f"{label}: {exc}") from exc
        record(i + 1)
    wall = time.perf_counter() - t0
    return LockstepRecord(t_log, names, logs, states, wall)


def commission_lockstep(
    plant: PlantAdapter,
    controllers: Mapping[str, Controller],
    signal: str,
    h: float,
    n: int,
    seed: int,
) -> dict[str, dict[str, Any]]:
    """Identifier snapshots of ``controllers`` after ``n`` periods of ``h`` s of commissioning.

    The controllers are put in CPSS mode with the commissioning dither on (unit i's PRBS
    register seeded from ``seed`` and i). Each period, each controller's unit (in controller
    order) gets a new seeded random torque deviation (σ = :data:`COMMISSION_NOISE_PU`), then
    the controllers sample and the plant integrates as in :func:`run_lockstep` (no events,
    nothing recorded).
    """
    rng = np.random.default_rng(seed)
    applied = dict.fromkeys(controllers, 0.0)
    speed = signal == "speed"
    for i, c in enumerate(controllers.values()):
        c.set_mode(OutputMode.CPSS)
        c.set_commissioning(True, seed=prbs_seed(seed, i))
    for _ in range(n):
        for u in controllers:
            d = COMMISSION_NOISE_PU * float(rng.standard_normal())
            plant.step_torque(u, d - applied[u])
            applied[u] = d
        vs = {u: r.u for u, r in _step_controllers(plant, controllers, speed).items()}
        plant.step(h, vs)
    return {u: c.snapshot() for u, c in controllers.items()}


def prbs_seed(seed: int, unit_index: int) -> int:
    """The commissioning PRBS register seed of unit ``unit_index`` for commissioning seed
    ``seed`` (a non-zero 15-bit value; distinct for the units of one system)."""
    return 1 + (7919 * seed + 1237 * unit_index) % 32766


def commission(
    op: OperatingPoint, config: ControllerConfig, signal: str, seconds: float, seed: int
) -> dict[str, Any]:
    """Identifier snapshot after ``seconds`` of APSS operation under random torque noise."""
    ctl = Controller(config)
    h = config.period_s
    n = round(seconds / h)
    return commission_lockstep(SmibAdapter(op, "apss"), {"G1": ctl}, signal, h, n, seed)["G1"]


def check_run_args(pss: str, input_signal: str) -> None:
    """Validate a runner's stabiliser and input names (ConfigError naming the option)."""
    if pss not in PSS_KINDS:
        raise ConfigError("pss", f"must be one of {list(PSS_KINDS)}, got {pss!r}")
    if input_signal not in INPUT_SIGNALS:
        raise ConfigError("input", f"must be one of {list(INPUT_SIGNALS)}, got {input_signal!r}")


STUDY_WASHOUT_S = {"speed": 3.0, "dp": 0.3}
"""Washout on the APSS input in the studies, s: speed 3 s (the five machines' common
frequency offset and the single machine's standing output against the AVR); ΔP 0.3 s
(docs/apss.md, "ΔP input")."""


DP_ALPHA_MIN_RATIO = 0.95
"""``pole_shift.alpha_min_ratio`` of the studies' ΔP configuration."""


def apss_config(input_signal: str) -> ControllerConfig:
    """The APSS configuration of the studies, one per input for all scenarios (docs/apss.md,
    "Study configuration"): the controller defaults with the input's washout
    (:data:`STUDY_WASHOUT_S`); on ΔP also α ≥ :data:`DP_ALPHA_MIN_RATIO`·α_s and
    ``pole_shift.hold_on_gate`` (the output held on samples the innovation gate refuses:
    smib-fault 1.022 → 0.953 × none). Both with the supervisor on (docs/apss.md,
    "Supervisor"): in the five-machine library it takes the APSS's losses of synchronism
    from 39 of 360 runs to 2, and leaves the thesis scenarios as they were."""
    check_run_args("apss", input_signal)
    supervisor = SupervisorConfig(enabled=True)
    if input_signal == "dp":
        # α ≥ 0.95 α_s on ΔP: 3 of the 5 single-machine scenarios ≤ none against 2 with the
        # 0.85 (docs/apss.md, "ΔP input")
        return ControllerConfig(
            input_signal=InputSignal.DP,
            washout_s=STUDY_WASHOUT_S["dp"],
            pole_shift=PoleShiftConfig(alpha_min_ratio=DP_ALPHA_MIN_RATIO, hold_on_gate=True),
            supervisor=supervisor,
        )
    return ControllerConfig(
        input_signal=InputSignal.SPEED, washout_s=STUDY_WASHOUT_S["speed"], supervisor=supervisor
    )


def run_smib(
    scenario: Scenario,
    pss: str,
    config: ControllerConfig | None = None,
    input_signal: str = "speed",
    commission_s: float = COMMISSION_S,
    gain_scale: float = 1.0,
    make_controller: Callable[[ControllerConfig], Controller] = Controller,
) -> RunResult:
    """Run one single-machine scenario with stabiliser ``pss`` (one of :data:`PSS_KINDS`);
    ``gain_scale`` multiplies a tuned fixed stabiliser's gain (the oracle's search).
    ``make_controller`` builds the run's APSS controllers (not the commissioning ones): the
    firmware ``Controller`` unless a study wraps it (``sim_hil.studies.forced_model``)."""
    check_run_args(pss, input_signal)
    cfg = config or apss_config(input_signal)
    op = operating_point(scenario)
    fixed, tunings = fixed_of(scenario, pss, gain_scale)
    plant = SmibAdapter(op, pss, fixed)
    controllers: dict[str, Controller] = {}
    if pss == "apss":
        ctl = make_controller(cfg)
        if commission_s > 0.0:
            ctl.restore(commission(op, cfg, input_signal, commission_s, scenario.seed))
        controllers["G1"] = ctl
    h = cfg.period_s
    n = round(scenario.duration_s / h)
    rec = run_lockstep(
        plant, controllers, input_signal, h, n, scenario.plant_events, f"{scenario.name} with {pss}"
    )
    from sim_hil.studies.smib_modal import SmibRunResult, add_modes  # imports this module

    logs = {k: v[:, 0] for k, v in rec.signals.items()}
    res = SmibRunResult(
        scenario.name,
        pss,
        rec.t,
        logs["domega"],
        logs["delta"],
        logs["pe"],
        logs["vt"],
        logs["efd"],
        logs["vs"],
        rec.states,
        rec.wall_s,
    )
    res.metrics = compute_metrics(rec.t, logs["domega"], logs["vs"], scenario)
    res.unit_vs = {"G1": logs["vs"]}
    res.seed = scenario.seed
    res.metrics["chatter_d2"] = max(unit_chatter(res.unit_vs).values())
    res.tunings = tunings
    return add_modes(res, scenario)


def fixed_of(
    scenario: Scenario, pss: str, gain_scale: float = 1.0
) -> tuple[FixedStabilisers | None, list[dict[str, Any]]]:
    """The tuned fixed stabilisers of choice ``pss`` for ``scenario`` (None unless ``pss``
    is ``pss1a-tuned`` or ``pss2b``), each gain times ``gain_scale``, and their tunings as
    JSON (with ``gain_scale``). The oracles are resolved to one of them with its best
    multiple before (:func:`sim_hil.studies.dispatch.runner_for`)."""
    from sim_hil.studies.stabilisers import FIXED_KINDS, fixed_stabilisers, tunings_of

    if pss.startswith("oracle-"):
        raise ConfigError(
            "pss", f"{pss} runs through sim_hil.studies.dispatch.runner_for (it searches first)"
        )
    if pss not in FIXED_KINDS:
        return None, []
    if not (math.isfinite(gain_scale) and gain_scale > 0.0):
        raise ConfigError("gain_scale", f"must be finite and > 0, got {gain_scale}")
    fixed = {
        u: (scale_gain(p, gain_scale), inp)
        for u, (p, inp) in fixed_stabilisers(scenario, pss).items()
    }
    tunings = []
    for t in tunings_of(scenario, pss):
        j = t.as_json()
        j["gain_scale"] = gain_scale
        j["params"] = {"type": t.kind, **dataclasses.asdict(scale_gain(t.params, gain_scale))}
        tunings.append(j)
    return fixed, tunings


def scale_gain(params: PSS1AParams | PSS2BParams, scale: float) -> PSS1AParams | PSS2BParams:
    """``params`` with its gain (PSS1A K_S, PSS2B K_S1) times ``scale``."""
    if isinstance(params, PSS2BParams):
        return dataclasses.replace(params, KS1=params.KS1 * scale)
    return dataclasses.replace(params, KS=params.KS * scale)


def _extrema(x: FloatArray) -> list[int]:
    """Indices of strict local extrema of x (sign changes of the first difference)."""
    d = np.diff(x)
    s = np.sign(d)
    idx = [i for i in range(1, len(s)) if s[i] != 0 and s[i - 1] != 0 and s[i] != s[i - 1]]
    return idx


def swing_iae(t: FloatArray, domega: FloatArray, scenario: Scenario) -> float:
    """``iae_swing`` (module docstring): Σ over the pieces of the run between its events of
    ∫|Δω| dt − |∫Δω dt| (rectangle rule at the samples, as ``iae_domega``), pu·s.

    ``domega`` is one speed per sample, or one column per machine (the pieces' terms are
    summed over the columns). A piece starts at the first sample at or after an event; the
    result is ≥ 0 and ≤ ``iae_domega`` (each term is, by the triangle inequality).
    """
    h = float(t[1] - t[0])
    dw = domega.reshape(len(t), -1)
    cuts = sorted({int(np.searchsorted(t, e.t - 1e-9 * h)) for e in scenario.plant_events})
    edges = [0] + [c for c in cuts if 0 < c < len(t)] + [len(t)]
    total = 0.0
    for lo, hi in itertools.pairwise(edges):
        piece = dw[lo:hi]
        total += float(np.sum(np.abs(piece)) - np.sum(np.abs(np.sum(piece, axis=0))))
    return max(0.0, total * h)  # ≥ 0 exactly; max() only absorbs rounding


def compute_metrics(
    t: FloatArray, domega: FloatArray, vs: FloatArray, scenario: Scenario
) -> dict[str, float]:
    """The five study metrics (see the module docstring)."""
    h = float(t[1] - t[0])
    if not np.all(np.isfinite(domega)):
        raise SimulationError(f"{scenario.name}: non-finite speed deviation in the results")
    iae = float(np.sum(np.abs(domega)) * h)
    swing = swing_iae(t, domega, scenario)
    peak = float(np.max(np.abs(domega)))
    t_last = scenario.last_event_s
    above = np.nonzero(np.abs(domega) > 0.05 * peak)[0] if peak > 0 else np.array([], int)
    settle = max(0.0, float(t[above[-1]]) - t_last) if above.size else 0.0
    t_first = scenario.first_event_s
    later = [e.t for e in scenario.plant_events if e.t > t_first + 0.2]
    t_next = later[0] if later else float(t[-1])
    win = (t >= t_first) & (t < t_next)
    seg = domega[win]
    ext = _extrema(seg)
    overshoot = math.nan
    damping = math.nan
    if len(ext) >= 2 and abs(seg[ext[0]]) > 0:
        overshoot = 100.0 * abs(seg[ext[1]]) / abs(seg[ext[0]])
    if len(ext) >= 3:
        p1, p2 = seg[ext[0]], seg[ext[2]]
        if p1 != 0 and p2 != 0 and np.sign(p1) == np.sign(p2) and abs(p2) < abs(p1):
            dec = math.log(abs(p1) / abs(p2))
            damping = dec / math.sqrt(4 * math.pi**2 + dec**2)
    return {
        "iae_domega": iae,
        "iae_swing": swing,
        "settling_time_s": settle,
        "overshoot_pct": overshoot,
        "damping_ratio": damping,
        "max_abs_u": float(np.max(np.abs(vs))),
    }

"""Typed, validated controller configuration.

Every section is a frozen dataclass whose fields carry their unit, range and meaning in
``field(metadata=...)``. :func:`from_mapping` builds a section from a plain mapping (YAML),
rejecting unknown keys, wrong types and out-of-range values with a
:class:`~firmware_py.errors.ConfigError` that names the field by its dotted path. The same
checks run when a dataclass is built directly in code (``__post_init__``).
"""

from __future__ import annotations

import dataclasses
import enum
import math
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import yaml

from firmware_py.errors import ConfigError

C = TypeVar("C")


def _f(
    default: Any,
    doc: str,
    lo: float | None = None,
    hi: float | None = None,
    lo_open: bool = False,
    hi_open: bool = False,
) -> Any:
    return field(
        default=default,
        metadata={"doc": doc, "lo": lo, "hi": hi, "lo_open": lo_open, "hi_open": hi_open},
    )


def _check_ranges(obj: object, prefix: str = "") -> None:
    for fld in dataclasses.fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, fld.name)
        name = f"{prefix}{fld.name}"
        lo, hi = fld.metadata.get("lo"), fld.metadata.get("hi")
        values: tuple[Any, ...] = value if isinstance(value, tuple) else (value,)
        for v in values:
            if isinstance(v, bool) or not isinstance(v, int | float):
                continue
            if not math.isfinite(v) and not (v == math.inf and hi is None):
                raise ConfigError(name, f"must be finite, got {v!r}")
            if lo is not None and (v < lo or (fld.metadata["lo_open"] and v == lo)):
                op = ">" if fld.metadata["lo_open"] else "≥"
                raise ConfigError(name, f"must be {op} {lo}, got {v!r}")
            if hi is not None and (v > hi or (fld.metadata["hi_open"] and v == hi)):
                op = "<" if fld.metadata["hi_open"] else "≤"
                raise ConfigError(name, f"must be {op} {hi}, got {v!r}")


class OutputMode(enum.Enum):
    """What the controller puts out (operator selectable)."""

    APSS = "apss"
    CPSS = "cpss"
    OFF = "off"


class InputSignal(enum.Enum):
    """Which measured signal the controller regulates (the caller feeds it to ``step``)."""

    SPEED = "speed"
    """ω0·Δω in electrical rad/s (default: docs/apss.md, "ΔP input")."""
    DP = "dp"
    """ΔP_e in pu, the thesis's choice."""


class WarmupOutput(enum.Enum):
    """Output while the identifier warms up."""

    ZERO = "zero"
    CPSS = "cpss"


@dataclass(frozen=True)
class IdentifierConfig:
    """FLN identifier: RLS with variable forgetting factor (eqs. 2.25-2.31)."""

    lambda0: float = _f(0.99, "λ0 of eq. 2.28: memory of the forgetting-factor recursion", 0, 1)
    sigma0: float = _f(
        0.1, "Σ0 of eq. 2.30, in (units of y)²: error energy that drives λ down", 0, None, True
    )
    lambda_min: float = _f(0.98, "λ_min of eq. 2.31", 0, 1, True)
    lambda_max: float = _f(0.999, "λ_max of eq. 2.31", 0, 1, True)
    p0: float = _f(1e3, "initial covariance P(0) = p0·Π", 0, None, True)
    p_max: float = _f(
        1e5,
        "bound on P's eigenvalues in quiet operation (EFRA term, see identifier.py)",
        0,
        None,
        True,
    )
    beta: float = _f(1e-6, "β: floor term added to P each step", 0, None)
    excitation_min: float = _f(
        1e-8,
        "φᵀφ below this (units of y², u²): no update (frozen for lack of excitation); 0: never",
        0,
        None,
    )
    theta_limit: float = _f(
        1e6, "‖θ‖ beyond this counts as divergence (the update is rejected)", 0, None, True
    )
    a0: tuple[float, ...] = _f((), "initial a1 … a_n (n = order; empty: zeros)")
    b0: tuple[float, ...] = _f((), "initial b1 … b_n (n = order; empty: zeros)")
    innovation_gate: float = _f(
        1.0,
        "γ of the innovation gate: an update whose a-priori error e has e² > γ·m² (m² the "
        "running mean of y² over innovation_window samples) is skipped as an outlier, at most "
        "innovation_gate_max times in a row (0: no gate, the thesis)",
        0,
        1e6,
    )
    innovation_window: int = _f(
        20, "samples of the running mean m² of the innovation gate", 1, 10**5
    )
    innovation_gate_max: int = _f(
        5, "longest run of skipped updates: after it the change is taken as real", 0, 10**5
    )
    order: int = _f(
        3,
        "ARMA order n of the model (thesis: 3); the FLN has 4n − 2 enhanced inputs. Order 3 runs "
        "the plain-float hot path, 4-6 a numpy path (see identifier_n.py)",
        3,
        6,
    )

    def __post_init__(self) -> None:
        _check_ranges(self, "identifier.")
        for name in ("a0", "b0"):
            if len(getattr(self, name)) not in (0, self.order):
                raise ConfigError(
                    f"identifier.{name}",
                    f"must have order = {self.order} values (or none), got "
                    f"{len(getattr(self, name))}",
                )

    @classmethod
    def thesis(cls, **changes: Any) -> IdentifierConfig:
        """The thesis's identifier (eqs. 2.25-2.31, no innovation gate) with the settings this
        project used before the product defaults (λ_max 0.995), with ``changes`` applied."""
        base: dict[str, Any] = {"innovation_gate": 0.0, "lambda_max": 0.995}
        base.update(changes)
        return cls(**base)

    @property
    def a_init(self) -> tuple[float, ...]:
        """Initial a1 … a_n (``a0``, or zeros)."""
        return self.a0 if self.a0 else (0.0,) * self.order

    @property
    def b_init(self) -> tuple[float, ...]:
        """Initial b1 … b_n (``b0``, or zeros)."""
        return self.b0 if self.b0 else (0.0,) * self.order
        if self.lambda_min > self.lambda_max:
            raise ConfigError("identifier.lambda_min", "must be ≤ identifier.lambda_max")
        if self.p0 > self.p_max:
            raise ConfigError("identifier.p0", "must be ≤ identifier.p_max")

    @property
    def delta(self) -> float:
        """δ of the bound term: an unexcited eigenvalue settles at p_max when λ = λ_max."""
        lam = self.lambda_max if self.lambda_max < 1.0 else self.lambda_min
        return (1.0 / lam - 1.0) / self.p_max

    @property
    def p_trace_limit(self) -> float:
        """Hard bound on trace(P): an update beyond it counts as divergence."""
        return 1e3 * 10 * self.p_max


CRITERIA = ("thesis", "predictive")
SHIFTS = ("all", "modal")
NO_STABLE_F_ACTIONS = ("fallback", "unguarded")


@dataclass(frozen=True)
class PoleShiftConfig:
    """Self-optimising pole-shift control (eqs. 4.11-4.27) and its predictive variant.

    The thesis law is ``PoleShiftConfig.thesis()``: one-step criterion (eq. 4.20), every pole
    shifted (A(αz⁻¹), eq. 4.10), the symmetric interval of eq. 4.21, no controller-pole guard
    and no α slew limit. The defaults are the product's law (docs/apss.md).
    """

    sigma: float = _f(0.1, "security coefficient σ of eq. 3.27", 0, 1, False, True)
    alpha_cap: float = _f(
        1.0,
        "upper bound on |α| besides eq. 3.27 (1.0: never less damped than open loop; "
        "inf: the thesis's full range)",
        0,
        None,
        True,
    )
    alpha_min_ratio: float = _f(
        0.92,
        "lower end of the α interval as a fraction of α_s: −1 is the thesis's (−α_s, α_s); "
        "0.92 shifts the poles by at most 8 % per period (docs/apss.md)",
        -1,
        1,
        False,
        True,
    )
    optimizer: str = _f("exact", "'exact' (candidate set) or 'newton' (eq. 4.27)")
    newton_alpha0: float = _f(0.7, "α0 of eq. 4.27", -1e3, 1e3)
    newton_eta: float = _f(1e-6, "η of eq. 4.27 (regularising gradient term)", 0, None)
    newton_tol: float = _f(1e-7, "Newton stopping tolerance on |Δα|", 0, None, True)
    newton_max_iter: int = _f(20, "Newton iteration limit", 1, 1000)
    max_condition: float = _f(1e8, "largest acceptable 1-norm condition number of M", 1, None)
    b1_min: float = _f(1e-6, "|b1| below this: MV criterion undefined, fixed α used", 0, None)
    alpha_fallback: float = _f(0.7, "α used when the criterion is undefined (b1 ≈ 0)", -1, 1)
    reference_feedforward: bool = _f(True, "add H·y_r with H = A(α)|z=1 / B(1)")
    hold_on_gate: bool = _f(
        False,
        "hold the previous output on a sample the identifier's innovation gate refused "
        "(IDENT_GATED): the control law's regressor then holds the same outlier (the ΔP "
        "study configuration sets it; docs/apss.md, 'ΔP input')",
    )
    reference_after: int = _f(
        0,
        "identifier updates before the reference y_r is followed (regulation to 0 until "
        "then; 0: at once, the thesis). A reference step met by the prior model (b1 far from "
        "the plant's) drives u to its limits and an unstable plant out of reach",
        0,
        10**9,
    )
    effort_weight: float = _f(
        0.0,
        "ρ_u, (units of y / units of u)²: J += ρ_u·u² (generalised minimum variance; "
        "0: the thesis's eq. 4.20)",
        0,
        None,
    )
    increment_weight: float = _f(
        0.0,
        "ρ_Δ, (units of y / units of u)²: J += ρ_Δ·(u − u(t−1))² (penalises the "
        "sample-to-sample alternation; 0: the thesis's eq. 4.20)",
        0,
        None,
    )
    criterion: str = _f(
        "predictive",
        "'thesis': J = (ŷ(t+1) − y_r)² (eq. 4.20); 'predictive': J = Σ_{j=N1..N2} "
        "(ŷ(t+j) − y_r)² with u(t) held over the horizon (poleshift.py, Notes)",
    )
    horizon: int = _f(3, "N2: last step of the predictive criterion, periods", 1, 50)
    horizon_start: int = _f(1, "N1: first step of the predictive criterion, periods", 1, 50)
    shift: str = _f(
        "modal",
        "'all': every pole of A moves to α·p (eq. 4.10, the thesis); 'modal': only the "
        "oscillatory poles within modal_band_hz and any pole with |p| ≥ 1 (docs/apss.md)",
    )
    modal_band_hz: tuple[float, float] = _f(
        (0.1, 4.0), "frequency band (Hz) of the poles that shift: 'modal' moves these", 0, None
    )
    f_root_max: float = _f(
        1.0,
        "largest allowed |root| of the controller polynomial F: an α whose F has a root at or "
        "beyond it is never used (inf: no guard, the thesis)",
        0,
        None,
        True,
    )
    no_stable_f: str = _f(
        "fallback",
        "when no admissible α gives F within f_root_max: 'fallback' (unusable result, the "
        "controller outputs the CPSS: the product) or 'unguarded' (the unguarded optimum is "
        "used and flagged F_UNGUARDED: for plants without a CPSS, e.g. the ARMA studies)",
    )
    alpha_slew: float = _f(
        0.01,
        "largest change of α from one period to the next (inf: none, the thesis)",
        0,
        None,
        True,
    )

    def __post_init__(self) -> None:
        _check_ranges(self, "pole_shift.")
        if self.optimizer not in ("exact", "newton"):
            raise ConfigError(
                "pole_shift.optimizer", f"must be 'exact' or 'newton', got {self.optimizer!r}"
            )
        if self.criterion not in CRITERIA:
            raise ConfigError(
                "pole_shift.criterion", f"must be one of {list(CRITERIA)}, got {self.criterion!r}"
            )
        if self.no_stable_f not in NO_STABLE_F_ACTIONS:
            raise ConfigError(
                "pole_shift.no_stable_f",
                f"must be one of {list(NO_STABLE_F_ACTIONS)}, got {self.no_stable_f!r}",
            )
        if self.shift not in SHIFTS:
            raise ConfigError(
                "pole_shift.shift", f"must be one of {list(SHIFTS)}, got {self.shift!r}"
            )
        if self.horizon_start > self.horizon:
            raise ConfigError("pole_shift.horizon_start", "must be ≤ pole_shift.horizon")
        lo, hi = self.modal_band_hz
        if not lo < hi:
            raise ConfigError("pole_shift.modal_band_hz", f"must be (low, high), got {(lo, hi)}")
        if self.optimizer == "newton" and (
            self.criterion != "thesis" or self.shift != "all" or math.isfinite(self.f_root_max)
        ):
            raise ConfigError(
                "pole_shift.optimizer",
                "'newton' is the thesis's iteration (eq. 4.27): it needs criterion 'thesis', "
                "shift 'all' and f_root_max inf",
            )

    @classmethod
    def thesis(cls, **changes: Any) -> PoleShiftConfig:
        """The thesis's law (eqs. 4.10-4.27) with ``changes`` applied (see the class doc)."""
        base: dict[str, Any] = {
            "criterion": "thesis",
            "shift": "all",
            "alpha_min_ratio": -1.0,
            "f_root_max": math.inf,
            "alpha_slew": math.inf,
        }
        base.update(changes)
        return cls(**base)


@dataclass(frozen=True)
class CpssConfig:
    """Digital PSS1A (Appendix B.4/B.5 data by default), input ΔP in pu, output Vs in pu."""

    KS: float = _f(0.02, "stabilizer gain K_S, pu/pu", -100, 100)
    T1: float = _f(0.1, "lead-lag 1 numerator time constant, s", 0, 10)
    T2: float = _f(0.01, "lead-lag 1 denominator time constant, s", 0, 10)
    T3: float = _f(0.1, "lead-lag 2 numerator time constant, s", 0, 10)
    T4: float = _f(0.01, "lead-lag 2 denominator time constant, s", 0, 10)
    T5: float = _f(2.85, "washout time constant, s", 0, 100, True)
    T6: float = _f(0.005, "input transducer lag, s", 0, 1)
    A1: float = _f(0.0, "filter 1/(1 + A1 s + A2 s²): A1, s", 0, 10)
    A2: float = _f(0.0, "filter 1/(1 + A1 s + A2 s²): A2, s²", 0, 10)
    VSTMAX: float = _f(0.1, "output upper limit, pu (u_max clamps the output as well)", -10, 10)
    VSTMIN: float = _f(-0.1, "output lower limit, pu (u_min clamps the output as well)", -10, 10)
    prewarp_hz: float = _f(
        1.0, "Tustin pre-warping frequency, Hz (0: none); below Nyquist of rate_hz", 0, 10
    )

    def __post_init__(self) -> None:
        _check_ranges(self, "cpss.")
        if self.VSTMIN > self.VSTMAX:
            raise ConfigError("cpss.VSTMIN", "must be ≤ cpss.VSTMAX")
        for num, den in (("T1", "T2"), ("T3", "T4")):
            if getattr(self, den) == 0.0 and getattr(self, num) != 0.0:
                raise ConfigError(f"cpss.{den}", f"is 0 while cpss.{num} is not (improper lead)")
        if self.A2 == 0.0 and self.A1 != 0.0:
            pass  # a first-order filter 1/(1 + A1 s): proper, allowed


@dataclass(frozen=True)
class CommissioningConfig:
    """Excitation for the identifier while commissioning (off in service).

    While :meth:`~firmware_py.controller.Controller.set_commissioning` is on, a pseudo-random
    binary sequence (PRBS, ±``dither_amplitude``) is added to the output of the selected mode
    (OFF or CPSS while commissioning) before the limits, so the identifier sees an input it
    can separate from the plant's own noise: with feedback alone u is a function of past y
    and the model is not identifiable (docs/apss.md, "Commissioning").
    """

    dither_amplitude: float = _f(0.05, "PRBS amplitude while commissioning, pu", 0, 0.5)
    dither_bit_periods: int = _f(1, "sampling periods per PRBS bit", 1, 1000)
    dither_seed: int = _f(1, "initial state of the 15-bit PRBS register (non-zero)", 1, 32767)
    max_s: float = _f(
        300.0,
        "longest an operator's commission command keeps the dither on, s; it then stops by "
        "itself (the studies commission for 60 s)",
        1,
        3600,
    )


@dataclass(frozen=True)
class SupervisorConfig:
    """Hands the APSS over to the CPSS or to zero output (``fallback``; DEGRADED,
    Status.SUPERVISOR) when its own output
    says it is not damping its unit, and back when that has passed (docs/apss.md,
    "Supervisor"). Counted in sampling periods; off unless ``enabled`` (the studies turn it
    on: :func:`sim_hil.studies.runner.apss_config`).

    Triggers: the APSS output at a limit for more than ``limit_periods`` consecutive
    periods; no electromechanical mode to shift (``Status.NO_MODE``, the output then 0) for
    more than ``no_mode_periods``; the running mean of its output (first-order, time
    constant ``bias_periods``) beyond ``bias_fraction`` of the output limit on its side. A
    damping signal averages out within a few swings; one that stays on one side moves the
    unit's field and so its operating point (in the five-machine studies the APSS that reads
    the system's frequency change as its own swing holds V_s near −0.05 pu for seconds and
    its machine drifts out of step); ``growth_half_cycles`` half-cycles of the input in a row
    each peaking more than ``growth_ratio`` × the one before (which lasted at least half as
    long: not the partial first half-cycle of a disturbance) while the APSS output reached
    ``growth_output_fraction`` of its limit (an APSS that pumps the oscillation up at its
    limits, changing side every half-cycle, which the at-limit trigger never sees for 1 s in
    a row). While handed over the pole shift still runs in shadow (its output is not sent);
    the APSS returns after at least the hold once its shadow output has been inside the
    limits, with a mode found, not growing and its running mean below half the bias
    threshold, for ``return_periods`` in a row. The hold is ``hold_periods`` and doubles at
    each hand-over that follows a run shorter than four times the next hold, up to
    ``hold_max_periods``. The rate limiter makes both transfers bumpless.
    """

    enabled: bool = _f(False, "hand over on the triggers below")
    fallback: WarmupOutput = _f(
        WarmupOutput.CPSS, "output while handed over: cpss (the CPSS) or zero (no PSS)"
    )
    limit_periods: int = _f(20, "APSS output at a limit for more than this: hand over", 1, 10**5)
    bias_periods: int = _f(
        200, "time constant of the running mean of the APSS output, periods", 1, 10**5
    )
    bias_fraction: float = _f(
        0.1, "|running mean| above this fraction of the output limit: hand over", 0, 1, True
    )
    no_mode_periods: int = _f(20, "no mode to shift for more than this: hand over", 1, 10**5)
    growth_ratio: float = _f(
        1.2, "an input half-cycle peaking this much above the one before grows", 1, None, True
    )
    growth_half_cycles: int = _f(
        2, "growing half-cycles in a row while the APSS acts: hand over", 1, 1000
    )
    growth_output_fraction: float = _f(
        0.5, "the APSS acts when its output reaches this fraction of the limit", 0, 1
    )
    hold_periods: int = _f(100, "least periods handed over before a return", 1, 10**6)
    hold_max_periods: int = _f(
        1600, "bound of the hold, which doubles at each hand-over after a short run", 1, 10**7
    )
    return_periods: int = _f(40, "clean shadow periods in a row to return", 1, 10**5)

    def __post_init__(self) -> None:
        _check_ranges(self, "supervisor.")


@dataclass(frozen=True)
class ControllerConfig:
    """The whole controller: rates, limits, state machine and the three algorithms."""

    rate_hz: float = _f(20.0, "sampling (control) rate, Hz (a PSS needs ≥ 5 Hz)", 5, 1000)
    input_signal: InputSignal = _f(
        InputSignal.SPEED, "measured signal: speed (ω0·Δω, rad/s) or dp (ΔP_e, pu)"
    )
    washout_s: float = _f(
        0.0, "washout time constant on the measurement, s (0: none; use ~3 s with dp)", 0, 100
    )
    u_max: float = _f(
        0.1,
        "output upper limit, pu (the service also keeps it within the Vs range of pss.dbc)",
        0,
        100,
    )
    u_min: float = _f(
        -0.1,
        "output lower limit, pu (the service also keeps it within the Vs range of pss.dbc)",
        -100,
        0,
    )
    rate_limit: float = _f(2.0, "output rate limit, pu/s, ≤ 1e4 (inf: none)", 0, None, True)
    failsafe_rate: float = _f(
        4.0, "ramp rate towards 0 in FAILSAFE, pu/s (0 within 10 s from a limit)", 0, 1e4, True
    )
    input_limit: float = _f(10.0, "|measurement| beyond this is invalid, pu", 0, None, True)
    warmup_samples: int = _f(40, "identifier updates before APSS output is used", 0, 10**6)
    warmup_output: WarmupOutput = _f(WarmupOutput.CPSS, "output during warm-up: cpss or zero")
    mode: OutputMode = _f(OutputMode.APSS, "initial output mode: apss, cpss or off")
    max_invalid: int = _f(3, "consecutive invalid samples tolerated before FAILSAFE", 0, 1000)
    recovery_samples: int = _f(10, "consecutive valid samples to leave FAILSAFE", 1, 10_000)
    identifier: IdentifierConfig = field(default_factory=IdentifierConfig)
    pole_shift: PoleShiftConfig = field(default_factory=PoleShiftConfig)
    cpss: CpssConfig = field(default_factory=CpssConfig)
    commissioning: CommissioningConfig = field(default_factory=CommissioningConfig)
    supervisor: SupervisorConfig = field(default_factory=SupervisorConfig)

    def __post_init__(self) -> None:
        _check_ranges(self, "")
        if self.u_min > 0.0 or self.u_max < 0.0:
            raise ConfigError("u_min", "limits must bracket 0 (fail-safe output is 0)")
        if self.u_min >= self.u_max:
            raise ConfigError("u_min", "must be < u_max")
        if self.commissioning.dither_amplitude > min(-self.u_min, self.u_max):
            raise ConfigError(
                "commissioning.dither_amplitude", "must lie within both output limits"
            )
        if math.isfinite(self.rate_limit) and self.rate_limit > 1e4:
            raise ConfigError("rate_limit", f"must be ≤ 1e4 pu/s or inf, got {self.rate_limit!r}")
        ramp_s = max(-self.u_min, self.u_max) / self.failsafe_rate
        if ramp_s > 10.0:
            raise ConfigError(
                "failsafe_rate",
                f"{self.failsafe_rate!r} pu/s takes {ramp_s:.3g} s from the output limit to 0; "
                "fail-safe must reach 0 within 10 s",
            )
        # Cross-field checks that the objects would otherwise only fail at construction
        # (the class of a config that passes --check and then crashes at start).
        cpss = self.cpss
        if isinstance(cpss, CpssConfig) and cpss.prewarp_hz >= self.rate_hz / 2:
            raise ConfigError(
                "cpss.prewarp_hz",
                f"{cpss.prewarp_hz!r} Hz is at or above Nyquist of rate_hz {self.rate_hz!r}"
                f" ({self.rate_hz / 2:g} Hz)",
            )

    @property
    def period_s(self) -> float:
        """Sampling period h = 1/rate, s."""
        return 1.0 / self.rate_hz


# -- building from mappings (YAML) ------------------------------------------------------------


def _convert(tp: Any, value: Any, name: str) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp) and isinstance(tp, type):
        if not isinstance(value, Mapping):
            raise ConfigError(name, f"must be a mapping, got {type(value).__name__}")
        return from_mapping(tp, value, prefix=f"{name}.")
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        allowed = [m.value for m in tp]
        if isinstance(value, tp):
            return value
        if value not in allowed:
            raise ConfigError(name, f"must be one of {allowed}, got {value!r}")
        return tp(value)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(name, f"must be true or false, got {value!r}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(name, f"must be an integer, got {value!r}")
        return value
    if tp is float:
        if isinstance(value, str) and value.strip().lower() in ("inf", ".inf", "infinity"):
            return math.inf
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(name, f"must be a number, got {value!r}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(name, f"must be a string, got {value!r}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:  # tuple[float, ...]: any length
            if not isinstance(value, list | tuple):
                raise ConfigError(name, f"must be a list of values, got {value!r}")
            args = (args[0],) * len(value)
        if not isinstance(value, list | tuple) or len(value) != len(args):
            raise ConfigError(name, f"must be a list of {len(args)} values, got {value!r}")
        return tuple(
            _convert(a, v, f"{name}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=True))
        )
    if origin in (types.UnionType, typing.Union):
        members = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None:
            return None
        return _convert(members[0], value, name)
    raise ConfigError(name, f"unsupported field type {tp!r}")  # pragma: no cover


def from_mapping(cls: type[C], data: Mapping[str, Any], prefix: str = "") -> C:
    """Build dataclass ``cls`` from ``data``; unknown keys and bad values raise ConfigError."""
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    for key in data:
        if key not in names:
            raise ConfigError(
                f"{prefix}{key}", f"unknown setting (known: {', '.join(sorted(names))})"
            )
    kwargs = {k: _convert(hints[k], v, f"{prefix}{k}") for k, v in data.items()}
    try:
        return cls(**kwargs)
    except ConfigError as exc:
        if prefix and not exc.field.startswith(prefix):
            # "identifier.x" under prefix "controller.identifier." → "controller.identifier.x";
            # "cpss.x" raised by ControllerConfig under "controller." → "controller.cpss.x"
            head, _, rest = exc.field.partition(".")
            name = rest if rest and prefix.endswith(f"{head}.") else exc.field
            raise ConfigError(f"{prefix}{name}", exc.message) from None
        raise


def to_mapping(obj: object) -> dict[str, Any]:
    """The inverse of :func:`from_mapping`: plain data for YAML/JSON (enums as values)."""
    out: dict[str, Any] = {}
    for fld in dataclasses.fields(obj):  # type: ignore[arg-type]
        v = getattr(obj, fld.name)
        if dataclasses.is_dataclass(v):
            out[fld.name] = to_mapping(v)
        elif isinstance(v, enum.Enum):
            out[fld.name] = v.value
        elif isinstance(v, tuple):
            out[fld.name] = list(v)
        elif isinstance(v, float) and math.isinf(v):
            out[fld.name] = "inf"
        else:
            out[fld.name] = v
    return out


MAX_CONFIG_BYTES = 1 << 20
"""Largest configuration or scenario file read, bytes (a board config is a few kB)."""
MAX_CONFIG_DEPTH = 32
"""Deepest nesting of mappings and lists accepted in one file."""
MAX_CONFIG_NODES = 100_000
"""Most scalars, mappings and lists accepted in one file."""


class _StrictLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses a key given twice in one mapping."""


def _strict_mapping(loader: _StrictLoader, node: yaml.MappingNode) -> dict[Any, Any]:
    seen: set[Any] = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=False)
        try:
            dup = key in seen
        except TypeError:  # an unhashable key; the constructor below names the problem
            break
        if dup:
            raise yaml.constructor.ConstructorError(
                "while constructing a mapping",
                node.start_mark,
                f"found duplicate key {key!r}",
                key_node.start_mark,
            )
        seen.add(key)
    return loader.construct_mapping(node, deep=True)


_StrictLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _strict_mapping)


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping from ``path``; every problem is a :class:`ConfigError` naming it.

    Refused: a file that cannot be read, more than :data:`MAX_CONFIG_BYTES` (at most that
    many bytes plus one are read, so ``/dev/zero`` costs 1 MiB), a NUL byte (a binary file),
    bytes that are not UTF-8, YAML errors, nesting deeper than :data:`MAX_CONFIG_DEPTH`,
    more than :data:`MAX_CONFIG_NODES` nodes, anchors and aliases, a key given twice in one
    mapping, and a top level that is not a mapping. An empty file is an empty mapping.
    """
    p = Path(path)
    name = str(p)
    try:
        with p.open("rb") as fh:
            raw = fh.read(MAX_CONFIG_BYTES + 1)
    except OSError as exc:
        raise ConfigError(name, f"cannot read: {exc.strerror or exc}") from exc
    if len(raw) > MAX_CONFIG_BYTES:
        raise ConfigError(name, f"larger than {MAX_CONFIG_BYTES} bytes; not a configuration")
    nul = raw.find(b"\0")
    if nul >= 0:
        raise ConfigError(name, f"binary file (NUL byte at offset {nul}); not YAML text")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(name, f"not UTF-8 text (byte offset {exc.start})") from None
    try:
        _check_structure(text, name)
        data = yaml.load(text, Loader=_StrictLoader)  # a SafeLoader subclass: safe
    except yaml.YAMLError as exc:
        raise ConfigError(name, f"not valid YAML: {exc}") from None
    except RecursionError:  # unreachable after the depth check; kept as a guard
        raise ConfigError(name, "nested too deeply") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(name, "top level must be a mapping")
    return data


def _check_structure(text: str, name: str) -> None:
    """Bound depth and size, refuse aliases: one pass over the parser's events (iterative,
    so a deeply nested file cannot exhaust the stack before it is refused)."""
    depth = nodes = 0
    for event in yaml.parse(text, Loader=yaml.SafeLoader):
        if isinstance(event, yaml.AliasEvent) or getattr(event, "anchor", None):
            raise ConfigError(name, f"anchors and aliases are not supported (line {_line(event)})")
        if isinstance(event, yaml.MappingStartEvent | yaml.SequenceStartEvent):
            depth += 1
            if depth > MAX_CONFIG_DEPTH:
                raise ConfigError(
                    name, f"nested deeper than {MAX_CONFIG_DEPTH} levels (line {_line(event)})"
                )
        elif isinstance(event, yaml.MappingEndEvent | yaml.SequenceEndEvent):
            depth -= 1
        if isinstance(event, yaml.NodeEvent):
            nodes += 1
            if nodes > MAX_CONFIG_NODES:
                raise ConfigError(name, f"more than {MAX_CONFIG_NODES} values; not a configuration")


def _line(event: yaml.Event) -> int:
    mark = event.start_mark
    return 0 if mark is None else int(mark.line) + 1

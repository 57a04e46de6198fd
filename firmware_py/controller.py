"""The controller: one pure object, no I/O and no clock, stepped once per sampling period.

``Controller.step(measurement)`` takes the newest ΔP sample (pu) and returns the output Vs (pu)
with a status. Per step, in order:

1. **Input check.** A sample flagged invalid by the caller, non-finite, or beyond
   ``input_limit`` is replaced by the last valid one (held) and flagged.
2. **Washout** of the measured ΔP (T = ``washout_s``): y = washout(ΔP). A torque step moves
   the steady state; without it a regulator with y_r = 0 would fight the new operating point.
3. **Identifier update** (:mod:`firmware_py.identifier`), only when the regressor φ(t) and
   the target y(t) hold no held sample (that is, the last four samples were valid) and the
   controller is not in FAILSAFE.
4. **Output law** by mode: APSS (pole shift, :mod:`firmware_py.poleshift`), CPSS
   (:mod:`firmware_py.cpss`, always stepped so a switch is bumpless) or OFF (0).
5. **Clamp** to [u_min, u_max] and **rate limit**; a final guard makes the output finite.

States: WARMUP (the identifier has fewer than ``warmup_samples`` updates; output per
``warmup_output``) → ACTIVE; DEGRADED while the pole-shift result is unusable (ill-conditioned
M, non-finite) or an external degrade (overruns) is set: the CPSS output is used;
FAILSAFE (more than ``max_invalid`` consecutive invalid samples, an identifier divergence,
or an external fail-safe request): ramp to 0 at ``failsafe_rate``, identifier frozen,
left after ``recovery_samples`` consecutive valid samples.
"""

from __future__ import annotations

import enum
import hashlib
import json
import math
import numbers
from dataclasses import dataclass
from typing import Any, Final

import numpy as np

from firmware_py.config import ControllerConfig, OutputMode, WarmupOutput, to_mapping
from firmware_py.cpss import DigitalPSS1A
from firmware_py.dsp import washout
from firmware_py.errors import SnapshotError
from firmware_py.identifier import FlnIdentifier
from firmware_py.identifier_n import FlnIdentifierN
from firmware_py.poleshift import PoleShiftController, PsFlag
from firmware_py.poleshift_n import PoleShiftControllerN
from firmware_py.poly import finite


class ControllerState(enum.Enum):
    """Health of the controller (independent of the operator's output mode)."""

    WARMUP = "warmup"
    ACTIVE = "active"
    DEGRADED = "degraded"
    FAILSAFE = "failsafe"


class Status(enum.IntFlag):
    """Per-step status bits (0: nothing to report)."""

    NONE = 0
    INVALID_INPUT = 1 << 0
    """The caller flagged the sample invalid (E2E, stale, repeated)."""
    NONFINITE_INPUT = 1 << 1
    INPUT_OUT_OF_RANGE = 1 << 2
    HELD_SAMPLE = 1 << 3
    """The last valid sample was used in place of this one."""
    IDENT_SKIPPED = 1 << 4
    """No identifier update this step (held sample in the regressor, or FAILSAFE)."""
    IDENT_DIVERGED = 1 << 5
    """An update was rejected as non-finite or out of bound; the identifier was reset."""
    PS_ILL_CONDITIONED = 1 << 6
    PS_B1_SMALL = 1 << 7
    PS_NONFINITE = 1 << 8
    OUTPUT_LIMITED = 1 << 9
    RATE_LIMITED = 1 << 10
    INPUT_LOST = 1 << 11
    """FAILSAFE reason: too many consecutive invalid samples."""
    EXTERNAL_FAILSAFE = 1 << 12
    """FAILSAFE reason: requested by the caller (e.g. E2E state INVALID)."""
    EXTERNAL_DEGRADE = 1 << 13
    """DEGRADED reason: requested by the caller (e.g. repeated deadline overruns)."""
    FALLBACK_CPSS = 1 << 14
    """The output came from the CPSS because the APSS result was unusable."""
    OUTPUT_NONFINITE = 1 << 15
    """The computed output was non-finite and was replaced (never sent)."""
    BAD_REFERENCE = 1 << 16
    """A non-finite reference was replaced by 0."""
    IDENT_LOW_EXCITATION = 1 << 17
    """No identifier update: too little excitation in the regressor (frozen)."""
    DITHER = 1 << 18
    """Commissioning: the PRBS dither was added to the output."""
    PS_NO_STABLE_F = 1 << 19
    """No admissible α gave a stable controller polynomial F (guard); CPSS output."""
    PS_NO_MODE = 1 << 20
    """Modal shift: the model has no oscillatory pole in the band to move; u is 0."""
    IDENT_GATED = 1 << 21
    """No identifier update: the a-priori error was an outlier (innovation gate)."""
    PS_F_UNGUARDED = 1 << 22
    """No admissible α gave a stable F and ``pole_shift.no_stable_f`` is 'unguarded': the
    unguarded optimum was used (its F has a root beyond ``f_root_max``)."""
    SUPERVISOR = 1 << 23
    """DEGRADED reason: the supervisor handed the APSS over to its fallback (its output sat
    at a limit or found no mode for too long, held a bias, or grew the oscillation:
    ``supervisor``; :attr:`Controller.supervisor_reason` says which)."""


# Plain ints for the hot path: IntFlag arithmetic costs about a microsecond per operation.
# Final: the compiled build reads them as constants, not from the module's dictionary, and
# mypy refuses a second assignment (a pole-shift flag once shadowed a status bit here).
# Status bits:
_BAD_REFERENCE: Final = int(Status.BAD_REFERENCE)
_EXTERNAL_DEGRADE: Final = int(Status.EXTERNAL_DEGRADE)
_FALLBACK_CPSS: Final = int(Status.FALLBACK_CPSS)
_HELD_SAMPLE: Final = int(Status.HELD_SAMPLE)
_IDENT_DIVERGED: Final = int(Status.IDENT_DIVERGED)
_IDENT_SKIPPED: Final = int(Status.IDENT_SKIPPED)
_INPUT_LOST: Final = int(Status.INPUT_LOST)
_INPUT_OUT_OF_RANGE: Final = int(Status.INPUT_OUT_OF_RANGE)
_INVALID_INPUT: Final = int(Status.INVALID_INPUT)
_NONFINITE_INPUT: Final = int(Status.NONFINITE_INPUT)
_OUTPUT_LIMITED: Final = int(Status.OUTPUT_LIMITED)
_OUTPUT_NONFINITE: Final = int(Status.OUTPUT_NONFINITE)
_PS_B1_SMALL: Final = int(Status.PS_B1_SMALL)
_EXTERNAL_FAILSAFE: Final = int(Status.EXTERNAL_FAILSAFE)
_IDENT_LOW_EXCITATION: Final = int(Status.IDENT_LOW_EXCITATION)
_PS_ILL_CONDITIONED: Final = int(Status.PS_ILL_CONDITIONED)
_PS_NONFINITE: Final = int(Status.PS_NONFINITE)
_RATE_LIMITED: Final = int(Status.RATE_LIMITED)
_INPUT_BAD: Final = _INVALID_INPUT | _NONFINITE_INPUT | _INPUT_OUT_OF_RANGE
_DITHER: Final = int(Status.DITHER)
_NO_STABLE_F: Final = int(Status.PS_NO_STABLE_F)
_NO_MODE: Final = int(Status.PS_NO_MODE)
_IDENT_GATED: Final = int(Status.IDENT_GATED)
_F_UNGUARDED: Final = int(Status.PS_F_UNGUARDED)
_SUPERVISOR: Final = int(Status.SUPERVISOR)
# States and modes, as constants (a compiled step reads an Enum member as two lookups):
_WARMUP: Final = ControllerState.WARMUP
_ACTIVE: Final = ControllerState.ACTIVE
_DEGRADED: Final = ControllerState.DEGRADED
_FAILSAFE: Final = ControllerState.FAILSAFE
_MODE_OFF: Final = OutputMode.OFF
_MODE_CPSS: Final = OutputMode.CPSS
# Pole-shift result bits (PsFlag):
_PSF_B1: Final = int(PsFlag.B1_SMALL)
_PSF_LIMITED: Final = int(PsFlag.LIMITED | PsFlag.UNREACHABLE)
_PSF_ILL: Final = int(PsFlag.ILL_CONDITIONED)
_PSF_NONFINITE: Final = int(PsFlag.NONFINITE)
_PSF_NO_STABLE_F: Final = int(PsFlag.NO_STABLE_F)
_PSF_NO_MODE: Final = int(PsFlag.NO_MODE)
_PSF_UNUSABLE: Final = _PSF_ILL | _PSF_NONFINITE | _PSF_NO_STABLE_F
_PSF_F_UNGUARDED: Final = int(PsFlag.F_UNGUARDED)

_STATUS: Final[dict[int, Status]] = {}
"""Status(flags) by flags value (at most 2¹⁸ entries: the bits of :class:`Status`)."""

SNAPSHOT_FORMAT = "fln-apss-controller/1"


@dataclass(init=False, slots=True)
class StepResult:
    """Output and status of one :meth:`Controller.step` (a value: read, do not assign).

    Not ``frozen``: a frozen dataclass's ``__init__`` sets each field through
    ``object.__setattr__``, and in the compiled (mypyc) build that made building this result
    about a fifth of the whole step (4.0 against 0.15 µs for an 11-field class, the
    hand-written ``__init__`` below being compiled).

    Attributes
    ----------
    cycle:
        Step counter (1 for the first step).
    u:
        Output Vs, pu: finite, within [u_min, u_max].
    state, mode:
        Controller health and the operator's output mode.
    flags:
        :class:`Status` bits of this step (FAILSAFE reasons included while they last).
    y:
        Washed-out measurement used by the identifier and the control law, pu.
    alpha:
        Pole-shift factor α* (NaN when the pole shift did not run).
    lam:
        Forgetting factor λ.
    error:
        A-priori prediction error of the identifier (NaN without update), pu.
    arma:
        Identified (a1 … a_n, b1 … b_n) (n = 3: (a1, a2, a3, b1, b2, b3)).
    u_cpss:
        What the CPSS would output, pu.
    """

    cycle: int
    u: float
    state: ControllerState
    mode: OutputMode
    flags: Status
    y: float
    alpha: float
    lam: float
    error: float
    arma: tuple[float, ...]
    u_cpss: float

    def __init__(
        self,
        cycle: int,
        u: float,
        state: ControllerState,
        mode: OutputMode,
        flags: Status,
        y: float,
        alpha: float,
        lam: float,
        error: float,
        arma: tuple[float, ...],
        u_cpss: float,
    ) -> None:
        self.cycle = cycle
        self.u = u
        self.state = state
        self.mode = mode
        self.flags = flags
        self.y = y
        self.alpha = alpha
        self.lam = lam
        self.error = error
        self.arma = arma
        self.u_cpss = u_cpss


class Prbs15:
    """Maximal-length pseudo-random binary sequence x¹⁵ + x¹⁴ + 1 (period 32 767 bits).

    Integer arithmetic only (the hot path, and bit-identical on every platform).
    """

    __slots__ = ("state",)

    def __init__(self, seed: int) -> None:
        self.state = (seed & 0x7FFF) or 1

    def next_bit(self) -> int:
        """The next bit (0 or 1)."""
        s = self.state
        bit = ((s >> 14) ^ (s >> 13)) & 1
        self.state = ((s << 1) | bit) & 0x7FFF
        return bit


def _config_hash(obj: object) -> str:
    text = json.dumps(to_mapping(obj), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


class Controller:
    """FLN + pole-shift adaptive PSS with CPSS fallback (see module docstring).

    Parameters
    ----------
    config:
        The whole controller configuration; :attr:`config.period_s` is the sampling period.

    Examples
    --------
    >>> ctl = Controller(ControllerConfig())
    >>> r = ctl.step(0.0)
    >>> r.u, r.state.value
    (0.0, 'warmup')
    """

    def __init__(self, config: ControllerConfig) -> None:
        self.config = config
        h = config.period_s
        n = config.identifier.order
        self._n3 = n == 3
        self.order = n
        """ARMA order n of the model (3: the plain-float hot path; 4-6: numpy)."""
        self.identifier: FlnIdentifier | FlnIdentifierN
        self.pole_shift: PoleShiftController | PoleShiftControllerN
        if self._n3:
            self.identifier = self._ident3 = FlnIdentifier(config.identifier)
            self.pole_shift = self._ps3 = PoleShiftController(
                config.pole_shift, config.u_min, config.u_max, h
            )
        else:
            self.identifier = self._identn = FlnIdentifierN(config.identifier)
            self.pole_shift = self._psn = PoleShiftControllerN(
                config.pole_shift, config.u_min, config.u_max, h, n
            )
        self.cpss = DigitalPSS1A(config.cpss, h)
        self._washout = washout(config.washout_s, h)
        self._du_max = config.rate_limit * h
        self._du_failsafe = config.failsafe_rate * h
        # the numbers of the configuration that step() reads, as attributes of this class
        # (as in PoleShiftController: the configuration is fixed, and not compiled)
        self._input_limit = config.input_limit
        self._max_invalid = config.max_invalid
        self._recovery_samples = config.recovery_samples
        self._warmup_samples = config.warmup_samples
        self._warmup_cpss = config.warmup_output is WarmupOutput.CPSS
        self._reference_after = config.pole_shift.reference_after
        self._hold_on_gate = config.pole_shift.hold_on_gate
        self._dither_amplitude = config.commissioning.dither_amplitude
        self._dither_bit_periods = config.commissioning.dither_bit_periods
        self._u_min = config.u_min
        self._u_max = config.u_max
        sv = config.supervisor
        self._sv_enabled = sv.enabled
        self._sv_limit = sv.limit_periods
        self._sv_no_mode = sv.no_mode_periods
        self._sv_hold_periods = sv.hold_periods
        self._sv_return = sv.return_periods
        self._sv_cpss = sv.fallback is WarmupOutput.CPSS
        self._sv_gain = 1.0 / sv.bias_periods
        self._sv_bias_hi = sv.bias_fraction * config.u_max
        self._sv_bias_lo = sv.bias_fraction * config.u_min
        self._sv_mean = 0.0  # running mean of the APSS's (shadow) output, limited
        self._sv_handed = False  # handed over to the CPSS by the supervisor
        self._sv_lim_run = 0  # consecutive APSS periods with the output at a limit
        self._sv_nm_run = 0  # consecutive APSS periods with no mode to shift
        self._sv_hold = 0  # periods left before a return is allowed
        self._sv_clean = 0  # consecutive clean shadow periods while handed over
        # growth trigger: the input's half-cycle peaks and the APSS output's (docs/apss.md)
        self._sv_growth = sv.growth_ratio
        self._sv_growth_half = sv.growth_half_cycles
        self._sv_act = sv.growth_output_fraction * min(config.u_max, -config.u_min)
        self._sv_hold_max = sv.hold_max_periods
        self._sv_hold_next = sv.hold_periods  # the next hand-over's hold (doubles, bounded)
        self._sv_run = 0  # APSS periods since the last return
        self._sv_sign = 0  # sign of the input in the current half-cycle (0: none yet)
        self._sv_peak = 0.0  # max |y| in the current half-cycle
        self._sv_p1 = math.inf  # peak of the last completed half-cycle
        self._sv_upk = 0.0  # max |APSS output| in the current half-cycle
        self._sv_upk1 = 0.0  # … in the last completed one
        self._sv_grow = 0  # completed half-cycles in a row that grew while the APSS acted
        self._sv_len = 0  # periods of the current half-cycle
        self._sv_len1 = 0  # … of the last completed one
        self.supervisor_reason = ""
        """Why the supervisor last handed over: limit, no_mode, bias or growth ('' never)."""
        self.mode = config.mode
        self.cycle = 0
        self._primed = False
        self._raw = 0.0
        self._y = [0.0] * (n + 1)  # y(t), y(t−1), …, y(t−n)
        self._u = [0.0] * n  # u(t−1), …, u(t−n)
        self._clean = 0  # consecutive valid samples (the identifier needs n + 1)
        self._n_invalid = 0
        self._n_valid = 0
        self._failsafe = 0  # Status bits of the active FAILSAFE reasons
        self._external_degrade = False
        self._commissioning = False
        self._prbs = Prbs15(config.commissioning.dither_seed)
        self._dither_bit = 0.0
        self._dither_left = 0
        self.counters: dict[str, int] = {
            "invalid_input": 0,
            "held_samples": 0,
            "ident_diverged": 0,
            "ps_unusable": 0,
            "failsafe_entries": 0,
            "output_nonfinite": 0,
            "supervisor_handovers": 0,
            "supervisor_limit": 0,
            "supervisor_no_mode": 0,
            "supervisor_bias": 0,
            "supervisor_growth": 0,
        }

    # -- operator and supervisor hooks -------------------------------------------------------
    def set_mode(self, mode: OutputMode) -> OutputMode:
        """Select APSS, CPSS or OFF; the rate limiter makes the transfer bumpless. APSS ends
        commissioning (the dither is never added to the APSS's output)."""
        old, self.mode = self.mode, mode
        if mode is OutputMode.APSS:
            self._commissioning = False
        return old

    def set_external_failsafe(self, active: bool) -> None:
        """Hold (or release) FAILSAFE on the caller's request, e.g. E2E state INVALID."""
        self._set_failsafe(_EXTERNAL_FAILSAFE, active)

    def set_external_degrade(self, active: bool) -> None:
        """Hold (or release) DEGRADED (CPSS output), e.g. after repeated overruns."""
        self._external_degrade = active

    def set_commissioning(self, active: bool, seed: int | None = None) -> bool:
        """Add (or stop adding) the PRBS dither of ``config.commissioning`` to the output;
        returns whether the dither is now on.

        For commissioning the identifier with the unit in OFF or CPSS mode: the dither is the
        excitation the identifier can separate from the plant's own noise. Off in service:
        refused (False) in APSS mode, ended by :meth:`set_mode` to APSS; never added in
        FAILSAFE. ``seed`` restarts the PRBS register (units commissioned together need
        different sequences, or each sees the others' dither as its own).
        """
        self._commissioning = active and self.mode is not OutputMode.APSS
        self._dither_left = 0
        if seed is not None:
            self._prbs = Prbs15(seed)
        return self._commissioning

    @property
    def commissioning(self) -> bool:
        """Whether the commissioning dither is on."""
        return self._commissioning

    @property
    def output(self) -> float:
        """The last output u(t−1), pu."""
        return self._u[0]

    def _set_failsafe(self, reason: int, active: bool) -> None:
        if active and not self._failsafe:
            self.counters["failsafe_entries"] += 1
        self._failsafe = (self._failsafe | reason) if active else (self._failsafe & ~reason)

    # -- the step ----------------------------------------------------------------------------
    def step(self, measurement: object, valid: object = True, y_ref: object = 0.0) -> StepResult:
        """Advance one sampling period with the newest ΔP sample (pu); never raises.

        The parameters take any object (``object``, not ``float``: a compiled build enforces
        annotations at the call, and a non-number must give a flagged result, not a
        ``TypeError``).

        Parameters
        ----------
        measurement:
            Newest measured ΔP, pu (or y of a test plant); a non-number (or a bool) is an
            invalid sample.
        valid:
            False when the caller knows the sample is bad (E2E error, stale, repeated).
        y_ref:
            Output reference y_r(t+1); 0 for a PSS; a non-number is replaced by 0 and flagged.
        """
        self.cycle += 1
        flags = 0
        if type(measurement) is float:  # the common case, checked first for speed
            x = measurement
        elif isinstance(measurement, numbers.Real) and not isinstance(measurement, bool):
            x = float(measurement)  # int and numpy scalars
        else:
            x, flags = math.nan, _INVALID_INPUT
        if not valid:
            flags |= _INVALID_INPUT
        if not finite(x):
            flags |= _NONFINITE_INPUT
        elif abs(x) > self._input_limit:
            flags |= _INPUT_OUT_OF_RANGE
        if type(y_ref) is float:
            ref = y_ref
        elif isinstance(y_ref, numbers.Real) and not isinstance(y_ref, bool):
            ref = float(y_ref)
        else:
            ref = math.nan
        if not finite(ref):
            ref, flags = 0.0, flags | _BAD_REFERENCE

        ok = not flags & _INPUT_BAD
        if ok:
            if not self._primed:  # start from steady state: no kick from the first sample
                self._primed = True
                if self._washout is not None:
                    self._washout.reset(x)
                self.cpss.reset(x)
            self._raw = x
            self._n_invalid = 0
            self._n_valid += 1
            self._clean += 1
        else:
            flags |= _HELD_SAMPLE
            self.counters["invalid_input"] += 1
            self.counters["held_samples"] += 1
            self._n_invalid += 1
            self._n_valid = 0
            self._clean = 0
        raw = self._raw

        # Fail-safe reasons that this object owns.
        if self._n_invalid > self._max_invalid:
            self._set_failsafe(_INPUT_LOST, True)
        elif self._n_valid >= self._recovery_samples:
            self._set_failsafe(_INPUT_LOST | _IDENT_DIVERGED, False)

        y = self._washout.step(raw) if self._washout is not None else raw
        u_cpss = self.cpss.step(raw)
        yh, uh = self._y, self._u
        n3 = self._n3
        if n3:
            yh[3], yh[2], yh[1], yh[0] = yh[2], yh[1], yh[0], y
        else:
            yh.insert(0, y)
            yh.pop()

        ident = self.identifier
        error = math.nan
        if self._clean > self.order and not self._failsafe:
            if n3:
                # update() with φ = enhanced_inputs(y(t−1) … u(t−3)), in plain floats
                error, _, diverged, frozen = self._ident3.update_signals(
                    yh[1], yh[2], yh[3], uh[0], uh[1], uh[2], y
                )
            else:
                error, _, diverged, frozen = self._identn.update_vec(
                    np.array(yh[1:]), np.array(uh), y
                )
            if frozen:
                gated = self._ident3.last_gated if n3 else self._identn.last_gated
                flags |= _IDENT_GATED if gated else _IDENT_LOW_EXCITATION
            if diverged:
                flags |= _IDENT_DIVERGED
                self.counters["ident_diverged"] += 1
                ident.reset()
                self._n_valid = 0
                self._set_failsafe(_IDENT_DIVERGED, True)
        else:
            flags |= _IDENT_SKIPPED
        # through the typed attribute on the order-3 path: a native call in the compiled build
        # (the union-typed self.identifier is a generic attribute lookup and call)
        arma: tuple[float, ...]
        if n3:
            arma, updates, lam = self._ident3.arma(), self._ident3.updates, self._ident3.lam
        else:
            arma, updates, lam = self._identn.arma(), self._identn.updates, self._identn.lam

        # Output law.
        alpha = math.nan
        sv_seen = False
        warm = updates >= self._warmup_samples
        if self._failsafe:
            state, target = _FAILSAFE, 0.0
            flags |= self._failsafe
        else:
            state = _ACTIVE if warm else _WARMUP
            if self._external_degrade:
                state = _DEGRADED
                flags |= _EXTERNAL_DEGRADE
            mode = self.mode
            if mode is _MODE_OFF:
                target = 0.0
            elif mode is _MODE_CPSS:
                target = u_cpss
            elif not warm:
                target = u_cpss if self._warmup_cpss else 0.0
            elif self._external_degrade:
                target, flags = u_cpss, flags | _FALLBACK_CPSS
            else:
                if ref != 0.0 and updates < self._reference_after:
                    ref = 0.0  # pole_shift.reference_after: the model is too young
                if n3:
                    ps_u, alpha, _, _, _, _, pf = self._ps3.compute_values(
                        (arma[0], arma[1], arma[2]),
                        (arma[3], arma[4], arma[5]),
                        yh[0],
                        yh[1],
                        yh[2],
                        uh[0],
                        uh[1],
                        ref,
                    )
                else:
                    n = self.order
                    ps_u, alpha, _, _, _, _, pf = self._psn.compute_values(
                        arma[:n], arma[n:], yh, uh, ref
                    )
                if pf & _PSF_B1:
                    flags |= _PS_B1_SMALL
                if pf & _PSF_NO_MODE:
                    flags |= _NO_MODE
                if pf & _PSF_F_UNGUARDED:
                    flags |= _F_UNGUARDED
                if pf & _PSF_LIMITED:
                    flags |= _OUTPUT_LIMITED
                if pf & _PSF_UNUSABLE:
                    self.counters["ps_unusable"] += 1
                    if pf & _PSF_ILL:
                        flags |= _PS_ILL_CONDITIONED
                    if pf & _PSF_NONFINITE:
                        flags |= _PS_NONFINITE
                    if pf & _PSF_NO_STABLE_F:
                        flags |= _NO_STABLE_F
                    state = _DEGRADED
                    target, flags = u_cpss, flags | _FALLBACK_CPSS
                elif flags & _IDENT_GATED and self._hold_on_gate:
                    target = uh[0]  # the sample is an outlier to the model: hold u(t−1)
                else:
                    target = ps_u
                if self._sv_enabled:
                    sv_seen = True
                    if self._supervise(ps_u, pf, pf & _PSF_UNUSABLE != 0, y):
                        state, flags = _DEGRADED, flags | _SUPERVISOR
                        if self._sv_cpss:
                            target, flags = u_cpss, flags | _FALLBACK_CPSS
                        else:
                            target = 0.0
        if not sv_seen and (
            self._sv_handed
            or self._sv_lim_run
            or self._sv_nm_run
            or self._sv_sign != 0
            or self._sv_mean != 0.0
        ):
            self._sv_reset()  # not in APSS operation: the supervisor starts afresh

        if self._commissioning and not self._failsafe:
            if self._dither_left <= 0:
                amp = self._dither_amplitude
                self._dither_bit = amp if self._prbs.next_bit() else -amp
                self._dither_left = self._dither_bit_periods
            self._dither_left -= 1
            target += self._dither_bit
            flags |= _DITHER

        # Clamp, rate limit, finite guard.
        u_prev = uh[0]
        if not finite(target):
            flags |= _OUTPUT_NONFINITE
            self.counters["output_nonfinite"] += 1
            target = 0.0
        u = min(self._u_max, max(self._u_min, target))
        if u != target:
            flags |= _OUTPUT_LIMITED
        du_max = self._du_failsafe if self._failsafe else self._du_max
        if u - u_prev > du_max:
            u, flags = u_prev + du_max, flags | _RATE_LIMITED
        elif u_prev - u > du_max:
            u, flags = u_prev - du_max, flags | _RATE_LIMITED
        if not finite(u):  # unreachable while u_prev is finite; kept as the last guard
            u, flags = 0.0, flags | _OUTPUT_NONFINITE
        if n3:
            uh[2], uh[1], uh[0] = uh[1], uh[0], u
        else:
            uh.insert(0, u)
            uh.pop()
        status = _STATUS.get(flags)
        if status is None:  # IntFlag(...) costs ~0.3 µs; a dozen combinations occur in practice
            status = _STATUS[flags] = Status(flags)
        return StepResult(
            self.cycle, u, state, self.mode, status, y, alpha, lam, error, arma, u_cpss
        )

    # -- supervisor --------------------------------------------------------------------------
    def _supervise(self, ps_u: float, pf: int, unusable: bool, y: float) -> bool:
        """One APSS period of the supervisor (``config.supervisor``); True while the output
        is handed over to the CPSS. ``ps_u`` is the pole shift's output before the limits
        (its shadow output while handed over), ``pf`` its flags, ``y`` the input sample."""
        limited = not unusable and (ps_u >= self._u_max or ps_u <= self._u_min)
        no_mode = pf & _PSF_NO_MODE != 0
        clipped = 0.0
        if not unusable:  # a NaN ps_u must not poison the mean
            clipped = min(self._u_max, max(self._u_min, ps_u))
            self._sv_mean += self._sv_gain * (clipped - self._sv_mean)
        mean = self._sv_mean
        biased = mean > self._sv_bias_hi or mean < self._sv_bias_lo
        self._sv_lim_run = self._sv_lim_run + 1 if limited else 0
        self._sv_nm_run = self._sv_nm_run + 1 if no_mode else 0
        # Growth: a half-cycle of the input (between sign changes) that peaks more than
        # growth_ratio × the one before while the APSS output reached growth_output_fraction
        # of its limit in it or in the one before; growth_half_cycles in a row hand over.
        sign = 1 if y > 0.0 else (-1 if y < 0.0 else self._sv_sign)
        if sign != self._sv_sign:
            if self._sv_sign != 0:
                peak = self._sv_peak
                acted = self._sv_upk >= self._sv_act or self._sv_upk1 >= self._sv_act
                # a reference half-cycle shorter than half this one is the partial first
                # half-cycle after a disturbance, not a swing that grew
                swing = 2 * self._sv_len1 >= self._sv_len
                if acted and swing and peak > self._sv_growth * self._sv_p1:
                    self._sv_grow += 1
                else:
                    self._sv_grow = 0
                self._sv_p1 = peak
                self._sv_upk1 = self._sv_upk
                self._sv_len1 = self._sv_len
            self._sv_sign = sign
            self._sv_peak = 0.0
            self._sv_upk = 0.0
            self._sv_len = 0
        self._sv_len += 1
        ay = abs(y)
        if ay > self._sv_peak:
            self._sv_peak = ay
        au = abs(clipped)
        if au > self._sv_upk:
            self._sv_upk = au
        growing = self._sv_grow >= self._sv_growth_half
        if not self._sv_handed:
            reason = ""
            if self._sv_lim_run > self._sv_limit:
                reason = "limit"
            elif self._sv_nm_run > self._sv_no_mode:
                reason = "no_mode"
            elif biased:
                reason = "bias"
            elif growing:
                reason = "growth"
            if reason:
                self._sv_handed = True
                if self._sv_run > 4 * self._sv_hold_next:  # a long good run: forget the past
                    self._sv_hold_next = self._sv_hold_periods
                self._sv_hold = self._sv_hold_next
                self._sv_hold_next = min(2 * self._sv_hold_next, self._sv_hold_max)
                self._sv_clean = 0
                self._sv_grow = 0
                self.supervisor_reason = reason
                self.counters["supervisor_handovers"] += 1
                self.counters["supervisor_" + reason] += 1
            else:
                self._sv_run += 1
            return self._sv_handed
        if self._sv_hold > 0:
            self._sv_hold -= 1
        settled = 2.0 * mean <= self._sv_bias_hi and 2.0 * mean >= self._sv_bias_lo
        clean = settled and not (limited or no_mode or unusable or self._sv_grow > 0)
        self._sv_clean = self._sv_clean + 1 if clean else 0
        if self._sv_hold == 0 and self._sv_clean >= self._sv_return:
            self._sv_handed = False
            self._sv_lim_run = self._sv_nm_run = self._sv_clean = self._sv_run = 0
        return self._sv_handed

    def _sv_reset(self) -> None:
        self._sv_handed = False
        self._sv_lim_run = self._sv_nm_run = self._sv_hold = self._sv_clean = 0
        self._sv_mean = 0.0
        self._sv_hold_next = self._sv_hold_periods
        self._sv_run = self._sv_sign = self._sv_grow = self._sv_len = self._sv_len1 = 0
        self._sv_peak = self._sv_upk = self._sv_upk1 = 0.0
        self._sv_p1 = math.inf

    @property
    def supervisor_handed_over(self) -> bool:
        """True while the supervisor has the output on the CPSS (docs/apss.md, "Supervisor")."""
        return self._sv_handed

    # -- snapshot ----------------------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        """Identifier state (θ, P, λ) with the hash of the identifier configuration."""
        return {
            "format": SNAPSHOT_FORMAT,
            "identifier_config_hash": _config_hash(self.config.identifier),
            "identifier": self.identifier.snapshot(),
        }

    def restore(self, snap: dict[str, Any]) -> None:
        """Restore a :meth:`snapshot`; raises :class:`SnapshotError` and changes nothing if bad."""
        if not isinstance(snap, dict) or snap.get("format") != SNAPSHOT_FORMAT:
            raise SnapshotError(f"not a controller snapshot of format {SNAPSHOT_FORMAT!r}")
        want = _config_hash(self.config.identifier)
        if snap.get("identifier_config_hash") != want:
            raise SnapshotError(
                "snapshot was taken with a different identifier configuration "
                f"(hash {snap.get('identifier_config_hash')!r}, now {want!r})"
            )
        inner = snap.get("identifier")
        if not isinstance(inner, dict):
            raise SnapshotError("controller snapshot has no identifier section")
        self.identifier.restore(inner)

"""Single machine infinite bus plant of thesis §4.3 and Appendix B.

The seventh-order machine (:mod:`~sim_hil.models.machine.seventh_order`) with its ST1A
exciter, the eq. B.8 governor, an optional continuous PSS1A (the CPSS) and an input for an
external supplementary signal V_s (the digital controller's output, added to the CPSS output
at the AVR summing junction), connected by two parallel lines with line transients
(:mod:`~sim_hil.models.network.two_line`) to an infinite bus.

State vector (one NumPy array at the API; Python floats inside the integrator)::

    δ, ω, λ_d, λ_q, λ_f, λ_kd, λ_kq | i_a_d, i_a_q, i_b_d, i_b_q | v_c, x_ll1, x_ll2, v_a, x_f
    | x_g | x6, xw, xa1, xa2, xl1, xl2 (only with a PSS1A) or the 19 PSS2B states (only
    with a PSS2B)

Integration: classical RK4 with a fixed step ``h ≤ SmibParams.max_step`` (default 2.5 ms;
:meth:`SmibPlant.step` splits its ``dt`` into equal sub-steps no longer than that). The
stiffest dynamics are the stator and line transients, seen in the rotor frame as modes at
the fundamental frequency: the machine-and-network DC offset (about ``−72 ± j369`` s⁻¹) and,
stiffer, the current circulating between the two parallel lines, ``−ω0 r/x ± jω0 =
−314 ± j377`` s⁻¹ (in the faulted network too, whose sections keep the same r/x). RK4 is
stable for ``|R(hλ)| ≤ 1``, which for that mode means ``h ≤ 5.4`` ms; at 5 ms the
amplification is 0.998, with no margin, and at 2.5 ms it is 0.46. The electromechanical
mode (about 1.7-1.9 Hz) is integrated with ``ωh ≈ 0.03``: against a 0.2 ms reference, the
default step's rotor angle error is below 1e-9 rad for a torque step and about 1e-4 rad for
the fault scenario (fault-current transients are where the error is). Pass a smaller
``max_step`` for accurate fault currents. The constructor checks the step against the
linearised plant in every topology and raises if RK4 would be unstable.

Divergence (any non-finite state) raises :class:`~firmware_py.errors.SimulationError`
naming the simulated time and the state.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace
from enum import StrEnum
from typing import Any, NamedTuple

import numpy as np

from firmware_py.errors import ConfigError, SimulationError
from sim_hil import jit
from sim_hil.blocks import FloatArray, rk4_combine, rk4_stage
from sim_hil.jit import jitable
from sim_hil.models.exciter.st1a import (
    ST1A,
    THESIS_ST1A,
    ST1AParams,
    st1a_ceiling,
    st1a_derivatives,
    st1a_regulator,
)
from sim_hil.models.governor.thesis_governor import (
    THESIS_GOVERNOR,
    ThesisGovernor,
    ThesisGovernorParams,
    governor_evaluate,
)
from sim_hil.models.machine.seventh_order import (
    THESIS_MACHINE,
    MachineKernel,
    SeventhOrderMachine,
    SeventhOrderMachineParams,
    machine_currents,
    machine_stator_derivatives,
    machine_stator_source,
)
from sim_hil.models.network.two_line import (
    THESIS_NETWORK,
    FaultSpec,
    LineKernel,
    LineTopology,
    TwoLineNetwork,
    TwoLineNetworkParams,
    network_evaluate,
    phasor_to_dq,
)
from sim_hil.models.operating_point import OperatingPoint, solve_power_flow
from sim_hil.models.pss.pss1a import (
    PSS1A,
    THESIS_PSS1A,
    PSS1AParams,
    pss1a_derivatives,
    pss1a_signals,
)
from sim_hil.models.pss.pss2b import (
    PSS2B,
    PSS2BParams,
    pss2b_output,
    pss2b_power_derivatives,
)
from sim_hil.models.small_signal import numerical_jacobian

_log = logging.getLogger(__name__)

CONSTANT_TORQUE = ThesisGovernorParams(a=0.0, b=0.0)
"""Governor data of an operating point with ``governor: false``: no governor torque."""

MAX_STEP_LIMIT = 0.005
"""Upper bound on :attr:`SmibParams.max_step`, s (RK4 is unstable above 5.4 ms on B.5 data)."""


class PssInput(StrEnum):
    """Input signal of the continuous PSS1A.

    ``SPEED``: dδ/dt = ω0 Δω in electrical rad/s (the unit of the eq. B.8 governor input).
    ``POWER``: ΔP_e, the terminal active-power deviation from the initial value, pu.

    The thesis does not say which signal its single-machine CPSS uses. On the linearised
    plant the thesis PSS1A data (two lead stages, ≈ +83° at the 1.8 Hz mode, against an
    exciter-to-torque lag of ≈ −91°) turns a *speed* input into damping torque: K_S = +0.02
    on dδ/dt raises the mode's damping ratio from 0.19 to 0.26 at normal load. On ΔP_e
    (which is in phase with Δδ) the same block gives synchronising torque only (Δζ < 0.001
    for either sign of K_S). ``SPEED`` is therefore the default.
    """

    SPEED = "speed"
    POWER = "power"


@dataclass(frozen=True)
class SmibParams:
    """Data of the single-machine plant; defaults are thesis B.5 with no CPSS.

    Attributes
    ----------
    machine, exciter, governor, network:
        Component data.
    pss:
        Continuous fixed stabiliser in the loop: a PSS1A (on ``pss_input``), a PSS2B (on
        Δω and ΔP_e, :mod:`sim_hil.models.pss.pss2b`), or ``None`` for none.
    pss_input:
        The PSS1A input signal (:class:`PssInput`; a PSS2B has both).
    max_step:
        Largest RK4 step, s, ``0 < max_step ≤ 0.005`` (see the module docstring); the plant
        also checks it against the linearised plant's eigenvalues when it is built.
    """

    machine: SeventhOrderMachineParams = THESIS_MACHINE
    exciter: ST1AParams = THESIS_ST1A
    governor: ThesisGovernorParams = THESIS_GOVERNOR
    network: TwoLineNetworkParams = THESIS_NETWORK
    pss: PSS1AParams | PSS2BParams | None = None
    pss_input: PssInput = PssInput.SPEED
    max_step: float = 0.0025

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_step) and 0.0 < self.max_step <= MAX_STEP_LIMIT):
            raise ConfigError(
                "plant.max_step", f"must be in (0, {MAX_STEP_LIMIT}] s, got {self.max_step}"
            )
        try:
            PssInput(self.pss_input)
        except ValueError:
            raise ConfigError(
                "plant.pss_input",
                f"must be one of {[m.value for m in PssInput]}, got {self.pss_input!r}",
            ) from None
        if self.exciter.TR <= 0.0:
            raise ConfigError(
                "exciter.TR",
                "must be > 0 in the SMIB plant: the transducer lag breaks the algebraic loop"
                " V_C = V_T -> E_FD -> V_T",
            )
        if (
            isinstance(self.pss, PSS1AParams)
            and self.pss.T6 <= 0.0
            and self.pss_input == PssInput.POWER
        ):
            raise ConfigError(
                "pss.T6",
                "must be > 0 with a power input: the transducer lag breaks the algebraic loop"
                " V_S -> E_FD -> V_T -> P_e",
            )


@dataclass(frozen=True)
class SmibOutputs:
    """Plant signals at one instant (pu on the machine base, angles in rad, time in s)."""

    t: float
    Pe: float
    """Terminal active power."""
    Qe: float
    """Terminal reactive power."""
    Te: float
    """Air-gap torque."""
    domega: float
    """Speed deviation Δω."""
    Vt: float
    """Terminal voltage magnitude."""
    delta: float
    """Rotor angle of the q axis ahead of the infinite bus."""
    Efd: float
    """Exciter output E_FD."""
    Ifd: float
    """Field current x_md·i_f (exciter base)."""
    Vs: float
    """Total supplementary signal at the AVR summing junction (CPSS + external)."""


@dataclass(frozen=True)
class SmibEquilibrium:
    """Initial steady state: the operating point solved, in pu and rad."""

    Tm: float
    Vref: float
    V_inf: float
    Pe: float
    Qe: float
    Vt: float
    delta: float
    Efd: float
    x: FloatArray = field(repr=False)


class SmibPlant:
    """The assembled plant; see the module docstring.

    Parameters
    ----------
    params:
        Plant data.
    operating_point:
        Initial steady state; all derivatives are zero at ``t = 0``. Its ``tie`` (when
        given) replaces ``params.network`` and ``governor=False`` replaces
        ``params.governor`` by :data:`CONSTANT_TORQUE`; :attr:`params` is the data simulated.
    compiled:
        Run :meth:`step` on the kernel compiled by numba (:mod:`sim_hil.jit`; the same
        functions, bit-identical states): ``None`` (default) when numba is available, falling
        back to interpreted with a warning if the kernel does not build; ``True`` requires it;
        ``False`` runs interpreted.

    Raises
    ------
    ConfigError
        If the operating point has no power-flow solution, needs an excitation outside
        the exciter's limits, or ``max_step`` is unstable for RK4 (the error names the field);
        ``plant.compiled`` with ``compiled=True`` and no working compiled kernel.

    Notes
    -----
    Events act at the present time, between calls to :meth:`step`: :meth:`step_torque`,
    :meth:`step_vref`, :meth:`apply_fault`, :meth:`open_line1` (clears the fault) and
    :meth:`reclose_line1`. The external signal ``vs`` of :meth:`step` is held for the whole
    ``dt`` (sample and hold).

    Examples
    --------
    >>> from sim_hil.models.operating_point import THESIS_OPERATING_POINTS
    >>> plant = SmibPlant(SmibParams(), THESIS_OPERATING_POINTS["fault"])
    >>> plant.apply_fault()
    >>> plant.step(0.05).Vt < 0.6
    True
    >>> plant.open_line1()
    >>> out = plant.step(0.05, vs=0.0)
    >>> round(out.t, 2), out.Vt > 0.9
    (0.1, True)
    """

    def __init__(
        self, params: SmibParams, operating_point: OperatingPoint, compiled: bool | None = None
    ) -> None:
        if operating_point.tie is not None:
            params = replace(params, network=operating_point.tie)
        if not operating_point.governor:
            params = replace(params, governor=CONSTANT_TORQUE)
        self.params = params
        self.operating_point = operating_point
        self.machine = SeventhOrderMachine(params.machine)
        self.network = TwoLineNetwork(params.network)
        self.exciter = ST1A(params.exciter)
        self.governor = ThesisGovernor(params.governor)
        self.pss: PSS1A | PSS2B | None = None
        if isinstance(params.pss, PSS2BParams):
            self.pss = PSS2B(params.pss)
        elif params.pss is not None:
            self.pss = PSS1A(params.pss)
        pss1a = params.pss if isinstance(params.pss, PSS1AParams) else None
        pss2b = params.pss if isinstance(params.pss, PSS2BParams) else None
        self._pss1a, self._pss2b = pss1a, pss2b
        names = (
            self.machine.state_names
            + self.network.state_names
            + self.exciter.state_names
            + self.governor.state_names
        )
        inactive = self.exciter.inactive_states()
        if self.pss is not None:
            names += tuple("pss_" + n for n in self.pss.state_names)
            inactive += tuple("pss_" + n for n in self.pss.inactive_states())
        self.state_names: tuple[str, ...] = names
        self._inactive_by_data = inactive
        self.t = 0.0
        self.vs_external = 0.0
        self.equilibrium = self._initialise(operating_point)
        self.V_inf = self.equilibrium.V_inf
        """Infinite-bus voltage, pu (chosen by the power flow, see :mod:`.operating_point`)."""
        self._x: list[float] = self.equilibrium.x.tolist()
        self.Tm = self.equilibrium.Tm
        self.Vref = self.equilibrium.Vref
        self._pe0 = self.equilibrium.Pe
        self._pss_speed_input = params.pss_input == PssInput.SPEED
        self._pss_lagged = pss1a is not None and pss1a.T6 > 0.0
        residual = max(abs(d) for d in self._evaluate(self._x)[0])
        if not residual < 1e-9:
            raise SimulationError(f"initialisation left a derivative of {residual:.3e}")
        self._check_step_stability()
        self._kernel: Any = None
        if compiled is None or compiled:
            self._kernel = jit.njit(smib_rk4)
            if self._kernel is None and compiled:
                raise ConfigError("plant.compiled", f"no compiled plant: {jit.why_not()}")
        if self._kernel is not None:
            # the data as the compiled kernel types it (named tuples of floats); a dummy
            # PSS1A / PSS2B for the kind that is not there (its flag is False, never read)
            data = (
                params.exciter,
                params.governor,
                pss1a if pss1a is not None else THESIS_PSS1A,
                pss2b if pss2b is not None else PSS2BParams(),
            )
            self._data_c = tuple(jit.mirror(d) for d in data)
            m = len(self._x)
            self._work = tuple(np.zeros(m) for _ in range(5))
            self._out = np.zeros(7)
            # compile (or load from the disk cache) now, not inside a real-time step
            try:
                self._run_compiled(np.array(self._x), 0, params.max_step)
            except Exception as exc:  # numba's errors have no common base class
                if compiled:
                    raise ConfigError(
                        "plant.compiled", f"the compiled plant failed to build: {exc}"
                    ) from exc
                # an accelerator that does not work must not stop a study: run interpreted
                _log.warning("compiled plant unavailable, running interpreted: %s", exc)
                self._kernel = None

    def _run_compiled(self, xa: FloatArray, n: int, h: float) -> int:
        """:func:`smib_rk4` compiled, on ``xa`` in place, outputs into ``self._out``."""
        k1, k2, k3, k4, xt = self._work
        mk, nk, sc = self.machine.k, self.network.kernel(), self._scalars()
        return int(self._kernel(mk, nk, *self._data_c, sc, xa, n, h, k1, k2, k3, k4, xt, self._out))

    @property
    def compiled(self) -> bool:
        """Whether :meth:`step` runs the compiled kernel (:mod:`sim_hil.jit`)."""
        return self._kernel is not None

    def _scalars(self) -> SmibScalars:
        m = self.machine.params
        return SmibScalars(
            m.omega0,
            m.H,
            m.Kd,
            m.xmd,
            self.Tm,
            self.Vref,
            self.V_inf,
            self._pe0,
            self.vs_external,
            self._pss1a is not None,
            self._pss_speed_input,
            self._pss_lagged,
            self._pss2b is not None,
        )

    def _check_step_stability(self) -> None:
        """Raise if RK4 with ``max_step`` is unstable for the linearised plant in any topology.

        Only decaying eigenvalues are checked: a growing one (a weak tie at heavy load,
        linearised in the faulted topology, has a real one) grows in the exact solution too.
        """
        h = self.params.max_step
        saved = self.network.topology
        try:
            for topo in LineTopology:
                self.network.topology = topo
                lam = np.linalg.eigvals(self.linearise()[0]) * h
                lam = lam[lam.real < 0.0]  # growth of an unstable mode is physics, not RK4
                gain = np.abs(1.0 + lam * (1.0 + lam * (0.5 + lam * (1.0 / 6.0 + lam / 24.0))))
                worst = float(gain.max()) if gain.size else 0.0
                if worst > 1.0:
                    raise ConfigError(
                        "plant.max_step",
                        f"RK4 with a {h * 1e3:.2f} ms step is unstable in topology {topo.name}"
                        f" (amplification {worst:.3f} > 1); use a smaller step",
                    )
        finally:
            self.network.topology = saved

    # ----------------------------------------------------------------- initialisation
    def _initialise(self, op: OperatingPoint) -> SmibEquilibrium:
        m = self.machine.params
        vt_ph, i_ph, v_inf = solve_power_flow(op, self.params.network.z_equivalent)
        eq_ph = vt_ph + complex(m.ra, m.xq) * i_ph
        delta = math.atan2(eq_ph.imag, eq_ph.real)
        e_d, e_q = phasor_to_dq(vt_ph, delta)
        i_d, i_q = phasor_to_dq(i_ph, delta)
        fluxes, efd, te = self.machine.steady_state(e_d, e_q, i_d, i_q)
        i1, _ = self.network.steady_state_currents(vt_ph, complex(v_inf, 0.0))
        i1_d, i1_q = phasor_to_dq(i1, delta)
        vt = abs(vt_ph)
        exc_x, vref = self.exciter.steady_state(efd, efd, vt)
        x = [delta, 0.0, *fluxes, i1_d, i1_q, i1_d, i1_q, *exc_x, 0.0]
        if isinstance(self.pss, PSS1A):
            x += self.pss.steady_state(0.0)
        elif self.pss is not None:
            x += self.pss.steady_state()
        return SmibEquilibrium(
            Tm=te,
            Vref=vref,
            V_inf=v_inf,
            Pe=e_d * i_d + e_q * i_q,
            Qe=e_q * i_d - e_d * i_q,
            Vt=vt,
            delta=delta,
            Efd=efd,
            x=np.array(x),
        )

    # ----------------------------------------------------------------- dynamics
    def _evaluate(self, x: list[float]) -> tuple[list[float], tuple[float, ...]]:
        """Derivatives and output signals ``(Pe, Qe, Te, Vt, Efd, Ifd, Vs)`` at state ``x``."""
        dx = [0.0] * len(x)
        p = self.params
        out = smib_rhs(
            self.machine.k, self.network.kernel(), p.exciter, p.governor, self._pss1a,
            self._pss2b, self._scalars(), x, dx,
        )  # fmt: skip
        return dx, out

    def derivative(self, x: FloatArray, vs: float | None = None) -> FloatArray:
        """``dx/dt`` at state ``x`` (shape ``(n,)``) with the present inputs and topology.

        ``vs`` overrides the external supplementary signal (pu) for this evaluation.
        """
        saved = self.vs_external
        if vs is not None:
            self.vs_external = vs
        try:
            return np.array(self._evaluate([float(v) for v in x])[0])
        finally:
            self.vs_external = saved

    # ----------------------------------------------------------------- integration
    def step(self, dt: float, vs: float = 0.0) -> SmibOutputs:
        """Advance by ``dt`` seconds holding the external signal ``vs`` (pu); return outputs.

        Raises
        ------
        SimulationError
            If a state becomes non-finite (names the time and the state).
        """
        if not (dt > 0.0 and math.isfinite(dt)):
            raise ConfigError("step.dt", f"must be finite and > 0 s, got {dt}")
        if not math.isfinite(vs):
            raise ConfigError("step.vs", f"must be finite, got {vs}")
        self.vs_external = vs
        p = self.params
        n = max(1, math.ceil(dt / p.max_step - 1e-9))
        h = dt / n
        t0 = self.t
        if self._kernel is not None:
            xa = np.array(self._x)
            bad = self._run_compiled(xa, n, h)
            x = xa.tolist()
            out = self._out.tolist()
        else:
            mk, nk, sc = self.machine.k, self.network.kernel(), self._scalars()
            x = list(self._x)
            m = len(x)
            out = [0.0] * 7
            try:
                bad = smib_rk4(
                    mk, nk, p.exciter, p.governor, self._pss1a, self._pss2b, sc, x, n, h,
                    [0.0] * m, [0.0] * m, [0.0] * m, [0.0] * m, [0.0] * m, out,
                )  # fmt: skip
            except (OverflowError, ValueError) as exc:
                raise SimulationError(
                    f"simulation diverged near t = {self.t:.4f} s: {exc}"
                ) from exc
        if bad >= 0:
            self._diverged(x, t0 + (bad + 1) * h)
        self._x = x
        self.t = t = t0 + dt
        pe, qe, te, vt, efd, ifd, vs_total = out
        return SmibOutputs(t, pe, qe, te, x[1], vt, x[0], efd, ifd, vs_total)

    def _diverged(self, x: list[float], t: float) -> None:
        for name, v in zip(self.state_names, x, strict=True):
            if not math.isfinite(v):
                raise SimulationError(f"simulation diverged at t = {t:.4f} s: state {name} = {v}")
        raise SimulationError(f"simulation diverged at t = {t:.4f} s")

    # ----------------------------------------------------------------- signals, state
    def outputs(self) -> SmibOutputs:
        """Signals at the present state and time."""
        pe, qe, te, vt, efd, ifd, vs = self._evaluate(self._x)[1]
        return SmibOutputs(
            t=self.t,
            Pe=pe,
            Qe=qe,
            Te=te,
            domega=self._x[1],
            Vt=vt,
            delta=self._x[0],
            Efd=efd,
            Ifd=ifd,
            Vs=vs,
        )

    @property
    def x(self) -> FloatArray:
        """A copy of the state vector, shape ``(n,)``, order :attr:`state_names`."""
        return np.array(self._x)

    def set_state(self, x: FloatArray) -> None:
        """Replace the state vector (shape ``(n,)``)."""
        if x.shape != (len(self.state_names),):
            raise ConfigError("state", f"expected shape ({len(self.state_names)},), got {x.shape}")
        self._x = [float(v) for v in x]

    @property
    def inactive_states(self) -> tuple[str, ...]:
        """States that are not independent now: bypassed blocks, and line-current slots
        that the topology slaves (slot b tracks slot a in ``NORMAL``; both are zero with
        line 1 open). Small-signal analysis leaves them out."""
        topo = self.network.topology
        if topo == LineTopology.NORMAL:
            return (*self._inactive_by_data, "i_b_d", "i_b_q")
        if topo == LineTopology.LINE1_OPEN:
            return self._inactive_by_data + self.network.state_names
        return self._inactive_by_data

    def linearise(self, x: FloatArray | None = None) -> tuple[FloatArray, tuple[str, ...]]:
        """State matrix over the independent states at ``x`` (default: the present state).

        Returns
        -------
        (A, names):
            ``A`` of shape ``(m, m)`` (s⁻¹) by central differences of :meth:`derivative`,
            and the names of its ``m`` states (:attr:`state_names` minus
            :attr:`inactive_states`).
        """
        x0 = self.x if x is None else x.astype(float)
        drop = set(self.inactive_states)
        keep = [i for i, n in enumerate(self.state_names) if n not in drop]

        def f(z: FloatArray) -> FloatArray:
            full = x0.copy()
            full[keep] = z
            return self.derivative(full)[keep]

        A = numerical_jacobian(f, x0[keep])
        return A, tuple(self.state_names[i] for i in keep)

    # ----------------------------------------------------------------- events
    def step_torque(self, delta_tm: float) -> None:
        """Change the mechanical torque reference T_m by ``delta_tm`` pu."""
        self.Tm += delta_tm

    def step_vref(self, delta_vref: float) -> None:
        """Change the AVR voltage reference by ``delta_vref`` pu."""
        self.Vref += delta_vref

    @property
    def topology(self) -> LineTopology:
        """Present network topology."""
        return self.network.topology

    def apply_fault(self, location: float = 0.5, resistance: float = 0.0) -> None:
        """Three-phase-to-ground fault on line 1 at ``location`` (fraction from the terminal)."""
        if self.network.topology != LineTopology.NORMAL:
            raise SimulationError(f"cannot apply a fault in topology {self.topology.name}")
        self.network.fault = FaultSpec(location=location, resistance=resistance)
        self.network.topology = LineTopology.FAULTED

    def open_line1(self) -> None:
        """Open line 1 at both ends (clears a fault on it); conserves the remaining loop flux."""
        if self.network.topology == LineTopology.LINE1_OPEN:
            return
        x = self._x
        dld, dlq = self.network.open_line1_flux_jump(
            x[7], x[8], self.machine.xd_pp, self.machine.xq_pp
        )
        x[2] += dld
        x[3] += dlq
        x[7:11] = [0.0, 0.0, 0.0, 0.0]
        self.network.topology = LineTopology.LINE1_OPEN

    def reclose_line1(self) -> None:
        """Return line 1 to service (its current starts from zero)."""
        if self.network.topology != LineTopology.LINE1_OPEN:
            raise SimulationError(f"line 1 is not open (topology {self.topology.name})")
        self.network.topology = LineTopology.NORMAL


class SmibScalars(NamedTuple):
    """The plant-level numbers of :func:`smib_rhs` (inputs and set points at this step)."""

    omega0: float
    H: float
    Kd: float
    xmd: float
    Tm: float
    Vref: float
    V_inf: float
    pe0: float
    vs_external: float
    has_pss: bool
    """A PSS1A is in the loop (its states at 17-22)."""
    pss_speed_input: bool
    pss_lagged: bool
    has_pss2b: bool
    """A PSS2B is in the loop (its states at 17-35)."""


@jitable
def smib_rhs(
    mk: MachineKernel,
    nk: LineKernel,
    ek: ST1AParams,
    gk: ThesisGovernorParams,
    pk: Any,
    qk: Any,
    s: SmibScalars,
    x: Any,
    dx: Any,
) -> tuple[float, float, float, float, float, float, float]:
    """The plant's right-hand side: writes dx/dt of state ``x`` into ``dx``; returns the
    output signals ``(Pe, Qe, Te, Vt, Efd, Ifd, Vs)``.

    ``x`` and ``dx`` are lists (interpreted) or float arrays (compiled, :func:`smib_rk4`
    under :func:`sim_hil.jit.njit`); ``ek``, ``gk``, ``pk`` (PSS1A), ``qk`` (PSS2B) the
    parameter dataclasses or their :func:`sim_hil.jit.mirror`. This one function is the model
    in both cases.
    """
    w0 = s.omega0
    delta = x[0]
    omega = x[1]
    lam_d = x[2]
    lam_q = x[3]
    lam_f = x[4]
    lam_kd = x[5]
    lam_kq = x[6]
    i_ad = x[7]
    i_aq = x[8]
    i_bd = x[9]
    i_bq = x[10]
    i_d, i_q, i_f, i_kd, i_kq = machine_currents(mk, lam_d, lam_q, lam_f, lam_kd, lam_kq)
    ifd = s.xmd * i_f
    xp = x[17:23]
    vs_cpss = p_u6 = p_w = p_z = p_y1 = 0.0
    if s.has_pss:
        p_u6 = xp[0] if s.pss_lagged else w0 * omega
        vs_cpss, p_w, p_z, p_y1 = pss1a_signals(pk, xp, p_u6)
    elif s.has_pss2b:
        vs_cpss = pss2b_output(qk, x, 17, omega, dx)
    vs = vs_cpss + s.vs_external
    xe = x[11:16]
    v5, v_i, y1, y2, va = st1a_regulator(ek, xe, xe[0], s.Vref, vs, ifd)  # T_R > 0
    vb_d = s.V_inf * math.sin(delta)
    vb_q = s.V_inf * math.cos(delta)
    y_d = mk.Nd[0][0]
    y_q = mk.Nq[0][0]
    # The ceiling needs V_T, and V_T depends (weakly, through dλ_f/dt) on E_FD: solve with
    # the unlimited E_FD first and, only if the ceiling binds, once more with the limited
    # value (the second pass changes V_T by ~1e-3 of the E_FD step, so one pass suffices).
    dlam_f, dlam_kd, dlam_kq, h_d, h_q = machine_stator_source(
        mk, omega, lam_d, lam_q, i_d, i_q, i_f, i_kd, i_kq, v5
    )
    e_d, e_q, di_ad, di_aq, di_bd, di_bq = network_evaluate(
        nk, w0, omega, y_d, y_q, h_d, h_q, i_d, i_q, i_ad, i_aq, i_bd, i_bq, vb_d, vb_q
    )
    vt = math.sqrt(e_d * e_d + e_q * e_q)
    efd = st1a_ceiling(ek, v5, vt, ifd)
    if efd != v5:
        dlam_f, dlam_kd, dlam_kq, h_d, h_q = machine_stator_source(
            mk, omega, lam_d, lam_q, i_d, i_q, i_f, i_kd, i_kq, efd
        )
        e_d, e_q, di_ad, di_aq, di_bd, di_bq = network_evaluate(
            nk, w0, omega, y_d, y_q, h_d, h_q, i_d, i_q, i_ad, i_aq, i_bd, i_bq, vb_d, vb_q
        )
        vt = math.sqrt(e_d * e_d + e_q * e_q)
    dlam_d, dlam_q = machine_stator_derivatives(mk, omega, lam_d, lam_q, i_d, i_q, e_d, e_q)
    te = lam_d * i_q - lam_q * i_d
    pe = e_d * i_d + e_q * i_q
    qe = e_q * i_d - e_d * i_q
    delta_dot = w0 * omega
    g, dxg = governor_evaluate(gk, x[16], delta_dot)
    domega = (s.Tm + g + s.Kd * delta_dot - te) / (2.0 * s.H)
    d_vc, d_ll1, d_ll2, d_va, d_xf = st1a_derivatives(ek, xe, vt, v_i, y1, y2, va)
    dx[0] = delta_dot
    dx[1] = domega
    dx[2] = dlam_d
    dx[3] = dlam_q
    dx[4] = dlam_f
    dx[5] = dlam_kd
    dx[6] = dlam_kq
    dx[7] = di_ad
    dx[8] = di_aq
    dx[9] = di_bd
    dx[10] = di_bq
    dx[11] = d_vc
    dx[12] = d_ll1
    dx[13] = d_ll2
    dx[14] = d_va
    dx[15] = d_xf
    dx[16] = dxg
    if s.has_pss:
        vsi = delta_dot if s.pss_speed_input else pe - s.pe0
        d6, dw, da1, da2, dl1, dl2 = pss1a_derivatives(pk, xp, vsi, p_u6, p_w, p_z, p_y1)
        dx[17] = d6
        dx[18] = dw
        dx[19] = da1
        dx[20] = da2
        dx[21] = dl1
        dx[22] = dl2
    elif s.has_pss2b:
        pss2b_power_derivatives(qk, x, 17, pe - s.pe0, dx)
    return pe, qe, te, vt, efd, ifd, vs


@jitable
def smib_rk4(
    mk: MachineKernel,
    nk: LineKernel,
    ek: ST1AParams,
    gk: ThesisGovernorParams,
    pk: Any,
    qk: Any,
    s: SmibScalars,
    x: Any,
    n: int,
    h: float,
    k1: Any,
    k2: Any,
    k3: Any,
    k4: Any,
    xt: Any,
    out: Any,
) -> int:
    """``n`` classical RK4 steps of ``h`` seconds on ``x`` (in place), inputs held.

    ``k1`` … ``k4`` and ``xt`` are work space of ``x``'s length; ``out`` (7 values) gets the
    output signals of :func:`smib_rhs` at the final state. Returns −1, or the index of the
    step after which a state was not finite (``x`` then holds that step's states).
    """
    hh = 0.5 * h
    h6 = h / 6.0
    for k in range(n):
        smib_rhs(mk, nk, ek, gk, pk, qk, s, x, k1)
        rk4_stage(xt, x, hh, k1)
        smib_rhs(mk, nk, ek, gk, pk, qk, s, xt, k2)
        rk4_stage(xt, x, hh, k2)
        smib_rhs(mk, nk, ek, gk, pk, qk, s, xt, k3)
        rk4_stage(xt, x, h, k3)
        smib_rhs(mk, nk, ek, gk, pk, qk, s, xt, k4)
        if not rk4_combine(x, k1, k2, k3, k4, h6):
            return k
    pe, qe, te, vt, efd, ifd, vs = smib_rhs(mk, nk, ek, gk, pk, qk, s, x, k1)
    out[0] = pe
    out[1] = qe
    out[2] = te
    out[3] = vt
    out[4] = efd
    out[5] = ifd
    out[6] = vs
    return -1

"""Five-machine plant of thesis §4.4 and Appendix C (no infinite bus).

Five fifth-order machines (:mod:`~sim_hil.models.machine.fifth_order`, data C.2), each with
the ST1A exciter of C.3 (:mod:`~sim_hil.models.exciter.st1a`, "simplified", see below), the
eq. B.8 governor with the data of C.4 (:mod:`~sim_hil.models.governor.thesis_governor`), an
optional continuous PSS1A (:mod:`~sim_hil.models.pss.pss1a`) and an external supplementary
input V_s per machine for a digital controller (added to the CPSS output at the AVR summing
junction), on the network of C.5 (:mod:`~sim_hil.models.network.five_machine`), initialised
from that network's solution at operating point #1 (C.6) so that every derivative is zero
at ``t = 0``. G3 therefore starts at P = 0.8095 pu, not the tabulated (inconsistent) 1.8055.

State vector: ``δ_1..δ_N, ω_1..ω_N, e'_q1..N, e''_q1..N, e''_d1..N`` and then, per unit,
``v_c, x_ll1, x_ll2, v_a, x_f`` (ST1A), ``x_g`` (governor) and, with a fixed stabiliser, the
six PSS1A or the 19 PSS2B states (:mod:`~sim_hil.models.pss.pss2b`); names are
``"G3.omega"``, ``"G1.pss_xw"`` and so on (:attr:`MultiMachinePlant.state_names`).

Network solution (every derivative evaluation): the network with the loads is Kron-reduced
to the machines' internal nodes behind ``r_a + j(x''_d + x''_q)/2`` (one matrix per
topology); with the subtransient saliency the rotor-frame currents solve the real 2N×2N
system ``i − Y_r β ī = Y_r e''``, ``Y_r,ij = Y_int,ij e^{j(δ_j − δ_i)}``.

Simplified ST1A (C.3: "output limited within −6.7 to 7.8 pu"): the ST1A block chain is
reused as is; its ceiling is *not* scaled by V_T, ``E_FD = clamp(V_5, V_RMIN, V_RMAX −
K_C I_FD)`` with the C.3 data (K_C = 0.08, I_FD from the fifth-order model).

CPSS (:data:`THESIS_CPSS`): eq. 4.29 on G1/G2, chosen blocks on G3, G4, G5, all on ΔP_e;
the sign of K_S, the missing G3 transfer function and the low-frequency mode that two
full-gain CPSS on large units leave are documented in :mod:`.multimachine_params`.

Integration: classical RK4, fixed step ``h ≤ max_step`` (default 10 ms). The fastest modes
of the linearised plant are real: −25 s⁻¹ (the voltage transducers, 1/T_R) without CPSS,
about −33 s⁻¹ (1/T2 of the CPSS lead-lags) with them, far inside RK4's stability region at
10 ms (|hλ| < 2.78). Accuracy sets the step: against a 1 ms reference the fault scenario's
rotor angles agree to < 1e-4 rad. The constructor checks the step against the linearised
plant in every topology. A non-finite state, or a singular network matrix, raises
:class:`~firmware_py.errors.SimulationError`.

Compiled: :func:`mm_rhs` (the right-hand side) and :func:`mm_rk4` are the one definition of
the dynamics, run by the interpreter on lists or, when numba is installed, compiled by
:mod:`sim_hil.jit` from the same source (bit-identical states, tests/sim_hil/
test_fast_multimachine.py); the network solution is written out in real arithmetic for
that (see :func:`mm_rhs`). It agrees with the complex NumPy/LAPACK
solution it replaced to ~1e-14.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from firmware_py.errors import ConfigError, SimulationError
from sim_hil import jit
from sim_hil.blocks import FloatArray, rk4_combine, rk4_stage
from sim_hil.jit import jitable
from sim_hil.models.exciter.st1a import ST1A, st1a_ceiling, st1a_derivatives, st1a_regulator
from sim_hil.models.governor.thesis_governor import ThesisGovernor, governor_evaluate
from sim_hil.models.machine.fifth_order import STATE_NAMES as MACHINE_STATES
from sim_hil.models.machine.fifth_order import (
    ComplexArray,
    FifthOrderMachine,
    dq_to_network,
    fifth_order_derivatives,
)
from sim_hil.models.multimachine_modes import ElectromechanicalMode, electromechanical_modes
from sim_hil.models.multimachine_params import (
    CPSS_G4,
    CPSS_LARGE,
    CPSS_SMALL,
    MAX_STEP_LIMIT,
    THESIS_CPSS,
    THESIS_GOVERNORS,
    THESIS_MULTIMACHINE,
    THESIS_UNITS,
    MachineOutputs,
    MultiMachineEquilibrium,
    MultiMachineOutputs,
    MultiMachineParams,
    UnitEquilibrium,
    UnitParams,
)
from sim_hil.models.network.five_machine import FaultSpec, FiveMachineNetwork, NetworkTopology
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
from sim_hil.models.smib import PssInput

N_PSS_STATES = len(PSS1A.state_names)

_log = logging.getLogger(__name__)

__all__ = [
    "CPSS_G4",
    "CPSS_LARGE",
    "CPSS_SMALL",
    "MAX_STEP_LIMIT",
    "THESIS_CPSS",
    "THESIS_GOVERNORS",
    "THESIS_MULTIMACHINE",
    "THESIS_UNITS",
    "ElectromechanicalMode",
    "MachineOutputs",
    "MultiMachineEquilibrium",
    "MultiMachineOutputs",
    "MultiMachineParams",
    "MultiMachinePlant",
    "NetworkTopology",
    "UnitEquilibrium",
    "UnitParams",
]


class MultiMachinePlant:
    """The assembled five-machine plant; see the module docstring.

    Parameters
    ----------
    params:
        Plant data.

    compiled:
        Run :meth:`step` and the derivative evaluations on the kernels compiled by numba
        (:mod:`sim_hil.jit`; the same functions, bit-identical states): ``None`` (default)
        when numba is available, falling back to interpreted with a warning if a kernel does
        not build; ``True`` requires them; ``False`` runs interpreted.

    Raises
    ------
    ConfigError
        If the operating point needs an excitation outside the exciter limits or
        ``max_step`` is unstable for RK4 (the error names the field); ``plant.compiled``
        with ``compiled=True`` and no working compiled kernel.

    Examples
    --------
    >>> plant = MultiMachinePlant(MultiMachineParams())
    >>> plant.step_torque("G3", -0.10)
    >>> out = plant.step(0.05, vs={"G3": 0.0})
    >>> out["G3"].domega < 0.0
    True
    """

    def __init__(
        self, params: MultiMachineParams = THESIS_MULTIMACHINE, compiled: bool | None = None
    ) -> None:
        self.params = params
        units = params.units
        self.names: tuple[str, ...] = tuple(u.name for u in units)
        self.n = n = len(units)
        self.machine = FifthOrderMachine([u.machine for u in units])
        self.alpha, self.beta = self.machine.stator_coefficients()
        self.network = FiveMachineNetwork(params.network, -self.alpha)
        self.exciters = [ST1A(u.exciter) for u in units]
        self.governors = [ThesisGovernor(u.governor) for u in units]
        self.psss: list[PSS1A | PSS2B | None] = [
            PSS2B(u.pss) if isinstance(u.pss, PSS2BParams) else PSS1A(u.pss) if u.pss else None
            for u in units
        ]
        self._pss_speed = [u.pss_input == PssInput.SPEED for u in units]
        names = [f"{u}.{s}" for s in MACHINE_STATES for u in self.names]
        inactive: list[str] = []
        self._offsets: list[tuple[int, int, int]] = []  # exciter, governor, pss (-1: none)
        pss2b_at: list[int] = []  # per unit, the offset of its PSS2B states (-1: none)
        for u, exc, pss in zip(self.names, self.exciters, self.psss, strict=True):
            o_e = len(names)
            names += [f"{u}.{s}" for s in exc.state_names]
            inactive += [f"{u}.{s}" for s in exc.inactive_states()]
            names.append(f"{u}.x_g")
            o_p = o_q = -1
            if pss is not None:
                if isinstance(pss, PSS2B):
                    o_q = len(names)
                else:
                    o_p = len(names)
                names += [f"{u}.pss_{s}" for s in pss.state_names]
                inactive += [f"{u}.pss_{s}" for s in pss.inactive_states()]
            self._offsets.append((o_e, o_e + len(exc.state_names), o_p))
            pss2b_at.append(o_q)
        self.state_names: tuple[str, ...] = tuple(names)
        self.inactive_states: tuple[str, ...] = tuple(inactive)
        """States whose block the data bypasses; :meth:`linearise` leaves them out."""
        # the data of mm_rhs: interpreted, the dataclasses and lists; compiled, the same
        # as structured arrays (sim_hil.jit.records) and arrays; a unit without a CPSS gets
        # a dummy PSS1A / PSS2B that is never read (its offset is -1)
        pss1a_data = [u.pss if isinstance(u.pss, PSS1AParams) else THESIS_PSS1A for u in units]
        pss2b_data = [u.pss if isinstance(u.pss, PSS2BParams) else PSS2BParams() for u in units]
        self._data: tuple[Any, Any, Any, Any, Any] = (
            tuple(self.machine.params),
            tuple(u.exciter for u in units),
            tuple(u.governor for u in units),
            tuple(pss1a_data),
            tuple(pss2b_data),
        )
        self._offs = [
            [o_e, o_g, o_p, int(speed), o_q]
            for (o_e, o_g, o_p), speed, o_q in zip(
                self._offsets, self._pss_speed, pss2b_at, strict=True
            )
        ]
        self._offs_a = np.array(self._offs, dtype=np.int64)
        self._kernel: Any = None
        self._rhs: Any = None
        self._data_c: Any = (None, None)
        self._topology = NetworkTopology.NORMAL
        self._fault: FaultSpec | None = None
        self._set_topology(NetworkTopology.NORMAL, None)
        self.vs_external = np.zeros(n)
        self.t = 0.0
        self._pe0: list[float] = [0.0] * n
        self.equilibrium = self._initialise()
        self._pe0 = [u.P for u in self.equilibrium.units]
        self._pe0_a = np.array(self._pe0)
        self.Tm = np.array([u.Tm for u in self.equilibrium.units])
        self.Vref = np.array([u.Vref for u in self.equilibrium.units])
        self._x = self.equilibrium.x.copy()
        if compiled is None or compiled:
            self._kernel = jit.njit(mm_rk4)
            if self._kernel is None and compiled:
                raise ConfigError("plant.compiled", f"no compiled plant: {jit.why_not()}")
        if self._kernel is not None:
            self._data_c = (tuple(jit.records(group) for group in self._data), self._data_c[1])
            m2 = 2 * n
            self._work = (
                np.zeros((5, len(names))),
                np.zeros((m2, m2)),
                np.zeros(m2),
                np.zeros((10, n)),
            )
            # compile (or load from the disk cache) now, not inside a real-time step
            try:
                self._run_compiled(self._x.copy(), 0, params.max_step)
                self._rhs = jit.njit(mm_rhs)
                self._evaluate(self._x)
            except Exception as exc:  # numba's errors have no common base class
                self._kernel = self._rhs = None
                if compiled:
                    raise ConfigError(
                        "plant.compiled", f"the compiled plant failed to build: {exc}"
                    ) from exc
                # an accelerator that does not work must not stop a study: run interpreted
                _log.warning("compiled plant unavailable, running interpreted: %s", exc)
        residual = float(np.max(np.abs(self._evaluate(self._x)[0])))
        if not residual < 1e-9:
            raise SimulationError(f"initialisation left a derivative of {residual:.3e}")
        self._check_step_stability()

    # ----------------------------------------------------------------- initialisation
    def _initialise(self) -> MultiMachineEquilibrium:
        sched = self.params.schedule
        pf = self.network.power_flow(sched.phasors)
        ss = self.machine.steady_state(pf.V[: self.n], pf.I_gen)
        ifd = self.machine.field_current(ss.eqp, ss.i_d)
        x = [*ss.delta, *np.zeros(self.n), *ss.eqp, *ss.eqpp, *ss.edpp]
        units = []
        for k, u in enumerate(self.params.units):
            exc = self.exciters[k]
            efd, vt = float(ss.Efd[k]), float(sched.V[k])
            hi = exc.params.VRMAX - exc.params.KC * float(ifd[k])
            if not exc.params.VRMIN <= efd <= hi:
                raise ConfigError(
                    f"units.{u.name}.exciter.{'VRMAX' if efd > hi else 'VRMIN'}",
                    f"the operating point needs E_FD = {efd:.4f} pu, outside"
                    f" [{exc.params.VRMIN}, {hi:.4f}] pu",
                )
            exc_x, vref = exc.steady_state(efd, float(ifd[k]), vt)
            x += [*exc_x, 0.0]
            pss = self.psss[k]
            if isinstance(pss, PSS1A):
                x += pss.steady_state(0.0)
            elif pss is not None:
                x += pss.steady_state()
            units.append(
                UnitEquilibrium(
                    name=u.name,
                    P=float(pf.S_gen[k].real),
                    Q=float(pf.S_gen[k].imag),
                    V=vt,
                    delta_terminal=float(sched.delta[k]),
                    delta=float(ss.delta[k]),
                    Efd=efd,
                    Tm=float(ss.Te[k]),
                    Vref=vref,
                )
            )
        # the mechanical states come first, then the units' blocks in unit order
        return MultiMachineEquilibrium(units=tuple(units), x=np.array(x, dtype=float))

    def _check_step_stability(self) -> None:
        h = self.params.max_step
        saved = (self._topology, self._fault)
        try:
            for topo in NetworkTopology:
                self._set_topology(topo, FaultSpec() if topo == NetworkTopology.FAULTED else None)
                lam = np.linalg.eigvals(self.linearise()[0]) * h
                lam = lam[lam.real < 0.0]  # growth of an unstable mode is physics, not RK4
                gain = np.abs(1.0 + lam * (1.0 + lam * (0.5 + lam * (1.0 / 6.0 + lam / 24.0))))
                if gain.size and float(gain.max()) > 1.0:
                    raise ConfigError(
                        "plant.max_step",
                        f"RK4 with a {h * 1e3:.2f} ms step is unstable in topology {topo.name}"
                        f" (amplification {float(gain.max()):.3f} > 1); use a smaller step",
                    )
        finally:
            self._set_topology(*saved)

    # ----------------------------------------------------------------- dynamics
    def _inputs(self, compiled: bool) -> MultiMachineInputs:
        if compiled:
            return MultiMachineInputs(self.Tm, self.Vref, self._pe0_a, self.vs_external)
        return MultiMachineInputs(
            self.Tm.tolist(), self.Vref.tolist(), self._pe0, self.vs_external.tolist()
        )

    def _evaluate(self, x: FloatArray) -> tuple[FloatArray, tuple[FloatArray, ...]]:
        """Derivatives and signals ``(Pe, Qe, Te, Vt, Efd, Vs)`` (arrays) at state ``x``.

        :func:`mm_rhs`, compiled when :attr:`compiled` (the same arithmetic either way).
        """
        n, m = self.n, len(self.state_names)
        xa = np.array(x, dtype=float)
        if not np.all(np.isfinite(xa)):
            bad = [nm for nm, v in zip(self.state_names, xa, strict=True) if not math.isfinite(v)]
            raise SimulationError(f"no derivative of a state that is not finite: {bad[:5]}")
        if self._rhs is not None:
            d, c = self._data_c
            dx = np.zeros(m)
            _, M, sol, sig = self._work  # step() reads sig only after its own kernel run
            ok = self._rhs(*d, self._offs_a, self._inputs(True), *c, xa, dx, M, sol, sig)
            sig_l: list[list[float]] = sig.tolist()
        else:
            dxl = [0.0] * m
            Ml = [[0.0] * (2 * n) for _ in range(2 * n)]
            sig_l = [[0.0] * n for _ in range(10)]
            try:
                ok = mm_rhs(
                    *self._data, self._offs, self._inputs(False), *self._yl,
                    xa.tolist(), dxl, Ml, [0.0] * (2 * n), sig_l,
                )  # fmt: skip
            except (OverflowError, ValueError, ZeroDivisionError) as exc:
                raise SimulationError(f"no derivative at t = {self.t:.4f} s: {exc}") from exc
            dx = np.array(dxl)
        if not ok:
            raise SimulationError(f"the network matrix is singular at t = {self.t:.4f} s")
        self._sig = sig_l
        return dx, tuple(np.array(row) for row in sig_l[:6])

    def derivative(self, x: FloatArray, vs: FloatArray | None = None) -> FloatArray:
        """``dx/dt`` at state ``x`` (shape ``(n_states,)``) with the present inputs/topology.

        ``vs`` overrides the external supplementary signals (pu, shape ``(N,)``).
        """
        saved = self.vs_external
        if vs is not None:
            self.vs_external = np.asarray(vs, dtype=float)
        try:
            return self._evaluate(np.asarray(x, dtype=float))[0]
        finally:
            self.vs_external = saved

    # ----------------------------------------------------------------- integration
    def _vs_vector(self, vs: Mapping[str, float] | Sequence[float] | None) -> FloatArray:
        out = np.zeros(self.n)
        if vs is None:
            return out
        if isinstance(vs, Mapping):
            for name, value in vs.items():
                if name not in self.names:
                    raise ConfigError("step.vs", f"no unit named {name!r}")
                out[self.names.index(name)] = float(value)
        else:
            if len(vs) != self.n:
                raise ConfigError("step.vs", f"needs {self.n} values, got {len(vs)}")
            out[:] = [float(v) for v in vs]
        if not np.all(np.isfinite(out)):
            raise ConfigError("step.vs", f"must be finite, got {out.tolist()}")
        return out

    def step(
        self, dt: float, vs: Mapping[str, float] | Sequence[float] | None = None
    ) -> MultiMachineOutputs:
        """Advance by ``dt`` s holding the external signals ``vs`` (pu); return the outputs.

        Parameters
        ----------
        dt:
            Time to advance, s (split into equal RK4 steps no longer than ``max_step``).
        vs:
            External supplementary signal per unit: a mapping name → pu (missing units get
            0) or a sequence in unit order; ``None`` for all zero.

        Raises
        ------
        SimulationError
            If a state becomes non-finite (names the time and the state).
        """
        if not (math.isfinite(dt) and dt > 0.0):
            raise ConfigError("step.dt", f"must be finite and > 0 s, got {dt}")
        self.vs_external = self._vs_vector(vs)
        steps = max(1, math.ceil(dt / self.params.max_step - 1e-9))
        h = dt / steps
        m, n2 = len(self.state_names), 2 * self.n
        if self._kernel is not None:
            x = self._x.copy()
            bad = self._run_compiled(x, steps, h)
            sig: list[list[float]] = self._work[3].tolist()
        else:
            xl = self._x.tolist()
            sig = [[0.0] * self.n for _ in range(10)]
            try:
                bad = mm_rk4(
                    *self._data, self._offs, self._inputs(False), *self._yl, xl, steps, h,
                    [[0.0] * m for _ in range(5)], [[0.0] * n2 for _ in range(n2)],
                    [0.0] * n2, sig,
                )  # fmt: skip
            except (OverflowError, ValueError, ZeroDivisionError) as exc:
                raise SimulationError(
                    f"simulation diverged near t = {self.t:.4f} s: {exc}"
                ) from exc
            x = np.array(xl)
        if bad <= -2:
            raise SimulationError(
                f"the network matrix is singular near t = {self.t + (-2 - bad) * h:.4f} s"
            )
        if bad >= 0:
            self._diverged(x, self.t + (bad + 1) * h)
        self._x = x
        self.t += dt
        return self._outputs(sig)

    def _run_compiled(self, x: FloatArray, steps: int, h: float) -> int:
        """:func:`mm_rk4` compiled, on ``x`` in place."""
        d, c = self._data_c
        return int(self._kernel(*d, self._offs_a, self._inputs(True), *c, x, steps, h, *self._work))

    @property
    def compiled(self) -> bool:
        """Whether :meth:`step` runs the compiled kernel (:mod:`sim_hil.jit`)."""
        return self._kernel is not None

    def _diverged(self, x: FloatArray, t: float) -> None:
        for name, value in zip(self.state_names, x, strict=True):
            if not math.isfinite(value):
                raise SimulationError(
                    f"simulation diverged at t = {t:.4f} s: state {name} = {value}"
                )
        raise SimulationError(f"simulation diverged at t = {t:.4f} s")

    # ----------------------------------------------------------------- signals, state
    def outputs(self) -> MultiMachineOutputs:
        """Signals at the present state and time."""
        self._evaluate(self._x)
        return self._outputs(self._sig)

    def _outputs(self, sig: list[list[float]]) -> MultiMachineOutputs:
        """:class:`MultiMachineOutputs` from :func:`mm_rhs`'s signals ``sig`` at ``self._x``."""
        pe, qe, te, vt, efd, vs = sig[:6]
        n = self.n
        x = self._x
        return MultiMachineOutputs(
            t=self.t,
            machines={
                name: MachineOutputs(
                    Pe=pe[k],
                    Qe=qe[k],
                    Te=te[k],
                    domega=float(x[n + k]),
                    Vt=vt[k],
                    delta=float(x[k]),
                    Efd=efd[k],
                    Vs=vs[k],
                )
                for k, name in enumerate(self.names)
            },
        )

    def signals(self, x: FloatArray | None = None) -> dict[str, FloatArray]:
        """Output signals at state ``x`` (default: the present state) with the present inputs.

        Returns arrays of shape ``(N,)`` in unit order under the keys ``Pe``, ``Qe``, ``Te``,
        ``Vt``, ``Efd`` and ``Vs`` (pu); for output matrices in small-signal studies.
        """
        z = self._x if x is None else np.asarray(x, dtype=float)
        values = self._evaluate(z)[1]
        return dict(zip(("Pe", "Qe", "Te", "Vt", "Efd", "Vs"), values, strict=True))

    def _stator_currents(self) -> ComplexArray:
        """Rotor-frame stator currents ``i_d + j i_q`` (pu) of the last :meth:`_evaluate`."""
        sig = self._sig
        currents: ComplexArray = np.array(sig[6]) + 1j * np.array(sig[7])
        return currents

    def bus_voltages(self) -> FloatArray:
        """Bus voltage magnitudes (pu), buses 1..8, at the present state and topology."""
        self._evaluate(self._x)
        n, x, i = self.n, self._x, self._stator_currents()
        e = x[4 * n : 5 * n] + 1j * x[3 * n : 4 * n]
        E = dq_to_network(e + self.beta * np.conj(i), x[:n])
        return np.abs(self.network.bus_voltages(E, self._topology, self._fault))

    @property
    def x(self) -> FloatArray:
        """A copy of the state vector, shape ``(n_states,)``, order :attr:`state_names`."""
        return self._x.copy()

    def set_state(self, x: FloatArray) -> None:
        """Replace the state vector (shape ``(n_states,)``)."""
        if x.shape != (len(self.state_names),):
            raise ConfigError("state", f"expected shape ({len(self.state_names)},), got {x.shape}")
        self._x = np.array(x, dtype=float)

    def linearise(self, x: FloatArray | None = None) -> tuple[FloatArray, tuple[str, ...]]:
        """State matrix (s⁻¹) over the independent states at ``x`` (default: the present state).

        Returns ``(A, names)``: central differences of :meth:`derivative`, shape ``(m, m)``,
        over :attr:`state_names` minus :attr:`inactive_states`. ``A`` keeps one zero
        eigenvalue: with no infinite bus, rotating every rotor angle together changes nothing.
        """
        x0 = self.x if x is None else np.array(x, dtype=float)
        drop = set(self.inactive_states)
        keep = [i for i, name in enumerate(self.state_names) if name not in drop]

        def f(z: FloatArray) -> FloatArray:
            full = x0.copy()
            full[keep] = z
            return self.derivative(full)[keep]

        return numerical_jacobian(f, x0[keep]), tuple(self.state_names[i] for i in keep)

    def electromechanical_modes(self) -> list[ElectromechanicalMode]:
        """Electromechanical modes of the plant linearised at the present state, slowest first."""
        A, names = self.linearise()
        return electromechanical_modes(A, names, self.names)

    # ----------------------------------------------------------------- events
    def _index(self, unit: str | int) -> int:
        if isinstance(unit, int) and 0 <= unit < self.n:
            return unit
        if isinstance(unit, str) and unit in self.names:
            return self.names.index(unit)
        raise ConfigError("event.unit", f"no unit {unit!r}; units are {list(self.names)}")

    def step_torque(self, unit: str | int, delta_tm: float) -> None:
        """Change unit ``unit``'s mechanical torque reference by ``delta_tm`` pu."""
        self.Tm[self._index(unit)] += delta_tm

    def step_vref(self, unit: str | int, delta_vref: float) -> None:
        """Change unit ``unit``'s AVR voltage reference by ``delta_vref`` pu."""
        self.Vref[self._index(unit)] += delta_vref

    @property
    def topology(self) -> NetworkTopology:
        """State of the switched 3-6 circuit."""
        return self._topology

    def _set_topology(self, topology: NetworkTopology, fault: FaultSpec | None) -> None:
        self._topology, self._fault = topology, fault
        self._Y = self.network.internal_admittance(topology, fault)
        self._yl: tuple[Any, Any] = (self._Y.real.tolist(), self._Y.imag.tolist())
        self._data_c = (self._data_c[0], (self._Y.real.copy(), self._Y.imag.copy()))

    def apply_fault(self, location: float = 0.5, resistance: float = 0.0) -> None:
        """Three-phase fault on the switched 3-6 circuit at ``location`` (fraction from bus 3)."""
        if self._topology != NetworkTopology.NORMAL:
            raise SimulationError(f"cannot apply a fault in topology {self._topology.name}")
        self._set_topology(NetworkTopology.FAULTED, FaultSpec(location, resistance))

    def open_line(self) -> None:
        """Open the switched 3-6 circuit at both ends (clears a fault on it)."""
        self._set_topology(NetworkTopology.LINE_OPEN, None)

    def reclose_line(self) -> None:
        """Return the switched 3-6 circuit to service."""
        if self._topology != NetworkTopology.LINE_OPEN:
            raise SimulationError(f"the circuit is not open (topology {self._topology.name})")
        self._set_topology(NetworkTopology.NORMAL, None)


class MultiMachineInputs(NamedTuple):
    """The plant-level inputs of :func:`mm_rhs`, one value per unit (lists or float arrays)."""

    Tm: Any
    """Mechanical torque set points, pu."""
    Vref: Any
    """AVR voltage references, pu."""
    pe0: Any
    """Electrical power at the operating point, pu (the CPSS's ΔP_e input is Pe − pe0)."""
    vs: Any
    """External supplementary signals (the digital controllers' outputs), pu."""


@jitable
def lu_solve(A: Any, b: Any, n: int) -> bool:
    """Solve ``A y = b`` for ``y`` in place (``b`` becomes ``y``; ``A`` is overwritten).

    LU decomposition with partial pivoting, the order of LAPACK's unblocked ``dgetf2``
    (the choice of pivot: the first largest magnitude). ``A`` is ``n × n`` (a list of rows,
    or a 2-D array compiled). Returns False, and leaves ``b`` undefined, if a pivot is zero.
    """
    for k in range(n):
        piv = k
        big = abs(A[k][k])
        for i in range(k + 1, n):
            v = abs(A[i][k])
            if v > big:
                big = v
                piv = i
        if big == 0.0:
            return False
        if piv != k:
            for j in range(n):
                t = A[k][j]
                A[k][j] = A[piv][j]
                A[piv][j] = t
            t = b[k]
            b[k] = b[piv]
            b[piv] = t
        rk = A[k]
        akk = rk[k]
        bk = b[k]
        for i in range(k + 1, n):
            ri = A[i]
            f = ri[k] / akk
            ri[k] = f
            for j in range(k + 1, n):
                ri[j] -= f * rk[j]
            b[i] -= f * bk
    for i in range(n - 1, -1, -1):
        ri = A[i]
        s = b[i]
        for j in range(i + 1, n):
            s -= ri[j] * b[j]
        b[i] = s / ri[i]
    return True


@jitable
def mm_rhs(
    mks: Any,
    eks: Any,
    gks: Any,
    pks: Any,
    qks: Any,
    offs: Any,
    inp: MultiMachineInputs,
    yre: Any,
    yim: Any,
    x: Any,
    dx: Any,
    M: Any,
    sol: Any,
    sig: Any,
) -> bool:
    """The five-machine plant's right-hand side: writes dx/dt of state ``x`` into ``dx``.

    Parameters
    ----------
    mks, eks, gks, pks, qks:
        Per unit, the machine, ST1A, governor, PSS1A and PSS2B data: tuples of the
        dataclasses interpreted, their :func:`sim_hil.jit.records` compiled (read alike,
        ``mks[k].xd``); a dummy PSS1A / PSS2B where a unit has none.
    offs:
        Per unit ``[o_e, o_g, o_p, speed, o_q]``: offsets of the exciter, governor and PSS1A
        states in ``x`` (``o_p = -1``: no PSS1A), 1 if the PSS1A's input is the speed, and
        the offset of the PSS2B states (``o_q = -1``: no PSS2B).
    inp:
        Set points and external signals (:class:`MultiMachineInputs`).
    yre, yim:
        Real and imaginary parts of the present topology's Kron-reduced admittance ``Y_int``
        (``N × N``).
    x, dx:
        State and its derivative (length ``n_states``).
    M, sol, sig:
        Work space: ``2N × 2N``, ``2N`` and ``10 × N``. On return ``sig`` rows 0-7 hold
        ``Pe, Qe, Te, Vt, Efd, Vs`` (the total supplementary signal at the AVR) and the
        rotor-frame stator current ``i_d, i_q`` per unit (rows 8-9 are scratch).

    Returns False if the network matrix is singular (then ``dx`` is not written).

    The network solution is the module docstring's: with ``c = e^{jδ}``,
    ``Y_r,ij = Y_int,ij c̄_i c_j`` and ``β_j = j b_j``, ``b = (x''_q − x''_d)/2``, the real
    ``2N × 2N`` system ``[[I − G_r, −G_i], [−G_i, I + G_r]] [i_d; i_q] = [Re; Im](Y_r e'')``
    with ``G = Y_r β`` (β per column), solved by :func:`lu_solve`. The terminal voltage is
    ``v = e'' + α i + β ī``. Everything is written out in real arithmetic, so the
    interpreted and the compiled function round alike (bit-identical states).
    """
    n = len(yre)
    cr = sig[8]
    ci = sig[9]
    for j in range(n):
        cr[j] = math.cos(x[j])
        ci[j] = math.sin(x[j])
    for i in range(n):
        s_re = 0.0
        s_im = 0.0
        Mi = M[i]
        Mn = M[n + i]
        for j in range(n):
            # p = conj(c_i) c_j, y = Y_int,ij p
            p_re = cr[i] * cr[j] + ci[i] * ci[j]
            p_im = cr[i] * ci[j] - ci[i] * cr[j]
            y_re = yre[i][j] * p_re - yim[i][j] * p_im
            y_im = yre[i][j] * p_im + yim[i][j] * p_re
            e_re = x[4 * n + j]
            e_im = x[3 * n + j]
            s_re += y_re * e_re - y_im * e_im
            s_im += y_re * e_im + y_im * e_re
            b = 0.5 * (mks[j].xqpp - mks[j].xdpp)
            g_re = -y_im * b
            g_im = y_re * b
            Mi[j] = -g_re
            Mi[n + j] = -g_im
            Mn[j] = -g_im
            Mn[n + j] = g_re
        Mi[i] += 1.0
        Mn[n + i] += 1.0
        sol[i] = s_re
        sol[n + i] = s_im
    if not lu_solve(M, sol, 2 * n):
        return False
    for k in range(n):
        mk = mks[k]
        i_d = sol[k]
        i_q = sol[n + k]
        a_re = -mk.ra
        a_im = -0.5 * (mk.xdpp + mk.xqpp)
        b = 0.5 * (mk.xqpp - mk.xdpp)
        v_re = x[4 * n + k] + (a_re * i_d - a_im * i_q) + b * i_q
        v_im = x[3 * n + k] + (a_re * i_q + a_im * i_d) + b * i_d
        pe = v_re * i_d + v_im * i_q
        qe = v_im * i_d - v_re * i_q
        te = pe + mk.ra * (i_d * i_d + i_q * i_q)
        vt = math.sqrt(v_re * v_re + v_im * v_im)
        omega = x[n + k]
        eqp = x[2 * n + k]
        ifd = eqp + (mk.xd - mk.xdp) * i_d
        dd = mk.omega0 * omega
        o_e = offs[k][0]
        o_g = offs[k][1]
        o_p = offs[k][2]
        vs = inp.vs[k]
        if o_p >= 0:
            pk = pks[k]
            xp = x[o_p : o_p + N_PSS_STATES]
            vsi = dd if offs[k][3] != 0 else pe - inp.pe0[k]
            u6 = xp[0] if pk.T6 > 0.0 else vsi
            vs_c, p_w, p_z, p_y1 = pss1a_signals(pk, xp, u6)
            d6, dw, da1, da2, dl1, dl2 = pss1a_derivatives(pk, xp, vsi, u6, p_w, p_z, p_y1)
            dx[o_p] = d6
            dx[o_p + 1] = dw
            dx[o_p + 2] = da1
            dx[o_p + 3] = da2
            dx[o_p + 4] = dl1
            dx[o_p + 5] = dl2
            vs += vs_c
        o_q = offs[k][4]
        if o_q >= 0:
            qk = qks[k]
            vs += pss2b_output(qk, x, o_q, omega, dx)
            pss2b_power_derivatives(qk, x, o_q, pe - inp.pe0[k], dx)
        ek = eks[k]
        xe = x[o_e:o_g]
        v5, v_i, y1, y2, va = st1a_regulator(ek, xe, vt, inp.Vref[k], vs, ifd)
        efd = st1a_ceiling(ek, v5, 1.0, ifd)  # simplified: limits not scaled by V_T
        d_vc, d_ll1, d_ll2, d_va, d_xf = st1a_derivatives(ek, xe, vt, v_i, y1, y2, va)
        dx[o_e] = d_vc
        dx[o_e + 1] = d_ll1
        dx[o_e + 2] = d_ll2
        dx[o_e + 3] = d_va
        dx[o_e + 4] = d_xf
        g, dxg = governor_evaluate(gks[k], x[o_g], dd)
        dx[o_g] = dxg
        d_delta, d_omega, d_eqp, d_eqpp, d_edpp = fifth_order_derivatives(
            mk, omega, eqp, x[3 * n + k], x[4 * n + k], i_d, i_q, efd, inp.Tm[k] + g, te
        )
        dx[k] = d_delta
        dx[n + k] = d_omega
        dx[2 * n + k] = d_eqp
        dx[3 * n + k] = d_eqpp
        dx[4 * n + k] = d_edpp
        sig[0][k] = pe
        sig[1][k] = qe
        sig[2][k] = te
        sig[3][k] = vt
        sig[4][k] = efd
        sig[5][k] = vs
        sig[6][k] = i_d
        sig[7][k] = i_q
    return True


@jitable
def mm_rk4(
    mks: Any,
    eks: Any,
    gks: Any,
    pks: Any,
    qks: Any,
    offs: Any,
    inp: MultiMachineInputs,
    yre: Any,
    yim: Any,
    x: Any,
    steps: int,
    h: float,
    work: Any,
    M: Any,
    sol: Any,
    sig: Any,
) -> int:
    """``steps`` classical RK4 steps of ``h`` seconds on ``x`` (in place), inputs held.

    The arguments up to ``x`` are :func:`mm_rhs`'s; ``work`` (five rows of ``x``'s length),
    ``M`` and ``sol`` are work space, and ``sig`` gets :func:`mm_rhs`'s signals at the final
    state. Returns −1; or the index ``k`` of the step after which a state was not finite
    (``x`` then holds that step's states); or ``−2 − k`` if the network matrix was singular
    in step ``k`` (``k = steps`` at the final state).
    """
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    xt = work[4]
    hh = 0.5 * h
    h6 = h / 6.0
    for k in range(steps):
        if not mm_rhs(mks, eks, gks, pks, qks, offs, inp, yre, yim, x, k1, M, sol, sig):
            return -2 - k
        rk4_stage(xt, x, hh, k1)
        if not mm_rhs(mks, eks, gks, pks, qks, offs, inp, yre, yim, xt, k2, M, sol, sig):
            return -2 - k
        rk4_stage(xt, x, hh, k2)
        if not mm_rhs(mks, eks, gks, pks, qks, offs, inp, yre, yim, xt, k3, M, sol, sig):
            return -2 - k
        rk4_stage(xt, x, h, k3)
        if not mm_rhs(mks, eks, gks, pks, qks, offs, inp, yre, yim, xt, k4, M, sol, sig):
            return -2 - k
        if not rk4_combine(x, k1, k2, k3, k4, h6):
            return k
    if not mm_rhs(mks, eks, gks, pks, qks, offs, inp, yre, yim, x, k1, M, sol, sig):
        return -2 - steps
    return -1

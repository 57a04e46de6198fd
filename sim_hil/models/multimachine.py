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
``v_c, x_ll1, x_ll2, v_a, x_f`` (ST1A), ``x_g`` (governor) and, with a CPSS, the six PSS1A
states; names are ``"G3.omega"``, ``"G1.pss_xw"`` and so on (:attr:`MultiMachinePlant.state_names`).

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
plant in every topology. A non-finite state raises
:class:`~firmware_py.errors.SimulationError`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from firmware_py.errors import ConfigError, SimulationError
from sim_hil.blocks import FloatArray
from sim_hil.models.exciter.st1a import ST1A
from sim_hil.models.governor.thesis_governor import ThesisGovernor
from sim_hil.models.machine.fifth_order import STATE_NAMES as MACHINE_STATES
from sim_hil.models.machine.fifth_order import ComplexArray, FifthOrderMachine, dq_to_network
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
from sim_hil.models.pss.pss1a import PSS1A
from sim_hil.models.small_signal import numerical_jacobian
from sim_hil.models.smib import PssInput

N_PSS_STATES = len(PSS1A.state_names)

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

    Raises
    ------
    ConfigError
        If the operating point needs an excitation outside the exciter limits or
        ``max_step`` is unstable for RK4 (the error names the field).

    Examples
    --------
    >>> plant = MultiMachinePlant(MultiMachineParams())
    >>> plant.step_torque("G3", -0.10)
    >>> out = plant.step(0.05, vs={"G3": 0.0})
    >>> out["G3"].domega < 0.0
    True
    """

    def __init__(self, params: MultiMachineParams = THESIS_MULTIMACHINE) -> None:
        self.params = params
        units = params.units
        self.names: tuple[str, ...] = tuple(u.name for u in units)
        self.n = n = len(units)
        self.machine = FifthOrderMachine([u.machine for u in units])
        self.alpha, self.beta = self.machine.stator_coefficients()
        self.network = FiveMachineNetwork(params.network, -self.alpha)
        self.exciters = [ST1A(u.exciter) for u in units]
        self.governors = [ThesisGovernor(u.governor) for u in units]
        self.psss = [PSS1A(u.pss) if u.pss is not None else None for u in units]
        self._pss_speed = [u.pss_input == PssInput.SPEED for u in units]
        names = [f"{u}.{s}" for s in MACHINE_STATES for u in self.names]
        inactive: list[str] = []
        self._offsets: list[tuple[int, int, int]] = []  # exciter, governor, pss (-1: none)
        for u, exc, pss in zip(self.names, self.exciters, self.psss, strict=True):
            o_e = len(names)
            names += [f"{u}.{s}" for s in exc.state_names]
            inactive += [f"{u}.{s}" for s in exc.inactive_states()]
            names.append(f"{u}.x_g")
            o_p = -1
            if pss is not None:
                o_p = len(names)
                names += [f"{u}.pss_{s}" for s in pss.state_names]
                inactive += [f"{u}.pss_{s}" for s in pss.inactive_states()]
            self._offsets.append((o_e, o_e + len(exc.state_names), o_p))
        self.state_names: tuple[str, ...] = tuple(names)
        self.inactive_states: tuple[str, ...] = tuple(inactive)
        """States whose block the data bypasses; :meth:`linearise` leaves them out."""
        self._topology = NetworkTopology.NORMAL
        self._fault: FaultSpec | None = None
        self._Y = self.network.internal_admittance(self._topology)
        self._M = np.eye(2 * n)
        self._I2n = np.eye(2 * n)
        self.vs_external = np.zeros(n)
        self.t = 0.0
        self._pe0: list[float] = []
        self.equilibrium = self._initialise()
        self._pe0 = [u.P for u in self.equilibrium.units]
        self.Tm = np.array([u.Tm for u in self.equilibrium.units])
        self.Vref = np.array([u.Vref for u in self.equilibrium.units])
        self._x = self.equilibrium.x.copy()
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
            if pss is not None:
                x += pss.steady_state(0.0)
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
        saved = (self._topology, self._fault, self._Y)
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
            self._topology, self._fault, self._Y = saved

    # ----------------------------------------------------------------- dynamics
    def _network(self, x: FloatArray) -> tuple[ComplexArray, ComplexArray, ComplexArray]:
        """Rotor-frame stator currents, terminal voltages and EMFs ``e''`` (complex, pu)."""
        n = self.n
        c = np.exp(1j * x[:n])
        Yr = self._Y * np.outer(c.conj(), c)
        e = x[4 * n : 5 * n] + 1j * x[3 * n : 4 * n]
        rhs = Yr @ e
        G = Yr * self.beta
        M = self._M
        M[:n, :n] = -G.real
        M[:n, n:] = -G.imag
        M[n:, :n] = -G.imag
        M[n:, n:] = G.real
        M += self._I2n
        sol = np.linalg.solve(M, np.concatenate([rhs.real, rhs.imag]))
        i: ComplexArray = sol[:n] + 1j * sol[n:]
        v: ComplexArray = e + self.alpha * i + self.beta * np.conj(i)
        return i, v, e

    def _evaluate(self, x: FloatArray) -> tuple[FloatArray, tuple[FloatArray, ...]]:
        """Derivatives and signals ``(Pe, Qe, Te, Vt, Efd, Vs)`` (arrays) at state ``x``."""
        n = self.n
        mach = self.machine
        i, v, _ = self._network(x)
        s = v * np.conj(i)
        pe, qe = s.real, s.imag
        te = pe + mach.ra * (i.real**2 + i.imag**2)
        vt = np.abs(v)
        omega = x[n : 2 * n]
        delta_dot = mach.omega0 * omega
        ifd = mach.field_current(x[2 * n : 3 * n], i.real)
        xl = x.tolist()
        dx = [0.0] * len(xl)
        efd, vs_tot, g = np.empty(n), np.empty(n), np.empty(n)
        for k in range(n):
            o_e, o_g, o_p = self._offsets[k]
            vt_k, ifd_k, dd_k = float(vt[k]), float(ifd[k]), float(delta_dot[k])
            vs = float(self.vs_external[k])
            pss = self.psss[k]
            if pss is not None:
                xp = xl[o_p : o_p + N_PSS_STATES]
                vsi = dd_k if self._pss_speed[k] else float(pe[k]) - self._pe0[k]
                u6 = xp[0] if pss.params.T6 > 0.0 else vsi
                vs_c, p_w, p_z, p_y1 = pss.signals(xp, u6)
                dx[o_p : o_p + N_PSS_STATES] = pss.derivatives(xp, vsi, u6, p_w, p_z, p_y1)
                vs += vs_c
            exc = self.exciters[k]
            xe = xl[o_e:o_g]
            v5, v_i, y1, y2, va = exc.regulator(xe, vt_k, float(self.Vref[k]), vs, ifd_k)
            efd[k] = exc.ceiling(v5, 1.0, ifd_k)  # simplified: limits not scaled by V_T
            dx[o_e:o_g] = exc.derivatives(xe, vt_k, v_i, y1, y2, va)
            g[k], dx[o_g] = self.governors[k].evaluate(xl[o_g], dd_k)
            vs_tot[k] = vs
        dm = mach.derivatives(
            omega,
            x[2 * n : 3 * n],
            x[3 * n : 4 * n],
            x[4 * n : 5 * n],
            i.real,
            i.imag,
            efd,
            self.Tm + g,
            te,
        )
        out = np.array(dx)
        out[: 5 * n] = np.concatenate(dm)
        return out, (pe, qe, te, vt, efd, vs_tot)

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
        f = self._evaluate
        x = self._x
        try:
            with np.errstate(over="ignore", invalid="ignore"):  # non-finite states raise below
                for k in range(steps):
                    k1 = f(x)[0]
                    k2 = f(x + (0.5 * h) * k1)[0]
                    k3 = f(x + (0.5 * h) * k2)[0]
                    k4 = f(x + h * k3)[0]
                    x = x + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
                    if not math.isfinite(float(x.sum())):
                        self._diverged(x, self.t + (k + 1) * h)
        except (np.linalg.LinAlgError, OverflowError, FloatingPointError) as exc:
            raise SimulationError(f"simulation diverged near t = {self.t:.4f} s: {exc}") from exc
        self._x = x
        self.t += dt
        return self.outputs()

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
        pe, qe, te, vt, efd, vs = self._evaluate(self._x)[1]
        n = self.n
        x = self._x
        return MultiMachineOutputs(
            t=self.t,
            machines={
                name: MachineOutputs(
                    Pe=float(pe[k]),
                    Qe=float(qe[k]),
                    Te=float(te[k]),
                    domega=float(x[n + k]),
                    Vt=float(vt[k]),
                    delta=float(x[k]),
                    Efd=float(efd[k]),
                    Vs=float(vs[k]),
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

    def bus_voltages(self) -> FloatArray:
        """Bus voltage magnitudes (pu), buses 1..8, at the present state and topology."""
        i, _, e = self._network(self._x)
        E = dq_to_network(e + self.beta * np.conj(i), self._x[: self.n])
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

"""Transmission network of the five-machine system (thesis Appendix C.5-C.6, Fig 4.17).

Buses 1-5 are the generator terminals (G1-G5), buses 6, 7, 8 the load buses. Lines of C.5
(π sections, R + jX in series and B/2 to ground at each end, pu on the system base)::

    1-7  2-6  3-6 (two identical circuits)  4-8  5-6  6-7  7-8

Loads are constant admittances (pu) at buses 6, 7, 8 (the placement that reproduces the
power-flow table; ``notes/plant-data-checks.md``)::

    L1 = 7.5 − j5.0  (bus 6, from the thesis text)
    L2 = 8.5 − j5.0  (bus 7, derived)     L3 = 7.0 − j4.5  (bus 8, derived)

Derivation of L2 and L3
-----------------------
The thesis text stops after L1. With the generator voltages and angles of C.6 held as
tabulated, the unknowns are the three load-bus voltages and the two load admittances. KCL
at buses 7 and 8 defines L2 and L3 for any bus voltages, so the fit is over V6, V7, V8 (six
real unknowns) against eleven equations: P and Q of G1, G2, G4, G5, Q of G3 and KCL at bus 6
with L1. G3's tabulated P = 1.8055 is excluded: this network gives 0.81 for it, and with
1.8055 the power balance fails by 1 pu (a typo in the table). Gauss-Newton least squares
(:func:`fit_load_admittances`) gives ``L2 = 8.5005 − j5.0001``, ``L3 = 7.0001 − j4.5002``,
``|V6|, |V7|, |V8| = 1.0135, 0.9869, 0.9842`` pu at ``0.2877, −0.0234, 0.0447`` rad, with
residuals (pu) P1 +1.4e-4, Q1 −1.0e-4, P2 −3.4e-3, Q2 +1.3e-3, Q3 −1.4e-3, P4 0, Q4 0,
P5 +9.1e-4, Q5 −3.3e-4 and a bus-6 current mismatch of 2.2e-3. The model rounds them to the
values above. L1 belongs at bus 6: the same fit with L1 at bus 7 or 8 leaves residuals of
0.46 and 0.26 pu. With the rounded loads and the C.6 voltages as given, the (exact, linear)
network solution gives, against the table::

    gen   P solved   P table   ΔP        Q solved   Q table   ΔQ
    G1    5.1073     5.1076    −2.6e-4   6.8017     6.8019    −2.2e-4
    G2    8.5787     8.5835    −4.8e-3   4.3852     4.3836    +1.6e-3
    G3    0.8095     1.8055    (typo)    0.4340     0.4353    −1.3e-3
    G4    8.5669     8.5670    −1.0e-4   4.6684     4.6686    −2.2e-4
    G5    0.8507     0.8501    +6.1e-4   0.2261     0.2264    −3.0e-4

The machines are initialised from this solution (:meth:`FiveMachineNetwork.power_flow`),
so G3 runs at P = 0.8095 pu, not at the tabulated 1.8055.

Topologies (:class:`NetworkTopology`) act on one circuit of the 3-6 double line
(``switched_line``): in service, faulted (three-phase to ground at a fraction of its length
from bus 3, through a fault resistance, as an extra node splitting the circuit into two π
sections that share its charging in proportion), or open at both ends. The network is
algebraic, so switching changes only the reduced admittance matrix.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from firmware_py.errors import ConfigError
from sim_hil.blocks import FloatArray
from sim_hil.models.machine.fifth_order import ComplexArray


@dataclass(frozen=True)
class LineData:
    """One π-section line: buses (1-based), series R + jX and B/2 at each end, pu."""

    from_bus: int
    to_bus: int
    R: float
    X: float
    B_half: float

    def __post_init__(self) -> None:
        for name in ("R", "X", "B_half"):
            v = getattr(self, name)
            if not math.isfinite(v):
                raise ConfigError(f"network.line.{name}", f"must be finite, got {v!r}")
        if self.R < 0.0 or self.B_half < 0.0:
            raise ConfigError("network.line.R", "R and B_half must be >= 0")
        if self.X <= 0.0:
            raise ConfigError("network.line.X", f"must be > 0, got {self.X}")
        if self.from_bus == self.to_bus or min(self.from_bus, self.to_bus) < 1:
            raise ConfigError(
                "network.line.to_bus",
                f"needs two distinct buses >= 1, got {self.from_bus}-{self.to_bus}",
            )

    @property
    def y_series(self) -> complex:
        """Series admittance ``1/(R + jX)``, pu."""
        return 1.0 / complex(self.R, self.X)


THESIS_LINES: tuple[LineData, ...] = (
    LineData(1, 7, 0.00435, 0.01067, 0.01536),
    LineData(2, 6, 0.00213, 0.00468, 0.00404),
    LineData(3, 6, 0.01002, 0.03122, 0.03204),
    LineData(3, 6, 0.01002, 0.03122, 0.03204),
    LineData(4, 8, 0.00524, 0.01184, 0.01756),
    LineData(5, 6, 0.00711, 0.02331, 0.02732),
    LineData(6, 7, 0.04032, 0.12785, 0.15858),
    LineData(7, 8, 0.01724, 0.04153, 0.06014),
)
"""Lines of thesis C.5 (3-6 twice: the double circuit)."""

THESIS_LOADS: tuple[tuple[int, complex], ...] = ((6, 7.5 - 5.0j), (7, 8.5 - 5.0j), (8, 7.0 - 4.5j))
"""(bus, admittance pu): L1 from the thesis, L2 and L3 derived (module docstring)."""


@dataclass(frozen=True)
class GeneratorSchedule:
    """Generator terminal data of thesis C.6, operating point #1 (tuples in G1..G5 order).

    ``P`` and ``Q`` are the tabulated values (``P[2]`` is the inconsistent 1.8055, kept as
    printed); only ``V`` and ``delta`` (rad) enter the network solution.
    """

    P: tuple[float, ...] = (5.1076, 8.5835, 1.8055, 8.5670, 0.8501)
    Q: tuple[float, ...] = (6.8019, 4.3836, 0.4353, 4.6686, 0.2264)
    V: tuple[float, ...] = (1.0750, 1.0500, 1.0250, 1.0750, 1.0250)
    delta: tuple[float, ...] = (0.0, 0.3167, 0.2975, 0.1174, 0.3051)

    def __post_init__(self) -> None:
        n = len(self.V)
        for name in ("P", "Q", "delta"):
            if len(getattr(self, name)) != n:
                raise ConfigError(f"schedule.{name}", f"needs {n} values, one per generator")
        for name in ("P", "Q", "V", "delta"):
            if not all(math.isfinite(v) for v in getattr(self, name)):
                raise ConfigError(f"schedule.{name}", "must be finite")
        if not all(0.5 <= v <= 1.5 for v in self.V):
            raise ConfigError("schedule.V", f"must be in [0.5, 1.5] pu, got {self.V}")

    @property
    def phasors(self) -> ComplexArray:
        """Terminal voltage phasors ``V e^{jδ}``, pu."""
        return np.asarray(np.array(self.V) * np.exp(1j * np.array(self.delta)), dtype=np.complex128)


THESIS_SCHEDULE = GeneratorSchedule()


class NetworkTopology(IntEnum):
    """State of the switched 3-6 circuit."""

    NORMAL = 0
    FAULTED = 1
    LINE_OPEN = 2


@dataclass(frozen=True)
class FaultSpec:
    """Three-phase fault on the switched circuit.

    Attributes
    ----------
    location:
        Fraction of the circuit's length from its ``from_bus`` (bus 3), ``0 < location < 1``.
    resistance:
        Fault resistance to ground, pu, ``≥ 0`` (0: bolted fault).
    """

    location: float = 0.5
    resistance: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.location) and 0.0 < self.location < 1.0):
            raise ConfigError("fault.location", f"must be in (0, 1), got {self.location}")
        if not (math.isfinite(self.resistance) and self.resistance >= 0.0):
            raise ConfigError("fault.resistance", f"must be finite and >= 0, got {self.resistance}")


@dataclass(frozen=True)
class FiveMachineNetworkParams:
    """Network data; defaults are thesis C.5 with the loads of the module docstring.

    Attributes
    ----------
    lines:
        All lines.
    loads:
        (bus, admittance pu) constant-admittance loads.
    n_buses:
        Number of buses; generator ``k`` (0-based) sits at bus ``k + 1``.
    n_generators:
        Number of generators, ``1 ≤ n_generators < n_buses``.
    switched_line:
        Index into ``lines`` of the circuit the fault and switching events act on.
    """

    lines: tuple[LineData, ...] = THESIS_LINES
    loads: tuple[tuple[int, complex], ...] = THESIS_LOADS
    n_buses: int = 8
    n_generators: int = 5
    switched_line: int = 2

    def __post_init__(self) -> None:
        if not 1 <= self.n_generators < self.n_buses:
            raise ConfigError("network.n_generators", "must be in [1, n_buses)")
        for ln in self.lines:
            if max(ln.from_bus, ln.to_bus) > self.n_buses:
                raise ConfigError(
                    "network.lines", f"line {ln.from_bus}-{ln.to_bus} beyond bus {self.n_buses}"
                )
        for bus, y in self.loads:
            if not (1 <= bus <= self.n_buses and math.isfinite(y.real) and math.isfinite(y.imag)):
                raise ConfigError("network.loads", f"bad load {y} at bus {bus}")
        if not 0 <= self.switched_line < len(self.lines):
            raise ConfigError("network.switched_line", f"no line with index {self.switched_line}")


THESIS_NETWORK = FiveMachineNetworkParams()


def _add_branch(Y: ComplexArray, a: int, b: int, y: complex, b_half: float) -> None:
    Y[a, a] += y + 1j * b_half
    Y[b, b] += y + 1j * b_half
    Y[a, b] -= y
    Y[b, a] -= y


def bus_admittance(
    params: FiveMachineNetworkParams,
    topology: NetworkTopology = NetworkTopology.NORMAL,
    fault: FaultSpec | None = None,
) -> ComplexArray:
    """Bus admittance matrix with the loads, pu; shape ``(n_buses, n_buses)``.

    In ``FAULTED`` a fault node is appended (shape ``n_buses + 1``) when the fault resistance
    is positive; a bolted fault holds that node at zero voltage, so it is left out and the
    two stubs of the faulted circuit end at ground.
    """
    n = params.n_buses
    f = fault if fault is not None else FaultSpec()
    bolted = f.resistance == 0.0
    size = n + 1 if topology == NetworkTopology.FAULTED and not bolted else n
    Y = np.zeros((size, size), dtype=complex)
    for k, ln in enumerate(params.lines):
        a, b = ln.from_bus - 1, ln.to_bus - 1
        if k != params.switched_line or topology == NetworkTopology.NORMAL:
            _add_branch(Y, a, b, ln.y_series, ln.B_half)
        elif topology == NetworkTopology.FAULTED:
            for end, frac in ((a, f.location), (b, 1.0 - f.location)):
                y_sec = ln.y_series / frac
                Y[end, end] += y_sec + 1j * ln.B_half * frac
                if not bolted:
                    Y[n, n] += y_sec + 1j * ln.B_half * frac
                    Y[end, n] -= y_sec
                    Y[n, end] -= y_sec
        # LINE_OPEN: the circuit and its charging are out of service
    if topology == NetworkTopology.FAULTED and not bolted:
        Y[n, n] += 1.0 / f.resistance
    for bus, y in params.loads:
        Y[bus - 1, bus - 1] += y
    return Y


def kron_reduce(Y: ComplexArray, keep: int) -> ComplexArray:
    """Eliminate every node after the first ``keep`` (no injection there), pu.

    ``Y_red = Y_kk − Y_ke Y_ee⁻¹ Y_ek``, shape ``(keep, keep)``.
    """
    Ykk, Yke, Yek, Yee = Y[:keep, :keep], Y[:keep, keep:], Y[keep:, :keep], Y[keep:, keep:]
    result: ComplexArray = Ykk - Yke @ np.linalg.solve(Yee, Yek)
    return result


@dataclass(frozen=True)
class PowerFlowSolution:
    """Network solution for given generator terminal voltages (arrays, pu).

    Attributes
    ----------
    V:
        Every bus voltage phasor, shape ``(n_buses,)``.
    I_gen:
        Current phasor injected by each generator, shape ``(n_generators,)``.
    S_gen:
        Complex power ``V I*`` delivered by each generator.
    """

    V: ComplexArray
    I_gen: ComplexArray
    S_gen: ComplexArray


class FiveMachineNetwork:
    """The network with the machines' internal impedances attached at the generator buses.

    Parameters
    ----------
    params:
        Network data.
    z_source:
        Impedance from each generator's internal node to its terminal bus, pu, shape
        ``(n_generators,)`` (``r_a + j(x''_d + x''_q)/2`` for the fifth-order machine).
    """

    def __init__(self, params: FiveMachineNetworkParams, z_source: ComplexArray) -> None:
        if z_source.shape != (params.n_generators,):
            raise ConfigError("network.z_source", f"needs shape ({params.n_generators},)")
        self.params = params
        self.y_source = 1.0 / z_source
        self._cache: dict[tuple[NetworkTopology, FaultSpec | None], ComplexArray] = {}

    def _augmented(self, topology: NetworkTopology, fault: FaultSpec | None) -> ComplexArray:
        ng = self.params.n_generators
        Yb = bus_admittance(self.params, topology, fault)
        nb = Yb.shape[0]
        Y = np.zeros((ng + nb, ng + nb), dtype=complex)
        Y[ng:, ng:] = Yb
        idx = np.arange(ng)
        Y[idx, idx] = self.y_source
        Y[idx, ng + idx] = -self.y_source
        Y[ng + idx, idx] = -self.y_source
        Y[ng + idx, ng + idx] += self.y_source
        return Y

    def internal_admittance(
        self, topology: NetworkTopology, fault: FaultSpec | None = None
    ) -> ComplexArray:
        """Admittance matrix reduced to the internal nodes, ``I = Y_int E``, shape (ng, ng)."""
        key = (topology, fault if topology == NetworkTopology.FAULTED else None)
        if key not in self._cache:
            self._cache[key] = kron_reduce(self._augmented(*key), self.params.n_generators)
        return self._cache[key]

    def bus_voltages(
        self, E: ComplexArray, topology: NetworkTopology, fault: FaultSpec | None = None
    ) -> ComplexArray:
        """Bus voltage phasors (shape ``(n_buses,)``, pu) for internal EMFs ``E`` (pu)."""
        ng, nb = self.params.n_generators, self.params.n_buses
        Y = self._augmented(topology, fault)
        V = np.linalg.solve(Y[ng:, ng:], -Y[ng:, :ng] @ E)[:nb]
        return np.asarray(V, dtype=np.complex128)

    def power_flow(self, V_gen: ComplexArray) -> PowerFlowSolution:
        """Load-bus voltages and generator currents for given terminal voltages, NORMAL topology.

        Linear, since the loads are admittances: ``V_L = −Y_LL⁻¹ Y_LG V_G``.
        """
        return solve_with_generator_voltages(self.params, V_gen)


def solve_with_generator_voltages(
    params: FiveMachineNetworkParams, V_gen: ComplexArray
) -> PowerFlowSolution:
    """See :meth:`FiveMachineNetwork.power_flow` (without the machines' impedances)."""
    ng = params.n_generators
    Y = bus_admittance(params)
    V_load = -np.linalg.solve(Y[ng:, ng:], Y[ng:, :ng] @ V_gen)
    V = np.concatenate([V_gen, V_load], dtype=np.complex128)
    current = Y[:ng] @ V
    return PowerFlowSolution(V=V, I_gen=current, S_gen=V_gen * np.conj(current))


@dataclass(frozen=True)
class LoadFit:
    """Result of :func:`fit_load_admittances`.

    Attributes
    ----------
    loads:
        (bus, admittance pu) of every load, the fitted ones included.
    V_load:
        Fitted voltages of the load buses, pu.
    residuals:
        Name (``"P1"``, ``"Q3"``, ``"KCL6.re"``, ...) → residual, pu.
    """

    loads: tuple[tuple[int, complex], ...]
    V_load: ComplexArray
    residuals: dict[str, float]


def fit_load_admittances(
    params: FiveMachineNetworkParams = THESIS_NETWORK,
    schedule: GeneratorSchedule = THESIS_SCHEDULE,
    known: tuple[tuple[int, complex], ...] = ((6, 7.5 - 5.0j),),
    excluded: tuple[str, ...] = ("P3",),
    iterations: int = 30,
) -> LoadFit:
    """Least-squares load-bus voltages and the unknown load admittances (module docstring).

    Parameters
    ----------
    params:
        Network; its ``loads`` are ignored except where listed in ``known``.
    schedule:
        Generator V, δ (held) and P, Q (fitted), pu and rad.
    known:
        Loads given by the data, (bus, admittance pu); every other load bus gets a fitted load.
    excluded:
        Tabulated quantities left out of the fit (``"P3"``: G3's inconsistent P).
    iterations:
        Gauss-Newton iterations (the problem is nearly linear; 30 is ample).
    """
    ng, nb = params.n_generators, params.n_buses
    base = FiveMachineNetworkParams(params.lines, known, nb, ng, params.switched_line)
    Y = bus_admittance(base)
    VG = schedule.phasors
    known_buses = {b for b, _ in known}
    names = [f"{q}{k + 1}" for k in range(ng) for q in ("P", "Q") if f"{q}{k + 1}" not in excluded]
    names += [f"KCL{b}.{part}" for b in sorted(known_buses) for part in ("re", "im")]

    def residual(z: np.ndarray) -> np.ndarray:
        V = np.concatenate([VG, z[: nb - ng] * np.exp(1j * z[nb - ng :])])
        current = Y @ V
        S = V[:ng] * np.conj(current[:ng])
        out = {f"P{k + 1}": S[k].real - schedule.P[k] for k in range(ng)}
        out |= {f"Q{k + 1}": S[k].imag - schedule.Q[k] for k in range(ng)}
        for b in known_buses:
            out[f"KCL{b}.re"], out[f"KCL{b}.im"] = current[b - 1].real, current[b - 1].imag
        return np.array([out[n] for n in names])

    z = np.concatenate([np.ones(nb - ng), np.zeros(nb - ng)])
    for _ in range(iterations):
        r = residual(z)
        J = np.empty((r.size, z.size))
        for j in range(z.size):
            dz = np.zeros_like(z)
            dz[j] = 1e-7
            J[:, j] = (residual(z + dz) - r) / 1e-7
        step = np.linalg.lstsq(J, -r, rcond=None)[0]
        z = z + step
        if float(np.max(np.abs(step))) < 1e-12:
            break
    V = np.concatenate([VG, z[: nb - ng] * np.exp(1j * z[nb - ng :])])
    current = Y @ V
    loads = list(known)
    for b in range(ng + 1, nb + 1):
        if b not in known_buses:
            loads.append((b, complex(-current[b - 1] / V[b - 1])))
    r = residual(z)
    return LoadFit(
        loads=tuple(sorted(loads)),
        V_load=V[ng:],
        residuals={n: float(v) for n, v in zip(names, r, strict=True)},
    )


def line_name(line: LineData) -> str:
    """``"a-b"``: the buses a line joins (1-based, as in C.5)."""
    return f"{line.from_bus}-{line.to_bus}"


def line_index(name: str, lines: tuple[LineData, ...] = THESIS_LINES) -> int:
    """Index into ``lines`` of the first line named ``"a-b"`` (or ``"b-a"``).

    Raises
    ------
    ConfigError
        ``network.line_out`` if no line joins those buses.
    """
    parts = name.split("-") if isinstance(name, str) else []
    for k, ln in enumerate(lines):
        if len(parts) == 2 and {parts[0].strip(), parts[1].strip()} == {
            str(ln.from_bus),
            str(ln.to_bus),
        }:
            return k
    known = sorted({line_name(ln) for ln in lines})
    raise ConfigError("network.line_out", f"no line {name!r} (lines: {', '.join(known)})")


def _islanded_buses(n_buses: int, lines: tuple[LineData, ...]) -> list[int]:
    """Buses (1-based) not connected to bus 1 through ``lines``."""
    reached = {1}
    frontier = [1]
    while frontier:
        b = frontier.pop()
        for ln in lines:
            for a, c in ((ln.from_bus, ln.to_bus), (ln.to_bus, ln.from_bus)):
                if a == b and c not in reached:
                    reached.add(c)
                    frontier.append(c)
    return [b for b in range(1, n_buses + 1) if b not in reached]


def without_line(params: FiveMachineNetworkParams, name: str) -> FiveMachineNetworkParams:
    """``params`` with line ``name`` (one circuit of a double line) out of service.

    The switched circuit of the fault events stays the same line if it is still in
    service; if it is the one taken out, its parallel circuit (same buses) takes its place.

    Raises
    ------
    ConfigError
        ``network.line_out`` if there is no such line or its loss islands a bus (with the
        C.5 lines only a 3-6 circuit can go: every other line is radial).
    """
    k = line_index(name, params.lines)
    lines = params.lines[:k] + params.lines[k + 1 :]
    cut = _islanded_buses(params.n_buses, lines)
    if cut:
        raise ConfigError(
            "network.line_out",
            f"taking out {name} islands bus(es) {', '.join(map(str, cut))}; only a circuit of"
            " a double line can go out",
        )
    sw = params.switched_line
    if sw == k:
        gone = params.lines[k]
        sw = next(
            j
            for j, ln in enumerate(lines)
            if {ln.from_bus, ln.to_bus} == {gone.from_bus, gone.to_bus}
        )
    elif sw > k:
        sw -= 1
    return FiveMachineNetworkParams(lines, params.loads, params.n_buses, params.n_generators, sw)


def scaled_loads(params: FiveMachineNetworkParams, scale: float) -> FiveMachineNetworkParams:
    """``params`` with every load admittance times ``scale`` (``0 < scale``)."""
    if not (math.isfinite(scale) and scale > 0.0):
        raise ConfigError("network.load_scale", f"must be finite and > 0, got {scale}")
    loads = tuple((bus, y * scale) for bus, y in params.loads)
    return FiveMachineNetworkParams(
        params.lines, loads, params.n_buses, params.n_generators, params.switched_line
    )


def solve_generator_angles(
    params: FiveMachineNetworkParams,
    V_mag: tuple[float, ...],
    P_target: tuple[float, ...],
    tol: float = 1e-10,
    iterations: int = 30,
) -> PowerFlowSolution:
    """Power flow with every generator a PV bus and generator 1 the slack (angle 0).

    The loads are admittances, so the network reduces exactly to the generator buses
    (:func:`kron_reduce`); Newton's method on the angles of generators 2..N makes their
    active power ``P_target[1:]`` (pu) within ``tol``; ``P_target[0]`` is not used (the
    slack takes the losses and the rest of the load).

    Raises
    ------
    ConfigError
        ``operating_point.load_scale`` if Newton's method does not converge (no solution
        near the flat start: beyond the network's transfer limit).
    """
    ng = params.n_generators
    Y = kron_reduce(bus_admittance(params), ng)
    V = np.array(V_mag, dtype=float)
    target = np.array(P_target[1:], dtype=float)

    def mismatch(theta: FloatArray) -> FloatArray:
        Vg = V * np.exp(1j * np.concatenate([[0.0], theta]))
        S = Vg * np.conj(Y @ Vg)
        return np.asarray(S.real[1:] - target, dtype=float)

    theta = np.zeros(ng - 1)
    for _ in range(iterations):
        r = mismatch(theta)
        if float(np.max(np.abs(r))) < tol:
            break
        J = np.empty((ng - 1, ng - 1))
        for j in range(ng - 1):
            d = np.zeros(ng - 1)
            d[j] = 1e-7
            J[:, j] = (mismatch(theta + d) - mismatch(theta - d)) / 2e-7
        theta = theta - np.linalg.solve(J, r)
    r = mismatch(theta)
    if not (np.all(np.isfinite(r)) and float(np.max(np.abs(r))) < tol):
        raise ConfigError(
            "operating_point.load_scale",
            f"no power-flow solution: generation mismatch {float(np.max(np.abs(r))):.2e} pu"
            f" after {iterations} Newton iterations",
        )
    Vg = V * np.exp(1j * np.concatenate([[0.0], theta]))
    return solve_with_generator_voltages(params, Vg)

"""Fixed stabilisers tuned the way practitioners tune them: phase compensation and gain margin.

The method (Larsen and Swann, "Applying power system stabilizers", IEEE Trans. PAS-100,
1981; Kundur, *Power System Stability and Control*, §12.5; the P-Vr method of Gibbard,
Pourbeik and Vowles for a multi-machine system):

1. **GEP(s)**, the exciter-to-torque transfer: ΔT_e of the unit for a signal ΔV_s at its
   AVR summing junction, with every rotor's speed and angle held (the shafts locked:
   :func:`gep`). It is computed from the plant linearised at the tuning point (the
   linearisation that ``pss study modes`` uses), with the δ and ω rows and columns of every
   machine removed.
2. **Phase compensation.** A stabiliser whose transfer from speed to V_s is G(s) gives a
   torque ΔT_e = GEP(s)·G(s)·Δω; it is pure damping torque when ∠GEP(jω) + ∠G(jω) = 0. The
   lead-lag time constants are fitted so that ∠G(j2πf) = −∠GEP(j2πf) over the band
   (0.1-3 Hz on a single machine; 0.5-2.5 Hz on the five machines, whose large units' GEP has a
   field resonance near 0.3 Hz that no low-order block follows): minimax of the phase error
   at :data:`N_FREQ` log-spaced frequencies (Nelder-Mead from a grid of starts, scipy). G is
   the stabiliser's *equivalent speed* transfer: for a ΔP_e input (PSS1A on power, the power
   branch of a PSS2B) ΔP_e = −2Hs·Δω is used (the rotor equation with constant mechanical
   power), which is how a power or dual-input stabiliser is compensated in practice.
3. **Gain.** The closed loop (plant + stabiliser, both linearised) is scanned over the gain
   from small to large; the *instability gain* K_inst is where the stable range that the
   stabiliser opens ends (usually an exciter or field mode going unstable). The gain is
   ``gain_fraction`` (1/3, the convention) of K_inst, or the smaller gain at which the
   unit's local mode reaches ζ = :data:`ZETA_TARGET` (or, where its damping peaks below
   that, the gain of the peak; ``gain_rule`` says which set it).

Every number of the tuning is kept (:class:`Tuning`): the lead-lags, the gain, the GEP phase
it compensated and the compensation's phase at each frequency, the worst phase error, K_inst
and the mode that went unstable there, and the damping of the electromechanical modes at the
chosen gain.

Tolerances: the Jacobians are central differences with steps of 1e-6 (state) and 1e-6 pu
(V_s), about 1e-9 relative (:func:`sim_hil.models.small_signal.numerical_jacobian`); the
boundaries of the stable gain range are bisected to 0.1 % of the gain; an eigenvalue with
|λ| < :data:`ZERO_EIG` is the five-machine system's structural zero (a common rotation of
every rotor) and does not count for stability.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from firmware_py.errors import ConfigError
from sim_hil.blocks import FloatArray
from sim_hil.models.multimachine import MultiMachinePlant
from sim_hil.models.multimachine_modes import electromechanical_modes
from sim_hil.models.pss.pss1a import PSS1A, PSS1AParams
from sim_hil.models.pss.pss2b import PSS2B, PSS2BParams
from sim_hil.models.small_signal import modes as all_modes
from sim_hil.models.small_signal import numerical_jacobian
from sim_hil.models.smib import SmibPlant

__all__ = [
    "BAND_FIVE_MACHINE_HZ",
    "BAND_SMIB_HZ",
    "GAIN_FRACTION",
    "LinearPlant",
    "StabiliserSS",
    "Tuning",
    "closed_loop",
    "compensation_phase",
    "gep",
    "linearise",
    "stabiliser_ss",
    "tune",
]

BAND_SMIB_HZ = (0.1, 3.0)
BAND_FIVE_MACHINE_HZ = (0.5, 2.5)
N_FREQ = 40
GAIN_FRACTION = 1.0 / 3.0
ZERO_EIG = 1e-5
EM_BAND_HZ = (0.1, 5.0)
OMEGA0 = 2.0 * math.pi * 60.0
T_LAG_MIN = 0.01
"""Smallest lag time constant of a fitted lead-lag, s (what a practitioner would set; and
the five-machine plant's 10 ms RK4 step stays stable with it)."""
T_LEAD_MAX = 5.0
RATIO_MAX = 20.0
"""Largest lead/lag ratio of one stage (its high-frequency gain; 10-20 in practice: with 10
a two-stage PSS1A misses the single machine's GEP lag, 42° at 0.1 Hz to 95° at 3 Hz, by
12.7° at 3 Hz; with 20, by 5.6°)."""
ZETA_TARGET = 0.3
"""Damping ratio of the unit's local mode that sets the gain when 1/3 of the instability gain
would give more: the other half of the practitioner's gain rule. The linearised local mode's
damping keeps rising with the gain up to near K_inst (on the thesis single machine ζ = 0.9 at
1/8 K_inst), but that gain is 300-2000 pu/pu of equivalent speed: the output sits on its
limits after any disturbance and the light-load run was worse than no PSS (1.66 × its speed
IAE, measured with the 1/3 K_inst gain). ζ = 0.3 is the upper end of what utilities specify
for a local mode (0.1-0.3) and needs 20-35 pu/pu there, the middle of the 10-50 pu/pu that
manufacturers commission (Kundur's Example 12.4: 20 pu/pu, ζ ≈ 0.2). The gain is found by
bisection on the linearised closed loop to 0.1 %; the local mode is the electromechanical
mode in which the unit's rotor (δ and ω) participates most."""


# ---------------------------------------------------------------------------------- plant


@dataclass(frozen=True)
class LinearPlant:
    """A plant linearised at its present state with the units' V_s as inputs.

    ``x' = A x + B vs``, ``y_o = C[o] x + D[o] vs`` for the outputs ``o`` = ``omega`` (Δω,
    pu), ``pe`` (ΔP_e, pu), ``te`` (ΔT_e, pu); shapes ``A`` (m, m), ``B`` (m, n_units),
    ``C[o]`` (n_units, m), ``D[o]`` (n_units, n_units).
    """

    A: FloatArray
    B: FloatArray
    C: dict[str, FloatArray]
    D: dict[str, FloatArray]
    names: tuple[str, ...]
    units: tuple[str, ...]
    shaft: tuple[int, ...]
    """Indices of every machine's δ and ω states (held for GEP)."""
    H: tuple[float, ...]
    """Inertia constant per unit, s (on the base of its power signal)."""


def _linearise(
    x0: FloatArray,
    keep: list[int],
    f: Callable[[FloatArray, FloatArray], FloatArray],
    g: Callable[[FloatArray, FloatArray], dict[str, FloatArray]],
    n_units: int,
) -> tuple[FloatArray, FloatArray, dict[str, FloatArray], dict[str, FloatArray]]:
    z0 = x0[keep]
    zero = np.zeros(n_units)

    def full(z: FloatArray) -> FloatArray:
        out = x0.copy()
        out[keep] = z
        return out

    A = numerical_jacobian(lambda z: f(full(z), zero)[keep], z0)
    eps = 1e-6
    B = np.empty((len(keep), n_units))
    outs = ("omega", "pe", "te")
    C = {o: np.empty((n_units, len(keep))) for o in outs}
    D = {o: np.empty((n_units, n_units)) for o in outs}
    for k in range(n_units):
        v = np.zeros(n_units)
        v[k] = eps
        B[:, k] = (f(full(z0), v)[keep] - f(full(z0), -v)[keep]) / (2 * eps)
        gp, gm = g(full(z0), v), g(full(z0), -v)
        for o in outs:
            D[o][:, k] = (gp[o] - gm[o]) / (2 * eps)
    for j in range(len(keep)):
        h = 1e-6 * max(1.0, abs(float(z0[j])))
        zp, zm = z0.copy(), z0.copy()
        zp[j] += h
        zm[j] -= h
        gp, gm = g(full(zp), zero), g(full(zm), zero)
        for o in outs:
            C[o][:, j] = (gp[o] - gm[o]) / (2 * h)
    return A, B, C, D


def linearise(plant: SmibPlant | MultiMachinePlant) -> LinearPlant:
    """The plant (with whatever fixed stabilisers it holds) linearised at its present state."""
    if isinstance(plant, SmibPlant):
        return _linearise_smib(plant)
    return _linearise_mm(plant)


def _linearise_smib(plant: SmibPlant) -> LinearPlant:
    x0 = plant.x
    drop = set(plant.inactive_states)
    keep = [i for i, n in enumerate(plant.state_names) if n not in drop]

    def f(x: FloatArray, vs: FloatArray) -> FloatArray:
        return plant.derivative(x, float(vs[0]))

    def g(x: FloatArray, vs: FloatArray) -> dict[str, FloatArray]:
        saved = plant.vs_external
        plant.vs_external = float(vs[0])
        try:
            pe, _, te, *_ = plant._evaluate([float(v) for v in x])[1]
        finally:
            plant.vs_external = saved
        return {"omega": np.array([x[1]]), "pe": np.array([pe]), "te": np.array([te])}

    A, B, C, D = _linearise(x0, keep, f, g, 1)
    names = tuple(plant.state_names[i] for i in keep)
    shaft = tuple(i for i, n in enumerate(names) if n in ("delta", "omega"))
    return LinearPlant(A, B, C, D, names, ("G1",), shaft, (plant.params.machine.H,))


def _linearise_mm(plant: MultiMachinePlant) -> LinearPlant:
    x0 = plant.x
    n = plant.n
    drop = set(plant.inactive_states)
    keep = [i for i, nm in enumerate(plant.state_names) if nm not in drop]

    def f(x: FloatArray, vs: FloatArray) -> FloatArray:
        return plant.derivative(x, vs)

    def g(x: FloatArray, vs: FloatArray) -> dict[str, FloatArray]:
        saved = plant.vs_external
        plant.vs_external = np.asarray(vs, dtype=float)
        try:
            sig = plant.signals(x)
        finally:
            plant.vs_external = saved
        return {"omega": np.asarray(x[n : 2 * n]), "pe": sig["Pe"], "te": sig["Te"]}

    A, B, C, D = _linearise(x0, keep, f, g, n)
    names = tuple(plant.state_names[i] for i in keep)
    shaft = tuple(i for i, nm in enumerate(names) if nm.endswith((".delta", ".omega")))
    H = tuple(u.machine.H for u in plant.params.units)
    return LinearPlant(A, B, C, D, names, plant.names, shaft, H)


def gep(lin: LinearPlant, unit: str, freqs_hz: Sequence[float]) -> np.ndarray:
    """GEP(j2πf) of ``unit``: ΔT_e / ΔV_s with every shaft locked, one complex per frequency."""
    k = lin.units.index(unit)
    r = [i for i in range(lin.A.shape[0]) if i not in set(lin.shaft)]
    Ar = lin.A[np.ix_(r, r)]
    Br = lin.B[r, k]
    Cr = lin.C["te"][k, r]
    d = lin.D["te"][k, k]
    eye = np.eye(len(r))
    return np.array(
        [Cr @ np.linalg.solve(2j * math.pi * f * eye - Ar, Br) + d for f in freqs_hz],
        dtype=complex,
    )


# ----------------------------------------------------------------------------- stabiliser


@dataclass(frozen=True)
class StabiliserSS:
    """A fixed stabiliser linearised at rest: ``z' = Ap z + Bp y``, ``vs = Cp z + Dp y`` with
    ``y = [Δω (pu), ΔP_e (pu)]`` of its unit (its limits inactive)."""

    Ap: FloatArray
    Bp: FloatArray
    Cp: FloatArray
    Dp: FloatArray

    def response(self, freqs_hz: Sequence[float]) -> np.ndarray:
        """``vs/y`` at ``j2πf``: shape (len(freqs), 2), columns Δω and ΔP_e."""
        m = self.Ap.shape[0]
        out = np.empty((len(freqs_hz), 2), dtype=complex)
        for i, f in enumerate(freqs_hz):
            s = 2j * math.pi * f
            if m:
                out[i] = self.Cp @ np.linalg.solve(s * np.eye(m) - self.Ap, self.Bp) + self.Dp
            else:
                out[i] = self.Dp
        return out

    def equivalent_speed(self, freqs_hz: Sequence[float], H: float) -> np.ndarray:
        """The transfer Δω → vs with ΔP_e = −2Hs·Δω (constant mechanical power), per f."""
        r = self.response(freqs_hz)
        s = 2j * math.pi * np.asarray(freqs_hz)
        return np.asarray(r[:, 0] + r[:, 1] * (-2.0 * H * s), dtype=complex)


def stabiliser_ss(params: PSS1AParams | PSS2BParams, pss_input: str = "speed") -> StabiliserSS:
    """The stabiliser's small-signal state space (its active states only), by central
    differences of its own block equations (exact up to rounding: the blocks are linear
    inside their limits). ``pss_input`` (PSS1A only): ``speed`` (its V_SI is ω0·Δω, rad/s)
    or ``power`` (ΔP_e)."""
    if isinstance(params, PSS2BParams):
        b2 = PSS2B(params)
        names = b2.state_names
        inactive = set(b2.inactive_states())

        def ev(x: list[float], y: tuple[float, float]) -> tuple[float, list[float]]:
            return b2.evaluate(x, y[0], y[1])

    else:
        b1 = PSS1A(params)
        names = b1.state_names
        inactive = set(b1.inactive_states())
        scale = (OMEGA0, 0.0) if pss_input == "speed" else (0.0, 1.0)

        def ev(x: list[float], y: tuple[float, float]) -> tuple[float, list[float]]:
            vs, d = b1.evaluate(x, scale[0] * y[0] + scale[1] * y[1])
            return vs, list(d)

    keep = [i for i, n in enumerate(names) if n not in inactive]
    m = len(keep)
    nx = len(names)
    eps = 1e-7
    Ap, Bp = np.zeros((m, m)), np.zeros((m, 2))
    Cp, Dp = np.zeros(m), np.zeros(2)
    for jj, j in enumerate(keep):
        xp, xm = [0.0] * nx, [0.0] * nx
        xp[j], xm[j] = eps, -eps
        (vp, dp), (vm, dm) = ev(xp, (0.0, 0.0)), ev(xm, (0.0, 0.0))
        Ap[:, jj] = [(dp[i] - dm[i]) / (2 * eps) for i in keep]
        Cp[jj] = (vp - vm) / (2 * eps)
    for c in range(2):
        u = [0.0, 0.0]
        u[c] = eps
        (vp, dp), (vm, dm) = ev([0.0] * nx, (u[0], u[1])), ev([0.0] * nx, (-u[0], -u[1]))
        Bp[:, c] = [(dp[i] - dm[i]) / (2 * eps) for i in keep]
        Dp[c] = (vp - vm) / (2 * eps)
    return StabiliserSS(Ap, Bp, Cp.reshape(1, m), Dp.reshape(1, 2))


def closed_loop(lin: LinearPlant, stabilisers: dict[str, StabiliserSS]) -> FloatArray:
    """The state matrix of the plant with ``stabilisers`` (unit → state space) closed around
    it (V_s of each unit = its stabiliser's output, feed-through included)."""
    units = [u for u in lin.units if u in stabilisers]
    if not units:
        return lin.A
    idx = [lin.units.index(u) for u in units]
    nu, m = len(units), lin.A.shape[0]
    # y (2 per unit: Δω, ΔP_e) = Cy x + Dy vs (vs of the stabilised units)
    Cy = np.zeros((2 * nu, m))
    Dy = np.zeros((2 * nu, nu))
    for a, k in enumerate(idx):
        Cy[2 * a] = lin.C["omega"][k]
        Cy[2 * a + 1] = lin.C["pe"][k]
        Dy[2 * a] = lin.D["omega"][k, idx]
        Dy[2 * a + 1] = lin.D["pe"][k, idx]
    sizes = [stabilisers[u].Ap.shape[0] for u in units]
    mz = sum(sizes)
    Ap = np.zeros((mz, mz))
    Bp = np.zeros((mz, 2 * nu))
    Cp = np.zeros((nu, mz))
    Dp = np.zeros((nu, 2 * nu))
    o = 0
    for a, u in enumerate(units):
        ss, w = stabilisers[u], sizes[a]
        Ap[o : o + w, o : o + w] = ss.Ap
        Bp[o : o + w, 2 * a : 2 * a + 2] = ss.Bp
        Cp[a, o : o + w] = ss.Cp[0]
        Dp[a, 2 * a : 2 * a + 2] = ss.Dp[0]
        o += w
    E = np.linalg.inv(np.eye(nu) - Dp @ Dy)
    Kx = E @ Dp @ Cy  # vs = Kx x + Kz z
    Kz = E @ Cp
    B = lin.B[:, idx]
    top = np.hstack([lin.A + B @ Kx, B @ Kz])
    bottom = np.hstack([Bp @ (Cy + Dy @ Kx), Ap + Bp @ Dy @ Kz])
    return np.asarray(np.vstack([top, bottom]), dtype=float)


def _rightmost(A: FloatArray) -> complex | None:
    """The eigenvalue of ``A`` with the largest real part, structural zeros left out."""
    lam = np.linalg.eigvals(A)
    lam = lam[np.abs(lam) > ZERO_EIG]
    return complex(lam[np.argmax(lam.real)]) if lam.size else None


def _max_real(A: FloatArray) -> float:
    top = _rightmost(A)
    return top.real if top is not None else -math.inf


# ------------------------------------------------------------------------------- tuning


@dataclass
class Tuning:
    """One unit's fixed stabiliser, tuned (module docstring); JSON-able by :meth:`as_json`."""

    kind: str
    """``pss1a`` or ``pss2b``."""
    unit: str
    pss_input: str
    """PSS1A: ``speed`` or ``power``; PSS2B: ``dual``."""
    tuned_at: str
    """The operating point (a scenario name or description)."""
    params: PSS1AParams | PSS2BParams
    band_hz: tuple[float, float]
    freqs_hz: list[float] = field(default_factory=list)
    gep_phase_deg: list[float] = field(default_factory=list)
    compensation_deg: list[float] = field(default_factory=list)
    """∠ of the stabiliser's equivalent speed transfer (gain excluded) at each frequency."""
    max_phase_error_deg: float = math.nan
    gain: float = math.nan
    """The chosen gain in the block's own unit (PSS1A K_S: pu per rad/s on speed, pu per pu
    on power; PSS2B K_S1: pu per pu speed)."""
    gain_pu_per_pu: float = math.nan
    """The equivalent speed gain at the local mode, pu V_s per pu speed."""
    instability_gain: float = math.nan
    instability_mode_hz: float = math.nan
    stable_from_gain: float = 0.0
    gain_fraction: float = GAIN_FRACTION
    gain_rule: str = "fraction"
    """``fraction`` (``gain_fraction`` × K_inst), ``damping`` (the local mode's ζ reaches
    :data:`ZETA_TARGET` at a smaller gain), ``max-damping`` (the local mode's ζ peaks below
    the target, at a smaller gain: that gain, on the scan's 41 log-spaced gains) or
    ``stable-range`` (the rule's gain is below the stable range: its geometric mean) or
    ``least-unstable`` (no gain makes the closed loop stable: the gain of the least
    unstable one, on the scan's grid; ``note`` says which mode)."""
    local_mode: dict[str, float] = field(default_factory=dict)
    """The unit's local mode with the chosen gain (``freq_hz``, ``damping_ratio``)."""
    modes_before: list[dict[str, float]] = field(default_factory=list)
    modes_after: list[dict[str, float]] = field(default_factory=list)
    note: str = ""

    def as_json(self) -> dict[str, Any]:
        """Every field; ``params`` with its ``type``; non-finite numbers as None."""
        out = asdict(self)
        out["params"] = {"type": self.kind, **asdict(self.params)}
        clean: dict[str, Any] = _finite(out)
        return clean

    def summary(self) -> str:
        """One line: what was tuned, and how."""
        p = self.params
        if isinstance(p, PSS2BParams):
            ll = (
                f"T1/T2 {p.T1:.3f}/{p.T2:.3f}, T3/T4 {p.T3:.3f}/{p.T4:.3f},"
                f" T10/T11 {p.T10:.3f}/{p.T11:.3f}"
            )
            k = f"KS1 {p.KS1:.3g}"
        else:
            ll = f"T1/T2 {p.T1:.3f}/{p.T2:.3f}, T3/T4 {p.T3:.3f}/{p.T4:.3f}"
            k = f"KS {p.KS:.4g}"
        local = min(self.modes_after, key=lambda m: m["damping_ratio"], default=None)
        z = (
            f", least-damped EM mode {local['freq_hz']:.2f} Hz ζ {local['damping_ratio']:.3f}"
            if local
            else ""
        )
        inst = (
            f"K_inst {self.instability_gain:.4g} ({self.instability_mode_hz:.2f} Hz mode)"
            if math.isfinite(self.instability_gain)
            else "no instability in the scanned range"
        )
        rule = {
            "fraction": f" = {self.gain_fraction:.2g} × {inst}",
            "damping": (
                f" (local mode ζ = {ZETA_TARGET:g}, {self.gain_pu_per_pu:.3g} pu/pu; {inst})"
            ),
            "least-unstable": f" (no stable gain: the least unstable loop; {self.note})",
            "max-damping": (
                f" (the local mode's most damping, {self.gain_pu_per_pu:.3g} pu/pu; {inst})"
            ),
            "stable-range": f" (the stable range's geometric mean; {inst})",
        }[self.gain_rule]
        return (
            f"{self.kind} on {self.unit} ({self.pss_input}), tuned at {self.tuned_at}: {k}"
            f"{rule}; {ll}; phase error ≤ "
            f"{self.max_phase_error_deg:.1f}° over {self.band_hz[0]:g}-{self.band_hz[1]:g} Hz{z}"
        )


def _finite(v: Any) -> Any:
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {k: _finite(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_finite(x) for x in v]
    return v


def _wrap(deg: np.ndarray) -> np.ndarray:
    return np.asarray((deg + 180.0) % 360.0 - 180.0)


def compensation_phase(
    params: PSS1AParams | PSS2BParams, pss_input: str, H: float, freqs_hz: Sequence[float]
) -> np.ndarray:
    """∠ (degrees) of the stabiliser's equivalent speed transfer at each frequency, for a
    positive damping gain (the sign of a power input's gain folded in)."""
    ss = stabiliser_ss(params, pss_input)
    g = ss.equivalent_speed(freqs_hz, H)
    return np.asarray(_wrap(np.degrees(np.angle(g))))


def _with_lead_lags(
    base: PSS1AParams | PSS2BParams, stages: Sequence[tuple[float, float]], gain: float
) -> PSS1AParams | PSS2BParams:
    if isinstance(base, PSS2BParams):
        (t1, t2), (t3, t4), (t10, t11) = stages
        return replace(base, KS1=gain, T1=t1, T2=t2, T3=t3, T4=t4, T10=t10, T11=t11)
    (t1, t2), (t3, t4) = stages
    return replace(base, KS=gain, T1=t1, T2=t2, T3=t3, T4=t4)


def _fit_lead_lags(
    base: PSS1AParams | PSS2BParams,
    pss_input: str,
    H: float,
    freqs: np.ndarray,
    target_deg: np.ndarray,
    sign: float,
) -> tuple[list[tuple[float, float]], float]:
    """Lead-lag stages minimising the worst |∠G_eq + ∠GEP| over ``freqs``."""
    from scipy.optimize import minimize

    n_stages = 3 if isinstance(base, PSS2BParams) else 2
    # the rest of the block (washouts, T6, ramp filter, the power branch) with unity stages
    rest = compensation_phase(
        _with_lead_lags(base, [(0.0, 0.0)] * n_stages, sign), pss_input, H, list(freqs)
    )
    w = 2 * math.pi * freqs

    def unpack(v: np.ndarray) -> list[tuple[float, float]]:
        out = []
        for k in range(n_stages):
            # clipped in the log domain: the optimiser may wander to |v| where exp overflows
            t_lag = math.exp(float(np.clip(v[2 * k], math.log(T_LAG_MIN), math.log(2.0))))
            ratio = math.exp(
                float(np.clip(v[2 * k + 1], -math.log(RATIO_MAX), math.log(RATIO_MAX)))
            )
            out.append((min(T_LEAD_MAX, t_lag * ratio), t_lag))
        return out

    def err(v: np.ndarray) -> np.ndarray:
        ph = rest.copy()
        for t_lead, t_lag in unpack(v):
            ph = ph + np.degrees(np.arctan(w * t_lead) - np.arctan(w * t_lag))
        return np.asarray(_wrap(ph - target_deg))

    def cost(v: np.ndarray) -> float:
        e = err(v)
        return float(np.mean(np.abs(e) ** 8) ** (1 / 8))

    best: tuple[float, np.ndarray] | None = None
    for t_lag in (0.02, 0.05, 0.15, 0.4):
        for ratio in (0.5, 2.0, 5.0, 12.0):
            v0 = np.array([math.log(t_lag), math.log(ratio)] * n_stages)
            r = minimize(
                cost,
                v0,
                method="Nelder-Mead",
                options={"maxiter": 4000, "xatol": 1e-5, "fatol": 1e-6},
            )
            if best is None or r.fun < best[0]:
                best = (float(r.fun), r.x)
    assert best is not None
    stages = unpack(best[1])
    return stages, float(np.max(np.abs(err(best[1]))))


def _em_modes(lin: LinearPlant, A: FloatArray) -> list[dict[str, float]]:
    """Electromechanical modes of a closed-loop matrix whose first states are the plant's."""
    m = A.shape[0]
    names = list(lin.names) + [f"pss{i}" for i in range(m - len(lin.names))]
    if len(lin.units) == 1:
        out = []
        for md in all_modes(A, names):
            rotor = md.participation.get("delta", 0.0) + md.participation.get("omega", 0.0)
            if EM_BAND_HZ[0] <= md.freq_hz <= EM_BAND_HZ[1] and rotor >= 0.2:
                out.append({"freq_hz": md.freq_hz, "damping_ratio": md.damping_ratio})
        return out
    return [
        {"freq_hz": md.freq_hz, "damping_ratio": md.damping_ratio}
        for md in electromechanical_modes(A, names, lin.units)
    ]


def _local_mode(lin: LinearPlant, A: FloatArray, unit: str) -> dict[str, float] | None:
    """The electromechanical mode (0.1-5 Hz) of the closed-loop matrix ``A`` in which
    ``unit``'s rotor (δ and ω) participates most; None if no such mode oscillates."""
    m = A.shape[0]
    names = list(lin.names) + [f"pss{i}" for i in range(m - len(lin.names))]
    pre = "" if len(lin.units) == 1 else f"{unit}."
    best: tuple[float, dict[str, float]] | None = None
    for md in all_modes(A, names):
        if EM_BAND_HZ[0] <= md.freq_hz <= EM_BAND_HZ[1]:
            p = md.participation.get(pre + "delta", 0.0) + md.participation.get(pre + "omega", 0.0)
            if best is None or p > best[0]:
                best = (p, {"freq_hz": md.freq_hz, "damping_ratio": md.damping_ratio})
    return best[1] if best else None


def tune(
    lin: LinearPlant,
    unit: str,
    base: PSS1AParams | PSS2BParams,
    pss_input: str,
    tuned_at: str,
    band_hz: tuple[float, float],
    gain_fraction: float = GAIN_FRACTION,
    others: dict[str, StabiliserSS] | None = None,
) -> Tuning:
    """Tune ``base``'s lead-lags and gain for ``unit`` of the linearised plant ``lin``.

    ``pss_input``: ``speed`` or ``power`` for a PSS1A (``dual`` for a PSS2B); ``others``:
    stabilisers of other units already in place (closed around the plant for the gain scan).
    When no gain makes the closed loop stable the result's ``gain_rule`` is
    ``least-unstable``.
    """
    if not 0.0 < gain_fraction < 1.0:
        raise ConfigError("tuning.gain_fraction", f"must be in (0, 1), got {gain_fraction}")
    k = lin.units.index(unit)
    H = lin.H[k]
    kind = "pss2b" if isinstance(base, PSS2BParams) else "pss1a"
    sign = -1.0 if (kind == "pss1a" and pss_input == "power") else 1.0
    freqs = np.geomspace(band_hz[0], band_hz[1], N_FREQ)
    g = gep(lin, unit, list(freqs))
    gep_deg = np.degrees(np.angle(g))
    stages, _ = _fit_lead_lags(base, pss_input, H, freqs, -gep_deg, sign)
    shaped = _with_lead_lags(base, stages, sign)
    comp = compensation_phase(shaped, pss_input, H, list(freqs))
    others = dict(others or {})

    def loop(gain: float) -> FloatArray:  # the closed loop with this unit's gain
        ss = stabiliser_ss(_with_lead_lags(base, stages, sign * gain), pss_input)
        return closed_loop(lin, {**others, unit: ss})

    def max_real(gain: float) -> float:
        return _max_real(loop(gain))

    def local_zeta(gain: float) -> float:
        lm = _local_mode(lin, loop(gain), unit)
        return lm["damping_ratio"] if lm else math.inf

    grid = np.geomspace(1e-3, 1e3, 61) * _gain_scale(kind, pss_input)
    stable = [max_real(float(kg)) < 0.0 for kg in grid]
    if any(stable):
        chosen, rule, note, k_stable, k_inst, inst_hz = _rule_gain(
            grid, stable, max_real, local_zeta, loop, gain_fraction
        )
    else:
        # no gain of the grid makes the closed loop stable (a mode this unit cannot reach,
        # e.g. one the other units' stabilisers destabilise): the least unstable one's gain
        chosen = float(grid[int(np.argmin([max_real(float(kg)) for kg in grid]))])
        rule, note = "least-unstable", ""
        k_stable = k_inst = inst_hz = math.nan
    A0 = closed_loop(lin, others) if others else lin.A
    params = _with_lead_lags(base, stages, sign * chosen)
    A1 = closed_loop(lin, {**others, unit: stabiliser_ss(params, pss_input)})
    if rule == "least-unstable":
        top = _rightmost(A1)
        assert top is not None  # an unstable loop has an eigenvalue
        note = (
            f"no gain in [{grid[0]:.3g}, {grid[-1]:.3g}] makes the linearised closed loop"
            f" stable: at best its largest real part is {top.real:.4g} 1/s, a"
            f" {abs(top.imag) / (2 * math.pi):.2f} Hz mode; the gain of that least unstable"
            " loop"
        )
    local = _local_mode(lin, A1, unit) or {}
    geq = stabiliser_ss(params, pss_input).equivalent_speed([local.get("freq_hz", 1.0)], H)[0]
    return Tuning(
        kind=kind,
        unit=unit,
        pss_input="dual" if kind == "pss2b" else pss_input,
        tuned_at=tuned_at,
        params=params,
        band_hz=band_hz,
        freqs_hz=[float(f) for f in freqs],
        gep_phase_deg=[float(v) for v in gep_deg],
        compensation_deg=[float(v) for v in comp],
        max_phase_error_deg=float(np.max(np.abs(_wrap(comp + gep_deg)))),
        gain=sign * chosen,
        gain_pu_per_pu=float(abs(geq)),
        instability_gain=sign * k_inst,
        instability_mode_hz=inst_hz,
        stable_from_gain=sign * k_stable,
        gain_fraction=gain_fraction,
        gain_rule=rule,
        local_mode=local,
        modes_before=_em_modes(lin, A0),
        modes_after=_em_modes(lin, A1),
        note=note,
    )


def _rule_gain(
    grid: np.ndarray,
    stable: list[bool],
    max_real: Callable[[float], float],
    local_zeta: Callable[[float], float],
    loop: Callable[[float], FloatArray],
    gain_fraction: float,
) -> tuple[float, str, str, float, float, float]:
    """The gain rule of the module docstring on a scan where some gain is stable:
    (gain, rule, note, gain where the loop becomes stable, instability gain K_inst, the
    frequency of the mode that goes unstable there)."""
    i0 = stable.index(True)
    lo = float(grid[i0 - 1]) if i0 > 0 else 0.0
    k_stable = float(grid[i0]) if i0 == 0 else _bisect(max_real, lo, float(grid[i0]), rising=False)
    i1 = next((i for i in range(i0, len(grid)) if not stable[i]), None)
    note = ""
    rule = "fraction"
    if i1 is None:
        k_inst = math.inf
        chosen = float(grid[-1]) * gain_fraction
        note = f"stable up to the largest gain scanned ({grid[-1]:.3g})"
        inst_hz = math.nan
    else:
        k_inst = _bisect(max_real, float(grid[i1 - 1]), float(grid[i1]), rising=True)
        chosen = k_inst * gain_fraction
        top = _rightmost(loop(k_inst * 1.001))
        inst_hz = abs(top.imag) / (2 * math.pi) if top is not None else math.nan

    # from small gains up, the first gain where the local mode reaches the target (scanned,
    # then bisected: at gains near K_inst the unit's largest participation can move to an
    # exciter mode, so the mode is followed up from below, not judged at the top)
    scan = np.geomspace(max(k_stable * 1.001, chosen * 1e-4), chosen, 41)
    prev = float(scan[0])
    best = (local_zeta(prev), prev)
    if best[0] < ZETA_TARGET:
        for kg in scan[1:]:
            z = local_zeta(float(kg))
            if z >= ZETA_TARGET:
                chosen = _bisect(
                    lambda g_: local_zeta(g_) - ZETA_TARGET, prev, float(kg), rising=True
                )
                rule = "damping"
                break
            best = max(best, (z, float(kg)))
            prev = float(kg)
        else:
            if best[1] < chosen:  # the local mode's damping peaks below the target
                chosen, rule = best[1], "max-damping"
    if chosen <= k_stable:
        chosen = math.sqrt(k_stable * min(k_inst, 10.0 * k_stable))
        rule = "stable-range"
        note = (
            f"the rule's gain is below the gain that stabilises the plant ({k_stable:.3g}):"
            " the geometric mean of the stable range instead"
        )
    return chosen, rule, note, k_stable, k_inst, inst_hz


def _gain_scale(kind: str, pss_input: str) -> float:
    """A gain of the order a practitioner starts from, in the block's unit."""
    if kind == "pss2b":
        return 10.0  # pu/pu speed
    return 10.0 / OMEGA0 if pss_input == "speed" else 0.3


def _bisect(f: Callable[[float], float], lo: float, hi: float, rising: bool) -> float:
    """The gain in (lo, hi] where ``f`` (the closed loop's largest real part) crosses 0:
    upward when ``rising`` (stable at lo, unstable at hi), else downward; to 0.1 %."""
    for _ in range(60):
        if hi - lo <= 1e-3 * hi:
            break
        mid = math.sqrt(lo * hi) if lo > 0.0 else 0.5 * hi
        unstable = f(mid) >= 0.0
        if unstable == rising:
            hi = mid
        else:
            lo = mid
    return hi if not rising else lo

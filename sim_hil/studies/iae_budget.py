"""What a 50 % cut of the single-machine Δω IAE would take (issue 3's acceptance).

Run it (about 4 s; prints the table of docs/studies.md)::

    .venv/bin/python -m sim_hil.studies.iae_budget [SCENARIO ...] [--json PATH] [--commission S]

For each single-machine scenario (default: the five named ``smib-*``) it runs no PSS, the
CPSS and the APSS with the defaults of ``pss study run`` and reports, from the 20 Hz Δω
samples (pu) on which ``iae_domega`` is computed:

First-swing share
    IAE over the first swing of each disturbance, from its first event to half a period of
    the electromechanical mode after its last event, ``[t_first, t_last + 1/(2 f))`` (f: the
    frequency fitted to the no-PSS run in that window), summed over the disturbances, as a
    share of the run's IAE. A stabiliser can do little in it: the APSS sees a torque step at
    the next 50 ms sample at the earliest and holds its output for a period, and any
    stabiliser acts on the rotor only through the exciter and the field flux. The first-swing
    IAE of the CPSS and APSS runs against the no-PSS run's shows how much they did. If a
    stabiliser left the first swing as it is, ``1 − share`` bounds its IAE cut.

ζ needed for −50 %
    The no-PSS run's electromechanical mode in each window, as fitted by
    :mod:`.smib_modal` (one damped sinusoid ``m(t) = Re(c e^{λ (t − t_d)})``, extrapolated
    back to the disturbance's last event ``t_d``; ω_n = |λ|, ζ₀ = −Re λ/|λ|), is taken as
    an ideal second-order response ``m'' + 2ζω_n m' + ω_n² m = 0`` with its initial swing
    ``(m(t_d), m'(t_d))`` and its ω_n, and re-damped with another ζ:

    * ``zeta_50_mode``: the ζ that halves the IAE of the ideal response alone (for a torque
      step, ``m(t_d) = 0``, continuous time, IAE ∝ coth(πζ / (2√(1 − ζ²))) / ω_n², so
      ζ₀ = 0.19 needs ζ = 0.40, and ζ = 1 gives −70 %; an initial displacement, as after
      the fault, leaves less to gain: ∫|m| grows again with ζ beyond about 0.7);
    * ``zeta_50_run``: the ζ that halves the IAE of the whole no-PSS run with its mode
      replaced by the re-damped one (counterfactual ``Δω − m_ζ₀ + m_ζ``: the rest of the
      record, slow drifts and the fault-on interval, is left as it is); ``None`` when no
      ζ ≤ :data:`ZETA_MAX` gets there;
    * ``best_cut_damping``: the largest IAE cut of that counterfactual over ζ₀ ≤ ζ ≤
      :data:`ZETA_MAX`, the damping acting from ``t_d``;
    * ``best_cut_after_first_swing``: the same when the new damping takes effect only half
      a period after ``t_d`` (ζ₀ before): what a stabiliser that leaves the first swing as
      it is could do at best by damping the mode;
    * ``cut_at_fitted_zeta``: the counterfactual's IAE change with each window's mode at
      the ζ fitted to the CPSS or APSS run in that window, next to their actual IAE change:
      how much of the actual change the fitted damping explains.

    ω_n is held at the no-PSS value: the IAE of a fixed initial swing scales with 1/ω_n²
    (a stabiliser that raises the frequency, as the APSS does, gains from that too, which
    ``cut_at_fitted_zeta`` leaves out). ζ is searched up to 1 only: beyond critical damping
    the mode is no longer an oscillation to damp, and the counterfactual with a fixed
    extrapolated initial displacement stops being a meaningful model of a stabilised run.

Per run also ``vt_change`` (V_t at each window's end minus V_t before the disturbance,
pu) and ``vs_mean_late`` (mean Vs over the window's second half, pu): a stabiliser that
holds a standing output against a voltage-reference step takes IAE out of the slow
rotor-angle drift that follows it, not out of the mode.

Tolerances: the ideal responses are evaluated in closed form at the samples; ζ is found by
bisection to 1e-4; the fit's own tolerance is that of :mod:`.smib_modal`. The numbers are
those of the scenarios, controller and thresholds as they are (nothing is tuned here).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sim_hil.scenarios import NAMED, Scenario, resolve
from sim_hil.studies.modal_fit import FREQ_TOL, fit_modes, matrix_pencil, pencil_cap
from sim_hil.studies.runner import FloatArray, RunResult, run_smib
from sim_hil.studies.runner_mm import disturbance_groups, fit_windows
from sim_hil.studies.smib_modal import CHANNEL, SmibRunResult

SMIB_SCENARIOS = tuple(n for n, s in NAMED.items() if s.system == "smib")
ZETA_MAX = 1.0
"""Largest damping ratio searched: critical damping (module docstring)."""
ZETA_TOL = 1e-4
"""Bisection tolerance on ζ."""
TARGET = 0.5
"""The acceptance's IAE ratio against no PSS (−50 %)."""
PSS = ("none", "cpss", "apss")


def second_order(t: FloatArray, x0: float, v0: float, omega_n: float, zeta: float) -> FloatArray:
    """Free response of ``x'' + 2ζω_n x' + ω_n² x = 0`` from ``x(0) = x0``, ``x'(0) = v0``.

    ``t`` in s (≥ 0), ``omega_n`` in rad/s, ``zeta`` ≥ 0; closed form (under-, critically
    or over-damped); returns ``x(t)`` in the unit of ``x0``.
    """
    if abs(zeta - 1.0) < 1e-9:
        return np.asarray((x0 + (v0 + omega_n * x0) * t) * np.exp(-omega_n * t), np.float64)
    root = np.sqrt(complex(zeta * zeta - 1.0))
    s1 = omega_n * (-zeta + root)
    s2 = omega_n * (-zeta - root)
    a = (v0 - s2 * x0) / (s1 - s2)
    b = x0 - a
    return np.asarray((a * np.exp(s1 * t) + b * np.exp(s2 * t)).real, np.float64)


def delayed_second_order(
    t: FloatArray, x0: float, v0: float, omega_n: float, zeta0: float, zeta: float, t1: float
) -> FloatArray:
    """As :func:`second_order` with ``zeta0`` up to ``t1`` (s) and ``zeta`` after it."""
    x = second_order(t, x0, v0, omega_n, zeta0)
    late = t >= t1
    if np.any(late):
        eps = 1e-6
        p = second_order(np.array([t1 - eps, t1, t1 + eps]), x0, v0, omega_n, zeta0)
        x[late] = second_order(
            t[late] - t1, float(p[1]), float((p[2] - p[0]) / (2 * eps)), omega_n, zeta
        )
    return x


@dataclass(frozen=True)
class WindowMode:
    """The no-PSS electromechanical mode of one disturbance, as an ideal second order.

    Times in s, ``omega_n`` in rad/s, ``x0`` (pu) and ``v0`` (pu/s): the mode's initial
    swing at ``t_d``, the disturbance's last event; ``t_first`` its first event; the mode
    acts on ``[t_d, t_end)``.
    """

    t_first: float
    t_d: float
    t_end: float
    omega_n: float
    zeta0: float
    freq_hz: float
    x0: float
    v0: float

    @property
    def half_period_s(self) -> float:
        """Half a period of the damped oscillation, s."""
        return 0.5 / self.freq_hz


def _disturbances(scenario: Scenario) -> list[tuple[float, float]]:
    """(first event, last event) of each disturbance (events < 0.2 s apart are one)."""
    return [(g[0], g[-1]) for g in disturbance_groups(scenario)]


def no_pss_modes(run: SmibRunResult, scenario: Scenario) -> list[WindowMode]:
    """The fitted electromechanical mode of each window of a no-PSS run (module docstring).

    Raises
    ------
    ValueError
        If a window shows no pole near the linearised mode.
    """
    (ref,) = run.references
    out = []
    dist = _disturbances(scenario)
    for (t_first, t_d), win in zip(dist, fit_windows(scenario, float(run.t[-1])), strict=False):
        fit = fit_modes(run.t, run.domega[:, None], [CHANNEL], win)
        f_ref = ref.ref.freq_hz
        idx = [i for i, p in enumerate(fit.poles) if abs(p.freq_hz - f_ref) <= FREQ_TOL * f_ref]
        if not idx:
            raise ValueError(f"{scenario.name}: no pole near {f_ref:.3f} Hz in window {win}")
        pf = matrix_pencil(fit.contribution(idx), order=2, max_l=pencil_cap(fit.dt))
        k = int(np.argmax(pf.z.imag))
        lam = complex(np.log(pf.z[k])) / fit.dt
        c = 2.0 * complex(pf.residues[k, 0]) * complex(np.exp(-lam * (fit.window_s[0] - t_d)))
        out.append(
            WindowMode(
                t_first,
                t_d,
                win[1],
                abs(lam),
                -lam.real / abs(lam),
                lam.imag / (2 * math.pi),
                c.real,
                (lam * c).real,
            )
        )
    return out


def _iae(x: FloatArray, h: float) -> float:
    return float(np.sum(np.abs(x)) * h)


def mode_iae(wm: WindowMode, zeta: float, h: float) -> float:
    """IAE (pu·s) of the ideal response of ``wm`` re-damped to ``zeta``, sampled at ``h``."""
    t = np.arange(0.0, wm.t_end - wm.t_d, h)
    return _iae(second_order(t, wm.x0, wm.v0, wm.omega_n, zeta), h)


def counterfactual(
    run: RunResult,
    modes: Sequence[WindowMode],
    zetas: Sequence[float | None],
    delayed: bool = False,
) -> FloatArray:
    """The no-PSS Δω (pu) with the mode of window ``k`` re-damped to ``zetas[k]`` (``None``:
    left as it is), from ``t_d``, or from half a period after it if ``delayed``."""
    y = run.domega.copy()
    for wm, zeta in zip(modes, zetas, strict=True):
        if zeta is None:
            continue
        sel = (run.t >= wm.t_d - 1e-9) & (run.t < wm.t_end - 1e-9)
        tau = run.t[sel] - wm.t_d
        old = second_order(tau, wm.x0, wm.v0, wm.omega_n, wm.zeta0)
        if delayed:
            new = delayed_second_order(
                tau, wm.x0, wm.v0, wm.omega_n, wm.zeta0, zeta, wm.half_period_s
            )
        else:
            new = second_order(tau, wm.x0, wm.v0, wm.omega_n, zeta)
        y[sel] += new - old
    return y


def _solve_zeta(ratio_of: Callable[[float], float], lo: float) -> float | None:
    """Smallest ζ in [lo, ZETA_MAX] with ``ratio_of(ζ) ≤ TARGET`` (first crossing on a
    100-point grid, then bisection to :data:`ZETA_TOL`); None if there is none."""
    grid = np.linspace(lo, ZETA_MAX, 100)
    for k, z in enumerate(grid):
        if ratio_of(float(z)) <= TARGET:
            if k == 0:
                return float(z)
            a, b = float(grid[k - 1]), float(z)
            while b - a > ZETA_TOL:
                m = 0.5 * (a + b)
                a, b = (a, m) if ratio_of(m) <= TARGET else (m, b)
            return b
    return None


def first_swing_iae(run: RunResult, modes: Sequence[WindowMode]) -> float:
    """IAE (pu·s) over ``[t_first, t_d + half period)`` of each disturbance, summed."""
    h = float(run.t[1] - run.t[0])
    total = 0.0
    for wm in modes:
        sel = (run.t >= wm.t_first - 1e-9) & (run.t < wm.t_d + wm.half_period_s - 1e-9)
        total += _iae(run.domega[sel], h)
    return total


def fitted_zetas(run: SmibRunResult) -> list[float | None]:
    """ζ of the electromechanical mode fitted in each window of ``run`` (None: not seen)."""
    out: list[float | None] = []
    for w in run.modal:
        fm = next(iter(w.matched.values()))
        out.append(None if fm is None else fm.damping_ratio)
    return out


def _voltage(run: RunResult, modes: Sequence[WindowMode]) -> dict[str, list[float]]:
    """Per disturbance: V_t at its window's end minus V_t before it (pu), and the mean Vs
    over the window's second half (pu): a stabiliser's standing output, and how much of a
    commanded voltage change it lets through."""
    dv, vs = [], []
    for wm in modes:
        before = int(np.searchsorted(run.t, wm.t_first - 1e-9)) - 1
        end = int(np.searchsorted(run.t, wm.t_end - 1e-9)) - 1
        late = (run.t >= 0.5 * (wm.t_d + wm.t_end)) & (run.t < wm.t_end - 1e-9)
        dv.append(float(run.vt[end] - run.vt[max(before, 0)]))
        vs.append(float(np.mean(run.vs[late])))
    return {"vt_change": dv, "vs_mean_late": vs}


def budget(scenario: Scenario, runs: dict[str, SmibRunResult]) -> dict[str, Any]:
    """The IAE budget of one scenario from its ``none``, ``cpss`` and ``apss`` runs
    (module docstring; ratios are relative changes, −0.5 is the acceptance's −50 %)."""
    none = runs["none"]
    h = float(none.t[1] - none.t[0])
    modes = no_pss_modes(none, scenario)
    iae0 = none.metrics["iae_domega"]
    mode_iae0 = sum(mode_iae(wm, wm.zeta0, h) for wm in modes)

    def run_ratio(z: float, delayed: bool = False) -> float:
        return _iae(counterfactual(none, modes, [z] * len(modes), delayed), h) / iae0

    def mode_ratio(z: float) -> float:
        return sum(mode_iae(wm, z, h) for wm in modes) / mode_iae0

    zeta0 = min(wm.zeta0 for wm in modes)
    grid = [float(z) for z in np.linspace(zeta0, ZETA_MAX, 100)]
    (ref,) = none.references
    out: dict[str, Any] = {
        "scenario": scenario.name,
        "freq_hz_linear": ref.ref.freq_hz,
        "damping_ratio_linear": ref.damping_ratio,
        "no_pss_mode": [
            {
                "t_d": wm.t_d,
                "freq_hz": wm.freq_hz,
                "damping_ratio": wm.zeta0,
                "x0": wm.x0,
                "v0": wm.v0,
            }
            for wm in modes
        ],
        "mode_share_of_iae": mode_iae0 / iae0,
        "zeta_50_mode": _solve_zeta(mode_ratio, zeta0),
        "zeta_50_run": _solve_zeta(run_ratio, zeta0),
        "best_cut_damping": min(run_ratio(z) for z in grid) - 1.0,
        "best_cut_after_first_swing": min(run_ratio(z, delayed=True) for z in grid) - 1.0,
        "runs": {},
    }
    fs0 = first_swing_iae(none, modes)
    for pss, r in runs.items():
        iae = r.metrics["iae_domega"]
        fs = first_swing_iae(r, modes)
        zetas = fitted_zetas(r)
        entry: dict[str, Any] = {
            "iae_domega": iae,
            "iae_change": iae / iae0 - 1.0,
            "damping_ratio_fitted": zetas,
            "first_swing_iae": fs,
            "first_swing_share": fs / iae,
            "first_swing_change": fs / fs0 - 1.0,
            "after_first_swing_change": (iae - fs) / (iae0 - fs0) - 1.0,
            **_voltage(r, modes),
        }
        if pss != "none":
            seen = any(z is not None for z in zetas)
            cf = _iae(counterfactual(none, modes, zetas), h) / iae0 - 1.0
            entry["cut_at_fitted_zeta"] = cf if seen else None
        out["runs"][pss] = entry
    return out


def run_budgets(names: Sequence[str], commission_s: float = 30.0) -> list[dict[str, Any]]:
    """Run none/cpss/apss on each scenario and return :func:`budget` of each."""
    out = []
    for name in names:
        for sc in resolve(name):
            runs: dict[str, SmibRunResult] = {}
            for pss in ("none", "cpss", "apss"):
                r = run_smib(sc, pss, commission_s=commission_s)
                assert isinstance(r, SmibRunResult)
                runs[pss] = r
            out.append(budget(sc, runs))
    return out


def _z(v: float | None) -> str:
    return f"> {ZETA_MAX:g}" if v is None else f"{v:.2f}"


def _zs(vs: Sequence[float | None]) -> str:
    return " · ".join("—" if v is None else f"{v:.2f}" for v in vs)


def _pct(v: float | None) -> str:
    return "—" if v is None else f"{100 * v:+.0f} %"


def markdown(budgets: Sequence[dict[str, Any]]) -> str:
    """The table of docs/studies.md: ζ per window (after the disturbance · after the
    return), relative changes against no PSS, first-swing shares of each run's own IAE."""
    head = (
        "| scenario | ζ lin | ζ none | ζ CPSS | ζ APSS | IAE vs none: CPSS / APSS"
        " | IAE at the fitted ζ: CPSS / APSS | first-swing share: none / CPSS / APSS"
        " | ζ for −50 %: mode alone / run | best cut by damping (ζ ≤ 1): from the disturbance"
        " / after the first swing |\n|---|---|---|---|---|---|---|---|---|---|"
    )
    rows = [head]
    for b in budgets:
        r = b["runs"]
        share = " / ".join(f"{100 * r[k]['first_swing_share']:.0f} %" for k in PSS)
        cells = [
            b["scenario"],
            f"{b['damping_ratio_linear']:.2f}",
            *(_zs(r[k]["damping_ratio_fitted"]) for k in PSS),
            f"{_pct(r['cpss']['iae_change'])} / {_pct(r['apss']['iae_change'])}",
            f"{_pct(r['cpss']['cut_at_fitted_zeta'])} / {_pct(r['apss']['cut_at_fitted_zeta'])}",
            share,
            f"{_z(b['zeta_50_mode'])} / {_z(b['zeta_50_run'])}",
            f"{_pct(b['best_cut_damping'])} / {_pct(b['best_cut_after_first_swing'])}",
        ]
        rows.append("| " + " | ".join(cells) + " |")
    return "\n".join(rows)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line (module docstring)."""
    ap = argparse.ArgumentParser(prog="python -m sim_hil.studies.iae_budget")
    ap.add_argument("scenarios", nargs="*", default=list(SMIB_SCENARIOS))
    ap.add_argument("--json", metavar="PATH")
    ap.add_argument("--commission", type=float, default=30.0)
    args = ap.parse_args(argv)
    budgets = run_budgets(args.scenarios, args.commission)
    if args.json:
        from firmware_py.fileio import write_json

        write_json(args.json, {"budgets": budgets})
    print(markdown(budgets))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

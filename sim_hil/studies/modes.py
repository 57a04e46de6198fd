"""Small-signal analysis of a scenario's plant: operating point and electromechanical modes.

The plant is linearised numerically at its initial steady state (central differences of the
derivative function). A mode is *electromechanical* when it is oscillatory between 0.1 and
5 Hz and the rotor states (δ, ω) of the machines take at least 20 % of its participation.
A machine's participation in a mode is the sum of its rotor states' participation factors,
normalised over the machines.

Single machine: each mode also has ``rotor_participation`` (its δ + ω share), and the
operating point the infinite-bus voltage, E_FD, the tie (``r_E_total``, ``x_E_total``: both
circuits in parallel, pu) and whether the governor acts.

Operating point: P, Q, V at the machine terminals (pu on the data's base); ``delta_rad`` is
the rotor (q-axis) angle — against the infinite bus for the single machine, against G1's
terminal-voltage angle for the five machines, which also report the terminal-voltage angle
``delta_terminal_rad`` (the δ of the thesis's table C.6).
"""

from __future__ import annotations

import math
from typing import Any

from rich.console import Console
from rich.table import Table

from firmware_py.errors import ScenarioError
from sim_hil.hil.plant_adapter import multimachine_plant, operating_point
from sim_hil.models.operating_point import tie_total
from sim_hil.models.pss.pss1a import THESIS_PSS1A
from sim_hil.models.small_signal import modes
from sim_hil.models.smib import CONSTANT_TORQUE, SmibParams, SmibPlant
from sim_hil.scenarios import Scenario
from sim_hil.studies.report import make_console

BAND_HZ = (0.1, 5.0)
MIN_ROTOR_PARTICIPATION = 0.2


def _smib_report(scenario: Scenario, pss: str) -> dict[str, Any]:
    plant = SmibPlant(
        SmibParams(pss=THESIS_PSS1A if pss == "cpss" else None), operating_point(scenario)
    )
    eq = plant.equilibrium
    A, names = plant.linearise()
    out_modes = []
    for m in modes(A, names):
        if not BAND_HZ[0] <= m.freq_hz <= BAND_HZ[1]:
            continue
        rotor = m.participation.get("delta", 0.0) + m.participation.get("omega", 0.0)
        if rotor < MIN_ROTOR_PARTICIPATION:
            continue
        out_modes.append(
            {
                "freq_hz": m.freq_hz,
                "damping_ratio": m.damping_ratio,
                "participation": {"G1": 1.0},
                "rotor_participation": rotor,
            }
        )
    r_e, x_e = tie_total(plant.params.network)
    return {
        "operating_point": {
            "machines": [{"name": "G1", "P": eq.Pe, "Q": eq.Qe, "V": eq.Vt, "delta_rad": eq.delta}],
            "infinite_bus_V": eq.V_inf,
            "Efd": eq.Efd,
            "tie": {"r_E_total": r_e, "x_E_total": x_e},
            "governor": plant.params.governor != CONSTANT_TORQUE,
        },
        "modes": out_modes,
    }


def _mm_report(scenario: Scenario, pss: str) -> dict[str, Any]:
    plant = multimachine_plant(scenario, pss)
    machines = [
        {
            "name": u.name,
            "P": u.P,
            "Q": u.Q,
            "V": u.V,
            "delta_rad": u.delta,
            "delta_terminal_rad": u.delta_terminal,
        }
        for u in plant.equilibrium.units
    ]
    out_modes = [
        {
            "freq_hz": m.freq_hz,
            "damping_ratio": m.damping_ratio,
            "participation": dict(m.participation),
            "kind": m.kind,
        }
        for m in plant.electromechanical_modes()
        if BAND_HZ[0] <= m.freq_hz <= BAND_HZ[1]
    ]
    op = scenario.operating_point
    case = {"load_scale": float(op.get("load_scale", 1.0)), "line_out": op.get("line_out")}
    return {"operating_point": {"machines": machines, "case": case}, "modes": out_modes}


def modes_report(scenario: Scenario, pss: str = "none") -> dict[str, Any]:
    """The JSON report of ``pss study modes``."""
    if pss not in ("none", "cpss"):
        raise ScenarioError(
            f"--pss must be none or cpss for the small-signal analysis, got {pss!r}"
        )
    if scenario.system == "smib":
        return _smib_report(scenario, pss)
    if scenario.system == "five-machine":
        return _mm_report(scenario, pss)
    raise ScenarioError(f"{scenario.name}: system {scenario.system!r} is not supported yet")


def print_modes(report: dict[str, Any], title: str, console: Console | None = None) -> None:
    """Operating point and modes as two rich tables."""
    con = console or make_console()
    op = Table(title=f"{title}: operating point", header_style="bold")
    for col in ("machine", "P (pu)", "Q (pu)", "V (pu)", "δ (rad)"):
        op.add_column(col, justify="right")
    for m in report["operating_point"]["machines"]:
        op.add_row(
            m["name"], f"{m['P']:.4f}", f"{m['Q']:.4f}", f"{m['V']:.4f}", f"{m['delta_rad']:.4f}"
        )
    con.print(op)
    mt = Table(title=f"{title}: electromechanical modes", header_style="bold")
    for col in ("f (Hz)", "ζ", "participation"):
        mt.add_column(col, justify="right")
    for m in report["modes"]:
        part = ", ".join(
            f"{k} {v:.2f}"
            for k, v in sorted(m["participation"].items(), key=lambda kv: -kv[1])
            if v >= 0.05
        )
        z = m["damping_ratio"]
        mt.add_row(f"{m['freq_hz']:.3f}", "—" if not math.isfinite(z) else f"{z:.3f}", part)
    con.print(mt)

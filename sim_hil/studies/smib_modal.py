"""Modes of the single-machine runs: the five-machine modal estimator applied to Δω.

After each disturbance of a single-machine run the speed deviation Δω (one channel, G1) is
fitted with damped sinusoids by the matrix pencil method of :mod:`.modal_fit`, over the
windows of :func:`sim_hil.studies.results.fit_windows` (from 0.1 s after the
disturbance's last event to the next disturbance or the end of the run; events less than
0.2 s apart, a fault and its clearing, are one disturbance). The reference is the
electromechanical mode of the plant without stabiliser linearised at the initial operating
point, exactly the mode ``pss study modes SCENARIO`` reports (:func:`reference_modes`). With
one channel every mode shape is the same (MAC = 1), so naming is by frequency alone: every
pole within ±30 % of the linearised frequency (:data:`~.modal_fit.FREQ_TOL`) belongs to
the electromechanical mode and the poles are merged into one equivalent damped sinusoid;
present poles outside that band are reported as new modes (e.g. one a stabiliser
introduces).

Why Δω alone: the runs are noise-free, so a second channel adds no information on the
poles, and ΔP_e carries the step to the torque step's new equilibrium, which dominates its
energy and lowers the energy share of the mode (``smib-normal-load``, no PSS: Δω alone
gives ζ 0.191 · 0.193 in the two windows against the linearised 0.193; with ΔP_e, both
channels scaled to unit RMS, 0.191 · 0.191, and the mode's energy share in the first
window falls from 97 % to 18 %).

Accuracy: the estimator's stated tolerance (:mod:`.modal_fit`: f within 0.1 % and ζ within
0.001 on the free response of a linearised plant) holds for the no-PSS and CPSS runs after a
small torque step (``tests/sim_hil/test_smib_modal.py``: 0.005 pu at normal load). After the
thesis's larger disturbances, and with the APSS (sampled, adapting, limited), the response
is not that of one linear system and the fitted ζ is what the window shows (``spread`` says
how well one damped sinusoid describes the merged poles).
"""

from __future__ import annotations

from dataclasses import dataclass

from sim_hil.scenarios import Scenario
from sim_hil.studies.modal_fit import ReferenceMode, fit_modes, match_modes
from sim_hil.studies.modes import modes_report
from sim_hil.studies.results import (
    FloatArray,
    LinearMode,
    ModalRunResult,
    WindowModes,
    fit_windows,
)

CHANNEL = "G1"
"""The single machine's name in mode shapes and reports."""
KIND = "local"
"""The single machine's electromechanical mode: the machine against the infinite bus."""


def reference_modes(scenario: Scenario) -> tuple[LinearMode, ...]:
    """The electromechanical modes of ``pss study modes SCENARIO`` (no PSS), slowest first."""
    report = modes_report(scenario, "none")
    out = []
    for m in sorted(report["modes"], key=lambda m: m["freq_hz"]):
        name = f"{m['freq_hz']:.2f} Hz {KIND} {CHANNEL}"
        ref = ReferenceMode(name, m["freq_hz"], {CHANNEL: 1.0 + 0.0j})
        out.append(LinearMode(ref, m["damping_ratio"], KIND, {CHANNEL: 1.0}))
    return tuple(out)


def modal_analysis(
    t: FloatArray, domega: FloatArray, scenario: Scenario, refs: tuple[LinearMode, ...]
) -> list[WindowModes]:
    """Fit Δω (pu, sampled at ``t``, s) after each disturbance and name the modes."""
    out = []
    for win in fit_windows(scenario, float(t[-1])):
        fit = fit_modes(t, domega[:, None], [CHANNEL], win)
        m = match_modes(fit, [r.ref for r in refs])
        span = (round(fit.window_s[0], 6), round(fit.window_s[1], 6))
        out.append(WindowModes(span, fit.order, fit.residual, m.matched, m.mac, m.others))
    return out


@dataclass
class SmibRunResult(ModalRunResult):
    """A single-machine run: :class:`RunResult` plus the modes found after each disturbance
    (the same fields and JSON as
    :class:`~sim_hil.studies.runner_mm.MultiMachineRunResult`)."""


def add_modes(res: SmibRunResult, scenario: Scenario) -> SmibRunResult:
    """Fill ``res.references`` and ``res.modal`` from its Δω record; returns ``res``."""
    res.references = reference_modes(scenario)
    res.modal = modal_analysis(res.t, res.domega, scenario, res.references)
    return res


__all__ = ["CHANNEL", "SmibRunResult", "add_modes", "modal_analysis", "reference_modes"]

"""The five-machine figure of ``pss study run --plot``: one row per machine, labelled.

Left: the machine's speed deviation relative to the centre of inertia (COI),
Δω_i − Σ H_k Δω_k / Σ H_k, pu (what the metrics use); right: its rotor angle relative to
the COI, δ_i − Σ H_k δ_k / Σ H_k, in degrees. One line per stabiliser. A machine whose
angle to the COI passes :data:`SYNC_LIMIT_DEG` has lost synchronism (pole slip): its panel
and the figure title say so, with the time and the stabiliser.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from sim_hil.studies.results import SYNC_LIMIT_DEG as SYNC_LIMIT_DEG
from sim_hil.studies.results import RunResult
from sim_hil.studies.results import loss_of_synchronism as loss_of_synchronism

__all__ = ["SYNC_LIMIT_DEG", "loss_of_synchronism", "plot_multimachine"]


def plot_multimachine(
    results: Sequence[RunResult],
    path: Path,
    colours: dict[str, str],
    labels: dict[str, str],
) -> Path:
    """Write the figure of one five-machine scenario's runs to ``path``; returns it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(results[0].all_domega)
    fig, axes = plt.subplots(
        len(names), 2, figsize=(11, 2.0 * len(names) + 1), sharex=True, squeeze=False
    )
    others = itertools.cycle(("tab:red", "k", "tab:green", "tab:purple", "tab:orange"))
    look = {r.pss: colours.get(r.pss) or next(others) for r in results}
    lost = {r.pss: loss_of_synchronism(r) for r in results}
    for i, name in enumerate(names):
        ax_w, ax_d = axes[i]
        for r in results:
            lab = labels.get(r.pss, r.pss)
            ax_w.plot(r.t, r.all_domega[name], color=look[r.pss], lw=1.0, label=lab)
            if name in r.all_delta:
                ax_d.plot(r.t, np.degrees(r.all_delta[name]), color=look[r.pss], lw=1.0)
        ax_w.set_ylabel(f"{name}\nΔω − Δω_COI (pu)", fontsize=8)
        ax_d.set_ylabel("δ − δ_COI (°)", fontsize=8)
        slips = [
            f"{labels.get(p, p)} at {t:.2f} s"
            for p, m in lost.items()
            for n, t in m.items()
            if n == name
        ]
        if slips:
            ax_d.set_title("loses synchronism: " + "; ".join(slips), fontsize=8, color="red")
            for ax in (ax_w, ax_d):
                for side in ax.spines.values():
                    side.set_edgecolor("red")
        for ax in (ax_w, ax_d):
            ax.grid(alpha=0.3)
            ax.tick_params(labelsize=8)
    axes[0][0].legend(loc="upper right", fontsize=7)
    axes[-1][0].set_xlabel("time (s)")
    axes[-1][1].set_xlabel("time (s)")
    n_lost = sum(len(m) for m in lost.values())
    title = f"{results[0].scenario}: each machine relative to the centre of inertia"
    if n_lost:
        title += f" — {n_lost} loss(es) of synchronism"
    fig.suptitle(title, fontsize=10, color="red" if n_lost else "black")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path

"""``pss plot CAPTURE``: a HIL plant capture (NPZ, or the journal a killed plant left) to PNG."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from sim_hil.hil.capture import PlantCapture


def is_capture(path: Path) -> bool:
    """True for a plant capture or its journal (by name: ``*.npz``, ``*.npz.part``)."""
    return path.name.endswith((".npz", ".npz.part"))


def plot_capture(path: Path, out: Path) -> list[Path]:
    """One figure per machine with a command stream: Δω, Vs at the AVR and the command mode.

    Returns the PNG files written. Raises :class:`~firmware_py.errors.SimulationError` when
    there is no capture (nor journal) at ``path``.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = PlantCapture.load(path)
    meta = json.loads(str(data.get("meta", np.asarray("{}"))))
    t = data["t"]
    units = sorted(k.split(".")[0] for k in data if k.endswith(".vs_applied"))
    out.mkdir(parents=True, exist_ok=True)
    written = []
    note = "" if meta.get("complete", True) else " (journal of a run that did not finish)"
    for unit in units:
        fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
        if f"{unit}.domega" in data:
            axes[0].plot(t, data[f"{unit}.domega"], lw=0.9)
        axes[0].set_ylabel("Δω (pu)")
        axes[1].plot(t, data[f"{unit}.vs_applied"], lw=0.9, color="tab:red")
        axes[1].set_ylabel("Vs at the AVR (pu)")
        axes[2].step(t, data[f"{unit}.cmd_mode"], where="post", lw=0.9)
        axes[2].set_ylabel("command mode")
        axes[2].set_xlabel("scenario time (s)")
        axes[0].set_title(f"{unit}: {t.size} samples to t = {t[-1] if t.size else 0:.2f} s{note}")
        for ax in axes:
            ax.grid(alpha=0.3)
        fig.tight_layout()
        png = out / f"capture-{unit}.png"
        fig.savefig(png, dpi=100)
        plt.close(fig)
        written.append(png)
    return written

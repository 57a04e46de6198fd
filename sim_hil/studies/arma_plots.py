"""Figures for ARMA studies, after the thesis's Figs 3.2 and 3.3 (PNG, matplotlib Agg)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sim_hil.studies.arma import ArmaStudyResult


def plot_arma_study(result: ArmaStudyResult, out_dir: str | Path, stem: str) -> list[Path]:
    """Write ``<stem>-response.png`` (Fig 3.2) and ``<stem>-poles-alpha.png`` (Fig 3.3)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t = np.arange(result.y.size)
    paths: list[Path] = []

    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    ax1.plot(t, result.y_ref, color="0.6", lw=1.2, label="reference $y_r$")
    ax1.plot(t, result.y, color="k", lw=0.9, label="output $y$")
    ax1.set_ylabel("y")
    m = result.metrics
    ax1.set_title(
        f"Response to a square-wave reference (RMS error after step 100: "
        f"{m['rms_tracking_error']:.3f})"
    )
    ax1.legend(loc="upper right")
    ax1.grid(alpha=0.3)
    ax2.plot(t, result.u, color="tab:blue", lw=0.9)
    ax2.set_ylabel("control u")
    ax2.set_xlabel("sample t")
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    p = out / f"{stem}-response.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 5), gridspec_kw={"width_ratios": [1, 1.3]})
    th = np.linspace(0, 2 * np.pi, 400)
    ax1.plot(np.cos(th), np.sin(th), color="0.3", lw=0.8, ls="--")
    ol, zs, cl = result.open_loop_poles, result.open_loop_zeros, result.closed_loop_poles
    ax1.scatter(
        [p.real for p in ol],
        [p.imag for p in ol],
        marker="x",
        s=70,
        color="0.6",
        label="open-loop poles",
    )
    ax1.scatter(
        [z.real for z in zs],
        [z.imag for z in zs],
        marker="o",
        s=60,
        facecolors="none",
        edgecolors="0.6",
        label="open-loop zeros",
    )
    ax1.scatter(
        [p.real for p in cl],
        [p.imag for p in cl],
        marker="x",
        s=70,
        color="k",
        label="closed-loop poles (final controller)",
    )
    ax1.scatter(
        [z.real for z in zs],
        [z.imag for z in zs],
        marker="o",
        s=20,
        facecolors="none",
        edgecolors="k",
        label="closed-loop zeros (= B's)",
    )
    ax1.axhline(0, color="0.85", lw=0.6)
    ax1.axvline(0, color="0.85", lw=0.6)
    ax1.set_aspect("equal")
    lim = max(1.4, *(abs(p) * 1.1 for p in [*ol, *cl, *zs]))
    ax1.set_xlim(-lim, lim)
    ax1.set_ylim(-lim, lim)
    ax1.set_title("(a) pole/zero map, z-plane")
    ax1.legend(loc="lower left", fontsize=8)
    ax2.plot(t, result.alpha, color="k", lw=0.8)
    ax2.set_title(f"(b) pole-shift factor α (mean {m['alpha_mean']:.3f})")
    ax2.set_xlabel("sample t")
    ax2.set_ylabel("α")
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    p = out / f"{stem}-poles-alpha.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    paths.append(p)
    return paths

"""Plots of the discrepancy workflow: residual vs time and velocity, F-v loops, residual PSD (before/after)."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def all_plots(problem, F_base, F_final, out: Path) -> list[Path]:
    from .metrics import psd

    d = problem.d
    paths = []
    fig, ax = plt.subplots(2, 1, figsize=(9, 5), sharex=True)
    ax[0].plot(d.t, F_base - d.F, lw=0.4, label="baseline")
    ax[0].plot(d.t, F_final - d.F, lw=0.4, label="calibrated FMU")
    ax[0].set_ylabel("residual F_sim - F_meas [N]")
    ax[0].legend()
    ax[1].plot(d.t, d.u, lw=0.6)
    ax[1].set_ylabel("voltage [V]")
    ax[1].set_xlabel("time [s]")
    fig.tight_layout()
    paths.append(out / "residual_time.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)

    acc = np.gradient(d.v, d.t)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=True)
    for ax, F, title in ((axes[0], F_base, "baseline"), (axes[1], F_final, "calibrated FMU")):
        ax.plot(d.v[acc > 0], (F - d.F)[acc > 0], ".", ms=0.6, alpha=0.4, label="accelerating")
        ax.plot(d.v[acc <= 0], (F - d.F)[acc <= 0], ".", ms=0.6, alpha=0.4, label="decelerating")
        ax.set_xlabel("velocity [m/s] (+: compression)")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("residual [N]")
    axes[0].legend(markerscale=10)
    fig.tight_layout()
    paths.append(out / "residual_velocity.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)

    sel = (d.t >= d.t[0] + 2.0) & (d.t <= d.t[0] + 3.0)
    fig, ax = plt.subplots(figsize=(6.5, 5))
    ax.plot(d.v[sel], d.F[sel], lw=0.8, label="measured")
    ax.plot(d.v[sel], F_base[sel], lw=0.8, label="baseline")
    ax.plot(d.v[sel], F_final[sel], lw=0.8, label="calibrated FMU")
    ax.set_xlabel("velocity [m/s] (+: compression)")
    ax.set_ylabel("force [N] (+: resisting compression)")
    ax.legend()
    ax.grid(alpha=0.3)
    ax.set_title("force-velocity loops, 1 s window")
    fig.tight_layout()
    paths.append(out / "fv_loops.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 4))
    for F, lab in ((F_base, "baseline"), (F_final, "calibrated FMU")):
        s = psd(F - d.F, 1.0 / d.fs, segment=2.0)
        ax.semilogy(s.f[1:], s.psd[1:], lw=0.8, label=lab)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("residual PSD [N^2/Hz]")
    ax.legend()
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    paths.append(out / "residual_psd.png")
    fig.savefig(paths[-1], dpi=100)
    plt.close(fig)
    return paths

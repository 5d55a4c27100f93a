"""Plots of the discrepancy workflow (PNG): residual against velocity per band with the held-out span
marked, residual against time, force-velocity loops, residual PSD on a log frequency axis."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def all_plots(rec, model, F_base, F_final, out: Path) -> list[Path]:
    """Write the figures into ``out``; return their paths. ``rec`` a :class:`cosim.workflows.baseline.Record`,
    ``F_base``/``F_final`` [N], shape (n,)."""
    import matplotlib

    matplotlib.use("Agg")

    n_fit = model.n_fit
    return [_residual_velocity(rec, n_fit, F_base, F_final, out / "residual_velocity.png"),
            _residual_time(rec, n_fit, F_base, F_final, out / "residual_time.png"),
            _fv_loops(rec, n_fit, F_base, F_final, out / "fv_loops.png"),
            _residual_psd(rec, F_base, F_final, out / "residual_psd.png")]


def _save(fig, path: Path) -> Path:
    """Lay out ``fig``, write it to ``path`` (PNG, 110 dpi, all or nothing: :func:`cosim.plots.save_png`) and
    close it."""
    from ..plots import save_png

    fig.tight_layout()
    return save_png(fig, path, dpi=110)


def _residual_velocity(rec, n_fit: int, F_base, F_final, path: Path) -> Path:
    """Residual [N] against velocity, per band: fit part against held-out part (the samples from ``n_fit`` on),
    baseline beside calibrated."""
    import matplotlib.pyplot as plt

    held = slice(n_fit, None)
    # residual against velocity, per band: fit part vs held-out part, baseline vs calibrated
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    edges = np.unique(np.quantile(rec.v, np.linspace(0, 1, 21)))
    mid = 0.5 * (edges[1:] + edges[:-1])
    for ax, F, title in ((axes[0], F_base, "baseline"), (axes[1], F_final, "calibrated FMU")):
        r = F - rec.F
        ax.plot(rec.v[:n_fit], r[:n_fit], ".", ms=0.5, alpha=0.25, color="0.6", label="fit part (samples)")
        ax.plot(rec.v[held], r[held], ".", ms=0.5, alpha=0.25, color="tab:orange", label="held-out part (samples)")
        for sl, c, lab in ((slice(0, n_fit), "k", "fit part: band mean"), (held, "tab:red", "held-out: band mean")):
            idx = np.clip(np.searchsorted(edges, rec.v[sl], side="right") - 1, 0, len(mid) - 1)
            m = np.bincount(idx, r[sl], minlength=len(mid)) / np.maximum(np.bincount(idx, minlength=len(mid)), 1)
            ax.plot(mid, m, "o-", color=c, ms=3, lw=1.2, label=lab)
        ax.axhline(0, color="k", lw=0.5)
        ax.set_xlabel("stroke velocity v [m/s] (+: compression)")
        ax.set_title(f"{title}: residual F_model - F_meas")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("residual [N]")
    axes[0].legend(markerscale=8, fontsize=8, loc="best")
    return _save(fig, path)


def _residual_time(rec, n_fit: int, F_base, F_final, path: Path) -> Path:
    """Residual [N] and voltage [V] against time, the held-out span (from sample ``n_fit``) shaded."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 1, figsize=(10, 5), sharex=True)
    ax[0].plot(rec.t, F_base - rec.F, lw=0.4, label="baseline")
    ax[0].plot(rec.t, F_final - rec.F, lw=0.4, label="calibrated FMU")
    ax[0].axvspan(rec.t[n_fit], rec.t[-1], color="tab:orange", alpha=0.12, label="held-out span")
    ax[0].set_ylabel("residual [N]")
    ax[0].legend(fontsize=8, loc="upper left")
    ax[1].plot(rec.t, rec.u, lw=0.6)
    ax[1].axvspan(rec.t[n_fit], rec.t[-1], color="tab:orange", alpha=0.12)
    ax[1].set_ylabel("voltage u [V]")
    ax[1].set_xlabel("time [s]")
    return _save(fig, path)


def _fv_loops(rec, n_fit: int, F_base, F_final, path: Path) -> Path:
    """Force-velocity loops over 1 s of the held-out part (from sample ``n_fit``): measured, baseline, calibrated."""
    import matplotlib.pyplot as plt

    t0 = rec.t[n_fit] + 0.1 * (rec.t[-1] - rec.t[n_fit])
    sel = (rec.t >= t0) & (rec.t <= t0 + 1.0)
    fig, ax = plt.subplots(figsize=(6.5, 5))
    ax.plot(rec.v[sel], rec.F[sel], lw=0.8, label="measured")
    ax.plot(rec.v[sel], F_base[sel], lw=0.8, label="baseline")
    ax.plot(rec.v[sel], F_final[sel], lw=0.8, label="calibrated FMU")
    ax.set_xlabel("stroke velocity v [m/s] (+: compression)")
    ax.set_ylabel("force F [N] (+: resisting compression)")
    ax.legend()
    ax.grid(alpha=0.3)
    ax.set_title(f"force-velocity loops, held-out 1 s from t = {t0:.1f} s")
    return _save(fig, path)


def _residual_psd(rec, F_base, F_final, path: Path) -> Path:
    """Residual PSD [N^2/Hz] of the baseline and the calibrated FMU on a log frequency axis."""
    import matplotlib.pyplot as plt

    from ..engine.metrics import psd

    fig, ax = plt.subplots(figsize=(7, 4))
    seg = min(2.0, 0.25 * rec.t[-1])
    for F, lab in ((F_base, "baseline"), (F_final, "calibrated FMU")):
        s = psd(F - rec.F, rec.h, segment=seg)
        ax.loglog(s.f[1:], s.psd[1:], lw=0.8, label=lab)
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("residual PSD [N$^2$/Hz]")
    ax.legend()
    ax.grid(alpha=0.3, which="both")
    return _save(fig, path)

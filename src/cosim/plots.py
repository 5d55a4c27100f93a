"""Plots of a run (PNG, matplotlib Agg): time responses and force-velocity diagrams."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from .results import RunResult  # noqa: E402


def _label(result: RunResult, name: str) -> str:
    return f"{name} [{result.units.get(name) or '1'}]"


def time_responses(result: RunResult, path: Path, names: list[str] | None = None) -> Path:
    """One panel per recorded variable (or ``names``) over time."""
    names = names or list(result.data)
    fig, axes = plt.subplots(len(names), 1, sharex=True, figsize=(9, 1.8 * len(names) + 0.8), squeeze=False)
    for ax, n in zip(axes[:, 0], names):
        ax.plot(result.time, result[n], lw=0.7)
        ax.set_ylabel(_label(result, n), fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(result.metadata.get("scenario", ""))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def force_velocity(result: RunResult, path: Path, velocity: str, forces: list[str]) -> Path:
    """Force-velocity scatter of each force in ``forces`` against ``velocity``."""
    fig, ax = plt.subplots(figsize=(6.5, 5))
    for f in forces:
        ax.plot(result[velocity], result[f], ".", ms=1.2, alpha=0.5, label=f)
    ax.set_xlabel(_label(result, velocity) + "  (positive: compression)")
    ax.set_ylabel("force [N]  (positive: resisting compression)")
    ax.legend(markerscale=8)
    ax.grid(alpha=0.3)
    ax.set_title(f"{result.metadata.get('scenario', '')}: force-velocity")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def standard_plots(result: RunResult, out: Path) -> list[Path]:
    """Time responses, plus force-velocity when a stroke velocity and forces were recorded."""
    out = Path(out)
    paths = [time_responses(result, out / "time_responses.png")]
    vel = [n for n in result.data if n.endswith(".v") and result.units.get(n) == "m/s"]
    forces = [n for n in result.data if result.units.get(n) == "N" and not n.endswith("F_tire")]
    if vel and forces:
        paths.append(force_velocity(result, out / "force_velocity.png", vel[0], forces))
    return paths

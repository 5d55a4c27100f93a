"""Outputs of ``cosim identify --out`` (CSV, JSON, plots) and identification on a user's rig data.

* :func:`vda_from_data` - the VDA evaluation of :func:`cosim.workflows.identify.vda_test` on a
  measured sine test: the last full stroke cycle gives peak compression and rebound
  forces, the peak velocity and the dissipated work ``sum F v dt``.
* :func:`step_from_data` - the normalised response to the first voltage step in a
  measured constant-velocity record, for :func:`cosim.workflows.identify.fit_valve`:
  ``y = (F - F_before) / (F_after - F_before)`` with ``F_before`` the mean force over
  the 20 ms before the step and ``F_after`` the mean over the last 25 % after it.

The data are read with :func:`cosim.workflows.data.load_rig_data` (native CSV in SI or a dataset
card; every problem is a located :class:`~cosim.workflows.data.DataError`).
"""
from __future__ import annotations

import csv
import json
from dataclasses import asdict, is_dataclass
from pathlib import Path

import numpy as np

from .data import DataError, load_rig_data
from .identify import StepTest, VDAPoint, VDAResult


def vda_from_data(path) -> VDAResult:
    """VDA point of a measured sinusoidal stroke record (see module docstring)."""
    d = load_rig_data(path)
    q = d.q - np.mean(d.q)
    up = np.flatnonzero((q[:-1] < 0) & (q[1:] >= 0))  # upward zero crossings of the stroke
    if len(up) < 2:
        raise DataError(f"{path}: vda needs at least one full stroke cycle (found {max(len(up) - 1, 0)})")
    a, b = up[-2], up[-1]
    T = d.t[b] - d.t[a]
    F, v, qq = d.F[a:b + 1], d.v[a:b + 1], d.q[a:b + 1]
    work = float(np.sum(F[:-1] * np.diff(qq)))
    pt = VDAPoint(float(qq.max() - qq.min()) / 2, 60.0 / T,  # hub = stroke amplitude (appendix C)
                  float(np.max(np.abs(v))), float(F.max()), float(F.min()), work)
    return VDAResult(f"data {Path(path).name}", [pt], {(pt.hub, pt.rpm): (qq, F)})


def step_from_data(path, threshold: float = 0.1) -> StepTest:
    """Normalised response to the first voltage step (``|du| > threshold`` V) in a measured record."""
    d = load_rig_data(path)
    jumps = np.flatnonzero(np.abs(np.diff(d.u)) > threshold)
    if len(jumps) == 0:
        raise DataError(f"{path}: no voltage step larger than {threshold} V in column voltage")
    k = int(jumps[0]) + 1
    t_step = d.t[k]
    before = (d.t >= t_step - 0.02) & (d.t < t_step)
    after = d.t >= t_step
    if before.sum() < 3 or after.sum() < 8:
        raise DataError(f"{path}: the voltage step at t={t_step:.4g} s needs 20 ms of data before and after it")
    F0 = float(np.mean(d.F[before]))
    tail = after & (d.t >= t_step + 0.75 * (d.t[-1] - t_step))
    F1 = float(np.mean(d.F[tail]))
    if abs(F1 - F0) < 1e-9:
        raise DataError(f"{path}: the force does not change across the voltage step at t={t_step:.4g} s")
    t = d.t[after] - t_step
    return StepTest(float(np.mean(d.v[after])), float(d.u[k - 1]), float(d.u[k]), t, (d.F[after] - F0) / (F1 - F0),
                    d.F[after])


def _jsonable(obj):
    if is_dataclass(obj):
        return {k: _jsonable(v) for k, v in asdict(obj).items()}
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def write_json(obj, path: Path) -> list[Path]:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_jsonable(obj), indent=2))
    return [path]


def _write_csv(path: Path, header: list[str], rows) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)
    return path


def write_vda(r: VDAResult, out: Path) -> list[Path]:
    from .. import plots

    out = Path(out)
    paths = [_write_csv(out / "vda.csv", ["hub [m]", "rpm [1/min]", "v_peak [m/s]", "F_compression [N]",
                                          "F_rebound [N]", "work [J]"],
                        [[p.hub, p.rpm, p.v_peak, p.F_compression, p.F_rebound, p.work] for p in r.points])]
    paths += write_json({"damper": r.damper, "points": r.points}, out / "vda.json")
    loops = {f"hub {1000 * h:.0f} mm, {rpm:.0f} rpm": qf for (h, rpm), qf in r.loops.items()}
    paths.append(plots.work_diagram(loops, out / "vda_work_diagrams.png", f"VDA work diagrams, {r.damper}"))
    paths.append(_fv_points(r, out / "vda_force_velocity.png"))
    return paths


def _fv_points(r: VDAResult, path: Path) -> Path:
    from ..plots import _save, plt

    fig, ax = plt.subplots(figsize=(6.5, 5))
    v = [p.v_peak for p in r.points]
    ax.plot(v, [p.F_compression for p in r.points], "o", label="compression (peak)")
    ax.plot([-x for x in v], [p.F_rebound for p in r.points], "s", label="rebound (peak)")
    ax.set_xlabel("peak stroke velocity [m/s]  (+: compression)")
    ax.set_ylabel("force [N]  (+: resisting compression)")
    ax.grid(alpha=0.3)
    ax.legend()
    ax.set_title(f"VDA force-velocity points, {r.damper}")
    return _save(fig, path)


def write_warming(w, out: Path) -> list[Path]:
    out = Path(out)
    return [_write_csv(out / "warming.csv", ["rpm [1/min]", "energy [J]", "energy_formula [J]", "dT [K]",
                                             "dT_study [K]"],
                       [[r.rpm, r.energy, r.energy_formula, r.dT, r.dT_study] for r in w.rows])] + \
        write_json(w, out / "warming.json")


def write_constant_velocity(pts, out: Path) -> list[Path]:
    from ..plots import _save, plt

    out = Path(out)
    paths = [_write_csv(out / "constant_velocity.csv", ["v [m/s]", "F [N]"], pts)]
    fig, ax = plt.subplots(figsize=(6.5, 5))
    ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-")
    ax.set_xlabel("stroke velocity [m/s]  (+: compression)")
    ax.set_ylabel("force [N]  (+: resisting compression)")
    ax.grid(alpha=0.3)
    ax.set_title("constant-velocity test")
    paths.append(_save(fig, out / "constant_velocity.png"))
    return paths


def write_step(st: StepTest, fit, out: Path) -> list[Path]:
    from models.valve import ValveParams, step_response

    from ..plots import _save, plt

    out = Path(out)
    p = ValveParams(fit.model, fit.values["tau"], fit.values.get("zeta", 1.0), fit.values["t_d"])
    y_fit = step_response(p, st.t)
    paths = [_write_csv(out / "step.csv", ["t [s]", "y [1]", "y_fit [1]", "F [N]"],
                        zip(st.t.tolist(), st.y.tolist(), y_fit.tolist(), st.F.tolist()))]
    paths += write_json({"v": st.v, "u_from": st.u_from, "u_to": st.u_to, "fit": fit}, out / "step_fit.json")
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(1000 * st.t, st.y, ".", ms=3, label="response (normalised)")
    txt = ", ".join(f"{k} = {v * 1000:.3g} ms" if k != "zeta" else f"zeta = {v:.3g}" for k, v in fit.values.items())
    ax.plot(1000 * st.t, y_fit, "-", label=f"fit ({fit.model}): {txt}")
    ax.set_xlabel("time since the voltage step [ms]")
    ax.set_ylabel("normalised force y [1]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"voltage step {st.u_from:g} V -> {st.u_to:g} V at v = {st.v:+.3g} m/s")
    paths.append(_save(fig, out / "step_fit.png"))
    return paths

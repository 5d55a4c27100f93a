"""Discrepancy workflow: ``cosim diagnose DATA --out DIR``.

1. **Calibrate** the baseline, our controllable damper (one damper, ``n_parallel = 1``),
   to the measurements: soft and hard curves ``F(v) = c v + f tanh(v / v0)`` (written
   into the FMU's tables on its velocity grid), the voltage scaling (``u_lo``, ``u_hi``
   from the 5th/95th percentiles of the measured voltage; the fail-safe switched off)
   and the valve time constant ``tau``, by least squares on the first 70 % of the record.
   Disagreement: ``nrmse = rms(F_sim - F_meas) / std(F_meas)``.
2. **Localise** the residual in time (1 s windows), velocity bands, acceleration sign
   (loops) and frequency (Welch PSD), with plots.
3. **Name the missing effect**: every effect of :data:`models.effects.CATALOGUE` not yet
   accepted is switched on and everything refitted (warm start, candidates fitted in
   parallel processes; each fit is deterministic so parallelism does not change the
   answer). Candidates are ranked by the **held-out** nrmse on the last 30 % of the
   record, which penalises parameters that only fit noise; BIC on the fit part is
   reported too. The best is accepted only if it lowers the held-out nrmse by at least
   ``min_gain`` (default 10 %) relative; repeat until none does.
4. **Add it to the model**: ``damper_calibrated.fmu`` is our damper FMU with the accepted
   effects switched on and the fitted values as start values (``resources/start_values.json``
   and the model description's ``start`` attributes), plus ``damper_calibrated.yaml``
   with the same parameters for scenarios.
5. **Show the gap shrink**: the written FMU is re-simulated through the master (a
   ``Rig`` FMU replaying the measured stroke, velocity and voltage, Gauss-Seidel) and
   ``final.nrmse`` is computed from that run, not from the fitting code.

``unexplained`` is true when the final nrmse is still more than twice the noise floor
(estimated from the second difference of the measured force) and above 0.05: a clear
residual remains that no catalogued effect reduced.
"""
from __future__ import annotations

import json
import math
import time
import uuid
import zipfile
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .data import RigData, load_rig_data
from .fmu import REPO_ROOT

BASE_PARAMS = [  # name, unit, lower, upper, log-scaled
    ("c_soft", "N.s/m", 0.0, 5e4, False),
    ("f_soft", "N", 0.0, 5e3, False),
    ("c_hard", "N.s/m", 0.0, 5e4, False),
    ("f_hard", "N", 0.0, 5e3, False),
    ("v0", "m/s", 1e-3, 0.3, True),
    ("tau", "s", 2e-4, 0.2, True),
]


def _effect_params():
    from models.effects import CATALOGUE

    out = {}
    for eff, ps in CATALOGUE.items():
        out[eff] = [(n, u, lo, hi, lo > 0 and hi / lo > 50) for n, u, lo, hi, _ in ps]
    return out


@dataclass
class Fit:
    effects: tuple
    values: dict
    nrmse_fit: float
    nrmse_held: float
    bic: float
    n_params: int


def curve(c: float, f: float, v0: float, grid) -> np.ndarray:
    """``c v + f tanh(v / v0)`` on the FMU's velocity grid [N]."""
    g = np.asarray(grid)
    return c * g + f * np.tanh(g / v0)


class Problem:
    """The fitting problem: data split, parameter vector layout, model evaluation."""

    def __init__(self, data: RigData, fit_fraction: float = 0.7):
        from models.curves import V_GRID

        self.d = data
        self.grid = V_GRID
        self.n_fit = int(len(data.t) * fit_fraction)
        self.u_lo = float(np.percentile(data.u, 5))
        self.u_hi = float(np.percentile(data.u, 95))
        if not self.u_hi > self.u_lo + 1e-6:
            self.u_hi = self.u_lo + 1.0
        self.std = float(np.std(data.F))

    def layout(self, effects):
        specs = list(BASE_PARAMS)
        ep = _effect_params()
        q_max = float(np.max(self.d.q))
        for e in effects:
            for n, u, lo, hi, lg in ep[e]:
                if n == "L_g":  # the gas column must stay open over the whole measured stroke
                    lo = max(lo, 1.05 * q_max + 1e-3)
                specs.append((n, u, lo, hi, lg))
        return specs

    def simulate(self, values: dict, effects, n: int | None = None) -> np.ndarray:
        from models.effects import EffectValues, simulate

        d = self.d
        sl = slice(0, n or len(d.t))
        ev = EffectValues(tuple(effects), **{k: v for k, v in values.items() if k in EffectValues.__dataclass_fields__})
        order = 2 if "valve_second_order" in effects else 1
        return simulate(d.t[sl], d.q[sl], d.v[sl], d.u[sl],
                        F_hard=curve(values["c_hard"], values["f_hard"], values["v0"], self.grid),
                        F_soft=curve(values["c_soft"], values["f_soft"], values["v0"], self.grid),
                        v_table=self.grid, n_parallel=1.0, tau=values["tau"], zeta=values.get("zeta", 1.0),
                        order=order, t_d=values.get("t_d", 0.0), u_lo=self.u_lo, u_hi=self.u_hi,
                        u_failsafe=self.u_lo - 1e6, effects=ev)

    def nrmse(self, F, sl=slice(None)) -> float:
        return float(np.sqrt(np.mean((F[sl] - self.d.F[sl]) ** 2)) / self.std)


def _fit(problem: Problem, effects: tuple, start: dict) -> Fit:
    from scipy.optimize import least_squares

    specs = problem.layout(effects)
    names = [s[0] for s in specs]
    lo = np.array([math.log(s[2]) if s[4] else s[2] for s in specs])
    hi = np.array([math.log(s[3]) if s[4] else s[3] for s in specs])

    def to_x(vals):
        return np.array([math.log(vals[n]) if s[4] else vals[n] for n, s in zip(names, specs)])

    def to_vals(x):
        return {n: (math.exp(xi) if s[4] else float(xi)) for n, s, xi in zip(names, specs, x)}

    n = problem.n_fit
    Fm = problem.d.F[:n]

    def resid(x):
        try:
            F = problem.simulate(to_vals(x), effects, n)
        except ValueError:
            return np.full(n, 1e3)
        r = (F - Fm) / problem.std
        return np.where(np.isfinite(r), r, 1e3)

    x0 = np.clip(to_x(start), lo + 1e-9 * (hi - lo), hi - 1e-9 * (hi - lo))
    sol = least_squares(resid, x0, bounds=(lo, hi), x_scale="jac", max_nfev=60 * (len(names) + 1), diff_step=1e-4)
    vals = to_vals(sol.x)
    try:
        F = problem.simulate(vals, effects)
    except ValueError:  # parameters valid on the fit part only: this candidate cannot explain the record
        return Fit(tuple(effects), vals, math.inf, math.inf, math.inf, len(names))
    nf = problem.nrmse(F, slice(0, n))
    nh = problem.nrmse(F, slice(n, None))
    rss = float(np.sum((F[:n] - Fm) ** 2))
    bic = n * math.log(rss / n) + len(names) * math.log(n)
    return Fit(tuple(effects), vals, nf, nh, bic, len(names))


def _fit_job(args):
    problem, effects, start = args
    return _fit(problem, effects, start)


def initial_guess(problem: Problem) -> dict:
    """Linear least squares per voltage level: ``F ~ c v + f tanh(v / 0.02 m/s)``."""
    d = problem.d
    mid = 0.5 * (problem.u_lo + problem.u_hi)
    out = {"v0": 0.02, "tau": 0.01}
    for name, sel in (("soft", d.u <= mid), ("hard", d.u > mid)):
        if sel.sum() < 10:
            out[f"c_{name}"], out[f"f_{name}"] = 1000.0, 100.0
            continue
        A = np.column_stack([d.v[sel], np.tanh(d.v[sel] / 0.02)])
        coef, *_ = np.linalg.lstsq(A, d.F[sel], rcond=None)
        out[f"c_{name}"], out[f"f_{name}"] = float(max(coef[0], 1.0)), float(max(coef[1], 1.0))
    return out


def noise_nrmse(data: RigData) -> float:
    """Noise floor: second difference of white noise has variance 6 sigma^2."""
    d2 = np.diff(data.F, 2)
    return float(np.sqrt(np.var(d2) / 6.0) / np.std(data.F))


def localise(problem: Problem, F_sim: np.ndarray) -> dict:
    """Where the residual ``F_sim - F_meas`` concentrates: time, velocity bands, acceleration sign, frequency."""
    from .metrics import psd

    d = problem.d
    r = F_sim - d.F
    fs = d.fs
    n_win = max(1, int(len(r) / fs))
    edges = np.linspace(0, len(r), n_win + 1).astype(int)
    win = [{"t0": float(d.t[a]), "t1": float(d.t[b - 1]), "rms": float(np.sqrt(np.mean(r[a:b] ** 2)))}
           for a, b in zip(edges[:-1], edges[1:]) if b > a]
    qs = np.quantile(d.v, np.linspace(0, 1, 11))
    bands = []
    acc = np.gradient(d.v, d.t)
    for a, b in zip(qs[:-1], qs[1:]):
        sel = (d.v >= a) & (d.v <= b)
        up, dn = sel & (acc > 0), sel & (acc <= 0)
        bands.append({"v_lo": float(a), "v_hi": float(b), "rms": float(np.sqrt(np.mean(r[sel] ** 2))),
                      "mean_accelerating": float(np.mean(r[up])) if up.any() else None,
                      "mean_decelerating": float(np.mean(r[dn])) if dn.any() else None})
    spec = psd(r, 1.0 / fs, segment=2.0)
    top = np.argsort(spec.psd)[::-1][:5]
    return {"time_windows_worst": sorted(win, key=lambda w: -w["rms"])[:5], "velocity_bands": bands,
            "loop_asymmetry": float(np.mean([abs((b["mean_accelerating"] or 0) - (b["mean_decelerating"] or 0))
                                             for b in bands]) / problem.std),
            "psd_peaks_hz": [float(spec.f[i]) for i in top], "mean_residual": float(np.mean(r))}


def fmu_parameters(problem: Problem, fit: Fit) -> dict:
    """Parameter values of our damper FMU for a fit (names as in the FMU)."""
    from models.effects import VALVE_EFFECTS

    v = fit.values
    out = {
        "n_parallel": 1.0, "u_lo": problem.u_lo, "u_hi": problem.u_hi, "u_failsafe": problem.u_lo - 1e6,
        "valve": "custom", "valve_order": 2 if "valve_second_order" in fit.effects else 1,
        "tau": v["tau"], "zeta": v.get("zeta", 0.6267), "t_d": v.get("t_d", 0.0),
        "F_hard": [float(x) for x in curve(v["c_hard"], v["f_hard"], v["v0"], problem.grid)],
        "F_soft": [float(x) for x in curve(v["c_soft"], v["f_soft"], v["v0"], problem.grid)],
    }
    for e in ("gas_spring", "coulomb_friction", "oil_compressibility", "hysteresis", "thermal_fade"):
        out[e] = 1 if e in fit.effects else 0
    for k in ("F_g0", "L_g", "F_c", "v_s", "tau_c", "F_h", "rho_h", "k_fade", "tau_th"):
        if k in v:
            out[k] = v[k]
    assert not (set(fit.effects) - set(VALVE_EFFECTS) - {"gas_spring", "coulomb_friction", "oil_compressibility",
                                                          "hysteresis", "thermal_fade"})
    return out


def write_calibrated_fmu(params: dict, out: Path, base_fmu: Path | None = None) -> Path:
    """Copy our damper FMU with ``params`` as start values (resources/start_values.json + model description)."""
    from xml.etree import ElementTree as ET

    base_fmu = base_fmu or REPO_ROOT / "build" / "fmus" / "ControllableDamper.fmu"
    with zipfile.ZipFile(base_fmu) as z:
        items = {i.filename: z.read(i.filename) for i in z.infolist()}
    root = ET.fromstring(items["modelDescription.xml"])
    root.set("guid", str(uuid.uuid4()))
    root.set("modelName", "ControllableDamper (calibrated by cosim diagnose)")
    flat = {}
    for k, v in params.items():
        if isinstance(v, list):
            for i, x in enumerate(v):
                flat[f"{k}[{i + 1}]"] = x
        else:
            flat[k] = v
    seen = set()
    for sv in root.find("ModelVariables"):
        name = sv.get("name")
        if name in flat:
            el = next(iter(sv))
            val = flat[name]
            el.set("start", f"{val:.17g}" if isinstance(val, float) else str(val))
            seen.add(name)
    missing = set(flat) - seen
    if missing:
        raise ValueError(f"calibrated FMU: parameters not in the FMU: {sorted(missing)}")
    items["modelDescription.xml"] = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    items["resources/start_values.json"] = json.dumps(params, indent=1).encode()
    path = out / "damper_calibrated.fmu"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        for k, v in items.items():
            z.writestr(k, v)
    return path


def resimulate(fmu: Path, data: RigData, out: Path) -> np.ndarray:
    """Replay the measured inputs into the written FMU through the master; return the simulated force."""
    from .master import simulate
    from .scenario import parse_scenario_text

    csv = out / "replay.csv"
    np.savetxt(csv, np.column_stack([data.t - data.t[0], data.q, data.v, data.u]), delimiter=",",
               header="time,displacement,velocity,voltage", comments="", fmt="%.17g")
    h = float(data.t[1] - data.t[0])
    n = len(data.t) - 1
    text = f"""
components:
  rig: {{fmu: Rig, parameters: {{mode: csv, csv_file: "{csv}"}}}}
  damper: {{fmu: "{fmu}"}}
connections: [rig.q -> damper.q, rig.v -> damper.v, rig.u -> damper.u]
experiment: {{start: 0.0, stop: {n * h!r}, step: {h!r}, algorithm: gauss-seidel, order: [rig, damper]}}
record: {{variables: [damper.F]}}
"""
    r = simulate(parse_scenario_text(text, name="replay.yaml"))
    return r["damper.F"]


def diagnose(data_path: str | Path, out: str | Path, fs: float = 1000.0, min_gain: float = 0.10,
             max_effects: int = 3, workers: int = 2, duration: float | None = None, progress=print) -> dict:
    """Run the whole workflow (module docstring); write ``report.json``, ``report.md``, plots and the FMU."""
    from . import plots_diagnose

    t_start = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    raw = load_rig_data(data_path)
    data = raw if abs(raw.fs - fs) < 1e-6 * fs else raw.resample(fs)
    if duration is not None:
        data = data.window(data.t[0], data.t[0] + duration)
    prob = Problem(data)
    progress(f"data: {len(data.t)} samples at {data.fs:.1f} Hz from {raw.source}")
    base = _fit(prob, (), initial_guess(prob))
    F_base = prob.simulate(base.values, ())
    baseline_nrmse = prob.nrmse(F_base)
    progress(f"baseline nrmse {baseline_nrmse:.4f}")
    loc0 = localise(prob, F_base)
    from models.effects import CATALOGUE

    current, steps, candidates = base, [], []
    executor = ProcessPoolExecutor(max_workers=workers) if workers > 1 else None
    try:
        while len(current.effects) < max_effects:
            todo = [e for e in CATALOGUE if e not in current.effects]
            if not todo:
                break
            jobs = []
            for e in todo:
                start = dict(current.values)
                for n, _, lo, hi, init in CATALOGUE[e]:
                    start.setdefault(n, init)
                if e == "gas_spring":
                    start["L_g"] = max(start.get("L_g", 0.3), 1.1 * float(np.max(data.q)) + 2e-3)
                    start["F_g0"] = float(np.clip(-np.mean(prob.simulate(current.values, current.effects)[:prob.n_fit]
                                                          - data.F[:prob.n_fit]), -2900, 2900)) or 1.0
                jobs.append((prob, current.effects + (e,), start))
            fits = list(executor.map(_fit_job, jobs)) if executor else [_fit_job(j) for j in jobs]
            ranked = sorted(zip(todo, fits), key=lambda ef: ef[1].nrmse_held)
            candidates.append({"step": len(steps) + 1, "baseline_held": current.nrmse_held,
                               "tried": [{"effect": e, "nrmse_held": f.nrmse_held, "nrmse_fit": f.nrmse_fit,
                                          "bic": f.bic, "delta_bic": f.bic - current.bic} for e, f in ranked]})
            best_e, best = ranked[0]
            gain = 1.0 - best.nrmse_held / current.nrmse_held
            progress(f"step {len(steps) + 1}: best {best_e} held-out {current.nrmse_held:.4f} -> {best.nrmse_held:.4f} "
                     f"({100 * gain:.1f} %)")
            if gain < min_gain:
                break
            specs = _effect_params()[best_e]
            steps.append({"name": best_e,
                          "parameters": {n: {"value": best.values[n], "unit": u} for n, u, *_ in specs},
                          "nrmse_before": prob.nrmse(prob.simulate(current.values, current.effects)),
                          "nrmse_after": prob.nrmse(prob.simulate(best.values, best.effects)),
                          "nrmse_held_before": current.nrmse_held, "nrmse_held_after": best.nrmse_held,
                          "criterion": "held-out nrmse", "criterion_change": best.nrmse_held - current.nrmse_held,
                          "delta_bic": best.bic - current.bic})
            current = best
    finally:
        if executor:
            executor.shutdown()
    params = fmu_parameters(prob, current)
    fmu = write_calibrated_fmu(params, out)
    (out / "damper_calibrated.yaml").write_text(
        "# Parameters of our ControllableDamper FMU fitted by cosim diagnose (use under a component's parameters)\n"
        + json.dumps(params, indent=1) + "\n")
    progress("re-simulating damper_calibrated.fmu through the master")
    F_final = resimulate(fmu, data, out)
    final_nrmse = prob.nrmse(F_final)
    floor = noise_nrmse(data)
    unexplained = bool(final_nrmse > max(2.0 * floor, 0.05))
    loc1 = localise(prob, F_final)
    figs = plots_diagnose.all_plots(prob, F_base, F_final, out)
    report = {
        "data": {"source": raw.source, "samples": len(data.t), "fs_hz": data.fs, "resampled": data is not raw,
                 "u_lo": prob.u_lo, "u_hi": prob.u_hi},
        "baseline": {"nrmse": baseline_nrmse, "nrmse_held": base.nrmse_held, "parameters": base.values,
                     "localisation": loc0},
        "effects_added": [s["name"] for s in steps],
        "steps": steps,
        "candidates": candidates,
        "final": {"nrmse": final_nrmse, "fmu": str(fmu), "from": "re-simulation of damper_calibrated.fmu",
                  "localisation": loc1},
        "noise_floor_nrmse": floor,
        "unexplained": unexplained,
        "min_gain": min_gain,
        "wall_time_s": time.perf_counter() - t_start,
        "figures": [str(p.name) for p in figs],
    }
    (out / "report.json").write_text(json.dumps(report, indent=2, default=float))
    (out / "report.md").write_text(markdown(report))
    return report


def markdown(rep: dict) -> str:
    b, f = rep["baseline"]["nrmse"], rep["final"]["nrmse"]
    eff = rep["effects_added"]
    lb = rep["baseline"]["localisation"]
    lines = ["# Discrepancy report", "", f"Data: `{rep['data']['source']}`, {rep['data']['samples']} samples at "
             f"{rep['data']['fs_hz']:.0f} Hz.", ""]
    worst = max(lb["velocity_bands"], key=lambda x: x["rms"])
    para = (f"The calibrated baseline (our controllable damper: soft/hard curves, voltage scaling, first-order valve) "
            f"misses the measured force by nrmse {b:.3f}. The residual is largest for velocities "
            f"{worst['v_lo']:.3f} to {worst['v_hi']:.3f} m/s, has a mean of {lb['mean_residual']:.0f} N, a loop "
            f"asymmetry (accelerating vs decelerating) of {lb['loop_asymmetry']:.3f} of the force's std, and peaks in "
            f"its spectrum at {', '.join(f'{x:.1f}' for x in lb['psd_peaks_hz'][:3])} Hz. ")
    if eff:
        para += (f"Switching on {', '.join(eff)} (in that order) explains it best: re-simulating the written "
                 f"`damper_calibrated.fmu` gives nrmse {f:.3f}, {100 * (1 - f / b):.0f} % below the baseline.")
    else:
        para += f"No catalogued effect lowered the held-out error by the required {100 * rep['min_gain']:.0f} %."
    if rep["unexplained"]:
        para += (f" A clear residual remains (final nrmse {f:.3f} against a noise floor of "
                 f"{rep['noise_floor_nrmse']:.3f}) that no catalogued effect reduces.")
    lines += [para, "", "| step | effect | nrmse before | nrmse after | held-out before | held-out after |",
              "|---|---|---|---|---|---|"]
    for i, s in enumerate(rep["steps"], 1):
        lines.append(f"| {i} | {s['name']} | {s['nrmse_before']:.4f} | {s['nrmse_after']:.4f} | "
                     f"{s['nrmse_held_before']:.4f} | {s['nrmse_held_after']:.4f} |")
    lines += ["", f"Final nrmse from the written FMU: {f:.4f} (baseline {b:.4f}).", ""]
    for c in rep["candidates"]:
        lines += [f"Candidates at step {c['step']} (held-out nrmse before: {c['baseline_held']:.4f}): "
                  + ", ".join(f"{t['effect']} {t['nrmse_held']:.4f}" for t in c["tried"]), ""]
    lines += [f"![{p}]({p})" for p in rep["figures"]]
    return "\n".join(lines) + "\n"

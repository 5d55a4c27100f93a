"""Synthetic damper-rig measurements with a hidden effect, for proving the discrepancy workflow.

The "true" damper is our controllable damper model (baseline parameters close to the
values calibrated on the Dyke MR-damper data) with chosen effects switched on at
randomised parameter values (ranges where the effect is visible but realistic).
Excitation as on a real rig: band-limited random stroke (Gaussian, 0.5-20 Hz, std
2 mm) and voltage steps between 0 and 2.25 V with random dwell times of 0.2-0.8 s.
Measurement noise: Gaussian with ``noise`` times the force's standard deviation.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

TRUE_BASE = {"c_soft": 1200.0, "f_soft": 240.0, "c_hard": 2300.0, "f_hard": 1000.0, "v0": 0.04, "tau": 0.009}


def _ranges(rng, effect: str, P_mean: float) -> dict:
    u = rng.uniform
    if effect == "gas_spring":
        return {"F_g0": u(150, 400) * rng.choice([-1, 1]), "L_g": u(0.02, 0.05)}
    if effect == "coulomb_friction":
        return {"F_c": u(150, 400), "v_s": u(0.003, 0.01)}
    if effect == "oil_compressibility":
        return {"tau_c": u(0.004, 0.010)}
    if effect == "hysteresis":
        return {"F_h": u(150, 400), "rho_h": u(500, 3000)}
    if effect == "valve_dead_time":
        return {"t_d": u(0.008, 0.020)}
    if effect == "valve_second_order":
        return {"zeta": u(0.15, 0.35)}
    if effect == "thermal_fade":
        tau_th = u(5.0, 15.0)
        theta = u(0.2, 0.4)  # steady fade fraction
        return {"tau_th": tau_th, "k_fade": theta / (max(P_mean, 1.0) * tau_th)}
    raise ValueError(f"unknown effect {effect!r}")


@dataclass
class Synthetic:
    path: Path
    truth: dict
    effects: tuple


def excitation(seed: int, duration: float = 20.0, fs: float = 1000.0):
    """``(t, q, v, u)`` of the synthetic rig test."""
    from scipy.signal import butter, sosfiltfilt

    rng = np.random.default_rng(seed)
    n = int(round(duration * fs)) + 1
    t = np.arange(n) / fs
    sos = butter(4, [0.5, 20.0], btype="band", fs=fs, output="sos")
    q = sosfiltfilt(sos, rng.normal(size=n))
    q *= 0.002 / np.std(q)
    v = np.gradient(q, 1.0 / fs)
    u = np.zeros(n)
    k, level = 0, 0.0
    while k < n:
        dwell = int(rng.uniform(0.2, 0.8) * fs)
        u[k:k + dwell] = level
        k += dwell
        level = 2.25 - level
    return t, q, v, u


def make_dataset(out: Path, effects=(), seed: int = 0, noise: float = 0.01, duration: float = 20.0,
                 disturbance: str | None = None) -> Synthetic:
    """Write ``out`` (native CSV) generated with ``effects`` hidden; return the truth.

    ``disturbance="sine"`` adds a force not in the catalogue: a 13 Hz sinusoid of 15 % of
    the force's standard deviation (e.g. a rig resonance), independent of the inputs.
    """
    from models.curves import V_GRID
    from models.effects import EffectValues, simulate

    from .diagnose import curve

    rng = np.random.default_rng(10_000 + seed)
    t, q, v, u = excitation(seed, duration)
    common = dict(F_hard=curve(TRUE_BASE["c_hard"], TRUE_BASE["f_hard"], TRUE_BASE["v0"], V_GRID),
                  F_soft=curve(TRUE_BASE["c_soft"], TRUE_BASE["f_soft"], TRUE_BASE["v0"], V_GRID),
                  v_table=V_GRID, n_parallel=1.0, tau=TRUE_BASE["tau"], u_lo=0.0, u_hi=2.25, u_failsafe=-1e6)
    F0 = simulate(t, q, v, u, **common)
    P_mean = float(np.mean(np.abs(F0 * v)))
    truth = dict(TRUE_BASE)
    for e in effects:
        truth.update(_ranges(rng, e, P_mean))
    ev = EffectValues(tuple(effects), **{k: val for k, val in truth.items() if k in EffectValues.__dataclass_fields__})
    F = simulate(t, q, v, u, **common, zeta=truth.get("zeta", 1.0), order=2 if "valve_second_order" in effects else 1,
                 t_d=truth.get("t_d", 0.0), effects=ev)
    s = np.std(F)
    if disturbance == "sine":
        F = F + 0.15 * s * np.sqrt(2) * np.sin(2 * np.pi * 13.0 * t + 0.3)
    elif disturbance is not None:
        raise ValueError(f"disturbance: must be 'sine' or None, got {disturbance!r}")
    F = F + rng.normal(0.0, noise * s, len(t))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(out, np.column_stack([t, q, v, u, F]), delimiter=",", header="time,displacement,velocity,voltage,force",
               comments="", fmt="%.17g")
    return Synthetic(out, truth, tuple(effects))

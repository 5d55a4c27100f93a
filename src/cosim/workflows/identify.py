"""Identification tests of the design study (section 2, appendix C, section 6) as runs of our FMUs.

Each test builds a small scenario (the ``Rig`` FMU driving a damper FMU) and runs it
through the master with the **Jacobi** algorithm: open-loop rig tests have no
feedback, and with Jacobi the damper receives the rig's value at the start of each
step, so a voltage switch at ``t_step`` acts from ``t_step`` exactly (zero-order hold).

* :func:`vda_test` - sinusoidal stroke (VDA), hubs 25-100 mm, 25-200 rpm, six
  revolutions each, the last measured: peak compression and rebound forces of the work
  diagram at the peak velocity ``A w`` give force-velocity points.
* :func:`warming_table` - the study's warming estimate for a linear 1e4 N s/m damper.
* :func:`constant_velocity_test` - force at constant velocities.
* :func:`voltage_step_test` and :func:`fit_valve` - step responses in control voltage
  and a least-squares fit of ``tau, zeta, t_d`` [44] with confidence intervals.
* :func:`ziegler_nichols` - ultimate gain/period of the sampled loop and both tunings.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..engine.master import simulate
from ..engine.scenario import load_scenario

DAMPERS = {
    "controllable": "ControllableDamper",
    "whitebox": "WhiteboxDamper",
    "besinger": "ControllableDamper",
}


def _damper_component(damper: str, params: dict) -> tuple[dict, list[str]]:
    """Scenario component (as Python objects) and connections for a damper fed by the rig."""
    if damper not in DAMPERS:
        raise ValueError(f"damper: must be one of {sorted(DAMPERS)}, got {damper!r}")
    p = dict(params)
    conns = ["rig.v -> damper.v", "rig.q -> damper.q"]
    if damper == "whitebox":
        p.setdefault("T_tube", 293.0)
    else:
        conns.append("rig.u -> damper.u")
        if damper == "besinger":
            p["damper_model"] = "besinger"
    return {"fmu": DAMPERS[damper], "parameters": p}, conns


def rig_scenario(damper: str, rig: dict, stop: float, step: float = 1e-3, damper_params: dict | None = None):
    """The validated rig + damper :class:`~cosim.engine.scenario.Scenario`, built from Python objects (no YAML text)."""
    comp, conns = _damper_component(damper, damper_params or {})
    data = {"name": f"rig-{damper}", "components": {"rig": {"fmu": "Rig", "parameters": dict(rig)}, "damper": comp},
            "connections": conns,
            "experiment": {"start": 0.0, "stop": float(stop), "step": float(step), "algorithm": "jacobi"},
            "record": {"variables": ["rig.q", "rig.v", "rig.u", "damper.F"]}}
    return load_scenario(data)


def run_rig(damper: str, rig: dict, stop: float, step: float = 1e-3, damper_params: dict | None = None):
    """Run the rig + damper scenario; returns the :class:`~cosim.engine.results.RunResult`."""
    return simulate(rig_scenario(damper, rig, stop, step, damper_params))


@dataclass(frozen=True)
class VDAPoint:
    """One VDA measurement: hub [m] (the amplitude, appendix C), rpm, peak velocity [m/s], peak forces [N]."""

    hub: float
    rpm: float
    v_peak: float
    F_compression: float
    F_rebound: float
    work: float  # dissipated energy in the measured revolution [J]


@dataclass
class VDAResult:
    damper: str
    points: list[VDAPoint] = field(default_factory=list)
    loops: dict = field(default_factory=dict)  # (hub, rpm) -> (q, F) of the last revolution


def vda_test(damper: str = "whitebox", hubs=(0.025, 0.05, 0.075, 0.1), rpms=(25, 50, 75, 100, 150, 200),
             voltage: float = 3.0, revolutions: int = 6, step: float = 1e-3, q0: float = 0.2,
             damper_params: dict | None = None) -> VDAResult:
    """Simulated VDA test (see module docstring); ``voltage`` holds the controllable damper's setting."""
    out = VDAResult(damper)
    for hub in hubs:
        for rpm in rpms:
            T = 60.0 / rpm
            n = int(round(revolutions * T / step))
            stop = n * step
            r = run_rig(damper, {"mode": "sine", "hub": hub, "rpm": rpm, "q0": q0, "u0": voltage}, stop, step,
                        damper_params)
            last = r.time >= stop - T - 1e-12
            F, v, q = r["damper.F"][last], r["rig.v"][last], r["rig.q"][last]
            work = float(np.sum(F[:-1] * v[:-1]) * step)
            A, w = hub, 2 * math.pi * rpm / 60  # amplitude = hub (models.rig)
            out.points.append(VDAPoint(hub, rpm, A * w, float(F.max()), float(F.min()), work))
            out.loops[(hub, rpm)] = (q, F)
    return out


#: The study's warming table (appendix C): rpm -> temperature rise [K] per revolution.
STUDY_WARMING = {25: 0.64, 50: 1.27, 75: 1.91, 100: 2.54, 150: 3.8, 200: 5.1}


@dataclass(frozen=True)
class WarmingRow:
    rpm: float
    energy: float  # [J] per revolution, simulated
    energy_formula: float  # [J], the study's 333 pi^2 rpm hub^2
    dT: float  # [K] with the stated heat capacity
    dT_study: float


@dataclass
class WarmingResult:
    c_oil: float  # [J/(kg K)] heat capacity used (least squares on the study's table)
    m_oil: float
    rows: list[WarmingRow]


def warming_table(c: float = 1e4, hub: float = 0.1, m_oil: float = 0.68, n: int = 20000) -> WarmingResult:
    """Reproduce the study's warming table for a linear damper ``F = c v``.

    The study's energy per revolution ``E = 333 pi^2 rpm hub^2`` is ``pi c w A^2`` with
    ``c = 1e4 N s/m`` and amplitude ``A = hub``; we integrate ``c v^2`` over one
    revolution of ``q = hub sin(w t)`` numerically and check it against that. The
    temperature rise ``dT = E / (m_oil c_oil)`` of 0.68 kg of oil; ``c_oil`` is the least-
    squares value for the study's table (no cooling).
    """
    rows_E = {}
    for rpm in STUDY_WARMING:
        w = 2 * math.pi * rpm / 60
        t = np.linspace(0.0, 2 * math.pi / w, n + 1)
        v = hub * w * np.cos(w * t)
        rows_E[rpm] = float(np.trapezoid(c * v * v, t))
    E = np.array(list(rows_E.values()))
    dT = np.array(list(STUDY_WARMING.values()))
    c_oil = float(np.sum(E * dT) / (m_oil * np.sum(dT * dT)))
    rows = [WarmingRow(rpm, rows_E[rpm], 1e4 / 30 * math.pi**2 * rpm * hub**2, rows_E[rpm] / (m_oil * c_oil),
                       STUDY_WARMING[rpm]) for rpm in STUDY_WARMING]
    return WarmingResult(c_oil, m_oil, rows)


def constant_velocity_test(damper: str = "controllable", velocities=(-1.0, -0.5, -0.26, -0.13, -0.052, 0.052, 0.13,
                                                                    0.26, 0.5, 1.0),
                           voltage: float = 3.0, hold: float = 0.2, step: float = 1e-3,
                           damper_params: dict | None = None) -> list[tuple[float, float]]:
    """``(v, F)`` pairs: force averaged over the last 25 % of ``hold`` seconds at each velocity."""
    out = []
    for v0 in velocities:
        r = run_rig(damper, {"mode": "constant_velocity", "v0": v0, "ramp": 0.02, "q0": 0.2 - 0.1 * math.copysign(1, v0),
                             "u0": voltage}, hold, step, damper_params)
        sel = r.time >= 0.75 * hold
        out.append((v0, float(np.mean(r["damper.F"][sel]))))
    return out


@dataclass
class StepTest:
    """A voltage step at constant velocity: time since the switch [s], normalised response [-]."""

    v: float
    u_from: float
    u_to: float
    t: np.ndarray
    y: np.ndarray
    F: np.ndarray


def voltage_step_test(v: float, u_from: float, u_to: float, valve: str = "nominal", t_step: float = 0.1,
                      duration: float = 0.08, step: float = 1e-3, noise: float = 0.0, seed: int = 0,
                      damper_params: dict | None = None) -> StepTest:
    """Switch the controllable damper's voltage at constant velocity; normalise the force response.

    ``y = (F - F_before) / (F_after - F_before)`` with the steady forces of the two
    settings from the tables (so ``y`` is the valve setting's step response).
    ``noise`` adds Gaussian noise of that standard deviation to ``y`` (seeded).
    """
    from models.curves import F_HARD, F_SOFT, V_GRID, Table
    from models.damper import scaled_voltage

    params = {"valve": valve, **(damper_params or {})}
    r = run_rig("controllable", {"mode": "constant_velocity", "v0": v, "ramp": 0.0, "q0": 0.2, "u0": u_from,
                                 "u1": u_to, "t_step": t_step}, t_step + duration, step, params)
    n = float(params.get("n_parallel", 2.0))
    hard, soft = Table(V_GRID, F_HARD)(v), Table(V_GRID, F_SOFT)(v)
    F_of = lambda u: n * (scaled_voltage(u) * hard + (1 - scaled_voltage(u)) * soft)  # noqa: E731
    F0, F1 = F_of(u_from), F_of(u_to)
    sel = r.time >= t_step - 1e-12
    t = r.time[sel] - t_step
    y = (r["damper.F"][sel] - F0) / (F1 - F0)
    if noise > 0:
        y = y + np.random.default_rng(seed).normal(0.0, noise, y.size)
    return StepTest(v, u_from, u_to, t, y, r["damper.F"][sel])


@dataclass(frozen=True)
class ValveFit:
    """Least-squares valve parameters with standard errors and 95 % confidence intervals."""

    model: str
    values: dict
    stderr: dict
    ci95: dict
    residual_std: float
    #: parameters that ended on a bound of the search (``tau`` 0.1-100 ms, ``zeta`` 0.05-3, ``t_d`` 0-50 ms):
    #: the optimum lies outside the range, so that value and its interval mean nothing
    at_bound: tuple = ()


def fit_valve(t: np.ndarray, y: np.ndarray, model: str = "second_order", p0: dict | None = None) -> ValveFit:
    """Fit ``tau, zeta, t_d`` (second order [42]) or ``tau, t_d`` (first order [41]) to a step response [44].

    Residuals are ``y - step_response(params, t)`` (closed form, sampled at ``t``); the
    covariance is ``s^2 (J^T J)^-1`` from the Jacobian at the optimum with ``s`` the
    residual standard deviation; 95 % intervals are ``+-1.96`` standard errors.
    """
    from scipy.optimize import least_squares

    from models.valve import ValveParams, step_response

    names = ["tau", "zeta", "t_d"] if model == "second_order" else ["tau", "t_d"]
    start = {"tau": 0.005, "zeta": 0.7, "t_d": 0.002, **(p0 or {})}
    x0 = np.array([start[k] for k in names])
    lo = np.array([1e-4, 0.05, 0.0][: len(names)] if model == "second_order" else [1e-4, 0.0])
    hi = np.array([0.1, 3.0, 0.05] if model == "second_order" else [0.1, 0.05])

    def resid(x):
        kw = dict(zip(names, x))
        p = ValveParams(model, kw["tau"], kw.get("zeta", 1.0), kw["t_d"])
        return step_response(p, t) - y

    # a dead time makes the residual piecewise smooth; restart from a few t_d to avoid local minima
    best = None
    for td in (0.0, 0.002, 0.005, 0.01):
        x0[-1] = td
        sol = least_squares(resid, np.clip(x0, lo, hi), bounds=(lo, hi), x_scale=[0.005, 0.5, 0.002][: len(names)]
                            if model == "second_order" else [0.005, 0.002])
        if best is None or sol.cost < best.cost:
            best = sol
    J = best.jac
    dof = max(1, len(y) - len(names))
    s2 = 2 * best.cost / dof
    cov = s2 * np.linalg.pinv(J.T @ J)
    se = np.sqrt(np.diag(cov))
    vals = dict(zip(names, best.x.tolist()))
    stderr = dict(zip(names, se.tolist()))
    ci = {k: (vals[k] - 1.96 * stderr[k], vals[k] + 1.96 * stderr[k]) for k in names}
    span = hi - lo
    at = tuple(k for k, x, a, b, w in zip(names, best.x, lo, hi, span) if min(x - a, b - x) <= 1e-6 * w)
    return ValveFit(model, vals, stderr, ci, math.sqrt(s2), at)


@dataclass(frozen=True)
class Tuning:
    valve: str
    step: float
    g_0: float
    T_0: float
    ziegler_nichols: tuple
    #: the study's rule K_i = 0.35 T_0, K_d = 0.22 T_0 (tuning = study_optimised), not our scipy-optimised gains
    study_optimised: tuple


def ziegler_nichols(valve: str = "nominal", step: float = 1e-3) -> Tuning:
    """Ultimate point of the sampled loop with a valve preset and the study's two tunings [55]."""
    from models.controller import pid_gains
    from models.tuning import ultimate_point
    from models.valve import ValveParams

    up = ultimate_point(ValveParams.preset(valve), step)
    return Tuning(valve, step, up.g_0, up.T_0, pid_gains("ziegler_nichols", up.g_0, up.T_0),
                  pid_gains("study_optimised", up.g_0, up.T_0))

"""``cosim report study``: run every study scenario and write a Markdown report with figures.

The report is regenerated from scratch by the command (never edited by hand). It puts
each table of section 9 of the design note beside our numbers, adds the identification
results (VDA, warming, valve fit, Ziegler-Nichols) and explains each difference.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..engine.fmu import REPO_ROOT

ROADS = ("brick", "hump", "stochastic")
MODELS = ("first_order", "minimal", "nominal", "maximal")
STUDY = {
    "rms_a_d_passive": {"brick": None, "hump": 2.52, "stochastic": 0.540},
    "rms_F_d_passive": {"brick": 811, "hump": 2180, "stochastic": 2090},
    "rms_comp": {"first_order": (162, 136, 234), "minimal": (129, 124, 177), "nominal": (184, 145, 266),
                 "maximal": (333, 311, 711)},
    "zn_stochastic": {"first_order": 290, "minimal": 221, "nominal": 290, "maximal": 665},
    "driver_fast": [0.0298, 0.0258, 0.0323, 0.0450, 0.0601, 0.0760],
    "driver_slow": (0.0732, 0.0993),
}


def _fmt(x, nd=4):
    if x is None:
        return "-"
    if isinstance(x, str):
        return x
    return f"{x:.{nd}g}"


def _table(head, rows):
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(_fmt(c) if not isinstance(c, str) else c.replace("|", "/") for c in r) + " |"
            for r in rows]
    return "\n".join(out)


SPREAD = 1.5  # widening of the hard-soft spread (same f_d) for the curve sensitivity run


def _ring_share(err, dt, f_u):
    """Share of the error's power within 0.7-1.4 times the loop's ultimate frequency ``f_u`` [Hz]."""
    from ..engine.metrics import psd

    sp = psd(np.asarray(err), dt, segment=1.0)
    band = (sp.f >= 0.7 * f_u) & (sp.f <= 1.4 * f_u)
    return float(sp.psd[band].sum() / sp.psd.sum())


def _cell(ours, study):
    return {"ours": None if ours is None else float(ours), "study": study}


def _reversal_share(v, err, dt, window=0.02):
    """Share of the squared error within ``window`` s after a sign change of ``v``."""
    v = np.asarray(v)
    idx = np.nonzero(np.signbit(v[1:]) != np.signbit(v[:-1]))[0] + 1
    mask = np.zeros(len(v), bool)
    w = int(round(window / dt))
    for i in idx:
        mask[i:i + w] = True
    e2 = np.asarray(err) ** 2
    return float(e2[mask].sum() / e2.sum()) if e2.sum() > 0 else float("nan")


def _overshoot(v, F, F_d, dt, window=0.01, v_min=0.02):
    """Mean force error in the direction of motion, ``sign(v) (F - F_d)`` [N], over ``window`` s
    after upward (into compression) and downward (into rebound) sign changes of ``v``.

    Only reversals that reach ``|v| >= v_min`` within the window count (no chatter near 0).
    Negative: too little force for the new direction; positive: too much.
    """
    v, F, F_d = (np.asarray(x) for x in (v, F, F_d))
    w = int(round(window / dt))
    up, down = [], []
    for i in np.nonzero(np.signbit(v[1:]) != np.signbit(v[:-1]))[0] + 1:
        seg = slice(i, min(i + w, len(v)))
        if np.max(np.abs(v[seg])) < v_min:
            continue
        e = np.sign(v[seg]) * (F[seg] - F_d[seg])
        (up if v[i] > 0 else down).append(float(np.mean(e)))
    return (float(np.mean(up)) if up else float("nan"), float(np.mean(down)) if down else float("nan"),
            len(up), len(down))


def _low_velocity(v, F, F_d, v_low=0.1):
    """Relative RMS error ``RMS(F - F_d) / RMS(F_d)`` below and above ``|v| = v_low``, and the time share below."""
    v, F, F_d = (np.asarray(x) for x in (v, F, F_d))
    lo = np.abs(v) < v_low
    rel = [float(np.sqrt(np.mean((F[m] - F_d[m]) ** 2) / np.mean(F_d[m] ** 2))) for m in (lo, ~lo)]
    return rel[0], rel[1], float(lo.mean())


def vehicle_modes():
    """Undamped natural frequencies [Hz] of the linearised quarter truck with driver (ride height)."""
    from models.vehicle import VehicleParams

    p = VehicleParams()
    M = np.diag([p.m_s, p.m_u, p.m_d])
    k_a, k_t, k_s = p.k_air0, p.k_t, p.k_seat
    K = np.array([[k_a + k_s, -k_a, -k_s], [-k_a, k_a + k_t, 0.0], [-k_s, 0.0, k_s]])
    w2 = np.sort(np.linalg.eigvals(np.linalg.solve(M, K)).real)
    return tuple(float(np.sqrt(x) / (2 * np.pi)) for x in w2)


@dataclass
class _Study:
    """The study runs of one report and the numbers every section shares.

    ``res`` maps ``"{road}_{model}"`` (model ``passive`` or one of :data:`MODELS`) to its
    run; ``zn`` the Ziegler-Nichols runs per model (stochastic road); ``ecu`` the 1 ms
    controller (stochastic, nominal), ``ff`` the feed-forward run (stochastic, first
    order), ``ecu_brick`` / ``wide_brick`` the measured sensitivities on brick/nominal
    (1 ms controller; :data:`SPREAD` times the hard-soft spread). ``rc`` / ``study_rc``
    are RMS_comp [N] by road and model, ours and the study's; ``passive`` the passive
    RMS damper force ``F`` [N] and driver acceleration ``a`` [m/s^2] per road with their
    ``window``; ``K_opt`` the optimised gains ``(K_p, K_i [s], K_d [s])`` or None; ``dt``
    the record step [s] of the stochastic nominal run.
    """

    res: dict
    zn: dict
    ecu: object
    ff: object
    ecu_brick: object
    wide_brick: object
    rc: dict
    study_rc: dict
    passive: dict
    K_opt: tuple | None
    dt: float


@dataclass
class _Causes:
    """Measured causes of the tracking error per run: ``share`` the error energy share within 20 ms after a
    velocity reversal, ``ring`` the error power share near the ultimate frequency (by road and model), ``ups``
    the ultimate points and ``gm`` the P-loop gain margins of the optimised K_p per second-order valve;
    ``ecu_ratio`` / ``ecu_b`` the 1 ms controller's error over ours (stochastic, brick), ``wide_b`` the widened
    spread's (brick), all nominal valve."""

    share: dict
    ups: dict
    gm: dict
    gm_max: float
    ring: dict
    ecu_ratio: float
    ecu_b: float
    wide_b: float


@dataclass
class _DriverView:
    """Driver view, stochastic road: ``drv[label]`` RMS(a_c(t) - a_p(t - lag)) [m/s^2] for lags 0-5 ms,
    ``fast`` the minimal valve, ``slow`` the maximal; the slope of the fast table from 2 to 5 ms [m/s^3],
    ours and the study's; the passive driver's jerk [m/s^3], shape (n - 1,), and its power share above 10 Hz."""

    drv: dict
    slope_ours: float
    slope_study: float
    jerk: np.ndarray
    hi: float


def _run_study(sdir: Path, quick: bool, progress) -> _Study:
    """Run every study scenario of ``sdir`` (controlled runs 2 s long if ``quick``) and the shared numbers."""
    from ..engine.master import simulate
    from ..engine.metrics import rms
    from ..engine.scenario import load_scenario
    from models.curves import HARD_COMPRESSION_FRACTION, SOFT_REBOUND_FRACTION, ohlins_laws
    from models.optimised_gains import GAINS

    short = {"experiment.stop": 2.0} if quick else {}

    def run(name, **over):
        progress(f"running {name}" + (f" {over}" if over else ""))
        return simulate(load_scenario(sdir / f"{name}.yaml", overrides={**short, **over} if name[-7:] != "passive"
                                      else dict(over)))

    res = {}
    for road in ROADS:
        for m in ("passive",) + MODELS:
            res[f"{road}_{m}"] = run(f"{road}_{m}")
    zn = {m: run(f"stochastic_{m}", **{"controller.tuning": "ziegler_nichols"}) for m in MODELS}
    ecu = run("ecu_stochastic_nominal")
    ff = run("stochastic_first_order", **{"controller.feedforward": 1})
    # measured sensitivities for the causes: loop timing (1 ms controller) and the hard-soft spread
    ecu_brick = run("brick_nominal", **{"experiment.step_multiples": {"road": 10, "controller": 10},
                                        "controller.tuning_step": 0.001})
    hard_w, soft_w = ohlins_laws(1.0 - SPREAD * (1.0 - SOFT_REBOUND_FRACTION),
                                 1.0 + SPREAD * (HARD_COMPRESSION_FRACTION - 1.0))
    wide = {f"{c}.{k}": list(law.table()) for c in ("damper", "controller")
            for k, law in (("F_hard", hard_w), ("F_soft", soft_w))}
    wide_brick = run("brick_nominal", **wide)

    rc = {road: {m: res[f"{road}_{m}"].metrics["rms_comp"] for m in MODELS} for road in ROADS}
    study_rc = {road: {m: STUDY["rms_comp"][m][i] for m in MODELS} for i, road in enumerate(ROADS)}

    # passive, hump over 0-6 s (the study's hump values are 6-s values)
    passive = {}
    for road in ROADS:
        r = res[f"{road}_passive"]
        sel = r.time <= 6.0 + 1e-9 if road == "hump" else slice(None)
        passive[road] = {"F": rms(r["damper.F"][sel]), "a": rms(r["vehicle.a_d"][sel]),
                         "window": "0-6 s" if road == "hump" else f"0-{r.time[-1]:.0f} s"}
    K_opt = GAINS.get(("nominal", 1e-4))
    dt = float(res["stochastic_nominal"].time[1] - res["stochastic_nominal"].time[0])
    return _Study(res, zn, ecu, ff, ecu_brick, wide_brick, rc, study_rc, passive, K_opt, dt)


def _header(s: _Study, quick: bool) -> list[str]:
    """The report's title and the setup paragraph."""
    from models.curves import F_D_COMPRESSION, F_D_REBOUND

    K_opt = s.K_opt
    L = ["# Design study reproduction report", "",
         "Generated by `cosim report study` (do not edit). Study: K.P. van Gend, TU Eindhoven WFW 97.076 (1997);",
         "equation numbers in brackets. Our curves, air spring and road filter are reconstructions (see below), so",
         "numbers are compared, not expected to match." + (" **Quick mode: 2-s runs, not a comparison.**" if quick
                                                           else ""), "",
         "Setup as the study has it: the study's continuous SIMULINK loop is reproduced by vehicle, damper and "
         "controller exchanging every 0.1 ms (road every 1 ms; multi-rate master, `cosim.engine.master`); the PID [55] on "
         "the error only; one tuning, made on the nominal valve, for all four valve models; Öhlins curves with the "
         f"study's §6.5 polarity (desired setting {F_D_REBOUND} in rebound, {F_D_COMPRESSION} in compression, "
         "`models/curves.py`)." + (f" Optimised gains (`models/optimised_gains.py`): K_p = {K_opt[0]:.4g}, "
                                    f"K_i = {1000 * K_opt[1]:.4g} ms, K_d = {1000 * K_opt[2]:.4g} ms." if K_opt else ""),
         ""]
    return L


def _passive_section(s: _Study) -> list[str]:
    """Passive reference (section 5.4): RMS driver acceleration and damper force per road."""
    res, passive = s.res, s.passive
    rows = [[road, passive[road]["window"], passive[road]["a"], STUDY["rms_a_d_passive"][road],
             res[f"{road}_passive"].metrics["aw_a_d"], passive[road]["F"], STUDY["rms_F_d_passive"][road]]
            for road in ROADS]
    return ["## Passive reference (section 5.4)", "",
            _table(["road", "window", "RMS driver accel, ours (m/s^2)", "study", "ISO 2631 a_w, ours (m/s^2)",
                    "RMS F_d, ours (N)", "study"], rows), ""]


def _causes(s: _Study) -> _Causes:
    """The causes measured per run (reversal steps, ringing, loop timing, the hard-soft spread)."""
    from models.tuning import ultimate_point
    from models.valve import ValveParams

    res, rc, K_opt, dt = s.res, s.rc, s.K_opt, s.dt
    share = {road: {m: _reversal_share(res[f"{road}_{m}"]["vehicle.v"],
                                       res[f"{road}_{m}"]["damper.F"] - res[f"{road}_{m}"]["controller.F_d"], dt)
                    for m in MODELS} for road in ROADS}
    ups = {m: ultimate_point(ValveParams.preset(m), 1e-4) for m in ("minimal", "nominal", "maximal")}
    gm = {m: ups[m].g_0 / K_opt[0] if K_opt else float("nan") for m in ups}
    gm_max = gm["maximal"]
    ring = {road: {m: _ring_share(res[f"{road}_{m}"]["damper.F"] - res[f"{road}_{m}"]["controller.F_d"], dt,
                                  1.0 / ups[m].T_0) for m in ups} for road in ROADS}
    ecu_ratio = s.ecu.metrics["rms_comp"] / rc["stochastic"]["nominal"]
    ecu_b = s.ecu_brick.metrics["rms_comp"] / rc["brick"]["nominal"]
    wide_b = s.wide_brick.metrics["rms_comp"] / rc["brick"]["nominal"]
    return _Causes(share, ups, gm, gm_max, ring, ecu_ratio, ecu_b, wide_b)


def _cause(s: _Study, c: _Causes, road: str, m: str) -> str:
    """The measured cause of the difference of one RMS_comp cell from the study's."""
    from models.curves import F_D_COMPRESSION, F_D_REBOUND

    o, s_ = s.rc[road][m], s.study_rc[road][m]
    if abs(o / s_ - 1) <= 0.30:
        return "within +-30 %"
    parts = []
    if c.share[road][m] >= 0.5:
        parts.append(f"reversal steps: {100 * c.share[road][m]:.0f} % of our error energy lies within 20 ms after "
                     f"a velocity reversal, where the setting steps {F_D_REBOUND} <-> {F_D_COMPRESSION} between "
                     "the reconstructed Öhlins curves, so the hard-soft spread (not in the study) scales the "
                     f"error: {SPREAD} times the spread gives {c.wide_b:.2f} times the error (brick, nominal, "
                     "measured)")
    if m in c.ring[road] and c.ring[road][m] >= 0.3:
        parts.append(f"ringing: {100 * c.ring[road][m]:.0f} % of the error power lies near the loop's ultimate "
                     f"frequency {1 / c.ups[m].T_0:.0f} Hz; the optimised K_p leaves a P-loop gain margin of "
                     f"{c.gm[m]:.2f} on this valve, so the loop rings (most on the hump's long compression strokes)")
    if o < s_:
        parts.append(f"loop timing: a 1 ms sampled controller gives {c.ecu_b:.2f} times our brick/nominal error and "
                     f"{c.ecu_ratio:.2f} times the stochastic one (measured); the study's loop timing is not stated "
                     "beyond its 1 ms step")
    return "; ".join(parts) or "cause not established"


def _tracking_section(s: _Study, c: _Causes) -> list[str]:
    """Tracking error RMS_comp (section 6.4) against the study's, the cells outside +-30 % with their causes,
    the measured loop timing and feed-forward."""
    rc, study_rc, ecu, ff = s.rc, s.study_rc, s.ecu, s.ff
    L = ["## Tracking error RMS_comp(F - F_d) [51], PID with the optimised tuning (section 6.4)", ""]
    rows = []
    for m in MODELS:
        row = [m]
        for road in ROADS:
            row += [rc[road][m], study_rc[road][m], f"{100 * (rc[road][m] / study_rc[road][m] - 1):+.0f} %"]
        rows.append(row)
    L += [_table(["valve model", "brick ours (N)", "study", "diff", "hump ours (N)", "study", "diff",
                  "stochastic ours (N)", "study", "diff"], rows), ""]
    L += ["Cells outside +-30 % of the study's, with the measured cause:", ""]
    L += [f"- {road} / {m}: ours {rc[road][m]:.0f} N, study {study_rc[road][m]} N: {_cause(s, c, road, m)}."
          for road in ROADS for m in MODELS if abs(rc[road][m] / study_rc[road][m] - 1) > 0.30] or ["- none"]
    L += ["", f"Loop timing, measured: the 1 ms digital controller (ECU case, `ecu_stochastic_nominal.yaml`, gains "
          f"for the 1 ms loop) gives {ecu.metrics['rms_comp']:.0f} N on the stochastic road with the nominal valve, "
          f"{c.ecu_ratio:.2f} times the continuous-like loop's {rc['stochastic']['nominal']:.0f} N. Feed-forward "
          f"(our option `controller.feedforward`, not the study's): first-order valve, stochastic road "
          f"{ff.metrics['rms_comp']:.0f} N against {rc['stochastic']['first_order']:.0f} N without.", ""]
    return L


def _zn_section(s: _Study) -> list[str]:
    """RMS_comp with the Ziegler-Nichols tuning only, stochastic road, beside the optimised one."""
    rc, study_rc, zn = s.rc, s.study_rc, s.zn
    return ["## Ziegler-Nichols tuning only, stochastic road", "",
            _table(["valve model", "RMS_comp ZN ours (N)", "study (N)", "optimised ours (N)", "study (N)"],
                   [[m, zn[m].metrics["rms_comp"], STUDY["zn_stochastic"][m], rc["stochastic"][m],
                     study_rc["stochastic"][m]] for m in MODELS]), ""]


def _driver_view(s: _Study) -> _DriverView:
    """Driver view numbers (sections 5.4.1-5.4.2): RMS(a_c(t) - a_p(t - lag)), the table's slope, the jerk."""
    from ..engine.metrics import psd as _psd
    from ..engine.metrics import rms

    res, dt = s.res, s.dt
    a_p = res["stochastic_passive"]["vehicle.a_d"]
    n_lag = int(round(0.001 / dt))
    drv = {}
    for m, label in (("minimal", "fast"), ("maximal", "slow")):
        a_c = res[f"stochastic_{m}"]["vehicle.a_d"]
        n = min(len(a_c), len(a_p))
        drv[label] = [rms(a_c[k * n_lag:n] - a_p[: n - k * n_lag]) for k in range(6)]
    # slope of the lag table at large lags ~ RMS driver jerk
    slope_ours = (drv["fast"][5] - drv["fast"][2]) / 0.003
    slope_study = (STUDY["driver_fast"][5] - STUDY["driver_fast"][2]) / 0.003
    jerk = np.diff(a_p) / dt
    sp = _psd(jerk, dt)
    hi = float(np.sum(sp.psd[sp.f > 10.0]) / np.sum(sp.psd))
    return _DriverView(drv, slope_ours, slope_study, jerk, hi)


def _driver_section(s: _Study, d: _DriverView) -> list[str]:
    """Driver view: fast against slow damper (sections 5.4.1-5.4.2), and the slope of the lag table."""
    from ..engine.metrics import rms

    passive, drv, slope_ours, slope_study, jerk = s.passive, d.drv, d.slope_ours, d.slope_study, d.jerk
    lag_rows = [[f"{k} ms", drv["fast"][k], STUDY["driver_fast"][k], drv["slow"][k]] for k in range(6)]
    L = ["## Driver view: fast against slow damper (sections 5.4.1-5.4.2)", "",
         "Driver acceleration of the controlled truck against the passive one, stochastic road: "
         "RMS(a_c(t) - a_p(t - lag)); fast = minimal valve, slow = maximal valve.", "",
         _table(["lag", "fast ours (m/s^2)", "fast study", "slow ours (m/s^2)"], lag_rows),
         f"\nStudy, slow damper: {STUDY['driver_slow'][0]} to {STUDY['driver_slow'][1]} m/s^2; ours "
         f"{min(drv['slow']):.4f} to {max(drv['slow']):.4f} m/s^2.", ""]
    L += [f"Slope of the fast table from 2 to 5 ms: ours {slope_ours:.1f} m/s^3, study {slope_study:.1f} m/s^3 "
          f"({slope_ours / slope_study:.2f} times). For lags longer than the error's own lag the slope approaches "
          f"the RMS jerk of the driver acceleration; the passive truck's is {rms(jerk):.1f} m/s^3 here, "
          f"{100 * d.hi:.0f} % of its power above 10 Hz. With RMS accelerations close (ours "
          f"{passive['stochastic']['a']:.3f}, study 0.540 m/s^2) the difference is in the spectrum: the mean "
          f"frequency RMS(jerk) / (2 pi RMS(a)) is {rms(jerk) / (2 * np.pi * passive['stochastic']['a']):.1f} Hz "
          f"for ours against {slope_study / (2 * np.pi * 0.540):.1f} Hz implied by the study's slope, so our driver "
          "receives more of the axle mode (near 9 Hz) above the seat mode (5 Hz). Candidates: the reconstructed "
          "road filter (first order, n^-2 above the corner, so much road input at the axle mode), the air spring "
          "and tyre of our reconstruction. **Cause not established**: the study gives neither its road filter nor "
          "figure 41, so we cannot tell which makes its driver smoother.", ""]
    return L


def _figures_section(s: _Study, fig: Path) -> list[str]:
    """Write the figures of the first-order runs and the stochastic spectra into ``fig``; their Markdown."""
    from .. import plots
    from models.curves import F_PASSIVE, V_GRID

    res = s.res
    L = ["## Figures", ""]
    for road in ROADS:
        r = res[f"{road}_first_order"]
        t = r.time
        win = (0.9, 1.6) if road != "stochastic" else (10.0, 12.0)
        p1 = plots.desired_vs_realised(t, r["controller.F_d"], r["damper.F"], fig / f"{road}_force_time.png",
                                       f"{road}: desired vs realised force (first-order valve)", win)
        p2 = plots.fv_windowed(r["vehicle.v"], r["damper.F"], fig / f"{road}_fv.png",
                               f"{road}: realised force-velocity, windowed average", reference=(V_GRID, F_PASSIVE))
        L += [f"![{road} force](figures/{p1.name})", f"![{road} force-velocity](figures/{p2.name})", ""]
    rs, rp = res["stochastic_first_order"], res["stochastic_passive"]
    dt = _record_step(rs)
    p = plots.psd_comparison({"passive": rp["vehicle.a_d"], "controlled (first order)": rs["vehicle.a_d"],
                              "controlled (maximal)": res["stochastic_maximal"]["vehicle.a_d"]}, dt,
                             fig / "psd_driver.png", "m/s^2", "Driver acceleration PSD, stochastic road")
    p_f = plots.psd_comparison({"passive": rp["damper.F"], "controlled (first order)": rs["damper.F"]}, dt,
                               fig / "psd_force.png", "N", "Damper force PSD, stochastic road")
    p_s = plots.restoring_force_surface(rs["vehicle.q"], rs["vehicle.v"], rs["damper.F"], fig / "rfs.png",
                                        "Restoring force surface, controlled damper, stochastic road")
    L += [f"![driver PSD](figures/{p.name})", f"![force PSD](figures/{p_f.name})", f"![RFS](figures/{p_s.name})", ""]
    return L


def _record_step(r) -> float:
    """Record step [s] of a run (its first two samples)."""
    return float(r.time[1] - r.time[0])


def _vda_lines(fig: Path) -> list[str]:
    """Simulated VDA tests of the white-box and controllable dampers, with the work-diagram figure."""
    from .. import plots
    from .identify import vda_test

    vda_rows = []
    loops = {}
    for damper in ("whitebox", "controllable"):
        v = vda_test(damper)
        for pt in v.points:
            vda_rows.append([damper, f"{1000 * pt.hub:.0f} mm", f"{pt.rpm:.0f}", pt.v_peak, pt.F_compression,
                             pt.F_rebound, pt.work])
        if damper == "whitebox":
            loops = {f"hub 50 mm, {rpm} rpm": v.loops[(0.05, rpm)] for rpm in (25, 100, 200)}
    pw = plots.work_diagram(loops, fig / "vda_work_whitebox.png", "VDA work diagrams, white-box damper")
    return ["Simulated VDA test, six revolutions per point, last measured (controllable damper held hard, 3.0 V):", "",
            _table(["damper", "hub", "rpm", "v_peak (m/s)", "F compression (N)", "F rebound (N)", "work/rev (J)"],
                   vda_rows), "", f"![work diagrams](figures/{pw.name})", ""]


def _warming_lines() -> list[str]:
    """Warming of a linear damper against the study's table."""
    from .identify import warming_table

    w = warming_table()
    return [f"Warming of a linear 1e4 N s/m damper, hub 0.1 m, {w.m_oil} kg oil, no cooling; heat capacity used "
            f"c_oil = {w.c_oil:.0f} J/(kg K) (least squares on the study's table):", "",
            _table(["rpm", "energy/rev, simulated (J)", "333 pi^2 rpm hub^2 (J)", "dT ours (K)", "dT study (K)"],
                   [[r.rpm, r.energy, r.energy_formula, r.dT, r.dT_study] for r in w.rows]), ""]


def _valve_fit_lines(progress) -> list[str]:
    """Least-squares valve fits to simulated voltage steps: per preset, then at the study's velocities."""
    from .identify import fit_valve, voltage_step_test
    from models.valve import SECOND_ORDER_PRESETS

    fit_rows = []
    for preset, (tau, zeta, t_d) in SECOND_ORDER_PRESETS.items():
        s = voltage_step_test(-0.26, 0.5, 3.0, valve=preset, noise=0.02, seed=7)
        f = fit_valve(s.t, s.y)
        fit_rows.append([preset, f"{1000 * tau:.2f} / {1000 * f.values['tau']:.2f} +- {1960 * f.stderr['tau']:.2f}",
                         f"{zeta:.3f} / {f.values['zeta']:.3f} +- {1.96 * f.stderr['zeta']:.3f}",
                         f"{1000 * t_d:.2f} / {1000 * f.values['t_d']:.2f} +- {1960 * f.stderr['t_d']:.2f}"])
    L = ["Least-squares fit [44] of the valve to simulated soft-to-hard steps at 0.26 m/s rebound with noise "
         "(std 0.02 of the step), true / fitted +- 95 % interval:", "",
         _table(["preset", "tau (ms)", "zeta", "t_d (ms)"], fit_rows), ""]
    progress("running voltage step tests")
    step_rows = []
    for label, u0, u1 in (("S->H", 0.5, 3.0), ("H->S", 3.0, 0.5), ("M->H", 2.0, 3.0), ("S->M", 0.5, 2.0)):
        for v in (-1.0, -0.26, -0.052, 0.052, 0.26, 1.0):
            s = voltage_step_test(v, u0, u1, valve="nominal", noise=0.01, seed=3 + len(step_rows))
            f = fit_valve(s.t, s.y)
            step_rows.append([label, v, 1000 * f.values["tau"], f.values["zeta"], 1000 * f.values["t_d"]])
    L += ["Voltage step tests at the study's velocities (nominal valve, noise std 0.01), fitted parameters. Our "
          "valve model does not depend on velocity or switch direction, so every fit should return the nominal set "
          "(4.2 ms, 0.627, 2.9 ms); the study's appendix D shows both dependences, which our model leaves out:", "",
          _table(["switch", "v (m/s)", "tau (ms)", "zeta", "t_d (ms)"], step_rows), ""]
    return L


def _zn_tuning_lines() -> list[str]:
    """Automated Ziegler-Nichols: the ultimate point of the sampled loop and the tunings per valve."""
    from .identify import ziegler_nichols

    zrows = []
    for m in ("minimal", "nominal", "maximal"):
        z = ziegler_nichols(m)
        zrows.append([m, z.g_0, 1000 * z.T_0, z.ziegler_nichols[0], 1000 * z.ziegler_nichols[1],
                      1000 * z.ziegler_nichols[2], 1000 * z.study_optimised[1], 1000 * z.study_optimised[2]])
    return ["Automated Ziegler-Nichols: ultimate point of the sampled loop (h = 1 ms) and the study's tunings [55]:",
            "", _table(["valve", "g_0", "T_0 (ms)", "K_p", "K_i ZN (ms)", "K_d ZN (ms)", "K_i study rule (ms)",
                        "K_d study rule (ms)"], zrows), ""]


def _identification_section(fig: Path, progress) -> list[str]:
    """Identification (section 2, appendix C): VDA, warming, valve fits, Ziegler-Nichols."""
    progress("running VDA tests")
    L = ["## Identification (section 2, appendix C)", ""]
    L += _vda_lines(fig)
    L += _warming_lines()
    L += _valve_fit_lines(progress)
    L += _zn_tuning_lines()
    return L


def _yn(ok_all, ok_some=False):
    return "yes" if ok_all else ("partly" if ok_some else "no")


def _conclusions_models(s: _Study, c: _Causes) -> list[dict]:
    """The conclusions on the valve models and the tuning: ordering, first order, optimised against ZN."""
    rc, study_rc, zn, gm_max = s.rc, s.study_rc, s.zn, c.gm_max
    ranks = {road: rc[road]["minimal"] < rc[road]["nominal"] < rc[road]["maximal"] for road in ROADS}
    fo = {road: min(rc[road]["minimal"], rc[road]["nominal"]) <= rc[road]["first_order"]
          <= max(rc[road]["minimal"], rc[road]["nominal"]) for road in ROADS}
    gain = {m: 1 - rc["stochastic"][m] / zn[m].metrics["rms_comp"] for m in MODELS}
    gain_study = {m: 1 - study_rc["stochastic"][m] / STUDY["zn_stochastic"][m] for m in MODELS}
    g_mean = float(np.mean(list(gain.values())))
    return [
        {"id": "minimal_best_maximal_worst",
         "study": "minimal < nominal < maximal on every road (stochastic 177 < 266 < 711 N); maximal nearly unstable",
         "ours": "; ".join(f"{r}: {rc[r]['minimal']:.0f} / {rc[r]['nominal']:.0f} / {rc[r]['maximal']:.0f} N"
                           for r in ROADS) + f"; maximal loop gain margin {gm_max:.2f} under the nominal tuning",
         "reproduced": _yn(all(ranks.values()), any(ranks.values())),
         "reason": ("ordering holds on " + ", ".join(r for r in ROADS if ranks[r]) if any(ranks.values())
                    else "ordering does not hold") + f"; P-loop gain margin of the maximal valve under the one "
                   f"(nominal) tuning {gm_max:.2f}: " + ("near instability, as the study's"
                                                         if gm_max < 1.2 else "not near instability")},
        {"id": "first_order_vs_second_order",
         "study": "first-order model between minimal and nominal on every road (e.g. stochastic 177 < 234 < 266 N)",
         "ours": "; ".join(f"{r}: {rc[r]['first_order']:.0f} N (minimal {rc[r]['minimal']:.0f}, nominal "
                           f"{rc[r]['nominal']:.0f})" for r in ROADS),
         "reproduced": _yn(all(fo.values()), any(fo.values())),
         "reason": ("as the study" if all(fo.values()) else
                    "ours: the first-order valve [41] (no dead time) beats the minimal set (1 ms dead time) where it "
                    "is below it; both models are as the study states them, so the cause is not established - "
                    "the study's first-order runs may have had a dead time or tuning it does not report")},
        {"id": "optimised_20pct_better_than_zn",
         "study": "optimised about 20 % better than Ziegler-Nichols on the stochastic road ("
                  + ", ".join(f"{m} {100 * gain_study[m]:+.0f} %" for m in MODELS) + ")",
         "ours": ", ".join(f"{m} {100 * gain[m]:+.0f} %" for m in MODELS) + f" (mean {100 * g_mean:+.0f} %)",
         "reproduced": _yn(0.10 <= g_mean <= 0.30, g_mean > 0),
         "reason": "ours: scipy Nelder-Mead on RMS_comp, nominal valve, stochastic road seed 2 (not the seed "
                   "evaluated here), the gains then used for all four valves"},
    ]


def _conclusions_loop(s: _Study, d: _DriverView) -> list[dict]:
    """The conclusions on the loop's response: lags, fast against slow driver, reversals, low velocity.

    The record step is the stochastic first-order run's (that of the figures; the runs share it)."""
    from ..engine.metrics import lag_compensated

    res, drv, slope_ours, slope_study = s.res, d.drv, d.slope_ours, d.slope_study
    dt = _record_step(res["stochastic_first_order"])
    lags = {f"{road}_{m}": lag_compensated(res[f"{road}_{m}"]["damper.F"], res[f"{road}_{m}"]["controller.F_d"],
                                           dt, 0.02, 0.001).lag for road in ROADS for m in MODELS}
    lag_in = sum(0.0 <= x <= 0.003 + 1e-12 for x in lags.values())
    rn = res["stochastic_nominal"]
    o_up, o_down, n_up, n_down = _overshoot(rn["vehicle.v"], rn["damper.F"], rn["controller.F_d"], dt)
    lo, hi_v, frac_lo = _low_velocity(rn["vehicle.v"], rn["damper.F"], rn["controller.F_d"])
    fast_lt_slow = all(f < s_ for f, s_ in zip(drv["fast"], drv["slow"]))
    return [
        {"id": "lag_compensation_0_3ms",
         "study": "lag compensation [50]-[52] finds optimal lags of 0-3 ms",
         "ours": f"{lag_in} of {len(lags)} runs in 0-3 ms; lags "
                 + ", ".join(f"{k} {1000 * v:.0f} ms" for k, v in lags.items()),
         "reproduced": _yn(lag_in == len(lags), lag_in > 0),
         "reason": "lag searched 0-20 ms in 1 ms steps as the study; a lag outside 0-3 ms means the realised force "
                   "trails the desired one by more than the valve dead time"},
        {"id": "fast_vs_slow_driver",
         "study": f"driver feels the fast damper less: fast 0.0258-0.0760, slow {STUDY['driver_slow'][0]}-"
                  f"{STUDY['driver_slow'][1]} m/s^2 (lags 0-5 ms)",
         "ours": f"fast {min(drv['fast']):.4f}-{max(drv['fast']):.4f}, slow {min(drv['slow']):.4f}-"
                 f"{max(drv['slow']):.4f} m/s^2",
         "reproduced": _yn(fast_lt_slow and 0.5 < min(drv["fast"]) / 0.0258 < 2.0, fast_lt_slow),
         "reason": "ordering fast < slow at every lag: " + ("yes" if fast_lt_slow else "no")
                   + f"; the table's slope is {slope_ours / slope_study:.2f} times the study's (cause not "
                   "established, see the driver section)"},
        {"id": "overshoot_at_sign_change",
         "study": "at a velocity sign change the damper is still in the previous setting: too little force going "
                  "positive (into compression), too much going negative",
         "ours": f"mean sign(v) (F - F_d) over 10 ms after the reversal: {o_up:+.0f} N going positive "
                 f"({n_up} reversals), {o_down:+.0f} N going negative ({n_down}); stochastic road, nominal valve",
         "reproduced": _yn(o_up < 0 < o_down, (o_up < 0) or (o_down > 0)),
         "reason": "sign fixed by the curves' polarity (soft-ish in rebound, hard-ish in compression) and the "
                   "valve's lag"},
        {"id": "low_velocity",
         "study": "unclear whether the controller suffices, especially at low relative velocity",
         "ours": f"relative RMS error {100 * lo:.0f} % below abs(v) = 0.1 m/s ({100 * frac_lo:.0f} % of the time) "
                 f"against {100 * hi_v:.0f} % above; stochastic road, nominal valve",
         "reproduced": _yn(lo > hi_v),
         "reason": "near v = 0 hard and soft meet, so the damper has no authority (regularised [53]/[54]) and every "
                   "reversal asks for a full setting step"},
    ]


def _conclusion_cells(s: _Study, c: _Causes) -> dict:
    """The conclusion on the RMS_comp table: the cells within +-30 % of the study's, the causes of the others."""
    rc, study_rc = s.rc, s.study_rc
    within = sum(abs(rc[r][m] / study_rc[r][m] - 1) <= 0.30 for r in ROADS for m in MODELS)
    return {"id": "rms_comp_within_30pct",
            "study": "RMS_comp table, section 6.4",
            "ours": f"{within} of 12 cells within +-30 %",
            "reproduced": _yn(within == 12, within > 0),
            "reason": " | ".join(f"{r}/{m} ({rc[r][m]:.0f} vs {study_rc[r][m]} N): {_cause(s, c, r, m)}"
                                 for r in ROADS for m in MODELS if abs(rc[r][m] / study_rc[r][m] - 1) > 0.30)
                      or "every cell within +-30 %"}


def _explanations(s: _Study) -> list[str]:
    """Why our numbers differ (every number computed)."""
    from models.optimised_gains import INFO
    from models.whitebox import A_ANN, WhiteboxParams

    passive = s.passive
    modes = vehicle_modes()
    wb = WhiteboxParams()
    return ["## Why our numbers differ", "",
            "- **Curves.** The measured Öhlins hard/soft curves and the DAF 95 curve are not in the study; ours are "
            "bleed/blow-off/restriction laws through the study's blow-off targets, the Öhlins curves derived from the "
            "§6.5 polarity (`models/curves.py`).",
            f"- **Air spring.** Figure 41 is missing; our polytropic air spring gives {modes[0]:.2f} Hz / "
            f"{modes[1]:.1f} Hz chassis/axle modes (driver {modes[2]:.1f} Hz, linearised). Its stiffness sets how much "
            "of the road reaches the damper, hence the RMS forces on the brick and hump.",
            "- **Stochastic road.** Neither filter nor level is given; the level was calibrated so the passive RMS "
            f"force is the study's 2090 N (ours {passive['stochastic']['F']:.0f} N). The passive driver acceleration "
            f"({passive['stochastic']['a']:.3f} m/s^2 against 0.540) is then an independent check.",
            f"- **Hump window.** The study's hump values are over 0-6 s; ours over the same window: "
            f"{passive['hump']['a']:.2f} m/s^2 and {passive['hump']['F']:.0f} N.",
            "- **Tuning.** One tuning for every valve, as the study: gains optimised on the nominal valve "
            f"({INFO.get(('nominal', 1e-4), {}).get('evaluations', '?')} evaluations; objective in "
            "`models/optimised_gains.py`). Per-valve tuning is an option (`controller.tuning_valve`).",
            f"- **White-box blow-off.** With the study's p_b and p_r on the piston annulus the white-box damper's "
            f"blow-off forces are {A_ANN * wb.p_b:.0f} N and {A_ANN * wb.p_r:.0f} N, not the 2500/8000 N targets "
            "(`models/whitebox.py`)."]


def _json_tables(s: _Study, d: _DriverView) -> dict:
    """The tables of ``report.json``: each cell ``{"ours", "study"}``."""
    rc, study_rc, passive, zn, drv = s.rc, s.study_rc, s.passive, s.zn, d.drv
    return {
        "rms_comp": {road: {m: _cell(rc[road][m], study_rc[road][m]) for m in MODELS} for road in ROADS},
        "rms_force": {road: _cell(passive[road]["F"], STUDY["rms_F_d_passive"][road]) for road in ROADS},
        "rms_driver": {road: _cell(passive[road]["a"], STUDY["rms_a_d_passive"][road]) for road in ROADS},
        "zn_only": {"stochastic": {m: _cell(zn[m].metrics["rms_comp"], STUDY["zn_stochastic"][m]) for m in MODELS}},
        "driver_lag": {label: [_cell(drv[label][k], STUDY["driver_fast"][k] if label == "fast" else None)
                               for k in range(6)] for label in ("fast", "slow")},
    }


def study_report(out: Path, scenario_dir: Path | None = None, progress=print, quick: bool = False) -> Path:
    """Run the study scenarios and identification tests; write ``out/report.md``, ``out/report.json``, figures.

    ``quick`` shortens every controlled run to 2 s (for the test suite; the numbers are
    then not the study's comparison).
    """
    t_start = time.perf_counter()
    out = Path(out)
    fig = out / "figures"
    fig.mkdir(parents=True, exist_ok=True)
    sdir = Path(scenario_dir or REPO_ROOT / "scenarios")
    s = _run_study(sdir, quick, progress)

    L = _header(s, quick)
    L += _passive_section(s)
    causes = _causes(s)
    L += _tracking_section(s, causes)
    L += _zn_section(s)
    driver = _driver_view(s)
    L += _driver_section(s, driver)
    L += _figures_section(s, fig)
    L += _identification_section(fig, progress)
    conclusions = (_conclusions_models(s, causes) + _conclusions_loop(s, driver)
                   + [_conclusion_cells(s, causes)])
    L += ["## The study's conclusions, one row each", "",
          _table(["conclusion", "study", "ours", "reproduced", "reason"],
                 [[c["id"], c["study"], c["ours"], c["reproduced"], c["reason"]] for c in conclusions]), ""]
    L += _explanations(s)
    L += ["", f"Report generated in {time.perf_counter() - t_start:.0f} s."]
    path = out / "report.md"
    path.write_text("\n".join(L) + "\n")
    (out / "report.json").write_text(json.dumps({"tables": _json_tables(s, driver), "conclusions": conclusions,
                                                 "quick": quick}, indent=2))
    return path

"""Rig records from damper physics that the discrepancy workflow does NOT contain.

Used to score ``cosim diagnose`` honestly: nothing here imports the fitting code or our
damper model (``models.damper``, ``models.effects``, ``cosim.workflows.baseline``). The equations
differ on purpose from the catalogue's forms:

* **table damper** - asymmetric bleed / blow-off law per branch whose *parameters* are
  interpolated by the valve state (so the force is not linear in the setting, unlike
  [39]): rebound ``F = F_b (s/v_b)^2`` for ``s < v_b``, then ``F_b + c_bo (s - v_b)``;
  compression the same with its own ``F_b``, ``v_b``, ``c_bo`` (about 0.6 of rebound).
  The valve is a continuous first-order lag (integrated at 20 kHz or more) on the scaled
  voltage ``(u - 0.5)/2.5``, clipped to [0, 1]; the voltage switches at arbitrary
  instants, not on the record's sample grid.
* **knee damper** (``geometric``) - a smooth knee whose force grows geometrically with
  the setting while the knee moves to lower speed, so the force is far from linear in the
  setting, driven by a voltage held at **continuous random levels** (0.5-3 V, 0.1-0.8 s
  dwell) instead of a few: rebound ``F = F_k tanh(s / v_k) + c s``, compression
  ``r_c (F_k (1 - exp(-s / v_k)) + c s)``, with ``F_k = F_k0 m_F^f`` (``m_F`` 3-5),
  ``v_k = v_k0 m_v^f`` (``m_v`` 0.25-0.45), ``c = c0 (1 + m_c f)``; first-order valve as above.
  Takes ``coulomb_friction``, ``gas_spring`` and ``valve_dead_time``.
* **white-box damper** - our ``WhiteboxDamper`` FMU (monotube [32]-[38], isothermal gas
  law with the gas temperature dynamics [33]) replayed on the ``Rig`` FMU through the
  master at 0.1 ms, near the end of the stroke so its gas spring shows: that gas spring
  is part of the physics, so ``gas_spring`` is always in the expected set.

Hidden effects, each in an independent form:

* ``coulomb_friction`` - ``F_c (2/pi) atan(v / v_s)`` (not tanh);
* ``gas_spring`` - polytropic, ``p0 A (L/(L - q))^1.2`` (not isothermal);
* ``oil_compressibility`` - a series compliance: an oil column spring ``k_s`` in series with
  the valve's damping curve, exact (``dF/dt = k_s (v - w)``, ``F = F_static(w)`` at the element's
  own velocity ``w``; backward Euler on the fine grid, bracketed Newton on the closed-form curve):
  the force lags with a time constant that follows the curve's slope between ``w`` and ``v``
  (not a constant lag). Until 2026-12-18 this was a lag ``c_local(v) / k_s`` with the slope at
  the stroke velocity, the same linearisation the fitting model then made; an independent
  generator's exact spring showed the two differ (0.020 against 0.0013 nrmse with the true
  curves), and the force cannot snap to the static curve at a reversal as that lag let it.
  ``k_s = beta A^2 / V`` of an oil column with
  entrained air: ``beta`` 0.1-1 GPa, annulus ``A = 1.4e-3 m^2``, ``V = 0.2e-3 m^3`` give
  1.5e6-1.5e7 N/m (drawn log-uniform in 1e6-1e7);
* ``hysteresis`` - Bouc-Wen with n = 2 (not Dahl);
* ``valve_dead_time`` - a continuous delay of the voltage;
* ``valve_second_order`` - a continuous second-order valve;
* ``thermal_fade`` - an oil temperature ODE driven by the dissipated power and the
  hydraulic force scaled by ``exp(-beta (T - T0))``;
* outside the catalogue: ``mount_resonance`` - the load cell sees the force through a
  35 Hz lightly damped mount (second-order low-pass).

Effect sizes: the additive effects are scaled to a drawn effect-to-base force ratio
``rms(F_with - F_without) / std(F_without)`` (log-uniform in 0.05-0.8); for the
dynamic ones a parameter is drawn and the realised ratio is reported.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

TABLE_EFFECTS = ("coulomb_friction", "gas_spring", "oil_compressibility", "hysteresis", "valve_dead_time",
                 "valve_second_order", "thermal_fade")
WHITEBOX_EFFECTS = ("coulomb_friction", "oil_compressibility", "hysteresis")


@dataclass
class Spec:
    damper: str = "table"  # table | geometric | whitebox
    effects: tuple = ()
    outside: str | None = None  # mount_resonance
    excitation: str = "random"  # random | sweep | vda | steps
    fs: float = 1000.0
    noise: float = 0.01
    seed: int = 0
    duration: float = 20.0

    @property
    def label(self) -> str:
        e = "+".join(self.effects) or "none"
        if self.outside:
            e += f"+{self.outside}"
        return f"{self.damper}/{e}/{self.excitation}/{self.fs:.0f}Hz/{100 * self.noise:.1f}%/s{self.seed}"


@dataclass
class Truth:
    spec: Spec
    path: Path
    expected: frozenset  # the catalogue effects the workflow should name
    noise_nrmse: float  # the added noise as nrmse (std of the noise / std of the recorded force)
    ratios: dict = field(default_factory=dict)
    params: dict = field(default_factory=dict)


# ------------------------------------------------------------------------------------------ excitation
def _excitation(spec: Spec, rng, fs_int: float):
    from scipy.signal import butter, sosfiltfilt

    n = int(round(spec.duration * fs_int)) + 1
    t = np.arange(n) / fs_int
    v_amp = rng.uniform(0.12, 0.25)
    if spec.excitation == "random":
        # filtered on a 5 s longer noise at each end, then cut: filtfilt's edge transient (a start with the
        # velocity at 8-10x its later spread, which set the whitebox record's stroke scale) is left outside
        pad = int(5.0 * fs_int)
        sos = butter(3, [0.5, 15.0], btype="band", fs=fs_int, output="sos")
        v = sosfiltfilt(sos, rng.normal(size=n + 2 * pad))[pad:pad + n]
        v *= v_amp / np.std(v)
    elif spec.excitation == "sweep":
        f0, f1 = 0.5, 12.0
        ph = 2 * np.pi * (f0 * t + (f1 - f0) * t ** 2 / (2 * spec.duration))
        v = 1.4 * v_amp * np.cos(ph)
    elif spec.excitation == "vda":
        v = np.zeros(n)
        seg = 2.0
        for k in range(int(math.ceil(spec.duration / seg))):
            sl = (t >= k * seg) & (t < (k + 1) * seg)
            fr = rng.choice([0.7, 1.4, 2.1, 2.8, 4.2, 5.6])
            amp = rng.uniform(0.6, 1.8) * v_amp
            v[sl] = amp * np.sin(2 * np.pi * fr * (t[sl] - k * seg))
        sos = butter(2, 25.0, fs=fs_int, output="sos")
        v = sosfiltfilt(sos, v)
    elif spec.excitation == "steps":
        v = 1.5 * v_amp * np.sin(2 * np.pi * 1.3 * t) + 0.4 * v_amp * np.sin(2 * np.pi * 4.1 * t + 1.0)
    else:
        raise ValueError(spec.excitation)
    # no drift: the stroke is the integral of a velocity without content below 0.2 Hz
    v = v - sosfiltfilt(butter(2, 0.2, fs=fs_int, output="sos"), v)
    q = np.cumsum(v) / fs_int
    q -= np.mean(q)
    # voltage: switches at random instants
    u = np.empty(n)
    k = 0
    levels = (0.5, 3.0) if spec.excitation in ("random", "sweep") else (0.5, 1.2, 2.0, 3.0)
    dwell = (0.2, 0.8) if spec.excitation != "steps" else (0.08, 0.3)
    lev = levels[0]
    while k < n:
        d = int(rng.uniform(*dwell) * fs_int)
        u[k:k + d] = lev
        k += d
        lev = rng.choice([x for x in levels if x != lev])
    return t, q, v, u


# ------------------------------------------------------------------------------------------ table damper
@dataclass
class Branch:
    F_b: tuple  # (soft, hard) [N]
    v_b: tuple  # [m/s]
    c_bo: tuple  # [N s/m]

    def force(self, s, f):
        F_b = self.F_b[0] + f * (self.F_b[1] - self.F_b[0])
        v_b = self.v_b[0] + f * (self.v_b[1] - self.v_b[0])
        c = self.c_bo[0] + f * (self.c_bo[1] - self.c_bo[0])
        return np.where(s < v_b, F_b * (s / v_b) ** 2, F_b + c * (s - v_b))

    def slope(self, s, f):
        F_b = self.F_b[0] + f * (self.F_b[1] - self.F_b[0])
        v_b = self.v_b[0] + f * (self.v_b[1] - self.v_b[0])
        c = self.c_bo[0] + f * (self.c_bo[1] - self.c_bo[0])
        return np.where(s < v_b, 2 * F_b * s / v_b ** 2, c)


def _table_damper(rng):
    reb = Branch((rng.uniform(150, 450), rng.uniform(1500, 3000)), (rng.uniform(0.06, 0.08), rng.uniform(0.06, 0.08)),
                 (rng.uniform(600, 1500), rng.uniform(3000, 6000)))
    k = rng.uniform(0.5, 0.7)
    com = Branch((k * reb.F_b[0], k * reb.F_b[1]), (rng.uniform(0.06, 0.08), rng.uniform(0.06, 0.08)),
                 (k * reb.c_bo[0], k * reb.c_bo[1]))
    return reb, com


def _static(reb, com, v, f):
    s = np.abs(v)
    return np.where(v >= 0, com.force(s, f), -reb.force(s, f))


def _slope(reb, com, v, f):
    s = np.abs(v)
    return np.where(v >= 0, com.slope(s, f), reb.slope(s, f))


def _valve(t, u, tau, zeta=None, t_d=0.0):
    """Continuous valve on the scaled voltage, integrated on the fine grid ``t`` (exact for the fine ZOH)."""
    from scipy.signal import cont2discrete, lfilter

    h = t[1] - t[0]
    w = np.clip((u - 0.5) / 2.5, 0.0, 1.0)
    if t_d > 0:
        w = np.interp(t - t_d, t, w, left=w[0])
    if zeta is None:
        a = math.exp(-h / tau)
        return lfilter([1 - a], [1, -a], w - w[0]) + w[0]
    wn = 1.0 / tau
    num, den, _ = cont2discrete(([wn ** 2], [1, 2 * zeta * wn, wn ** 2]), h, method="zoh")
    return lfilter(num[0], den, w - w[0]) + w[0]


def _bouc_wen(q, rho):
    """Bouc-Wen z [-] with n = 2, A = 1, beta = gamma = 0.5: dz/dq = rho (1 - (0.5 sign(dq z) + 0.5) z^2)."""
    dq = np.diff(q).tolist()
    z = [0.0] * len(q)
    zk = 0.0
    for k, d in enumerate(dq):
        zk += rho * (d - 0.5 * abs(d) * zk * abs(zk) - 0.5 * d * zk * zk)
        z[k + 1] = zk
    return np.array(z)


def _compliant(F_static, slope, h, k_s):
    """Series compliance: dF/dt = (F_static - F) k_s / c_local, c_local = max(slope, 500 N s/m)."""
    tau = np.clip(np.maximum(slope, 500.0) / k_s, 2e-4, 0.05)
    a = np.exp(-h / tau).tolist()
    Fs = F_static.tolist()
    out = [0.0] * len(Fs)
    Fk = Fs[0]
    for k in range(len(Fs)):
        Fk = a[k] * Fk + (1 - a[k]) * Fs[k]
        out[k] = Fk
    return np.array(out)


def _branch(br, s, f):
    """Force [N] and slope [N s/m] of one branch at speed ``s`` >= 0, setting ``f`` (scalar :meth:`Branch.force`)."""
    F_b = br.F_b[0] + f * (br.F_b[1] - br.F_b[0])
    v_b = br.v_b[0] + f * (br.v_b[1] - br.v_b[0])
    if s < v_b:
        return F_b * (s / v_b) ** 2, 2.0 * F_b * s / v_b ** 2
    c = br.c_bo[0] + f * (br.c_bo[1] - br.c_bo[0])
    return F_b + c * (s - v_b), c


def _series_spring(reb, com, v, f, h, k_s, g=None):
    """Oil column spring ``k_s`` [N/m] in series with the damping curve, exact: ``dF/dt = k_s (v - w)``,
    ``F = g phi(w, f)`` at the element's velocity ``w``; backward Euler per fine step, ``w`` by Newton kept in
    the bracket ``|w - w*| <= |G(w)| / (h k_s)`` (``G`` rises at least as ``h k_s``). ``g`` (n,) a fade factor."""
    hk = h * k_s
    vl, fl = v.tolist(), f.tolist()
    gl = [1.0] * len(vl) if g is None else list(map(float, g))

    def G(w, ff, gk, tgt):
        Fb, d = _branch(com, w, ff) if w >= 0 else _branch(reb, -w, ff)
        return (gk * Fb if w >= 0 else -gk * Fb) + hk * w - tgt, gk * d + hk

    w = vl[0]
    Fk = G(w, fl[0], gl[0], hk * w)[0]  # the static force at rest in the first sample's state
    out = [Fk]
    for k in range(1, len(vl)):
        tgt = Fk + hk * vl[k]
        Gw, dG = G(w, fl[k], gl[k], tgt)
        lo, hi = (w - Gw / hk, w) if Gw > 0 else (w, w - Gw / hk)
        for _ in range(60):
            if abs(Gw) < 1e-9 * (1.0 + abs(tgt)):
                break
            wn = w - Gw / dG
            if not lo < wn < hi:
                wn = 0.5 * (lo + hi)
            w = wn
            Gw, dG = G(w, fl[k], gl[k], tgt)
            if Gw > 0:
                hi = w
            else:
                lo = w
        Fk = tgt - hk * w
        out.append(Fk)
    return np.array(out)


def _fade(F_of, v, h, tau_th, beta_dT):
    """Oil temperature rise dT' = (P / C - dT / tau_th) with C set so the steady rise times beta is ``beta_dT``;
    the hydraulic force scales by exp(-beta dT). Returns (force, fade fraction at the end)."""
    F0 = F_of(np.ones_like(v))
    P = float(np.mean(np.abs(F0 * v)))
    C = P * tau_th / beta_dT  # in units where beta = 1
    Fl = F0.tolist()
    vl = v.tolist()
    out = [0.0] * len(Fl)
    dT = 0.0
    for k in range(len(Fl)):
        g = math.exp(-dT)
        Fk = Fl[k] * g
        out[k] = Fk
        dT += h * (Fk * vl[k] / C - dT / tau_th)
    return np.array(out), 1 - math.exp(-dT)


def _mount(F, h, fn=35.0, zeta=0.08):
    from scipy.signal import cont2discrete, lfilter

    wn = 2 * np.pi * fn
    num, den, _ = cont2discrete(([wn ** 2], [1, 2 * zeta * wn, wn ** 2]), h, method="bilinear")
    return lfilter(num[0], den, F - F[0]) + F[0]


def _ratio(rng):
    return float(math.exp(rng.uniform(math.log(0.05), math.log(0.8))))


GEOMETRIC_EFFECTS = ("coulomb_friction", "gas_spring", "valve_dead_time")


def _level_voltage(rng, t):
    """Voltage [V] held at uniform random levels in 0.5-3 V for 0.1-0.8 s each (switching off the sample grid)."""
    u = np.empty(len(t))
    fs = 1.0 / (t[1] - t[0])
    k = 0
    while k < len(t):
        d = max(1, int(rng.uniform(0.1, 0.8) * fs))
        u[k:k + d] = rng.uniform(0.5, 3.0)
        k += d
    return u


def _geometric_record(spec: Spec, rng, t, q, v, u):
    """The knee damper (module docstring) at the settings of a first-order valve; returns (F, params, ratios)."""
    bad = set(spec.effects) - set(GEOMETRIC_EFFECTS)
    if bad:
        raise ValueError(f"geometric records take {GEOMETRIC_EFFECTS}, not {sorted(bad)}")
    F_k0, m_F = rng.uniform(250.0, 400.0), rng.uniform(3.0, 5.0)
    v_k0, m_v = rng.uniform(0.2, 0.35), rng.uniform(0.25, 0.45)
    c0, m_c, r_c = rng.uniform(1200.0, 2000.0), rng.uniform(0.5, 1.5), rng.uniform(0.5, 0.7)
    tau = rng.uniform(0.003, 0.012)
    t_d = rng.uniform(0.006, 0.020) if "valve_dead_time" in spec.effects else 0.0

    def law(f):
        F_k, v_k, c = F_k0 * m_F ** f, v_k0 * m_v ** f, c0 * (1.0 + m_c * f)
        s = np.abs(v)
        return np.where(v >= 0, r_c * (F_k * (1.0 - np.exp(-s / v_k)) + c * s), -(F_k * np.tanh(s / v_k) + c * s))

    F0 = law(_valve(t, u, tau))
    std0 = float(np.std(F0))
    F = law(_valve(t, u, tau, None, t_d)) if t_d else F0.copy()
    params = {"tau": tau, "m_F": m_F, "m_v": m_v}
    ratios = {}
    if t_d:
        params["t_d"] = t_d
        ratios["valve_dead_time"] = float(np.std(F - F0) / std0)
    if "coulomb_friction" in spec.effects:
        r = _ratio(rng)
        v_s = rng.uniform(0.001, 0.005)
        shape = (2 / np.pi) * np.arctan(v / v_s)
        F = F + r * std0 / np.std(shape) * shape
        params.update(v_s=v_s)
        ratios["coulomb_friction"] = r
    if "gas_spring" in spec.effects:
        r = _ratio(rng)
        L = float(np.max(q)) * rng.uniform(1.5, 4.0)
        shape = (L / (L - q)) ** 1.2
        F = F + r * std0 / np.std(shape) * shape
        ratios["gas_spring"] = r
    return F, params, ratios


def _table_record(spec: Spec, rng, t, q, v, u):
    h = t[1] - t[0]
    reb, com = _table_damper(rng)
    tau = rng.uniform(0.004, 0.010)
    E = set(spec.effects)
    params, ratios = {"tau": tau}, {}
    t_d = rng.uniform(0.006, 0.020) if "valve_dead_time" in E else 0.0
    zeta = rng.uniform(0.2, 0.45) if "valve_second_order" in E else None
    f0 = _valve(t, u, tau)
    f = _valve(t, u, tau, zeta, t_d)
    if t_d:
        params["t_d"] = t_d
    if zeta is not None:
        params["zeta"] = zeta
    F_base0 = _static(reb, com, v, f0)
    std0 = float(np.std(F_base0))
    F_hyd = _static(reb, com, v, f)
    if "thermal_fade" in E:
        tau_th = rng.uniform(5.0, 20.0)
        F_hyd, frac = _fade(lambda g: _static(reb, com, v, f), v, h, tau_th, rng.uniform(0.15, 0.5))
        params.update(tau_th=tau_th, fade_at_end=frac)
    if "oil_compressibility" in E:
        k_s = float(np.exp(rng.uniform(np.log(1e6), np.log(1e7))))
        F_st = _static(reb, com, v, f)
        g = np.where(np.abs(F_st) > 1e-9, F_hyd / np.where(np.abs(F_st) > 1e-9, F_st, 1.0), 1.0)  # the fade's factor
        F_hyd = _series_spring(reb, com, v, f, h, k_s, g if "thermal_fade" in E else None)
        params["k_s"] = k_s
    F = F_hyd.copy()
    for e in ("valve_dead_time", "valve_second_order", "thermal_fade", "oil_compressibility"):
        if e in E:
            ratios[e] = None
    if "coulomb_friction" in E:
        r = _ratio(rng)
        v_s = rng.uniform(0.001, 0.005)
        shape = (2 / np.pi) * np.arctan(v / v_s)
        F_c = r * std0 / np.std(shape)
        F += F_c * shape
        params.update(F_c=F_c, v_s=v_s)
        ratios["coulomb_friction"] = r
    if "gas_spring" in E:
        r = _ratio(rng)
        L = float(np.max(q)) * rng.uniform(1.5, 4.0)  # gas column a few strokes long
        shape = (L / (L - q)) ** 1.2
        p0A = r * std0 / np.std(shape)
        F += p0A * shape
        params.update(p0A=p0A, L=L)
        ratios["gas_spring"] = r
    if "hysteresis" in E:
        r = _ratio(rng)
        rho = rng.uniform(300.0, 3000.0)
        z = _bouc_wen(q, rho)
        F_h = r * std0 / np.std(z)
        F += F_h * z
        params.update(F_h=F_h, rho=rho)
        ratios["hysteresis"] = r
    for e in list(ratios):
        if ratios[e] is None:
            ratios[e] = float(np.std(F_hyd - F_base0) / std0) if len(E & {"valve_dead_time", "valve_second_order",
                                                                           "thermal_fade", "oil_compressibility"}) == 1 else None
    return F, params, ratios


def _whitebox_record(spec: Spec, rng, t, q, v, out_dir: Path):
    """Our WhiteboxDamper FMU on the Rig FMU through the master at the fine step; q about 0.40 m from full extension."""
    from cosim.engine.master import simulate
    from cosim.engine.scenario import parse_scenario_text

    k = min(1.0, 0.025 / max(float(np.max(np.abs(q))), 1e-9))  # stay within 0.40 +/- 25 mm (end stop 0.439 m)
    q_abs = 0.40 + k * q
    v_abs = k * v
    csv = out_dir / "whitebox_stroke.csv"
    np.savetxt(csv, np.column_stack([t, q_abs, v_abs, np.zeros_like(t)]), delimiter=",",
               header="time,displacement,velocity,voltage", comments="", fmt="%.12g")
    h = float(t[1] - t[0])
    text = f"""
components:
  rig: {{fmu: Rig, parameters: {{mode: csv, csv_file: "{csv}"}}}}
  damper: {{fmu: WhiteboxDamper, parameters: {{n_parallel: 1, T_tube: 293.15}}}}
connections: [rig.q -> damper.q, rig.v -> damper.v]
experiment: {{start: 0.0, stop: {(len(t) - 1) * h!r}, step: {h!r}, algorithm: gauss-seidel, order: [rig, damper]}}
record: {{variables: [damper.F]}}
"""
    r = simulate(parse_scenario_text(text, name="whitebox_replay.yaml"))
    return np.asarray(r["damper.F"]), q_abs, v_abs


def generate(spec: Spec, out_dir: str | Path) -> Truth:
    """Write ``out_dir/record.csv`` (native CSV: time, displacement, velocity, voltage, force) for ``spec``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(1000 + spec.seed)
    fs_int = max(20000.0, 4 * spec.fs) if spec.damper in ("table", "geometric") else 10000.0
    t, q, v, u = _excitation(spec, rng, fs_int)
    params, ratios = {}, {}
    expected = set(spec.effects)
    if spec.damper == "table":
        F, params, ratios = _table_record(spec, rng, t, q, v, u)
    elif spec.damper == "geometric":
        u = _level_voltage(rng, t)
        F, params, ratios = _geometric_record(spec, rng, t, q, v, u)
    elif spec.damper == "whitebox":
        bad = set(spec.effects) - set(WHITEBOX_EFFECTS)
        if bad:
            raise ValueError(f"whitebox records take {WHITEBOX_EFFECTS}, not {sorted(bad)}")
        F0, q, v = _whitebox_record(spec, rng, t, q, v, out_dir)
        u = np.full_like(t, 1.5)
        std0 = float(np.std(F0))
        F = F0.copy()
        h = t[1] - t[0]
        if "oil_compressibility" in spec.effects:
            k_s = float(np.exp(rng.uniform(np.log(1e6), np.log(1e7))))
            F = _compliant(F0, np.full_like(F0, 3000.0), h, k_s)  # local damping slope taken as 3000 N s/m
            params["k_s"] = k_s
        if "coulomb_friction" in spec.effects:
            r_ = _ratio(rng)
            v_s = rng.uniform(0.001, 0.005)
            shape = (2 / np.pi) * np.arctan(v / v_s)
            F = F + r_ * std0 / np.std(shape) * shape
            ratios["coulomb_friction"] = r_
        if "hysteresis" in spec.effects:
            r_ = _ratio(rng)
            z = _bouc_wen(q, rng.uniform(300.0, 3000.0))
            F = F + r_ * std0 / np.std(z) * z
            ratios["hysteresis"] = r_
        expected.add("gas_spring")
    else:
        raise ValueError(spec.damper)
    if spec.outside == "mount_resonance":
        F = _mount(F, t[1] - t[0])
    elif spec.outside is not None:
        raise ValueError(spec.outside)
    step = int(round(fs_int / spec.fs))
    sl = slice(0, None, step)
    ts, qs, vs, us, Fs = t[sl], q[sl], v[sl], u[sl], F[sl]
    noise_std = spec.noise * float(np.std(Fs))
    noise = rng.normal(0.0, noise_std, len(Fs))
    Fs = Fs + noise
    path = out_dir / "record.csv"
    np.savetxt(path, np.column_stack([ts, qs, vs, us, Fs]), delimiter=",",
               header="time,displacement,velocity,voltage,force", comments="", fmt="%.10g")
    # the noise as the workflow sees it: after its decimation to about 1 kHz
    k = int(spec.fs // 1000.0) if spec.fs > 1500.0 else 1
    noise_nrmse = float(np.std(noise[::k]) / np.std(Fs[::k]))
    return Truth(spec, path, frozenset(expected), noise_nrmse, ratios, params)


def score(truth: Truth, rep: dict) -> dict:
    """One row of the score table: named set right, false effect, final nrmse against 1.5x the true noise."""
    family = {"field_hysteresis": "hysteresis", "bouc_wen": "hysteresis", "oil_compliance": "oil_compressibility"}
    named = {family.get(e, e) for e in rep["effects_added"]}
    right = named == set(truth.expected) and (truth.spec.outside is None or rep["unexplained"])
    in_cat = truth.spec.outside is None
    return {"record": truth.spec.label, "expected": sorted(truth.expected), "named": sorted(named),
            "right": bool(right), "false_effect": bool(named - set(truth.expected)),
            "unexplained": bool(rep["unexplained"]),
            "baseline_nrmse": rep["baseline"]["nrmse"], "final_nrmse": rep["final"]["nrmse"],
            "noise_nrmse": truth.noise_nrmse, "estimated_floor": rep["noise_floor_nrmse"],
            "final_over_noise": rep["final"]["nrmse"] / truth.noise_nrmse,
            "final_ok": bool(rep["final"]["nrmse"] <= 1.5 * truth.noise_nrmse) if in_cat else None,
            "ratios": truth.ratios, "wall_time_s": rep["wall_time_s"]}

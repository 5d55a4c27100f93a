"""Independent generator of 20 s damper-rig records (own physics, written blind).

Sign convention: v, x > 0 in compression; F > 0 resists compression.

Base hydraulic law (static, per valve setting u in [0,1]):
  rebound (v<0), s=|v|:    f_r = F_k(u) tanh(s/v_k(u)) + c_bo(u) s
  compression (v>0):        f_c = r_c [ 2 F_k(u) (sqrt(1+s/v_k(u)) - 1) + c_bo(u) s ]
  F_k(u) = F_k0 * m_F**u   (geometric, not a linear blend)   soft 300 N -> hard ~1200 N
  v_k(u) = v_k0 * m_v**u   (knee moves to lower speed when hard)
  c_bo(u) = c0 (1 + m_c u)
Valve: u = first-order lag (tau 3-12 ms) of clip((V-0.5)/2.5, 0, 1); optional pure dead time.

Hidden effects (own forms):
  coulomb     : Stribeck  F = tanh(v/1e-3) (Fc + (Fs-Fc) exp(-(v/vs)^2)), Fs = 1.5 Fc
  gas_spring  : polytropic accumulator F = p0 A (L/(L - x))^n   (includes the preload p0 A)
  hysteresis  : Bouc-Wen in stroke, dz/dt = (v/z0)(1 - (0.5 + 0.5 sgn(z v))|z|^1.5), F = Fh z
  dead_time   : u driven by V(t - td), td 5-20 ms
  thermal     : dtheta/dt = (g P - theta)/tau_T, P = F_hyd v ; F_hyd *= exp(-a theta)
  compliance  : exact series spring: dF/dt = k (v - w), F = f_static(w, u), backward Euler
                solved with Newton on w each fine step.
"""
import json
import math
import sys

import numpy as np
from scipy.signal import lfilter

FS_FINE = 20000
T_REC = 20.0


def params(rng):
    return dict(F_k0=rng.uniform(250, 400), m_F=rng.uniform(3.0, 5.0),
                v_k0=rng.uniform(0.2, 0.35), m_v=rng.uniform(0.25, 0.45),
                c0=rng.uniform(1200, 2000), m_c=rng.uniform(0.5, 1.5),
                r_c=rng.uniform(0.5, 0.7), tau_v=rng.uniform(0.003, 0.012))


def f_static(v, u, p):
    """vectorised static force and its dv derivative."""
    v = np.asarray(v, float)
    u = np.asarray(u, float)
    Fk = p['F_k0'] * p['m_F'] ** u
    vk = p['v_k0'] * p['m_v'] ** u
    cb = p['c0'] * (1 + p['m_c'] * u)
    s = np.abs(v)
    fr = Fk * np.tanh(s / vk) + cb * s
    fc = p['r_c'] * (2 * Fk * (np.sqrt(1 + s / vk) - 1) + cb * s)
    dfr = Fk / vk / np.cosh(s / vk) ** 2 + cb
    dfc = p['r_c'] * (Fk / vk / np.sqrt(1 + s / vk) + cb)
    F = np.where(v >= 0, fc, -fr)
    dF = np.where(v >= 0, dfc, dfr)
    return F, dF


def f_static_scalar(v, Fk, vk, cb, rc):
    if v >= 0:
        q = math.sqrt(1 + v / vk)
        return rc * (2 * Fk * (q - 1) + cb * v), rc * (Fk / vk / q + cb)
    s = -v
    t = math.tanh(s / vk)
    return -(Fk * t + cb * s), Fk / vk * (1 - t * t) + cb


def voltage_signal(rng, t):
    V = np.empty_like(t)
    i = 0
    n = len(t)
    dt = t[1] - t[0]
    while i < n:
        dwell = rng.uniform(0.1, 0.8)
        m = int(dwell / dt)
        V[i:i + m] = rng.uniform(0.5, 3.0)
        i += m
    return V


def excitation(rng, kind, t):
    dt = t[1] - t[0]
    n = len(t)
    if kind == 'random':
        rms = rng.uniform(0.1, 0.25)
        X = np.fft.rfft(rng.standard_normal(n))
        f = np.fft.rfftfreq(n, dt)
        X[(f < 0.5) | (f > 15)] = 0
        v = np.fft.irfft(X, n)
        v *= rms / v.std()
        # displacement: exact spectral integral (zero-mean, no drift)
        Xv = np.fft.rfft(v)
        Xx = np.zeros_like(Xv)
        Xx[1:] = Xv[1:] / (2j * np.pi * f[1:])
        x = np.fft.irfft(Xx, n)
        return x, v, dict(kind=kind, rms=rms)
    if kind == 'sweep':
        f0, f1 = 0.5, 12.0
        T = t[-1]
        finst = f0 * (f1 / f0) ** (t / T)
        phi = 2 * np.pi * np.cumsum(finst) * dt
        Vamp = rng.uniform(0.25, 0.5)
        amp_x = np.minimum(Vamp / (2 * np.pi * finst), 0.05)
        x = amp_x * np.sin(phi)
        v = np.gradient(x, dt)
        return x, v, dict(kind=kind, vamp=Vamp)
    if kind == 'segments':
        x = np.zeros(n)
        seg = int(2.0 / dt)
        specs = []
        for k in range(0, n, seg):
            fr = rng.choice([0.5, 1, 1.5, 2, 3, 4, 6, 8, 10, 12])
            va = rng.uniform(0.05, 0.5)
            ax = min(va / (2 * np.pi * fr), 0.05)
            tt = t[k:k + seg] - t[k]
            # Hann-tapered ends avoid jumps between segments
            w = np.ones_like(tt)
            r = int(0.1 / dt)
            w[:r] = 0.5 - 0.5 * np.cos(np.pi * np.arange(r) / r)
            w[-r:] = w[:r][::-1]
            x[k:k + seg] = ax * np.sin(2 * np.pi * fr * tt) * w
            specs.append((float(fr), round(float(va), 3)))
        v = np.gradient(x, dt)
        return x, v, dict(kind=kind, segs=specs)
    raise ValueError(kind)


def lag(target, tau, dt):
    a = math.exp(-dt / tau)
    return lfilter([1 - a], [1, -a], target, zi=[a * target[0]])[0]


def simulate(p, x, v, V, t, eff, dt):
    """eff: dict of effect parameters. Returns total force and the hydraulic force."""
    ustar = np.clip((V - 0.5) / 2.5, 0, 1)
    if 'valve_dead_time' in eff:
        nd = int(round(eff['valve_dead_time']['td'] / dt))
        ustar = np.concatenate([np.full(nd, ustar[0]), ustar[:-nd]])
    u = lag(ustar, p['tau_v'], dt)
    Fk = p['F_k0'] * p['m_F'] ** u
    vk = p['v_k0'] * p['m_v'] ** u
    cb = p['c0'] * (1 + p['m_c'] * u)
    comp = eff.get('oil_compliance')
    th = eff.get('thermal_fade')
    if comp is None and th is None:
        Fh, _ = f_static(v, u, p)
    else:
        n = len(v)
        Fh = np.empty(n)
        rc = p['r_c']
        theta = 0.0
        if comp is not None:
            k = comp['k']
            F = f_static_scalar(v[0], Fk[0], vk[0], cb[0], rc)[0]
            w = v[0]
        for i in range(n):
            sc = math.exp(-th['a'] * theta) if th is not None else 1.0
            if comp is not None:
                # backward Euler: sc*f(w) = F_prev + dt k (v - w), Newton on w
                rhs0 = F + dt * k * v[i]
                for _ in range(30):
                    fw, dfw = f_static_scalar(w, Fk[i], vk[i], cb[i], rc)
                    g = sc * fw + dt * k * w - rhs0
                    dw = g / (sc * dfw + dt * k)
                    w -= dw
                    if abs(dw) < 1e-12:
                        break
                F = sc * f_static_scalar(w, Fk[i], vk[i], cb[i], rc)[0]
                Fi = F
            else:
                Fi = sc * f_static_scalar(v[i], Fk[i], vk[i], cb[i], rc)[0]
            Fh[i] = Fi
            if th is not None:
                P = Fi * v[i]
                theta += dt * (th['g'] * P - theta) / th['tau']
    Ftot = Fh.copy()
    if 'coulomb_friction' in eff:
        c = eff['coulomb_friction']
        Ftot += np.tanh(v / 1e-3) * (c['Fc'] + 0.5 * c['Fc'] * np.exp(-(v / c['vs']) ** 2))
    if 'gas_spring' in eff:
        g = eff['gas_spring']
        Ftot += g['p0A'] * (g['L'] / (g['L'] - x)) ** g['n']
    if 'hysteresis' in eff:
        h = eff['hysteresis']
        z = 0.0
        zs = np.empty(len(v))
        z0 = h['z0']
        for i in range(len(v)):
            vi = v[i]
            dz = dt * vi / z0
            if z * vi > 0:
                dz *= 1.0 - abs(z) ** 1.5
            z += dz
            z = max(-1.0, min(1.0, z))
            zs[i] = z
        Ftot += h['Fh'] * zs
    return Ftot, Fh


def make(seed, effects, kind, fs, noise_frac, size=None, out=None, k_oil=None):
    rng = np.random.default_rng(seed)
    dt = 1 / FS_FINE
    t = np.arange(int(T_REC * FS_FINE)) * dt
    p = params(rng)
    x, v, exc = excitation(rng, kind, t)
    V = voltage_signal(rng, t)
    F0, _ = simulate(p, x, v, V, t, {}, dt)
    sd0 = F0.std()
    eff = {}
    sizes = {}
    for e in effects:
        target = size[e] if size and e in size else rng.uniform(0.1, 0.6)
        if e == 'coulomb_friction':
            eff[e] = dict(Fc=1.0, vs=rng.uniform(0.005, 0.03))
        elif e == 'gas_spring':
            eff[e] = dict(p0A=1.0, L=rng.uniform(0.1, 0.25), n=rng.uniform(1.05, 1.35))
        elif e == 'hysteresis':
            eff[e] = dict(Fh=1.0, z0=rng.uniform(0.004, 0.012))
        elif e == 'valve_dead_time':
            eff[e] = dict(td=rng.uniform(0.005, 0.02))
        elif e == 'thermal_fade':
            eff[e] = dict(a=1.0, g=1.0, tau=rng.uniform(5, 30))
        elif e == 'oil_compliance':
            eff[e] = dict(k=10 ** rng.uniform(6, 7))
            if k_oil:
                eff[e]['k'] = k_oil
        sizes[e] = target
    # scale additive effects to their target std (their std is linear in the gain)
    for e, key in (('coulomb_friction', 'Fc'), ('gas_spring', 'p0A'), ('hysteresis', 'Fh')):
        if e in eff:
            alone, _ = simulate(p, x, v, V, t, {e: eff[e]}, dt)
            eff[e][key] = sizes[e] * sd0 / (alone - F0).std()
    if 'thermal_fade' in eff:
        # theta in K: g = K per W at steady state; a per K. fix g so that mean power gives ~40 K
        Pm = np.mean(F0 * v)
        eff['thermal_fade']['g'] = 40.0 / max(Pm, 1e-6)
        a = 0.005
        for _ in range(4):
            eff['thermal_fade']['a'] = a
            Ft, _ = simulate(p, x, v, V, t, {'thermal_fade': eff['thermal_fade']}, dt)
            r = (Ft - F0).std() / sd0
            a *= sizes['thermal_fade'] / max(r, 1e-9)
        eff['thermal_fade']['a'] = a
    Ft, Fh = simulate(p, x, v, V, t, eff, dt)
    actual = {}
    for e in eff:
        alone, _ = simulate(p, x, v, V, t, {e: eff[e]}, dt)
        actual[e] = float((alone - F0).std() / sd0)
    step = FS_FINE // fs
    idx = np.arange(0, len(t), step)
    Fs_ = Ft[idx]
    noise = rng.standard_normal(len(idx)) * noise_frac * Fs_.std()
    Fm = Fs_ + noise
    k = int(fs // 1000) if fs > 1500 else 1
    noise_nrmse = float(noise[::k].std() / Fm[::k].std())
    if out:
        arr = np.column_stack([t[idx], x[idx], v[idx], V[idx], Fm])
        np.savetxt(out, arr, delimiter=',', header='time,displacement,velocity,voltage,force',
                   comments='', fmt='%.9g')
    # passivity check of the total force (gas preload may violate F v >= 0 trivially)
    spec = dict(seed=seed, effects=effects, kind=kind, fs=fs, noise_frac=noise_frac,
                exc=exc, params=p, eff=eff, effect_size_actual=actual,
                base_std=float(sd0), noise_nrmse=noise_nrmse)
    return spec


if __name__ == '__main__':
    a = json.loads(sys.argv[1])
    spec = make(a['seed'], a['effects'], a['kind'], a['fs'], a['noise'], a.get('size'), a['out'], a.get('k'))
    print(json.dumps(spec, default=float))

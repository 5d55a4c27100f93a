"""Series-compliance polish: the tables, amplitudes and ``k_oil`` fitted together, through the slope.

With the ``oil_compliance`` variant the lag's time constant is the tables' own local slope over the
oil column stiffness, ``tau = max(c(v, f), C_FLOOR) / k_oil`` (:mod:`models.effects`), so the force
is not linear in the tables. :meth:`cosim.workflows.baseline.Model.solve_linear` handles that by a
fixed point (tables fitted with the slope of the previous pass), which is cheap but settles on
tables whose slopes make a poor lag: a flat segment (no lag) beside a spike (a long one) fits the
force about as well. This module minimises the same least-squares cost directly, by Gauss-Newton
(:func:`scipy.optimize.least_squares`, bounded trust region) with the exact Jacobian of the
sub-stepped lag::

    y_j = a_j y_{j-1} + (1 - a_j) x_j,   a_j = exp(-h_sub k_oil / max(c_j, C_FLOOR))
    dy_j = a_j dy_{j-1} + (y_{j-1} - x_j) da_j
    da_j/dc_j = -a_j ln(a_j) / c_j  (0 at the floor),   da_j/d ln k_oil = a_j ln(a_j)

``x_j`` the tables' force at sub-step ``j`` (times the fade factor), ``c_j`` their slope there. The
parameters' Jacobian is the lagged table columns (the force's direct dependence) plus that
sensitivity through ``c``; the effect amplitudes keep their columns. Same equations, sub-steps and
bounds as the FMU, so the result is what the written damper FMU computes.
"""
from __future__ import annotations

import numpy as np

#: least-squares evaluations of the polish (each one build of the lagged columns)
POLISH_NFEV = 25


def lag_sensitivity(model, p: np.ndarray, f: np.ndarray, g, k_oil: float, Y: np.ndarray, ntab: int):
    """Sensitivity of the lagged table force ``Y`` (n,) to the table parameters through the slope, (n, ntab),
    and to ``ln k_oil``, (n,). ``p`` the linear parameters (tables first), ``f`` (n,) the setting, ``g`` (n,)
    the fade factor or None."""
    from models.effects import C_FLOOR, lag_affine, oil_substeps, substep_points

    from .baseline import block_weights

    rec, kn = model.rec, model.knots
    N = oil_substeps(rec.h)
    v_sub, f_sub = substep_points(rec.v, N), substep_points(f, N)
    n1, K = len(rec.v) - 1, len(kn)
    seg = np.clip(np.searchsorted(kn, v_sub, side="right") - 1, 0, K - 2)
    dk = np.diff(kn)
    blocks = block_weights(f_sub, model.has_valve, model.mid)
    ns2 = (ntab - 1) // len(blocks)
    Fx = np.zeros(v_sub.shape)
    c = np.zeros(v_sub.shape)
    SR = np.diff(model.M, axis=0) / dk[:, None]  # (K-1, 1 + ns2): segment slope per parameter
    for b, wb in enumerate(blocks):
        T = model.M @ np.concatenate([[p[0]], p[1 + b * ns2:1 + (b + 1) * ns2]])
        s = np.diff(T) / dk
        Fx += wb * (T[seg] + s[seg] * (v_sub - kn[seg]))
        c += wb * s[seg]
    if g is not None:
        Fx = Fx * g[1:, None]
    hs = rec.h / N
    cf = np.maximum(c, C_FLOOR)
    a = np.exp(-hs * k_oil / cf)
    la = np.log(np.maximum(a, 1e-300))
    # the lag's state before each sub-step, from the state at the previous sample
    y = Y[:-1].copy()
    q = np.empty_like(a)
    for j in range(N):
        q[:, j] = (y - Fx[:, j]) * a[:, j] * la[:, j]
        y = a[:, j] * y + (1.0 - a[:, j]) * Fx[:, j]
    tail = np.concatenate([np.cumprod(a[:, ::-1], axis=1)[:, ::-1][:, 1:], np.ones((n1, 1))], axis=1)
    a_tot = np.prod(a, axis=1)
    sig = np.where(c > C_FLOOR, -q / cf, 0.0) * tail  # weight of dc_j in dy at the sample's end
    flat = (np.arange(n1)[:, None] * (K - 1) + seg).ravel()
    cols = [np.zeros((n1, 1))]
    for wb in blocks:
        S = np.bincount(flat, (sig * wb).ravel(), minlength=n1 * (K - 1)).reshape(n1, K - 1)
        cols.append(S @ SR[:, 1:])
    Bd = np.hstack(cols + [np.sum(q * tail, axis=1)[:, None]])
    D = lag_affine(np.zeros(Bd.shape[1]), Bd, a_tot)
    return D[:, :ntab], D[:, ntab], y


def polish(model, effects: tuple, nl: dict, p0: np.ndarray, f: np.ndarray, free_k: bool = True,
           nfev: int = POLISH_NFEV):
    """Least squares of the compliance model over the linear parameters (and ``ln k_oil`` when ``free_k``),
    started from the fixed point's ``p0`` with its setting ``f`` (n,). Returns ``(p, nl)``, ``nl`` with the
    polished ``k_oil``. The other nonlinear parameters keep their values (freeing a thermal fade's two here
    did not help on the score's compliance + fade record: 4.72x against 4.57x the noise), and the fade's heat
    input is the hydraulic force of ``p0`` (it changes slowly)."""
    from scipy.optimize import least_squares

    from .baseline import COMPLIANCE_SMOOTH_WEIGHT, SMOOTH_WEIGHT, columns, n_table_params

    rec, n = model.rec, model.n_fit
    nl = dict(nl)
    kw = dict(WM=model.WM, has_valve=model.has_valve, mid=model.mid, u_valve=model.u_valve)
    _, names, F_prev = model.compliance_columns(effects, nl, p0, f)
    ntab = n_table_params(names)
    g = _fade(rec, nl, F_prev)
    lo, hi = model._bounds(names)
    m = len(names)
    pen = np.zeros((len(model.penalty), m))
    pen[:, :model.penalty.shape[1]] = np.sqrt(COMPLIANCE_SMOOTH_WEIGHT / SMOOTH_WEIGHT) * model.penalty
    std = model.std
    cache = {}
    extra = ["k_oil"] if free_k else []

    def build(x):
        key = x.tobytes()
        if key not in cache:
            cache.clear()
            nl_x = {**nl, **{nm: float(np.exp(xi)) for nm, xi in zip(extra, x[m:])}}
            A, _, _ = columns(rec, model.knots, model.M, model.lo_hi, effects, nl_x, F_prev, **kw,
                              c_slope=model.compliance_slope(x[:m], f))
            cache[key] = (A, A @ x[:m], nl_x)
        return cache[key]

    def resid(x):
        _, F, _ = build(x)
        return np.concatenate([(F[:n] - rec.F[:n]) / std, pen @ x[:m] / std])

    def jac(x):
        A, F, nl_x = build(x)
        p = x[:m]
        Dp, Dk, _ = lag_sensitivity(model, p, f, g, nl_x["k_oil"], A[:, :ntab] @ p[:ntab], ntab)
        J = A[:n].copy()
        J[:, :ntab] += Dp[:n]
        cols = [J] + ([Dk[:n, None]] if free_k else [])
        return np.vstack([np.hstack(cols), np.hstack([pen, np.zeros((len(pen), len(extra)))])]) / std

    bnds = [model.nl_bounds(nm) for nm in extra]
    xl = np.concatenate([lo, [np.log(b[0]) for b in bnds]])
    xh = np.concatenate([hi, [np.log(b[1]) for b in bnds]])
    x0 = np.clip(np.concatenate([p0, [np.log(nl[nm]) for nm in extra]]), xl, xh)
    r0 = resid(x0)
    try:
        sol = least_squares(resid, x0, jac=jac, bounds=(xl, xh), x_scale="jac", max_nfev=nfev, method="trf")
        x = sol.x if 2.0 * sol.cost < float(r0 @ r0) else x0
    except (ValueError, FloatingPointError, np.linalg.LinAlgError):
        x = x0
    nl.update({nm: float(np.exp(xi)) for nm, xi in zip(extra, x[m:])})
    return x[:m], nl


def _fade(rec, nl, F_prev):
    if F_prev is None:
        return None
    from models.effects import thermal_theta

    return 1.0 - thermal_theta(F_prev, rec.v, rec.h, nl["k_fade"], nl["tau_th"])

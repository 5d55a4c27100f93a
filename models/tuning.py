"""Ultimate gain and period of the force-tracking loop, for Ziegler-Nichols tuning [55].

The loop as the co-simulation implements it, per sample ``h``: the controller reads
the damper force of the previous sample, so with a proportional gain ``K`` and the
normalised error ``e = f_d - f`` (eq. [54] with ``|D| >> eps``)::

    f_c[k] = f_d + K (f_d - f[k]),     f[k+1] = valve(f_c)   (exact ZOH, dead time)

The ultimate gain ``g_0`` is the smallest ``K`` that puts a closed-loop pole on the
unit circle, and the ultimate period ``T_0 = 2 pi h / angle(pole)``: the gain and
period at which a test would see a sustained oscillation. Computed from the
eigenvalues of the closed-loop matrix (valve states plus the delay line).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from .valve import Valve, ValveParams


@dataclass(frozen=True)
class UltimatePoint:
    """Ultimate gain ``g_0`` [-] and period ``T_0`` [s] of the sampled loop."""

    g_0: float
    T_0: float


def _closed_loop(valve: ValveParams, h: float, K: float) -> np.ndarray:
    v = Valve(valve)
    v.reset(0.0)
    v._prepare(h)
    n = 1 if valve.model == "first_order" else 2
    m = v._m
    Phi = np.array(v._Phi)
    Ga, Gb = np.array(v._Ga), np.array(v._Gb)
    # state: valve states (n), then delay line u[k-1], ..., u[k-m-1] (m+1 entries)
    N = n + m + 1
    A = np.zeros((N, N))
    # current input u[k] = -K f[k]
    u_row = np.zeros(N)
    u_row[0] = -K
    hist = [u_row] + [np.eye(N)[n + j] for j in range(m + 1)]  # u[k], u[k-1], ..., u[k-m-1]
    ub, ua = hist[m], hist[m + 1]
    A[:n, :n] = Phi
    A[:n] += np.outer(Ga, ua) + np.outer(Gb, ub)
    if m + 1 > 0:
        A[n] = u_row
        for j in range(1, m + 1):
            A[n + j, n + j - 1] = 1.0
    return A


@lru_cache(maxsize=64)
def ultimate_point(valve: ValveParams, h: float, K_max: float = 1e4) -> UltimatePoint:
    """Ultimate gain and period of the sampled P loop (bisection on the spectral radius; cached)."""
    def radius(K):
        return max(abs(np.linalg.eigvals(_closed_loop(valve, h, K))))

    lo, hi = 0.0, 1.0
    while radius(hi) < 1.0:
        hi *= 2.0
        if hi > K_max:
            raise ValueError(f"no ultimate gain below K_max={K_max}")
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if radius(mid) < 1.0:
            lo = mid
        else:
            hi = mid
    ev = np.linalg.eigvals(_closed_loop(valve, h, hi))
    crit = ev[np.argmax(abs(ev))]
    ang = abs(math.atan2(crit.imag, crit.real))
    T_0 = 2 * math.pi * h / ang if ang > 0 else math.inf
    return UltimatePoint(hi, T_0)

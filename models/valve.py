"""Valve dynamics of the controllable damper: scaled voltage -> internal setting ``f``.

Models (study section 4):

* ``first_order`` [41]: ``tau_c * df/dt + f = v_sc(t - t_d)``, ``tau_c = 6.5 ms``,
  ``t_d = 0`` by default (the discrepancy workflow can switch a dead time on);
* ``second_order`` [42]: ``tau**2 f'' + 2 zeta tau f' + f = v_sc(t - t_d)`` with the
  presets of :data:`SECOND_ORDER_PRESETS`.

Integration is exact for an input that is held constant over each communication step
(zero-order hold, which is what a co-simulation master delivers): the state update
uses the matrix exponential, and a dead time that is not a multiple of the step is
handled exactly by splitting the step at the delayed input switch::

    x[k+1] = Phi(h) x[k] + (Gamma(h) - Gamma(h - r)) B u[k-m-1] + Gamma(h - r) B u[k-m]

with ``t_d = m*h + r``, ``0 <= r < h`` and ``Gamma(s) = int_0^s Phi(sigma) d sigma``.

Step sizes equal within a relative :data:`STEP_RTOL` are the same step (hosts such as
libcosim pass ``1 ms`` with rounding errors of ~1e-16 s). A genuinely different step
recomputes the matrices and *resamples* the dead-time line onto the new grid
(:func:`resample_zoh`): the delayed inputs still in flight are kept, not replaced by the
latest input.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

#: Second-order parameter sets of the study's table (tau [s], zeta [-], t_d [s]).
SECOND_ORDER_PRESETS: dict[str, tuple[float, float, float]] = {
    "minimal": (0.0025, 0.55, 0.001),
    "nominal": (0.0042, 0.6267, 0.0029),
    "maximal": (0.006, 0.7, 0.005),
}
TAU_FIRST_ORDER = 0.0065  # [s], study eq. [41]
#: communication steps equal within this relative tolerance are treated as the same step
STEP_RTOL = 1e-9


def same_step(h: float, h_ref: float | None) -> bool:
    """True when ``h`` equals the cached step ``h_ref`` within :data:`STEP_RTOL` (relative)."""
    return h_ref is not None and abs(h - h_ref) <= STEP_RTOL * abs(h_ref)


def resample_zoh(values, h_old: float, h_new: float, n: int) -> list:
    """Resample a held (zero-order-hold) input history onto a grid of step ``h_new``.

    ``values`` are oldest first; ``values[-1-j]`` was held over the ``j``-th old step back
    from now, i.e. over the look-back interval ``[j*h_old, (j+1)*h_old)``. Returns ``n``
    values, oldest first, where entry ``-1-j`` is the mean of the old signal over
    ``[j*h_new, (j+1)*h_new)`` (exact when the new grid refines the old one). Beyond the
    oldest old value that value is held. Entries may be floats or tuples of floats.
    """
    old = np.asarray(list(values), dtype=float)
    if len(old) == 0:
        raise ValueError("resample_zoh: empty history")
    last = len(old) - 1
    out = []
    for j in range(n):
        a, b = j * h_new, (j + 1) * h_new
        acc, s = np.zeros(old.shape[1:]), a
        while s < b - 1e-12 * h_new:
            k = int(math.floor(s / h_old + 1e-9))  # old piece holding look-back time s
            end = b if k >= last else min(b, (k + 1) * h_old)
            acc = acc + (end - s) * old[last - min(k, last)]
            s = end
        v = acc / (b - a)
        out.append(tuple(float(x) for x in v) if v.ndim else float(v))
    return out[::-1]


@dataclass(frozen=True)
class ValveParams:
    """Valve model parameters.

    Parameters
    ----------
    model : {"first_order", "second_order"}
    tau : float
        Time constant [s] (``tau_c`` of [41] or ``tau`` of [42]).
    zeta : float
        Damping ratio [-] (second order only).
    t_d : float
        Dead time [s] from scaled voltage to the valve's input.
    """

    model: str = "first_order"
    tau: float = TAU_FIRST_ORDER
    zeta: float = 0.6267
    t_d: float = 0.0

    def __post_init__(self):
        if self.model not in ("first_order", "second_order", "appendix_d"):
            raise ValueError(f"valve model: must be 'first_order', 'second_order' or 'appendix_d', got {self.model!r}")
        if not self.tau > 0:
            raise ValueError(f"valve tau: must be > 0 s, got {self.tau}")
        if self.model == "second_order" and not self.zeta > 0:
            raise ValueError(f"valve zeta: must be > 0, got {self.zeta}")
        if not self.t_d >= 0:
            raise ValueError(f"valve t_d: must be >= 0 s, got {self.t_d}")

    @classmethod
    def preset(cls, name: str) -> "ValveParams":
        """``first_order``, one of the second-order sets ``minimal|nominal|maximal``, or ``appendix_d``
        (the App. D table of :mod:`models.valve_appd`, scheduled on the operating point)."""
        if name == "first_order":
            return cls()
        if name == "appendix_d":
            return cls("appendix_d")
        if name not in SECOND_ORDER_PRESETS:
            raise ValueError(
                f"valve preset: must be first_order, minimal, nominal, maximal or appendix_d, got {name!r}"
            )
        tau, zeta, t_d = SECOND_ORDER_PRESETS[name]
        return cls("second_order", tau, zeta, t_d)


def make_valve(params: ValveParams):
    """The valve object of ``params``: :class:`Valve`, or the scheduled App. D valve
    (:class:`models.valve_appd.AppendixDValve`, which reads the stroke velocity from its
    attribute ``v``, set by the damper before each step)."""
    if params.model == "appendix_d":
        from .valve_appd import AppendixDValve

        return AppendixDValve()
    return Valve(params)


def _phi_gamma(A: np.ndarray, B: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
    """``Phi = exp(A h)`` and ``Gamma = int_0^h exp(A s) ds B`` via one augmented expm."""
    n = A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n] = A
    M[:n, n] = B
    E = _expm(M * h)
    return E[:n, :n], E[:n, n]


def _expm(M: np.ndarray) -> np.ndarray:
    """Matrix exponential of a small matrix: scaling and squaring with a Taylor series.

    The series of ``M / 2^s`` (norm <= 1/2) is summed until its terms no longer
    change the sum (at most 30 terms), then squared ``s`` times. For the valve's 2x2
    to 3x3 matrices this agrees with ``scipy.linalg.expm`` to a few ulp and keeps
    scipy.linalg (a quarter of a second) out of the FMU's start-up.
    """
    norm = float(np.max(np.sum(np.abs(M), axis=1))) if M.size else 0.0
    s = max(0, int(np.ceil(np.log2(norm))) + 1) if norm > 0.5 else 0
    A = M / (2.0**s)
    E = np.eye(M.shape[0])
    term = np.eye(M.shape[0])
    for k in range(1, 31):
        term = term @ A / k
        new = E + term
        if np.array_equal(new, E):
            break
        E = new
    for _ in range(s):
        E = E @ E
    return E


class Valve:
    """Exact ZOH discretisation of the valve with dead time.

    State: ``f`` [-] (and ``df`` [1/s] for second order). Call :meth:`reset` with the
    initial scaled voltage (the valve starts at rest at that setting), then
    :meth:`step` once per communication step.
    """

    def __init__(self, params: ValveParams):
        self.p = params
        self._h = None
        self.f = 0.0
        self.df = 0.0
        self._hist: deque = deque()

    def reset(self, v_sc0: float) -> None:
        """Steady state at ``f = v_sc0``, with the delay line filled with ``v_sc0``."""
        self.f = float(v_sc0)
        self.df = 0.0
        self._v0 = float(v_sc0)
        self._h = None
        self._hist = deque()

    def _prepare(self, h: float) -> None:
        p = self.p
        m = int(math.floor(p.t_d / h + 1e-9))
        r = p.t_d - m * h
        if r < 1e-12 * h:
            r = 0.0
        self._m, self._r = m, r
        if self._h is None:
            self._hist = deque([self._v0] * (m + 2), maxlen=m + 2)
        else:  # a different step: the inputs in flight are resampled onto the new grid
            self._hist = deque(resample_zoh(self._hist, self._h, h, m + 2), maxlen=m + 2)
        if p.model == "first_order":
            A = np.array([[-1.0 / p.tau]])
            B = np.array([1.0 / p.tau])
        else:
            w = 1.0 / p.tau
            A = np.array([[0.0, 1.0], [-w * w, -2.0 * p.zeta * w]])
            B = np.array([0.0, w * w])
        Phi, G_h = _phi_gamma(A, B, h)
        _, G_hr = _phi_gamma(A, B, h - r) if r > 0 else (None, G_h)
        self._Phi = Phi.tolist()
        self._Ga = (G_h - G_hr).tolist()  # weight of the older input u[k-m-1]
        self._Gb = G_hr.tolist()  # weight of u[k-m]
        self._h = h

    def step(self, v_sc: float, h: float) -> float:
        """Advance by ``h`` [s] with scaled voltage ``v_sc`` [-] held; return ``f``."""
        hr = self._h
        if hr is None or abs(h - hr) > STEP_RTOL * abs(hr):  # not same_step(h, self._h), inline
            self._prepare(h)
        hist = self._hist
        hist.append(v_sc)
        ub = hist[-1 - self._m]
        ua = hist[-2 - self._m]
        if self.p.model == "first_order":
            self.f = self._Phi[0][0] * self.f + self._Ga[0] * ua + self._Gb[0] * ub
        else:
            P, Ga, Gb = self._Phi, self._Ga, self._Gb
            f, df = self.f, self.df
            self.f = P[0][0] * f + P[0][1] * df + Ga[0] * ua + Gb[0] * ub
            self.df = P[1][0] * f + P[1][1] * df + Ga[1] * ua + Gb[1] * ub
        return self.f


def step_response(params: ValveParams, t: np.ndarray, amplitude: float = 1.0) -> np.ndarray:
    """Closed-form response of ``f`` to a step of ``v_sc`` from 0 to ``amplitude`` at t=0.

    Parameters
    ----------
    params : ValveParams
    t : ndarray, shape (n,)
        Times [s].

    Returns
    -------
    ndarray, shape (n,)
        ``f(t)``: zero before ``t_d``; ``1 - exp(-s/tau)`` (first order) or the classical
        under/over-damped second-order step (``s = t - t_d``).
    """
    t = np.asarray(t, dtype=float)
    s = np.clip(t - params.t_d, 0.0, None)
    tau = params.tau
    if params.model == "first_order":
        y = 1.0 - np.exp(-s / tau)
    else:
        z, w = params.zeta, 1.0 / tau
        if z < 1.0:
            wd = w * math.sqrt(1 - z * z)
            y = 1.0 - np.exp(-z * w * s) * (np.cos(wd * s) + z / math.sqrt(1 - z * z) * np.sin(wd * s))
        elif z == 1.0:
            y = 1.0 - np.exp(-w * s) * (1 + w * s)
        else:
            r1 = -w * (z - math.sqrt(z * z - 1))
            r2 = -w * (z + math.sqrt(z * z - 1))
            y = 1.0 + (r2 * np.exp(r1 * s) - r1 * np.exp(r2 * s)) / (r1 - r2)
    return amplitude * np.where(t >= params.t_d, y, 0.0)

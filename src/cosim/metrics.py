"""Performance norms of the design study (section 5.4) on recorded signals.

All functions take equally spaced samples ``x`` (and ``y``), shape ``(n,)``, with
sample period ``dt`` [s]; integrals are rectangle sums ``sum(.) * dt`` over the
record, ``T = n * dt``. Units follow the signal (N for forces, m/s^2 for
accelerations).

* ``rms`` [47]: ``sqrt(1/T int x^2 dt)``.
* ``vdv`` [48]: vibration dose value, ``(int x^4 dt)^(1/4)`` [unit * s^(1/4)].
* ``ecov`` [49]: ``sqrt(int (x - y)^2 dt / int x^2 dt)`` [-], ``x`` the reference.
* ``rms_err``: ``rms(x - y)``.
* ``rms_comp`` [50]-[51]: time-lag compensated RMS error,
  ``J_min = min_tau int (x(t) - y(t - tau))^2 dt`` over lags ``0 <= tau <= max_lag`` in
  steps of ``lag_step`` (the study: 1 ms), ``RMS_comp = sqrt(J_min / T)`` with ``T``
  the overlap length at the optimal lag. Here ``x`` is the realised signal and
  ``y`` the reference, so a realised force that lags the desired one by ``tau`` has
  ``RMS_comp = 0``.
* ``ecov_comp`` [52]: ``sqrt(J_min / int x^2 dt)`` over the same overlap.
* ``max_abs``, ``mean``: ``max |x|`` and ``mean(x)``.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np


def rms(x: np.ndarray) -> float:
    """Root mean square [47]."""
    x = np.asarray(x, float)
    return float(np.sqrt(np.mean(x * x)))


def vdv(x: np.ndarray, dt: float) -> float:
    """Vibration dose value [48], ``(int x^4 dt)^(1/4)``."""
    x = np.asarray(x, float)
    return float((np.sum(x**4) * dt) ** 0.25)


def ecov(x: np.ndarray, y: np.ndarray) -> float:
    """ECOV [49], ``sqrt(int (x - y)^2 / int x^2)`` with ``x`` the reference."""
    x, y = np.asarray(x, float), np.asarray(y, float)
    den = float(np.sum(x * x))
    if den == 0.0:
        raise ValueError("ecov: reference signal is identically zero")
    return float(np.sqrt(np.sum((x - y) ** 2) / den))


@dataclass(frozen=True)
class LagResult:
    """Result of the lag search of [50]: ``rms_comp`` [51], ``ecov_comp`` [52], best ``lag`` [s]."""

    rms_comp: float
    ecov_comp: float
    lag: float


def lag_compensated(x: np.ndarray, y: np.ndarray, dt: float, max_lag: float = 0.02,
                    lag_step: float | None = None) -> LagResult:
    """Time-lag compensated error norms [50]-[52] of realised ``x`` against reference ``y``.

    ``x(t)`` is compared with ``y(t - tau)`` for ``tau = 0, lag_step, ..., max_lag``;
    ``lag_step`` defaults to ``dt`` and must be a whole multiple of it.
    """
    x, y = np.asarray(x, float), np.asarray(y, float)
    lag_step = dt if lag_step is None else lag_step
    m = int(round(lag_step / dt))
    if m < 1 or not np.isclose(m * dt, lag_step, rtol=1e-9):
        raise ValueError(f"lag_step: must be a whole multiple of the sample period {dt}, got {lag_step}")
    kmax = int(np.floor(max_lag / dt + 1e-9))
    if kmax >= len(x):
        raise ValueError(f"max_lag: {max_lag} s is longer than the record ({len(x) * dt} s)")
    best = None
    for k in range(0, kmax + 1, m):
        xs = x[k:]
        ys = y[: len(y) - k]
        J = float(np.sum((xs - ys) ** 2))
        n = len(xs)
        val = (J / n, k, J, float(np.sum(xs * xs)))
        if best is None or val[0] < best[0]:
            best = val
    mean_sq, k, J, xx = best
    return LagResult(float(np.sqrt(mean_sq)), float(np.sqrt(J / xx)) if xx > 0 else float("nan"), k * dt)


@dataclass(frozen=True)
class Kind:
    """A metric kind for scenario files: ``fn(x, y, dt, options) -> float``."""

    fn: Callable
    needs_reference: bool
    doc: str


KINDS: dict[str, Kind] = {
    "rms": Kind(lambda x, y, dt, o: rms(x), False, "RMS of the signal [47]"),
    "vdv": Kind(lambda x, y, dt, o: vdv(x, dt), False, "vibration dose value [48]"),
    "max_abs": Kind(lambda x, y, dt, o: float(np.max(np.abs(x))), False, "largest absolute value"),
    "mean": Kind(lambda x, y, dt, o: float(np.mean(x)), False, "mean"),
    "rms_err": Kind(lambda x, y, dt, o: rms(np.asarray(x) - np.asarray(y)), True, "RMS of signal - reference"),
    "ecov": Kind(lambda x, y, dt, o: ecov(y, x), True, "ECOV [49] of signal against reference"),
    "rms_comp": Kind(lambda x, y, dt, o: lag_compensated(x, y, dt, o["max_lag"], o["lag_step"]).rms_comp, True,
                     "time-lag compensated RMS error [50]-[51]"),
    "ecov_comp": Kind(lambda x, y, dt, o: lag_compensated(x, y, dt, o["max_lag"], o["lag_step"]).ecov_comp, True,
                      "time-lag compensated ECOV [52]"),
}


def evaluate(metric, result) -> float:
    """Value of a scenario :class:`~cosim.scenario.Metric` on a :class:`~cosim.results.RunResult`."""
    t = result.time
    sel = np.ones(len(t), bool)
    if metric.options.get("t_from") is not None:
        sel &= t >= metric.options["t_from"] - 1e-12
    if metric.options.get("t_to") is not None:
        sel &= t <= metric.options["t_to"] + 1e-12
    x = result[metric.signal][sel]
    y = result[metric.reference][sel] if metric.reference else None
    dt = float(t[1] - t[0]) if len(t) > 1 else 1.0
    return float(KINDS[metric.kind].fn(x, y, dt, metric.options))

"""Trace-level sensitivity of a scenario: how fast a 1-ulp perturbation grows.

Method (a two-run estimate of the largest finite-time Lyapunov exponent along the scenario's
trajectory):

1. Run the scenario twice through :func:`cosim.run`: as it is, and with a parameter (default
   the speed, ``road.speed`` and ``vehicle.speed`` together, in the FMUs' unit, m/s) moved to
   the next representable double (``numpy.nextafter``), a relative change of about 1.1e-16.
2. Take the recorded difference ``d(t) = |y_b(t) - y_a(t)|`` of one signal (default ``damper.F``
   [N]) and its envelope: the maximum of ``d`` in consecutive windows of ``window`` seconds
   (0.02 s), so that zero crossings of the difference do not enter the logarithm.
3. Fit ``ln envelope = c + lambda t`` by least squares over the growth phase: from the first
   window where the traces differ at all (``t_onset``; for the brick and hump roads that is
   where the first obstacle feeds the perturbation in) to the first window where the envelope
   reaches ``sat`` times the RMS of ``y_a`` (saturation: the two runs are then different
   trajectories and the difference stops growing), or to the stop time if it never does.
   Windows where the traces are bit-identical are left out (``ln 0``).

``lambda`` [1/s] is the exponent; ``ln 2 / lambda`` the doubling time [s] and
``ln 10 / lambda`` the decade time [s] (both ``None`` when ``lambda <= 0``). It is the average
growth rate over the fitted window, not an asymptotic exponent: on the brick and hump roads
the loop is only excited near the obstacles. Values of a few 1/s either way do not mean
amplification: the input's own perturbation grows while the road feeds it in (the distance
error ``dV t`` grows linearly), which a fit from the onset reads as slow growth; the study's
second-order-valve loops show 25-37 1/s. ``max_abs_diff`` relative to the peak and ``t_1pct``
decide whether traces can be compared (docs/sensitivity.md).

Reported with it: ``t_1pct``, the first recorded time at which ``d(t)`` exceeds 1 % of the
RMS of ``y_a`` (``None``: never within the stop); ``max_abs_diff`` [unit of the signal];
``trace_by_trace``: ``max_abs_diff <= trace_rtol * max|y_a|`` (``trace_rtol = 1e-6``, the
criterion of the libcosim and SSP comparisons in ``tests/test_libcosim_models.py``), i.e.
whether two hosts or two builds can be compared sample by sample over this stop at all; and
``metric_rel_diff``, the relative change ``|m_b - m_a| / |m_a|`` of each of the scenario's
metrics, which says to how many digits a statistical comparison holds.

::

    from cosim.workflows.sensitivity import lyapunov
    r = lyapunov("scenarios/hump_nominal.yaml", stop=3.0)
    r.exponent, r.decade_time, r.t_1pct, r.trace_by_trace
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import MetricError, Problem, ScenarioError

#: the parameters moved by default: the vehicle's speed, which the study scenarios state twice (the road's
#: ``x = V t`` and the vehicle's footprint filter); on the brick road ``road.speed`` alone changes no bit of
#: the road's output (the brick's mean height per step rounds to the same doubles)
DEFAULT_PARAM = ("road.speed", "vehicle.speed")
#: relative trace agreement the host comparisons use (tests/test_libcosim_models.py: RTOL)
TRACE_RTOL = 1e-6


@dataclass
class ExponentFit:
    """The fit of :func:`estimate_exponent`.

    ``exponent`` [1/s] (NaN when fewer than 3 windows differ); ``fit_window`` (t0, t1) [s] of
    the fitted growth phase; ``t_onset`` [s], first window where the traces differ (None: never);
    ``saturated``: the envelope reached ``sat`` x RMS; ``growth_decades``: log10 of the envelope's
    maximum over its first nonzero value; ``t`` [s] and ``envelope`` (window centres and
    maxima of |a - b|, shape (m,)).
    """

    exponent: float
    fit_window: tuple[float, float] | None
    t_onset: float | None
    saturated: bool
    growth_decades: float
    t: np.ndarray = field(repr=False)
    envelope: np.ndarray = field(repr=False)

    @property
    def doubling_time(self) -> float | None:
        """ln 2 / exponent [s], None if the exponent is not positive."""
        return math.log(2.0) / self.exponent if self.exponent > 0 else None

    @property
    def decade_time(self) -> float | None:
        """ln 10 / exponent [s], None if the exponent is not positive."""
        return math.log(10.0) / self.exponent if self.exponent > 0 else None


def estimate_exponent(time, a, b, window: float = 0.02, sat: float = 1e-3) -> ExponentFit:
    """Growth rate of the difference of two traces, fitted on its envelope (see the module doc).

    Parameters
    ----------
    time : array, shape (n,)
        Sample times [s], increasing.
    a, b : array, shape (n,)
        The reference and the perturbed trace (same unit).
    window : float
        Envelope window [s]: max |a - b| per window; at least one sample per window.
    sat : float
        Saturation level relative to the RMS of ``a``; the fit ends at the first window whose
        envelope reaches ``sat * rms(a)``.

    Returns
    -------
    ExponentFit

    Raises
    ------
    MetricError
        Arrays of different shapes or shorter than 2 samples, non-finite values, a window or
        saturation level that is not a positive number.
    """
    t = np.asarray(time, dtype=float)
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if not (t.shape == a.shape == b.shape) or t.ndim != 1 or len(t) < 2:
        raise MetricError(f"sensitivity: time, a and b must be 1-D arrays of one length >= 2, got shapes {t.shape}, {a.shape}, "
                         f"{b.shape}")
    if not (window > 0 and math.isfinite(window)):
        raise MetricError(f"sensitivity: window must be a positive number of seconds, got {window!r}")
    if not (sat > 0 and math.isfinite(sat)):
        raise MetricError(f"sensitivity: sat must be a positive fraction of the RMS, got {sat!r}")
    d = np.abs(b - a)
    if not np.all(np.isfinite(d)):
        raise MetricError("sensitivity: the traces hold non-finite values")
    edges = np.arange(t[0], t[-1] + window, window)
    idx = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, None)
    m = int(idx.max()) + 1
    env = np.zeros(m)
    np.maximum.at(env, idx, d)
    counts = np.bincount(idx, minlength=m)
    tc = np.bincount(idx, weights=t, minlength=m) / np.maximum(counts, 1)
    keep = counts > 0
    env, tc = env[keep], tc[keep]
    rms = float(np.sqrt(np.mean(a * a)))
    nz = np.flatnonzero(env > 0)
    if len(nz) == 0:
        return ExponentFit(float("nan"), None, None, False, 0.0, tc, env)
    i0 = int(nz[0])
    t_onset = float(t[np.flatnonzero(d > 0)[0]])
    hit = np.flatnonzero(env[i0:] >= sat * rms) if rms > 0 else np.array([], dtype=int)
    saturated = len(hit) > 0
    i1 = i0 + int(hit[0]) if saturated else len(env) - 1
    sel = np.arange(i0, i1 + 1)
    sel = sel[env[sel] > 0]
    growth = float(np.log10(env[i0:].max() / env[i0]))
    if len(sel) < 3:
        return ExponentFit(float("nan"), (float(tc[i0]), float(tc[i1])), t_onset, saturated, growth, tc, env)
    slope = float(np.polyfit(tc[sel], np.log(env[sel]), 1)[0])
    return ExponentFit(slope, (float(tc[sel[0]]), float(tc[sel[-1]])), t_onset, saturated, growth, tc, env)


def _num(x):
    return None if x is None or not math.isfinite(x) else float(x)


@dataclass
class TraceComparison:
    """One recorded signal of the two runs compared (times in s, differences in ``unit``).

    ``rms``, ``peak``: RMS and max |y| of the reference trace; ``max_abs_diff``: max |y_b - y_a|;
    ``t_1pct``: first recorded time at which |y_b - y_a| > 1 % of ``rms`` (None: never);
    ``trace_by_trace``: ``max_abs_diff <= trace_rtol * peak``; ``fit``: the :class:`ExponentFit`.
    """

    signal: str
    unit: str
    rms: float
    peak: float
    max_abs_diff: float
    t_1pct: float | None
    trace_rtol: float
    fit: ExponentFit = field(repr=False)

    @property
    def trace_by_trace(self) -> bool:
        return bool(self.max_abs_diff <= self.trace_rtol * self.peak)

    def to_dict(self) -> dict:
        f = self.fit
        return {
            "signal": self.signal, "unit": self.unit,
            "exponent_per_s": _num(f.exponent), "doubling_time_s": _num(f.doubling_time),
            "decade_time_s": _num(f.decade_time),
            "fit_window_s": list(f.fit_window) if f.fit_window else None, "t_onset_s": _num(f.t_onset),
            "saturated": f.saturated, "growth_decades": _num(f.growth_decades),
            "t_1pct_s": _num(self.t_1pct), "rms": _num(self.rms), "peak": _num(self.peak),
            "max_abs_diff": _num(self.max_abs_diff),
            "max_rel_diff": _num(self.max_abs_diff / self.peak) if self.peak > 0 else None,
            "trace_rtol": self.trace_rtol, "trace_by_trace": self.trace_by_trace,
        }


def compare_traces(time, a, b, signal: str = "y", unit: str = "1", window: float = 0.02, sat: float = 1e-3,
                   trace_rtol: float = TRACE_RTOL) -> TraceComparison:
    """:func:`estimate_exponent` plus the 1 %-of-RMS time and the trace criterion for two traces."""
    t, a, b = (np.asarray(x, dtype=float) for x in (time, a, b))
    fit = estimate_exponent(t, a, b, window=window, sat=sat)
    d = np.abs(b - a)
    rms = float(np.sqrt(np.mean(a * a)))
    above = np.flatnonzero(d > 0.01 * rms)
    return TraceComparison(signal, unit, rms, float(np.abs(a).max()), float(d.max()),
                           float(t[above[0]]) if len(above) else None, trace_rtol, fit)


@dataclass
class SensitivityResult:
    """What :func:`lyapunov` measured.

    ``param``/``value``/``perturbed``: the parameters moved and their values before and after
    (FMU units); ``stop``, ``step``, ``interval``: the runs' stop, macro step and record interval
    [s]; ``traces``: signal -> :class:`TraceComparison`, the first being ``signal`` (its fields
    are also reachable here: ``exponent`` [1/s], ``doubling_time``, ``decade_time``, ``t_1pct``
    [s], ``max_abs_diff``, ``trace_by_trace``); ``metric_rel_diff``: metric name ->
    |m_b - m_a| / |m_a| (NaN where m_a is 0 and m_b is not).
    """

    scenario: str
    file: str
    param: tuple[str, ...]
    value: tuple[float, ...]
    perturbed: tuple[float, ...]
    signal: str
    stop: float
    step: float
    interval: float
    traces: dict[str, TraceComparison]
    metric_rel_diff: dict[str, float]

    @property
    def fit(self) -> ExponentFit:
        """The :class:`ExponentFit` of ``signal``."""
        return self.traces[self.signal].fit

    @property
    def exponent(self):
        """Fitted growth rate of ``signal`` [1/s]."""
        return self.traces[self.signal].fit.exponent

    @property
    def doubling_time(self):
        """Ln 2 / exponent [s] (None if not positive)."""
        return self.traces[self.signal].fit.doubling_time

    @property
    def decade_time(self):
        """Ln 10 / exponent [s] (None if not positive)."""
        return self.traces[self.signal].fit.decade_time

    @property
    def t_onset(self):
        """First time the traces differ [s]."""
        return self.traces[self.signal].fit.t_onset

    @property
    def t_1pct(self):
        """First time the traces differ by > 1 % of their RMS [s] (None: never)."""
        return self.traces[self.signal].t_1pct

    @property
    def max_abs_diff(self):
        """Max |y_b - y_a| of ``signal`` [its unit]."""
        return self.traces[self.signal].max_abs_diff

    @property
    def trace_by_trace(self):
        """``max_abs_diff <= trace_rtol * peak``."""
        return self.traces[self.signal].trace_by_trace

    @property
    def metric_max_rel_diff(self) -> float:
        """The largest finite entry of ``metric_rel_diff`` (NaN if none)."""
        return max((v for v in self.metric_rel_diff.values() if math.isfinite(v)), default=float("nan"))

    def to_dict(self) -> dict:
        """JSON-ready (non-finite numbers become None): the primary signal's fields at the top level."""
        return {
            "scenario": self.scenario, "file": self.file, "param": list(self.param),
            "value": list(self.value), "perturbed": list(self.perturbed),
            "stop_s": self.stop, "step_s": self.step, "record_interval_s": self.interval,
            **self.traces[self.signal].to_dict(),
            "also": {k: v.to_dict() for k, v in self.traces.items() if k != self.signal},
            "metric_rel_diff": {k: _num(v) for k, v in self.metric_rel_diff.items()},
            "metric_max_rel_diff": _num(self.metric_max_rel_diff),
        }


def _param_value(sc, name: str) -> float:
    """The Real parameter ``component.parameter`` as the scenario sets it (else its start), FMU unit."""
    comp, _, var = name.partition(".")
    where = f"{sc.file or sc.name}"
    c = sc.components.get(comp)
    if c is None or not var:
        raise ScenarioError([Problem(f"sensitivity parameter {name!r}: no component {comp!r} in the scenario "
                                     f"(components: {', '.join(sc.components)})", where, where=name)])
    info = c.info.variables.get(var)
    if info is None or info.type != "Real" or info.causality != "parameter":
        raise ScenarioError([Problem(f"sensitivity parameter {name!r}: {comp} has no Real parameter {var!r}",
                                     where, where=name)])
    for p in c.params:
        if p.var.name == var:
            return float(p.value)
    if info.start is None:
        raise ScenarioError([Problem(f"sensitivity parameter {name!r} has no value and no start value", where,
                                     where=name)])
    return float(info.start)


def lyapunov(scenario_path, stop: float | None = None, param: str | tuple[str, ...] = DEFAULT_PARAM,
             signal: str = "damper.F", also: tuple[str, ...] = ("vehicle.a_d",), set: dict | None = None,
             window: float = 0.02, sat: float = 1e-3, trace_rtol: float = TRACE_RTOL) -> SensitivityResult:
    """Estimate how fast a 1-ulp change of ``param`` grows in ``signal`` (see the module doc).

    Parameters
    ----------
    scenario_path : path, dict or Scenario
        The scenario (anything :func:`cosim.run` takes).
    stop : float, optional
        Stop time of both runs [s] (default: the scenario's).
    param : str or tuple of str
        Real parameter(s) ``component.parameter`` moved by one ulp upwards (FMU unit) in the
        second run; several are all moved (default :data:`DEFAULT_PARAM`, the speed).
    signal : str
        Recorded variable the exponent is fitted on (``damper.F`` [N]).
    also : tuple of str
        Further recorded variables compared the same way (``vehicle.a_d`` [m/s2], the driver
        acceleration); those the scenario does not record are skipped.
    set : dict, optional
        Overrides applied to both runs (like :func:`cosim.run`'s ``set=``).
    window, sat : float
        Envelope window [s] and saturation level (fraction of the RMS), see
        :func:`estimate_exponent`.
    trace_rtol : float
        Trace agreement criterion relative to the signal's peak (1e-6).

    Returns
    -------
    SensitivityResult
        ``exponent`` [1/s], ``doubling_time``/``decade_time`` [s], ``t_1pct`` [s],
        ``max_abs_diff`` [unit], ``trace_by_trace``, ``metric_rel_diff``.

    Raises
    ------
    ScenarioError
        An invalid scenario or override, an unknown ``param`` or one that is not a Real
        parameter, or a ``signal`` the scenario does not record.
    SimulationError
        Either run failed.
    """
    import cosim

    params = (param,) if isinstance(param, str) else tuple(param)
    base = dict(set or {})
    if stop is not None:
        base["experiment.stop"] = stop
    sc = cosim.load_scenario(scenario_path, set=base or None)
    where = str(sc.file or sc.name)
    recorded = [p.name for p in sc.record]
    if signal not in recorded:
        raise ScenarioError([Problem(f"sensitivity signal {signal!r} is not recorded (record: "
                                     f"{', '.join(recorded)})", where, where=signal)])
    values = tuple(_param_value(sc, p) for p in params)
    perturbed = tuple(float(np.nextafter(v, math.inf)) for v in values)
    sc_b = cosim.load_scenario(scenario_path, set={**base, **dict(zip(params, perturbed))})
    got = tuple(_param_value(sc_b, p) for p in params)
    if got != perturbed:  # the override route must not round the ulp away
        raise ScenarioError([Problem(f"sensitivity parameter {params}: set to {perturbed!r} but the scenario "
                                     f"holds {got!r}", where, where=",".join(params))])
    ra = cosim.run(sc)
    rb = cosim.run(sc_b)
    t = np.asarray(ra.time, dtype=float)
    n = min(len(t), len(rb.time))
    traces = {}
    for name in [signal] + [s for s in also if s in recorded and s != signal]:
        traces[name] = compare_traces(t[:n], ra[name][:n], rb[name][:n], signal=name,
                                      unit=ra.units.get(name) or "1", window=window, sat=sat, trace_rtol=trace_rtol)
    ma, mb = ra.metrics, rb.metrics
    rel = {}
    for k in ma:
        if k in mb:
            x, y = float(ma[k]), float(mb[k])
            rel[k] = abs(y - x) / abs(x) if x != 0 else (0.0 if y == x else float("nan"))
    return SensitivityResult(
        scenario=sc.name, file=where, param=params, value=values, perturbed=perturbed, signal=signal,
        stop=float(sc.experiment.stop), step=float(sc.experiment.step),
        interval=float(t[1] - t[0]) if n > 1 else float("nan"), traces=traces, metric_rel_diff=rel)

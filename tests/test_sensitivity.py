"""The two-run Lyapunov estimate (cosim.workflows.sensitivity, issue 33 item 10).

The estimator is checked on trace pairs whose divergence is known (exp(lambda t) with a
carrier, growing and decaying), then on the real loop: a 1-ulp change of the speed stays at
rounding level with the first-order valve and grows by many decades with the second-order
(nominal) valve over the first hump.
"""
import math

import numpy as np
import pytest

from cosim.errors import MetricError, ScenarioError
from cosim.workflows.sensitivity import TRACE_RTOL, compare_traces, estimate_exponent, lyapunov

DT = 0.001  # [s] the scenarios' record interval
LAM = math.log(10.0) / 0.1  # [1/s] one decade per 0.1 s, the order the second-order valve shows


def synthetic(lam: float, d0: float, t0: float = 0.5, stop: float = 3.0, cap: float | None = None):
    """A reference trace (1.3 Hz, 1000 N) and a copy whose difference is d0 exp(lam (t - t0)) from t0,
    carried by a 9 Hz sine (zero crossings, as the loop's difference has) and capped at ``cap``."""
    t = np.arange(0.0, stop + DT / 2, DT)
    a = 1000.0 * np.sin(2 * np.pi * 1.3 * t) + 300.0
    amp = np.where(t >= t0, d0 * np.exp(lam * (t - t0)), 0.0)
    if cap is not None:
        amp = np.minimum(amp, cap)
    return t, a, a + amp * np.sin(2 * np.pi * 9.0 * t + 0.4)


def test_a_known_exponential_divergence_is_recovered():
    t, a, b = synthetic(LAM, d0=1e-12)
    fit = estimate_exponent(t, a, b)
    # the envelope (max of |sin| in 20 ms windows of a 111 ms period) scatters ln d by < 0.7 over a
    # fitted span of ~25 in ln d: the slope is good to a few per cent
    assert fit.exponent == pytest.approx(LAM, rel=0.05)
    assert fit.decade_time == pytest.approx(0.1, rel=0.05)
    assert fit.doubling_time == pytest.approx(math.log(2) / LAM, rel=0.05)
    assert fit.t_onset == pytest.approx(0.5, abs=DT)
    # saturation: the envelope reaches 1e-3 RMS(a) at t0 + ln(1e-3 rms / d0) / lam (+ at most the
    # time the carrier needs to reach its peak in a window, ln(1/0.54)/lam = 27 ms, and one window)
    rms = np.sqrt(np.mean(a * a))
    t_sat = 0.5 + math.log(1e-3 * rms / 1e-12) / LAM
    assert fit.saturated
    assert t_sat - 0.02 <= fit.fit_window[1] <= t_sat + 0.05
    # from the onset window to the end: 2.5 s at a decade per 0.1 s (the carrier's phase in the
    # first and last windows moves it by well under one decade)
    assert fit.growth_decades == pytest.approx(25.0, abs=1.0)


def test_the_fit_stops_at_saturation():
    """A difference that grows, then stays at 5 N: the plateau must not pull the slope down."""
    t, a, b = synthetic(LAM, d0=1e-12, cap=5.0)
    fit = estimate_exponent(t, a, b)
    assert fit.exponent == pytest.approx(LAM, rel=0.05)
    # fitted over the whole run instead, the plateau from ~1.7 s to 3 s would halve the slope
    whole = estimate_exponent(t, a, b, sat=1e6)
    assert not whole.saturated and whole.exponent < 0.7 * LAM


def test_a_decaying_difference_has_a_negative_exponent_and_no_doubling_time():
    t, a, b = synthetic(-2.0, d0=1e-9)
    fit = estimate_exponent(t, a, b)
    assert fit.exponent == pytest.approx(-2.0, rel=0.05)
    assert fit.doubling_time is None and fit.decade_time is None and not fit.saturated
    c = compare_traces(t, a, b, signal="damper.F", unit="N")
    # the carrier's first peak after t0 comes within a quarter period (28 ms): exp(-2 * 0.028) = 0.95
    assert c.trace_by_trace and c.t_1pct is None and 0.94e-9 <= c.max_abs_diff <= 1e-9


def test_identical_traces_give_no_exponent_and_the_1pct_time_is_the_first_crossing():
    t, a, _ = synthetic(LAM, d0=1e-12)
    same = estimate_exponent(t, a, a.copy())
    assert math.isnan(same.exponent) and same.t_onset is None and same.growth_decades == 0.0
    t, a, b = synthetic(LAM, d0=1e-12, cap=50.0)
    c = compare_traces(t, a, b)
    d = np.abs(b - a)
    first = t[np.argmax(d > 0.01 * np.sqrt(np.mean(a * a)))]
    assert c.t_1pct == first and not c.trace_by_trace


def test_bad_traces_and_parameters_are_refused():
    t, a, b = synthetic(LAM, d0=1e-12)
    with pytest.raises(MetricError, match=r"one length >= 2, got shapes \(3001,\), \(3001,\), \(10,\)"):
        estimate_exponent(t, a, b[:10])
    with pytest.raises(MetricError, match="window must be a positive number of seconds, got 0"):
        estimate_exponent(t, a, b, window=0)
    with pytest.raises(MetricError, match="the traces hold non-finite values"):
        estimate_exponent(t, a, np.where(t > 1, np.nan, b))
    with pytest.raises(ScenarioError, match="sensitivity parameter 'damper.valve': damper has no Real parameter"):
        lyapunov("scenarios/hump_first_order.yaml", stop=0.1, param="damper.valve")
    with pytest.raises(ScenarioError, match="sensitivity parameter 'wheel.speed': no component 'wheel'"):
        lyapunov("scenarios/hump_first_order.yaml", stop=0.1, param="wheel.speed")
    with pytest.raises(ScenarioError, match="sensitivity signal 'vehicle.z_s' is not recorded"):
        lyapunov("scenarios/hump_first_order.yaml", stop=0.1, signal="vehicle.z_s")


# [s] the first hump runs from 1.0 s to 1.47 s at 20 km/h; with the nominal valve the force difference
# passes 1e-6 of the peak (0.016 N) at about 1.85 s (measured 3e-3 N at 1.8 s, 7 N at 2.0 s)
STOP = 2.0


def test_first_order_valve_keeps_a_one_ulp_speed_change_at_rounding_level(fmu_dir):
    r = lyapunov("scenarios/hump_first_order.yaml", stop=STOP)
    assert r.perturbed == tuple(float(np.nextafter(v, np.inf)) for v in r.value) != r.value
    assert r.t_onset is not None and 1.0 <= r.t_onset < 1.1  # the hump feeds it in
    # measured 6e-14 of the peak (a few hundred ulps of a 1.4e4 N force); 1e-10 leaves three decades
    assert r.max_abs_diff <= 1e-10 * r.traces["damper.F"].peak
    assert r.trace_by_trace and r.t_1pct is None
    # [1/s]; measured 1.5 to 2 s, -0.3 over 8 s: while the hump feeds the perturbation in, its level
    # rises with the road slope (1.0-1.47 s), which a short fit window reads as growth (5.8 to 1.6 s)
    assert r.exponent < 3.0
    assert r.fit.growth_decades < 4  # measured 2.8: the feeding, no amplification
    assert r.metric_max_rel_diff < 1e-10


def test_second_order_valve_amplifies_a_one_ulp_speed_change_by_many_decades(fmu_dir):
    r = lyapunov("scenarios/hump_nominal.yaml", stop=STOP)
    assert r.t_onset is not None and 1.0 <= r.t_onset < 1.1
    f = r.traces["damper.F"]
    # from ~1e-12 N at the hump to past the 1e-6 trace criterion within 1 s
    assert r.fit.growth_decades >= 8
    assert r.max_abs_diff > TRACE_RTOL * f.peak and not r.trace_by_trace
    assert r.exponent > 10.0  # [1/s]; measured 29 (a decade every 0.08 s)
    assert r.decade_time < 0.25
    assert r.traces["vehicle.a_d"].fit.growth_decades >= 8

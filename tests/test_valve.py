"""Valve dynamics [41]/[42] against their closed-form step responses, dead time included."""
import numpy as np
import pytest

from models.valve import SECOND_ORDER_PRESETS, Valve, ValveParams, step_response

CASES = [ValveParams(), ValveParams("first_order", 0.0065, t_d=0.0029)] + [
    ValveParams.preset(n) for n in SECOND_ORDER_PRESETS] + [ValveParams("second_order", 0.004, 1.3, 0.0)]


@pytest.mark.parametrize("p", CASES, ids=lambda p: f"{p.model}-tau{p.tau}-z{p.zeta}-td{p.t_d}")
@pytest.mark.parametrize("h", [1e-3, 2.5e-4])
def test_step_response_matches_closed_form(p, h):
    """The ZOH discretisation is exact for a step input: agreement to rounding (1e-12)."""
    v = Valve(p)
    v.reset(0.0)
    n = int(round(0.05 / h))
    f = [v.step(1.0, h) for _ in range(n)]
    t = h * np.arange(1, n + 1)
    np.testing.assert_allclose(f, step_response(p, t), atol=1e-12)


def test_dead_time_delays_exactly():
    p = ValveParams("first_order", 0.0065, t_d=0.005)
    v = Valve(p)
    v.reset(0.2)
    f = [v.step(1.0, 1e-3) for _ in range(10)]
    assert f[:5] == [pytest.approx(0.2, abs=1e-15)] * 5  # nothing moves before t_d
    assert f[5] > 0.2


def test_step_size_change_keeps_state():
    v = Valve(ValveParams())
    v.reset(0.0)
    for _ in range(5):
        v.step(1.0, 1e-3)
    for _ in range(10):
        v.step(1.0, 5e-4)
    assert v.f == pytest.approx(float(step_response(ValveParams(), np.array([0.01]))[0]), abs=1e-12)


def test_second_order_overshoots_and_first_order_does_not():
    t = np.linspace(0, 0.06, 601)
    assert step_response(ValveParams.preset("nominal"), t).max() > 1.0
    assert step_response(ValveParams(), t).max() < 1.0


def test_bad_valve_parameters():
    with pytest.raises(ValueError, match="valve tau: must be > 0 s, got 0"):
        ValveParams("first_order", 0)
    with pytest.raises(ValueError, match="valve t_d: must be >= 0 s, got -0.001"):
        ValveParams(t_d=-0.001)


@pytest.mark.parametrize("p", CASES[1:5], ids=lambda p: f"{p.model}-td{p.t_d}")
def test_steps_equal_within_rounding_are_the_same_step(p):
    """libcosim passes 1 ms with errors up to ~5.5e-16 s: the response must be that of exact 1 ms steps."""
    rng = np.random.default_rng(3)
    a, b = Valve(p), Valve(p)
    a.reset(0.0)
    b.reset(0.0)
    u = rng.uniform(0, 1, 200)
    fa = [a.step(x, 1e-3) for x in u]
    jitter = np.r_[0.0, rng.uniform(-1e-12, 1e-12, len(u) - 1)]
    fb = [b.step(x, 1e-3 * (1 + j)) for x, j in zip(u, jitter)]
    np.testing.assert_array_equal(fb, fa)  # same matrices, same delay line


@pytest.mark.parametrize("p", [ValveParams("first_order", 0.0065, t_d=0.0029), ValveParams.preset("nominal"),
                               ValveParams.preset("maximal")], ids=lambda p: f"{p.model}-td{p.t_d}")
def test_a_new_step_size_resamples_the_dead_time_line(p):
    """A step from 0 to 1 is in flight (t < t_d) when the step halves: the exact ZOH response still holds
    (the finer grid refines the old one, so resampling is exact), with the full dead time."""
    v = Valve(p)
    v.reset(0.0)
    h1, h2 = 1e-3, 5e-4
    f = [v.step(1.0, h1) for _ in range(2)]
    f += [v.step(1.0, h2) for _ in range(60)]
    t = np.concatenate([h1 * np.arange(1, 3), 2 * h1 + h2 * np.arange(1, 61)])
    np.testing.assert_allclose(f, step_response(p, t), atol=1e-12)
    assert np.max(np.abs(np.array(f)[t < p.t_d - 1e-9])) < 1e-12  # nothing has arrived before t_d


def test_a_coarser_step_keeps_the_inputs_in_flight():
    """Doubling the step: the pulse in flight is averaged onto the coarser grid, not lost or replaced."""
    p = ValveParams("first_order", 0.0065, t_d=0.004)
    v = Valve(p)
    v.reset(0.0)
    for x in (1.0, 1.0, 0.0, 0.0):  # a 2 ms pulse, still in the line at t = 4 ms
        v.step(x, 1e-3)
    f = [v.step(0.0, 2e-3) for _ in range(10)]
    # exact: the pulse enters over [4, 6) ms; the response is that pulse's, sampled every 2 ms
    t = 4e-3 + 2e-3 * np.arange(1, 11)
    exact = step_response(p, t) - step_response(p, t - 2e-3)
    np.testing.assert_allclose(f, exact, atol=1e-12)


def test_resample_zoh_is_mean_preserving_and_exact_on_refinement():
    from models.valve import resample_zoh

    old = [1.0, 2.0, 3.0, 4.0]  # oldest first, 1 ms each
    assert resample_zoh(old, 1e-3, 5e-4, 5) == [2.0, 3.0, 3.0, 4.0, 4.0]
    assert resample_zoh(old, 1e-3, 2e-3, 3) == [1.0, 1.5, 3.5]
    assert resample_zoh([(1.0, 10.0), (2.0, 20.0)], 1e-3, 1e-3, 2) == [(1.0, 10.0), (2.0, 20.0)]


def test_besinger_delay_survives_rounded_and_changed_steps():
    """The Besinger model's 3 ms delay line: rounding-level step changes are the same step; halving the
    step while a voltage step is in flight keeps it in flight (the force moves at t = 3 ms, not earlier)."""
    from models.damper import BesingerDamper

    a, b = BesingerDamper(t_delay=0.003), BesingerDamper(t_delay=0.003)
    for d in (a, b):
        d.reset(0.0, v0=0.5)
    fa = [a.step(0.5, 0.0, 3.0, 1e-3) for _ in range(10)]
    fb = [b.step(0.5, 0.0, 3.0, 1e-3 * (1 + (k > 0) * 5.5e-13)) for k in range(10)]
    assert fb == fa
    c = BesingerDamper(t_delay=0.003)
    c.reset(0.0, v0=0.5)
    F0 = c.F
    f = [c.step(0.5, 0.0, 3.0, 1e-3) for _ in range(2)] + [c.step(0.5, 0.0, 3.0, 5e-4) for _ in range(4)]
    t = np.r_[1e-3, 2e-3, 2e-3 + 5e-4 * np.arange(1, 5)]
    assert all(x == pytest.approx(F0, rel=1e-12) for x, tt in zip(f, t) if tt < 0.003 - 1e-9)
    # arrived after the dead time: the hard-setting force itself (with the §6.5 Öhlins curves that is
    # c_hard / (0.4 c_soft + 0.6 c_hard) = 1.33 times the fail-safe force, no longer > 1.5 times)
    hard = BesingerDamper(t_delay=0.003)
    hard.reset(3.0, v0=0.5)
    assert hard.F > F0 * 1.2
    assert f[-1] == pytest.approx(hard.F, rel=1e-12)

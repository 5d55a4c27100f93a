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

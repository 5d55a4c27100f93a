"""Vehicle (natural frequencies, static state, RK4 order), road profiles, controller [53]-[55]."""
import math
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import welch

from models.controller import Controller, ControllerParams, pid_gains
from models.road import StochasticProfile, brick, hump, iso8608_gd0, make_profile
from models.tuning import ultimate_point
from models.valve import Valve, ValveParams
from models.vehicle import G, QuarterTruck, VehicleParams


def _jacobian(model, eps=1e-7):
    x0 = np.zeros(7)
    f0 = np.array(model.rhs(x0, 0.0, 0.0))
    J = np.zeros((7, 7))
    for i in range(7):
        x = x0.copy()
        x[i] = eps
        J[:, i] = (np.array(model.rhs(x, 0.0, 0.0)) - f0) / eps
    return J


def test_natural_frequencies_near_the_study():
    """Chassis near 1 Hz and axle near 10 Hz (study section 5.2); driver seat about 5 Hz."""
    m = QuarterTruck(VehicleParams(footprint=0.0))
    p = m.p
    # analytic undamped two-mass modes from the air spring's ride-height stiffness
    k, kt, ms, mu = p.k_air0, p.k_t, p.m_s + p.m_d, p.m_u
    K = np.array([[k, -k], [-k, k + kt]])
    M = np.diag([ms, mu])
    w2 = np.sort(np.linalg.eigvals(np.linalg.solve(M, K)).real)
    f_chassis, f_axle = np.sqrt(w2) / (2 * math.pi)
    assert 0.9 <= f_chassis <= 1.1
    assert 8.0 <= f_axle <= 11.0
    # the model's own linearisation (seat included) has the same modes
    J = _jacobian(m)[:6, :6]
    freqs = sorted(abs(np.linalg.eigvals(J).imag) / (2 * math.pi))
    osc = [f for f in freqs if f > 0.1]
    assert any(abs(f - f_chassis) < 0.05 for f in osc)
    assert any(abs(f - f_axle) < 0.6 for f in osc)
    f_seat = math.sqrt(p.k_seat / p.m_d) / (2 * math.pi)
    assert 4.5 < f_seat < 5.5


def test_static_equilibrium_is_kept():
    m = QuarterTruck()
    m.reset(0.03)
    for _ in range(2000):
        m.step(0.03, 0.0, 1e-3)
    assert max(abs(x - 0.03) for x in m.x[::2]) < 1e-12
    assert m.F_tire == pytest.approx((m.p.m_s + m.p.m_u + m.p.m_d) * G)
    assert m.p.air_force(0.0) == pytest.approx((m.p.m_s + m.p.m_d) * G)


def test_static_deflection_under_extra_load():
    """A constant force couple F between chassis and axle (F_d = F) has the static solution
    F_air(q*) = (m_s + m_d) g - F, axle unmoved (the tire sees no net change), driver on the
    chassis; to first order q* = -F / k_air0."""
    from scipy.optimize import brentq

    m = QuarterTruck(VehicleParams(tire_liftoff=False))
    p, F = m.p, -1000.0
    q = brentq(lambda q: p.air_force(q) - (p.m_s + p.m_d) * G + F, -0.2, 0.2, xtol=1e-14)
    x = [-q, 0.0, 0.0, 0.0, -q, 0.0, 0.0]
    assert np.abs(m.rhs(x, 0.0, F)).max() < 1e-9
    # the polytropic law's next Taylor term is (n+1) A_e q / (2 V_0) relative to the linear one
    assert q == pytest.approx(-F / p.k_air0, rel=1.5 * (p.n_poly + 1) * p.A_e * abs(q) / (2 * p.V_0))
    m.x = list(x)
    for _ in range(1000):
        m.step(0.0, F, 1e-3)
    assert np.abs(np.array(m.x) - x).max() < 1e-12


def test_rk4_converges_at_fourth_order():
    """Free response from a chassis velocity of 0.3 m/s: halving h divides the error by at least ~16."""
    def run(h):
        m = QuarterTruck(VehicleParams(footprint=0.0))
        m.x[1] = 0.3
        for _ in range(int(round(0.4 / h))):
            m.step(0.0, 0.0, h)
        return np.array(m.x)

    ref = run(1.25e-4)
    e1, e2 = np.abs(run(4e-3) - ref).max(), np.abs(run(2e-3) - ref).max()
    assert math.log2(e1 / e2) > 3.5  # RK4: global order at least 4


@pytest.mark.parametrize("n_sub,liftoff", [(1, True), (3, True), (2, False)])
def test_inline_rk4_step_is_rk4_on_rhs(n_sub, liftoff):
    """``QuarterTruck.step`` (RK4 written out inline for speed) against plain RK4 on :meth:`rhs`.

    A road that makes the tire lift off (2 g hops) exercises the lift-off branch. Same
    arithmetic in another order: equal to round-off."""
    p = VehicleParams(n_sub=n_sub, tire_liftoff=liftoff)
    fast, ref = QuarterTruck(p), QuarterTruck(p)
    h, hs = 1e-3, 1e-3 / n_sub
    lifted = 0
    for k in range(3000):
        z_r = 0.06 * math.sin(2 * math.pi * 9.0 * k * h)
        F_d = 4000.0 * math.sin(2 * math.pi * 3.0 * k * h)
        fast.step(z_r, F_d, h)
        for _ in range(n_sub):
            x = ref.x
            k1 = ref.rhs(x, z_r, F_d)
            k2 = ref.rhs([a + 0.5 * hs * b for a, b in zip(x, k1)], z_r, F_d)
            k3 = ref.rhs([a + 0.5 * hs * b for a, b in zip(x, k2)], z_r, F_d)
            k4 = ref.rhs([a + hs * b for a, b in zip(x, k3)], z_r, F_d)
            ref.x = [a + hs / 6 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(x, k1, k2, k3, k4)]
        ref.outputs(z_r, F_d)
        lifted += ref.F_tire == 0.0
        # round-off grows over the steps: 1e-10 of the state's scale (3000 steps x 2e-16 x a margin of 100)
        tol_x = 1e-10 * max(1e-3, max(abs(a) for a in ref.x))
        assert fast.x == pytest.approx(ref.x, abs=tol_x)
        for name in ("q", "v"):
            assert getattr(fast, name) == pytest.approx(getattr(ref, name), abs=2 * tol_x), name
        # forces: that state tolerance times the stiffest spring; accelerations: over the lightest mass
        tol_F = 2 * tol_x * p.k_t
        assert fast.F_tire == pytest.approx(ref.F_tire, abs=tol_F)
        for name in ("a_s", "a_u", "a_d"):
            assert getattr(fast, name) == pytest.approx(getattr(ref, name), abs=tol_F / min(p.m_d, p.m_u)), name
    assert (lifted > 0) == liftoff  # the lift-off branch was taken (and not without lift-off)


def test_bottoming_air_spring_is_an_error():
    with pytest.raises(ValueError, match="air spring bottomed out"):
        VehicleParams().air_force(0.5)


def test_brick_area_is_exact_over_steps():
    V = 80 / 3.6
    p = brick(V * 1.0, V * 4.5)
    h = 1e-3
    area = sum(p.mean(V * k * h, V * (k + 1) * h) * V * h for k in range(900, 1100))
    assert area == pytest.approx(0.105 * 0.065, rel=1e-12)


def test_hump_shape():
    p = hump(10.0, 50.0)
    assert p.height(10.3) == pytest.approx(0.05)
    assert p.height(11.0) == pytest.approx(0.1)
    assert p.mean(10.0, 12.6) == pytest.approx((0.6 * 0.1 + 1.4 * 0.1) / 2.6)


def test_stochastic_profile_statistics_and_seed():
    p = StochasticProfile(0.01, 0.1, seed=3)
    z = np.array([p.height(x) for x in np.arange(0, 20000, 0.5)])
    # 20 km at a 1.6 m correlation length: ~2000 independent samples -> sigma to ~3%
    assert np.std(z) == pytest.approx(0.01, rel=0.1)
    q = StochasticProfile(0.01, 0.1, seed=3)
    assert [q.height(x) for x in (5.0, 1500.0)] == [p.height(5.0), p.height(1500.0)]
    assert StochasticProfile(0.01, 0.1, seed=4).height(5.0) != p.height(5.0)


def test_iso8608_class_level():
    """Welch PSD of a class-C road against G_d(n) = G_d(n0) (n/n0)^-2 at 0.1-1 cycles/m."""
    p = make_profile("iso8608", 20.0, iso_class="C", seed=2)
    dx = 0.02
    z = np.array([p.height(x) for x in np.arange(0, 4000, dx)])
    n, G = welch(z, fs=1 / dx, nperseg=4096)
    sel = (n > 0.1) & (n < 1.0)
    ratio = G[sel] / (iso8608_gd0("C") * (n[sel] / 0.1) ** -2)
    # ~100 Welch segments: the mean ratio is known to a few percent
    assert np.mean(ratio) == pytest.approx(1.0, rel=0.15)
    with pytest.raises(ValueError, match="iso_class: must be one of A..H, got 'Z'"):
        iso8608_gd0("Z")


def test_controller_reduces_to_53_54_away_from_zero():
    c = Controller(ControllerParams(dF_eps=1e-6, K_p=0.0, K_i=math.inf))
    v = -0.4
    c.step(v, -3000.0, 1e-3)
    F_d, F_h, F_s = c.passive(v), 2 * c.hard(v), 2 * c.soft(v)
    assert c.f_d == pytest.approx((F_d - F_s) / (F_h - F_s), rel=1e-9)
    assert c.e == pytest.approx((F_d + 3000.0) / (F_h - F_s), rel=1e-9)


def test_controller_regularisation_at_zero_velocity():
    c = Controller(ControllerParams(f_0=0.4))
    c.step(0.0, 123.0, 1e-3)
    assert c.f_d == pytest.approx(0.4) and c.e == 0.0
    assert c.u == pytest.approx(0.5 + 2.5 * 0.4)


def test_controller_output_clamped_and_anti_windup():
    c = Controller(ControllerParams(K_p=5.0, K_i=0.01))
    for _ in range(1000):  # desired rebound force far beyond what the damper gives: saturate hard
        c.step(-0.5, 0.0, 1e-3)
    assert c.u == pytest.approx(3.0)
    xi_sat = c.xi
    for _ in range(1000):
        c.step(-0.5, 0.0, 1e-3)
    assert c.xi == xi_sat  # the integrator holds while saturated


def test_tunings():
    assert pid_gains("ziegler_nichols", 2.0, 0.02) == pytest.approx((1.2, 0.01, 0.0025))
    assert pid_gains("study_optimised", 2.0, 0.02) == pytest.approx((1.2, 0.007, 0.0044))
    with pytest.raises(ValueError, match="tuning: must be one of"):
        pid_gains("fast", 1, 1)


def test_ultimate_point_is_where_the_loop_oscillates():
    """Simulate the sampled P loop with the valve: gain 0.97 g_0 decays, 1.03 g_0 grows."""
    sys.path.insert(0, str(Path(__file__).parent))
    from fmus_constants import G0, T0

    vp = ValveParams.preset("nominal")
    up = ultimate_point(vp, 1e-3)
    assert up.g_0 == pytest.approx(G0, rel=1e-4) and up.T_0 == pytest.approx(T0, rel=1e-4)

    def amplitude(K):
        v = Valve(vp)
        v.reset(0.0)
        f, out = 0.0, []
        for k in range(3000):
            u = K * ((1.0 if k == 0 else 0.0) - f)
            f = v.step(u, 1e-3)
            out.append(f)
        return np.abs(out[-500:]).max()

    assert amplitude(0.97 * up.g_0) < 1e-3
    assert amplitude(1.03 * up.g_0) > 1e-1


@pytest.mark.parametrize("feedforward,K_d", [(False, 0.002), (True, 0.002), (False, 0.0)])
def test_inline_controller_step_equals_its_parts(feedforward, K_d):
    """``Controller.step`` (targets, PID and output in one frame, the derivative decay cached per step) gives
    bit for bit what ``_targets``, ``_pid`` and ``_out`` give called in turn, as the modes call them; across a
    change of step size, with clipping at both ends and the anti-windup in play."""
    import random

    from models.controller import Controller, ControllerParams

    p = ControllerParams(K_p=3.0, K_i=0.004, K_d=K_d, feedforward=feedforward)
    fast, parts = Controller(p), Controller(p)
    rng = random.Random(5)
    sat = 0
    for k in range(4000):
        h = 1e-4 if k < 2000 else 1e-3
        v = rng.uniform(-1.2, 1.2) if k % 7 else rng.uniform(-0.02, 0.02)
        F = rng.uniform(-9000.0, 9000.0)
        u = fast.step(v, F, h)
        F_d, F_s, D, den = parts._targets(v)
        f_d = ((F_d - F_s) * D + p.f_0 * p.dF_eps * p.dF_eps) / den
        e = (F_d - F) * D / den
        f_c = parts._pid(e, f_d if feedforward else 0.0, h, p.K_p, p.K_i, p.K_d)
        parts._out(F_d, f_d, e, f_c)
        sat += parts.sat == 1.0
        for name in ("u", "F_d", "f_d", "e", "f_c", "raw", "sat", "xi", "xD"):
            assert getattr(fast, name) == getattr(parts, name), (k, name)
        assert u == parts.u
    assert sat > 100  # the clip and the anti-windup were exercised


def test_integral_height_equals_integral_and_height():
    """``integral_height`` (one segment search, for the road FMU) is bit for bit ``(integral, height)``, also
    where it extends the stochastic profile and before its start."""
    import random

    rng = random.Random(2)
    for prof, again in ((StochasticProfile(0.005, 0.5, 4), StochasticProfile(0.005, 0.5, 4)),
                        (brick(1.0, 2.0), brick(1.0, 2.0))):
        x = -0.5
        for _ in range(3000):
            x += rng.uniform(0.0, 0.05)
            assert prof.integral_height(x) == (again.integral(x), again.height(x))

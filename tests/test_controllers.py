"""Controller modes (models.controllers), each against a case with a known answer."""
import math

import numpy as np
import pytest

from models.controller import ControllerParams
from models.controllers import MODES, EkfSmc, ModeParams, SettingEKF, Smith, make_controller
from models.curves import F_HARD, F_SOFT, V_GRID, Table
from models.optimised_gains import GAINS
from models.valve import SECOND_ORDER_PRESETS, Valve, ValveParams
from models.valve_appd import APPENDIX_D, schedule

K_NOM = GAINS[("nominal", 0.0001)]
HARD, SOFT = Table(V_GRID, F_HARD), Table(V_GRID, F_SOFT)


def ctrl(mode, **kw):
    cp = ControllerParams(K_p=K_NOM[0], K_i=K_NOM[1], K_d=K_NOM[2], **kw.pop("cp", {}))
    c = make_controller(cp, ModeParams(mode, **kw))
    c.reset()
    return c


# -- bad inputs -------------------------------------------------------------------
def test_unknown_mode_and_bad_gains_are_named():
    with pytest.raises(ValueError, match=r"mode: must be one of pid, skyhook.*got 'sky'"):
        ModeParams("sky")
    with pytest.raises(ValueError, match=r"c_sky: must be > 0 N.s/m for mode skyhook, got -17500"):
        ModeParams("skyhook", c_sky=-17500)
    with pytest.raises(ValueError, match=r"c_sky: must be > 0 N.s/m for mode skyhook, got nan"):
        ModeParams("skyhook", c_sky=float("nan"))
    with pytest.raises(ValueError, match=r"model_zeta: must be < 1 .*got 1.2"):
        ModeParams("smith", model_zeta=1.2)


# -- skyhook / groundhook ------------------------------------------------------------
@pytest.mark.parametrize("v,v_s", [(0.3, -0.05), (-0.3, 0.25), (0.5, -0.06)])
def test_skyhook_force_is_c_sky_v_s_inside_the_damper_range(v, v_s):
    c = ctrl("skyhook", c_sky=17500.0)
    c.step(v, 0.0, 1e-3, v_s)
    F_s, F_h = 2 * SOFT(v), 2 * HARD(v)
    want = -17500.0 * v_s
    assert min(F_s, F_h) < want < max(F_s, F_h)  # the case is inside the range
    assert c.F_d == want and c.sat == 0.0
    # the valve at the commanded setting gives that force (to the regularisation, eps^2/D^2)
    F = F_s + c.f_c * (F_h - F_s)
    D = F_h - F_s
    assert F == pytest.approx(want, abs=abs(D) * (100.0 / D) ** 2 + 1e-9)


def test_skyhook_demand_outside_the_range_is_clipped_and_flagged():
    c = ctrl("skyhook", c_sky=35000.0)
    v, v_s = 0.3, -0.5  # asks 17.5 kN in compression, far beyond the hard curve
    c.step(v, 0.0, 1e-3, v_s)
    assert c.F_req == 17500.0 and c.F_d == pytest.approx(2 * HARD(v)) and c.sat == 1.0 and c.f_c == pytest.approx(1.0, abs=0.02)
    c.step(v, 0.0, 1e-3, +0.5)  # asks a pulling force in compression: the soft curve is the least it can do
    assert c.F_d == pytest.approx(2 * SOFT(v)) and c.f_c == pytest.approx(0.0, abs=0.02)


def test_groundhook_uses_the_axle_velocity():
    c = ctrl("groundhook", c_ground=5000.0)
    v, v_s = 0.3, 0.1  # v_u = v + v_s = 0.4 m/s
    c.step(v, 0.0, 1e-3, v_s)
    assert c.F_req == pytest.approx(5000.0 * 0.4)


# -- Smith predictor --------------------------------------------------------------
def _smith_loop(mode, r, n, h=1e-3, t_d=0.003, plant_td=None):
    tau, zeta, _ = SECOND_ORDER_PRESETS["nominal"]
    c = Smith(ControllerParams(f_0=0.4), ModeParams(mode, K_p_smith=1.0, K_i_smith=0.004, model_tau=tau,
                                                    model_zeta=zeta, model_t_d=t_d))
    c.reset()
    plant = Valve(ValveParams("second_order", tau, zeta, t_d if plant_td is None else plant_td))
    plant.reset(0.4)
    y, out = 0.4, []
    for k in range(n):
        f_c = c.smith_step(r(k) - y, h)
        y = plant.step(f_c, h)
        out.append(y)
    return np.array(out)


def _delay_free_loop(r, n, h=1e-3):
    tau, zeta, _ = SECOND_ORDER_PRESETS["nominal"]
    plant = Valve(ValveParams("second_order", tau, zeta, 0.0))
    plant.reset(0.4)
    xi, y, out = 0.4, 0.4, []
    for k in range(n):
        e = r(k) - y
        xi_next = xi + 1.0 / 0.004 * e * h
        f_c = 1.0 * e + xi
        xi = xi_next
        y = plant.step(f_c, h)
        out.append(y)
    return np.array(out)


@pytest.mark.parametrize("mode", ["smith", "smith_aw"])
def test_smith_predictor_is_exact_on_a_dead_time_plant_without_saturation(mode):
    """Plant = model: the loop is the delay-free loop delayed by t_d = 3 samples, to rounding."""
    n, d = 300, 3
    r = lambda k: 0.6 if k >= 10 else 0.4  # noqa: E731
    ys = _smith_loop(mode, r, n)
    y0 = _delay_free_loop(r, n)
    np.testing.assert_allclose(ys[d:], y0[:-d], atol=1e-12)
    assert ys.max() < 1.0  # no saturation in this case
    assert abs(ys[-1] - 0.6) < 1e-3


def test_smith_predictor_breaks_under_saturation_and_the_aware_variant_does_not():
    """An unreachable demand (f_d = 1.3 for 0.1 s) then back to 0.5: the textbook form winds up."""
    r = lambda k: 1.3 if 10 <= k < 110 else 0.5  # noqa: E731
    n = 400
    plain = _smith_loop("smith", r, n)
    aware = _smith_loop("smith_aw", r, n)
    after = slice(110 + 40, n)  # from 40 ms after the demand came back
    err_plain = np.sqrt(np.mean((plain[after] - 0.5) ** 2))
    err_aware = np.sqrt(np.mean((aware[after] - 0.5) ** 2))
    assert err_aware < 0.01  # settled
    assert err_plain > 10 * err_aware  # wrecked: the model ran away from the clipped valve


# -- overshoot compensator ----------------------------------------------------------
def _run_overshoot(mode, vs, h=1e-4):
    c = ctrl(mode, v_zone=0.03, a_zone=2.0, exit_time=0.01)
    out = []
    for v in vs:
        c.step(v, 2 * (0.5 * HARD(v) + 0.5 * SOFT(v)), h)
        out.append((c.u, c.zone, c.f_c))
    return c, np.array(out)


@pytest.mark.parametrize("mode", ["overshoot", "overshoot_smooth"])
def test_overshoot_compensator_holds_hard_into_compression_and_soft_into_rebound(mode):
    h = 1e-4
    t = np.arange(0, 0.1, h)
    up = -0.2 + 4.0 * t  # from rebound into compression at 4 m/s^2: zone [-0.03, 0.03] from t = 42.5 to 57.5 ms
    c, out = _run_overshoot(mode, up)
    inside = np.abs(up) < 0.03
    first, last = np.argmax(inside), len(inside) - 1 - np.argmax(inside[::-1])
    assert np.all(out[first:last + 1, 1] == 1.0) and np.all(out[first:last + 1, 0] == 3.0)  # f_c = 1: 3.0 V, the hard end of [40]
    assert out[last + 1, 1] == 0.0
    c2, out2 = _run_overshoot(mode, -up)
    assert np.all(out2[first:last + 1, 1] == -1.0) and np.all(out2[first:last + 1, 0] == 0.5)
    slow = -0.2 + 0.5 * t  # small acceleration: no hold
    _, out3 = _run_overshoot(mode, slow)
    assert np.all(out3[:, 1] == 0.0)


def test_smoothed_exit_removes_the_transient_on_leaving_the_zone():
    h = 1e-4
    t = np.arange(0, 0.1, h)
    up = -0.2 + 4.0 * t
    inside = np.abs(up) < 0.03
    last = len(inside) - 1 - np.argmax(inside[::-1])
    _, abrupt = _run_overshoot("overshoot", up)
    _, smooth = _run_overshoot("overshoot_smooth", up)
    jump_abrupt = abs(abrupt[last + 1, 2] - abrupt[last, 2])
    jump_smooth = abs(smooth[last + 1, 2] - smooth[last, 2])
    assert abrupt[last, 2] == smooth[last, 2] == 1.0
    assert jump_abrupt > 0.2 and jump_abrupt > 20 * jump_smooth  # the study's transient: the rebound integral
    assert jump_smooth < 0.02  # bumpless, blended over exit_time
    assert np.max(np.abs(np.diff(smooth[last:, 2]))) < 0.02


# -- gain scheduling -----------------------------------------------------------------
def test_gain_scheduled_on_a_constant_nominal_table_is_the_pid():
    nom = SECOND_ORDER_PRESETS["nominal"]
    flat = {k: tuple((x,) * 5 for x in nom) for k in APPENDIX_D}
    a, b = ctrl("pid"), ctrl("gain_scheduled", schedule_table=flat)
    rng = np.random.default_rng(1)
    for _ in range(2000):
        v, F = rng.normal(0, 0.3), rng.normal(0, 2000)
        assert a.step(v, F, 1e-4) == b.step(v, F, 1e-4)
    assert b.zone == pytest.approx(1.0)


def test_gain_scheduled_lowers_k_p_on_slow_cells():
    c = ctrl("gain_scheduled")
    c.switch = "SH"
    tau, zeta, td = schedule("SH", 0.052)
    alpha = (2 * zeta * tau + td) / c.T_ref
    assert c.alpha(0.052) == pytest.approx(alpha, rel=1e-12) and alpha > 1.9  # S->H compression 0.052 m/s (App. D):
    # 2 zeta tau + t_d = 16 ms, twice nominal's 8.2 ms
    c.switch = "HM"
    assert c.alpha(1.0) < 1.0  # a fast cell: the optimised gain is kept


# -- EKF and sliding mode -----------------------------------------------------------
def test_ekf_converges_to_a_known_constant_setting():
    rng = np.random.default_rng(7)
    v, f_true, h = 0.3, 0.6, 1e-4
    F_s, D = 2 * SOFT(v), 2 * (HARD(v) - SOFT(v))
    tau, zeta, _ = SECOND_ORDER_PRESETS["nominal"]
    ekf = SettingEKF(0.2, tau, zeta, 50.0 ** 2, 5.0, 0.0, 0.02)  # small process noise: a constant setting
    for _ in range(3000):
        ekf.update(F_s + D * f_true + rng.normal(0, 50.0), F_s, D)
        ekf.predict(f_true, h)
    sd = math.sqrt(ekf.P[0][0])
    assert abs(ekf.x[0] - f_true) < 4 * sd and sd < 0.01


def test_ekf_estimates_the_valve_time_constant():
    """Square-wave commands through a valve with tau = 6 ms: the augmented state finds it from 4.2 ms."""
    rng = np.random.default_rng(3)
    tau_true, zeta, td = 0.006, SECOND_ORDER_PRESETS["nominal"][1], 0.0029
    h, v = 1e-4, 0.3
    F_s, D = 2 * SOFT(v), 2 * (HARD(v) - SOFT(v))
    valve = Valve(ValveParams("second_order", tau_true, zeta, td))
    valve.reset(0.2)
    ekf = SettingEKF(0.2, 0.0042, zeta, 20.0 ** 2, 50.0, 200.0, 0.5)
    d = int(round(td / h))
    cmds = [0.2] * (d + 1)
    est = []
    for k in range(20000):
        u = 0.8 if (k // 400) % 2 else 0.2
        f = valve.step(u, h)
        cmds.append(u)
        ekf.update(F_s + D * f + rng.normal(0, 20.0), F_s, D)
        ekf.predict(cmds[-1 - d], h)
        est.append(ekf.tau)
    tau_ekf = np.mean(est[-5000:])
    assert tau_ekf == pytest.approx(tau_true, rel=0.1)
    # against the least-squares fit [44] of one step response of the same valve (noise 1 % of the step)
    from cosim.workflows.identify import fit_valve
    from models.valve import step_response

    t = np.arange(0, 0.08, 1e-4)
    y = step_response(ValveParams("second_order", tau_true, zeta, td), t) + np.random.default_rng(5).normal(0, 0.01, t.size)
    fit = fit_valve(t, y)
    tau_ls = fit.values["tau"]
    assert tau_ls == pytest.approx(tau_true, rel=0.05)
    assert tau_ekf == pytest.approx(tau_ls, rel=0.15)


def test_sliding_mode_law_gives_the_designed_error_decay_on_a_first_order_valve():
    """Exact state, first-order valve of the model's time constant: s[k+1] = (beta - h K / phi) s[k]."""
    c = EkfSmc(ControllerParams(), ModeParams("ekf_smc", lambda_smc=150.0, K_smc=5.0, phi_smc=0.05))
    c.reset()
    h, tau_eq = 1e-4, 0.005
    a = math.exp(-h / tau_eq)
    f, f_d = 0.40, 0.43  # |s| < phi: inside the boundary layer
    ratio = math.exp(-150.0 * h) - h * 5.0 / 0.05
    s = f_d - f
    for _ in range(50):
        f_c = c.smc_command(f, f_d, tau_eq, h)
        f = a * f + (1 - a) * f_c
        s_new = f_d - f
        assert s_new == pytest.approx(ratio * s, rel=1e-9)
        s = s_new


# -- H-infinity ------------------------------------------------------------------------
def test_hinf_discretisation_matches_the_continuous_design_in_the_band():
    from models import hinf_design as hd

    c = ctrl("hinf")
    h = 1e-4
    c._discretise(h)
    A, B, C, D = (np.array(x, float) for x in (hd.A, hd.B, hd.C, hd.D))
    Ad, Bd, Cd, Dd = np.array(c._Ad), np.array(c._Bd), np.array(c._Cd), c._Dd
    n = len(A)
    for f in (1.0, 4.0, 8.0):
        w = 2 * np.pi * f
        Kc = C @ np.linalg.solve(1j * w * np.eye(n) - A, B) + D
        z = np.exp(1j * w * h)
        Kd = Cd @ np.linalg.solve(z * np.eye(n) - Ad, Bd) + Dd
        assert abs(Kd - Kc) <= 1e-3 * abs(Kc)


def test_hinf_loop_on_the_nominal_valve_meets_the_band_weight():
    """Linear nominal valve with its dead time: the error at 4 Hz is |S (1 - G)| of the reference, below 1/4."""
    from models import hinf_design as hd

    c = ctrl("hinf")
    h = 1e-4
    tau, zeta, td = SECOND_ORDER_PRESETS["nominal"]
    plant = Valve(ValveParams("second_order", tau, zeta, td))
    plant.reset(0.5)
    c._discretise(h)
    x = [0.0] * len(c._Ad)
    y, errs = 0.5, []
    t = np.arange(0, 2.0, h)
    r = 0.5 + 0.1 * np.sin(2 * np.pi * 4.0 * t)
    for k in range(len(t)):
        e = r[k] - y
        u = sum(ci * xi for ci, xi in zip(c._Cd, x)) + c._Dd * e
        x = [sum(a * xj for a, xj in zip(row, x)) + b * e for row, b in zip(c._Ad, c._Bd)]
        y = plant.step(r[k] + u, h)
        errs.append(r[k] - y)
    errs = np.array(errs[len(t) // 2:])
    amp = np.sqrt(2) * np.sqrt(np.mean(errs ** 2)) / 0.1
    w = 2 * np.pi * 4.0
    G = np.exp(-1j * w * td) / (1 - (w * tau) ** 2 + 2j * zeta * tau * w)
    A, B, C, D = (np.array(v, float) for v in (hd.A, hd.B, hd.C, hd.D))
    K = complex(C @ np.linalg.solve(1j * w * np.eye(len(A)) - A, B) + D)
    want = abs((1 - G) / (1 + G * K))
    assert amp == pytest.approx(want, rel=0.05)
    assert amp < 0.25 * abs(1 - G)  # the feedback removes most of the feedforward's error in the band


def test_cached_hinf_design_is_reproduced_by_synthesis():
    pytest.importorskip("control")
    pytest.importorskip("slycot")
    import subprocess
    import sys

    p = subprocess.run([sys.executable, "scripts/synth_hinf.py", "--check"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stdout + p.stderr


@pytest.mark.parametrize("mode", list(MODES))
def test_every_mode_outputs_a_voltage_in_range(mode):
    c = ctrl(mode)
    rng = np.random.default_rng(0)
    for _ in range(500):
        u = c.step(rng.normal(0, 0.3), rng.normal(0, 2000), 1e-4, rng.normal(0, 0.1))
        assert c.p.u_min <= u <= c.p.u_max and 0.0 <= c.f_c <= 1.0 and c.sat in (0.0, 1.0)


def test_ekf_jacobian_is_the_derivative_of_the_closed_form():
    """The covariance propagation uses d(x_next)/dx written out by hand: check it against central differences."""
    from models.valve_appd import propagate

    zeta, h, u = 0.6267, 1e-4, 0.7
    x0 = (0.3, 12.0, 1 / 0.0042)

    def step(x):
        f1, df1 = propagate(x[0], x[1], u, h, 1.0 / x[2], zeta)
        return np.array([f1, df1, x[2]])

    J = np.zeros((3, 3))
    for j, dx in enumerate((1e-6, 1e-3, 1e-2)):
        xp, xm = list(x0), list(x0)
        xp[j] += dx
        xm[j] -= dx
        J[:, j] = (step(xp) - step(xm)) / (2 * dx)
    ekf = SettingEKF(x0[0], 1 / x0[2], zeta, 1.0, 0.0, 0.0, 0.0)
    ekf.x = list(x0)
    ekf._p = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0]  # P = e0 e0^T: P' = J e0 e0^T J^T, column 0 of J
    ekf.predict(u, h)
    np.testing.assert_allclose(np.array(ekf.P)[:, 0], J[:, 0] * J[0, 0], rtol=1e-6, atol=1e-12)
    ekf.x, ekf._p = list(x0), [0.0, 0.0, 0.0, 0.0, 0.0, 1.0]  # P = e2 e2^T: column 2 of J
    ekf.predict(u, h)
    np.testing.assert_allclose(np.array(ekf.P)[:, 2], J[:, 2] * J[2, 2], rtol=1e-5, atol=1e-12)
    ekf.x, ekf._p = list(x0), [0.0, 0.0, 0.0, 1.0, 0.0, 0.0]  # column 1
    ekf.predict(u, h)
    np.testing.assert_allclose(np.array(ekf.P)[:, 1], J[:, 1] * J[1, 1], rtol=1e-6, atol=1e-12)


def test_online_tau_zeta_estimate_against_the_least_squares_fit():
    """App. D cell soft->hard, compression, 0.26 m/s: the 4-state EKF [43] on a square-wave record and the
    least-squares fit [44] of one step both find tau and zeta (t_d given to the EKF, fitted by [44])."""
    from cosim.workflows.identify import fit_valve
    from models.controllers import ValveParameterEKF
    from models.valve import step_response

    tau, zeta, td = schedule("SH", 0.26)
    h, v = 1e-4, 0.26
    F_s, D = 2 * SOFT(v), 2 * (HARD(v) - SOFT(v))
    rng = np.random.default_rng(3)
    valve = Valve(ValveParams("second_order", tau, zeta, td))
    valve.reset(0.2)
    ekf = ValveParameterEKF(0.2, 0.0042, 0.6267, 20.0 ** 2)
    d = int(round(td / h))
    cmds = [0.2] * (d + 1)
    est = []
    for k in range(12000):
        u = 0.8 if (k // 400) % 2 else 0.2
        f = valve.step(u, h)
        cmds.append(u)
        ekf.update(F_s + D * f + rng.normal(0, 20.0), F_s, D)
        ekf.predict(cmds[-1 - d], h)
        est.append((ekf.tau, ekf.zeta))
    tau_ekf, zeta_ekf = np.mean(est[-3000:], axis=0)
    t = np.arange(0, 0.08, 1e-4)
    y = step_response(ValveParams("second_order", tau, zeta, td), t) + rng.normal(0, 20.0 / (0.6 * abs(D)), t.size)
    ls = fit_valve(t, y).values
    for name, e_, l_, true in (("tau", tau_ekf, ls["tau"], tau), ("zeta", zeta_ekf, ls["zeta"], zeta)):
        assert e_ == pytest.approx(true, rel=0.05), name
        assert l_ == pytest.approx(true, rel=0.05), name
    assert ls["t_d"] == pytest.approx(td, abs=3e-4)

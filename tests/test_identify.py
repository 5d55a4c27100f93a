"""Identification tests (VDA, warming, constant velocity, voltage steps, valve fit, ZN) through our FMUs."""
import pytest

from cosim.workflows.identify import (STUDY_WARMING, constant_velocity_test, fit_valve, vda_test, voltage_step_test,
                            warming_table, ziegler_nichols)
from models.curves import F_HARD, F_SOFT, V_GRID, Table
from models.damper import BesingerDamper
from models.valve import SECOND_ORDER_PRESETS
from models.whitebox import WhiteboxDamper


def test_vda_controllable_points_lie_on_the_hard_curve(fmu_dir):
    """At a held hard setting F = 2 F_hard(v): the work-diagram peaks are the curve at A w.

    The peak is sampled at 1 ms: the velocity of the nearest sample is within
    A w (1 - cos(w h / 2)) of the peak, a relative 3e-6 at 200 rpm."""
    r = vda_test("controllable", hubs=(0.05, 0.1), rpms=(50, 200), voltage=3.0)
    hard = Table(V_GRID, F_HARD)
    for p in r.points:
        assert p.F_compression == pytest.approx(2 * hard(p.v_peak), rel=1e-4)
        assert p.F_rebound == pytest.approx(2 * hard(-p.v_peak), rel=1e-4)
        assert p.work > 0  # a passive damper dissipates


def test_vda_whitebox_points_and_asymmetry(fmu_dir):
    r = vda_test("whitebox", hubs=(0.05,), rpms=(25, 100, 200))
    d = WhiteboxDamper()
    d.reset(0.2)
    gas = d.force(0.0, 0.2)
    for p in r.points:
        # peak velocity is at mid stroke q0; the gas temperature swing changes the gas force by a few %
        assert p.F_compression == pytest.approx(d.force(p.v_peak, 0.2), abs=0.05 * gas + 1.0)
        assert p.F_rebound == pytest.approx(d.force(-p.v_peak, 0.2), abs=0.05 * gas + 1.0)
        assert abs(p.F_rebound) > 1.5 * abs(p.F_compression)  # asymmetric: soft compression
    Fc = [p.F_compression for p in r.points]
    assert Fc == sorted(Fc)


def test_warming_table_reproduced():
    w = warming_table()
    assert 1800 < w.c_oil < 2000  # a mineral oil's heat capacity, J/(kg K)
    for row in w.rows:
        assert row.energy == pytest.approx(row.energy_formula, rel=1e-6)  # the study's 333 pi^2 rpm hub^2
        # the study prints 2-3 digits and its rows are not exactly proportional: within 0.02 K
        assert row.dT == pytest.approx(STUDY_WARMING[row.rpm], abs=0.02)


def test_constant_velocity_test(fmu_dir):
    pts = constant_velocity_test("controllable", velocities=(-0.52, -0.13, 0.13, 1.0), voltage=0.5)
    soft = Table(V_GRID, F_SOFT)
    for v, F in pts:
        assert F == pytest.approx(2 * soft(v), rel=1e-9)


@pytest.mark.parametrize("preset", list(SECOND_ORDER_PRESETS))
def test_valve_fit_recovers_known_parameters(fmu_dir, preset):
    """Simulated soft-to-hard step at 0.26 m/s with noise of std 0.02: the truth is inside ~3 standard errors
    and the standard errors are small."""
    tau, zeta, t_d = SECOND_ORDER_PRESETS[preset]
    s = voltage_step_test(-0.26, 0.5, 3.0, valve=preset, noise=0.02, seed=7)
    f = fit_valve(s.t, s.y)
    for k, true in (("tau", tau), ("zeta", zeta), ("t_d", t_d)):
        assert abs(f.values[k] - true) <= 3.5 * f.stderr[k], (k, f.values[k], true, f.stderr[k])
        assert f.stderr[k] < 0.15 * true
    assert f.residual_std == pytest.approx(0.02, rel=0.25)


def test_first_order_fit(fmu_dir):
    s = voltage_step_test(0.5, 3.0, 0.5, valve="first_order", noise=0.01, seed=1)
    f = fit_valve(s.t, s.y, model="first_order")
    assert f.values["tau"] == pytest.approx(0.0065, abs=3.5 * f.stderr["tau"])
    assert f.values["t_d"] < 3.5 * f.stderr["t_d"] + 1e-4


def test_ziegler_nichols_tunings():
    z = ziegler_nichols("nominal")
    assert z.ziegler_nichols == pytest.approx((0.6 * z.g_0, 0.5 * z.T_0, 0.125 * z.T_0))
    assert z.study_optimised == pytest.approx((0.6 * z.g_0, 0.35 * z.T_0, 0.22 * z.T_0))
    slow, fast = ziegler_nichols("maximal"), ziegler_nichols("minimal")
    assert fast.T_0 < z.T_0 < slow.T_0  # slower valves oscillate slower


def test_besinger_is_linear_and_delayed():
    d = BesingerDamper(c_soft=1000.0, c_hard=5000.0, t_delay=0.003, n_parallel=1.0)
    d.reset(0.5, 0.0)
    F = [d.step(0.2 if k >= 2 else 0.0, 0.0, 3.0, 1e-3) for k in range(10)]
    assert F[4] == 0.0 and F[5] == pytest.approx(5000.0 * 0.2)  # 3 ms after both the velocity and the voltage
    assert BesingerDamper().c_hard > BesingerDamper().c_soft > 0
    with pytest.raises(ValueError, match="t_delay: must be >= 0 s, got -1"):
        BesingerDamper(t_delay=-1)


def test_cli_tune_names_the_study_rule_not_our_optimised_gains(tmp_path):
    """``cosim identify tune`` prints and writes the study's K_i = 0.35 T_0, K_d = 0.22 T_0 rule under its own name
    (``study_optimised``): ``optimised`` is the scipy-optimised cached gains, a different thing."""
    import json
    import subprocess
    import sys

    p = subprocess.run([sys.executable, "-m", "cosim.cli", "identify", "tune", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "study_optimised:" in p.stdout and "\noptimised:" not in p.stdout
    z = json.loads((tmp_path / "tune.json").read_text())
    assert "study_optimised" in z and "optimised" not in z
    assert z["study_optimised"][1] == pytest.approx(0.35 * z["T_0"])

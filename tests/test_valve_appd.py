"""App. D valve (our reconstruction): the table's ranges and trends, the schedule, exact step responses."""
import math

import numpy as np
import pytest

from models.damper import ControllableDamper, DamperParams
from models.valve import ValveParams, step_response
from models.valve_appd import (APPENDIX_D, DIRECTIONS, FILLED, SWITCHES, V_APPD, AppendixDValve, classify_switch,
                               fill_blanks, schedule)


def _cells(table):
    for (sw, d), (tau, zeta, td) in table.items():
        for i in range(len(V_APPD)):
            yield sw, d, i, tau[i], zeta[i], td[i]


def test_table_has_every_cell_and_the_studys_ranges():
    assert set(APPENDIX_D) == {(s, d) for s in SWITCHES for d in DIRECTIONS}
    cells = list(_cells(FILLED))
    assert len(cells) == 6 * 2 * 5
    taus = sorted(c[3] for c in cells)
    zetas = [c[4] for c in cells]
    tds = [c[5] for c in cells]
    assert taus[0] == pytest.approx(0.002) and taus[-1] == 0.035  # the one outlier
    assert 0.002 <= taus[-2] <= 0.016  # every other cell within 2-16 ms
    assert min(zetas) == pytest.approx(0.33) and max(zetas) == pytest.approx(0.85)
    assert min(tds) == 0.0 and max(tds) == pytest.approx(0.021)


def test_steps_into_hard_are_slower_with_longer_dead_time():
    for d in DIRECTIONS:
        for i in range(len(V_APPD)):
            for into, outof in (("SH", "HS"), ("MH", "HM")):
                assert FILLED[(into, d)][0][i] > FILLED[(outof, d)][0][i]
                assert FILLED[(into, d)][2][i] > FILLED[(outof, d)][2][i]


def test_valve_is_slow_below_0_1_m_s():
    """At 0.052 m/s every switch's 90 % time is more than twice its time at 0.26 m/s."""
    t = np.linspace(0, 0.3, 30001)
    for sw in SWITCHES:
        for d in DIRECTIONS:
            sgn = 1.0 if d == "compression" else -1.0
            t90 = []
            for v in (0.052, 0.26):
                tau, zeta, td = schedule(sw, sgn * v)
                y = step_response(ValveParams("second_order", tau, zeta, td), t)
                t90.append(t[np.argmax(y >= 0.9)])
            assert t90[0] > 2 * t90[1], (sw, d, t90)


def test_blank_cell_rule():
    # interior blank: linear in ln|v|
    tab = {k: v for k, v in APPENDIX_D.items()}
    tau, zeta, td = tab[("SH", "compression")]
    tab[("SH", "compression")] = ((tau[0], None, tau[2], tau[3], tau[4]), zeta, td)
    filled = fill_blanks(tab)
    w = (math.log(0.13) - math.log(0.052)) / (math.log(0.26) - math.log(0.052))
    assert filled[("SH", "compression")][0][1] == pytest.approx(tau[0] + w * (tau[2] - tau[0]), rel=1e-12)
    # end blanks of the shipped table: the mirror row's ratio
    mh_c, mh_r = APPENDIX_D[("MH", "compression")], APPENDIX_D[("MH", "rebound")]
    assert FILLED[("MH", "rebound")][0][4] == pytest.approx(mh_r[0][3] * mh_c[0][4] / mh_c[0][3], rel=1e-12)
    ms_c, ms_r = APPENDIX_D[("MS", "compression")], APPENDIX_D[("MS", "rebound")]
    assert FILLED[("MS", "rebound")][2][0] == pytest.approx(ms_r[2][1] * ms_c[2][0] / ms_c[2][1], rel=1e-12)
    # hold when the mirror is blank too
    tab2 = dict(APPENDIX_D)
    c, r = tab2[("HS", "compression")], tab2[("HS", "rebound")]
    tab2[("HS", "compression")] = ((None,) + c[0][1:], c[1], c[2])
    tab2[("HS", "rebound")] = ((None,) + r[0][1:], r[1], r[2])
    assert fill_blanks(tab2)[("HS", "compression")][0][0] == c[0][1]


def test_schedule_lookup():
    tau, zeta, td = APPENDIX_D[("HM", "rebound")]
    assert schedule("HM", -0.26) == (tau[2], zeta[2], td[2])  # a cell, rebound for v < 0
    assert schedule("HM", 0.26) == tuple(c[2] for c in APPENDIX_D[("HM", "compression")])
    assert schedule("HM", -0.01) == (tau[0], zeta[0], td[0])  # held below 0.052
    assert schedule("HM", -3.0) == (tau[4], zeta[4], td[4])  # held above 1.0
    v = math.sqrt(0.26 * 0.52)  # half way in ln|v|
    got = schedule("HM", -v)
    for g, c in zip(got, (tau, zeta, td)):
        assert g == pytest.approx(0.5 * (c[2] + c[3]), rel=1e-12)
    with pytest.raises(ValueError, match="switch: must be one of .*got 'XY'"):
        schedule("XY", 0.1)


@pytest.mark.parametrize("a,b,want", [(0.0, 1.0, "SH"), (1.0, 0.0, "HS"), (0.6, 1.0, "MH"), (1.0, 0.6, "HM"),
                                      (0.6, 0.0, "MS"), (0.0, 0.6, "SM"), (0.0, 0.2, "SM"), (0.95, 1.0, "MH"),
                                      (0.1, 0.0, "MS"), (0.62, 0.5, "MS"), (0.15, 0.85, "SH")])
def test_switch_direction_from_the_sign_of_the_change(a, b, want):
    assert classify_switch(a, b) == want


@pytest.mark.parametrize("sw,v,u0,u1", [("SH", 0.26, 0.0, 1.0), ("HS", -0.52, 1.0, 0.0), ("MH", 0.13, 0.6, 1.0),
                                        ("SM", -0.052, 0.0, 0.6)])
@pytest.mark.parametrize("h", [1e-3, 1e-4])
def test_step_response_is_the_analytic_second_order_with_dead_time(sw, v, u0, u1, h):
    """At a fixed cell (constant velocity) a command step gives [42]'s closed form, dead time not a step multiple."""
    tau, zeta, td = schedule(sw, v)
    valve = AppendixDValve()
    valve.v = v
    valve.reset(u0)
    n = int(round(0.06 / h))
    f = []
    for _ in range(n):
        f.append(valve.step(u1, h))
    assert valve.switch == sw and valve.t_d == td
    t = h * np.arange(1, n + 1)
    want = u0 + step_response(ValveParams("second_order", tau, zeta, td), t, u1 - u0)
    np.testing.assert_allclose(f, want, atol=1e-12)


def test_damper_with_appendix_d_valve_and_dead_time_change():
    """Through the damper: force follows [39] with the valve setting; the dead-time read never runs backwards."""
    d = ControllableDamper(DamperParams(valve=ValveParams.preset("appendix_d")))
    d.reset(0.5, 0.26)
    F = np.array([d.step(0.26, 0.0, 3.235, 1e-3) for _ in range(60)])
    tau, zeta, td = schedule("SH", 0.26)
    f = step_response(ValveParams("second_order", tau, zeta, td), 1e-3 * np.arange(1, 61))
    np.testing.assert_allclose(F, 2 * (f * d.hard(0.26) + (1 - f) * d.soft(0.26)), rtol=1e-12)
    assert F[0] == pytest.approx(2 * d.soft(0.26))  # nothing moves within the dead time
    # velocity drops to 0.052 m/s: the dead time grows from 6.5 to 21 ms, the valve holds its input
    v = AppendixDValve()
    v.v = 0.26
    v.reset(0.0)
    out = [v.step(1.0, 1e-3) for _ in range(3)]
    v.v = 0.052
    out += [v.step(1.0, 1e-3) for _ in range(130)]
    # the command stepped at t = 0; with 21 ms from the 4th step on it arrives after 21 ms (not 6.5 ms)
    assert all(x == 0.0 for x in out[:21]) and out[21] > 0.0
    assert out[-1] > 0.9


def test_damper_fmu_valve_appendix_d_on_the_hump(fmu_dir):
    """The FMU option: scheduled dead time visible as an output, slower than nominal at low velocity."""
    from cosim.engine.master import simulate
    from cosim.engine.scenario import load_scenario

    s = load_scenario("scenarios/hump_nominal.yaml", overrides={
        "experiment.stop": 2.0, "damper.valve": "appendix_d",
        "record.variables": ["damper.valve_t_d", "damper.valve_tau", "vehicle.v", "vehicle.a_d", "damper.F", "controller.F_d"]})
    r = simulate(s)
    td, v = np.asarray(r["damper.valve_t_d"]), np.asarray(r["vehicle.v"])
    assert td.min() >= 0.0 and td.max() <= 0.021 + 1e-12
    slow = np.abs(v) < 0.052
    assert slow.any() and (~slow).any()
    assert td[slow].mean() > td[~slow].mean()  # low velocity: the slow cells
    assert np.isfinite(r["damper.F"]).all()

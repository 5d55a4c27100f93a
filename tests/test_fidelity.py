"""The design study as it has it: §6.5 curve polarity, PID [55] on the error only, cached optimised
gains, the ECU (1 ms) controller on a 0.1 ms plant, and the smaller fixes (rig amplitude, road level,
Besinger valve option)."""
import math

import numpy as np
import pytest

from cosim.errors import SimulationError
from cosim.engine.master import simulate
from cosim.engine.scenario import load_scenario
from models.controller import Controller, ControllerParams
from models.curves import F_D_COMPRESSION, F_D_REBOUND, F_HARD, F_PASSIVE, F_SOFT, V_GRID, Table, ohlins_laws
from models.damper import BesingerDamper
from models.valve import Valve, ValveParams


@pytest.mark.parametrize("v", [-2.0, -1.1, -0.4, -0.1, -0.02, 0.02, 0.1, 0.4, 1.1, 2.0])
def test_desired_setting_has_the_study_polarity(v):
    """[53] with two Öhlins: 0.15 in rebound (near soft), 0.85 in compression (near hard), at every speed."""
    hard, soft, pas = Table(V_GRID, F_HARD), Table(V_GRID, F_SOFT), Table(V_GRID, F_PASSIVE)
    f_d = (pas(v) - 2 * soft(v)) / (2 * hard(v) - 2 * soft(v))
    assert f_d == pytest.approx(F_D_REBOUND if v < 0 else F_D_COMPRESSION, abs=1e-9)
    assert (F_D_REBOUND, F_D_COMPRESSION) == (0.15, 0.85)


def test_a_reversal_with_the_setting_held_gives_the_study_overshoot():
    """Held at the rebound setting into compression: too little force; held at the compression setting
    into rebound: too much (magnitude). §6.5."""
    hard, soft, pas = Table(V_GRID, F_HARD), Table(V_GRID, F_SOFT), Table(V_GRID, F_PASSIVE)
    v = 0.2
    assert 2 * (F_D_REBOUND * hard(v) + (1 - F_D_REBOUND) * soft(v)) < pas(v)
    assert abs(2 * (F_D_COMPRESSION * hard(-v) + (1 - F_D_COMPRESSION) * soft(-v))) > abs(pas(-v))


def test_wider_spread_keeps_the_desired_setting():
    h, s = ohlins_laws(0.7, 1.15)
    for v in (-0.5, 0.5):
        p = F_PASSIVE[V_GRID.index(v)] if v in V_GRID else Table(V_GRID, F_PASSIVE)(v)
        f_d = (p - 2 * s.force(v)) / (2 * h.force(v) - 2 * s.force(v))
        assert f_d == pytest.approx(0.15 if v < 0 else 0.85, abs=1e-3)  # table vs law: interpolation error
    with pytest.raises(ValueError, match="must bracket the passive curve"):
        ohlins_laws(1.2, 1.1)


def test_pid_acts_on_the_error_only_and_feedforward_is_an_option():
    """K_p = 0, no integral: the study's PID outputs its integrator's start f_0 whatever f_d is;
    with feedforward the setting is f_d [53]."""
    v = -0.4
    plain = Controller(ControllerParams(dF_eps=1e-6, K_p=0.0, K_i=math.inf, f_0=0.4))
    plain.step(v, -3000.0, 1e-3)
    assert plain.f_c == pytest.approx(0.4) and plain.f_d == pytest.approx(F_D_REBOUND)
    ff = Controller(ControllerParams(dF_eps=1e-6, K_p=0.0, K_i=math.inf, feedforward=True))
    ff.step(v, -3000.0, 1e-3)
    assert ff.f_c == pytest.approx(F_D_REBOUND)


def test_pid_is_55_discretised():
    """P + I, held error: f_c[k] = f_0 + K_p e + (K_p / K_i) h sum_{j<k} e (integral by rectangle rule)."""
    Kp, Ki, h = 0.8, 0.02, 1e-3
    c = Controller(ControllerParams(dF_eps=1e-6, K_p=Kp, K_i=Ki, f_0=0.3))
    v = 0.3
    D = 2 * (c.hard(v) - c.soft(v))
    F = c.passive(v) - 0.05 * D  # error e = 0.05 [54], held
    out = []
    for _ in range(5):
        c.step(v, F, h)
        out.append(c.f_c)
    e = c.e
    assert e == pytest.approx(0.05, rel=1e-9)
    expect = [0.3 + Kp * e + Kp / Ki * h * e * k for k in range(5)]
    np.testing.assert_allclose(out, expect, rtol=1e-12)


def _short(name, stop=0.5, **over):
    return load_scenario(f"scenarios/{name}.yaml", overrides={"experiment.stop": stop, **over})


def test_optimised_gains_are_the_cached_ones(fmu_dir):
    from models.optimised_gains import GAINS

    assert ("nominal", 0.0001) in GAINS and ("nominal", 0.001) in GAINS
    manual = dict(zip(("controller.K_p", "controller.K_i", "controller.K_d"), GAINS[("nominal", 0.0001)]))
    a = simulate(_short("hump_nominal", 1.2))
    b = simulate(_short("hump_nominal", 1.2, **{"controller.tuning": "manual", **manual}))
    np.testing.assert_array_equal(a["controller.u"], b["controller.u"])


def test_missing_optimised_gains_is_a_clear_error(fmu_dir):
    with pytest.raises(SimulationError, match=r"no optimised gains cached for valve 'maximal' at tuning_step "
                                              r"0.0001 s .*run scripts/optimise_gains.py") as exc:
        simulate(_short("hump_maximal", **{"controller.tuning_valve": "maximal"}))
    assert exc.value.component == "controller"


def test_ecu_controller_samples_every_ms_and_holds_u(fmu_dir):
    """ecu_stochastic_nominal: the plant at 0.1 ms, the controller's u constant over each 1 ms step."""
    s = load_scenario("scenarios/ecu_stochastic_nominal.yaml", overrides={"experiment.stop": 0.3})
    assert s.experiment.step == 1e-4 and s.experiment.step_multiples == {"road": 10, "controller": 10}
    from dataclasses import replace

    s = replace(s, record_every=1)
    r = simulate(s)
    u = r["controller.u"][1:].reshape(-1, 10)  # rows: base steps 10j+1 .. 10j+10 follow the step at 10j
    assert np.all(u == u[:, :1]) and np.any(np.diff(u[:, 0]) != 0)
    F = r["damper.F"][1:].reshape(-1, 10)
    assert np.any(F != F[:, :1])  # the damper force changes within a controller step


def test_vda_amplitude_is_the_hub():
    from models.rig import Rig

    r = Rig("sine", hub=0.1, rpm=25.0)
    q, v, _ = r.state(0.0)
    assert v == pytest.approx(0.1 * 2 * math.pi * 25 / 60) and v == pytest.approx(0.26, abs=0.002)


def test_road_default_level_is_the_calibrated_one():
    import sys
    from pathlib import Path

    from models.road import SIGMA_DAF_BRICKS, make_profile

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "fmus"))
    from road_slave import Road

    start = {v.name: v.start for v in Road.VARIABLES}
    assert start["sigma"] == SIGMA_DAF_BRICKS == make_profile("stochastic", 10.0).sigma


def test_besinger_with_valve_dynamics_follows_the_valve_then_the_delay():
    h, vp = 1e-4, ValveParams.preset("nominal")
    d = BesingerDamper(1000.0, 5000.0, t_delay=0.003, n_parallel=1.0, valve=vp)
    d.reset(0.5, -0.2)
    ref = Valve(vp)
    ref.reset(0.0)
    f_ref = [ref.step(1.0, h) for _ in range(200)]
    F = [d.step(-0.2, 0.0, 3.0, h) for _ in range(200)]
    m = int(round(0.003 / h))
    expect = [-0.2 * (1000.0 + 4000.0 * (f_ref[k - m] if k >= m else 0.0)) for k in range(200)]
    np.testing.assert_allclose(F, expect, rtol=1e-9, atol=1e-9)
    plain = BesingerDamper(1000.0, 5000.0, t_delay=0.003, n_parallel=1.0)
    plain.reset(0.5, -0.2)
    assert [plain.step(-0.2, 0.0, 3.0, h) for _ in range(m + 2)][-1] == pytest.approx(-0.2 * 5000.0)

"""White-box monotube damper: static force [38], gas-temperature transient, swing scaling, blow-off."""
import math

import numpy as np
import pytest

from models.curves import PASSIVE_DAF95
from models.whitebox import A_ANN, A_R, WhiteboxDamper, WhiteboxParams


@pytest.mark.parametrize("T", [273.0, 293.0, 323.0, 333.0])
@pytest.mark.parametrize("q", [0.0, 0.1, 0.3, 0.4])
def test_static_force_is_38(q, T):
    d = WhiteboxDamper(WhiteboxParams(T_tube=T))
    d.reset(q)
    p = d.p
    assert d.force(0.0, q) == pytest.approx(p.m_g * p.R * T / (p.q_max - q), rel=1e-12)


def test_static_force_magnitudes_of_the_study():
    d = WhiteboxDamper()
    d.reset()
    assert 45 < d.force(0.0, 0.0) < 55  # "about 50 N at full extension"
    assert 450 < d.force(0.0, 0.4) < 600  # "about 450-570 N near q = 0.4 m"
    cold, hot = WhiteboxDamper(WhiteboxParams(T_tube=273.0)), WhiteboxDamper(WhiteboxParams(T_tube=333.0))
    cold.reset(), hot.reset()
    assert hot.force(0, 0.2) / cold.force(0, 0.2) == pytest.approx(333 / 273)  # ~20 % from 0 to 60 C


def test_gas_temperature_transient_dies_out_within_0_2_s():
    """After a fast compression stroke the gas relaxes to T_tube with tau = m_g c_v / lambda_g = 24 ms."""
    d = WhiteboxDamper()
    d.reset(0.1)
    h = 1e-4
    for k in range(500):  # 50 ms at 2 m/s... 0.1 m stroke at 2 m/s
        d.step(2.0, 0.1 + 2.0 * k * h, h)
    dT0 = d.T3 - d.p.T_tube
    assert dT0 > 5.0
    for _ in range(2000):  # 0.2 s at rest
        d.step(0.0, 0.2, h)
    assert abs(d.T3 - d.p.T_tube) < 0.01 * dT0
    assert d.p.tau_T == pytest.approx(0.0240, rel=0.01)


def test_exact_relaxation_at_rest():
    d = WhiteboxDamper()
    d.reset(0.2, T3=313.0)
    d.step(0.0, 0.2, 0.01)
    assert d.T3 - 293.0 == pytest.approx(20.0 * math.exp(-0.01 / d.p.tau_T), rel=1e-12)


def test_temperature_swing_scales_with_tube_temperature():
    """[33] is linear in T_3 for a given motion: the swing amplitude scales as T_tube (273 vs 323 K)."""
    amp = {}
    for T in (273.0, 323.0):
        d = WhiteboxDamper(WhiteboxParams(T_tube=T))
        d.reset(0.2)
        h, w, A = 1e-4, 2 * math.pi * 2.0, 0.05
        Ts = []
        for k in range(20000):
            t = k * h
            Ts.append(d.T3)
            d.step(A * w * math.cos(w * t), 0.2 + A * math.sin(w * t), h)
        Ts = np.array(Ts[10000:])
        amp[T] = Ts.max() - Ts.min()
    assert amp[323.0] / amp[273.0] == pytest.approx(323 / 273, rel=0.01)


def test_blow_off_forces_with_the_studys_pressures_and_matched():
    d = WhiteboxDamper()
    d.reset()
    gas = d.force(0.0, 0.0)
    # study pressures on the annulus: 1564 N and 5223 N of damping force (not the 2500/8000 N targets)
    assert gas - d.force(-0.1, 0.0) == pytest.approx(1.09e6 * A_ANN, rel=1e-12)
    assert gas - d.force(-1.1, 0.0) == pytest.approx(3.64e6 * A_ANN, rel=1e-12)
    assert 1.09e6 * A_ANN == pytest.approx(1564, abs=1) and 3.64e6 * A_ANN == pytest.approx(5223, abs=1)
    m = WhiteboxDamper(WhiteboxParams.matched())
    m.reset()
    for v in (-1.5, -1.1, -0.5, -0.1, -0.03, 0.05, 0.4, 1.2):
        assert m.force(v, 0.0) - m.force(0.0, 0.0) == pytest.approx(PASSIVE_DAF95.force(v), rel=1e-9)


def test_force_velocity_loop_is_not_symmetric():
    """VDA-like sine: the force-displacement loop differs between compression and rebound."""
    d = WhiteboxDamper()
    d.reset(0.2)
    h, w, A = 1e-4, 2 * math.pi * 1.0, 0.05
    F = [d.step(A * w * math.cos(w * k * h), 0.2 + A * math.sin(w * k * h), h) for k in range(20000)]
    F = np.array(F[10000:])
    assert abs(F.max()) < 0.6 * abs(F.min())  # soft compression, hard rebound
    assert A_R > 0


def test_bottoming_is_an_error():
    d = WhiteboxDamper()
    with pytest.raises(ValueError, match="reaches q_max=0.4393 m"):
        d.step(0.1, 0.44, 1e-3)

"""identify step --data and identify vda --data refuse a record that is not the test they evaluate (the Dyke
white-noise record: 1053 voltage switches, a random stroke), with the reason; the tests themselves still load."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.workflows.data import DataError
from cosim.workflows.identify import fit_valve
from cosim.workflows.identify_out import step_from_data, vda_from_data

DYKE = Path("/work/shared/data/dyke-mr-damper/dataset.yaml")
HEADER = "time,displacement,velocity,voltage,force"


def _save(path, t, q, v, u, F):
    np.savetxt(path, np.column_stack([t, q, v, u, F]), delimiter=",", header=HEADER, comments="", fmt="%.12g")
    return path


def _step_record(path, v=-0.26, noise=0.0, v_ramp=0.0, t_next=None, fs=1000.0, seed=0):
    """A voltage step 0.5 -> 3.0 V at t = 0.1 s at constant velocity: the force follows the study's
    second-order valve (tau 4.2 ms, zeta 0.63, t_d 2.9 ms) from -2704 N to -7000 N."""
    from models.valve import ValveParams, step_response

    t = np.arange(int(round(0.18 * fs)) + 1) / fs
    y = step_response(ValveParams("second_order", 4.2e-3, 0.63, 2.9e-3), np.clip(t - 0.1, 0.0, None)) * (t >= 0.1)
    F = -2704.0 + (-7000.0 + 2704.0) * y
    u = np.where(t >= 0.1, 3.0, 0.5)
    if t_next is not None:
        u = np.where(t >= t_next, 0.5, u)
    vel = v + v_ramp * (t - 0.1)
    rng = np.random.default_rng(seed)
    F = F + noise * 4296.0 * rng.normal(size=t.size)
    return _save(path, t, 0.2 + np.cumsum(vel) / fs, vel, u, F)


def _sine_record(path, hub=0.05, rpm=100.0, cycles=6, fs=1000.0, u=None):
    w = 2 * np.pi * rpm / 60
    t = np.arange(int(round(cycles * 60 / rpm * fs)) + 1) / fs
    q, v = 0.2 + hub * np.sin(w * t), hub * w * np.cos(w * t)
    volt = np.full_like(t, 3.0) if u is None else u(t)
    return _save(path, t, q, v, volt, 3000.0 * v + 200.0 * np.sign(v))


def test_identify_step_refuses_the_dyke_white_noise_record():
    with pytest.raises(DataError, match=r"dataset\.yaml: not a voltage step test \(one voltage step at constant "
                                        r"velocity\): the velocity is not constant around the step .* sign change.*; "
                                        r"a step test holds it within 20 % of one value"):
        step_from_data(DYKE)


def test_identify_vda_refuses_the_dyke_white_noise_record():
    with pytest.raises(DataError, match=r"dataset\.yaml: not a VDA test \(a steady sinusoidal stroke at one voltage\): "
                                        r"the stroke in its last cycle .* is not a sine: .* the voltage switches 7 "
                                        r"times during the last stroke cycle .*1053 switches in the record"):
        vda_from_data(DYKE)


def test_a_real_step_test_passes_with_noise_and_its_fit_recovers_the_valve(tmp_path):
    st = step_from_data(_step_record(tmp_path / "s.csv", noise=0.01))
    f = fit_valve(st.t, st.y)
    assert f.values["tau"] == pytest.approx(4.2e-3, rel=0.05) and f.values["zeta"] == pytest.approx(0.63, rel=0.05)
    assert f.at_bound == ()


@pytest.mark.parametrize("kw,match", [
    (dict(v_ramp=6.0), r"the velocity is not constant around the step \(t = 0\.08-0\.18 s\): from -0\.35 to "
                       r"0\.19 m/s \(5th-95th percentile\), median -0\.08 m/s, 1 sign change"),
    (dict(noise=0.3), r"the force is not steady: its standard deviation is [\d.]+ N before the step"),
    (dict(t_next=0.116), r"the force has not settled by t = 0\.115 s: the normalised response still changes by "
                         r"0\.127 over the last 25 % of the 15 ms after the step"),
])
def test_a_step_record_that_breaks_the_test_is_refused_with_the_reason(tmp_path, kw, match):
    with pytest.raises(DataError, match=r"not a voltage step test .*" + match):
        step_from_data(_step_record(tmp_path / "s.csv", **kw))


def test_a_real_vda_record_passes_and_a_switching_or_unsteady_one_is_refused(tmp_path):
    p = vda_from_data(_sine_record(tmp_path / "ok.csv")).points[0]
    assert p.hub == pytest.approx(0.05, rel=1e-3) and p.rpm == pytest.approx(100.0, rel=1e-3)
    assert p.v_peak == pytest.approx(0.05 * 2 * np.pi * 100 / 60, rel=1e-3)
    with pytest.raises(DataError, match=r"not a VDA test .*the voltage switches 3 times during the last stroke cycle"):
        vda_from_data(_sine_record(tmp_path / "sw.csv", u=lambda t: np.where((t % 0.4) < 0.2, 0.5, 3.0)))
    # 100 rpm, then 120 rpm from half-way through a cycle at t = 2.7 s: the last two cycles last 550 and 500 ms
    t = np.arange(3501) / 1000.0
    w = 2 * np.pi * np.where(t < 2.7, 100.0, 120.0) / 60
    phase = np.concatenate([[0.0], np.cumsum(w[:-1]) / 1000.0])
    _save(tmp_path / "un.csv", t, 0.05 * np.sin(phase), 0.05 * w * np.cos(phase), np.full_like(t, 3.0),
          3000 * 0.05 * w * np.cos(phase))
    with pytest.raises(DataError, match=r"not a VDA test .*the stroke is not steady: the last cycle lasts 50\d ms "
                                        r"with amplitude 50 mm, the one before 55\d ms"):
        vda_from_data(tmp_path / "un.csv")


def test_switches_counts_a_ramped_switch_once_and_a_bound_fit_is_flagged():
    from cosim.workflows.identify_out import switches

    u = np.array([0.5] * 5 + [1.5, 2.5, 3.0] + [3.0] * 5 + [0.5] * 5)
    assert switches(u).tolist() == [5, 13]
    t = np.arange(0, 0.08, 1e-3)
    f = fit_valve(t, 1 - np.exp(-t / 0.02))  # first order: the second-order fit runs onto a bound
    assert f.at_bound


def test_cli_identify_step_on_the_dyke_record_exits_2_with_the_reason(tmp_path):
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "identify", "step", "--data", str(DYKE)],
                       capture_output=True, text=True)
    assert p.returncode == 2, p.stderr
    assert "Traceback" not in p.stderr and "not a voltage step test" in p.stderr and "tau" not in p.stdout

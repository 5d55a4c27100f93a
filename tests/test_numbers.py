"""Every number is checked before t=0 (issue 33, findings 4 and 5).

Real parameter values are finite after unit conversion (and inside the FMU's declared range, as
before); Integers inside the FMI Integer type (32-bit signed, no wrap); connection gains and offsets,
SSP parameter values and ``expect:`` bounds finite; step and stop give at most ``MAX_STEPS`` steps and a
record of at most ``MAX_RECORDED_VALUES`` values; the record interval lies inside the run; metric
windows are ordered, lie inside the run and hold at least two recorded samples. Every route (file, ``--set``,
``set=``, SSP) is one validation, each problem located by file:line (or its override) and
component.variable. After the run, a metric that would read NaN or inf is an error (MetricError), so that
no NaN reaches summary.json.
"""
from __future__ import annotations

import math
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

import cosim
from cosim.engine.expectations import check_expectations
from cosim.engine.metrics import evaluate, window_mask, window_samples
from cosim.engine.results import RunResult
from cosim.engine.scenario import (FMI_INTEGER_MAX, Bound, MAX_RECORDED_VALUES, MAX_STEPS, Metric, load_scenario,
                                   parse_scenario_text)
from cosim.errors import ScenarioError

ROOT = Path(__file__).resolve().parents[1]
HUMP = ROOT / "scenarios" / "hump_passive.yaml"
BASE = HUMP.read_text()


def problems(text: str, name="s.yaml") -> list[str]:
    with pytest.raises(ScenarioError) as ei:
        parse_scenario_text(text, name=name, base_dir=ROOT / "scenarios")
    return [str(p) for p in ei.value.problems]


def override_problems(overrides: dict) -> list[str]:
    with pytest.raises(ScenarioError) as ei:
        load_scenario(HUMP, overrides, origin="--set")
    return [str(p) for p in ei.value.problems]


def line_of(text: str, needle: str) -> int:
    return next(i for i, t in enumerate(text.splitlines(), 1) if needle in t)


def edit(old: str, new: str) -> str:
    text = BASE.replace(old, new, 1)
    assert text != BASE, old
    return text


# ----------------------------------------------------------------------------- parameter values


@pytest.mark.parametrize("value,msg", [
    ("1e400 km/h", "speed = '1e400 km/h' is inf m/s after unit conversion: a Real value must be finite"),
    ("1e306 km/s", "speed = '1e306 km/s' is inf m/s after unit conversion"),  # finite as written, overflows in m/s
    (float("inf"), "speed = inf: a Real value must be finite"),
    (float("-inf"), "speed = -inf: a Real value must be finite"),
    (float("nan"), "speed is NaN"),
    (10**400, "speed = an integer of about 1e400 is too large for a Real (64-bit float, at most 1.79769e+308)"),
])
def test_real_parameters_are_finite_after_unit_conversion(fmu_dir, value, msg):
    ps = override_problems({"vehicle.speed": value})
    assert len(ps) == 1 and ps[0].startswith(f"--set: vehicle.speed: {msg}"), ps


def test_a_non_finite_parameter_in_the_file_is_located_at_its_line(fmu_dir):
    text = edit("parameters: {speed: 20 km/h}", "parameters: {speed: .inf}")
    assert problems(text) == [f"s.yaml:{line_of(text, 'speed: .inf')}: vehicle.speed: speed = inf: a Real value "
                              "must be finite"]


def test_the_declared_range_is_still_checked(fmu_dir):
    """Road.speed declares min=0 (exclusive): a finite value below it names the FMU's range (unchanged)."""
    assert override_problems({"road.speed": "-1 km/h"}) == [
        "--set: road.speed: speed = -0.277778 m/s is out of range: must be > 0 m/s (declared by FMU Road.fmu)"]


@pytest.mark.parametrize("seed,wraps_to", [(4294967297, 1), (2**31, -2**31), (-2**31 - 1, 2**31 - 1)])
def test_integers_outside_the_fmi_integer_range_are_refused(fmu_dir, seed, wraps_to):
    """road.seed=4294967297 used to run as seed 1 (the 32-bit fmi2Integer wraps) while the summary said 4294967297."""
    assert override_problems({"road.seed": seed}) == [
        f"--set: road.seed: seed = {seed} is outside the FMI Integer range [-2147483648, 2147483647] (32-bit "
        f"signed); the FMU would receive {wraps_to}"]


def test_the_largest_fmi_integer_is_accepted(fmu_dir):
    s = load_scenario(HUMP, {"road.seed": FMI_INTEGER_MAX})
    assert [p.value for p in s.components["road"].params if p.var.name == "seed"] == [2**31 - 1]


# ----------------------------------------------------------------------------- connections


def test_non_finite_connection_gain_and_offset_are_located(fmu_dir):
    """Both at once, at the connection's line, naming the connection (they used to run and fail at t=0 blaming
    vehicle.a_s)."""
    text = edit("  - road.z -> vehicle.z_road\n", "  - {from: road.z, to: vehicle.z_road, gain: .nan}\n"
                "  - {from: damper.F, to: vehicle.F_d, offset: -.inf}\n").replace("  - damper.F -> vehicle.F_d\n", "")
    a, b = line_of(text, "gain: .nan"), line_of(text, "offset: -.inf")
    assert problems(text) == [
        f"s.yaml:{a}: vehicle.z_road: gain of road.z -> vehicle.z_road must be a finite number, got nan",
        f"s.yaml:{b}: vehicle.F_d: offset of damper.F -> vehicle.F_d must be a finite number, got -inf"]


def test_a_gain_that_overflows_with_the_port_maps_scale_is_refused(fmu_dir):
    """1e308 is finite, but into a port whose unit is km/s (the FMU's m/s) the raw gain is 1e311."""
    text = edit("    fmu: PassiveDamper\n", "    fmu: PassiveDamper\n    ports: {v_km: {name: v, unit: km/s}}\n")
    text = text.replace("  - vehicle.v -> damper.v\n",
                        "  - {from: vehicle.v, to: damper.v_km, gain: 1e308, convert_units: false}\n")
    line = line_of(text, "gain: 1e308")
    assert problems(text) == [f"s.yaml:{line}: damper.v_km: gain/offset of vehicle.v -> damper.v_km overflow with "
                              "the unit conversion [m/s] -> [km/s]: combined gain inf, offset 0.0"]


# ----------------------------------------------------------------------------- SSP values


def test_non_finite_and_wrapping_ssp_values_are_refused_all_at_once(fmu_dir, tmp_path):
    from cosim.engine.ssp import export_ssp, import_ssp

    src = export_ssp(load_scenario(HUMP), tmp_path / "hump.ssp")
    edits = {
        "resources/vehicle.ssv": lambda b: re.sub(rb'(name="speed"><ssv:Real value=")[^"]*', rb"\g<1>INF", b),
        "resources/road.ssv": lambda b: re.sub(rb'(<ssv:Integer value=")[^"]*', rb"\g<1>4294967297",
                                               re.sub(rb'(name="speed"><ssv:Real value=")[^"]*', rb"\g<1>nan", b)),
        "SystemStructure.ssd": lambda b: b.replace(
            b'endElement="vehicle" endConnector="z_road" />',
            b'endElement="vehicle" endConnector="z_road"><ssc:LinearTransformation factor="nan" /></ssd:Connection>'),
    }
    bad = tmp_path / "bad.ssp"
    with zipfile.ZipFile(src) as zi, zipfile.ZipFile(bad, "w") as zo:
        for n in zi.namelist():
            data = zi.read(n)
            if n in edits:
                new = edits[n](data)
                assert new != data, n
                data = new
            zo.writestr(n, data)
    with pytest.raises(ScenarioError) as ei:
        import_ssp(bad)
    got = sorted(str(p) for p in ei.value.problems)
    assert got == sorted([
        f"{bad}: road.speed: speed is NaN",
        f"{bad}: road.seed: seed = 4294967297 is outside the FMI Integer range [-2147483648, 2147483647] "
        "(32-bit signed); the FMU would receive 1",
        f"{bad}: vehicle.speed: speed = inf: a Real value must be finite",
        f"{bad}: vehicle.z_road: gain of road.z -> vehicle.z_road must be a finite number, got nan",
    ])


# ----------------------------------------------------------------------------- expect bounds


@pytest.mark.parametrize("bound,msg", [
    ("min: .nan", "min must be a finite number, got nan (leave min out for no lower bound)"),
    ("min: -.inf", "min must be a finite number, got -inf (leave min out for no lower bound)"),
    ("max: .inf", "max must be a finite number, got inf (leave max out for no upper bound)"),
])
def test_expect_bounds_are_finite(fmu_dir, bound, msg):
    """``min: .nan`` used to make every run fail its expectation."""
    name = bound.split(":")[0]
    text = edit("    min: 1453\n" if name == "min" else "    max: 3270\n", f"    {bound}\n")
    assert problems(text) == [f"s.yaml:{line_of(text, bound)}: expect.rms_F_d.{name}: {msg}"]


def test_a_non_finite_metric_meets_no_bound(fmu_dir):
    """inf >= min held, so an overflowing metric passed an expectation with only a lower bound."""
    s = load_scenario(HUMP)
    s.expect = {"rms_F_d": Bound(1453.0, None, 1)}
    checks = check_expectations(s, {"rms_F_d": math.inf})
    assert [c.ok for c in checks] == [False]
    assert [c.ok for c in check_expectations(s, {"rms_F_d": 2000.0})] == [True]


# ----------------------------------------------------------------------------- step, stop, record interval


@pytest.mark.parametrize("overrides,msg", [
    ({"experiment.step": 1e-300}, r"--set: experiment\.step: step 1e-300 s: the interval \[0\.0, 8\.0\] s at step "
                                  r"1e-300 s is 8e\+300 steps, more than the 2147483647 a run may take"),
    ({"experiment.step": 5e-324}, r"--set: experiment\.step: step 5e-324 s: .* is inf steps, more than the 2147483647"),
    ({"experiment.stop": 1e300}, r"--set: experiment\.stop: stop 1e\+300 s: the interval \[0\.0, 1e\+300\] s at step "
                                 r"0\.001 s is 1e\+303 steps, more than the 2147483647 a run may take \(at this step, "
                                 r"stop - start <= 2\.15e\+06 s\)"),
    ({"experiment.start": -1e308, "experiment.stop": 1e308},
     r"--set: experiment\.stop: stop 1e\+308 s: the interval \[-1e\+308, 1e\+308\] s .* is inf steps"),
    ({"record.interval": 1e300}, r"--set: record\.interval: record interval 1e\+300 s is longer than the run \(8 s"),
    ({"record.interval": 8.001}, r"--set: record\.interval: record interval 8\.001 s is longer than the run \(8 s"),
    ({"experiment.start": 1e17, "experiment.stop": 1e17 + 1024},
     r"--set: experiment\.step: step 0\.001 s is too fine for times near 1e\+17 s \(their resolution is 16 s\)"),
    ({"experiment.stop": 2e5}, r"--set: record: recording 6 variables every 0\.001 s for 200000 s is 200000001 rows, "
                               r"1400000007 values \(10\.4 GiB\), more than the 134217728 \(1 GiB\) a run may record"),
])
def test_step_stop_and_record_interval_give_a_run_that_fits(fmu_dir, overrides, msg):
    ps = override_problems(overrides)
    assert len(ps) == 1 and re.match(msg, ps[0]), ps


#: the hump scenario without its ISO 2631 metric (which needs samples faster than 200 Hz)
NO_WK = BASE.replace("  aw_a_d: {kind: comfort_wk, signal: vehicle.a_d}\n", "")


def test_a_record_interval_of_the_whole_run_is_accepted(fmu_dir):
    assert NO_WK != BASE
    s = parse_scenario_text(NO_WK, "s.yaml", ROOT / "scenarios", {"record.interval": 8.0})
    assert s.record_every == 8000 and s.experiment.n_steps == 8000


def test_the_step_count_limit_is_the_largest_fmi_integer(fmu_dir):
    """A run of exactly MAX_STEPS steps passes (recording little), one more step does not."""
    few = {"experiment.step": 1.0, "record.interval": 2.0**20 - 1, "experiment.start": 0.0}
    ok = parse_scenario_text(NO_WK, "s.yaml", ROOT / "scenarios", {**few, "experiment.stop": float(MAX_STEPS)})
    assert ok.experiment.n_steps == MAX_STEPS == 2**31 - 1
    with pytest.raises(ScenarioError) as ei:
        parse_scenario_text(NO_WK, "s.yaml", ROOT / "scenarios", {**few, "experiment.stop": float(MAX_STEPS + 1)})
    ps = [str(p) for p in ei.value.problems]
    assert len(ps) == 1 and "2.15e+09 steps, more than the 2147483647 a run may take" in ps[0], ps
    rows = MAX_STEPS // (2**20 - 1) + 1
    assert rows * 7 <= MAX_RECORDED_VALUES


def test_cli_refuses_a_step_that_used_to_overflow_without_a_traceback(fmu_dir, tmp_path):
    r = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(HUMP), "--out", str(tmp_path / "o"), "--quiet",
                        "--set", "vehicle.speed=1e400 km/h", "--step", "1e-300", "--set", "record.interval=1e300"],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and "OverflowError" not in r.stderr
    assert "--set: vehicle.speed: speed = '1e400 km/h' is inf m/s after unit conversion" in r.stderr
    assert "experiment.step: step 1e-300 s" in r.stderr
    assert not (tmp_path / "o" / "results.csv").exists()


# ----------------------------------------------------------------------------- the Python API path


def test_the_api_gets_the_same_errors(fmu_dir):
    with pytest.raises(ScenarioError, match=r"set=: vehicle\.speed: speed = '1e400 km/h' is inf m/s after unit "
                                            r"conversion"):
        cosim.run(HUMP, set={"vehicle.speed": "1e400 km/h"})
    with pytest.raises(ScenarioError, match=r"set=: experiment\.stop: stop 1e\+300 s: .* more than the 2147483647"):
        cosim.run(HUMP, stop=1e300)
    with pytest.raises(ScenarioError, match=r"set=: road\.seed: seed = 4294967297 is outside the FMI Integer range"):
        cosim.load_scenario(cosim.load_scenario(HUMP), set={"road.seed": 4294967297})  # with_overrides
    doc = load_scenario(HUMP).source
    with pytest.raises(ScenarioError, match=r"<dict>: metrics\.rms_F_d\.t_from: t_from 9\.0 s is after the run's "
                                            r"stop \(8\.0 s\)"):
        cosim.run({**doc, "metrics": {"rms_F_d": {"kind": "rms", "signal": "damper.F", "t_from": 9.0}}, "expect": {}})


# ----------------------------------------------------------------------------- metric windows


def window_text(spec: str, extra: str = "") -> str:
    text = edit("  rms_F_d: {kind: rms, signal: damper.F}\n", f"  rms_F_d: {{kind: rms, signal: damper.F, {spec}}}\n")
    return text.replace("experiment: {", "experiment: {" + extra) if extra else text


@pytest.mark.parametrize("spec,msg", [
    ("t_from: 5, t_to: 3", "metrics.rms_F_d.t_from: t_from 5.0 s is after t_to 3.0 s: the window is empty"),
    ("t_from: 9", "metrics.rms_F_d.t_from: t_from 9.0 s is after the run's stop (8.0 s): the window is empty"),
    ("t_to: -1", "metrics.rms_F_d.t_to: t_to -1.0 s is before the run's start (0.0 s): the window is empty"),
    ("t_from: 8", "metrics.rms_F_d: the window [8, 8] s holds 1 recorded sample (one every 0.001 s from 0 s); "
                  "a metric needs at least 2"),
    ("t_from: 2.0001, t_to: 2.0009", "metrics.rms_F_d: the window [2.0001, 2.0009] s holds 0 recorded samples "
                                     "(one every 0.001 s from 0 s); a metric needs at least 2"),
    ("t_to: 0", "metrics.rms_F_d: the window [0, 0] s holds 1 recorded sample"),
    ("t_from: 1, t_to: 10", "metrics.rms_F_d.t_to: t_to 10.0 s is after the run's stop (8.0 s): a window must lie "
                            "inside the run [0.0, 8.0] s"),
    ("t_from: -1, t_to: 1", "metrics.rms_F_d.t_from: t_from -1.0 s is before the run's start (0.0 s): a window must "
                            "lie inside the run [0.0, 8.0] s"),
])
def test_metric_windows_are_checked_before_t0(fmu_dir, spec, msg):
    """These gave NaN (rms, mean) or 0.0 (vdv) with status ok."""
    text = window_text(spec)
    ps = problems(text)
    assert len(ps) == 1 and ps[0].startswith(f"s.yaml:{line_of(text, spec)}: {msg}"), ps


def test_two_samples_make_a_window_and_the_whole_run_is_one(fmu_dir):
    s = parse_scenario_text(window_text("t_from: 2.999, t_to: 3"), name="s.yaml", base_dir=ROOT / "scenarios")
    assert s.metrics["rms_F_d"].options["t_from"] == 2.999
    s = parse_scenario_text(window_text("t_from: 0, t_to: 8"), name="s.yaml", base_dir=ROOT / "scenarios")
    assert (s.metrics["rms_F_d"].options["t_from"], s.metrics["rms_F_d"].options["t_to"]) == (0.0, 8.0)


def test_a_stop_override_moves_the_window_check(fmu_dir):
    """A window valid for the file's 8 s is refused when --stop cuts the run before it."""
    with pytest.raises(ScenarioError, match=r"metrics\.rms_F_d\.t_from: t_from 5\.0 s is after the run's stop \(3\.0 s\)"):
        parse_scenario_text(window_text("t_from: 5"), name="s.yaml", base_dir=ROOT / "scenarios",
                            overrides={"experiment.stop": 3.0})


def test_lag_and_sampling_needs_of_a_window(fmu_dir):
    text = edit("  vdv_a_d: {kind: vdv, signal: vehicle.a_d}\n",
                "  vdv_a_d: {kind: vdv, signal: vehicle.a_d}\n"
                "  comp: {kind: rms_comp, signal: damper.F, reference: vehicle.F_tire, max_lag: 0.02, t_from: 1, "
                "t_to: 1.01}\n")
    assert problems(text) == [f"s.yaml:{line_of(text, 'comp:')}: metrics.comp: max_lag 0.02 s must be shorter than "
                              "the window [1, 1.01] s (11 samples, one every 0.001 s)"]
    coarse = BASE.replace("interval: 0.001", "interval: 0.01")
    assert problems(coarse) == [f"s.yaml:{line_of(coarse, 'aw_a_d:')}: metrics.aw_a_d: comfort_wk (ISO 2631-1 Wk) "
                                "needs samples faster than 200 Hz, i.e. a record interval below 5 ms; got 0.01 s"]


def test_window_count_agrees_with_the_selection_on_the_masters_times():
    """window_samples counts what window_mask selects on the times start + i*step the master writes, also for
    ends exactly at, just inside and just outside a sample time (within the 1e-12 s slack)."""
    rng = np.random.default_rng(33)
    for start, step, every, n in [(0.0, 1e-3, 1, 8000), (0.0, 1e-4, 10, 80000), (-0.3, 0.007, 3, 1001),
                                  (1e5, 0.01, 7, 5000)]:
        t = start + np.arange(0, n + 1, every) * step
        ends = np.concatenate([rng.uniform(t[0] - 1, t[-1] + 1, 40), t[rng.integers(0, len(t), 20)]])
        ends = np.concatenate([ends, ends + 1e-12, ends - 1e-12, ends + 2e-12, ends - 2e-12])
        for _ in range(300):
            a, b = rng.choice(ends, 2)
            a = None if rng.random() < 0.1 else float(a)
            b = None if rng.random() < 0.1 else float(b)
            assert window_samples(start, step, every, n, a, b) == int(window_mask(t, a, b).sum()), (start, a, b)


# ----------------------------------------------------------------------------- after the run: no NaN metric


def metric(kind, **opts):
    return Metric("m", kind, "x", "y" if kind in ("ecov_comp", "rms_comp") else None,
                  {"max_lag": 0.002, "lag_step": 0.001, "t_from": None, "t_to": None, **opts})


def result(x, y=None, dt=1e-3):
    x = np.asarray(x, float)
    data = {"x": x, "y": np.zeros_like(x) if y is None else np.asarray(y, float)}
    return RunResult(time=np.arange(len(x)) * dt, data=data, units={"x": "N", "y": "N"}, metadata={})


def test_evaluate_refuses_a_window_with_too_few_samples():
    r = result(np.ones(10))
    with pytest.raises(ValueError, match=r"the window holds 0 recorded samples, a metric needs at least 2"):
        evaluate(metric("rms", t_from=0.0021, t_to=0.0029), r)
    with pytest.raises(ValueError, match=r"the window holds 1 recorded sample, a metric needs at least 2"):
        evaluate(metric("vdv", t_from=0.009), r)
    assert evaluate(metric("rms", t_from=0.008), r) == pytest.approx(1.0, rel=1e-15)


def test_evaluate_refuses_non_finite_values():
    """VDV's fourth power overflows for 1e80 (used to give inf); ECOV_comp of a zero signal was NaN."""
    with pytest.raises(ValueError, match=r"the value is not finite \(inf\)"):
        evaluate(metric("vdv"), result(np.full(10, 1e80)))
    with pytest.raises(ValueError, match=r"ecov_comp: the signal is identically zero over the overlap"):
        evaluate(metric("ecov_comp"), result(np.zeros(10), np.ones(10)))
    assert evaluate(metric("rms_comp"), result(np.zeros(10), np.ones(10))) == pytest.approx(1.0, rel=1e-15)

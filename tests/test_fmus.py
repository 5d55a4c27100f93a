"""Our FMUs: model descriptions complete (units, descriptions, validation) and round trips vs the plain models."""
import math
import zipfile

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from cosim.engine.master import simulate
from cosim.engine.scenario import parse_scenario_text
from models.controller import Controller, ControllerParams, pid_gains
from models.damper import ControllableDamper, DamperParams
from models.road import make_profile
from models.valve import ValveParams
from models.vehicle import QuarterTruck, VehicleParams

NAMES = ["Road", "QuarterTruck", "ControllableDamper", "PassiveDamper", "Controller", "WhiteboxDamper"]


@pytest.mark.parametrize("name", NAMES)
def test_model_description_is_complete(fmu_dir, name):
    path = fmu_dir / f"{name}.fmu"
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    units = {u.name for u in md.unitDefinitions}
    for v in md.modelVariables:
        assert v.description, f"{name}.{v.name} has no description"
        if v.type == "Real":
            assert v.unit in units, f"{name}.{v.name} has no declared unit"
    assert md.defaultExperiment is not None and md.defaultExperiment.stepSize == "0.001" or \
        float(md.defaultExperiment.stepSize) == 0.001
    with zipfile.ZipFile(path) as z:
        doc = z.read("documentation/index.html").decode()
    assert "positive in compression" in doc


def test_every_declared_variable_is_bound(fmu_dir):
    """PythonFMU binds variables to attributes by name: every getter must resolve."""
    import sys

    from conftest import ROOT

    sys.path.insert(0, str(ROOT / "fmus"))
    import importlib

    from build import SLAVES

    for name, script in SLAVES.items():
        cls = getattr(importlib.import_module(script[:-3]), name)
        inst = cls(instance_name="probe")
        vals = [g() for g in inst._rget.values()]
        assert len(vals) == sum(1 for v in inst.vars.values() if type(v).__name__ == "Real")


def _run(text):
    return simulate(parse_scenario_text(text))


def test_damper_round_trip(fmu_dir):
    """Damper FMU driven by recorded inputs (through a Road-free scenario) equals the plain model."""
    text = """
components:
  damper: {fmu: ControllableDamper, parameters: {valve: nominal, v: -0.3, q: 0.0, u: 2.5}}
experiment: {start: 0, stop: 0.1, step: 0.001}
record: {variables: [damper.F, damper.f]}
"""
    r = _run(text)
    d = ControllableDamper(DamperParams(valve=ValveParams.preset("nominal")))
    d.reset(2.5, -0.3)
    F = [d.F] + [d.step(-0.3, 0.0, 2.5, 1e-3) for _ in range(100)]
    np.testing.assert_array_equal(r["damper.F"], F)


def test_controller_round_trip(fmu_dir):
    text = """
components:
  c: {fmu: Controller, parameters: {tuning: ziegler_nichols, v: -0.2, F: -500.0}}
experiment: {start: 0, stop: 0.05, step: 0.001}
record: {variables: [c.u, c.F_d]}
"""
    r = _run(text)
    from fmus_constants import G0, T0

    Kp, Ki, Kd = pid_gains("ziegler_nichols", G0, T0)
    c = Controller(ControllerParams(K_p=Kp, K_i=Ki, K_d=Kd))
    u = [Controller(ControllerParams(K_p=Kp, K_i=Ki, K_d=Kd)).step(-0.2, -500.0, 0.0)]
    u += [c.step(-0.2, -500.0, 1e-3) for _ in range(50)]
    np.testing.assert_array_equal(r["c.u"], u)


def test_vehicle_and_road_round_trip(fmu_dir):
    text = """
components:
  road: {fmu: Road, parameters: {profile: hump, speed: 20 km/h, t1: 0.1, t2: 1.0}}
  vehicle: {fmu: QuarterTruck, parameters: {speed: 20 km/h, F_d: 300.0}}
connections: [road.z -> vehicle.z_road]
experiment: {start: 0, stop: 1.5, step: 0.001}
record: {variables: [road.z, vehicle.a_d, vehicle.q]}
"""
    r = _run(text)
    V = 20 / 3.6
    prof = make_profile("hump", V, 0.1, 1.0)
    veh = QuarterTruck(VehicleParams(speed=V))
    veh.reset(prof.height(0.0))
    veh.outputs(prof.height(0.0), 300.0)
    a = [veh.a_d]
    for k in range(1500):
        z = prof.mean(V * k * 1e-3, V * (k + 1) * 1e-3)
        veh.step(z, 300.0, 1e-3)
        a.append(veh.a_d)
    np.testing.assert_allclose(r["vehicle.a_d"], a, rtol=0, atol=1e-12)
    assert math.isclose(r["road.z"].max(), 0.1, rel_tol=1e-12)


def test_road_from_csv(fmu_dir, tmp_path):
    csv = tmp_path / "road.csv"
    csv.write_text("x,z\n0,0\n1,0.01\n2,0.01\n3,0\n")
    text = f"""
components:
  road: {{fmu: Road, parameters: {{profile: csv, csv_file: "{csv}", speed: 1.0}}}}
experiment: {{start: 0, stop: 3, step: 0.5}}
record: {{variables: [road.z, road.z_point]}}
"""
    r = _run(text)
    np.testing.assert_allclose(r["road.z_point"], [0, 0.005, 0.01, 0.01, 0.01, 0.005, 0.0], atol=1e-15)
    np.testing.assert_allclose(r["road.z"][1:], [0.0025, 0.0075, 0.01, 0.01, 0.0075, 0.0025], atol=1e-15)


def test_road_csv_errors_name_file_and_row(tmp_path):
    from models.road import from_csv

    bad = tmp_path / "bad.csv"
    bad.write_text("x,z\n0,0\n1,abc\n")
    with pytest.raises(ValueError, match=r"bad.csv:3: x and z must be numbers"):
        from_csv(bad)


def test_one_ms_is_accurate_for_the_brick(fmu_dir):
    """Brick at 80 km/h (2.9 ms on the brick): 1 ms against 0.125 ms macro steps.

    Tolerance: the first-order coupling error scales with h; the loop's fastest relevant
    dynamics (axle hop 8.8 Hz, seat 5 Hz) give h*omega ~ 0.06 at 1 ms, so a few percent
    of the RMS driver acceleration is the expected size; we require 5 %."""
    base = open("scenarios/brick_passive.yaml").read().replace("stop: 8", "stop: 2.5")
    fine = base.replace("step: 0.001", "step: 0.000125")
    a = simulate(parse_scenario_text(base))
    b = simulate(parse_scenario_text(fine))
    for sig in ("vehicle.a_d", "damper.F"):
        ya, yb = a[sig], b[sig]
        assert np.sqrt(np.mean((ya - yb) ** 2)) <= 0.05 * np.sqrt(np.mean(yb**2)), sig


def test_whitebox_round_trip(fmu_dir):
    text = """
components:
  wb: {fmu: WhiteboxDamper, parameters: {v: 0.8, q: 0.1, T_tube: 300.0}}
experiment: {start: 0, stop: 0.05, step: 0.001}
record: {variables: [wb.F, wb.T_gas]}
"""
    r = _run(text)
    from models.whitebox import WhiteboxDamper, WhiteboxParams

    d = WhiteboxDamper(WhiteboxParams(T_tube=300.0))
    d.reset(0.1, 0.8)
    F = [d.F] + [d.step(0.8, 0.1, 1e-3) for _ in range(50)]
    np.testing.assert_allclose(r["wb.F"], F, rtol=1e-13)
    assert r["wb.T_gas"][-1] > 300.0  # compression heats the gas

"""SSP 1.0: our scenario in libcosim (libcosimpy), our importer on our own and on hand-written archives."""
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from cosim.engine.master import simulate
from cosim.engine.scenario import load_scenario
from cosim.engine.ssp import export_ssp, import_ssp

STOP = 2.0


@pytest.fixture(scope="module")
def hump(fmu_dir, tmp_path_factory):
    s = load_scenario("scenarios/hump_passive.yaml", overrides={"experiment.stop": STOP})
    return s, export_ssp(s, tmp_path_factory.mktemp("ssp") / "hump.ssp")


def test_libcosim_runs_our_ssp_like_our_jacobi_master(hump):
    """libcosim's fixed-step algorithm passes every output of step k to the inputs of step k+1: Jacobi.
    Same FMUs, same coupling: our Jacobi run must agree to rounding. Against our Gauss-Seidel run
    the difference is the coupling's O(h) one, bounded by the measured Jacobi-Gauss-Seidel gap."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver

    s, ssp = hump
    ex = CosimExecution.from_ssp_file(str(ssp), step_size=1_000_000)  # libcosim counts time in ns
    obs = CosimObserver.create_time_series()
    ex.add_observer(obs)
    got = {}
    for comp, var in (("vehicle", "a_d"), ("damper", "F")):
        idx = ex.slave_index_from_instance_name(comp)
        vr = s.components[comp].info.variables[var].vr
        obs.start_time_series(idx, vr, CosimVariableType.REAL)
        got[f"{comp}.{var}"] = (idx, vr)
    assert ex.simulate_until(int(STOP * 1e9))
    n = int(round(STOP / 1e-3))
    jac = simulate(load_scenario("scenarios/hump_passive.yaml",
                                 overrides={"experiment.stop": STOP, "experiment.algorithm": "jacobi"}))
    gs = simulate(s)
    for name, (idx, vr) in got.items():
        _, _, vals = obs.time_series_real_samples(idx, vr, from_step=0, sample_count=n)
        lib = np.array(vals)
        ours = jac[name][: len(lib)]
        scale = np.abs(ours).max()
        np.testing.assert_allclose(lib, ours, rtol=0, atol=1e-9 * scale)
        gap = np.sqrt(np.mean((jac[name][: len(lib)] - gs[name][: len(lib)]) ** 2))
        assert np.sqrt(np.mean((lib - gs[name][: len(lib)]) ** 2)) <= gap * (1 + 1e-6) + 1e-12


def test_export_then_import_reproduces_the_yaml_run(hump, tmp_path):
    s, ssp = hump
    ref = simulate(s)
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(ssp), "--out", str(tmp_path), "--quiet"],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    again = simulate(import_ssp(ssp))
    for k in ("vehicle.v", "damper.F"):  # the SSP run records the connected outputs
        np.testing.assert_array_equal(again[k], ref[k])
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "export-ssp", "scenarios/hump_passive.yaml", "-o",
                        str(tmp_path / "x.ssp")], capture_output=True, text=True)
    assert p.returncode == 0 and zipfile.ZipFile(tmp_path / "x.ssp").read("SystemStructure.ssd").startswith(b"<?xml")


def test_foreign_ssp_with_inline_parameters_and_linear_transformation(fmu_dir, tmp_path):
    """A hand-written archive: inline ParameterValues with a prefix, and a LinearTransformation that doubles
    the force of a half-scale passive damper, which must equal the full-scale damper."""
    ssd = f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
  xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
  xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues" version="1.0" name="foreign">
  <ssd:System name="truck">
    <ssd:Elements>
      <ssd:Component name="road" source="resources/Road.fmu">
        <ssd:ParameterBindings><ssd:ParameterBinding prefix="road."><ssd:ParameterValues>
          <ssv:ParameterSet version="1.0" name="r"><ssv:Parameters>
            <ssv:Parameter name="road.profile"><ssv:String value="hump"/></ssv:Parameter>
            <ssv:Parameter name="road.speed"><ssv:Real value="5.5555555555555554"/></ssv:Parameter>
          </ssv:Parameters></ssv:ParameterSet>
        </ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>
      </ssd:Component>
      <ssd:Component name="vehicle" source="resources/QuarterTruck.fmu">
        <ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>
          <ssv:ParameterSet version="1.0" name="v"><ssv:Parameters>
            <ssv:Parameter name="speed"><ssv:Real value="5.5555555555555554"/></ssv:Parameter>
          </ssv:Parameters></ssv:ParameterSet>
        </ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>
      </ssd:Component>
      <ssd:Component name="damper" source="resources/PassiveDamper.fmu">
        <ssd:ParameterBindings><ssd:ParameterBinding><ssd:ParameterValues>
          <ssv:ParameterSet version="1.0" name="d"><ssv:Parameters>
            <ssv:Parameter name="scale"><ssv:Real value="0.5"/></ssv:Parameter>
          </ssv:Parameters></ssv:ParameterSet>
        </ssd:ParameterValues></ssd:ParameterBinding></ssd:ParameterBindings>
      </ssd:Component>
    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="road" startConnector="z" endElement="vehicle" endConnector="z_road"/>
      <ssd:Connection startElement="damper" startConnector="F" endElement="vehicle" endConnector="F_d">
        <ssc:LinearTransformation factor="2.0" offset="0.0"/></ssd:Connection>
      <ssd:Connection startElement="vehicle" startConnector="v" endElement="damper" endConnector="v"/>
      <ssd:Connection startElement="vehicle" startConnector="q" endElement="damper" endConnector="q"/>
    </ssd:Connections>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0" stopTime="{STOP}"/>
</ssd:SystemStructureDescription>
"""
    arc = tmp_path / "foreign.ssp"
    with zipfile.ZipFile(arc, "w") as z:
        z.writestr("SystemStructure.ssd", ssd)
        for n in ("Road", "QuarterTruck", "PassiveDamper"):
            z.write(fmu_dir / f"{n}.fmu", f"resources/{n}.fmu")
    r = simulate(import_ssp(arc))
    ref = simulate(load_scenario("scenarios/hump_passive.yaml", overrides={"experiment.stop": STOP}))
    np.testing.assert_allclose(r["vehicle.v"], ref["vehicle.v"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(2 * r["damper.F"], ref["damper.F"], rtol=1e-12, atol=1e-9)


def test_export_ssp_of_a_multi_rate_scenario_says_how_and_set_makes_it_single_rate(fmu_dir, tmp_path):
    """SSP 1.0 has no per-component step: the multi-rate study scenario is refused with the command that works, and
    ``export-ssp --set 'experiment.step_multiples={}'`` (the same overrides and checks as run --set) exports it."""
    import subprocess
    import sys
    import zipfile

    cmd = [sys.executable, "-m", "cosim.cli", "export-ssp", "scenarios/stochastic_first_order.yaml",
           "-o", str(tmp_path / "s.ssp")]
    p = subprocess.run(cmd, capture_output=True, text=True)
    assert p.returncode == 2 and "--set 'experiment.step_multiples={}'" in p.stderr, p.stderr
    p = subprocess.run(cmd + ["--set", "experiment.step_multiples={}", "--set", "road.speed=30 km/h",
                            "--set", "vehicle.speed=30 km/h"],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    road = zipfile.ZipFile(tmp_path / "s.ssp").read("resources/road.ssv").decode()
    assert '<ssv:Parameter name="speed"><ssv:Real value="8.333333333333334" unit="m/s" />' in road  # 30 km/h
    p = subprocess.run(cmd + ["--set", "road.sped=3"], capture_output=True, text=True)
    assert p.returncode == 2 and "--set: road.sped: unknown variable 'sped'" in p.stderr

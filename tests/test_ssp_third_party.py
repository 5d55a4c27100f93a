"""Third-party SSP (issue 11, item 5): OSP's quarter truck, vendor prefixes, feedthrough cycles under
Jacobi, overrides, sources confined to the archive, temporary folders removed, units in our export."""
import os
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest

from cosim.errors import ScenarioError
from cosim.engine.master import simulate
from cosim.engine.scenario import load_scenario
from cosim.engine.ssp import NS, export_ssp, import_ssp, open_ssp

ROOT = Path(__file__).resolve().parents[1]
OSP = Path(__file__).parent / "data" / "osp_quarter_truck"
STOP = 0.5


@pytest.fixture(scope="module")
def osp_ssp(tmp_path_factory):
    arc = tmp_path_factory.mktemp("osp") / "quarter_truck.ssp"
    with zipfile.ZipFile(arc, "w") as z:
        for n in ("SystemStructure.ssd", "Chassis.fmu", "Wheel.fmu"):
            z.write(OSP / n, n)
    return arc


def test_osp_quarter_truck_is_an_algebraic_loop_for_gauss_seidel(osp_ssp):
    # the undeclared osp: prefix parses; the FMUs declare no dependencies, so every output depends on
    # every input (FMI 2.0) and chassis and wheel form a direct-feedthrough cycle
    with pytest.raises(ScenarioError, match=r"chassis.velocity: cycle that Gauss-Seidel cannot order .*"
                                            r"chassis.velocity -> wheel.in_vel -> wheel.out_spring_damper_f -> "
                                            r"chassis.force -> chassis.velocity; use algorithm: jacobi"):
        import_ssp(osp_ssp, stop=STOP)


def test_osp_quarter_truck_under_jacobi_warns_and_matches_libcosim(osp_ssp):
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver

    with open_ssp(osp_ssp, stop=STOP, algorithm="jacobi") as s:
        assert s.experiment.step == 1e-4  # from osp:FixedStepAlgorithm baseStepSize
        assert len(s.warnings) == 1 and "algebraic loop" in s.warnings[0].message
        ours = simulate(s)
        record = list(s.record)
    ex = CosimExecution.from_ssp_file(str(osp_ssp), step_size=100_000)
    obs = CosimObserver.create_time_series()
    ex.add_observer(obs)
    for p in record:
        obs.start_time_series(ex.slave_index_from_instance_name(p.component), p.var.vr, CosimVariableType.REAL)
    assert ex.simulate_until(int(STOP * 1e9))
    n = int(round(STOP / 1e-4))
    for p in record:
        lib = np.array(obs.time_series_real_samples(ex.slave_index_from_instance_name(p.component), p.var.vr,
                                                    from_step=0, sample_count=n)[2])
        ref = ours[p.name][: len(lib)]
        assert len(lib) >= n - 1 and np.ptp(ref) > 0, p.name  # the truck moved
        np.testing.assert_allclose(lib, ref, rtol=0, atol=1e-6 * np.abs(ref).max(), err_msg=p.name)


def test_step_stop_algorithm_overrides(fmu_dir, tmp_path):
    s = load_scenario("scenarios/hump_passive.yaml", overrides={"experiment.stop": 0.5})
    arc = export_ssp(s, tmp_path / "h.ssp")
    t = import_ssp(arc)
    assert (t.experiment.step, t.experiment.stop, t.experiment.algorithm) == (0.001, 0.5, "gauss-seidel")
    t = import_ssp(arc, step=0.0005, stop=0.25, algorithm="jacobi")
    assert (t.experiment.step, t.experiment.stop, t.experiment.algorithm, t.experiment.n_steps) == (0.0005, 0.25, "jacobi", 500)
    with pytest.raises(ScenarioError, match=r"experiment.algorithm"):
        import_ssp(arc, algorithm="rk4")


def _archive(tmp_path, source, fmu_dir):
    ssd = f"""<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription" version="1.0" name="x">
  <ssd:System name="x"><ssd:Elements>
    <ssd:Component name="damper" source="{source}"/>
  </ssd:Elements></ssd:System>
  <ssd:DefaultExperiment startTime="0" stopTime="0.01"/>
</ssd:SystemStructureDescription>"""
    arc = tmp_path / "x.ssp"
    with zipfile.ZipFile(arc, "w") as z:
        z.writestr("SystemStructure.ssd", ssd)
        z.write(fmu_dir / "PassiveDamper.fmu", "resources/PassiveDamper.fmu")
    return arc


@pytest.mark.parametrize("source", ["../../PassiveDamper.fmu", "resources/../../PassiveDamper.fmu", "/tmp/PassiveDamper.fmu"])
def test_sources_outside_the_archive_are_rejected(fmu_dir, tmp_path, source):
    (tmp_path / "PassiveDamper.fmu").write_bytes((fmu_dir / "PassiveDamper.fmu").read_bytes())  # a bait outside
    arc = _archive(tmp_path, source, fmu_dir)
    with pytest.raises(ScenarioError, match=r"x.ssp: damper: source '.*PassiveDamper.fmu' points outside the SSP archive"):
        import_ssp(arc)
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(arc), "--out", str(tmp_path / "o"), "--quiet"],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "points outside the SSP archive" in p.stderr and "Traceback" not in p.stderr


def test_run_of_an_ssp_leaves_no_temporary_folders(fmu_dir, tmp_path):
    arc = export_ssp(load_scenario("scenarios/hump_passive.yaml", overrides={"experiment.stop": 0.05}), tmp_path / "h.ssp")
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(tmp), "MPLCONFIGDIR": str(tmp_path / "mpl")}
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(arc), "--out", str(tmp_path / "o"), "--quiet"],
                       capture_output=True, text=True, env=env)
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "o" / "results.csv").is_file()
    assert list(tmp.iterdir()) == []
    # a YAML run and a library run (normal interpreter exit) leave nothing either
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "run", "scenarios/hump_passive.yaml", "--out",
                        str(tmp_path / "o2"), "--quiet"], capture_output=True, text=True, env=env)
    assert p.returncode == 0, p.stderr
    p = subprocess.run([sys.executable, "-c", "from cosim.engine.master import simulate; from cosim.engine.scenario import "
                        "load_scenario; simulate(load_scenario('scenarios/hump_passive.yaml', "
                        "overrides={'experiment.stop': 0.05}))"], capture_output=True, text=True, env=env)
    assert p.returncode == 0, p.stderr
    assert list(tmp.iterdir()) == []
    # in a process: open_ssp removes the archive's folder and the FMUs' extraction folders
    with open_ssp(arc) as s:
        simulate(s)
        folder = s.components["damper"].fmu_path.parent.parent
        assert folder.is_dir()
    assert not folder.exists()


def test_every_command_that_loads_an_fmu_leaves_no_temporary_folders(fmu_dir, tmp_path):
    """The CLI leaves with os._exit (no atexit handlers): a serial sweep, which loads the FMUs in the CLI's
    own process like diagnose and identify, left fmpy's extraction folders in $TMPDIR."""
    sweep = tmp_path / "s.yaml"
    sweep.write_text(f"name: s\nbase: {ROOT / 'scenarios' / 'hump_passive.yaml'}\nexperiment: {{stop: 0.05}}\n"
                     "grid:\n  road.seed: [1]\nmetrics: [rms_a_d]\n")
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(tmp), "MPLCONFIGDIR": str(tmp_path / "mpl")}
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "sweep", str(sweep), "--serial", "--out",
                        str(tmp_path / "o"), "--quiet"], capture_output=True, text=True, env=env, cwd=ROOT)
    assert p.returncode == 0, p.stderr
    assert "1 run" in p.stdout and (tmp_path / "o" / "table.csv").is_file()
    assert list(tmp.iterdir()) == []


def test_a_removed_extraction_folder_is_extracted_again(fmu_dir):
    """A cleaner removing $TMPDIR folders during a long run: the next instance of that FMU still runs."""
    import shutil

    from cosim.engine.fmu import extracted_dir

    s = load_scenario("scenarios/hump_passive.yaml", overrides={"experiment.stop": 0.01})
    first = extracted_dir(s.components["damper"].fmu_path)
    shutil.rmtree(first)
    again = extracted_dir(s.components["damper"].fmu_path)
    assert Path(again, "modelDescription.xml").is_file()
    r = simulate(s)
    assert np.isfinite(r["damper.F"]).all() and len(r["damper.F"]) == 11


def test_export_defines_every_unit_it_references(fmu_dir, tmp_path):
    s = load_scenario("scenarios/stochastic_whitebox_passive.yaml", overrides={"experiment.stop": 0.01})
    root = ET.fromstring(zipfile.ZipFile(export_ssp(s, tmp_path / "w.ssp")).read("SystemStructure.ssd"))
    defined = {u.get("name"): u.find("ssc:BaseUnit", NS) for u in root.findall("ssd:Units/ssc:Unit", NS)}
    referenced = {el.get("unit") for el in root.iter() if el.get("unit")}
    with zipfile.ZipFile(tmp_path / "w.ssp") as z:
        for n in z.namelist():
            if n.endswith(".ssv"):
                referenced |= {el.get("unit") for el in ET.fromstring(z.read(n)).iter() if el.get("unit")}
    assert referenced and referenced <= set(defined)
    assert {k: v for k, v in defined["N"].attrib.items()} == {"kg": "1", "m": "1", "s": "-2"}
    assert defined["Pa"].attrib == {"kg": "1", "m": "-1", "s": "-2"}


def test_export_is_valid_against_the_ssp_schemas(fmu_dir, tmp_path):
    etree = pytest.importorskip("lxml.etree")
    xsd = Path(__file__).parent / "data" / "ssp1_xsd"
    # SSP 1.0 has no per-component step: the study scenario exported single-rate (road every 0.1 ms too)
    s = load_scenario("scenarios/hump_nominal.yaml", overrides={"experiment.stop": 0.1, "experiment.step_multiples": {}})
    arc = export_ssp(s, tmp_path / "n.ssp")
    ssd_schema = etree.XMLSchema(etree.parse(str(xsd / "SystemStructureDescription.xsd")))
    ssv_schema = etree.XMLSchema(etree.parse(str(xsd / "SystemStructureParameterValues.xsd")))
    with zipfile.ZipFile(arc) as z:
        assert ssd_schema.validate(etree.fromstring(z.read("SystemStructure.ssd"))), ssd_schema.error_log
        ssvs = [n for n in z.namelist() if n.endswith(".ssv")]
        assert ssvs
        for n in ssvs:
            assert ssv_schema.validate(etree.fromstring(z.read(n))), (n, ssv_schema.error_log)


def test_the_test_session_leaves_no_temporary_folders(fmu_dir, tmp_path):
    """The test session ends with os._exit (root conftest), which skips atexit: each run of the suite left some
    250 of fmpy's extraction folders and one folder per imported SSP archive in $TMPDIR. A session that
    imports an SSP and runs it (test_export_then_import_reproduces_the_yaml_run) must leave nothing."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(tmp), "MPLCONFIGDIR": str(tmp_path / "mpl")}
    p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--basetemp",
                        str(tmp_path / "base"), "tests/test_ssp.py", "-k", "export_then_import"],
                       capture_output=True, text=True, env=env, cwd=ROOT)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "1 passed" in p.stdout
    assert list(tmp.iterdir()) == []

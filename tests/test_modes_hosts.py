"""Every controller mode as an FMU outside our master: in a plain C host (no Python in the host process) and in
libcosim (our SSP export), each compared sample by sample with our master's run of the same FMUs."""
import math
import os
import subprocess
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy import extract, read_model_description

from cosim.engine.master import simulate
from cosim.workflows.report_controllers import scenario_doc
from cosim.engine.scenario import load_scenario, parse_scenario_text
from cosim.engine.ssp import export_ssp
from test_libcosim_models import libcosim_run
from models.controllers import MODES

HERE = Path(__file__).parent / "c_host"
HUB, RPM, H, N, F, KS = 0.1, 120.0, 1e-3, 400, -500.0, -0.3


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    d = tmp_path_factory.mktemp("chost_modes")
    exe = d / "host"
    subprocess.run(["gcc", "-O2", "-o", str(exe), str(HERE / "host.c"),
                    f"-I{Path(fmpy.__file__).parent / 'c-code'}", "-ldl", "-lm"], check=True)
    return exe


@pytest.fixture(scope="module")
def unzipped(fmu_dir, tmp_path_factory):
    fmu = fmu_dir / "Controller.fmu"
    md = read_model_description(str(fmu))
    return md, extract(str(fmu), str(tmp_path_factory.mktemp("unz")))


def run_host(host, unzipped, mode):
    md, unz = unzipped
    vr = {v.name: v.valueReference for v in md.modelVariables}
    env = {"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/root")}
    w = 2 * math.pi * RPM / 60
    return subprocess.run([str(host), unz, md.coSimulation.modelIdentifier, md.guid, str(vr["v"]), str(vr["F"]),
                           str(vr["u"]), repr(F), repr(HUB), repr(w), repr(H), str(N),
                           str(vr["v_s"]), str(vr["mode"]), mode, repr(KS)],
                          capture_output=True, text=True, env=env, timeout=120)


@pytest.mark.parametrize("mode", list(MODES))
def test_mode_in_a_c_host_matches_our_master(host, unzipped, mode):
    p = run_host(host, unzipped, mode)
    assert p.returncode == 0, p.stderr
    lines = p.stdout.strip().splitlines()
    assert lines[-1] == "fmi 2.0"
    u_c = np.array([float(x) for x in lines[:-1]])
    text = f"""
components:
  rig: {{fmu: Rig, parameters: {{mode: sine, hub: {HUB}, rpm: {RPM}}}}}
  controller: {{fmu: Controller, parameters: {{F: {F}, mode: {mode}}}}}
connections:
  - rig.v -> controller.v
  - {{from: rig.v, to: controller.v_s, gain: {KS}}}
experiment: {{start: 0.0, stop: {N * H}, step: {H}, algorithm: gauss-seidel, order: [rig, controller]}}
record: {{variables: [controller.u]}}
"""
    r = simulate(parse_scenario_text(text))
    assert len(u_c) == N + 1
    # The host computes the Rig's time as the Rig does (k h + h), so the inputs agree to the bit, and so must u: the
    # FMU is the same Python code in both processes. With the host's time (k + 1) h an ulp apart, the EKF (fed a
    # constant force it cannot explain) amplified that ulp to 1.6e-10 V; and the H-infinity mode's discretisation,
    # in numpy then, moved u by up to 1.8e-5 V between this host and ours on a machine whose environment chose
    # another OpenBLAS kernel (OPENBLAS_CORETYPE; the host runs with PATH and HOME only): its I - h/2 A has a
    # condition number near 5e10.
    np.testing.assert_array_equal(u_c, r["controller.u"])
    if mode == "smith":  # F is held constant, so the error cannot be removed: the textbook predictor winds up
        assert np.all(u_c[50:] == 3.0)
    else:
        assert np.ptp(u_c) > 0.05  # the mode really acted


def test_unknown_mode_is_refused_in_the_c_host(host, unzipped):
    p = run_host(host, unzipped, "sky_hook")
    assert p.returncode in (4, 5, 6)  # refused at initialisation (logged as an error), or at the first step
    assert "mode: must be one of" in p.stderr and "'sky_hook'" in p.stderr


STOP, RTOL = 2.0, 1e-6  # see tests/test_libcosim_models.py for the tolerance


@pytest.mark.parametrize("mode", list(MODES))
def test_mode_in_libcosim_matches_our_jacobi_run(mode, fmu_dir, tmp_path):
    """The hump at 1 ms single-rate (SSP has one step), nominal valve, Ziegler-Nichols tuned for 1 ms."""
    doc = scenario_doc("hump", "nominal", mode, STOP, {"tuning": "ziegler_nichols", "tuning_step": 0.001},
                       step=0.001, record_interval=0.001)
    doc["experiment"]["algorithm"] = "jacobi"
    doc["record"]["variables"] = ["controller.u", "controller.F_d", "damper.F", "vehicle.v", "controller.f_c"]
    s = load_scenario(doc)
    ssp = export_ssp(s, tmp_path / f"{mode}.ssp")
    ours = simulate(s)
    lib = libcosim_run(ssp, s, STOP)
    for name, got in lib.items():
        ref = ours[name][: len(got)]
        assert len(got) >= STOP / 0.001 - 1
        scale = np.abs(ref).max()
        assert scale > 0, name
        np.testing.assert_allclose(got, ref, rtol=0, atol=RTOL * scale, err_msg=name)
    assert np.ptp(ours["controller.u"]) > 0.1

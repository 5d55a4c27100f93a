"""Our controller FMU in a C host that only dlopen()s it (RTLD_LOCAL), with no Python environment variables."""
import math
import os
import subprocess
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy import extract, read_model_description

from cosim.engine.master import simulate
from cosim.engine.scenario import parse_scenario_text

HERE = Path(__file__).parent / "c_host"
HUB, RPM, H, N, F = 0.1, 120.0, 1e-3, 400, -500.0


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    d = tmp_path_factory.mktemp("chost")
    exe = d / "host"
    subprocess.run(["gcc", "-O2", "-o", str(exe), str(HERE / "host.c"), f"-I{Path(fmpy.__file__).parent / 'c-code'}",
                    "-ldl", "-lm"], check=True)
    return exe


def clean_env(**extra):
    env = {"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/root")}
    env.update(extra)
    return env


def run_host(host, fmu_dir, tmp_path, env):
    fmu = fmu_dir / "Controller.fmu"
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unz = extract(str(fmu), str(tmp_path / "unz"))
    A, w = HUB, 2 * math.pi * RPM / 60  # VDA amplitude = hub (models.rig)
    return subprocess.run([str(host), unz, md.coSimulation.modelIdentifier, md.guid, str(vr["v"]), str(vr["F"]),
                           str(vr["u"]), repr(F), repr(A), repr(w), repr(H), str(N)],
                          capture_output=True, text=True, env=env, timeout=120)


def test_controller_runs_in_a_c_host_and_matches_our_master(host, fmu_dir, tmp_path):
    p = run_host(host, fmu_dir, tmp_path, clean_env())
    assert p.returncode == 0, p.stderr
    lines = p.stdout.strip().splitlines()
    assert lines[-1] == "fmi 2.0"
    u_c = np.array([float(x) for x in lines[:-1]])
    text = f"""
components:
  rig: {{fmu: Rig, parameters: {{mode: sine, hub: {HUB}, rpm: {RPM}}}}}
  controller: {{fmu: Controller, parameters: {{F: {F}}}}}
connections: [rig.v -> controller.v]
experiment: {{start: 0.0, stop: {N * H}, step: {H}, algorithm: gauss-seidel, order: [rig, controller]}}
record: {{variables: [controller.u]}}
"""
    r = simulate(parse_scenario_text(text))
    assert len(u_c) == N + 1
    np.testing.assert_allclose(u_c, r["controller.u"], rtol=0, atol=1e-12)
    assert np.ptp(u_c) > 0.1  # the controller really moved


def test_fails_cleanly_without_python(host, fmu_dir, tmp_path):
    p = run_host(host, fmu_dir, tmp_path, clean_env(COSIM_LIBPYTHON="/nonexistent/libpython3.so"))
    assert p.returncode == 2
    assert "Python not found: cannot load /nonexistent/libpython3.so" in p.stderr

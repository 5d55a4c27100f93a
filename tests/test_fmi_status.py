"""Honest FMI status of our FMUs in hosts other than our master (issue 33, findings 8 and 9).

A C host (tests/c_host/status_host.c: dlopen, no Python in the process) prints the status of every call. After a
failure (a bad String parameter, a missing package, an exception in a step, an unknown value reference or a call
of the wrong type) that call and every later one must return fmi2Error, the outputs must read NaN, and the
reason must reach the host's logger once, even with logging off. pythonfmu alone returned fmi2OK from
fmi2ExitInitializationMode after a failed initialisation, fmi2Discard from every step, 0.0 from the outputs and
fmi2OK for unknown value references. A plain fmpy script in a Python without scipy must be refused with a
message naming scipy for the configuration that needs it, and libcosim must see a failed step as an error.
"""
from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import fmpy
import pytest
from fmpy import extract, read_model_description

HERE = Path(__file__).parent
SITE = [p for p in sys.path if p.endswith("site-packages")]

#: a meta-path finder that makes "import scipy" fail, as in a Python without scipy
NO_SCIPY = '''import sys
class _NoScipy:
    def find_spec(self, name, path=None, target=None):
        if name == "scipy" or name.startswith("scipy."):
            raise ImportError(f"No module named {name!r}", name=name)
        return None
sys.meta_path.insert(0, _NoScipy())
'''


@pytest.fixture(scope="module")
def host(tmp_path_factory):
    exe = tmp_path_factory.mktemp("status_host") / "status_host"
    subprocess.run(["gcc", "-O2", "-Wall", "-o", str(exe), str(HERE / "c_host" / "status_host.c"),
                    f"-I{Path(fmpy.__file__).parent / 'c-code'}", "-ldl"], check=True)
    return exe


@pytest.fixture(scope="module")
def no_scipy(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("no_scipy")
    (d / "sitecustomize.py").write_text(NO_SCIPY)
    return d


class Unzipped:
    def __init__(self, fmu: Path, dest: Path):
        self.md = read_model_description(str(fmu))
        self.dir = extract(str(fmu), str(dest))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}

    def run(self, host, *commands, **env_extra):
        env = {"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/root"), **env_extra}
        p = subprocess.run([str(host), self.dir, self.md.coSimulation.modelIdentifier, self.md.guid,
                            *map(str, commands)], capture_output=True, text=True, env=env, timeout=120)
        assert p.returncode == 0, p.stderr
        return Calls(p.stdout)


class Calls:
    """The host's output: ``calls`` [(command, status, value)] and ``logs`` [(status, message)] in order."""

    def __init__(self, out: str):
        self.out = out
        self.calls, self.logs = [], []
        for line in out.splitlines():
            if line.startswith("log "):
                status, rest = line[4:].split(" ", 1)
                self.logs.append((status, rest.split(": ", 1)[1]))
            else:
                parts = line.split(" ", 2)
                self.calls.append((parts[0], parts[1] if len(parts) > 1 else "", parts[2] if len(parts) > 2 else None))

    def statuses(self):
        return [(c, s) for c, s, _ in self.calls]

    def value(self, i: int) -> float:
        return float(self.calls[i][2])


@pytest.fixture(scope="module")
def damper(fmu_dir, tmp_path_factory):
    return Unzipped(fmu_dir / "ControllableDamper.fmu", tmp_path_factory.mktemp("damper"))


def good_init(u: Unzipped, v: float = 0.3):
    return ["setup", 1, "enter", "setr", u.vr["v"], v, "exit"]


def model_force(**params) -> float:
    """The damper slave's initial force for ``params``, computed in this process."""
    from damper_slave import ControllableDamper

    s = ControllableDamper(instance_name="x", resources=None)
    for k, v in params.items():
        setattr(s, k, v)
    s.setup(0.0)
    s.outputs()
    assert 100.0 < s.F < 5000.0  # 2 dampers at 0.3 m/s, 1.5 V: a compression force
    return s.F


def test_bad_string_parameter_fails_every_later_call(host, damper):
    F = damper.vr["F"]
    r = damper.run(host, "inst", "sets", damper.vr["valve"], "nominal", *good_init(damper), "getr", F,
                   "step", 0, 0.001, "getr", F, "term")
    assert all(s == "ok" for _, s in r.statuses()), r.out  # the control: a valid value runs
    assert r.logs == []
    assert r.value(6) == model_force(valve="nominal", v=0.3)  # the same Python code in the host: to the bit
    assert r.value(8) == pytest.approx(r.value(6), rel=1e-12)  # steady state: the valve holds its setting
    r = damper.run(host, "inst", "sets", damper.vr["valve"], "bogus", *good_init(damper), "getr", F,
                   "step", 0, 0.001, "step", 0.001, 0.001, "getr", F, "term")
    assert r.statuses() == [("inst", "ok"), ("sets", "error"), ("setup", "error"), ("enter", "error"),
                            ("setr", "error"), ("exit", "error"), ("getr", "error"), ("step", "error"),
                            ("step", "error"), ("getr", "error"), ("term", "error")]
    assert math.isnan(r.value(6)) and math.isnan(r.value(9))
    assert r.logs == [("error", "inst: valve: must be one of first_order, minimal, nominal, maximal, custom, "
                                "appendix_d, got 'bogus'")]


def test_the_reason_reaches_a_host_with_logging_off_once(host, damper):
    r = damper.run(host, "inst", "nolog", "seti", damper.vr["mid_curve"], 7, *good_init(damper),
                   "step", 0, 0.001, "step", 0.001, 0.001)
    assert [s for _, s in r.statuses()] == ["ok"] + ["error"] * 7
    assert r.logs == [("error", "inst: mid_curve: must be 0 .. 2, got 7")]


def test_a_percent_sign_in_a_message_reaches_the_host_as_text(host, damper):
    """Hosts treat the message as a printf format: pythonfmu passed the text itself as the format."""
    r = damper.run(host, "inst", "sets", damper.vr["valve"], "bo%sgus 5%", "exit")
    assert r.statuses() == [("inst", "ok"), ("sets", "error"), ("exit", "error")]
    assert r.logs == [("error", "inst: valve: must be one of first_order, minimal, nominal, maximal, custom, "
                                "appendix_d, got 'bo%sgus 5%'")]


@pytest.mark.parametrize("command, message", [
    (("getr", 999), "fmi2GetReal: no variable has value reference 999 (this FMU's are 0 to {last})"),
    (("setr", 5000, 1.0), "fmi2SetReal: no variable has value reference 5000 (this FMU's are 0 to {last})"),
    (("geti", 999), "fmi2GetInteger: no variable has value reference 999"),
    (("gets", 999), "fmi2GetString: no variable has value reference 999"),
    (("getb", 999), "fmi2GetBoolean: no variable has value reference 999"),
    (("getr", "valve"), "fmi2GetReal: value reference {valve} is valve, a String variable, not Real"),
    (("seti", "F", 1), "fmi2SetInteger: value reference {F} is F, a Real variable, not Integer"),
    (("sets", "mid_curve", "x"), "fmi2SetString: value reference {mid_curve} is mid_curve, an Integer variable, "
                                 "not String"),
    (("geti", "valve"), "fmi2GetInteger: value reference {valve} is valve, a String variable, not Integer"),
    (("setb", "F", 1), "fmi2SetBoolean: value reference {F} is F, a Real variable, not Boolean"),
])
def test_unknown_value_reference_or_wrong_type_is_an_error(host, damper, command, message):
    cmd = [damper.vr.get(c, c) if isinstance(c, str) and not c.startswith(("get", "set")) else c for c in command]
    message = message.format(last=len(damper.md.modelVariables) - 1, **damper.vr)
    F = damper.vr["F"]
    r = damper.run(host, "inst", *good_init(damper), *cmd, "step", 0, 0.001, "getr", F)
    assert r.statuses()[:5] == [("inst", "ok"), ("setup", "ok"), ("enter", "ok"), ("setr", "ok"), ("exit", "ok")]
    assert r.statuses()[5:] == [(command[0], "error"), ("step", "error"), ("getr", "error")]
    assert math.isnan(r.value(7))  # the output after the failure
    assert len(r.logs) == 1 and r.logs[0][0] == "error" and message in r.logs[0][1], r.logs


def test_exception_in_a_step_fails_every_later_call(host, testode_fmu, tmp_path):
    u = Unzipped(testode_fmu, tmp_path / "unz")
    y = u.vr["y"]
    r = u.run(host, "inst", "setr", u.vr["fail_at"], 0.002, "setr", u.vr["u"], 1.0, "setup", 1, "enter", "exit",
              "step", 0, 0.001, "getr", y, "step", 0.001, 0.001, "step", 0.002, 0.001, "getr", y,
              "step", 0.003, 0.001, "terminated", "term")
    st = r.statuses()
    assert st[:8] == [("inst", "ok"), ("setr", "ok"), ("setr", "ok"), ("setup", "ok"), ("enter", "ok"),
                      ("exit", "ok"), ("step", "ok"), ("getr", "ok")]
    # x' = -x + u from 0: y(1 ms) = 1 - exp(-0.001)
    assert r.value(7) == pytest.approx(1 - math.exp(-0.001), rel=1e-12)
    assert st[8:] == [("step", "ok"), ("step", "error"), ("getr", "error"), ("step", "error"),
                      ("terminated", "error"), ("term", "error")]
    assert math.isnan(r.value(10))
    assert r.logs == [("error", "inst: at t=0.002 s: RuntimeError: requested failure")]


def test_reset_after_a_failure_gives_a_working_instance(host, damper):
    F = damper.vr["F"]
    r = damper.run(host, "inst", "sets", damper.vr["valve"], "bogus", "step", 0, 0.001, "reset",
                   *good_init(damper), "step", 0, 0.001, "getr", F)
    assert r.statuses() == [("inst", "ok"), ("sets", "error"), ("step", "error"), ("reset", "ok"), ("setup", "ok"),
                            ("enter", "ok"), ("setr", "ok"), ("exit", "ok"), ("step", "ok"), ("getr", "ok")]
    assert r.value(9) == pytest.approx(model_force(v=0.3), rel=1e-12)  # the default valve again, not 'bogus'


def test_missing_package_in_a_c_host_fails_initialisation_naming_it(host, damper, no_scipy):
    F = damper.vr["F"]
    r = damper.run(host, "inst", "seti", damper.vr["mid_curve"], 2, *good_init(damper), "getr", F,
                   "step", 0, 0.001, COSIM_PYTHONPATH=os.pathsep.join([str(no_scipy), *SITE]))
    assert r.statuses() == [("inst", "ok"), ("seti", "ok"), ("setup", "ok"), ("enter", "ok"), ("setr", "ok"),
                            ("exit", "error"), ("getr", "error"), ("step", "error")]
    assert math.isnan(r.value(6))
    assert len(r.logs) == 1 and r.logs[0][0] == "error"
    assert r.logs[0][1].startswith("inst: needs the Python package scipy (scipy.interpolate, for mid_curve = 2")
    assert "cannot import (ImportError: No module named 'scipy')" in r.logs[0][1]
    # the control: only the missing package made it fail
    r = damper.run(host, "inst", "seti", damper.vr["mid_curve"], 2, *good_init(damper), "step", 0, 0.001,
                   "getr", damper.vr["F"])
    assert all(s == "ok" for _, s in r.statuses()), r.out
    assert r.value(7) == pytest.approx(model_force(mid_curve=2, v=0.3), rel=1e-12)


@pytest.fixture(scope="module")
def calibrated(fmu_dir, tmp_path_factory) -> Path:
    """Our damper calibrated to the five-curve family (mid_curve = 2 in its start values), as diagnose writes it."""
    from cosim.workflows.diagnose import write_calibrated_fmu

    return write_calibrated_fmu({"mid_curve": 2}, tmp_path_factory.mktemp("calibrated"),
                                base_fmu=fmu_dir / "ControllableDamper.fmu")


def test_calibrated_fmu_is_not_instantiated_in_a_c_host_without_scipy(host, calibrated, no_scipy, tmp_path):
    u = Unzipped(calibrated, tmp_path / "unz")
    r = u.run(host, "inst", "nolog", "setup", 1, COSIM_PYTHONPATH=os.pathsep.join([str(no_scipy), *SITE]))
    assert r.statuses() == [("inst", "NULL")]
    assert len(r.logs) == 1 and r.logs[0][0] == "error" and "needs the Python package scipy" in r.logs[0][1]


def fmpy_script(fmu: Path, *settings, pythonpath: Path | None = None) -> list[str]:
    """tests/hosts/fmpy_status.py in a fresh Python (optionally with ``pythonpath`` first); its output lines."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    if pythonpath is not None:
        env["PYTHONPATH"] = str(pythonpath)
    p = subprocess.run([sys.executable, str(HERE / "hosts" / "fmpy_status.py"), str(fmu), *settings],
                       capture_output=True, text=True, env=env, timeout=120)
    assert p.returncode == 0, p.stderr
    return p.stdout.splitlines()


def test_plain_fmpy_without_scipy_refuses_the_calibrated_damper_naming_scipy(calibrated, no_scipy):
    out = fmpy_script(calibrated, "v=0.3", pythonpath=no_scipy)
    assert out[-1].startswith("instantiate NULL"), out
    logs = [line for line in out if line.startswith("log ")]
    assert len(logs) == 1 and logs[0].startswith("log error host: needs the Python package scipy "
                                                 "(scipy.interpolate, for mid_curve = 2"), out
    # the control: the same script and FMU in the full environment run to the end
    out = fmpy_script(calibrated, "v=0.3")
    assert out[-1] == "getReal ok" and not [line for line in out if line.startswith("log ")], out
    F = float(out[-2].split("[", 1)[1].split(",", 1)[0])
    assert F == pytest.approx(model_force(mid_curve=2, v=0.3), rel=1e-12)


def test_plain_fmpy_without_scipy_gets_an_error_status_when_the_host_asks_for_it(fmu_dir, no_scipy):
    out = fmpy_script(fmu_dir / "ControllableDamper.fmu", "mid_curve=2", "v=0.3", pythonpath=no_scipy)
    assert out[:5] == ["instantiate ok", "setupExperiment ok", "set mid_curve ok", "set v ok",
                       "enterInitializationMode ok"], out
    assert out[5].startswith("log error host: needs the Python package scipy"), out
    assert out[6:] == ["exitInitializationMode status 3", "doStep after the failure status 3"], out


def test_libcosim_sees_a_failed_step_as_a_model_error(testode_fmu):
    """pythonfmu's fmi2Discard made libcosim report 'Step not complete' without the reason."""
    code = f"""
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimSlave import CosimLocalSlave
from libcosimpy._internal import get_last_error_message
ex = CosimExecution.from_step_size(step_size=10_000_000)
i = ex.add_local_slave(CosimLocalSlave(fmu_path={str(testode_fmu)!r}, instance_name="A"))
vr = {{v.name.decode(): v.reference for v in ex.slave_variables(i)}}
ex.real_initial_value(i, vr["fail_at"], 0.05)
ok = ex.simulate_until(100_000_000)
print("result", ok, ex.status().current_time, get_last_error_message())
"""
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    line = [x for x in p.stdout.splitlines() if x.startswith("result")]
    assert line, p.stdout + p.stderr
    assert line[0] == ("result False 50000000 Simulation error: A: Model error: A: at t=0.05 s: "
                       "RuntimeError: requested failure")

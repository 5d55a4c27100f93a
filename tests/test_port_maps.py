"""Port maps (issue 11, item 3): loop check on the FMU's own names with FMI's default dependencies,
unit errors located at the entry, units given to variables that declare none."""
import zipfile

import numpy as np
import pytest

from cosim.errors import ScenarioError
from cosim.engine.master import simulate
from cosim.engine.scenario import parse_scenario_text
from test_supplier import scenario, supplier_fmu  # noqa: F401  (fixture)

BLOCK = """  damper:
    fmu: {fmu}
    ports:
      v: {{name: piston_velocity, unit: {v_unit}}}
      u: command_voltage
      F: {{name: damping_force, unit: N, sign: -1}}
"""


def variant(src, dst, edit):
    """A copy of the supplier FMU with its model description edited."""
    with zipfile.ZipFile(src) as z:
        items = {n: z.read(n) for n in z.namelist()}
    items["modelDescription.xml"] = edit(items["modelDescription.xml"].decode()).encode()
    with zipfile.ZipFile(dst, "w") as z:
        for n, data in items.items():
            z.writestr(n, data)
    return dst


def text(fmu, v_unit="m/s"):
    return scenario(BLOCK.format(fmu=fmu, v_unit=v_unit)).replace(" damper.f,", "")


def test_undeclared_dependencies_behind_aliases_are_a_loop(fmu_dir, supplier_fmu, tmp_path):  # noqa: F811
    # declared (force depends on velocity only): the controller loop through u is broken by the valve
    parse_scenario_text(text(supplier_fmu))
    # no dependencies attribute: in FMI 2.0 the force depends on every input, the voltage too, so
    # controller.u -> damper.u -> damper.F -> controller.F -> controller.u is an algebraic loop
    fmu = variant(supplier_fmu, tmp_path / "NoDeps.fmu",
                  lambda s: s.replace(' dependencies="1" dependenciesKind="dependent"', ""))
    with pytest.raises(ScenarioError, match=r"cycle that Gauss-Seidel cannot order .*: damper.damping_force -> "
                                            r"controller.F -> controller.u -> damper.command_voltage -> "
                                            r"damper.damping_force"):
        parse_scenario_text(text(fmu))
    jac = parse_scenario_text(text(fmu).replace("algorithm: gauss-seidel", "algorithm: jacobi"))
    assert "controller.u -> damper.command_voltage -> damper.damping_force" in jac.warnings[0].message


def test_a_wrong_unit_is_reported_at_the_port_map_entry(fmu_dir, supplier_fmu):  # noqa: F811
    t = text(supplier_fmu, v_unit="kg")
    line = next(i for i, s in enumerate(t.splitlines(), 1) if "name: piston_velocity, unit: kg" in s)
    with pytest.raises(ScenarioError) as ei:
        parse_scenario_text(t)
    msgs = [str(p) for p in ei.value.problems]
    assert msgs == [f"<string>:{line}: damper.v: mismatched units in the port map: damper.v [kg] <- piston_velocity "
                    f"[mm/s]: units 'mm/s' and 'kg' are not compatible (DimensionalityError)"]


def test_ports_give_a_unit_to_a_variable_without_one(fmu_dir, supplier_fmu, tmp_path):  # noqa: F811
    ref = simulate(parse_scenario_text(text(supplier_fmu)))
    fmu = variant(supplier_fmu, tmp_path / "NoUnit.fmu", lambda s: s.replace('<Real unit="mm/s" start="0"/>',
                                                                            '<Real start="0"/>'))
    # the FMU's velocity is in mm/s but says nothing: the port map says it
    block = BLOCK.format(fmu=fmu, v_unit="m/s").replace("v: {name: piston_velocity, unit: m/s}",
                                                          "v: {name: piston_velocity, unit: mm/s}")
    r = simulate(parse_scenario_text(scenario(block).replace(" damper.f,", "")))
    np.testing.assert_allclose(r["damper.F"], ref["damper.F"], rtol=1e-12, atol=1e-9)
    assert np.abs(ref["damper.F"]).max() > 100


def test_cli_prints_the_jacobi_loop_warning_and_runs(fmu_dir, supplier_fmu, tmp_path):  # noqa: F811
    import subprocess
    import sys

    fmu = variant(supplier_fmu, tmp_path / "NoDeps.fmu",
                  lambda s: s.replace(' dependencies="1" dependenciesKind="dependent"', ""))
    t = scenario(BLOCK.format(fmu=fmu, v_unit="m/s"), stop=0.1).replace(" damper.f,", "").split("expect:")[0]
    f = tmp_path / "loop.yaml"
    f.write_text(t.replace("algorithm: gauss-seidel", "algorithm: jacobi"))
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(f), "--out", str(tmp_path / "o"), "--quiet"],
                       capture_output=True, text=True)
    assert p.returncode == 0 and (tmp_path / "o" / "results.csv").is_file(), p.stderr
    assert f"cosim: warning: {f}:" in p.stderr and "algebraic loop through direct feedthrough, run with a one-step " \
                                                   "delay (Jacobi)" in p.stderr
    f.write_text(t)
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(f), "--out", str(tmp_path / "o"), "--quiet"],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "use algorithm: jacobi" in p.stderr and "Traceback" not in p.stderr

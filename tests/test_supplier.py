"""A supplier's damper FMU (C, mm/s and kN, force sign opposite to ours) swapped in through a port map."""
import subprocess
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.validation import validate_fmu

from cosim.errors import ScenarioError
from cosim.engine.master import simulate
from cosim.engine.scenario import parse_scenario_text

HERE = Path(__file__).parent / "supplier"


@pytest.fixture(scope="session")
def supplier_fmu(tmp_path_factory):
    from models.curves import F_HARD, F_SOFT, N_TABLE, V_GRID

    d = tmp_path_factory.mktemp("supplier")
    arr = lambda name, xs: f"static const double {name}[{N_TABLE}] = {{{', '.join(repr(float(x)) for x in xs)}}};\n"  # noqa: E731
    (d / "tables.h").write_text(f"#define N_TABLE {N_TABLE}\n" + arr("V_TABLE", V_GRID) + arr("F_HARD", F_HARD)
                                + arr("F_SOFT", F_SOFT))
    inc = Path(fmpy.__file__).parent / "c-code"
    so = d / "SupplierDamper.so"
    subprocess.run(["gcc", "-O2", "-shared", "-fPIC", "-o", str(so), str(HERE / "supplier_damper.c"), f"-I{inc}",
                    f"-I{d}", "-lm"], check=True)
    fmu = d / "SupplierDamper.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.write(HERE / "modelDescription.xml", "modelDescription.xml")
        z.write(so, "binaries/linux64/SupplierDamper.so")
    return fmu


def scenario(damper_block: str, extra_conn: str = "", stop: float = 5.0) -> str:
    base = open("scenarios/stochastic_first_order.yaml").read().replace("stop: 60", f"stop: {stop}")
    head, rest = base.split("  damper:\n", 1)
    rest = rest.split("connections:", 1)[1]
    rest = rest.replace("  - vehicle.q -> damper.q\n", extra_conn)
    return head + damper_block + "connections:" + rest


def test_supplier_fmu_is_valid(supplier_fmu):
    assert validate_fmu(str(supplier_fmu)) == []


def test_swapped_supplier_damper_reproduces_ours(fmu_dir, supplier_fmu):
    ours = simulate(parse_scenario_text(scenario("  damper:\n    fmu: ControllableDamper\n    parameters: {valve: first_order}\n",
                                                 "  - vehicle.q -> damper.q\n")))
    block = f"""  damper:
    fmu: {supplier_fmu}
    ports:
      v: {{name: piston_velocity, unit: m/s}}
      u: command_voltage
      F: {{name: damping_force, unit: N, sign: -1}}
"""
    theirs = simulate(parse_scenario_text(scenario(block).replace(" damper.f,", "")))
    assert theirs.units["damper.F"] == "N"
    for sig in ("damper.F", "controller.F_d", "vehicle.a_d"):
        np.testing.assert_allclose(theirs[sig], ours[sig], rtol=1e-9, atol=1e-6 * np.abs(ours[sig]).max())


def test_port_map_errors_before_t0(fmu_dir, supplier_fmu):
    block = f"""  damper:
    fmu: {supplier_fmu}
    ports:
      v: {{name: piston_velocity, unit: kg}}
      u: command_voltage
      F: {{name: damping_force, unit: N, sign: -1}}
"""
    with pytest.raises(ScenarioError, match=r"mismatched units in the port map: damper.v \[kg\] <- piston_velocity \[mm/s\]"):
        parse_scenario_text(scenario(block).replace(" damper.f,", ""))
    block2 = block.replace("unit: kg", "unit: m/s").replace("u: command_voltage", "u: n_units")
    with pytest.raises(ScenarioError, match=r"wrong causality: a connection must end at an input, controller.u -> damper.u|damper.u is parameter"):
        parse_scenario_text(scenario(block2).replace(" damper.f,", ""))


def test_two_damper_forces_sum_into_one_input(fmu_dir):
    """Two passive dampers (scale 0.5 each) summed on the axle equal one passive damper (scale 1)."""
    base = open("scenarios/hump_passive.yaml").read().replace("stop: 8", "stop: 2")
    one = simulate(parse_scenario_text(base))
    two = base.replace("  damper:\n    fmu: PassiveDamper\n", "  damper:\n    fmu: PassiveDamper\n    parameters: {scale: 0.5}\n"
                       "  damper2:\n    fmu: PassiveDamper\n    parameters: {scale: 0.5}\n")
    two = two.replace("  - damper.F -> vehicle.F_d\n", "  - damper.F -> vehicle.F_d\n  - damper2.F -> vehicle.F_d\n"
                      "  - vehicle.v -> damper2.v\n  - vehicle.q -> damper2.q\n")
    r = simulate(parse_scenario_text(two))
    np.testing.assert_allclose(r["vehicle.a_d"], one["vehicle.a_d"], rtol=1e-12, atol=1e-12)

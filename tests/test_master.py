"""Master algorithm: execution order, Gauss-Seidel vs Jacobi, convergence order, failures, determinism."""
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy.linalg import expm

from cosim.errors import ScenarioError, SimulationError
from cosim.engine.master import simulate
from cosim.engine.scenario import load_scenario, parse_scenario_text


def _s(text, fmu):
    return parse_scenario_text(text.replace("FMU", str(fmu)))


def chain(alg, order=None):
    o = f", order: {order}" if order else ""
    return f"""
components:
  A: {{fmu: FMU, parameters: {{a: 0.0, b: 1.0, u: 1.0}}}}
  B: {{fmu: FMU, parameters: {{a: 0.0, b: 0.0, d: 1.0}}}}
connections: [A.y -> B.u]
experiment: {{start: 0, stop: 0.01, step: 0.001, algorithm: {alg}{o}}}
record: {{variables: [A.y, B.yd]}}
"""


def test_gauss_seidel_passes_new_outputs_downstream(testode_fmu):
    """A integrates x' = 1; B copies its input. GS (A then B): B sees A(t_k+1); Jacobi: A(t_k)."""
    t = np.arange(11) * 1e-3
    gs = simulate(_s(chain("gauss-seidel"), testode_fmu))
    np.testing.assert_allclose(gs["A.y"], t, atol=1e-15)
    np.testing.assert_allclose(gs["B.yd"], t, atol=1e-15)
    ja = simulate(_s(chain("jacobi"), testode_fmu))
    np.testing.assert_allclose(ja["B.yd"][1:], t[:-1], atol=1e-15)
    rev = simulate(_s(chain("gauss-seidel", "[B, A]"), testode_fmu))
    np.testing.assert_allclose(rev["B.yd"][1:], t[:-1], atol=1e-15)


def test_default_order_of_the_truck_loop():
    s = load_scenario("scenarios/stochastic_first_order.yaml")
    assert s.experiment.order == ("road", "vehicle", "controller", "damper")


def coupled(alg, h):
    return f"""
components:
  one: {{fmu: FMU, parameters: {{a: -1.0, b: 2.0, x0: 1.0}}}}
  two: {{fmu: FMU, parameters: {{a: -0.5, b: -2.0, x0: 0.0}}}}
connections: [one.y -> two.u, two.y -> one.u]
experiment: {{start: 0, stop: 2.0, step: {h}, algorithm: {alg}}}
record: {{variables: [one.y, two.y]}}
"""


@pytest.mark.parametrize("alg", ["gauss-seidel", "jacobi"])
def test_coupled_linear_system_converges_at_first_order(testode_fmu, alg):
    """x1' = -x1 + 2 x2, x2' = -2 x1 - 0.5 x2 split over two instances of one FMU.

    With zero-order-hold coupling the global error is O(h): halving h halves it."""
    A = np.array([[-1.0, 2.0], [-2.0, -0.5]])
    exact = expm(A * 2.0) @ np.array([1.0, 0.0])
    errs = []
    for h in (0.02, 0.01, 0.005):
        r = simulate(_s(coupled(alg, h), testode_fmu))
        errs.append(np.abs(np.array([r["one.y"][-1], r["two.y"][-1]]) - exact).max())
    orders = [math.log2(errs[i] / errs[i + 1]) for i in range(2)]
    assert all(0.85 < p < 1.15 for p in orders), orders


def test_gauss_seidel_and_jacobi_differ(testode_fmu):
    a = simulate(_s(coupled("gauss-seidel", 0.01), testode_fmu))["one.y"]
    b = simulate(_s(coupled("jacobi", 0.01), testode_fmu))["one.y"]
    assert np.abs(a - b).max() > 1e-4


def test_algebraic_loop_is_rejected(testode_fmu):
    text = """
components:
  p: {fmu: FMU, parameters: {d: 0.5}}
  q: {fmu: FMU, parameters: {d: 0.5}}
connections: [p.yd -> q.u, q.yd -> p.u]
experiment: {start: 0, stop: 1, step: 0.1}
"""
    with pytest.raises(ScenarioError, match=r"cycle that Gauss-Seidel cannot order .*(p\.yd -> q\.u -> q\.yd -> p\.u -> p\.yd|q\.u -> q\.yd -> p\.u -> p\.yd -> q\.u)"):
        _s(text, testode_fmu)


def test_exception_in_slave_stops_with_partial_results(testode_fmu):
    text = """
components:
  A: {fmu: FMU, parameters: {u: 1.0, fail_at: 0.05}}
experiment: {start: 0, stop: 1, step: 0.01}
record: {variables: [A.y]}
"""
    with pytest.raises(SimulationError, match=r"run failed at t=0.05 s \(step 5\) in A: fmi2DoStep returned 3 \(error\): A: at t=0.05 s: RuntimeError: requested failure") as ei:
        simulate(_s(text, testode_fmu))
    r = ei.value.result
    assert len(r.time) == 6 and math.isclose(r.time[-1], 0.05) and not r.ok


def test_nan_in_connection_stops_with_location(testode_fmu):
    text = """
components:
  A: {fmu: FMU, parameters: {u: 1.0, nan_at: 0.3}}
  B: {fmu: FMU}
connections: [A.y -> B.u]
experiment: {start: 0, stop: 1, step: 0.01}
"""
    with pytest.raises(SimulationError, match=r"at t=0.3 s \(step 30\) in A.y: non-finite value nan") as ei:
        simulate(_s(text, testode_fmu))
    assert len(ei.value.result.time) == 30
    assert np.isfinite(ei.value.result["A.y"]).all()


def test_same_scenario_twice_is_bit_identical():
    text = open("scenarios/stochastic_nominal.yaml").read().replace("stop: 60", "stop: 3")
    a = simulate(parse_scenario_text(text))
    b = simulate(parse_scenario_text(text))
    for k in a.data:
        assert a[k].tobytes() == b[k].tobytes()


def test_cli_reports_failures_without_traceback(tmp_path, testode_fmu):
    sc = tmp_path / "bad.yaml"
    sc.write_text(f"""
components:
  A: {{fmu: {testode_fmu}, parameters: {{u: 1.0, fail_at: 0.05}}}}
experiment: {{start: 0, stop: 1, step: 0.01}}
record: {{variables: [A.y]}}
""")
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(sc), "--out", str(tmp_path / "o"), "--quiet"],
                       capture_output=True, text=True)
    assert p.returncode == 3
    assert "Traceback (most recent" not in p.stderr and "in A: fmi2DoStep returned 3 (error)" in p.stderr
    assert (tmp_path / "o" / "results.csv").read_text().count("\n") == 7  # header + t = 0 .. 0.05


def test_cli_run_list_info(tmp_path):
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "list"], capture_output=True, text=True)
    assert p.returncode == 0 and "scenarios/stochastic_first_order.yaml" in p.stdout
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "info", "ControllableDamper"], capture_output=True, text=True)
    assert p.returncode == 0 and "Total damper force, positive when resisting compression" in p.stdout
    sc = tmp_path / "short.yaml"
    sc.write_text(open("scenarios/hump_passive.yaml").read().replace("stop: 8", "stop: 0.5"))
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(sc), "--out", str(tmp_path / "r"), "--plots"],
                       capture_output=True, text=True)
    assert p.returncode in (0, 1), p.stderr  # a 0.5 s hump run may miss the 8 s bounds
    for f in ("results.csv", "summary.json", "time_responses.png", "force_velocity.png"):
        assert (tmp_path / "r" / f).is_file()

"""Multi-rate master (``experiment.step_multiples``): what is sampled, what is held, and when.

A integrates ``x' = 1`` exactly (so ``A.y = t`` at the end of each of its steps); B copies
its input (``B.yd = u``). The expected staircases follow from the semantics documented in
:mod:`cosim.engine.master` and are exact (tolerance: rounding of sums of ``h``).
"""
import numpy as np
import pytest

from cosim.errors import ScenarioError
from cosim.engine.master import simulate
from cosim.engine.scenario import parse_scenario_text

H = 1e-3


def _run(fmu, alg, mA=1, mB=1, stop=0.012, order=""):
    text = f"""
components:
  A: {{fmu: {fmu}, parameters: {{a: 0.0, b: 1.0, u: 1.0}}}}
  B: {{fmu: {fmu}, parameters: {{a: 0.0, b: 0.0, d: 1.0}}}}
connections: [A.y -> B.u]
experiment: {{start: 0, stop: {stop}, step: {H}, algorithm: {alg}, step_multiples: {{A: {mA}, B: {mB}}}{order}}}
record: {{variables: [A.y, B.yd]}}
"""
    return simulate(parse_scenario_text(text))


def test_slow_consumer_samples_at_its_own_steps_and_holds(testode_fmu):
    """B every 3 base steps: in Gauss-Seidel it samples A(t_k + h) (A already stepped), Jacobi A(t_k)."""
    t = np.arange(13) * H
    gs = _run(testode_fmu, "gauss-seidel", mB=3)
    np.testing.assert_allclose(gs["A.y"], t, atol=1e-15)
    k_last = 3 * ((np.arange(13) - 1) // 3)  # B's last step start for each recorded time t_j, j >= 1
    np.testing.assert_allclose(gs["B.yd"][1:], (k_last[1:] + 1) * H, atol=1e-15)
    ja = _run(testode_fmu, "jacobi", mB=3)
    np.testing.assert_allclose(ja["B.yd"][1:], k_last[1:] * H, atol=1e-15)


def test_slow_producer_runs_ahead_and_its_output_is_held(testode_fmu):
    """A every 4 base steps: after its step at t_k its output is A(t_k + 4h), held until its next step."""
    gs = _run(testode_fmu, "gauss-seidel", mA=4)
    j = np.arange(13)
    a_held = 4 * ((j - 1) // 4 + 1) * H  # A's output after its last step, j >= 1
    np.testing.assert_allclose(gs["A.y"][1:], a_held[1:], atol=1e-15)
    np.testing.assert_allclose(gs["B.yd"][1:], a_held[1:], atol=1e-15)  # B (every step) sees the held value
    ja = _run(testode_fmu, "jacobi", mA=4)
    # Jacobi: B at base step k = j - 1 sees A's output as it stood before that base step: 0 at k = 0,
    # then A's value after its step at 4 floor((k - 1)/4), i.e. 4 (floor((j - 2)/4) + 1) h
    prev = np.where(j >= 2, 4 * ((j - 2) // 4 + 1) * H, 0.0)
    np.testing.assert_allclose(ja["B.yd"][1:], prev[1:], atol=1e-15)


def test_all_multiples_one_is_the_single_rate_loop(testode_fmu):
    for alg in ("gauss-seidel", "jacobi"):
        a = _run(testode_fmu, alg)
        text_plain = _run(testode_fmu, alg, mA=1, mB=1)
        np.testing.assert_array_equal(a["B.yd"], text_plain["B.yd"])
    assert a.metadata["step_multiples"] == {"A": 1, "B": 1}


def test_kernel_all_multiples_one_is_the_single_rate_source_and_decimates_otherwise():
    """The generated stepping kernel (cosim.engine.kernel): multiples of 1 give the single-rate source itself;
    a multiple m > 1 makes a component step m h at k % m == 0 only, in both algorithms."""
    import ctypes
    from types import SimpleNamespace

    from cosim.engine.kernel import compile_block, source

    log = []

    def inst(name, n_in, ident):
        def sr(c, vrs, n, buf):
            log.append((name, "set"))
            return 0

        def ds(c, t, h, flag):
            log.append((name, "do", round(t, 9), round(h, 9)))
            return 0

        def gr(c, vrs, n, ptr):
            log.append((name, "get"))
            return 0

        return SimpleNamespace(name=name, c=None, set_real=sr, do_step=ds, get_real=gr, in_vrs=None,
                               in_buf=(ctypes.c_double * max(1, n_in))(), n_in=n_in, ident=ident, linear=[],
                               out_vrs=None, out_ptr=None, n_out=1)

    a, b = inst("a", 0, []), inst("b", 1, [(0, 0)])
    for jacobi in (False, True):
        assert source([a, b], jacobi, [1, 1]) == source([a, b], jacobi)
        log.clear()
        vals = (ctypes.c_double * 1)(0.0)
        rows = np.zeros((4, 1))
        done, fail = compile_block([a, b], vals, jacobi, [1, 3])(0, 4, 0.0, 0.1, rows, np.frombuffer(vals))
        assert (done, fail) == (4, None)
        assert [x[2:] for x in log if x[:2] == ("a", "do")] == [(0.0, 0.1), (0.1, 0.1), (0.2, 0.1), (0.3, 0.1)]
        assert [x[2:] for x in log if x[:2] == ("b", "do")] == [(0.0, 0.3), (0.3, 0.3)]
        assert sum(x == ("b", "set") for x in log) == 2 and sum(x == ("b", "get") for x in log) == 2


@pytest.mark.parametrize("bad, match", [
    ("{C: 2}", "unknown component 'C'"),
    ("{B: 0}", "step_multiples.B must be a whole number >= 1, got 0"),
    ("{B: 5}", "step_multiples.B = 5: the 12 base steps are not a whole number"),
])
def test_bad_step_multiples_are_located_errors(testode_fmu, bad, match):
    text = f"""
components:
  A: {{fmu: {testode_fmu}, parameters: {{u: 1.0}}}}
  B: {{fmu: {testode_fmu}}}
connections: [A.y -> B.u]
experiment: {{start: 0, stop: 0.012, step: {H}, step_multiples: {bad}}}
"""
    with pytest.raises(ScenarioError, match=match) as exc:
        parse_scenario_text(text)
    assert "line 6" in str(exc.value) or ":6" in str(exc.value)


def test_ssp_export_refuses_a_multi_rate_scenario(testode_fmu, tmp_path):
    from cosim.errors import ScenarioError
    from cosim.engine.ssp import export_ssp

    text = f"""
components:
  A: {{fmu: {testode_fmu}, parameters: {{u: 1.0}}}}
  B: {{fmu: {testode_fmu}}}
connections: [A.y -> B.u]
experiment: {{start: 0, stop: 0.012, step: {H}, step_multiples: {{B: 2}}}}
"""
    with pytest.raises(ScenarioError, match=r"experiment.step_multiples: \{'B': 2\}: SSP 1.0 has no per-component"):
        export_ssp(parse_scenario_text(text), tmp_path / "x.ssp")

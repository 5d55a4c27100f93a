"""Every damper model and the controller in libcosim (our SSP export) against our Jacobi master (issue 11, item 2).

libcosim passes communication steps that differ from 1 ms by rounding (~1e-16 s); our FMUs
must take them as the same step. Both hosts run the same FMUs with the same Jacobi
coupling, so the recorded signals must agree to rounding: 1e-6 relative to each signal's
peak leaves room for the ~1e-16 relative step jitter amplified by 2000 steps of a stable
loop, and is 1000 times below what the 2.9 ms valve dead time changes (checked below).
"""
import numpy as np
import pytest

from cosim.master import simulate
from cosim.scenario import load_scenario, parse_scenario_text
from cosim.ssp import export_ssp, import_ssp

STOP = 2.0
RTOL = 1e-6
#: SSP 1.0 has one communication step for all components: the study scenarios (0.1 ms, road every
#: 1 ms) are compared single-rate at 1 ms, the PID Ziegler-Nichols-tuned for that 1 ms loop. The
#: cached optimised 1 ms gains are for the ECU case (plant at 0.1 ms, controller at 1 ms); in a plain
#: 1 ms loop with the nominal/maximal valve they amplify the ~1e-16 step jitter past RTOL after the hump
#: (controller.F_d apart by up to 8 N from 1.7 s), which is loop sensitivity, not a host difference.
ONE_MS = {"experiment.step": 0.001, "experiment.step_multiples": {}, "controller.tuning_step": 0.001,
          "controller.tuning": "ziegler_nichols"}
CASES = {  # name -> scenario file and overrides
    "first_order": ("scenarios/hump_first_order.yaml", ONE_MS),
    "minimal": ("scenarios/hump_minimal.yaml", ONE_MS),
    "nominal": ("scenarios/hump_nominal.yaml", ONE_MS),
    "maximal": ("scenarios/hump_maximal.yaml", ONE_MS),
    "besinger": ("scenarios/hump_nominal.yaml", {**ONE_MS, "damper.damper_model": "besinger"}),
    "passive": ("scenarios/hump_passive.yaml", {}),
    "whitebox": ("scenarios/stochastic_whitebox_passive.yaml", {}),
}


def libcosim_run(ssp, scenario, stop):
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver

    ex = CosimExecution.from_ssp_file(str(ssp), step_size=int(round(scenario.experiment.step * 1e9)))
    obs = CosimObserver.create_time_series()
    ex.add_observer(obs)
    idx = {}
    for p in scenario.record:
        i = ex.slave_index_from_instance_name(p.component)
        obs.start_time_series(i, p.var.vr, CosimVariableType.REAL)
        idx[p.name] = (i, p.var.vr)
    assert ex.simulate_until(int(round(stop * 1e9)))
    n = int(round(stop / scenario.experiment.step))
    return {k: np.array(obs.time_series_real_samples(i, vr, from_step=0, sample_count=n)[2]) for k, (i, vr) in idx.items()}


@pytest.mark.parametrize("case", list(CASES))
def test_libcosim_matches_our_jacobi_run(case, fmu_dir, tmp_path):
    path, over = CASES[case]
    s = load_scenario(path, overrides={"experiment.stop": STOP, "experiment.algorithm": "jacobi", **over})
    ssp = export_ssp(s, tmp_path / f"{case}.ssp")
    # the export keeps the recorded signals (and the algorithm)
    back = import_ssp(ssp)
    assert [p.name for p in back.record] == [p.name for p in s.record] and back.experiment.algorithm == "jacobi"
    ours = simulate(s)
    lib = libcosim_run(ssp, s, STOP)
    assert len(lib) == len(s.record) >= 3
    for name, got in lib.items():
        ref = ours[name][: len(got)]
        assert len(got) >= STOP / s.experiment.step - 1
        scale = np.abs(ref).max()
        assert scale > 0, name
        np.testing.assert_allclose(got, ref, rtol=0, atol=RTOL * scale, err_msg=name)


def test_the_compared_case_sees_the_valve_dead_time(fmu_dir):
    """Without the 2.9 ms dead time (the old libcosim behaviour) hump_nominal differs by far more than RTOL."""
    text = open("scenarios/hump_nominal.yaml").read()
    nominal = parse_scenario_text(text.replace("stop: 8", f"stop: {STOP}").replace("gauss-seidel", "jacobi"))
    no_delay = parse_scenario_text(text.replace("stop: 8", f"stop: {STOP}").replace("gauss-seidel", "jacobi").replace(
        "parameters: {valve: nominal}", "parameters: {valve: custom, valve_order: 2, tau: 0.0042, zeta: 0.6267, t_d: 0.0}"))
    a, b = simulate(nominal), simulate(no_delay)
    for sig in ("damper.F", "damper.f"):
        assert np.abs(a[sig] - b[sig]).max() > 1000 * RTOL * np.abs(a[sig]).max(), sig

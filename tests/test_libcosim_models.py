"""Every damper model and the controller in libcosim (our SSP export) against our Jacobi master (issue 11, item 2).

libcosim passes communication steps that differ from 1 ms by rounding (~1e-16 s); our FMUs
must take them as the same step. Both hosts run the same FMUs with the same Jacobi
coupling, so the recorded signals must agree to rounding: 1e-6 relative to each signal's
peak leaves room for the ~1e-16 relative step jitter amplified by 2000 steps of a stable
loop, and is 1000 times below what the 2.9 ms valve dead time changes (checked below).
"""
import numpy as np
import pytest

from cosim.engine.master import simulate
from cosim.engine.scenario import load_scenario, parse_scenario_text
from cosim.engine.ssp import export_ssp, import_ssp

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



def _replay(tmp_path, rec, u_valve, params: dict, name: str):
    """The calibrated damper FMU written from ``params``, replayed on the Rig (csv of the record) at the record's
    step, Jacobi, recording the force and the setting."""
    from cosim.workflows.diagnose import write_calibrated_fmu

    csv = tmp_path / "replay.csv"
    if not csv.exists():
        np.savetxt(csv, np.column_stack([rec.t, rec.q, rec.v, u_valve]), delimiter=",",
                   header="time,displacement,velocity,voltage", comments="", fmt="%.17g")
    (tmp_path / name).mkdir()
    fmu = write_calibrated_fmu(params, tmp_path / name)
    text = f"""
components:
  rig: {{fmu: Rig, parameters: {{mode: csv, csv_file: "{csv}"}}}}
  damper: {{fmu: "{fmu}"}}
connections: [rig.q -> damper.q, rig.v -> damper.v, rig.u -> damper.u]
experiment: {{start: 0.0, stop: 1.5, step: {rec.h!r}, algorithm: jacobi}}
record: {{variables: [damper.F, damper.f]}}
"""
    return parse_scenario_text(text, name=f"{name}.yaml")


def _assert_libcosim_matches(tmp_path, s):
    """libcosim from our SSP export against our master: every recorded signal within RTOL of its peak."""
    ours = simulate(s)
    lib = libcosim_run(export_ssp(s, tmp_path / "calibrated.ssp"), s, 1.5)
    for name, got in lib.items():
        ref = ours[name][: len(got)]
        np.testing.assert_allclose(got, ref, rtol=0, atol=RTOL * np.abs(ref).max(), err_msg=name)
    return ours

def test_libcosim_runs_the_calibrated_damper_with_every_new_term(fmu_dir, tmp_path):
    """The FMU ``cosim diagnose`` sends out (our damper with fitted start values: voltage-indexed tables, Bouc-Wen
    loop with its exponent, friction, gas spring with gas temperature, fluid inertia, a second-order valve with a
    dead time) replayed on the Rig in libcosim from our SSP export: the force matches our Jacobi run to RTOL of its
    peak, and switching the Bouc-Wen exponent off (Dahl) changes it by far more, so a host that dropped the new
    parameter would fail."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from rigphysics import Spec, generate

    from cosim.workflows.baseline import FitResult, Model
    from cosim.workflows.diagnose import fmu_parameters, prepare

    tr = generate(Spec(damper="table", effects=(), excitation="steps", fs=1000.0, noise=0.01, seed=31, duration=2.0),
                  tmp_path / "rec")
    prep = prepare(tr.path)
    model = Model(prep.rec, prep.u_lo, prep.u_hi, mid=True)
    effects = ("gas_spring", "coulomb_friction", "bouc_wen", "fluid_inertia", "valve_second_order", "valve_dead_time")
    nl = {"tau": 0.006, "L_g": 0.5, "tau_g": 0.03, "v_s": 0.004, "rho_h": 900.0, "n_h": 2.5, "zeta": 0.5,
          "t_d": 0.0042}
    p, F, f, names = model.solve_linear(effects, nl)
    lin = {nm: float(x) for nm, x in zip(names, p) if not nm.startswith(("soft_", "hard_", "mid_"))}
    lin["F_h"] = max(lin["F_h"], 200.0)
    fit = FitResult(effects, nl, lin, F, f, p, 0.0, 0.0, [], len(p), True, True)
    params = fmu_parameters(prep, model, fit)
    ours = _assert_libcosim_matches(tmp_path, _replay(tmp_path, prep.rec, model.u_valve, params, "calibrated"))
    dahl = simulate(_replay(tmp_path, prep.rec, model.u_valve, {**params, "n_h": 0.0}, "dahl"))
    assert np.abs(dahl["damper.F"] - ours["damper.F"]).max() > 1000 * RTOL * np.abs(ours["damper.F"]).max()


def test_libcosim_runs_the_calibrated_damper_with_the_substepped_compliance(fmu_dir, tmp_path):
    """The calibrated damper with a series compliance (time constant from its own polished tables' slope, 4 sub-steps
    per 1 ms step with velocity and setting interpolated from the previous step) and a thermal fade, replayed
    on the Rig in libcosim from our SSP export: the force matches our Jacobi run to RTOL of its peak; one
    sub-step per step (``oil_substep`` = 1 s) changes it by far more, so the sub-steps are what both hosts ran."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from rigphysics import Spec, generate

    from cosim.workflows.baseline import Model
    from cosim.workflows.diagnose import fmu_parameters, prepare
    from models.effects import oil_substeps

    tr = generate(Spec(damper="table", effects=("oil_compressibility",), excitation="random", fs=1000.0,
                       noise=0.01, seed=16, duration=2.0), tmp_path / "rec")
    prep = prepare(tr.path)
    rec = prep.rec
    assert oil_substeps(rec.h) == 4
    model = Model(rec, prep.u_lo, prep.u_hi)
    effects = ("oil_compliance", "thermal_fade")
    nl = {"tau": 0.0055, "k_oil": 3e6, "k_fade": 2e-5, "tau_th": 5.0}
    fit = model.fit(effects, nl, free=())  # the polished tables (least squares through their slope)
    params = fmu_parameters(prep, model, fit)
    ours = _assert_libcosim_matches(tmp_path, _replay(tmp_path, rec, model.u_valve, params, "calibrated"))
    one = simulate(_replay(tmp_path, rec, model.u_valve, {**params, "oil_substep": 1.0}, "one_substep"))
    assert np.abs(one["damper.F"] - ours["damper.F"]).max() > 1000 * RTOL * np.abs(ours["damper.F"]).max()


def test_libcosim_runs_the_calibrated_five_table_damper(fmu_dir, tmp_path):
    """The calibrated damper with the five-table family (mid_curve = 2: F_q1, F_mid, F_q3 beside soft and hard),
    fitted to a knee damper at continuous voltage levels, replayed on the Rig in libcosim from our SSP export: the
    force matches our Jacobi run to RTOL of its peak; our run equals the fitting model (one step late, as
    Jacobi delivers the rig's outputs); and the same FMU told to use
    three tables (mid_curve = 1) gives another force by far more, so a host that dropped F_q1/F_q3 would fail."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from rigphysics import Spec, generate

    from cosim.workflows.baseline import FitResult, Model
    from cosim.workflows.diagnose import fmu_parameters, prepare

    tr = generate(Spec(damper="geometric", effects=(), excitation="random", fs=1000.0, noise=0.01, seed=61,
                       duration=2.0), tmp_path / "rec")
    prep = prepare(tr.path)
    model = Model(prep.rec, prep.u_lo, prep.u_hi, mid=3)
    nl = {"tau": 0.006}
    p, F, f, names = model.solve_linear((), nl)
    lin = {nm: float(x) for nm, x in zip(names, p) if not nm.startswith(("soft_", "hard_", "mid_", "q1_", "q3_"))}
    fit = FitResult((), nl, lin, F, f, p, 0.0, 0.0, [], len(p), True, 3)
    params = fmu_parameters(prep, model, fit)
    assert params["mid_curve"] == 2 and "F_q1" in params and "F_q3" in params
    ours = _assert_libcosim_matches(tmp_path, _replay(tmp_path, prep.rec, model.u_valve, params, "five"))
    n = len(ours["damper.F"])  # Jacobi: the damper sees the rig's outputs one step late
    np.testing.assert_allclose(ours["damper.F"][1:], F[:n - 1], rtol=0, atol=1e-6 * np.abs(F).max())
    three = simulate(_replay(tmp_path, prep.rec, model.u_valve, {**params, "mid_curve": 1}, "three"))
    assert np.abs(three["damper.F"] - ours["damper.F"]).max() > 1000 * RTOL * np.abs(ours["damper.F"]).max()


def test_libcosim_runs_the_calibrated_damper_with_a_strong_fade(fmu_dir, tmp_path):
    """The calibrated damper with a strong thermal fade (cooling time 0.5 s, so the oil's fade reaches its
    level within the 1.5 s replay), replayed on the Rig in libcosim from our SSP export: the force matches our
    Jacobi run to RTOL of its peak; the fade takes more than a quarter off the force's RMS over the last 0.5 s
    against the same FMU with ``k_fade`` = 0, so the compared run is one where the heat state drives the
    force (a host that lost the state, or the power it integrates, would fail by far more than RTOL)."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from rigphysics import Spec, generate

    from cosim.workflows.baseline import FitResult, Model
    from cosim.workflows.diagnose import fmu_parameters, prepare

    tr = generate(Spec(damper="table", effects=(), excitation="random", fs=1000.0, noise=0.01, seed=16,
                       duration=2.0), tmp_path / "rec")
    prep = prepare(tr.path)
    model = Model(prep.rec, prep.u_lo, prep.u_hi)
    nl = {"tau": 0.0055, "k_fade": 8e-3, "tau_th": 0.5}
    p, F, f, names = model.solve_linear(("thermal_fade",), nl)
    lin = {nm: float(x) for nm, x in zip(names, p) if not nm.startswith(("soft_", "hard_", "mid_"))}
    fit = FitResult(("thermal_fade",), nl, lin, F, f, p, 0.0, 0.0, [], len(p), True, model.mid)
    params = fmu_parameters(prep, model, fit)
    assert params["k_fade"] == pytest.approx(8e-3) and params["tau_th"] == pytest.approx(0.5)
    ours = _assert_libcosim_matches(tmp_path, _replay(tmp_path, prep.rec, model.u_valve, params, "fade"))
    cold = simulate(_replay(tmp_path, prep.rec, model.u_valve, {**params, "k_fade": 0.0}, "cold"))
    last = slice(-500, None)
    rms = lambda x: float(np.sqrt(np.mean(np.asarray(x)[last] ** 2)))  # noqa: E731
    assert rms(ours["damper.F"]) < 0.75 * rms(cold["damper.F"]), (rms(ours["damper.F"]), rms(cold["damper.F"]))

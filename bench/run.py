"""Benchmark: the 60 s stochastic-road scenario against the bare FMI floor, per-FMU doStep costs.

Usage: ``python bench/run.py [--out bench/results.json]`` (``make bench``).

Measured in one process, one run:

* ``scenario``: wall time of ``scenarios/stochastic_first_order.yaml`` (road, vehicle,
  controller, damper; 60 000 macro steps of 1 ms), total and stepping loop only, and
  the real-time factor ``60 s / wall``;
* ``floor``: a bare loop making the *same* raw FMI calls (same number of
  set/doStep/get calls with the same array sizes, in the same order) on trivial
  pythonfmu FMUs that do nothing: the cost of this architecture (ctypes -> C++ ->
  Python) without physics or master logic;
* ``ratio_loop_to_floor``: our stepping loop over the floor (target <= 2);
* ``do_step_us``: each of our FMUs' mean ``fmi2DoStep`` cost, timed on its own with the
  inputs held at typical values;
* ``faithful`` (and ``ecu``): the whole ``cosim run`` command (a fresh process: imports,
  FMU loading, 60 s of simulation, CSV, summary and plots) for the study's loop at 0.1 ms
  (``scenarios/stochastic_nominal.yaml``: vehicle, damper, controller every 0.1 ms, road
  every 1 ms) and for the ECU case (``scenarios/ecu_stochastic_nominal.yaml``: controller
  every 1 ms), each against a floor of the same multi-rate call pattern on trivial FMUs,
  with the machine's load average at the time (the machine is shared).

``scenario`` keeps measuring the single-rate 1 ms loop (``stochastic_first_order.yaml``
with ``experiment.step = 1 ms``, no multiples, the controller tuned for 1 ms), so it
stays comparable with earlier results. ``--parts`` selects what to run; results are
merged into an existing ``--out`` file (other keys are kept).
"""
from __future__ import annotations

import argparse
import ctypes
import json
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "fmus"))
sys.path.insert(0, str(ROOT / "bench"))
# The real pythonfmu first: a loaded FMU puts its embedded copy (no binaries) on sys.path.
from pythonfmu import FmuBuilder  # noqa: E402,F401


def build_trivial(dest: Path) -> Path:
    import build as fmu_build

    return fmu_build.build_script(ROOT / "bench" / "trivial_slave.py", "Trivial", dest)


def floor_loop(fmu_path: Path, shapes: list[tuple[int, int]], n_steps: int, h: float) -> float:
    """Seconds for ``n_steps`` of raw set/doStep/get on trivial instances with the given (n_in, n_out)."""
    from cosim.fmu import LogSink, instantiate, read_fmu

    info = read_fmu(fmu_path)
    sink = LogSink.shared()
    insts = []
    for i, (n_in, n_out) in enumerate(shapes):
        f = instantiate(info, f"floor{i}", sink)
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.exitInitializationMode()
        fn = f._functions
        in_vrs = (ctypes.c_uint * max(1, n_in))(*range(n_in))
        out_vrs = (ctypes.c_uint * max(1, n_out))(*range(4, 4 + n_out))
        insts.append((f.component, fn["fmi2SetReal"], fn["fmi2DoStep"], fn["fmi2GetReal"], in_vrs, n_in,
                      (ctypes.c_double * max(1, n_in))(), out_vrs, n_out, (ctypes.c_double * max(1, n_out))()))
    t0 = time.perf_counter()
    for k in range(n_steps):
        t = k * h
        for c, sr, ds, gr, iv, ni, ib, ov, no, ob in insts:
            if ni:
                sr(c, iv, ni, ib)
            ds(c, t, h, 1)
            if no:
                gr(c, ov, no, ob)
    wall = time.perf_counter() - t0
    return wall


def do_step_costs(scenario, n: int = 20000) -> dict:
    """Mean fmi2DoStep time [us] of each component, alone, inputs held at their initial values."""
    from cosim.master import Master

    m = Master(scenario)
    m._instantiate()
    m._initialise()
    out = {}
    h = scenario.experiment.step
    for name, fmu in m.fmus.items():
        ds, c = fmu._functions["fmi2DoStep"], fmu.component
        t0 = time.perf_counter()
        for k in range(n):
            ds(c, k * h, h, 1)
        out[name] = 1e6 * (time.perf_counter() - t0) / n
    for fmu in m.fmus.values():
        fmu.fmi2FreeInstance(fmu.component)
    return out


def _warm_worker(base: str) -> None:
    from cosim.master import simulate
    from cosim.scenario import load_scenario

    simulate(load_scenario(base, overrides={"experiment.stop": 0.1}))


def sweep_bench(n_cases: int = 16, stop: float = 10.0, workers: int = 2, repeats: int = 3) -> dict:
    """16 cases of 10 s: serial in this process vs an embedded LocalCluster, both warm.

    Warm means imports done and FMUs extracted once in each process that runs cases
    (per worker, not per case). Serial and cluster runs alternate ``repeats`` times;
    the speed-up is the median over the pairs (this shared machine's timing varies by
    tens of percent between runs, so every pair is reported too).
    """
    import statistics
    import tempfile

    from cosim.sweep import Sweep, get_client, run_sweep

    base = ROOT / "scenarios" / "stochastic_first_order.yaml"
    cases = [{"controller.scale": round(0.6 + 0.05 * i, 3), "controller.tuning_step": 0.001} for i in range(n_cases)]
    sw = Sweep("bench", ROOT / "bench", base, {"stop": stop, "step": 0.001, "step_multiples": {}}, cases)
    _warm_worker(str(base))
    client = get_client(n_workers=workers)
    pairs = []
    try:
        client.run(_warm_worker, str(base))
        for _ in range(repeats):
            with tempfile.TemporaryDirectory() as d:
                serial = run_sweep(sw, Path(d) / "serial", serial=True, progress=False)
                par = run_sweep(sw, Path(d) / "cluster", client=client, progress=False)
            pairs.append((serial, par))
    finally:
        cluster = client.cluster
        client.close()
        cluster.close()
    speedups = [s.wall_s / p.wall_s for s, p in pairs]
    k = speedups.index(statistics.median(speedups))
    serial, par = pairs[k]
    sim_serial = sum(r.get("sim_wall_s", 0.0) for r in serial.rows)
    sim_par = sum(r.get("sim_wall_s", 0.0) for r in par.rows)
    return {
        "cases": n_cases, "case_stop_s": stop, "workers": workers, "repeats": repeats,
        "speedups_all": speedups, "speedup": speedups[k],
        "serial_wall_s": serial.wall_s, "cluster_wall_s": par.wall_s,
        "serial_overhead_per_case_s": (serial.wall_s - sim_serial) / n_cases,
        "cluster_overhead_per_case_s": (par.wall_s * workers - sim_par) / n_cases,
        "mean_case_run_serial_s": sim_serial / n_cases, "mean_case_run_cluster_s": sim_par / n_cases,
        "all_ok": all(r["status"] == "ok" for s, p in pairs for r in s.rows + p.rows),
        "targets": {"speedup_min": 1.8},
    }


def diagnose_bench() -> dict:
    """Discrepancy workflow with the full catalogue: 20 s of 1 kHz synthetic data (two hidden effects)
    and the real Dyke MR-damper record (24.6 s, resampled to 1 kHz), 2 worker processes."""
    import tempfile

    from cosim.diagnose import diagnose
    from cosim.synthetic import make_dataset

    out = {}
    with tempfile.TemporaryDirectory() as d:
        s = make_dataset(Path(d) / "syn.csv", ("gas_spring", "hysteresis"), seed=12, duration=20.0)
        t0 = time.perf_counter()
        rep = diagnose(s.path, Path(d) / "syn", progress=lambda m: None)
        out["synthetic_20s"] = {"wall_s": time.perf_counter() - t0, "effects_added": rep["effects_added"],
                                "baseline_nrmse": rep["baseline"]["nrmse"], "final_nrmse": rep["final"]["nrmse"]}
        import os

        shared = Path(os.environ.get("COSIM_SHARED", ROOT.parent / "shared"))
        card = shared / "data" / "dyke-mr-damper" / "dataset.yaml"
        if card.is_file():
            t0 = time.perf_counter()
            rep = diagnose(card, Path(d) / "real", progress=lambda m: None)
            out["dyke_mr_damper"] = {"wall_s": time.perf_counter() - t0, "effects_added": rep["effects_added"],
                                     "baseline_nrmse": rep["baseline"]["nrmse"], "final_nrmse": rep["final"]["nrmse"],
                                     "unexplained": rep["unexplained"]}
    out["targets"] = {"wall_s_max": 120.0}
    return out


#: the single-rate 1 ms loop, as measured before the study scenarios moved to 0.1 ms
ONE_MS = {"experiment.step": 0.001, "experiment.step_multiples": {}, "controller.tuning_step": 0.001}


def whole_command(scenario: str, trivial: Path) -> dict:
    """Wall time of ``cosim run <scenario>`` in a fresh process, and the floor of its call pattern."""
    import os
    import subprocess
    import tempfile

    from cosim.master import Master
    from cosim.scenario import load_scenario

    sc = load_scenario(ROOT / scenario)
    e = sc.experiment
    m = Master(sc)
    m._instantiate()
    m._initialise()
    m._bind()
    mult = {it.name: int(e.step_multiples.get(it.name, 1)) for it in m.insts}
    shapes = {it.name: (it.n_in, it.n_out) for it in m.insts}
    for fmu in m.fmus.values():
        fmu.fmi2FreeInstance(fmu.component)
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        p = subprocess.run([str(ROOT / ".venv" / "bin" / "cosim"), "run", str(ROOT / scenario), "--out", d, "--quiet"],
                           capture_output=True, text=True)
        wall = time.perf_counter() - t0
        summ = json.loads((Path(d) / "summary.json").read_text()) if p.returncode in (0, 1) else {}
    load1 = os.getloadavg()
    floor = 0.0
    for k in sorted(set(mult.values())):
        group = [shapes[n] for n in mult if mult[n] == k]
        floor += floor_loop(trivial, group, e.n_steps // k, e.step * k)
    sim = e.stop - e.start
    loop = summ.get("metadata", summ).get("wall_time_s") if summ else None
    return {"file": scenario, "exit_code": p.returncode, "base_step_s": e.step, "step_multiples": mult,
            "simulated_s": sim, "wall_command_s": wall, "real_time_factor_command": sim / wall,
            "wall_master_s": loop, "floor_s": floor, "ratio_command_to_floor": wall / floor,
            "ratio_master_to_floor": (loop / floor) if loop else None,
            "load_average_before_after": [round(load0[0], 2), round(load1[0], 2)],
            "targets": {"wall_command_s_max": 12.0} if "ecu" not in scenario else {}}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="cosim benchmark")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results.json"))
    ap.add_argument("--parts", default="scenario,faithful,sweep,diagnose",
                    help="comma-separated: scenario (1 ms loop, floor, doStep costs), faithful (0.1 ms and ECU "
                         "whole commands), sweep, diagnose")
    a = ap.parse_args(argv)
    parts = set(a.parts.split(","))
    from cosim.master import Master, simulate
    from cosim.scenario import load_scenario

    out_path = Path(a.out)
    res = json.loads(out_path.read_text()) if out_path.is_file() else {}
    res["machine"] = {"python": platform.python_version(), "cpu_count": __import__("os").cpu_count(),
                      "platform": platform.platform()}
    trivial = build_trivial(ROOT / "build" / "bench")
    if "faithful" in parts:
        res["faithful"] = whole_command("scenarios/stochastic_nominal.yaml", trivial)
        res["ecu"] = whole_command("scenarios/ecu_stochastic_nominal.yaml", trivial)
    if "sweep" in parts:
        res["sweep"] = sweep_bench()
    if "diagnose" in parts:
        res["diagnose"] = diagnose_bench()
    if "scenario" in parts:
        res.update(scenario_bench(trivial))
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(json.dumps(res, indent=2))
    print(json.dumps(res, indent=2))
    sys.stdout.flush()
    import os

    os._exit(0)  # see cosim.cli.main: no interpreter finalisation with pythonfmu binaries loaded


def scenario_bench(trivial: Path) -> dict:
    """The single-rate 1 ms loop against its floor, and the per-FMU doStep costs."""
    from cosim.master import Master, simulate
    from cosim.scenario import load_scenario

    sc = load_scenario(ROOT / "scenarios" / "stochastic_first_order.yaml", overrides=ONE_MS)
    e = sc.experiment
    simulate(sc)  # warm-up: FMU extraction, imports inside the FMUs
    t0 = time.perf_counter()
    m = Master(sc)
    result = m.run()
    total = time.perf_counter() - t0
    # stepping loop only: total minus instantiation/initialisation, measured separately
    t1 = time.perf_counter()
    m2 = Master(sc)
    m2._instantiate()
    m2._initialise()
    setup = time.perf_counter() - t1
    for fmu in m2.fmus.values():
        fmu.fmi2FreeInstance(fmu.component)
    loop = total - setup
    shapes = [(it.n_in, it.n_out) for it in m.insts]
    floor = floor_loop(trivial, shapes, e.n_steps, e.step)
    costs = do_step_costs(sc)
    sim_time = e.stop - e.start
    import os

    return {
        "scenario": {"file": "scenarios/stochastic_first_order.yaml", "overrides": ONE_MS, "steps": e.n_steps,
                     "step_s": e.step, "load_average": round(os.getloadavg()[0], 2),
                     "wall_total_s": total, "wall_setup_s": setup, "wall_loop_s": loop,
                     "real_time_factor": sim_time / total, "real_time_factor_loop": sim_time / loop,
                     "components": list(e.order), "calls_per_step": {it.name: [it.n_in, it.n_out] for it in m.insts},
                     "recorded": len(result.data)},
        "floor": {"wall_s": floor, "shapes_in_out": shapes, "per_step_us": 1e6 * floor / e.n_steps},
        "ratio_loop_to_floor": loop / floor,
        "ratio_total_to_floor": total / floor,
        "do_step_us": costs,
        "targets": {"real_time_factor_min": 20.0, "ratio_loop_to_floor_max": 2.0},
    }


if __name__ == "__main__":
    main()

"""Benchmark: the 60 s stochastic-road scenario against the bare FMI floor, per-FMU doStep costs.

Usage: ``python bench/run.py [--only SECTIONS | --all] [--out FILE]``. Without ``--only`` or ``--all`` only the
quick ``whole_process`` section runs (``make bench``, a few minutes); ``--all`` runs every section (hours:
``make bench-full``). ``--out`` defaults to ``results/bench.json``; the tracked ``bench/results.json`` is
written only when named (``make bench-full OUT=bench/results.json``).

Measured in one process, one run:

* ``scenario``: wall time of ``scenarios/stochastic_first_order.yaml`` (road, vehicle,
  controller, damper; 60 000 macro steps of 1 ms: the file's 0.1 ms study setup run
  single-rate at ``experiment.step = 1 ms``, no multiples, the controller tuned for
  1 ms, :data:`ONE_MS`, so it stays comparable with earlier results), total and
  stepping loop only, and the real-time factor ``60 s / wall``;
* ``floor``: a bare loop making the *same* raw FMI calls (same number of
  set/doStep/get calls with the same array sizes, in the same order) on trivial
  pythonfmu FMUs that do nothing: the cost of this architecture (ctypes -> C++ ->
  Python) without physics or master logic;
* ``ratio_loop_to_floor``: our stepping loop over the floor (target <= 2);
* ``models``: the same loop with the FMUs' slave objects called in plain Python (no FMI, see
  :func:`plain_slaves_loop`) minus the same calls on trivial slaves: the models' own Python cost;
  ``floor + models`` is the least any run of these pythonfmu FMUs can take (the ``faithful`` and
  ``ecu`` results carry the same figures);
* ``do_step_us``: each of our FMUs' mean ``fmi2DoStep`` cost, timed on its own with the
  inputs held at typical values;
* ``whole_process``: the whole command ``cosim run scenarios/stochastic_first_order.yaml
  -q`` (with the :data:`ONE_MS` overrides) as a fresh process (start-up, imports, validation, run, metrics, writing),
  ``repeats`` times alternating with the floor loop, each a fresh process too; the
  figures are the medians, the ratio ``whole / floor`` is taken per pair (the machine
  is shared, so load average and every pair are recorded);
* ``faithful`` (results ``faithful`` and ``ecu``): the whole ``cosim run`` command (a
  fresh process: imports, FMU loading, 60 s of simulation, CSV, summary and plots) for
  the study's loop at 0.1 ms (``scenarios/stochastic_nominal.yaml``: vehicle, damper,
  controller every 0.1 ms, road every 1 ms) and for the ECU case
  (``scenarios/ecu_stochastic_nominal.yaml``: controller every 1 ms), each against a
  floor of the same multi-rate call pattern on trivial FMUs, with the machine's load
  average at the time (the machine is shared).

* ``controllers``: the Controller FMU's ``fmi2DoStep`` per mode (``models.controllers.MODES``),
  each call timed on its own (``perf_counter_ns``) while the FMU is driven by the inputs
  (``v``, ``F``, ``v_s``) recorded from a closed-loop hump run of that mode at 1 ms (the
  1 kHz HIL rate, nominal valve, Ziegler-Nichols tuned for 1 ms): p50, p99, max [us]
  against the target p99 <= 50 us (5 % of a 1 kHz HIL budget).

``--only whole_process`` (comma-separated sections: scenario, whole_process, faithful,
sweep, diagnose, teardown, controllers) runs a subset (default: whole_process; ``--all``: every section); the
results are merged into the existing JSON file (keys of sections not run are kept).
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


#: the single-rate 1 ms loop, as measured before the study scenarios moved to 0.1 ms
ONE_MS = {"experiment.step": 0.001, "experiment.step_multiples": {}, "controller.tuning_step": 0.001}


def build_trivial(dest: Path) -> Path:
    import build as fmu_build

    return fmu_build.build_script(ROOT / "bench" / "trivial_slave.py", "Trivial", dest)


def floor_loop(fmu_path: Path, shapes: list[tuple[int, int]], n_steps: int, h: float) -> float:
    """Seconds for ``n_steps`` of raw set/doStep/get on trivial instances with the given (n_in, n_out)."""
    from cosim.engine.fmu import LogSink, instantiate, raw_functions, read_fmu

    info = read_fmu(fmu_path)
    sink = LogSink.shared()
    insts = []
    for i, (n_in, n_out) in enumerate(shapes):
        f = instantiate(info, f"floor{i}", sink)
        f.setupExperiment(startTime=0.0)
        f.enterInitializationMode()
        f.exitInitializationMode()
        fn = raw_functions(f)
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


def trivial_twin(insts, n_recorded: int, trivial: Path, stop: float, step: float) -> str:
    """Scenario text of the same call pattern on trivial FMUs: per component the same numbers of inputs set
    and outputs read each step (each input fed by an output of another component), the same number of
    recorded values. Run through our master, it gives the master's own cost over the floor loop."""
    names = [it.name for it in insts]
    comps, conns = [], []
    for i, it in enumerate(insts):
        pars = ", ".join(f"u{j}: 0" for j in range(it.n_in, 4))
        comps.append(f"  {it.name}: {{fmu: {str(trivial)!r}, parameters: {{{pars}}}}}")
        srcs = [n for k, n in enumerate(names) if k != i and insts[k].n_out]
        conns += [f"  - {srcs[j % len(srcs)]}.y0 -> {it.name}.u{j}" for j in range(it.n_in)]
    outs = [f"{it.name}.y{j}" for it in insts for j in range(it.n_out)]
    rec = ", ".join(outs[:n_recorded])
    return "\n".join(["name: trivial_twin", "components:", *comps, "connections:", *conns,
                      f"experiment: {{start: 0.0, stop: {stop!r}, step: {step!r}, algorithm: gauss-seidel}}",
                      f"record: {{variables: [{rec}]}}", ""])


def do_step_costs(scenario, n: int = 20000) -> dict:
    """Mean fmi2DoStep time [us] of each component, alone, inputs held at their initial values."""
    from cosim.engine.fmu import raw_functions
    from cosim.engine.master import Master

    m = Master(scenario)
    m._instantiate()
    m._initialise()
    out = {}
    h = scenario.experiment.step
    for name, fmu in m.fmus.items():
        ds, c = raw_functions(fmu)["fmi2DoStep"], fmu.component
        t0 = time.perf_counter()
        for k in range(n):
            ds(c, k * h, h, 1)
        out[name] = 1e6 * (time.perf_counter() - t0) / n
    for fmu in m.fmus.values():
        fmu.fmi2FreeInstance(fmu.component)
    return out


def controllers_bench(stop: float = 8.0, repeats: int = 3) -> dict:
    """Per mode: p50/p99/max of the Controller FMU's fmi2DoStep [us] on recorded closed-loop inputs."""
    import numpy as np

    from cosim.engine.fmu import raw_functions
    from cosim.engine.master import Master, simulate
    from cosim.workflows.report_controllers import scenario_doc
    from cosim.engine.scenario import load_scenario
    from models.controllers import MODES

    out = {"target_p99_us_max": 50.0, "steps_per_mode": None, "repeats": repeats, "step_s": 0.001,
           "inputs": "recorded from the mode's own closed-loop hump run (8 s: both humps), nominal valve, 1 ms",
           "modes": {}}
    for mode in MODES:
        doc = scenario_doc("hump", "nominal", mode, stop, {"tuning": "ziegler_nichols", "tuning_step": 0.001},
                           step=0.001, record_interval=0.001)
        doc["record"]["variables"] = ["vehicle.v", "damper.F", "vehicle.v_s"]
        sc = load_scenario(doc)
        rec = simulate(sc)
        v, F, vs = (np.asarray(rec[k], float) for k in ("vehicle.v", "damper.F", "vehicle.v_s"))
        m = Master(sc)
        m._instantiate()
        m._initialise()
        fmu = m.fmus["controller"]
        info = sc.components["controller"].info
        vrs = (ctypes.c_uint * 3)(*[info.variables[n].vr for n in ("v", "F", "v_s")])
        vals = (ctypes.c_double * 3)()
        fn = raw_functions(fmu)
        sr, ds, c = fn["fmi2SetReal"], fn["fmi2DoStep"], fmu.component
        times = []
        h = 0.001
        n = len(v) - 1
        for rep in range(repeats):
            for k in range(n):
                vals[0], vals[1], vals[2] = v[k + 1], F[k], vs[k + 1]
                sr(c, vrs, 3, vals)
                t0 = time.perf_counter_ns()
                st = ds(c, (rep * n + k) * h, h, 1)
                times.append(time.perf_counter_ns() - t0)
                if st != 0:
                    raise RuntimeError(f"controllers bench: mode {mode}: fmi2DoStep returned {st}")
        for f in m.fmus.values():
            f.fmi2FreeInstance(f.component)
        us = np.array(times) / 1000.0
        out["steps_per_mode"] = n * repeats
        out["modes"][mode] = {"p50_us": round(float(np.percentile(us, 50)), 2),
                              "p99_us": round(float(np.percentile(us, 99)), 2),
                              "max_us": round(float(us.max()), 1),
                              "p99_ok": bool(np.percentile(us, 99) <= 50.0)}
        print(f"controllers: {mode:16s} p50 {out['modes'][mode]['p50_us']:6.1f} us  p99 "
              f"{out['modes'][mode]['p99_us']:6.1f} us", file=sys.stderr)
    out["load_average_1min"] = __import__("os").getloadavg()[0]
    return out


def _warm_worker(base: str) -> None:
    from cosim.engine.master import simulate
    from cosim.engine.scenario import load_scenario

    simulate(load_scenario(base, overrides={**ONE_MS, "experiment.stop": 0.1}))


def sweep_bench(n_cases: int = 16, stop: float = 10.0, workers: int = 2, repeats: int = 3) -> dict:
    """16 cases of 10 s: serial in this process vs an embedded LocalCluster, both warm.

    Warm means imports done and FMUs extracted once in each process that runs cases
    (per worker, not per case). Serial and cluster runs alternate ``repeats`` times;
    the speed-up is the median over the pairs (this shared machine's timing varies by
    tens of percent between runs, so every pair is reported too).
    """
    import statistics
    import tempfile

    from cosim.workflows.sweep import Sweep, get_client, run_sweep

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


def _timed_cli(args: list, cwd=None) -> dict:
    """Run ``cosim ...`` as a whole process; wall time and its peak resident memory.

    The memory comes from GNU time (``%M``) when it is installed: ``getrusage(RUSAGE_CHILDREN)``
    would also count the benchmark's own pages that a forked child holds until its exec."""
    import re
    import resource
    import shutil
    import subprocess

    gnu_time = shutil.which("time") if Path("/usr/bin/time").exists() else None
    cmd = [sys.executable, "-m", "cosim.cli", *map(str, args)]
    if gnu_time:
        cmd = ["/usr/bin/time", "-f", "COSIM_MAXRSS_KB=%M", *cmd]
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True, cwd=cwd)
    wall = time.perf_counter() - t0
    m = re.search(r"COSIM_MAXRSS_KB=(\d+)", p.stderr)
    if m:
        peak_kb, how = int(m.group(1)), "GNU time %M"
    else:
        peak_kb, how = max(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, before), "getrusage (upper bound)"
    return {"wall_s": wall, "exit_code": p.returncode, "peak_rss_gb": peak_kb / 1024 ** 2, "rss_from": how,
            "stderr_tail": p.stderr[-300:] if p.returncode else ""}


def diagnose_bench(score: bool = True, score_from: str | None = None, fresh_from: str | None = None,
                   blind_from: str | None = None, samples_from: tuple[str, ...] = ()) -> dict:
    """Discrepancy workflow (issue 9), each measured as the whole ``cosim diagnose`` command:

    * ``independent_20s``: 20 s at 1 kHz from tests/rigphysics.py (asymmetric table damper,
      hidden Coulomb friction), target < 30 s;
    * ``dyke_mr_damper``: the real record (24.6 s at 3 kHz, decimated to 1 kHz), nrmse target <= 0.12;
    * ``rows_2M``: a 2 000 000-row native CSV (400 s at 5 kHz), peak memory target < 0.6 GB;
    * ``score``: bench/diagnose_score.py, >= 40 independent records (targets there);
    * ``score_fresh``: the same design drawn with other seeds (``--seed-offset``), records the workflow was
      never tuned on, from ``fresh_from``;
    * ``score_blind``: bench/blind/run.py, records of a generator written blind (other physics), from
      ``blind_from``;
    * ``score_samples``: ``bench/diagnose_score.py --quick`` outputs (every fifth record), from
      ``samples_from``: a check of newer code when the full sets were scored on older code (each
      file's ``summary.commit`` says which).
    """
    import os
    import tempfile

    sys.path.insert(0, str(ROOT / "tests"))
    from rigphysics import Spec, generate

    out = {}
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        tr = generate(Spec(damper="table", effects=("coulomb_friction",), seed=5, noise=0.01, fs=1000.0), d / "ind")
        r = _timed_cli(["diagnose", tr.path, "--out", d / "ind_out", "--quiet"])
        rep = json.loads((d / "ind_out" / "report.json").read_text()) if r["exit_code"] == 0 else {}
        out["independent_20s"] = {**r, "effects_added": rep.get("effects_added"),
                                  "final_nrmse": rep.get("final", {}).get("nrmse"), "target_wall_s": 30.0}
        shared = Path(os.environ.get("COSIM_SHARED", ROOT.parent / "shared"))
        card = shared / "data" / "dyke-mr-damper" / "dataset.yaml"
        if card.is_file():
            r = _timed_cli(["diagnose", card, "--out", d / "dyke", "--quiet"])
            rep = json.loads((d / "dyke" / "report.json").read_text()) if r["exit_code"] == 0 else {}
            out["dyke_mr_damper"] = {**r, "effects_added": rep.get("effects_added"),
                                     "baseline_nrmse": rep.get("baseline", {}).get("nrmse"),
                                     "final_nrmse": rep.get("final", {}).get("nrmse"),
                                     "noise_floor_nrmse": rep.get("noise_floor_nrmse"),
                                     "unexplained": rep.get("unexplained"), "target_final_nrmse": 0.12}
        big = generate(Spec(damper="table", effects=("hysteresis",), seed=6, noise=0.01, fs=5000.0, duration=400.0),
                       d / "big")
        rows = sum(1 for _ in open(big.path)) - 1
        r = _timed_cli(["diagnose", big.path, "--out", d / "big_out", "--quiet"])
        out["rows_2M"] = {**r, "rows": rows, "target_peak_rss_gb": 0.6}
    if samples_from:
        out["score_samples"] = [{**json.loads(Path(p).read_text()), "from": str(p)} for p in samples_from]
    for key, path in (("score_fresh", fresh_from), ("score_blind", blind_from)):
        if path:
            out[key] = json.loads(Path(path).read_text())
            out[key]["from"] = str(path)
    if score_from:  # a scored set produced by bench/diagnose_score.py on the same code
        out["score"] = json.loads(Path(score_from).read_text())
        out["score"]["from"] = str(score_from)
    elif score:
        import diagnose_score

        sp = diagnose_score.specs()
        t0 = time.perf_counter()
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(2) as ex:
            rows_ = list(ex.map(diagnose_score.run_one, sp))
        summary = diagnose_score.summarise(rows_)
        summary["wall_time_s"] = time.perf_counter() - t0
        out["score"] = {"summary": summary, "rows": rows_}
    return out


_FLOOR_CHILD = """
import sys, json
sys.path.insert(0, {fmus!r}); sys.path.insert(0, {bench!r})
from pythonfmu import FmuBuilder
import run
import time
c0 = time.process_time()
w = run.floor_loop(__import__('pathlib').Path({fmu!r}), {shapes!r}, {n}, {h})
print(json.dumps([w, time.process_time() - c0]))
from cosim.engine.fmu import leave; leave(0)  # removes the FMU's extraction folder
"""


def whole_process_bench(shapes: list, n_steps: int, h: float, repeats: int = 5) -> dict:
    """Whole ``cosim run`` processes against the floor loop (each in a fresh process), alternating."""
    import os
    import resource
    import statistics
    import subprocess
    import tempfile

    cosim_exe = str(Path(sys.executable).parent / "cosim")
    cmd = [cosim_exe, "run", "scenarios/stochastic_first_order.yaml", "-q"]
    for key, value in ONE_MS.items():
        cmd += ["--set", f"{key}={json.dumps(value)}"]
    trivial = build_trivial(ROOT / "build" / "bench")
    child = _FLOOR_CHILD.format(fmus=str(ROOT / "fmus"), bench=str(ROOT / "bench"), fmu=str(trivial), shapes=shapes,
                                n=n_steps, h=h)
    pairs = []
    load = [os.getloadavg()[0]]
    with tempfile.TemporaryDirectory() as d:
        subprocess.run(cmd + ["--out", d], cwd=ROOT, capture_output=True, check=True)  # warm the disk cache
        for _ in range(repeats):
            r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            subprocess.run(cmd + ["--out", d], cwd=ROOT, capture_output=True, check=True)
            whole = time.perf_counter() - t0
            r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
            p = subprocess.run([sys.executable, "-c", child], cwd=ROOT, capture_output=True, text=True, check=True)
            fw, fc = json.loads(p.stdout.strip().splitlines()[-1])
            pairs.append((whole, fw, (r1.ru_utime + r1.ru_stime) - (r0.ru_utime + r0.ru_stime), fc))
            load.append(os.getloadavg()[0])
    wholes, floors = [p[0] for p in pairs], [p[1] for p in pairs]
    ratios = [p[0] / p[1] for p in pairs]
    cpu_ratios = [p[2] / p[3] for p in pairs]
    sim = n_steps * h
    return {
        "command": " ".join(["cosim"] + cmd[1:]), "repeats": repeats,
        "wall_s_median": statistics.median(wholes), "wall_s_min": min(wholes), "wall_s_all": wholes,
        "real_time_factor_median": sim / statistics.median(wholes), "real_time_factor_best": sim / min(wholes),
        "floor_s_median": statistics.median(floors), "floor_s_all": floors,
        "ratio_whole_to_floor_median": statistics.median(ratios), "ratio_whole_to_floor_all": ratios,
        # CPU seconds (user + sys) of the whole command over those of the floor loop: less sensitive to load
        "cpu_s_whole_all": [p[2] for p in pairs], "cpu_s_floor_all": [p[3] for p in pairs],
        "ratio_whole_to_floor_cpu_median": statistics.median(cpu_ratios),
        "load_average_1min": load,
        "targets": {"real_time_factor_min": 25.0, "wall_s_max": 2.4, "ratio_whole_to_floor_max": 1.8},
    }


def teardown_master_runs(teardown, parallel: int, runs: int = 12) -> dict:
    """``runs`` plain scripts running a whole scenario (all its FMUs in one process) with our master, normal exit."""
    from concurrent.futures import ThreadPoolExecutor

    files = ["hump_nominal.yaml", "stochastic_whitebox_passive.yaml", "brick_first_order.yaml"]
    jobs = [ROOT / "scenarios" / files[i % len(files)] for i in range(runs)]
    with ThreadPoolExecutor(parallel) as ex:
        res = list(ex.map(lambda f: teardown.run_master(f, 1.0), jobs))
    return {"runs": len(res), "parallel": parallel, "stop_s": 1.0, "scenarios": files,
            "clean": sum(r["clean"] for r in res), "exit_codes": sorted({r["rc"] for r in res})}


def teardown_bench(runs_each: int = 10, parallel: int = 4, sweeps: int = 3) -> dict:
    """Exit of our FMUs in plain hosts (issue 11, item 1): stress, valgrind, dask worker logs.

    * ``stress``: ``runs_each`` plain fmpy scripts (tests/hosts/fmpy_plain.py: instantiate,
      1000 steps, terminate, freeInstance, normal interpreter exit) per FMU, ``parallel``
      processes at once; each must exit 0 with no heap corruption message;
    * ``master_scripts``: plain scripts running whole scenarios with our master, several at once;
    * ``valgrind``: one such run of ControllableDamper (1000 steps) under memcheck; invalid
      reads/writes/frees other than the dynamic loader's strncmp false positive;
      ``valgrind_c_host``: the same for the C host of tests/c_host on Controller.fmu;
    * ``dask_sweeps``: ``sweeps`` runs of ``cosim sweep`` (8 cases of 1 s, 2 worker processes),
      corruption messages in the output their workers share.
    """
    sys.path.insert(0, str(ROOT / "tests" / "hosts"))
    import tempfile

    import teardown

    names = ["Road", "QuarterTruck", "ControllableDamper", "PassiveDamper", "Controller", "WhiteboxDamper", "Rig"]
    t0 = time.perf_counter()
    runs = teardown.stress([ROOT / "build" / "fmus" / f"{n}.fmu" for n in names], runs_each, parallel)
    per_fmu = {n: {"runs": sum(r["fmu"] == n for r in runs), "clean": sum(r["fmu"] == n and r["clean"] for r in runs),
                   "exit_codes": sorted({r["rc"] for r in runs if r["fmu"] == n})} for n in names}
    stress = {"runs": len(runs), "parallel": parallel, "steps": 1000, "clean": sum(r["clean"] for r in runs),
              "wall_s": time.perf_counter() - t0, "per_fmu": per_fmu,
              "failures": [r["output"][-300:] for r in runs if not r["clean"]][:5]}
    vg = teardown.valgrind_run(ROOT / "build" / "fmus" / "ControllableDamper.fmu", 1000)
    with tempfile.TemporaryDirectory() as d:
        vg_c = teardown.valgrind_c_host(ROOT / "build" / "fmus", Path(d), 1000)
    dask_runs = []
    for _ in range(sweeps):
        with tempfile.TemporaryDirectory() as d:
            r = teardown.dask_sweep(Path(d), n_cases=8, stop=1.0, workers=2)
        dask_runs.append({k: r[k] for k in ("rc", "cases", "workers", "wall_s", "corruption_messages", "table")})
    masters = teardown_master_runs(teardown, parallel)
    return {"stress": stress, "master_scripts": masters, "valgrind": vg, "valgrind_c_host": vg_c, "dask_sweeps": dask_runs,
            "targets": {"stress_clean": "all", "valgrind_invalid_access_errors": 0, "dask_corruption_messages": 0}}


def whole_command(scenario: str, trivial: Path) -> dict:
    """Wall time of ``cosim run <scenario>`` in a fresh process, and the floor of its call pattern."""
    import os
    import subprocess
    import tempfile

    from cosim.engine.master import Master
    from cosim.engine.scenario import load_scenario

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
    cosim_exe = str(Path(sys.executable).parent / "cosim")
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        p = subprocess.run([cosim_exe, "run", str(ROOT / scenario), "--out", d, "--quiet"],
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
    plain = plain_slaves_loop(sc)
    plain_trivial = plain_slaves_loop(sc, trivial=True)
    models_s = plain - plain_trivial
    return {"file": scenario, "exit_code": p.returncode, "base_step_s": e.step, "step_multiples": mult,
            "simulated_s": sim, "wall_command_s": wall, "real_time_factor_command": sim / wall,
            "wall_master_s": loop, "floor_s": floor, "ratio_command_to_floor": wall / floor,
            "ratio_master_to_floor": (loop / floor) if loop else None,
            "load_average_before_after": [round(load0[0], 2), round(load1[0], 2)],
            # the models' own Python cost (plain_slaves_loop): floor + models is the least any run of these
            # pythonfmu FMUs can take, before start-up, master and writing
            "plain_slaves_s": plain, "plain_trivial_slaves_s": plain_trivial, "models_s": models_s,
            "lower_bound_floor_plus_models_s": floor + models_s,
            "targets": {"wall_command_s_max": 12.0} if "ecu" not in scenario else {}}


#: our FMUs' slave classes by FMU name (fmus/*_slave.py), for :func:`plain_slaves_loop`
SLAVES = {"Road": ("road_slave", "Road"), "QuarterTruck": ("vehicle_slave", "QuarterTruck"),
          "Controller": ("controller_slave", "Controller"), "ControllableDamper": ("damper_slave", "ControllableDamper")}


def plain_slaves_loop(scenario, trivial: bool = False) -> float:
    """Seconds for the scenario's stepping loop with the FMUs' own slave objects called in plain Python.

    No FMI, no ctypes, no pythonfmu C++ layer: each component's slave class (``fmus/*_slave.py``) is
    instantiated with the scenario's parameter values and called exactly as the master's kernel calls
    the FMU (``set_real`` with the connected inputs, ``do_step``, ``get_real``), with the scenario's
    step multiples. ``trivial``: the same calls on :class:`Trivial` slaves (what the floor loop's FMUs
    run in Python). ``plain - plain(trivial)`` is the models' own Python cost, which no master and no
    FMI layer can remove: ``floor + that`` is a lower bound of any run of these FMUs by pythonfmu."""
    import importlib

    from cosim.engine.master import Master

    e = scenario.experiment
    m = Master(scenario)
    m._instantiate()
    m._initialise()
    m._bind()
    offsets = {}
    for i, (name, _) in enumerate(m.cols):
        offsets.setdefault(name, i)
    comps = []
    for it in m.insts:
        if trivial:
            cls = getattr(importlib.import_module("trivial_slave"), "Trivial")
        else:
            mod, cname = SLAVES[scenario.components[it.name].info.model_identifier]
            cls = getattr(importlib.import_module(mod), cname)
        sl = cls(instance_name=it.name, resources=None)
        if not trivial:
            for pv in scenario.components[it.name].params:
                name = pv.var.name
                if "[" in name:
                    base, idx = name[:-1].split("[")
                    getattr(sl, base)[int(idx) - 1] = pv.value
                else:
                    setattr(sl, name, pv.value)
        sl.setup_experiment(e.start, e.stop, None)
        sl.enter_initialization_mode()
        sl.exit_initialization_mode()
        in_vrs = list(range(it.n_in)) if trivial else list(it.in_vrs)[:it.n_in]
        out_vrs = list(range(4, 4 + it.n_out)) if trivial else list(it.out_vrs)[:it.n_out]
        if it.linear:  # the scenarios benchmarked here connect plain copies only
            raise NotImplementedError(f"plain_slaves_loop: {it.name} has connections with gain/offset")
        cols = [col for _, col in sorted(it.ident)]
        comps.append((sl, in_vrs, out_vrs, cols, offsets.get(it.name, 0), int(e.step_multiples.get(it.name, 1))))
    for fmu in m.fmus.values():
        fmu.fmi2FreeInstance(fmu.component)
    v = [0.0] * max(1, len(m.cols))
    h, N = e.step, e.n_steps
    t0 = time.perf_counter()
    for k in range(N):
        t = e.start + k * h
        for sl, iv, ov, cols, off, mult in comps:
            if k % mult:
                continue
            if iv:
                sl.set_real(iv, [v[c] for c in cols])
            sl.do_step(t, h * mult)
            if ov:
                v[off:off + len(ov)] = sl.get_real(ov)
    return time.perf_counter() - t0


#: the sections run without --only or --all (a few minutes)
QUICK = "whole_process"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="cosim benchmark")
    ap.add_argument("--out", default=str(ROOT / "results" / "bench.json"),
                    help="JSON file the sections are merged into (default results/bench.json; the tracked "
                         "bench/results.json only when named)")
    pick = ap.add_mutually_exclusive_group()
    pick.add_argument("--only", help="comma-separated sections: scenario, whole_process, faithful (0.1 ms study "
                                     "loop and ECU case, whole commands), sweep, diagnose, teardown, controllers "
                                     f"(default {QUICK}); the others keep their figures in --out")
    pick.add_argument("--all", action="store_true", help="every section (hours: the diagnose scoring)")
    ap.add_argument("--repeats", type=int, default=5, help="whole-process repeats (default 5)")
    ap.add_argument("--score-from", help="diagnose: take the scored records from this bench/diagnose_score.py "
                    "output (same code) instead of scoring again")
    ap.add_argument("--fresh-from", help="diagnose: also report this bench/diagnose_score.py --seed-offset output "
                    "(records drawn with other seeds)")
    ap.add_argument("--blind-from", help="diagnose: also report this bench/blind/run.py output (blind generator)")
    ap.add_argument("--samples-from", action="append", default=[],
                    help="diagnose: also report this bench/diagnose_score.py --quick output (repeatable)")
    a = ap.parse_args(argv)
    known = {"scenario", "whole_process", "faithful", "sweep", "diagnose", "teardown", "controllers"}
    sections = known if a.all else set((a.only or QUICK).split(","))
    if sections - known:
        ap.error(f"--only: unknown section(s) {', '.join(sorted(sections - known))}; known: {', '.join(sorted(known))}")
    res = {"machine": {"python": platform.python_version(), "cpu_count": __import__("os").cpu_count(),
                       "platform": platform.platform(), "load_average_1min": __import__("os").getloadavg()[0]}}
    if sections & {"scenario", "whole_process"}:
        res.update(_scenario_sections(sections, a.repeats))
    if "faithful" in sections:
        trivial = build_trivial(ROOT / "build" / "bench")
        res["faithful"] = whole_command("scenarios/stochastic_nominal.yaml", trivial)
        res["ecu"] = whole_command("scenarios/ecu_stochastic_nominal.yaml", trivial)
    if "sweep" in sections:
        res["sweep"] = sweep_bench()
    if "diagnose" in sections:
        res["diagnose"] = diagnose_bench(score_from=a.score_from, fresh_from=a.fresh_from, blind_from=a.blind_from,
                                           samples_from=tuple(a.samples_from))
    if "teardown" in sections:
        res["teardown"] = teardown_bench()
    if "controllers" in sections:
        res["controllers"] = controllers_bench()
    Path(a.out).parent.mkdir(parents=True, exist_ok=True)
    try:  # sections not run and other benchmarks (bench/reliability.py) keep their keys in the same file
        merged = json.loads(Path(a.out).read_text())
    except (OSError, ValueError):
        merged = {}
    merged.update(res)
    Path(a.out).write_text(json.dumps(merged, indent=2, default=str))
    print(json.dumps(res, indent=2, default=str))
    from cosim.engine.fmu import leave

    leave(0)  # removes the temporary folders, then os._exit: see cosim.engine.fmu.leave


def _scenario_sections(sections: set, repeats: int) -> dict:
    """``scenario`` (in-process loop, floor, doStep costs) and ``whole_process`` (fresh processes)."""
    from cosim.engine.master import Master, simulate
    from cosim.engine.scenario import load_scenario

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
    trivial = build_trivial(ROOT / "build" / "bench")
    floor = floor_loop(trivial, shapes, e.n_steps, e.step)
    # our master on trivial FMUs with the same call pattern: the master's own share over the floor
    from cosim.engine.scenario import parse_scenario_text

    twin = parse_scenario_text(trivial_twin(m.insts, len(result.data), trivial, e.stop, e.step),
                               name="trivial_twin.yaml")
    Master(twin).run()  # warm-up
    t2 = time.perf_counter()
    Master(twin).run()
    master_trivial = time.perf_counter() - t2
    floor2 = floor_loop(trivial, shapes, e.n_steps, e.step)
    # the models' own Python cost (plain_slaves_loop): floor + models is the least any run of these FMUs takes
    plain, plain_trivial = plain_slaves_loop(sc), plain_slaves_loop(sc, trivial=True)
    sim_time = e.stop - e.start
    res = {}
    if "scenario" in sections:
        res.update({
            "scenario": {"file": "scenarios/stochastic_first_order.yaml", "overrides": ONE_MS, "steps": e.n_steps,
                         "step_s": e.step,
                         "wall_total_s": total, "wall_setup_s": setup, "wall_loop_s": loop,
                         "real_time_factor": sim_time / total, "real_time_factor_loop": sim_time / loop,
                         "components": list(e.order), "calls_per_step": {it.name: [it.n_in, it.n_out] for it in m.insts},
                         "recorded": len(result.data)},
            "floor": {"wall_s": floor, "shapes_in_out": shapes, "per_step_us": 1e6 * floor / e.n_steps},
            "ratio_loop_to_floor": loop / floor,
            "ratio_total_to_floor": total / floor,
            # the master itself: the whole run (with setup) on trivial FMUs of the same call pattern, over a
            # floor loop measured right after it; the rest of ratio_loop_to_floor is the models' own code
            "master_on_trivial": {"wall_s": master_trivial, "floor_s": floor2,
                                  "ratio_to_floor": master_trivial / floor2},
            "do_step_us": do_step_costs(sc),
            "models": {"plain_slaves_s": plain, "plain_trivial_slaves_s": plain_trivial,
                       "models_s": plain - plain_trivial, "lower_bound_loop_s": floor + plain - plain_trivial,
                       "lower_bound_loop_over_floor": (floor + plain - plain_trivial) / floor},
            "targets": {"real_time_factor_min": 20.0, "ratio_loop_to_floor_max": 2.0},
        })
    if "whole_process" in sections:
        wp = whole_process_bench(shapes, e.n_steps, e.step, repeats)
        wp["loop_s_in_process"] = loop
        wp["ratio_loop_to_floor_in_process"] = loop / floor
        res["whole_process"] = wp
    return res


if __name__ == "__main__":
    main()

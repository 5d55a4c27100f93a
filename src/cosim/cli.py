"""The ``cosim`` command line. Each subcommand is registered by a small function here.

Exit codes: 0 success; 1 an expectation failed or a check found problems; 2 invalid
input (scenario, FMU, data, output folder); 3 a run failed, a metric failed after it or
the results could not be written (partial results are still written where possible);
130 / 143 interrupted by SIGINT / SIGTERM (partial results written).
Errors are printed as messages, never as Python tracebacks.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from .errors import CosimError, Interrupted, MetricError, OutputError, SimulationError
from .fmu import REPO_ROOT, locate_fmu, read_fmu

SCENARIO_DIR = REPO_ROOT / "scenarios"


def _run(args) -> int:
    from .fmu import forget_extracted
    from .scenario import load_scenario

    try:
        if str(args.scenario).endswith(".ssp"):
            from .ssp import open_ssp

            with open_ssp(Path(args.scenario), step=args.step, stop=args.stop,
                          algorithm=getattr(args, "algorithm", None)) as scenario:  # extracted files removed afterwards
                return _run_scenario(args, scenario)
        return _run_scenario(args, load_scenario(args.scenario))
    finally:
        forget_extracted()  # the FMUs' extraction folders (main() leaves with os._exit: no atexit handlers)


def _run_scenario(args, scenario) -> int:
    from .master import simulate
    from .plots import standard_plots
    from .results import prepare_out_dir

    for w in scenario.warnings:
        print(f"cosim: warning: {w}", file=sys.stderr)
    out = prepare_out_dir(Path(args.out or Path("results") / scenario.name))
    try:
        result = simulate(scenario, progress=not args.quiet)
    except (SimulationError, MetricError, Interrupted) as exc:
        if getattr(exc, "result", None) is not None:
            _keep(exc.result, out, "results" if isinstance(exc, MetricError) else "partial results")
        raise
    csv_path = result.write_csv(out / "results.csv")
    checks = check_expectations(scenario, result)
    result.metadata["expectations"] = checks
    json_path = result.write_summary(out / "summary.json")
    try:
        plots = standard_plots(result, out)
    except OSError as exc:
        raise OutputError(f"plots in {out}: {exc.strerror or exc} (results.csv and summary.json are written)") from None
    md = result.metadata
    print(f"scenario   {scenario.name}: {md['n_steps']} steps of {md['step']} s, {md['algorithm']}, "
          f"order {' -> '.join(md['order'])}")
    print(f"wall time  {md['wall_time_s']:.2f} s  (real-time factor {(md['stop'] - md['start']) / md['wall_time_s']:.1f}x)")
    for k, v in result.metrics.items():
        print(f"metric     {k} = {v:.6g}")
    failed = [c for c in checks if not c["ok"]]
    for c in checks:
        print(f"expect     {c['metric']} = {c['value']:.6g} in [{c['min']}, {c['max']}]: {'ok' if c['ok'] else 'FAILED'}")
    print(f"results    {csv_path}")
    print(f"summary    {json_path}")
    for p in plots:
        print(f"plot       {p}")
    from . import interrupt

    interrupt.check()  # a signal that came as the run completed: everything is written, still say so
    return 1 if failed else 0


def _keep(result, out: Path, what: str) -> None:
    """Write the (partial) result of a run that stopped; a write error is reported, not raised."""
    try:
        result.write_csv(out / "results.csv")
        result.write_summary(out / "summary.json")
    except OutputError as exc:
        print(f"cosim: {exc}", file=sys.stderr)
        return
    t = f" (up to t={result.time[-1]:.6g} s)" if len(result.time) else ""
    print(f"{what}{t} written to {out}", file=sys.stderr)


def _export_ssp(args) -> int:
    from .scenario import load_scenario
    from .ssp import export_ssp

    path = export_ssp(load_scenario(args.scenario), Path(args.output))
    print(f"ssp        {path}")
    return 0


def check_expectations(scenario, result) -> list[dict]:
    """Compare metrics with the scenario's ``expect:`` bounds."""
    out = []
    for name, b in scenario.expect.items():
        v = result.metrics[name]
        ok = (b.min is None or v >= b.min) and (b.max is None or v <= b.max)
        out.append({"metric": name, "value": v, "min": b.min, "max": b.max, "ok": bool(ok), "line": b.line})
    return out


def _list(args) -> int:
    for p in sorted(SCENARIO_DIR.glob("*.yaml")):
        print(p.relative_to(Path.cwd()) if p.is_relative_to(Path.cwd()) else p)
    return 0


def _info(args) -> int:
    info = read_fmu(locate_fmu(args.fmu, Path.cwd()))
    md = info.md
    print(f"{md.modelName}  (FMI {md.fmiVersion}, GUID {md.guid}, {md.generationTool})")
    if md.description:
        print(md.description)
    de = md.defaultExperiment
    if de is not None:
        print(f"default experiment: start {de.startTime}, stop {de.stopTime}, step {de.stepSize}")
    w = max(len(v.name) for v in md.modelVariables)
    print(f"{'variable':<{w}}  {'causality':<10} {'type':<8} {'unit':<7} {'start':<12} description")
    for v in md.modelVariables:
        start = "" if v.start is None else str(v.start)
        print(f"{v.name:<{w}}  {v.causality:<10} {v.type:<8} {(v.unit or ''):<7} {start[:12]:<12} {v.description or ''}")
    return 0


def _report(args) -> int:
    from .report import study_report
    from .results import prepare_out_dir

    prepare_out_dir(Path(args.out))
    path = study_report(Path(args.out), progress=(lambda m: None) if args.quiet else (lambda m: print(m, file=sys.stderr)))
    print(f"report     {path}")
    return 0


def _identify(args) -> int:
    from . import identify as idf

    if args.test == "vda":
        r = idf.vda_test(args.damper, voltage=args.voltage)
        print(f"{'hub [mm]':>8} {'rpm':>5} {'v_peak [m/s]':>12} {'F_comp [N]':>11} {'F_reb [N]':>11} {'work [J]':>9}")
        for p in r.points:
            print(f"{1000 * p.hub:8.0f} {p.rpm:5.0f} {p.v_peak:12.4f} {p.F_compression:11.1f} {p.F_rebound:11.1f} {p.work:9.2f}")
    elif args.test == "warming":
        w = idf.warming_table()
        print(f"c_oil = {w.c_oil:.0f} J/(kg K), m_oil = {w.m_oil} kg")
        for r in w.rows:
            print(f"{r.rpm:5.0f} rpm  E = {r.energy:8.1f} J  dT = {r.dT:.3f} K  (study {r.dT_study} K)")
    elif args.test == "constant-velocity":
        for v, F in idf.constant_velocity_test(args.damper, voltage=args.voltage):
            print(f"v = {v:+.3f} m/s  F = {F:+10.1f} N")
    elif args.test == "step":
        s = idf.voltage_step_test(args.velocity, args.u_from, args.u_to, valve=args.valve)
        f = idf.fit_valve(s.t, s.y, "first_order" if args.valve == "first_order" else "second_order")
        for k, v in f.values.items():
            lo, hi = f.ci95[k]
            print(f"{k:5s} = {v:.5g}  (95 % CI {lo:.5g} .. {hi:.5g})")
    elif args.test == "tune":
        z = idf.ziegler_nichols(args.valve)
        print(f"g_0 = {z.g_0:.4f}, T_0 = {1000 * z.T_0:.3f} ms (valve {z.valve}, h = {z.step} s)")
        print(f"Ziegler-Nichols: K_p = {z.ziegler_nichols[0]:.4f}, K_i = {z.ziegler_nichols[1]:.5f} s, K_d = {z.ziegler_nichols[2]:.5f} s")
        print(f"optimised:       K_p = {z.optimised[0]:.4f}, K_i = {z.optimised[1]:.5f} s, K_d = {z.optimised[2]:.5f} s")
    return 0


def _sweep(args) -> int:
    from .sweep import get_client, load_sweep, run_sweep

    from .results import prepare_out_dir

    sw = load_sweep(args.sweep)
    out = prepare_out_dir(Path(args.out or Path("results") / "sweeps" / sw.name))
    client = None if args.serial else get_client(args.scheduler, args.workers)
    try:
        res = run_sweep(sw, out, client=client, serial=args.serial, progress=not args.quiet)
    finally:
        if client is not None:
            cluster = getattr(client, "cluster", None)
            client.close()
            if cluster is not None:
                cluster.close()
    failed = [r for r in res.rows if r["status"] != "ok"]
    print(f"sweep      {sw.name}: {len(res.rows)} cases, {res.ran} run, {res.skipped} resumed, {len(failed)} failed, "
          f"{res.wall_s:.1f} s")
    for i, r in enumerate(res.rows):
        if r["status"] != "ok":
            print(f"failed     case {i} {r['params']}: {r['error'].splitlines()[0][:200]}")
    print(f"table      {res.table}")
    for p in res.plots:
        print(f"plot       {p}")
    return 0


def _diagnose(args) -> int:
    from .diagnose import diagnose
    from .results import prepare_out_dir

    prepare_out_dir(Path(args.out))
    say = (lambda m: None) if args.quiet else (lambda m: print(m, file=sys.stderr))
    rep = diagnose(args.data, args.out, fs=args.fs, min_gain=args.min_gain, progress=say)
    b, f = rep["baseline"]["nrmse"], rep["final"]["nrmse"]
    print(f"baseline   nrmse {b:.4f} (held-out {rep['baseline']['nrmse_held']:.4f})")
    for s in rep["steps"]:
        print(f"added      {s['name']}: held-out nrmse {s['nrmse_held_before']:.4f} -> {s['nrmse_held_after']:.4f}")
    if not rep["steps"]:
        print("added      nothing (no catalogue effect with evidence passed the checks; see report.md)")
    print(f"final      nrmse {f:.4f} (re-simulated damper_calibrated.fmu), {100 * (1 - f / b):.0f} % below baseline")
    print(f"noise      floor nrmse {rep['noise_floor_nrmse']:.4f}; unexplained residual: "
          f"{'yes' if rep['unexplained'] else 'no'}")
    print(f"report     {Path(args.out) / 'report.md'}")
    print(f"fmu        {rep['final']['fmu']}")
    return 0


def _validate(args) -> int:
    from .validate import check

    path = locate_fmu(args.fmu, Path.cwd())
    rep = check(path)
    problems = rep.problems
    for p in problems:
        print(f"{path.name}: {p}")
    for w in rep.warnings:
        print(f"{path.name}: warning: {w}")
    print(f"{path.name}: {len(problems)} problem{'s' if len(problems) != 1 else ''} (FMI standard), "
          f"{len(rep.warnings)} warning{'s' if len(rep.warnings) != 1 else ''} (advice)")
    return min(len(problems), 125)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="cosim", description="Co-simulation of controllable dampers (FMI 2.0)")
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run a scenario YAML")
    r.add_argument("scenario")
    r.add_argument("--out", help="output folder (default results/<scenario name>)")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--step", type=float, help="macro step [s] for SSP archives (default: the first FMU's)")
    r.add_argument("--stop", type=float, help="stop time [s] for SSP archives (default: the SSD's)")
    r.set_defaults(fn=_run)
    ex = sub.add_parser("export-ssp", help="write a scenario as an SSP 1.0 archive")
    ex.add_argument("scenario")
    ex.add_argument("-o", "--output", required=True)
    ex.set_defaults(fn=_export_ssp)
    l_ = sub.add_parser("list", help="list the shipped scenarios")
    l_.set_defaults(fn=_list)
    i = sub.add_parser("info", help="show an FMU's variables")
    i.add_argument("fmu", help="FMU file or name of a built FMU")
    i.set_defaults(fn=_info)
    sw = sub.add_parser("sweep", help="run a sweep YAML on dask.distributed")
    sw.add_argument("sweep")
    sw.add_argument("--out", help="output folder (default results/sweeps/<name>)")
    sw.add_argument("--scheduler", help="tcp://HOST:PORT of a running dask scheduler (or $COSIM_DASK_SCHEDULER)")
    sw.add_argument("--workers", type=int, help="workers of the embedded LocalCluster (default: cores)")
    sw.add_argument("--serial", action="store_true", help="run the cases in this process, no dask")
    sw.add_argument("--quiet", action="store_true")
    sw.set_defaults(fn=_sweep)
    va = sub.add_parser("validate", help="validate an FMU (fmpy + our checks); exit code = number of problems")
    va.add_argument("fmu")
    va.set_defaults(fn=_validate)
    dg = sub.add_parser("diagnose", help="discrepancy workflow on measured damper data")
    dg.add_argument("data", help="native CSV or dataset card YAML")
    dg.add_argument("--out", required=True)
    dg.add_argument("--fs", type=float, default=None,
                    help="records sampled above 1.5x this rate [Hz] keep every k-th sample (default 1000)")
    dg.add_argument("--min-gain", dest="min_gain", type=float, default=0.05,
                    help="relative held-out improvement needed to accept an effect (default 0.05)")
    dg.add_argument("--quiet", action="store_true")
    dg.set_defaults(fn=_diagnose)
    rep = sub.add_parser("report", help="run all study scenarios and write a Markdown report")
    rep.add_argument("what", choices=["study"])
    rep.add_argument("--out", default="results/report")
    rep.add_argument("--quiet", action="store_true")
    rep.set_defaults(fn=_report)
    idn = sub.add_parser("identify", help="identification tests on our damper FMUs")
    idn.add_argument("test", choices=["vda", "warming", "constant-velocity", "step", "tune"])
    idn.add_argument("--damper", default="whitebox", choices=["whitebox", "controllable", "besinger"])
    idn.add_argument("--voltage", type=float, default=3.0)
    idn.add_argument("--valve", default="nominal", choices=["first_order", "minimal", "nominal", "maximal"])
    idn.add_argument("--velocity", type=float, default=-0.26)
    idn.add_argument("--u-from", dest="u_from", type=float, default=0.5)
    idn.add_argument("--u-to", dest="u_to", type=float, default=3.0)
    idn.set_defaults(fn=_identify)
    return ap


def main(argv=None) -> int:
    from . import interrupt

    args = build_parser().parse_args(argv)
    interrupt.install()  # SIGINT/SIGTERM: stop at a step boundary, keep partial results, exit 130/143
    try:
        code = args.fn(args)
    except CosimError as exc:
        print(f"cosim: {exc}", file=sys.stderr)
        code = exc.exit_code
    except Interrupted as exc:
        print(f"cosim: {exc}", file=sys.stderr)
        code = exc.exit_code
    except KeyboardInterrupt:
        print("cosim: interrupted", file=sys.stderr)
        code = 130
    sys.stdout.flush()
    sys.stderr.flush()
    # Leave without interpreter finalisation: pythonfmu binaries loaded in this
    # process were seen to corrupt the heap during finalisation (rarely), turning a
    # finished run into an abort. All output is flushed and files are closed here.
    os._exit(code)


if __name__ == "__main__":
    main()

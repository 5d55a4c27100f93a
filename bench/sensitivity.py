"""Trace-level sensitivity of every shipped scenario: growth of a 1-ulp speed change.

Usage: ``python bench/sensitivity.py [--out bench/sensitivity.json] [--only NAME,...] [--full]``

For each ``scenarios/*.yaml`` two runs (:func:`cosim.workflows.sensitivity.lyapunov`): the
scenario, and the same with the speed (``road.speed`` and ``vehicle.speed``) moved to the next
double (``numpy.nextafter``). Stops
are shortened so the whole script takes a few minutes: the brick and hump scenarios run their own
8 s (both obstacles), the stochastic ones 10 s of their 60 s (the perturbation enters at t = 0
and saturates within 2 s), ``hil_hump_skyhook`` its own 2.5 s; ``--full`` runs every scenario to
its own stop. Extra rows:

* ``*@1ms-ZN-jacobi``: the configuration of the libcosim/SSP comparison
  (``tests/test_libcosim_models.py``: 1 ms single rate, Ziegler-Nichols PID tuned for 1 ms,
  Jacobi; that test stops at 2 s, the rows run the scenario's 8 s) for the hump scenarios, i.e.
  what "matches libcosim to 1e-6" is claimed on; ``*@1ms-opt-jacobi``: the same loop with the
  cached optimised 1 ms gains (the ECU tuning), which the test's comment excludes;
* ``*~road.speed``, ``*~road.t1``: brick, hump and stochastic nominal with only ``road.speed``
  (on the brick road it changes no bit) or the first obstacle's time moved, to show the exponent
  is a property of the trajectory, not of which parameter carries the ulp.

Written: ``{"sensitivity": {"commands", "rows": [...], "table": [...]}}`` (the rows are
:meth:`SensitivityResult.to_dict`; the table one line per row). ``--only`` merges its rows into
an existing file (rows of the same name replaced, ``commands`` lists every command that wrote
it). No timing is recorded.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from cosim.workflows.sensitivity import lyapunov  # noqa: E402

#: the libcosim comparison's configuration (tests/test_libcosim_models.py: ONE_MS, Jacobi, STOP = 2 s)
ONE_MS = {"experiment.step": 0.001, "experiment.step_multiples": {}, "controller.tuning_step": 0.001,
          "controller.tuning": "ziegler_nichols", "experiment.algorithm": "jacobi"}


def short_stop(path: Path, full: bool) -> float | None:
    """The stop the bench uses for ``path`` (None: the scenario's own)."""
    if full:
        return None
    return 10.0 if path.stem.startswith(("stochastic", "ecu_stochastic")) else None


def cases(full: bool) -> list[tuple[str, Path, dict]]:
    """(row name, scenario file, lyapunov keywords) for every row of the table."""
    out = []
    for path in sorted((ROOT / "scenarios").glob("*.yaml")):
        out.append((path.stem, path, {"stop": short_stop(path, full)}))
    for valve in ("first_order", "minimal", "nominal", "maximal"):
        out.append((f"hump_{valve}@1ms-ZN-jacobi", ROOT / f"scenarios/hump_{valve}.yaml",
                    {"stop": None, "set": ONE_MS}))
    for valve in ("nominal", "maximal"):  # the same 1 ms Jacobi loop with the cached optimised 1 ms gains
        out.append((f"hump_{valve}@1ms-opt-jacobi", ROOT / f"scenarios/hump_{valve}.yaml",
                    {"stop": None, "set": {**ONE_MS, "controller.tuning": "optimised"}}))
    for stem, param in (("brick_nominal", "road.speed"), ("brick_nominal", "road.t1"), ("hump_nominal", "road.speed"),
                        ("hump_nominal", "road.t1"), ("stochastic_nominal", "road.speed")):
        path = ROOT / f"scenarios/{stem}.yaml"
        out.append((f"{stem}~{param}", path, {"stop": short_stop(path, full), "param": param}))
    return out


def fmt(x, spec: str) -> str:
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def table_line(name: str, d: dict) -> str:
    a_d = d["also"].get("vehicle.a_d", {})
    return (f"{name:34s} {d['stop_s']:5.1f} {fmt(d['exponent_per_s'], '7.1f')} {fmt(d['decade_time_s'], '7.3f')} "
            f"{fmt(d['doubling_time_s'], '7.3f')} {fmt(d['t_onset_s'], '6.2f')} {fmt(d['t_1pct_s'], '6.2f')} "
            f"{d['max_abs_diff']:9.3g} {fmt(a_d.get('max_abs_diff'), '9.3g')} {d['metric_max_rel_diff'] or 0:8.1e} "
            f"{'trace' if d['trace_by_trace'] else 'stats'}")


HEADER = (f"{'row':34s} {'stop':>5s} {'lam/s':>7s} {'t_dec':>7s} {'t_dbl':>7s} {'onset':>6s} {'t_1%':>6s} "
          f"{'max|dF|N':>9s} {'max|da_d|':>9s} {'metric':>8s} holds")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "bench" / "sensitivity.json"))
    ap.add_argument("--only", default="", help="comma-separated row names (default: all)")
    ap.add_argument("--full", action="store_true", help="run every scenario to its own stop")
    args = ap.parse_args(argv)
    only = {s for s in args.only.split(",") if s}
    names = [c[0] for c in cases(args.full)]
    unknown = only - set(names)
    if unknown:
        ap.error(f"--only: unknown row(s) {', '.join(sorted(unknown))}; rows: {', '.join(names)}")
    out = Path(args.out)
    old = {}
    if only and out.is_file():  # a subset is merged into the file's rows
        prev = json.loads(out.read_text()).get("sensitivity", {})
        old = {r["row"]: r for r in prev.get("rows", [])}
        commands = list(prev.get("commands") or ([prev["command"]] if "command" in prev else []))
    else:
        commands = []
    print(HEADER, flush=True)
    for name, path, kw in cases(args.full):
        if only and name not in only:
            continue
        r = lyapunov(path, **kw)
        old[name] = {"row": name, **r.to_dict(), "file": str(path.relative_to(ROOT)),
                     "overrides": dict(kw.get("set") or {})}
        print(table_line(name, old[name]), flush=True)
    rows = [old[n] for n in names if n in old] + [r for n, r in old.items() if n not in names]
    commands.append("python bench/sensitivity.py" + (f" --only {args.only}" if only else "")
                    + (" --full" if args.full else ""))
    doc = {"sensitivity": {
        "commands": commands,
        "method": "two runs, road.speed and vehicle.speed (or the parameter after ~) moved by one ulp "
                  "(numpy.nextafter); exponent: least-squares slope of ln max|dF| in 0.02 s windows from the first "
                  "differing sample until max|dF| >= 1e-3 RMS(F); trace = max|dF| <= 1e-6 max|F|",
        "columns": {"lam/s": "exponent [1/s]", "t_dec": "ln10/exponent [s]", "t_dbl": "ln2/exponent [s]",
                    "onset": "first differing sample [s]", "t_1%": "first |dF| > 1 % RMS(F) [s]",
                    "max|dF|N": "max |dF| [N]", "max|da_d|": "max |d a_d| [m/s2]",
                    "metric": "largest relative change of the scenario's metrics",
                    "holds": "trace: traces agree to 1e-6 of the peak; stats: only the metrics compare"},
        "rows": rows, "table": [HEADER] + [table_line(r["row"], r) for r in rows]}}
    out.write_text(json.dumps(doc, indent=1) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

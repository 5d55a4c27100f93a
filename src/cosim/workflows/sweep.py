"""Sweeps: one base scenario expanded over many parameter sets, run on dask.distributed.

A sweep file::

    name: passive_scale
    base: ../scenarios/stochastic_first_order.yaml   # relative to the sweep file
    experiment: {stop: 10}                          # optional overrides of the base experiment
    grid:                                           # cartesian product ...
      controller.scale: [0.8, 1.0, 1.2]
      damper.valve: [minimal, nominal]
    # cases: [{controller.scale: 0.8}, ...]         # ... or an explicit list ...
    # lhs: {n: 16, seed: 1, ranges: {controller.scale: [0.7, 1.3]}}   # ... or a seeded Latin hypercube
    fixed: {controller.tuning: manual}              # optional, added to every case
    metrics: [rms_comp, rms_a_d]                    # columns of the table (default: all metrics)

Each case is one scenario run (``load_scenario(base, overrides=case)``), written to
``OUT/cases/<case id>/`` (results.csv, summary.json). The case id is a hash of the
case's parameters, so an interrupted sweep resumes: cases with a complete ``case.json``
(status ok or failed, written atomically) are not run again; interrupted cases (SIGINT,
SIGTERM: the sweep stops, writes its table with status ``interrupted`` and exits 130 /
143) and cases whose ``case.json`` is missing or malformed run again. A failing case (invalid parameters, a diverging run) is recorded with its
error and does not stop the sweep. ``OUT/table.csv`` has one row per case in sweep
order: parameters, status, error, metrics and the case folder; it does not hold wall
times (they go to ``OUT/timings.csv``), so the same sweep file gives the same table.

Engine: a ``dask.distributed`` client. By default an embedded ``LocalCluster`` with one
single-threaded worker process per core; ``scheduler="tcp://HOST:PORT"`` (or
``$COSIM_DASK_SCHEDULER``) uses an existing cluster. FMUs are extracted once per worker
process (``cosim.engine.fmu.extracted_dir`` caches per process).
"""
from __future__ import annotations

import csv
import hashlib
import itertools
import json
import os
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ..engine import interrupt
from ..errors import CosimError, Interrupted, Problem, ScenarioError
from ..engine.results import atomic_write


class LHSSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    n: int = Field(gt=0)
    seed: int = 0
    ranges: dict[str, tuple[float, float]]


class SweepSpec(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str | None = None
    base: str
    experiment: dict[str, Any] = Field(default_factory=dict)
    grid: dict[str, list[Any]] | None = None
    cases: list[dict[str, Any]] | None = None
    lhs: LHSSpec | None = None
    fixed: dict[str, Any] = Field(default_factory=dict)
    metrics: list[str] | None = None


@dataclass
class Sweep:
    """A parsed sweep: base scenario path, experiment overrides, and the expanded cases."""

    name: str
    file: Path
    base: Path
    experiment: dict
    cases: list[dict]
    metrics: list[str] | None = None

    @property
    def param_names(self) -> list[str]:
        names: list[str] = []
        for c in self.cases:
            for k in c:
                if k not in names:
                    names.append(k)
        return names


def case_id(params: dict) -> str:
    """Stable id of a case: the first 12 hex digits of the SHA-256 of its sorted JSON."""
    return hashlib.sha256(json.dumps(params, sort_keys=True, default=str).encode()).hexdigest()[:12]


def latin_hypercube(ranges: dict[str, tuple[float, float]], n: int, seed: int) -> list[dict]:
    """Seeded Latin-hypercube sample (scipy.stats.qmc) of ``n`` points scaled to ``ranges``."""
    from scipy.stats import qmc

    names = list(ranges)
    u = qmc.LatinHypercube(d=len(names), seed=np.random.default_rng(seed)).random(n)
    lo = np.array([ranges[k][0] for k in names])
    hi = np.array([ranges[k][1] for k in names])
    pts = qmc.scale(u, lo, hi)
    return [{k: float(row[i]) for i, k in enumerate(names)} for row in pts]


def load_sweep(path: str | Path) -> Sweep:
    """Parse a sweep file (errors as :class:`ScenarioError` naming the file and field)."""
    path = Path(path)
    fname = str(path)
    from ..engine.scenario import read_yaml_text

    try:
        text = path.read_bytes()
    except OSError as exc:
        raise ScenarioError([Problem(f"cannot read sweep: {exc.strerror}", fname)]) from None
    data, _ = read_yaml_text(text, fname, "sweep")  # binary files, alias bombs, duplicate keys: located errors
    try:
        spec = SweepSpec.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError([Problem(e["msg"], fname, None, ".".join(str(x) for x in e["loc"]))
                             for e in exc.errors()]) from None
    kinds = [k for k in ("grid", "cases", "lhs") if getattr(spec, k) is not None]
    if len(kinds) != 1:
        raise ScenarioError([Problem(f"a sweep needs exactly one of grid, cases or lhs, got {kinds or 'none'}", fname)])
    if spec.grid is not None:
        keys = list(spec.grid)
        cases = [dict(zip(keys, vals)) for vals in itertools.product(*(spec.grid[k] for k in keys))]
    elif spec.cases is not None:
        cases = [dict(c) for c in spec.cases]
    else:
        cases = latin_hypercube(spec.lhs.ranges, spec.lhs.n, spec.lhs.seed)
    cases = [{**spec.fixed, **c} for c in cases]
    base = (path.parent / spec.base).resolve()
    if not base.is_file():
        raise ScenarioError([Problem(f"base scenario {spec.base!r} not found ({base})", fname, None, "base")])
    return Sweep(spec.name or path.stem, path, base, dict(spec.experiment), cases, spec.metrics)


def case_overrides(experiment: dict, params: dict) -> dict:
    """The overrides of one case: the sweep's ``experiment:`` fields, then the case's parameters."""
    return {**{f"experiment.{k}": v for k, v in experiment.items()}, **params}


def check_cases(sweep: Sweep, indices=None) -> dict[int, list[Problem]]:
    """Validate every case (or those at ``indices``) like a scenario file, before anything runs.

    Each case's overrides go through :func:`cosim.engine.scenario.load_scenario`, so a typo
    (``experiment.stp``), a bad value (``experiment.algorithm: rk4``, ``step: abc``,
    ``damper.valve: bogus``) or an unknown parameter is found for all cases at once,
    located as ``<sweep file> case N`` (a field of the sweep's ``experiment:`` as ``<sweep file>
    experiment``). Returns ``{case index: problems}`` of the invalid
    cases; raises :class:`ScenarioError` with all problems when no case is valid (a
    sweep-level mistake), since then nothing could run.
    """
    from ..engine.scenario import load_scenario

    idx = list(range(len(sweep.cases)) if indices is None else indices)
    invalid: dict[int, list[Problem]] = {}
    for i in idx:
        # a field of the sweep's experiment: (not set again by the case) is located there, not in the case
        origin = {"": f"{sweep.file} case {i}",
                  **{f"experiment.{k}": f"{sweep.file} experiment" for k in sweep.experiment
                     if f"experiment.{k}" not in sweep.cases[i]}}
        try:
            load_scenario(sweep.base, overrides=case_overrides(sweep.experiment, sweep.cases[i]), origin=origin)
        except ScenarioError as exc:
            invalid[i] = exc.problems
    if idx and len(invalid) == len(idx):  # each problem once: a sweep-level mistake is the same in every case
        raise ScenarioError(list(dict.fromkeys(p for i in idx for p in invalid[i])))
    return invalid


#: (FMU model, parameter) -> parameters of other FMUs whose fixed values were derived from it, with the reason
DERIVED = {
    ("ControllableDamper", "valve"): [("Controller", "tuning_valve",
                                       "the valve model the PID gains were tuned for")],
}


def derived_warnings(sweep: Sweep) -> list[str]:
    """Warnings for swept parameters that another component's fixed parameter was derived from.

    Sweeping ``damper.valve`` leaves ``controller.tuning_valve`` (the valve the PID was
    tuned for) at its base value unless the sweep sets it too.
    """
    from ..engine.scenario import load_scenario

    swept = {k for c in sweep.cases for k in c if not k.startswith("experiment.")}
    varied = {k for k in swept if len({json.dumps(c.get(k), default=str) for c in sweep.cases}) > 1}
    try:
        base = load_scenario(sweep.base)
    except CosimError:
        return []
    models = {n: c.info.md.modelName for n, c in base.components.items()}
    out = []
    for key in sorted(varied):
        cname, _, pname = key.partition(".")
        for dmodel, dparam, why in DERIVED.get((models.get(cname), pname), []):
            for other, model in models.items():
                dkey = f"{other}.{dparam}"
                if model == dmodel and dkey not in varied:
                    fixed = next((p.value for p in base.components[other].params if p.var.name == dparam), None)
                    val = sweep.cases[0].get(dkey, fixed)
                    out.append(f"sweep {sweep.name}: {key} is swept but {dkey} ({why}) stays at "
                               f"{val if val is not None else 'its default'!r}; sweep {dkey} with it to re-derive it")
    return out


def _record_invalid(out: Path, params: dict, problems: list[Problem]) -> dict:
    """The row (and ``case.json``) of a case that failed validation: status failed, the located problems."""
    row = {"status": "failed", "error": str(ScenarioError(problems)), "metrics": {}, "wall_s": 0.0}
    text = json.dumps({"params": params, **row}, indent=2, default=str)
    try:
        out.mkdir(parents=True, exist_ok=True)
        atomic_write(out / "case.json", lambda fh: fh.write(text))
    except (OSError, CosimError) as exc:
        row["error"] += f"; {exc}"
    return row


def run_case(base: str, experiment: dict, params: dict, out_dir: str) -> dict:
    """Run one case (in a worker); failures come back as ``status: failed``.

    Raises only :class:`~cosim.errors.Interrupted` (a signal in a serial sweep): the partial
    results are kept in ``out_dir`` but no ``case.json``, so a resume runs the case again.
    """
    from ..errors import MetricError, SimulationError
    from ..engine.expectations import check_expectations
    from ..engine.master import simulate
    from ..engine.output import write_run
    from ..engine.scenario import load_scenario

    t0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    row = {"status": "ok", "error": "", "metrics": {}, "wall_s": 0.0, "pid": os.getpid()}
    try:
        sc = load_scenario(base, overrides=case_overrides(experiment, params))
        res = simulate(sc)
        write_run(res, out, ["csv"], checks=check_expectations(sc, res))
        row["metrics"] = dict(res.metrics)
        row["sim_wall_s"] = res.metadata["wall_time_s"]
    except (SimulationError, MetricError) as exc:
        row.update(status="failed", error=str(exc))
        if exc.result is not None:
            try:
                write_run(exc.result, out, ["csv"])
            except CosimError as wexc:
                row["error"] += f"; {wexc}"
    except Interrupted as exc:
        # not a result: keep the partial results, mark the case to be run again, stop the sweep
        if exc.result is not None:
            try:
                write_run(exc.result, out, ["csv"])
            except CosimError:
                pass
        raise
    except CosimError as exc:
        row.update(status="failed", error=str(exc))
    except Exception as exc:  # a case must not stop the sweep; record what happened
        row.update(status="failed", error=f"{type(exc).__name__}: {exc}")
    row["wall_s"] = time.perf_counter() - t0
    text = json.dumps({"params": params, **row}, indent=2, default=str)
    try:
        atomic_write(out / "case.json", lambda fh: fh.write(text))  # complete or absent: a resume can trust it
    except CosimError as exc:
        row.update(status="failed", error=(row["error"] + "; " if row["error"] else "") + str(exc))
    return row


def read_case(path: Path, params: dict) -> dict | None:
    """The row stored in a case folder's ``case.json``, or None when the case must run (again).

    None when the file is missing, unreadable, malformed (not JSON, truncated, wrong
    fields), written for other parameters, or records an interrupted case.
    """
    try:
        row = json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        print(f"cosim sweep: {path}: unreadable ({exc}); running the case again", file=sys.stderr)
        return None
    ok = (isinstance(row, dict) and row.get("status") in ("ok", "failed") and isinstance(row.get("error", ""), str)
          and isinstance(row.get("metrics"), dict)
          and all(isinstance(v, (int, float)) for v in row["metrics"].values())
          and json.dumps(row.get("params"), sort_keys=True, default=str) == json.dumps(params, sort_keys=True, default=str))
    if not ok:
        print(f"cosim sweep: {path}: malformed or for other parameters; running the case again", file=sys.stderr)
        return None
    return row


@dataclass(frozen=True)
class Case:
    """One sweep case as run: position, id, parameters, status (``ok``/``failed``), error, metrics, folder."""

    index: int
    id: str
    params: dict
    status: str
    error: str
    metrics: dict
    folder: Path

    @property
    def ok(self) -> bool:
        return self.status == "ok"


@dataclass
class SweepResult:
    """Rows in sweep order; ``ran`` and ``skipped`` count cases run now and resumed from disk, ``invalid``
    the cases that failed the checks before t=0 and did not run (their rows say why).

    ``cases`` gives the rows as typed :class:`Case` records, ``to_pandas()`` as a table
    (one row per case: parameters, status, error, metrics; metric units in ``attrs``).
    """

    rows: list[dict]
    table: Path
    ran: int
    skipped: int
    wall_s: float
    plots: list[Path] = field(default_factory=list)
    metric_units: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    invalid: int = 0

    @property
    def cases(self) -> list[Case]:
        out = []
        for i, r in enumerate(self.rows):
            cid = case_id(r["params"])
            out.append(Case(i, cid, dict(r["params"]), r["status"], r.get("error", ""), dict(r.get("metrics", {})),
                            self.table.parent / "cases" / cid))
        return out

    def to_pandas(self):
        """One row per case: ``case``, ``id``, the parameters, ``status``, ``error``, every metric the case's
        scenario computed (``table.csv`` holds the sweep's listed ``metrics:`` only), and ``results``, the case's
        folder (absolute; ``table.csv`` gives it relative to the sweep's folder). Metric units in ``attrs``."""
        import pandas as pd

        recs = [{"case": c.index, "id": c.id, **c.params, "status": c.status, "error": c.error, **c.metrics,
                 "results": str(c.folder)} for c in self.cases]
        df = pd.DataFrame.from_records(recs)
        df.attrs["units"] = dict(self.metric_units)
        return df


def close_client(client) -> None:
    """Close a dask client from :func:`get_client` and the local cluster it started (None: nothing)."""
    if client is None:
        return
    cluster = getattr(client, "cluster", None)
    client.close()
    if cluster is not None:
        cluster.close()
        root = getattr(cluster, "cosim_extract_root", None)
        if root:  # the workers' extraction folders, also of workers that ended without atexit
            import shutil

            shutil.rmtree(root, ignore_errors=True)


def get_client(scheduler: str | None = None, n_workers: int | None = None):
    """A dask client: ``scheduler`` (or ``$COSIM_DASK_SCHEDULER``) or an embedded LocalCluster."""
    from dask.distributed import Client, LocalCluster

    address = scheduler or os.environ.get("COSIM_DASK_SCHEDULER")
    if address:
        return Client(address, timeout="20s")
    # Worker processes inherit an ignored SIGINT: Ctrl-C reaches the whole process group, and
    # this process alone handles it (stops, writes the table, shuts the cluster down). A Ctrl-C
    # while the cluster starts (a few seconds) is ignored too.
    #
    # The workers extract their FMUs under a folder this process owns and removes (close_client, or at
    # exit): a worker interrupted with the sweep can end without its atexit, and each such worker left
    # its FMUs' extraction folders in $TMPDIR (four, from one worker of an interrupted two-worker sweep).
    import tempfile

    from ..engine.fmu import EXTRACT_ROOT_ENV, remove_at_exit

    root = tempfile.mkdtemp(prefix="cosim_sweep_")
    remove_at_exit(Path(root))
    with _sigint_ignored():  # the nannies set the root in every worker they start (restarts too)
        cluster = LocalCluster(n_workers=n_workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=40, env={EXTRACT_ROOT_ENV: root})
    cluster.cosim_extract_root = root
    return Client(cluster)


@contextmanager
def _sigint_ignored():
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def run_sweep(sweep: Sweep, out: Path, client=None, serial: bool = False, progress: bool = True) -> SweepResult:
    """Run every case not yet done (see module docstring); write ``table.csv`` and plots."""
    out = Path(out)
    t0 = time.perf_counter()
    rows: list[dict | None] = [None] * len(sweep.cases)
    todo = []
    for i, params in enumerate(sweep.cases):
        cid = case_id(params)
        row = read_case(out / "cases" / cid / "case.json", params)
        if row is not None:
            rows[i] = row
        else:
            todo.append((i, params, cid))
    # every case checked before the first one runs: invalid ones are recorded as failed, not run
    invalid = check_cases(sweep, [i for i, _, _ in todo])
    (out / "cases").mkdir(parents=True, exist_ok=True)
    for i, params, cid in todo:
        if i in invalid:
            rows[i] = {"params": params, **_record_invalid(out / "cases" / cid, params, invalid[i])}
    skipped = len(sweep.cases) - len(todo)  # resumed from disk
    todo = [t for t in todo if t[0] not in invalid]
    ran = len(todo)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), unit="case", desc=sweep.name, leave=False)
    try:
        _run_cases(sweep, out, todo, rows, client, serial, bar)
    except Interrupted:
        # keep every finished case; the others are marked and run by a resume (no case.json)
        for i, params in enumerate(sweep.cases):
            if rows[i] is None:
                rows[i] = {"params": params, "status": "interrupted", "error": "", "metrics": {}, "wall_s": ""}
        if bar is not None:
            bar.close()
        write_table(sweep, rows, out)
        n = sum(r["status"] != "interrupted" for r in rows)
        print(f"cosim sweep: interrupted with {n} of {len(rows)} cases done; {out / 'table.csv'} written; "
              "the same command resumes (interrupted cases run again)", file=sys.stderr)
        raise
    if bar is not None:
        bar.close()
    table = write_table(sweep, rows, out)
    res = SweepResult(rows, table, ran, skipped, time.perf_counter() - t0,
                      metric_units=_metric_units(sweep), invalid=len(invalid))
    try:
        res.plots = sweep_plots(sweep, rows, out)
    except Exception as exc:  # plots are a convenience; the table is the result
        print(f"cosim sweep: plots skipped: {exc}")
    return res


def _run_cases(sweep: Sweep, out: Path, todo: list, rows: list, client, serial: bool, bar) -> None:
    """Run the cases in ``todo`` (serially or on dask), filling ``rows`` as they finish."""
    if serial:
        for i, params, cid in todo:
            r = run_case(str(sweep.base), sweep.experiment, params, str(out / "cases" / cid))
            rows[i] = {"params": params, **r}
            if bar is not None:
                bar.update()
            interrupt.check()  # a signal during a case that still completed: stop after it
    elif todo:
        from dask.distributed import as_completed

        own = client is None
        client = client or get_client()
        try:
            futs = {client.submit(run_case, str(sweep.base), sweep.experiment, params, str(out / "cases" / cid),
                                  key=f"cosim-case-{cid}", pure=False): (i, params) for i, params, cid in todo}
            for fut in as_completed(futs):
                i, params = futs[fut]
                try:
                    r = fut.result()
                except Exception as exc:  # a worker died: record, go on
                    r = {"status": "failed", "error": f"worker failure: {type(exc).__name__}: {exc}", "metrics": {},
                         "wall_s": float("nan")}
                rows[i] = {"params": params, **r}
                if bar is not None:
                    bar.update()
        except Interrupted:
            try:
                client.cancel(list(futs))
            except Exception:  # a cluster going down with us: nothing more to cancel
                pass
            raise
        finally:
            if own:
                cluster = getattr(client, "cluster", None)
                client.close()
                if cluster is not None:
                    cluster.close()


def _metric_units(sweep: Sweep) -> dict:
    from ..engine.scenario import load_scenario

    try:
        return {n: m.unit for n, m in load_scenario(sweep.base).metrics.items()}
    except CosimError:
        return {}


def write_table(sweep: Sweep, rows: list[dict], out: Path) -> Path:
    names = sweep.param_names
    metric_names = sweep.metrics or sorted({m for r in rows for m in r.get("metrics", {})})
    path = out / "table.csv"

    def table(fh):
        w = csv.writer(fh)
        w.writerow(["case", "id"] + names + ["status", "error"] + metric_names + ["results"])
        for i, (params, r) in enumerate(zip(sweep.cases, rows)):
            cid = case_id(params)
            w.writerow([i, cid] + [params.get(n, "") for n in names] + [r["status"], r.get("error", "")]
                       + [repr(r["metrics"][m]) if m in r.get("metrics", {}) else "" for m in metric_names]
                       + [str(Path("cases") / cid)])

    def timings(fh):
        w = csv.writer(fh)
        w.writerow(["case", "wall_s"])
        for i, r in enumerate(rows):
            w.writerow([i, r.get("wall_s", "")])

    # all or nothing: a failure here leaves the previous complete table in place
    atomic_write(path, table, newline="")
    atomic_write(out / "timings.csv", timings, newline="")
    return path


def _units(sweep: Sweep) -> tuple[dict, dict]:
    """(parameter -> unit, metric -> unit) from the base scenario's FMUs and metric definitions."""
    from ..engine.scenario import load_scenario

    try:
        base = load_scenario(sweep.base)
    except CosimError:
        return {}, {}
    pu = {}
    for n in sweep.param_names:
        cname, _, pname = n.partition(".")
        c = base.components.get(cname)
        vi = c.info.variables.get(pname) if c is not None else None
        if vi is None and cname == "experiment":
            pu[n] = "s" if pname in ("start", "stop", "step") else "1"
        elif vi is not None and vi.type == "Real":
            pu[n] = vi.unit or "1"
    return pu, {n: m.unit for n, m in base.metrics.items()}


def _with_unit(name: str, unit: str | None) -> str:
    return name if unit in (None, "", "1") else f"{name} [{unit}]"


def _colour_groups(ok, factor):
    """``[(label, colour, indices)]`` grouping the ok cases by ``factor`` (categorical or numeric)."""
    import matplotlib

    vals = [p.get(factor) for p, _ in ok]
    if factor is None:
        return [(None, "C0", list(range(len(ok))))]
    uniq = list(dict.fromkeys(json.dumps(v, default=str) for v in vals))
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals)
    if numeric and len(uniq) > 8:  # continuous (an LHS): one group, coloured by value
        return [("cmap", None, list(range(len(ok))))]
    cmap = matplotlib.colormaps["viridis" if numeric else "tab10"]
    order = sorted(uniq, key=lambda u: json.loads(u)) if numeric else uniq
    groups = []
    for j, u in enumerate(order):
        idx = [i for i, v in enumerate(vals) if json.dumps(v, default=str) == u]
        col = cmap(j / max(1, len(order) - 1)) if numeric else cmap(j % 10)
        groups.append((json.loads(u), col, idx))
    return groups


def sweep_plots(sweep: Sweep, rows: list[dict], out: Path) -> list[Path]:
    """Each metric over each swept factor, coloured by the other factor; and the best cases of the first metric.

    Axes carry units (parameters from the base scenario's FMUs, metrics from their
    kinds); a categorical factor (``damper.valve``) is drawn as categories on x or as
    colours with a legend; labels are kept whole (figures are cut to their content).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [(p, r) for p, r in zip(sweep.cases, rows) if r["status"] == "ok"]
    metric_names = sweep.metrics or sorted({m for _, r in ok for m in r["metrics"]})
    factors = [n for n in sweep.param_names if len({json.dumps(p.get(n), default=str) for p, _ in ok}) > 1]
    pu, mu = _units(sweep)
    paths = []
    if ok and metric_names and factors:
        fig, axes = plt.subplots(len(metric_names), len(factors), figsize=(5.2 * len(factors), 2.8 * len(metric_names)),
                                 squeeze=False)
        for j, x in enumerate(factors):
            other = next((f for f in factors if f != x), None)
            groups = _colour_groups(ok, other)
            xs_all = [p.get(x) for p, _ in ok]
            cat = not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in xs_all)
            cats = list(dict.fromkeys(str(v) for v in xs_all))
            for i, m in enumerate(metric_names):
                ax = axes[i, j]
                for label, col, idx in groups:
                    xs = [cats.index(str(xs_all[k])) if cat else xs_all[k] for k in idx]
                    ys = [ok[k][1]["metrics"].get(m, float("nan")) for k in idx]
                    if label == "cmap":
                        sc = ax.scatter(xs, ys, c=[ok[k][0][other] for k in idx], cmap="viridis", s=22)
                        if i == 0:
                            fig.colorbar(sc, ax=ax, label=_with_unit(other, pu.get(other)))
                        continue
                    srt = sorted(zip(xs, ys))
                    ax.plot([a for a, _ in srt], [b for _, b in srt], "o-", color=col, ms=5, lw=1,
                            label=None if label is None else f"{other} = {label}")
                if cat:
                    ax.set_xticks(range(len(cats)), cats)
                ax.set_ylabel(_with_unit(m, mu.get(m)))
                ax.grid(alpha=0.3)
                if i == len(metric_names) - 1:
                    ax.set_xlabel(_with_unit(x, pu.get(x)))
            if groups[0][0] not in (None, "cmap"):
                axes[0, j].legend(fontsize=7, title_fontsize=7)
        fig.suptitle(f"sweep {sweep.name}: {len(ok)} of {len(rows)} cases ok")
        fig.tight_layout()
        paths.append(out / "metrics_over_parameters.png")
        fig.savefig(paths[-1], dpi=100, bbox_inches="tight")
        plt.close(fig)
    if ok and metric_names:
        m = metric_names[0]
        best = sorted(ok, key=lambda pr: pr[1]["metrics"][m])[:10]
        labels = [", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in p.items())
                  for p, _ in best][::-1]
        width = 4.5 + 0.075 * max(len(lb) for lb in labels)
        fig, ax = plt.subplots(figsize=(width, 0.4 * len(best) + 1.4))
        ax.barh(range(len(best)), [r["metrics"][m] for _, r in best][::-1])
        ax.set_yticks(range(len(best)), labels, fontsize=8)
        ax.set_xlabel(_with_unit(m, mu.get(m)))
        ax.set_title(f"best cases by {m} (lowest first, at the top)")
        ax.grid(alpha=0.3, axis="x")
        paths.append(out / "best_cases.png")
        fig.savefig(paths[-1], dpi=100, bbox_inches="tight")
        plt.close(fig)
    return paths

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
process (``cosim.fmu.extracted_dir`` caches per process).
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

from . import interrupt
from .errors import CosimError, Interrupted, Problem, ScenarioError
from .results import atomic_write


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
    from .scenario import read_yaml_text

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


def run_case(base: str, experiment: dict, params: dict, out_dir: str) -> dict:
    """Run one case (in a worker); failures come back as ``status: failed``.

    Raises only :class:`~cosim.errors.Interrupted` (a signal in a serial sweep): the partial
    results are kept in ``out_dir`` but no ``case.json``, so a resume runs the case again.
    """
    from .errors import MetricError, SimulationError
    from .master import simulate
    from .scenario import load_scenario

    t0 = time.perf_counter()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    row = {"status": "ok", "error": "", "metrics": {}, "wall_s": 0.0, "pid": os.getpid()}
    try:
        overrides = {**{f"experiment.{k}": v for k, v in experiment.items()}, **params}
        sc = load_scenario(base, overrides=overrides)
        res = simulate(sc)
        res.write_csv(out / "results.csv")
        res.write_summary(out / "summary.json")
        row["metrics"] = dict(res.metrics)
        row["sim_wall_s"] = res.metadata["wall_time_s"]
    except (SimulationError, MetricError) as exc:
        row.update(status="failed", error=str(exc))
        if exc.result is not None:
            try:
                exc.result.write_csv(out / "results.csv")
                exc.result.write_summary(out / "summary.json")
            except CosimError as wexc:
                row["error"] += f"; {wexc}"
    except Interrupted as exc:
        # not a result: keep the partial results, mark the case to be run again, stop the sweep
        if exc.result is not None:
            try:
                exc.result.write_csv(out / "results.csv")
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


@dataclass
class SweepResult:
    """Rows in sweep order; ``ran`` and ``skipped`` count cases run now and resumed from disk."""

    rows: list[dict]
    table: Path
    ran: int
    skipped: int
    wall_s: float
    plots: list[Path] = field(default_factory=list)


def get_client(scheduler: str | None = None, n_workers: int | None = None):
    """A dask client: ``scheduler`` (or ``$COSIM_DASK_SCHEDULER``) or an embedded LocalCluster."""
    from dask.distributed import Client, LocalCluster

    address = scheduler or os.environ.get("COSIM_DASK_SCHEDULER")
    if address:
        return Client(address, timeout="20s")
    # Worker processes inherit an ignored SIGINT: Ctrl-C reaches the whole process group, and
    # this process alone handles it (stops, writes the table, shuts the cluster down). A Ctrl-C
    # while the cluster starts (a few seconds) is ignored too.
    with _sigint_ignored():
        cluster = LocalCluster(n_workers=n_workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                               dashboard_address=None, silence_logs=40)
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
    (out / "cases").mkdir(parents=True, exist_ok=True)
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
    res = SweepResult(rows, table, len(todo), len(sweep.cases) - len(todo), time.perf_counter() - t0)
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


def sweep_plots(sweep: Sweep, rows: list[dict], out: Path) -> list[Path]:
    """Each metric over the first numeric parameter, and the best cases of the first metric."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [(p, r) for p, r in zip(sweep.cases, rows) if r["status"] == "ok"]
    metric_names = sweep.metrics or sorted({m for _, r in ok for m in r["metrics"]})
    nums = [n for n in sweep.param_names if all(isinstance(p.get(n), (int, float)) for p, _ in ok)]
    paths = []
    if ok and metric_names and nums:
        x = nums[0]
        fig, axes = plt.subplots(len(metric_names), 1, figsize=(7, 2.6 * len(metric_names)), squeeze=False)
        for ax, m in zip(axes[:, 0], metric_names):
            ax.plot([p[x] for p, _ in ok], [r["metrics"][m] for _, r in ok], "o")
            ax.set_ylabel(m)
            ax.grid(alpha=0.3)
        axes[-1, 0].set_xlabel(x)
        fig.tight_layout()
        paths.append(out / "metrics_over_parameters.png")
        fig.savefig(paths[-1], dpi=100)
        plt.close(fig)
    if ok and metric_names:
        m = metric_names[0]
        best = sorted(ok, key=lambda pr: pr[1]["metrics"][m])[:10]
        fig, ax = plt.subplots(figsize=(7, 0.4 * len(best) + 1.2))
        ax.barh([", ".join(f"{k}={v}" for k, v in p.items()) for p, _ in best][::-1],
                [r["metrics"][m] for _, r in best][::-1])
        ax.set_xlabel(m)
        ax.set_title(f"best cases by {m}")
        fig.tight_layout()
        paths.append(out / "best_cases.png")
        fig.savefig(paths[-1], dpi=100)
        plt.close(fig)
    return paths

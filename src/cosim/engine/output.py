"""Writing and reading run results: CSV, Parquet (pyarrow), MAT (scipy.io), and the JSON summary.

One folder per run::

    results.csv | results.parquet | results.mat    # time [s] and every recorded variable
    summary.json                                   # metadata, metrics with units, expectations, signal stats

* **CSV**: header ``time [s],comp.var [unit],...``; values with ``precision``
  significant digits (default :data:`DEFAULT_PRECISION`, relative 1e-8; 17 keeps every
  double exactly); the time column with at least 12.
* **Parquet**: float64 columns named ``time``, ``comp.var``; units in the schema's
  field metadata (``unit``) and the run's metadata as JSON under ``cosim`` (exact).
* **MAT** (MATLAB 5, for users of the Modelica tools): variables named
  ``comp_var`` (dots are not allowed in MATLAB names), ``time``, plus ``names`` and
  ``units`` cell arrays giving the original names and units (exact).

:func:`read_run` reads any of them back into a :class:`~cosim.engine.results.RunResult`.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from ..errors import CosimError, OutputError
from .results import RunResult, atomic_write

FORMATS = ("csv", "parquet", "mat")
DEFAULT_PRECISION = 8
_HEADER = re.compile(r"^(.*) \[(.*)\]$")


class ResultsError(CosimError, ValueError):
    """A results folder or file that cannot be read (names the file and what is missing)."""

    exit_code = 2


def write_csv(result: RunResult, path: Path, precision: int = DEFAULT_PRECISION) -> Path:
    """CSV, one row per output time; ``precision`` significant digits (17: exact round trip)."""
    path = Path(path)
    if not 1 <= int(precision) <= 17:
        raise ValueError(f"precision: must be 1..17 significant digits, got {precision}")
    names = list(result.data)
    header = ",".join(["time [s]"] + [f"{n} [{result.units.get(n) or '1'}]" for n in names]) + "\n"
    cols = np.column_stack([result.time] + [result.data[n] for n in names]) if len(result.time) else \
        np.zeros((0, 1 + len(names)))
    row = ",".join([f"%.{max(12, int(precision))}g"] + [f"%.{int(precision)}g"] * (cols.shape[1] - 1)) + "\n"
    # one C-level format over the whole table: ~2x faster than numpy.savetxt's per-row loop
    body = (row * len(cols)) % tuple(cols.ravel().tolist()) if len(cols) else ""
    return atomic_write(path, lambda fh: fh.write(header + body))


def write_parquet(result: RunResult, path: Path) -> Path:
    import pyarrow as pa
    import pyarrow.parquet as pq

    fields = [pa.field("time", pa.float64(), metadata={"unit": "s"})]
    arrays = [pa.array(np.asarray(result.time, float))]
    for n, x in result.data.items():
        fields.append(pa.field(n, pa.float64(), metadata={"unit": result.units.get(n) or "1"}))
        arrays.append(pa.array(np.asarray(x, float)))
    meta = {"cosim": json.dumps({"metadata": result.metadata, "metrics": result.metrics}, default=str)}
    table = pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=meta))
    return atomic_write(path, lambda fh: pq.write_table(table, fh), mode="wb")


def _mat_name(name: str) -> str:
    return re.sub(r"\W", "_", name)


def write_mat(result: RunResult, path: Path) -> Path:
    from scipy.io import savemat

    names = list(result.data)
    mat = {"time": np.asarray(result.time, float)}
    for n in names:
        mat[_mat_name(n)] = np.asarray(result.data[n], float)
    mat["names"] = np.array(["time"] + names, dtype=object)
    mat["units"] = np.array(["s"] + [result.units.get(n) or "1" for n in names], dtype=object)
    return atomic_write(path, lambda fh: savemat(fh, mat, do_compression=False, oned_as="column"), mode="wb")


def write_run(result: RunResult, folder: Path, formats=("csv",), precision: int = DEFAULT_PRECISION,
              checks=None) -> list[Path]:
    """Write ``result`` into ``folder`` in each of ``formats``, then ``summary.json``; returns the paths.

    Every file is written all or nothing (:func:`cosim.engine.results.atomic_write`); a folder
    or file that cannot be written raises :class:`~cosim.errors.OutputError` naming it.
    """
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{folder}: cannot create the results folder ({exc.strerror or exc})") from None
    bad = [f for f in formats if f not in FORMATS]
    if bad:
        raise ValueError(f"format: must be one of {', '.join(FORMATS)}, got {', '.join(bad)}")
    paths = []
    for f in formats:
        if f == "csv":
            paths.append(write_csv(result, folder / "results.csv", precision))
        elif f == "parquet":
            paths.append(write_parquet(result, folder / "results.parquet"))
        else:
            paths.append(write_mat(result, folder / "results.mat"))
    paths.append(write_summary(result, folder / "summary.json", checks))
    return paths


def summary(result: RunResult, checks=None) -> dict:
    """JSON-able summary: metadata, metrics as ``{value, unit}``, expectations, per-signal min/max/RMS."""
    s = result.summary()
    units = result.metadata.get("metric_units", {})
    s["metrics"] = {k: {"value": v, "unit": units.get(k, "1")} for k, v in result.metrics.items()}
    if checks is not None:
        s["expectations"] = [c.to_dict() for c in checks]
    return s


def write_summary(result: RunResult, path: Path, checks=None) -> Path:
    text = json.dumps(summary(result, checks), indent=2, default=str)
    return atomic_write(Path(path), lambda fh: fh.write(text))


def _read_csv(path: Path) -> tuple[np.ndarray, dict, dict]:
    with path.open() as fh:
        header = fh.readline().rstrip("\n").split(",")
    names, units = [], {}
    for h in header:
        m = _HEADER.match(h.strip())
        n, u = (m[1], m[2]) if m else (h.strip(), "1")
        names.append(n)
        units[n] = u
    arr = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    if arr.size == 0:
        arr = np.zeros((0, len(names)))
    data = {n: arr[:, i + 1].copy() for i, n in enumerate(names[1:])}
    return arr[:, 0].copy(), data, {n: units[n] for n in names[1:]}


def _read_parquet(path: Path) -> tuple[np.ndarray, dict, dict]:
    import pyarrow.parquet as pq

    t = pq.read_table(str(path))
    units = {f.name: (f.metadata or {}).get(b"unit", b"1").decode() for f in t.schema}
    cols = {n: t.column(n).to_numpy() for n in t.column_names}
    time = cols.pop("time")
    return time, cols, {n: units[n] for n in cols}


def _read_mat(path: Path) -> tuple[np.ndarray, dict, dict]:
    from scipy.io import loadmat

    m = loadmat(str(path))
    names = [str(np.asarray(x).ravel()[0]) for x in np.asarray(m["names"]).ravel()]
    units = [str(np.asarray(x).ravel()[0]) for x in np.asarray(m["units"]).ravel()]
    data = {n: np.asarray(m[_mat_name(n)], float).ravel() for n in names[1:]}
    return np.asarray(m["time"], float).ravel(), data, dict(zip(names[1:], units[1:]))


def read_run(folder: str | Path) -> tuple[RunResult, dict]:
    """Read a run folder (Parquet, else MAT, else CSV, plus ``summary.json``); returns ``(result, summary)``.

    Raises :class:`ResultsError` naming the folder when no results file is there.
    """
    folder = Path(folder)
    readers = (("results.parquet", _read_parquet), ("results.mat", _read_mat), ("results.csv", _read_csv))
    for fname, reader in readers:
        if (folder / fname).is_file():
            try:
                time, data, units = reader(folder / fname)
            except Exception as exc:
                raise ResultsError(f"{folder / fname}: cannot read results ({type(exc).__name__}: {exc})") from None
            break
    else:
        raise ResultsError(f"{folder}: no results.parquet, results.mat or results.csv (not a cosim run folder?)")
    summ = {}
    if (folder / "summary.json").is_file():
        try:
            summ = json.loads((folder / "summary.json").read_text())
        except ValueError as exc:
            raise ResultsError(f"{folder / 'summary.json'}: malformed JSON ({exc})") from None
    metrics = {k: (v["value"] if isinstance(v, dict) else v) for k, v in summ.get("metrics", {}).items()}
    md = dict(summ.get("metadata", {}))
    md.setdefault("metric_units", {k: v.get("unit", "1") for k, v in summ.get("metrics", {}).items()
                                   if isinstance(v, dict)})
    return RunResult(time, data, units, md, metrics), summ

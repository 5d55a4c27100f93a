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

from ..errors import CosimError
from .results import RunResult, atomic_write
from .runfolder import ResultsError  # noqa: F401  (re-exported: cosim.engine.output.ResultsError)

FORMATS = ("csv", "parquet", "mat")


class FormatError(CosimError, ValueError):
    """A results format or precision that cannot be written (names the option and the value); exit 2."""

    exit_code = 2
DEFAULT_PRECISION = 8
_HEADER = re.compile(r"^(.*) \[(.*)\]$")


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


def write_files(result: RunResult, folder: Path, formats=("csv",), precision: int = DEFAULT_PRECISION,
                checks=None) -> list[Path]:
    """The data files in each of ``formats``, then ``summary.json``, into an existing ``folder``; the paths.

    Every file is written all or nothing (:func:`cosim.engine.results.atomic_write`). No manifest:
    use :func:`write_run` (or :class:`cosim.engine.runfolder.RunFolder`), which adds it.
    """
    check_formats(formats, precision)
    folder = Path(folder)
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


def check_formats(formats, precision=DEFAULT_PRECISION) -> list[str]:
    """``formats`` as a list, refused (``ValueError`` naming the option) unless each is csv, parquet or mat."""
    formats = [formats] if isinstance(formats, str) else list(formats)
    bad = [str(f) for f in formats if f not in FORMATS]
    if bad or not formats:
        raise FormatError(f"format: must be one of {', '.join(FORMATS)}, got {', '.join(bad) or 'none'}")
    if isinstance(precision, bool) or not isinstance(precision, (int, np.integer)) or not 1 <= int(precision) <= 17:
        raise FormatError(f"precision: must be 1..17 significant digits, got {precision!r}")
    return formats


def write_run(result: RunResult, folder: Path, formats=("csv",), precision: int = DEFAULT_PRECISION,
              checks=None, option: str = "") -> list[Path]:
    """Write ``result`` into ``folder`` as one run: data files, ``summary.json``, then ``manifest.json``.

    The folder is locked while written and an earlier run's files in it are replaced
    (:class:`cosim.engine.runfolder.RunFolder`). A folder or file that cannot be written raises
    :class:`~cosim.errors.OutputError` naming it.
    """
    from .runfolder import RunFolder

    formats = check_formats(formats, precision)
    with RunFolder.begin(folder, option=option, run_id=result.metadata.get("run_id"),
                         identity=result.metadata.get("identity"), scenario=result.metadata.get("scenario")) as rf:
        return rf.write(result, formats, precision, checks)


def summary(result: RunResult, checks=None) -> dict:
    """JSON-able summary: metadata, metrics as ``{value, unit}``, expectations, per-signal min/max/RMS."""
    s = result.summary()
    units = result.metadata.get("metric_units", {})
    s["metrics"] = {k: {"value": v, "unit": units.get(k, "1")} for k, v in result.metrics.items()}
    if checks is not None:
        s["expectations"] = [c.to_dict() for c in checks]
    return s


def write_summary(result: RunResult, path: Path, checks=None) -> Path:
    """``summary.json``: strict JSON (a non-finite number is ``null``; JSON has no NaN)."""
    from .runfolder import strict_json

    text = strict_json(summary(result, checks), indent=2)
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
    """Read a run folder, proven complete and unmixed first; returns ``(result, summary)``.

    :func:`cosim.engine.runfolder.verify` checks the manifest (status, every file's size and
    SHA-256, no result file of another run beside it); the results file read is the one the
    manifest lists (Parquet, else MAT, else CSV), its row count and the summary's run id are
    checked against the manifest. Raises :class:`ResultsError` naming the folder and file.
    """
    from .runfolder import SUMMARY, verify

    folder = Path(folder)
    manifest, path = verify(folder)
    reader = {"results.parquet": _read_parquet, "results.mat": _read_mat, "results.csv": _read_csv}[path.name]
    try:
        time, data, units = reader(path)
    except Exception as exc:
        raise ResultsError(f"{path}: cannot read results ({type(exc).__name__}: {exc})") from None
    try:
        summ = json.loads((folder / SUMMARY).read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise ResultsError(f"{folder / SUMMARY}: malformed JSON ({exc})") from None
    if not isinstance(summ, dict) or not isinstance(summ.get("metadata", {}), dict) \
            or not isinstance(summ.get("metrics", {}), dict):
        raise ResultsError(f"{folder / SUMMARY}: not a cosim summary (metadata and metrics must be mappings)")
    rid = manifest["run_id"]
    if summ.get("metadata", {}).get("run_id") != rid:
        raise ResultsError(f"{folder / SUMMARY}: from run {str(summ.get('metadata', {}).get('run_id'))[:12]}, "
                           f"the folder's manifest is run {rid[:12]}: the folder mixes two runs")
    if manifest.get("rows") is not None and len(time) != manifest["rows"]:
        raise ResultsError(f"{path}: {len(time)} rows, run {rid[:12]} wrote {manifest['rows']}")
    metrics = {k: (v.get("value") if isinstance(v, dict) else v) for k, v in summ.get("metrics", {}).items()}
    metrics = {k: (float("nan") if v is None else v) for k, v in metrics.items()}
    md = dict(summ.get("metadata", {}))
    md.setdefault("metric_units", {k: v.get("unit", "1") for k, v in summ.get("metrics", {}).items()
                                   if isinstance(v, dict)})
    return RunResult(time, data, units, md, metrics), summ

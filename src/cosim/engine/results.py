"""Run results: time, recorded variables, metadata; written as CSV and a JSON summary."""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import OutputError


def atomic_write(path: Path, write, mode: str = "w", **open_kw) -> Path:
    """Write ``path`` all or nothing: ``write(fh)`` fills a temporary file beside it,
    which is flushed to disk and renamed over ``path`` only when complete.

    A full disk or any other write error leaves ``path`` as it was (absent, or the
    previous complete version) and raises :class:`~cosim.errors.OutputError` naming it.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, mode, **open_kw) as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:  # incl. an interrupt: never leave the temporary file behind
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from None
        raise
    return path


def prepare_out_dir(path: Path, option: str = "--out") -> Path:
    """Create the output folder ``path`` and prove it writable, before anything runs.

    Raises :class:`~cosim.errors.OutputError` with exit code 2 (invalid input) if
    ``path`` names a file or cannot be created or written (read-only, no permission).
    """

    from .runfolder import refuse_non_folder, shown

    out = Path(path)
    label = f"{option} {shown(out)}"
    refuse_non_folder(out, label)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".cosim-write-test-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise OutputError(f"{label}: cannot write there: {exc.strerror or exc}", exit_code=2) from None
    return out


@dataclass
class RunResult:
    """Result of one run.

    Attributes
    ----------
    time : ndarray, shape (n,)
        Output times [s] (start time included).
    data : dict[str, ndarray]
        ``"component.variable" -> values``, each shape (n,).
    units : dict[str, str]
        Unit of each recorded variable (from the FMU's model description).
    metadata : dict
        Scenario name and file, algorithm, step, component FMUs with GUIDs and
        generation tools, wall time [s], steps done, status ("ok" or "failed") and
        error message.
    metrics : dict[str, float]
        Metric values (filled after the run).
    """

    time: np.ndarray
    data: dict[str, np.ndarray]
    units: dict[str, str] = field(default_factory=dict)
    metadata: dict = field(default_factory=dict)
    metrics: dict[str, float] = field(default_factory=dict)

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.data[name]
        except KeyError:
            raise KeyError(f"{name!r} was not recorded; recorded: {', '.join(self.data)}") from None

    @property
    def ok(self) -> bool:
        return self.metadata.get("status") == "ok"

    def write_csv(self, path: Path) -> Path:
        """CSV with a header ``time [s], comp.var [unit], ...`` and one row per output time."""
        path = Path(path)
        names = list(self.data)
        header = ",".join(["time [s]"] + [f"{n} [{self.units.get(n) or '1'}]" for n in names])
        cols = np.column_stack([self.time] + [self.data[n] for n in names]) if len(self.time) else \
            np.zeros((0, 1 + len(names)))
        # 17 significant digits: every double survives the round trip
        return atomic_write(path, lambda fh: np.savetxt(fh, cols, delimiter=",", header=header, comments="",
                                                        fmt="%.17g"))

    def summary(self) -> dict:
        """JSON-able summary: metadata, metrics, and per-variable min/max/RMS."""
        stats = {}
        for n, x in self.data.items():
            if len(x):
                stats[n] = {"unit": self.units.get(n) or "1", "min": float(np.min(x)), "max": float(np.max(x)),
                            "rms": float(np.sqrt(np.mean(np.square(x))))}
        return {"metadata": self.metadata, "metrics": self.metrics, "signals": stats}

    def write_summary(self, path: Path) -> Path:
        text = json.dumps(self.summary(), indent=2, default=str)
        return atomic_write(Path(path), lambda fh: fh.write(text))

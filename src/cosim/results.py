"""Run results: time, recorded variables, metadata; written as CSV and a JSON summary."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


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
        np.savetxt(path, cols, delimiter=",", header=header, comments="", fmt="%.17g")
        return path

    def summary(self) -> dict:
        """JSON-able summary: metadata, metrics, and per-variable min/max/RMS."""
        stats = {}
        for n, x in self.data.items():
            if len(x):
                stats[n] = {"unit": self.units.get(n) or "1", "min": float(np.min(x)), "max": float(np.max(x)),
                            "rms": float(np.sqrt(np.mean(np.square(x))))}
        return {"metadata": self.metadata, "metrics": self.metrics, "signals": stats}

    def write_summary(self, path: Path) -> Path:
        path = Path(path)
        path.write_text(json.dumps(self.summary(), indent=2, default=str))
        return path

"""Measured damper-rig data: native CSV or any CSV described by a dataset card YAML.

Native CSV: header ``time, displacement, velocity, voltage, force`` (s, m, m/s, V, N),
optional ``temperature`` (K). A dataset card (see
``../shared/data/dyke-mr-damper/dataset.yaml``) names the file, maps project quantities
to its columns and gives each column's unit; values are converted to SI with pint.

Checks, each a :class:`DataError` naming the file, column and row: missing columns,
non-numeric values and NaNs, unknown or wrong-dimension units, non-monotonic time.
Sign convention as the project's: displacement and velocity positive in compression,
force positive when it resists compression (the card must say so if it differs).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from ..errors import CosimError

#: fewest data rows a record may have: a filter, a fit and a held-out part need more than a few
MIN_ROWS = 10

QUANTITIES = {"time": "s", "displacement": "m", "velocity": "m/s", "voltage": "V", "force": "N"}
OPTIONAL = {"temperature": "K"}


class DataError(CosimError, ValueError):
    """Invalid measured data (names file, column, row)."""

    exit_code = 2


@dataclass
class RigData:
    """Rig measurements in SI, each shape (n,): ``t`` [s], ``q`` [m], ``v`` [m/s], ``u`` [V], ``F`` [N]."""

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    u: np.ndarray
    F: np.ndarray
    T: np.ndarray | None = None
    source: str = ""
    meta: dict = field(default_factory=dict)

    @property
    def fs(self) -> float:
        return (len(self.t) - 1) / (self.t[-1] - self.t[0])

    def resample(self, fs: float, cutoff: float | None = None) -> "RigData":
        """Uniform grid at ``fs`` [Hz]: zero-phase Butterworth low-pass (``cutoff``, default 0.4 fs) then
        linear interpolation. Suitable for data band-limited below the cutoff."""
        from scipy.signal import butter, filtfilt

        fs0 = self.fs
        cutoff = cutoff or 0.4 * fs
        t_new = self.t[0] + np.arange(int(np.floor((self.t[-1] - self.t[0]) * fs)) + 1) / fs

        def rs(x):
            if x is None:
                return None
            if cutoff < 0.5 * fs0:
                b, a = butter(4, cutoff / (0.5 * fs0))
                x = filtfilt(b, a, x)
            return np.interp(t_new, self.t, x)

        u_new = np.interp(t_new, self.t, self.u)  # the command is piecewise constant: no filtering
        return RigData(t_new, rs(self.q), rs(self.v), u_new, rs(self.F), rs(self.T), self.source,
                       {**self.meta, "resampled_hz": fs, "lowpass_hz": cutoff})

    def window(self, t0: float, t1: float) -> "RigData":
        sel = (self.t >= t0) & (self.t <= t1)
        T = self.T[sel] if self.T is not None else None
        return RigData(self.t[sel], self.q[sel], self.v[sel], self.u[sel], self.F[sel], T, self.source, self.meta)


def _read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    try:
        with path.open() as fh:
            header = fh.readline()
    except OSError as exc:
        raise DataError(f"{path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError as exc:
        raise DataError(f"{path}: not a text CSV file (invalid UTF-8 at byte {exc.start} of the header)") from None
    names = [h.strip().strip('"').strip() for h in header.strip().split(",")]
    import warnings

    try:  # numpy's C reader: fast and lean (2 M rows in ~0.1 GB); anything irregular goes the careful way
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            arr = np.loadtxt(path, delimiter=",", skiprows=1, dtype=float, ndmin=2)
        if arr.shape[1] != len(names):
            raise ValueError("column count differs from the header")
        return names, arr
    except (ValueError, IndexError):
        pass
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # "empty input file": reported below as 0 rows
            arr = np.genfromtxt(path, delimiter=",", skip_header=1, dtype=float, invalid_raise=True)
    except ValueError as exc:
        raise DataError(f"{path}: malformed CSV: {exc}") from None
    if arr.ndim == 1:
        arr = arr[None, :] if arr.size else np.zeros((0, len(names)))
    return names, arr


def load_rig_data(path: str | Path) -> RigData:
    """Load a native CSV or a dataset card (``.yaml``/``.yml``); see the module docstring."""
    path = Path(path)
    if not path.exists():
        raise DataError(f"{path}: no such file")
    if path.suffix in (".yaml", ".yml"):
        try:
            card = yaml.safe_load(path.read_text())
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            raise DataError(f"{path}:{mark.line + 1 if mark else '?'}: malformed YAML") from None
        if not isinstance(card, dict) or not {"file", "columns", "units"} <= set(card):
            raise DataError(f"{path}: a dataset card needs 'file', 'columns' and 'units'")
        csv_path = path.parent / card["file"]
        columns, units = dict(card["columns"]), dict(card["units"])
        meta = {"card": str(path), "name": card.get("name"), "description": card.get("description")}
    else:
        csv_path = path
        columns = {q: q for q in list(QUANTITIES) + list(OPTIONAL)}
        units = {**QUANTITIES, **OPTIONAL}
        meta = {}
    names, arr = _read_csv(csv_path)
    from ..engine.units import unit_factor

    out = {}
    for qty, si in {**QUANTITIES, **OPTIONAL}.items():
        col = columns.get(qty)
        if col is None or col not in names:
            if qty in OPTIONAL:
                continue
            raise DataError(f"{csv_path}: missing column for {qty} (expected {col!r}; columns: {', '.join(n for n in names if n)})")
        x = arr[:, names.index(col)]
        bad = np.flatnonzero(~np.isfinite(x))
        if len(bad):
            raise DataError(f"{csv_path}: column {col!r} ({qty}) has a missing or non-numeric value at row {bad[0] + 2}")
        unit = units.get(qty, si)
        try:
            gain, offset = unit_factor(unit, si)
        except ValueError:
            raise DataError(f"{path}: unit {unit!r} of {qty} (column {col!r}) is unknown or not convertible to {si}") from None
        out[qty] = x * gain + offset
    t = out["time"]
    d = np.diff(t)
    if np.any(d <= 0):
        i = int(np.flatnonzero(d <= 0)[0])
        raise DataError(f"{csv_path}: time is not increasing at row {i + 3} (t={t[i + 1]} after t={t[i]})")
    if len(t) < MIN_ROWS:
        raise DataError(f"{csv_path}: {len(t)} data row{'s' if len(t) != 1 else ''}; at least {MIN_ROWS} are needed")
    return RigData(t, out["displacement"], out["velocity"], out["voltage"], out["force"], out.get("temperature"),
                   str(path), meta)

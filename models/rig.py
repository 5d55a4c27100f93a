"""Damper test rig: imposed stroke, stroke velocity and control voltage (study section 2, appendix C).

Stroke modes (``q`` positive in compression, about a mid position ``q0``):

* ``sine`` (VDA test, eccentric drive): ``q = q0 + A sin(w t)``, ``v = A w cos(w t)``,
  ``w = 2 pi rpm / 60``; amplitude ``A = hub``, as in the study's appendix C (its
  warming energy ``E = 333 pi^2 rpm hub^2`` is ``pi c w A^2`` with ``A = hub``), so at
  hub 0.1 m and 25 rpm the peak velocity is 0.26 m/s;
* ``constant_velocity``: ``v = v0`` after a smooth ramp of ``ramp`` seconds (cosine
  blend), ``q = q0 + int v dt``;
* ``csv``: replay of a file with columns ``time, displacement, velocity, voltage`` (s,
  m, m/s, V), linearly interpolated.

Voltage: ``u0`` until ``t_step``, then ``u1`` (voltage step tests), or from the CSV.
"""
from __future__ import annotations

import csv
import math
from bisect import bisect_right
from pathlib import Path


class Rig:
    def __init__(self, mode: str = "sine", hub: float = 0.05, rpm: float = 100.0, v0: float = 0.1,
                 ramp: float = 0.02, q0: float = 0.0, u0: float = 1.5, u1: float = 1.5, t_step: float = -1.0,
                 csv_file: str = ""):
        if mode not in ("sine", "constant_velocity", "csv"):
            raise ValueError(f"rig mode: must be sine, constant_velocity or csv, got {mode!r}")
        if mode == "sine" and not (hub > 0 and rpm > 0):
            raise ValueError(f"rig sine: hub and rpm must be > 0, got hub={hub}, rpm={rpm}")
        self.mode, self.hub, self.rpm, self.v0, self.ramp, self.q0 = mode, hub, rpm, v0, ramp, q0
        self.u0, self.u1, self.t_step = u0, u1, t_step
        if mode == "csv":
            self._load(csv_file)

    def _load(self, path):
        path = Path(path)
        if not path.is_file():
            raise ValueError(f"rig csv_file: no such file {str(path)!r}")
        cols = {"time": [], "displacement": [], "velocity": [], "voltage": []}
        with path.open(newline="") as fh:
            r = csv.DictReader(fh)
            missing = [c for c in cols if c not in (r.fieldnames or [])]
            if missing:
                raise ValueError(f"rig csv_file {path}: missing columns {missing}")
            for i, row in enumerate(r, start=2):
                try:
                    for c in cols:
                        cols[c].append(float(row[c]))
                except (TypeError, ValueError):
                    raise ValueError(f"rig csv_file {path}:{i}: non-numeric value in {row}") from None
        self._t = cols["time"]
        self._cols = cols

    def _interp(self, name, t):
        ts = self._t
        i = min(max(bisect_right(ts, t) - 1, 0), len(ts) - 2)
        y = self._cols[name]
        return y[i] + (y[i + 1] - y[i]) * (t - ts[i]) / (ts[i + 1] - ts[i])

    def state(self, t: float) -> tuple[float, float, float]:
        """``(q [m], v [m/s], u [V])`` at time ``t`` [s]."""
        if self.mode == "csv":
            return self._interp("displacement", t), self._interp("velocity", t), self._interp("voltage", t)
        u = self.u1 if 0.0 <= self.t_step <= t else self.u0
        if self.mode == "sine":
            A, w = self.hub, 2 * math.pi * self.rpm / 60.0
            return self.q0 + A * math.sin(w * t), A * w * math.cos(w * t), u
        T = self.ramp
        if T > 0 and t < T:
            s = t / T
            v = self.v0 * 0.5 * (1 - math.cos(math.pi * s))
            q = self.q0 + self.v0 * 0.5 * (t - T / math.pi * math.sin(math.pi * s))
        else:
            v = self.v0
            q = self.q0 + self.v0 * (0.5 * T + (t - T))
        return q, v, u

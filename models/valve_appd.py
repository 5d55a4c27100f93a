"""The valve as measured (study App. D): second order with dead time, scheduled on the operating point.

**The table.** App. D of the study gives ``tau``, ``zeta`` and ``t_d`` of [42], fitted by
the study to control-voltage step tests at constant stroke velocity. There are six switch
directions (hard->soft, soft->hard, hard->medium, medium->hard, medium->soft, soft->medium),
five velocities (0.052, 0.13, 0.26, 0.52, 1.0 m/s), and compression and rebound, which
makes 60 cells. :data:`DATA_FILE` (``models/data/appendix_d.csv``) is the project's copy of
that table (``../shared/data/appendix_d.csv``; provenance in ``models/data/README.md``).
It is read once, at import, into :data:`CELLS`: one :class:`Cell` per row, with the
printed values, the study's footnote (``mark``) and our transcription note. The table
forms built from it are:

* :data:`APPENDIX_D`: ``{(switch, stroke): (tau, zeta, t_d)}``, each a 5-tuple over
  :data:`V_APPD`, as printed (the outlier included), with ``None`` in the four cells
  that have no fit;
* :data:`MARKS`: the footnotes in the same shape (``None``, ``"offset"``,
  ``"first_order_like"`` or ``"rough"``). They are data only and do not change the
  dynamics: an ``offset`` cell's steady-state offset was removed by the study before
  fitting, the ``first_order_like`` cell (1.0 m/s rebound H->S) is used with its printed
  second-order values, and a ``rough`` cell is as good as the study's estimate;
* :data:`FILLED`: what the valve uses, built by the two rules below.

**Empty cells** (0.13 m/s H->M compression and rebound, 1.0 m/s M->H compression and
rebound; the printed ``zeta = 0`` there is not a fit and is ignored). Each of ``tau``,
``zeta`` and ``t_d`` of a row (one switch, one stroke) is interpolated over the velocities
where that row has a value, with the same rule as the velocity schedule below. So an
interior empty cell (0.13 m/s) is the linear interpolation in ``|v|`` between the row's
0.052 and 0.26 m/s cells, and an empty cell at the end of the range (1.0 m/s) takes
the row's 0.52 m/s cell. The rule uses only the row itself. No other switch or stroke is
borrowed, because the table shows no switch-to-switch or stroke-to-stroke ratio that
holds across velocities. See :func:`fill_blanks`.

**The outlier.** 0.13 m/s rebound M->S prints ``tau = 0.035 s``. That is ten times its
row neighbours (4.0 ms at 0.052 m/s, 3.5 ms at 0.26 m/s) and its compression mirror
(3.0 ms), and the study itself calls it an outlier. By default
(``outlier="interpolate"``) that one ``tau`` is treated as an empty cell, which gives
``0.004 + 0.375 (0.0035 - 0.004) = 3.81 ms``. The cell's ``zeta = 0.6`` and ``t_d = 0``
are in line with the row and are kept. ``outlier="as_printed"`` keeps the printed
0.035 s instead. That makes M->S rebound between 0.052 and 0.26 m/s up to ten times
slower. See :func:`appendix_d_table`.

**Scheduling.** At each step the parameters are looked up for:

* the stroke velocity ``|v|``: linear in ``|v|`` between the five tabulated velocities,
  clamped outside ``[0.052, 1.0] m/s`` (so at ``v -> 0`` the valve keeps the 0.052 m/s
  cell, and above 1.0 m/s the 1.0 m/s cell);
* the stroke direction: compression for ``v >= 0``, rebound for ``v < 0``;
* the switch direction, from the sign of the change of the commanded setting ``v_sc``
  (:func:`classify_switch`). A switch is registered when the command has moved by more
  than ``dv_switch`` (default 0.02) from the command at the last registered switch (the
  anchor). Its source and target are the levels S (0), M (0.6, the 2 V medium setting)
  and H (1, 3.235 V clipped by [40]) nearest to the anchor and to the new command. If
  both are the same level, the next level in the direction of the change is the target
  (up from S: S->M; up from M or H: M->H; down from H: H->M; down from M or S: M->S).
  Before the first switch the valve uses ``initial_switch`` (default ``SH``).

**Dynamics.** With the looked-up parameters held over a step, the valve is [42]
``tau^2 f'' + 2 zeta tau f' + f = v_sc(t - t_d)``. It is integrated exactly (the
closed-form under-damped solution; ``zeta < 1`` in every cell) over the pieces of the
delayed command that fall inside the step. The dead time is a variable transport delay
whose read time never runs backwards. Over a step ``[t, t + h]`` the valve receives the
command history over ``[t_read, max(t_read, t + h - t_d)]``, mapped linearly onto the
step. When ``t_d`` is constant this is exactly ``v_sc(t - t_d)``. When the dead time
grows, the valve holds its last input. When it shrinks, the inputs in flight are
delivered faster, and none is skipped or replayed. At a constant velocity and after one
switch, the response is therefore the table cell's [42] step response exactly
(``tests/test_valve_appd.py`` identifies every filled cell from it).

``docs/appendix-d-valve.md`` has the table, the rules and what the study says.
"""
from __future__ import annotations

import csv
import math
from bisect import bisect_right
from collections import deque
from dataclasses import dataclass
from pathlib import Path

#: The project's copy of the study's App. D table (read at import).
DATA_FILE = Path(__file__).resolve().parent / "data" / "appendix_d.csv"
SWITCHES: tuple[str, ...] = ("HS", "SH", "HM", "MH", "MS", "SM")
SWITCH_NAMES = {"HS": "hard->soft", "SH": "soft->hard", "HM": "hard->medium", "MH": "medium->hard",
                "MS": "medium->soft", "SM": "soft->medium"}
DIRECTIONS: tuple[str, ...] = ("compression", "rebound")
#: The study's footnotes on cells (``mark`` column).
MARK_NAMES = {"offset": "an offset between f_d and f_sim, removed by adjusting v",
              "first_order_like": "not second-order behaviour, it seems first order",
              "rough": "disturbances too large, a rough estimate"}
#: Setting levels of the switch classification: soft 0.5 V, medium 2 V, hard >= 3 V (v_sc of [40]).
LEVELS = {"S": 0.0, "M": 0.6, "H": 1.0}
#: The study's one outlier: ``(switch, stroke, velocity [m/s], column)``.
OUTLIER = ("MS", "rebound", 0.13, "tau")
OUTLIER_RULES = ("interpolate", "as_printed")
_COLUMNS = ("velocity_m_s", "stroke", "switch", "tau_s", "zeta", "t_d_s", "mark", "note")


@dataclass(frozen=True)
class Cell:
    """One cell of App. D as printed: ``tau`` [s], ``zeta`` [-], ``t_d`` [s] (``None`` when there is no fit)."""

    v: float
    stroke: str
    switch: str
    tau: float | None
    zeta: float | None
    t_d: float | None
    mark: str | None
    note: str
    line: int

    @property
    def filled(self) -> bool:
        return self.tau is not None


def _number(text: str, where: str, name: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise ValueError(f"{where}: {name}: must be a number, got {text!r}") from None
    if not math.isfinite(x):
        raise ValueError(f"{where}: {name}: must be finite, got {text!r}")
    return x


def load_table(path: str | Path = DATA_FILE) -> tuple[tuple[float, ...], tuple[Cell, ...]]:
    """Read an App. D table in the format of :data:`DATA_FILE`: ``(velocities, cells)``.

    Every (velocity, stroke, switch) combination must occur exactly once. A cell has either
    all three of ``tau_s``, ``zeta`` and ``t_d_s`` (``tau > 0``, ``0 < zeta < 1``,
    ``t_d >= 0``) or none of them. ``mark`` is empty or one of :data:`MARK_NAMES`.
    Errors are ``ValueError`` naming ``file:line``, the column and the value.
    """
    path = Path(path)
    cells: list[Cell] = []
    seen: dict[tuple, int] = {}
    with open(path, newline="", encoding="utf-8") as fh:
        rows = csv.reader(fh)
        header = next(rows, None)
        if header is None or tuple(h.strip() for h in header) != _COLUMNS:
            raise ValueError(f"{path.name}:1: header must be {','.join(_COLUMNS)}, got {','.join(header or [])!r}")
        for lineno, row in enumerate(rows, start=2):
            if not row or not "".join(row).strip():
                continue
            where = f"{path.name}:{lineno}"
            if len(row) != len(_COLUMNS):
                raise ValueError(f"{where}: expected {len(_COLUMNS)} columns, got {len(row)}")
            vs, stroke, sw, tau_s, zeta_s, td_s, mark, note = (x.strip() for x in row)
            v = _number(vs, where, "velocity_m_s")
            if not v > 0:
                raise ValueError(f"{where}: velocity_m_s: must be > 0 m/s, got {vs}")
            if stroke not in DIRECTIONS:
                raise ValueError(f"{where}: stroke: must be compression or rebound, got {stroke!r}")
            code = sw.replace("->", "")
            if code not in SWITCHES or "->" not in sw:
                raise ValueError(f"{where}: switch: must be one of "
                                 f"{', '.join(s[0] + '->' + s[1] for s in SWITCHES)}, got {sw!r}")
            given = [x != "" for x in (tau_s, zeta_s, td_s)]
            if any(given) and not all(given):
                raise ValueError(f"{where}: tau_s, zeta, t_d_s: give all three or none (no fit), "
                                 f"got {tau_s!r}, {zeta_s!r}, {td_s!r}")
            tau = zeta = td = None
            if all(given):
                tau, zeta, td = (_number(x, where, n) for x, n in ((tau_s, "tau_s"), (zeta_s, "zeta"), (td_s, "t_d_s")))
                if not tau > 0:
                    raise ValueError(f"{where}: tau_s: must be > 0 s, got {tau_s}")
                if not 0 < zeta < 1:
                    raise ValueError(f"{where}: zeta: must be in (0, 1) (under-damped [42]), got {zeta_s}")
                if not td >= 0:
                    raise ValueError(f"{where}: t_d_s: must be >= 0 s, got {td_s}")
            if mark and mark not in MARK_NAMES:
                raise ValueError(f"{where}: mark: must be empty or one of {', '.join(MARK_NAMES)}, got {mark!r}")
            key = (v, stroke, code)
            if key in seen:
                raise ValueError(f"{where}: cell {vs} m/s {stroke} {sw} repeats line {seen[key]}")
            seen[key] = lineno
            cells.append(Cell(v, stroke, code, tau, zeta, td, mark or None, note, lineno))
    velocities = tuple(sorted({c.v for c in cells}))
    if len(velocities) < 2:
        raise ValueError(f"{path.name}: need cells at two or more velocities, got {len(velocities)}")
    for v in velocities:
        for d in DIRECTIONS:
            for sw in SWITCHES:
                if (v, d, sw) not in seen:
                    raise ValueError(f"{path.name}: cell {v} m/s {d} {sw[0]}->{sw[1]} is missing")
    return velocities, tuple(cells)


#: Tabulated stroke velocities [m/s] and the table's cells, from :data:`DATA_FILE`.
V_APPD, CELLS = load_table()


def _as_table(cells, velocities, attr):
    by = {(c.switch, c.stroke, c.v): c for c in cells}
    return {(sw, d): tuple(getattr(by[(sw, d, v)], attr) for v in velocities) for sw in SWITCHES for d in DIRECTIONS}


#: App. D as printed: ``APPENDIX_D[(switch, stroke)] = (tau [s], zeta [-], t_d [s])``, each a tuple over
#: :data:`V_APPD`; ``None`` = no fit. The outlier is as printed.
APPENDIX_D: dict[tuple[str, str], tuple[tuple, tuple, tuple]] = {
    k: (tau, zeta, td) for (k, tau), zeta, td in zip(_as_table(CELLS, V_APPD, "tau").items(),
                                                     _as_table(CELLS, V_APPD, "zeta").values(),
                                                     _as_table(CELLS, V_APPD, "t_d").values())}
#: The study's footnotes, same shape as one column of :data:`APPENDIX_D`: ``MARKS[(switch, stroke)][i]``.
MARKS: dict[tuple[str, str], tuple] = _as_table(CELLS, V_APPD, "mark")


def appendix_d_table(outlier: str = "interpolate") -> dict:
    """App. D as printed, with the outlier rule applied: ``"interpolate"`` blanks the outlier's ``tau``
    (so :func:`fill_blanks` fills it like an empty cell), ``"as_printed"`` keeps 0.035 s."""
    if outlier not in OUTLIER_RULES:
        raise ValueError(f"outlier: must be one of {', '.join(OUTLIER_RULES)}, got {outlier!r}")
    table = dict(APPENDIX_D)
    if outlier == "interpolate":
        sw, d, v, col = OUTLIER
        c = ("tau", "zeta", "t_d").index(col)
        i = V_APPD.index(v)
        cols = [list(x) for x in table[(sw, d)]]
        cols[c][i] = None
        table[(sw, d)] = tuple(tuple(x) for x in cols)
    return table


def _interp(xs, ys, x):
    """Linear interpolation in ``x`` through the points ``(xs, ys)`` (``xs`` increasing), clamped at the ends."""
    if x <= xs[0]:
        return ys[0]
    if x >= xs[-1]:
        return ys[-1]
    i = bisect_right(xs, x) - 1
    w = (x - xs[i]) / (xs[i + 1] - xs[i])
    return ys[i] + w * (ys[i + 1] - ys[i])


def fill_blanks(table: dict | None = None, velocities: tuple[float, ...] = V_APPD) -> dict:
    """The table with every blank (``None``) filled by the empty-cell rule (module docstring).

    Each column of each row is interpolated linearly in ``|v|`` over the velocities where that
    row has a value, clamped outside them. ``table`` defaults to :func:`appendix_d_table` ``()``
    (the outlier interpolated).
    """
    table = appendix_d_table() if table is None else table
    out = {}
    for key, cols in table.items():
        new_cols = []
        for c, col in enumerate(cols):
            if len(col) != len(velocities):
                raise ValueError(f"appendix D: row {key} column {c}: {len(col)} values for {len(velocities)} velocities")
            pts = [(v, x) for v, x in zip(velocities, col) if x is not None]
            if not pts:
                raise ValueError(f"appendix D: row {key} column {c} has no value at all")
            xs, ys = [p[0] for p in pts], [p[1] for p in pts]
            new_cols.append(tuple(x if x is not None else _interp(xs, ys, v) for v, x in zip(velocities, col)))
        out[key] = tuple(new_cols)
    return out


#: What the valve uses by default: empty cells and the outlier's ``tau`` filled by the rules above.
FILLED = fill_blanks()


def classify_switch(anchor: float, target: float) -> str:
    """Switch direction (``"HS"``, ``"SH"``, ...) of a command change from ``anchor`` to ``target`` (v_sc)."""
    def nearest(x):
        return min(LEVELS, key=lambda k: abs(LEVELS[k] - x))

    a, b = nearest(anchor), nearest(target)
    up = target > anchor
    if a == b:
        if up:
            a, b = ("S", "M") if a == "S" else ("M", "H")
        else:
            a, b = ("M", "S") if a == "S" else ("H", "M") if a == "H" else ("M", "S")
    elif (LEVELS[b] > LEVELS[a]) != up:  # cannot happen for nearest levels, kept for safety
        a, b = b, a
    return a + b


def schedule(switch: str, v: float, table: dict | None = None) -> tuple[float, float, float]:
    """``(tau [s], zeta [-], t_d [s])`` for a switch direction at stroke velocity ``v`` [m/s].

    Compression for ``v >= 0``, rebound for ``v < 0``; linear in ``|v|`` between the cells of
    :data:`V_APPD`, clamped outside. ``table`` is a filled table (default :data:`FILLED`).
    """
    tab = FILLED if table is None else table
    if switch not in SWITCHES:
        raise ValueError(f"switch: must be one of {', '.join(SWITCHES)}, got {switch!r}")
    cols = tab[(switch, "compression" if v >= 0.0 else "rebound")]
    s = abs(v)
    return tuple(_interp(V_APPD, c, s) for c in cols)


def cells_at(switch: str, v: float) -> tuple[tuple[Cell, float], ...]:
    """The printed cells that :func:`schedule` blends at ``v``, with their weights (1 or 2 cells).

    Use it to see the footnotes (``Cell.mark``) and notes behind a scheduled value.
    """
    if switch not in SWITCHES:
        raise ValueError(f"switch: must be one of {', '.join(SWITCHES)}, got {switch!r}")
    d = "compression" if v >= 0.0 else "rebound"
    by = {c.v: c for c in CELLS if c.switch == switch and c.stroke == d}
    s = abs(v)
    if s <= V_APPD[0]:
        return ((by[V_APPD[0]], 1.0),)
    if s >= V_APPD[-1]:
        return ((by[V_APPD[-1]], 1.0),)
    i = bisect_right(V_APPD, s) - 1
    w = (s - V_APPD[i]) / (V_APPD[i + 1] - V_APPD[i])
    return tuple((by[V_APPD[j]], wj) for j, wj in ((i, 1.0 - w), (i + 1, w)) if wj > 0.0)


def propagate(f: float, df: float, u: float, d: float, tau: float, zeta: float) -> tuple[float, float]:
    """Exact solution of [42] after ``d`` [s] with input ``u`` held, from ``(f, df)``; ``zeta < 1``."""
    if d <= 0.0:
        return f, df
    wn = 1.0 / tau
    sg = zeta * wn
    wd = wn * math.sqrt(1.0 - zeta * zeta)
    E = math.exp(-sg * d)
    c = math.cos(wd * d)
    s = math.sin(wd * d)
    e0 = f - u
    return (u + E * ((c + sg / wd * s) * e0 + s / wd * df),
            E * (-wn * wn / wd * s * e0 + (c - sg / wd * s) * df))


class AppendixDValve:
    """Valve with App. D parameters scheduled on ``|v|``, stroke and switch direction.

    Same interface as :class:`models.valve.Valve` (``reset(v_sc0)``, ``step(v_sc, h)``,
    attributes ``f``, ``df``), plus the stroke velocity ``v`` [m/s] as an attribute set
    by the damper before each step. After a step, ``switch``, ``tau``, ``zeta`` and
    ``t_d`` hold the parameters used.

    Parameters
    ----------
    dv_switch : float
        Command change [-] that registers a new switch (module docstring).
    initial_switch : str
        Switch direction used before the first registered switch.
    table : dict, optional
        A table in the shape of :data:`APPENDIX_D` (``None`` = blank, filled by
        :func:`fill_blanks`); default: the study's, with ``outlier`` applied.
    outlier : {"interpolate", "as_printed"}
        What to do with the study's outlier (module docstring); only for the default table.
    """

    needs_velocity = True

    def __init__(self, dv_switch: float = 0.02, initial_switch: str = "SH", table: dict | None = None,
                 outlier: str = "interpolate"):
        if not dv_switch > 0:
            raise ValueError(f"dv_switch: must be > 0, got {dv_switch}")
        if initial_switch not in SWITCHES:
            raise ValueError(f"initial_switch: must be one of {', '.join(SWITCHES)}, got {initial_switch!r}")
        if outlier not in OUTLIER_RULES:
            raise ValueError(f"outlier: must be one of {', '.join(OUTLIER_RULES)}, got {outlier!r}")
        self.dv_switch = dv_switch
        self.initial_switch = initial_switch
        self.outlier = outlier
        if table is not None:
            self.table = fill_blanks(table)
        else:
            self.table = FILLED if outlier == "interpolate" else fill_blanks(appendix_d_table(outlier))
        self.v = 0.0
        self.reset(0.0)

    def reset(self, v_sc0: float) -> None:
        self.f = float(v_sc0)
        self.df = 0.0
        self.anchor = float(v_sc0)
        self.switch = self.initial_switch
        self._t = 0.0
        self._t_read = None
        self._hist = deque([(-math.inf, float(v_sc0))])  # (start time, held command), oldest first
        self.tau, self.zeta, self.t_d = schedule(self.switch, self.v, self.table)

    def step(self, v_sc: float, h: float) -> float:
        """Advance ``h`` [s] with the scaled voltage ``v_sc`` held and ``self.v`` the stroke velocity."""
        if abs(v_sc - self.anchor) > self.dv_switch:
            self.switch = classify_switch(self.anchor, v_sc)
            self.anchor = v_sc
        tau, zeta, t_d = schedule(self.switch, self.v, self.table)
        self.tau, self.zeta, self.t_d = tau, zeta, t_d
        t = self._t
        hist = self._hist
        if hist[-1][1] != v_sc:
            hist.append((t, float(v_sc)))
        a = t - t_d if self._t_read is None else self._t_read
        b = max(a, t + h - t_d)
        f, df = self.f, self.df
        tol = 1e-9 * h
        if b - a <= tol:  # dead time grew by a step or more: hold the last input delivered
            f, df = propagate(f, df, self._value_at(a), h, tau, zeta)
            b = a
        else:
            scale = h / (b - a)
            s = a
            # index of the piece holding s
            k = len(hist) - 1
            while k > 0 and hist[k][0] > s + tol:
                k -= 1
            while s < b - tol:
                end = hist[k + 1][0] if k + 1 < len(hist) else math.inf
                e = min(b, end)
                f, df = propagate(f, df, hist[k][1], (e - s) * scale, tau, zeta)
                s = e
                k += 1
            # drop pieces that end before the read time
            while len(hist) > 1 and hist[1][0] <= b + tol:
                hist.popleft()
        self.f, self.df = f, df
        self._t_read = b
        self._t = t + h
        return f

    def _value_at(self, s: float) -> float:
        val = self._hist[0][1]
        for t0, x in self._hist:
            if t0 <= s + 1e-12:
                val = x
            else:
                break
        return val

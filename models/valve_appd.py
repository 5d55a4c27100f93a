"""The valve as measured (study App. D): second order with dead time, scheduled on the operating point.

**What this table is.** App. D of the study tabulates ``tau``, ``zeta`` and ``t_d`` of
[42] fitted to voltage-step tests: six switch directions (hard->soft, soft->hard,
hard->medium, medium->hard, medium->soft, soft->medium) at five constant stroke
velocities (0.052, 0.13, 0.26, 0.52, 1.0 m/s), in compression and in rebound. **Our
copy of the study does not contain the cells**, only their ranges and trends (design
note §3, §6.6): ``tau`` 0.002-0.016 s with one outlier of 0.035 s, ``zeta`` 0.33-0.85,
``t_d`` 0-0.021 s; steps into hard are slower and carry longer dead times; the valve is
slow below about 0.1 m/s, because the oil pressure that drives it is small.
:data:`APPENDIX_D` is therefore **our reconstruction**, consistent with every one of
those statements (checked in ``tests/test_valve_appd.py``), not the measured cells:

* into hard (S->H, M->H) is the slowest family, with the outlier ``tau = 0.035 s`` and
  the longest dead time ``t_d = 0.021 s`` at soft->hard, compression, 0.052 m/s;
* out of hard (H->S, H->M) is the fastest, down to ``tau = 0.002 s`` and ``t_d = 0``
  at 1.0 m/s;
* soft<->medium lies between;
* every parameter falls monotonically with velocity (time constant, dead time and damping
  ratio largest at 0.052 m/s), so the valve is slow below 0.1 m/s;
* rebound is slightly faster than compression at the same velocity (the rebound
  pressure is higher, the study's curves being 3x stiffer in rebound);
* the nominal preset of [42] (4.2 ms, 0.63, 2.9 ms) is a mid-table value.

**Blank cells.** The measured appendix has cells that could not be fitted (the rig did
not reach the velocity at that setting, or the step was unreadable). We keep two blank
cells (``None``) where such gaps are plausible (medium->hard rebound at 1.0 m/s: the
force limit of the rig; medium->soft rebound at 0.052 m/s: a step too small to read),
and fill every blank by one rule, :func:`fill_blanks`:

1. an interior blank (known neighbours on both sides in velocity) is interpolated
   linearly in ``ln |v|`` between them;
2. a blank at an end of the velocity range takes its neighbour's value times the ratio
   of the same two velocities in the *other stroke direction of the same switch*
   (the velocity trend is borrowed from the mirror row);
3. if the mirror cell is blank too, the neighbour's value is held.

**Scheduling.** At each step the parameters are looked up for

* the stroke velocity ``|v|``: linear in ``ln |v|`` between the five tabulated
  velocities, held outside ``[0.052, 1.0] m/s`` (so at ``v -> 0`` the valve keeps the
  slow 0.052 m/s cell);
* the stroke direction: compression for ``v >= 0``, rebound for ``v < 0``;
* the switch direction, from the sign of the change of the commanded setting
  ``v_sc`` (:func:`classify_switch`): a switch is registered when the command has moved by
  more than ``dv_switch`` (default 0.02) from the command at the last registered switch
  (the anchor); its source and target are the levels S (0), M (0.6, the 2 V medium
  setting), H (1) nearest to the anchor and the new command; if both are the same level,
  the next level in the direction of the change is the target (up from S or M: S->M,
  M->H; up from H: M->H; down from H or M: H->M, M->S; down from S: M->S). Before the
  first switch the valve uses ``initial_switch`` (default ``SH``, the slowest family).

**Dynamics.** With the looked-up parameters held over a step, the valve is [42]
``tau^2 f'' + 2 zeta tau f' + f = v_sc(t - t_d)``, integrated exactly (closed-form
under-damped solution, ``zeta < 1`` in every cell) over the pieces of the delayed
command that fall inside the step. The dead time is a variable transport delay whose
read time never runs backwards: over a step ``[t, t + h]`` the valve receives the
command history over ``[t_read, max(t_read, t + h - t_d)]``, mapped linearly onto the
step (when ``t_d`` is constant this is exactly ``v_sc(t - t_d)``; when the dead time
grows the valve holds its last input, when it shrinks the inputs in flight are
delivered faster, none is skipped or replayed).
"""
from __future__ import annotations

import math
from bisect import bisect_right
from collections import deque

#: Tabulated stroke velocities [m/s].
V_APPD: tuple[float, ...] = (0.052, 0.13, 0.26, 0.52, 1.0)
SWITCHES: tuple[str, ...] = ("HS", "SH", "HM", "MH", "MS", "SM")
SWITCH_NAMES = {"HS": "hard->soft", "SH": "soft->hard", "HM": "hard->medium", "MH": "medium->hard",
                "MS": "medium->soft", "SM": "soft->medium"}
DIRECTIONS: tuple[str, ...] = ("compression", "rebound")
#: Setting levels of the switch classification: soft 0.5 V, medium 2 V, hard >= 3 V (v_sc of [40]).
LEVELS = {"S": 0.0, "M": 0.6, "H": 1.0}

_ = None
#: Our reconstruction of App. D (see the module docstring): ``APPENDIX_D[(switch, direction)] =
#: (tau [s], zeta [-], t_d [s])``, each a 5-tuple over :data:`V_APPD`; ``None`` = blank cell.
APPENDIX_D: dict[tuple[str, str], tuple[tuple, tuple, tuple]] = {
    ("SH", "compression"): ((0.035, 0.012, 0.0085, 0.0065, 0.0055), (0.85, 0.72, 0.66, 0.62, 0.60),
                            (0.021, 0.011, 0.0065, 0.0045, 0.0035)),
    ("SH", "rebound"): ((0.016, 0.011, 0.0078, 0.0060, 0.0050), (0.80, 0.70, 0.64, 0.60, 0.58),
                        (0.018, 0.010, 0.0060, 0.0042, 0.0032)),
    ("MH", "compression"): ((0.014, 0.0095, 0.0070, 0.0055, 0.0046), (0.78, 0.68, 0.62, 0.58, 0.55),
                            (0.016, 0.0085, 0.0052, 0.0036, 0.0028)),
    ("MH", "rebound"): ((0.013, 0.0090, 0.0066, 0.0052, _), (0.75, 0.66, 0.60, 0.56, _),
                        (0.015, 0.0080, 0.0048, 0.0034, _)),
    ("HS", "compression"): ((0.010, 0.0060, 0.0042, 0.0032, 0.0026), (0.62, 0.52, 0.46, 0.42, 0.38),
                            (0.009, 0.0040, 0.0022, 0.0012, 0.0006)),
    ("HS", "rebound"): ((0.009, 0.0055, 0.0038, 0.0028, 0.0022), (0.58, 0.50, 0.44, 0.40, 0.36),
                        (0.008, 0.0035, 0.0018, 0.0010, 0.0004)),
    ("HM", "compression"): ((0.008, 0.0048, 0.0034, 0.0026, 0.0021), (0.55, 0.47, 0.42, 0.38, 0.35),
                            (0.007, 0.0030, 0.0015, 0.0008, 0.0)),
    ("HM", "rebound"): ((0.0075, 0.0045, 0.0031, 0.0024, 0.0020), (0.52, 0.45, 0.40, 0.36, 0.33),
                        (0.006, 0.0026, 0.0012, 0.0006, 0.0)),
    ("MS", "compression"): ((0.009, 0.0052, 0.0036, 0.0027, 0.0022), (0.60, 0.50, 0.44, 0.40, 0.37),
                            (0.008, 0.0034, 0.0018, 0.0009, 0.0003)),
    ("MS", "rebound"): ((_, 0.0050, 0.0034, 0.0025, 0.0020), (_, 0.48, 0.42, 0.38, 0.34),
                        (_, 0.0030, 0.0016, 0.0008, 0.0002)),
    ("SM", "compression"): ((0.012, 0.0080, 0.0058, 0.0045, 0.0038), (0.72, 0.62, 0.56, 0.52, 0.50),
                            (0.012, 0.0062, 0.0038, 0.0026, 0.0020)),
    ("SM", "rebound"): ((0.011, 0.0075, 0.0055, 0.0042, 0.0036), (0.70, 0.60, 0.54, 0.50, 0.48),
                        (0.011, 0.0058, 0.0035, 0.0024, 0.0018)),
}
del _

_LOGV = tuple(math.log(v) for v in V_APPD)


def fill_blanks(table: dict | None = None) -> dict:
    """The table with every blank cell filled by the documented rule (module docstring)."""
    table = APPENDIX_D if table is None else table
    out = {}
    n = len(V_APPD)
    for (sw, d), cols in table.items():
        other = table.get((sw, "rebound" if d == "compression" else "compression"))
        new_cols = []
        for c, col in enumerate(cols):
            col = list(col)
            for i in range(n):
                if col[i] is not None:
                    continue
                lo = next((j for j in range(i - 1, -1, -1) if table[(sw, d)][c][j] is not None), None)
                hi = next((j for j in range(i + 1, n) if table[(sw, d)][c][j] is not None), None)
                src = table[(sw, d)][c]
                if lo is not None and hi is not None:  # rule 1: interior, linear in ln|v|
                    w = (_LOGV[i] - _LOGV[lo]) / (_LOGV[hi] - _LOGV[lo])
                    col[i] = src[lo] + w * (src[hi] - src[lo])
                    continue
                j = lo if lo is not None else hi
                if j is None:
                    raise ValueError(f"appendix D: row {sw} {d} column {c} has no value at all")
                m = other[c] if other is not None else None
                if m is not None and m[i] is not None and m[j] is not None and m[j] != 0.0:
                    col[i] = src[j] * m[i] / m[j]  # rule 2: the mirror row's velocity trend
                else:
                    col[i] = src[j]  # rule 3: hold
            new_cols.append(tuple(col))
        out[(sw, d)] = tuple(new_cols)
    return out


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
    """``(tau [s], zeta [-], t_d [s])`` for a switch direction at stroke velocity ``v`` [m/s]."""
    tab = FILLED if table is None else table
    if switch not in SWITCHES:
        raise ValueError(f"switch: must be one of {', '.join(SWITCHES)}, got {switch!r}")
    cols = tab[(switch, "compression" if v >= 0.0 else "rebound")]
    s = abs(v)
    if s <= V_APPD[0]:
        return cols[0][0], cols[1][0], cols[2][0]
    if s >= V_APPD[-1]:
        return cols[0][-1], cols[1][-1], cols[2][-1]
    i = bisect_right(V_APPD, s) - 1
    w = (math.log(s) - _LOGV[i]) / (_LOGV[i + 1] - _LOGV[i])
    return tuple(c[i] + w * (c[i + 1] - c[i]) for c in cols)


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
    """

    needs_velocity = True

    def __init__(self, dv_switch: float = 0.02, initial_switch: str = "SH", table: dict | None = None):
        if not dv_switch > 0:
            raise ValueError(f"dv_switch: must be > 0, got {dv_switch}")
        if initial_switch not in SWITCHES:
            raise ValueError(f"initial_switch: must be one of {', '.join(SWITCHES)}, got {initial_switch!r}")
        self.dv_switch = dv_switch
        self.initial_switch = initial_switch
        self.table = fill_blanks(table) if table is not None else FILLED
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

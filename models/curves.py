"""Force-velocity characteristics: the DAF 95 passive damper and the Öhlins hard/soft curves.

The design study gives the passive (truck) damper only through its blow-off design
targets and does not publish the measured Öhlins curves, so all three curves are
reconstructions (documented here, tested in ``tests/test_curves.py``).

Shape used for every curve (one branch per direction, ``s = |v|`` in m/s):

* bleed (quadratic orifice law):      ``F = F_b * (s / v_b)**2``                 for ``s <= v_b``
* blow-off (linear valve opening):    ``F = F_b + (s - v_b)/(v_r - v_b)*(F_r - F_b)`` for ``v_b <= s <= v_r``
* restriction (quadratic, valve fully open): ``F = F_r * (s / v_r)**2``           for ``s >= v_r``

This is the inverse flow law of the study's eq. [26]-[31], i.e. eq. [34] with its
typesetting errors removed, written in force instead of pressure.

Curves (force of **one** damper, sign convention of :mod:`models`):

* ``passive_daf95``: rebound ``F_b = 2500 N`` at ``v_b = 0.1 m/s`` and ``F_r = 8000 N`` at
  ``v_r = 1.1 m/s`` (the study's blow-off design targets); compression is the same law
  with the pressure drop cut to 1/3 (study section 3), so 1/3 of the force.
* ``ohlins_hard``: rebound ``F_b = 1900 N`` at 0.08 m/s, ``F_r = 5200 N`` at 1.1 m/s;
  compression 0.5 of rebound.
* ``ohlins_soft``: rebound ``F_b = 150 N`` at 0.1 m/s, ``F_r = 900 N`` at 1.1 m/s;
  compression 0.3 of rebound.

With two Öhlins dampers per wheel (the study doubles the Öhlins force) these satisfy
``2*F_soft(v) <= F_passive(v) <= 2*F_hard(v)`` at every velocity, including the
quadratic bleed zone (coefficients 30 000, 250 000 and 593 750 N s^2/m^2 in rebound).
What does not fit: at ``v = 0`` all three meet, so the controllable damper has no
authority there (see the regularisation in :mod:`models.controller`); beyond the table
(|v| > 3 m/s) curves are extrapolated linearly from the last segment.

Tables are sampled on :data:`V_GRID` (31 points, dense near zero). Because the three
tables share one grid, the inequality above also holds for their piecewise-linear
interpolants.
"""
from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass

#: Velocity grid of the tables [m/s], symmetric, dense near zero (31 points).
_POS = (0.005, 0.01, 0.02, 0.04, 0.07, 0.1, 0.15, 0.25, 0.4, 0.6, 0.85, 1.1, 1.5, 2.0, 3.0)
V_GRID: tuple[float, ...] = tuple([-s for s in reversed(_POS)] + [0.0] + list(_POS))
N_TABLE = len(V_GRID)


@dataclass(frozen=True)
class BranchLaw:
    """Bleed / blow-off / restriction law of one flow direction.

    Parameters
    ----------
    F_b : float
        Force at the start of blow-off [N].
    v_b : float
        Velocity at the start of blow-off [m/s].
    F_r : float
        Force at the start of restriction [N].
    v_r : float
        Velocity at the start of restriction [m/s].
    """

    F_b: float
    v_b: float
    F_r: float
    v_r: float

    def __call__(self, s: float) -> float:
        """Force magnitude [N] at speed ``s = |v|`` [m/s]."""
        if s <= self.v_b:
            return self.F_b * (s / self.v_b) ** 2
        if s <= self.v_r:
            return self.F_b + (s - self.v_b) / (self.v_r - self.v_b) * (self.F_r - self.F_b)
        return self.F_r * (s / self.v_r) ** 2


@dataclass(frozen=True)
class DamperLaw:
    """Asymmetric damper characteristic: rebound law and compression ratio."""

    rebound: BranchLaw
    compression_ratio: float

    def force(self, v: float) -> float:
        """Force [N] at stroke velocity ``v`` [m/s] (positive in compression)."""
        if v >= 0.0:
            return self.compression_ratio * self.rebound(v)
        return -self.rebound(-v)

    def table(self, grid: tuple[float, ...] = V_GRID) -> tuple[float, ...]:
        """Force samples [N] on ``grid`` [m/s]."""
        return tuple(self.force(v) for v in grid)


PASSIVE_DAF95 = DamperLaw(BranchLaw(2500.0, 0.1, 8000.0, 1.1), 1.0 / 3.0)
OHLINS_HARD = DamperLaw(BranchLaw(1900.0, 0.08, 5200.0, 1.1), 0.5)
OHLINS_SOFT = DamperLaw(BranchLaw(150.0, 0.1, 900.0, 1.1), 0.3)

F_PASSIVE: tuple[float, ...] = PASSIVE_DAF95.table()
F_HARD: tuple[float, ...] = OHLINS_HARD.table()
F_SOFT: tuple[float, ...] = OHLINS_SOFT.table()


class Table:
    """Piecewise-linear force-velocity table with linear extrapolation.

    Built for scalar calls in a 1 ms co-simulation loop: one ``bisect`` and one
    multiply-add per call.

    Parameters
    ----------
    v : sequence of float, shape (n,)
        Strictly increasing velocities [m/s].
    F : sequence of float, shape (n,)
        Forces [N].

    Raises
    ------
    ValueError
        If the lengths differ, ``n < 2`` or ``v`` is not strictly increasing.
    """

    __slots__ = ("v", "F", "_slope", "_n")

    def __init__(self, v, F):
        v = [float(x) for x in v]
        F = [float(x) for x in F]
        if len(v) != len(F):
            raise ValueError(f"table: v has {len(v)} points but F has {len(F)}")
        if len(v) < 2:
            raise ValueError(f"table: needs at least 2 points, got {len(v)}")
        for i in range(len(v) - 1):
            if not v[i + 1] > v[i]:
                raise ValueError(
                    f"table: velocities must be strictly increasing, v[{i}]={v[i]} >= v[{i + 1}]={v[i + 1]}"
                )
        self.v = v
        self.F = F
        self._slope = [(F[i + 1] - F[i]) / (v[i + 1] - v[i]) for i in range(len(v) - 1)]
        self._n = len(v)

    def slope(self, x: float) -> float:
        """Slope [N s/m] of the segment holding ``x`` (end segments extended)."""
        i = bisect_right(self.v, x) - 1
        return self._slope[min(max(i, 0), self._n - 2)]

    def __call__(self, x: float) -> float:
        """Interpolated force [N] at velocity ``x`` [m/s]."""
        i = bisect_right(self.v, x) - 1
        if i < 0:
            i = 0
        elif i > self._n - 2:
            i = self._n - 2
        return self.F[i] + self._slope[i] * (x - self.v[i])

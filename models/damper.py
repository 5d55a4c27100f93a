"""Black-box controllable (Öhlins) damper, study section 4.

Force of the damper assembly (``n_parallel`` identical dampers acting on one wheel;
the study uses two), sign convention of :mod:`models`::

    F = n_parallel * ( f * F_hard(v) + (1 - f) * F_soft(v) )          [39]

with the internal setting ``f`` in [0, 1] following the scaled voltage ``v_sc``
through the valve dynamics of :mod:`models.valve` ([41] or [42]).

Scaled voltage [40] from the control voltage ``u`` [V]::

    v_sc = (u - 0.5) / 2.5   for 0.5 V <= u <= 3.0 V,   1 above 3.0 V.

**Fail-safe (our choice, the study does not say).** Below ``u_failsafe = 0.5 V`` the
real damper enters a fail-safe mode. We model it as the valve going to a fixed medium
setting ``v_sc = f_failsafe`` (default 0.6, the 2.0 V "medium" setting), so a cut
wire leaves the vehicle with a medium damper rather than a soft one.

**Voltage-indexed family (optional).** With a third curve ``F_mid`` (the setting
f = 0.5) the interpolation is piecewise linear in ``f`` through soft, mid and hard::

    F = S + 2 f (M - S)            for f <= 0.5
    F = M + (2 f - 1) (H - M)      for f >= 0.5

for dampers whose force is not linear in the valve setting (an MR damper's yield,
a valve whose blow-off point moves with the setting). With two more curves ``F_q1``
and ``F_q3`` the force is a clamped cubic B-spline in ``f`` with soft, ``F_q1``, ``F_mid``,
``F_q3``, hard as its control curves (interior knot at f = 0.5; for a force far from
linear in the setting, e.g. a knee force growing geometrically with it; the weights of
:func:`models.effects.setting_weights`): it passes through soft at f = 0 and hard at
f = 1, and the three interior curves shape it in between (each acts most near
f = 1/6, 1/2, 5/6; they are not the curve at those settings). Its weights are never
negative, so monotone curves give a monotone damper at every setting. Outside [0, 1]
(an overshooting valve) the end segments (three curves) or the spline's end tangents
(five) are extended. Without them, [39].

**Extension point.** Further physical effects (the discrepancy workflow's catalogue)
are added as terms of :meth:`ControllableDamper.extra_force`; in this core model it is
zero.
"""
from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass, field

from .curves import F_HARD, F_SOFT, V_GRID, Table
from .effects import SPLINE_CURVES, setting_weights_at
from .valve import Valve, ValveParams, make_valve, resample_zoh, same_step

U_SOFT = 0.5  # [V] lower end of the linear range [40]
U_HARD = 3.0  # [V] upper end of the linear range [40]
U_MEDIUM = 2.0  # [V]
U_HARD_STUDY = 3.235  # [V] the study's "hard" setting


def scaled_voltage(u: float, f_failsafe: float = 0.6, u_lo: float = U_SOFT, u_hi: float = U_HARD,
                   u_failsafe: float = U_SOFT) -> float:
    """Scaled voltage ``v_sc`` [-] of eq. [40] with the documented fail-safe.

    Parameters
    ----------
    u : float
        Control voltage [V].
    f_failsafe : float
        Setting used below ``u_failsafe`` (fail-safe mode) [-].
    u_lo, u_hi : float
        Ends of the linear range [V] (0.5 and 3.0 V for the Öhlins damper; another
        damper, e.g. the MR damper of our measurements, has its own).
    u_failsafe : float
        Fail-safe threshold [V] (0.5 V; below ``u_lo`` disables it).
    """
    if u < u_failsafe:
        return f_failsafe
    if u <= u_lo:
        return 0.0
    if u >= u_hi:
        return 1.0
    return (u - u_lo) / (u_hi - u_lo)


@dataclass
class DamperParams:
    """Parameters of :class:`ControllableDamper` (SI units).

    ``v_table`` [m/s], ``F_hard`` and ``F_soft`` [N] are the single-damper curves;
    ``n_parallel`` multiplies them.
    """

    v_table: tuple = V_GRID
    F_hard: tuple = F_HARD
    F_soft: tuple = F_SOFT
    n_parallel: float = 2.0
    valve: ValveParams = field(default_factory=ValveParams)
    f_failsafe: float = 0.6
    u_lo: float = U_SOFT
    u_hi: float = U_HARD
    u_failsafe: float = U_SOFT
    F_mid: tuple | None = None  # curve at f = 0.5 (voltage-indexed family), or None for [39]
    F_q1: tuple | None = None  # curves at f = 0.25 and f = 0.75 (five-curve family, with F_mid), or None
    F_q3: tuple | None = None

    def __post_init__(self):
        if not 0.0 <= self.f_failsafe <= 1.0:
            raise ValueError(f"f_failsafe: must be in [0, 1], got {self.f_failsafe}")
        if not self.n_parallel > 0:
            raise ValueError(f"n_parallel: must be > 0, got {self.n_parallel}")
        if not self.u_hi > self.u_lo:
            raise ValueError(f"u_hi > u_lo required, got u_lo={self.u_lo}, u_hi={self.u_hi}")


class ControllableDamper:
    """Stateful damper; call :meth:`reset` then :meth:`step` once per communication step.

    After each call the attributes ``F`` [N] (total force, positive resisting
    compression), ``f`` [-] and ``v_sc`` [-] hold the values at the end of the step.
    """

    def __init__(self, params: DamperParams | None = None):
        self.p = params or DamperParams()
        self.hard = Table(self.p.v_table, self.p.F_hard)
        self.soft = Table(self.p.v_table, self.p.F_soft)
        self.mid = Table(self.p.v_table, self.p.F_mid) if self.p.F_mid is not None else None
        if (self.p.F_q1 is None) != (self.p.F_q3 is None) or (self.p.F_q1 is not None and self.mid is None):
            raise ValueError("F_q1, F_q3: the five-curve family needs F_q1, F_mid and F_q3 together")
        #: the curves of the voltage-indexed family at their settings f, ascending (None: [39])
        self.levels = None
        if self.mid is not None:
            inner = [(0.5, self.mid)] if self.p.F_q1 is None else [
                (0.25, Table(self.p.v_table, self.p.F_q1)), (0.5, self.mid), (0.75, Table(self.p.v_table, self.p.F_q3))]
            self.levels = [(0.0, self.soft)] + inner + [(1.0, self.hard)]
            self._nodes = tuple(x for x, _ in self.levels)
        self.valve = make_valve(self.p.valve)
        self._sched = getattr(self.valve, "needs_velocity", False)
        self._last = len(self.hard.v) - 2  # last segment index (end segments extended)
        self._extra = type(self).extra_force is not ControllableDamper.extra_force  # a subclass adds a force
        self.effects = None  # an models.effects.EffectChain, switched on by the discrepancy workflow
        self.F = 0.0
        self.f = 0.0
        self.v_sc = 0.0

    def scaled(self, u: float) -> float:
        p = self.p
        return scaled_voltage(u, p.f_failsafe, p.u_lo, p.u_hi, p.u_failsafe)

    def reset(self, u0: float, v0: float = 0.0, q0: float = 0.0) -> None:
        """Start at rest in the steady state of control voltage ``u0`` [V]."""
        if self._sched:
            self.valve.v = v0
        self.v_sc = self.scaled(u0)
        self.valve.reset(self.v_sc)
        self.f = self.v_sc
        self.F = self.force(v0, q0)
        if self.effects is not None:
            extra = self.extra_force(v0, q0) if self._spring and self._extra else 0.0  # beside the spring (step)
            self.effects.reset(self.F - extra, v0, q0)
            self.F = self.effects.output(self.F - extra, v0, q0, self.f) + extra

    def force(self, v: float, q: float) -> float:
        """Force [N] at the current setting for stroke velocity ``v`` [m/s], stroke ``q`` [m]."""
        f = self.f
        if self.levels is not None:
            return self.p.n_parallel * self._blend(f, v, False) + self.extra_force(v, q)
        hard = self.hard
        i = hard.index(v)  # hard and soft share the grid v_table
        Fh = hard.at(i, v)
        Fs = self.soft.at(i, v)
        return self.p.n_parallel * (f * Fh + (1.0 - f) * Fs) + self.extra_force(v, q)

    def _blend(self, f: float, v: float, slope: bool) -> float:
        """Force [N] (or with ``slope`` the slope [N s/m]) of the family at setting ``f``: the curves weighted by
        :func:`models.effects.setting_weights_at` (linear between the two curves whose settings hold ``f``, ``f``
        on a setting taking the lower segment; five curves: the cubic B-spline in ``f``; end segments extended)."""
        lv = self.levels
        if len(lv) >= SPLINE_CURVES:
            return sum(w * (T.slope(v) if slope else T(v))
                       for w, (_, T) in zip(setting_weights_at(f, self._nodes), lv))
        i = 0
        while i < len(lv) - 2 and f > lv[i + 1][0]:
            i += 1
        (f0, T0), (f1, T1) = lv[i], lv[i + 1]
        a, b = (T0.slope(v), T1.slope(v)) if slope else (T0(v), T1(v))
        return a + (f - f0) / (f1 - f0) * (b - a)

    def curve_values(self, f: float) -> tuple[list, list]:
        """``(v_table, forces)``: the curve at setting ``f`` on the table's velocities [m/s], forces [N] (times
        ``n_parallel``), as :meth:`force` interpolates it (for a series spring solved on the curve)."""
        n_par = self.p.n_parallel
        if self.levels is None:
            Fh, Fs = self.hard.F, self.soft.F
            return self.hard.v, [n_par * (f * a + (1.0 - f) * b) for a, b in zip(Fh, Fs)]
        lv = self.levels
        if len(lv) >= SPLINE_CURVES:
            w = setting_weights_at(f, self._nodes)
            return self.hard.v, [n_par * sum(wj * x for wj, x in zip(w, col))
                                 for col in zip(*(T.F for _, T in lv))]
        i = 0
        while i < len(lv) - 2 and f > lv[i + 1][0]:
            i += 1
        (f0, T0), (f1, T1) = lv[i], lv[i + 1]
        r = (f - f0) / (f1 - f0)
        return self.hard.v, [n_par * (a + r * (b - a)) for a, b in zip(T0.F, T1.F)]

    def slope(self, v: float) -> float:
        """Local damping slope dF/dv [N s/m] at the current setting (for a series compliance)."""
        f = self.f
        if self.levels is not None:
            s = self._blend(f, v, True)
        else:
            s = f * self.hard.slope(v) + (1.0 - f) * self.soft.slope(v)
        return self.p.n_parallel * s

    def extra_force(self, v: float, q: float) -> float:
        """Force of switched-on extra effects [N]; none in the core model."""
        return 0.0

    def step(self, v: float, q: float, u: float, h: float) -> float:
        """Advance ``h`` [s] with inputs held; return the force [N] at the end of the step.

        Without a mid curve, extra force or effects, [40], the valve and [39] are written out
        in one frame (the same expressions as :func:`scaled_voltage` and :meth:`force`, so the
        same numbers; fewer calls for the 0.1 ms loop)."""
        p = self.p
        if self._plain:
            # scaled_voltage, inline
            if u < p.u_failsafe:
                v_sc = p.f_failsafe
            elif u <= p.u_lo:
                v_sc = 0.0
            elif u >= p.u_hi:
                v_sc = 1.0
            else:
                v_sc = (u - p.u_lo) / (p.u_hi - p.u_lo)
            self.v_sc = v_sc
            if self._sched:
                self.valve.v = v
            f = self.f = self.valve.step(v_sc, h)
            # force, inline: hard and soft share the grid v_table
            ha, so = self.hard, self.soft
            xs = ha.v
            i = bisect_right(xs, v) - 1
            i = 0 if i < 0 else (self._last if i > self._last else i)
            dv = v - xs[i]
            self.F = p.n_parallel * (f * (ha.F[i] + ha._slope[i] * dv) + (1.0 - f) * (so.F[i] + so._slope[i] * dv))
            return self.F
        self.v_sc = self.scaled(u)
        if self._sched:
            self.valve.v = v
        f0 = self.f
        self.f = self.valve.step(self.v_sc, h)
        chain = self._effects  # the attribute, not the property: this runs every step
        if chain is None:
            self.F = self.force(v, q)
        elif self._spring:
            # the series spring solves on the curve itself (curve_values): no base force, slope or sub-step
            # forces; a subclass's extra force acts beside the spring and the valve, not through them
            self.F = chain.step(0.0, v, q, h, self.f, n_sub=chain.substeps(h))
            if self._extra:
                self.F += self.extra_force(v, q)
        else:
            n_sub = chain.substeps(h)
            self.F = self.force(v, q)
            subs = self._substeps(n_sub, f0, v, q) if n_sub > 1 else None
            self.F = chain.step(self.F, v, q, h, self.f, self.slope(v), subs)
        return self.F

    @property
    def effects(self):
        """The switched-on :class:`models.effects.EffectChain`, or None (the core model)."""
        return self._effects

    @effects.setter
    def effects(self, chain) -> None:
        self._effects = chain
        self._spring = chain is not None and chain.solves_spring  # fixed with the chain's values
        if chain is not None:
            chain.curve = self.curve_values
        # no mid curve, no extra force, no effect chain: the inline path of step() applies
        self._plain = self.mid is None and chain is None and not self._extra

    def _substeps(self, n_sub: int, f0: float, v: float, q: float) -> list:
        """``(F_base, slope)`` at the ends of ``n_sub`` sub-steps, velocity and setting linear from the
        previous sample (the effect chain's ``v_prev``, ``f0``) to this one's (``v``, ``self.f``)."""
        f1, v0 = self.f, self._effects.v_prev
        out = []
        for j in range(1, n_sub):
            r = j / n_sub
            self.f = f0 + r * (f1 - f0)
            vj = v0 + r * (v - v0)
            out.append((self.force(vj, q), self.slope(vj)))
        self.f = f1
        out.append((self.F, self.slope(v)))
        return out


class PassiveDamper:
    """Passive reference damper: ``F = scale * F_passive(v)`` from a table, no state."""

    def __init__(self, v_table=V_GRID, F_table=None, scale: float = 1.0):
        from .curves import F_PASSIVE

        self.table = Table(v_table, F_PASSIVE if F_table is None else F_table)
        self.scale = scale
        self.F = 0.0

    def step(self, v: float) -> float:
        self.F = self.scale * self.table(v)
        return self.F


def _slope_through_origin(curve, v_max: float = 1.0) -> float:
    """Least-squares damping coefficient [N s/m] of a table curve over ``|v| <= v_max``."""
    from .curves import V_GRID

    pts = [(v, F) for v, F in zip(V_GRID, curve) if abs(v) <= v_max]
    return sum(v * F for v, F in pts) / sum(v * v for v, _ in pts)


class BesingerDamper:
    """Besinger et al. linear model (comparison variant, study section 4).

    ``F = n_parallel * C(v_sc(t - t_delay)) * v(t - t_delay)`` with
    ``C = c_soft + (c_hard - c_soft) v_sc``: linear in velocity, with the same delay
    (3 ms) on the voltage-to-force and velocity-to-force paths. Defaults for
    ``c_soft``/``c_hard``: least-squares slopes of the Öhlins soft/hard tables over
    ``|v| <= 1 m/s``. Delays that are not whole steps interpolate linearly between
    held samples.

    **Valve dynamics (option).** As published the model has delays but no valve
    dynamics. ``valve`` (a :class:`~models.valve.ValveParams`, default ``None``) puts
    the valve model [41]/[42] between the scaled voltage and the delay line, so the
    comparison with the table model can be made with the same valve.
    """

    def __init__(self, c_soft: float | None = None, c_hard: float | None = None, t_delay: float = 0.003,
                 n_parallel: float = 2.0, f_failsafe: float = 0.6, valve: ValveParams | None = None):
        self.valve = Valve(valve) if valve is not None else None
        self.c_soft = _slope_through_origin(F_SOFT) if c_soft is None else c_soft
        self.c_hard = _slope_through_origin(F_HARD) if c_hard is None else c_hard
        if not t_delay >= 0:
            raise ValueError(f"t_delay: must be >= 0 s, got {t_delay}")
        self.t_delay, self.n, self.f_failsafe = t_delay, n_parallel, f_failsafe
        self.F = 0.0
        self.f = 0.0

    def reset(self, u0: float, v0: float = 0.0, q0: float = 0.0) -> None:
        s = scaled_voltage(u0, self.f_failsafe)
        if self.valve is not None:
            self.valve.reset(s)
        self._hist = [(s, v0)] * 2
        self._h = None
        self.f = s
        self.F = self.n * (self.c_soft + (self.c_hard - self.c_soft) * s) * v0

    def step(self, v: float, q: float, u: float, h: float) -> float:
        from collections import deque

        if not same_step(h, self._h):  # a different step: resample the samples in flight
            m = int(self.t_delay / h + 1e-9) + 2
            hist = list(self._hist)[-1:] * m if self._h is None else resample_zoh(self._hist, self._h, h, m)
            self._hist = deque(hist, maxlen=m)
            self._h = h
        s_now = scaled_voltage(u, self.f_failsafe)
        if self.valve is not None:
            s_now = self.valve.step(s_now, h)
        self._hist.append((s_now, v))
        x = self.t_delay / h
        k = int(x + 1e-9)
        r = x - k
        a = self._hist[-1 - k]
        b = self._hist[-2 - k] if r > 1e-9 else a
        s = (1 - r) * a[0] + r * b[0]
        vd = (1 - r) * a[1] + r * b[1]
        self.f = s
        self.F = self.n * (self.c_soft + (self.c_hard - self.c_soft) * s) * vd
        return self.F

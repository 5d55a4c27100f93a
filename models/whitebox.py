"""White-box passive monotube damper (study section 3, appendix B).

Three compartments: oil above the piston (1), oil below (2), nitrogen behind a
floating piston (3); oil incompressible, piston masses and friction neglected, tube
and oil at one temperature ``T_tube``. Stroke ``q`` [m] is measured from **full
extension** and positive in compression (so the gas volume is ``A_r (q_max - q)``);
force positive when it resists compression (sign convention of :mod:`models`).

* Flow through the piston [32]: ``phi = (A_p - A_r) |v|`` (both directions; in
  compression the entering rod volume goes to the gas).
* Pressure drop [34], bleed / blow-off / restriction, inverse of the flow law
  [26]-[31]::

      dp = p_b (phi/phi_b)^2                          phi <= phi_b
      dp = p_b + (phi - phi_b)/(phi_r - phi_b) (p_r - p_b)   phi_b <= phi <= phi_r
      dp = p_r (phi/phi_r)^2                          phi >= phi_r

  with ``phi_b = (A_p - A_r) 0.1 m/s`` and ``phi_r = (A_p - A_r) 1.1 m/s`` (the
  design velocities). In compression the pressure drop is cut to 1/3.
* Gas pressure [35]: ``p_2 = p_3 = m_g R T_3 / (A_r (q_max - q))``.
* Gas temperature [33]: ``m_g c_v dT_3/dt = m_g R T_3 v / (q_max - q) - lambda_g (T_3 - T_tube)``.
* Force [36] in our sign: ``F = A_r p_2 + sign(v) (A_p - A_r) dp``; at rest the static
  gas force [38] ``m_g R T_3 / (q_max - q)``.

**Blow-off forces versus the design targets (reconciliation).** With the study's
``p_b = 1.09e6 Pa`` and ``p_r = 3.64e6 Pa`` on the annulus ``A_p - A_r = 1.435e-3 m^2``
the damping force is 1564 N at the start and 5223 N at the end of blow-off, not the
2500 N and 8000 N targets: the targets need an effective area 1.60x and 1.53x the
annulus (2.29e-3 and 2.20e-3 m^2, more than the piston area 1.66e-3 m^2), so no
reading of [36] reaches them with these pressures. :meth:`WhiteboxParams.matched`
instead sets ``p_b = 2500 N / (A_p - A_r)`` and ``p_r = 8000 N / (A_p - A_r)``, which
makes the white-box damping force equal the passive table of
:mod:`models.curves` (plus the gas force), so it can replace it.

Gas temperature integration: for inputs held over a step, [33] is linear in ``T_3``,
``dT/dt = (a - b) T + b T_tube`` with ``a = R v / (c_v (q_max - q))`` and
``b = lambda_g / (m_g c_v)``, and is integrated exactly.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

A_P = math.pi / 4 * 0.046**2
A_R = math.pi / 4 * 0.017**2
A_ANN = A_P - A_R


@dataclass(frozen=True)
class WhiteboxParams:
    """Parameters of the white-box damper (SI)."""

    p_b: float = 1.09e6  # [Pa]
    p_r: float = 3.64e6  # [Pa]
    v_b: float = 0.1  # [m/s] velocity at the start of blow-off
    v_r: float = 1.1  # [m/s] velocity at the end of blow-off
    compression_ratio: float = 1.0 / 3.0
    m_g: float = 2.5873e-4  # [kg]
    R: float = 296.8  # [J/(kg K)]
    c_v: float = 743.0  # [J/(kg K)]
    lambda_g: float = 7.9964  # [W/K]
    q_max: float = 0.4393  # [m]
    T_tube: float = 293.0  # [K]

    @classmethod
    def matched(cls, **kw) -> "WhiteboxParams":
        """Pressures set so the damping force hits the 2500 N / 8000 N blow-off targets."""
        return replace(cls(**kw), p_b=2500.0 / A_ANN, p_r=8000.0 / A_ANN)

    @property
    def tau_T(self) -> float:
        """Thermal time constant ``m_g c_v / lambda_g`` [s] of the gas at rest."""
        return self.m_g * self.c_v / self.lambda_g


class WhiteboxDamper:
    """State: gas temperature ``T3`` [K]. :meth:`reset`, then :meth:`step` per communication step."""

    def __init__(self, params: WhiteboxParams | None = None):
        self.p = params or WhiteboxParams()
        self.T3 = self.p.T_tube
        self.F = 0.0

    def reset(self, q: float = 0.0, v: float = 0.0, T3: float | None = None) -> None:
        self.T3 = self.p.T_tube if T3 is None else float(T3)
        self.F = self.force(v, q)

    def pressure_drop(self, s: float) -> float:
        """Pressure drop [Pa] at piston speed ``s = |v|`` [m/s] in rebound ([34])."""
        p = self.p
        if s <= p.v_b:
            return p.p_b * (s / p.v_b) ** 2
        if s <= p.v_r:
            return p.p_b + (s - p.v_b) / (p.v_r - p.v_b) * (p.p_r - p.p_b)
        return p.p_r * (s / p.v_r) ** 2

    def gas_pressure(self, q: float) -> float:
        """Gas pressure [Pa] at stroke ``q`` [m] ([35])."""
        p = self.p
        gap = p.q_max - q
        if gap <= 0.0:
            raise ValueError(f"white-box damper: stroke q={q} m reaches q_max={p.q_max} m (no gas volume)")
        return p.m_g * p.R * self.T3 / (A_R * gap)

    def force(self, v: float, q: float) -> float:
        """Force [N], positive resisting compression ([36] in our sign)."""
        dp = self.pressure_drop(abs(v))
        if v > 0.0:
            dp *= self.p.compression_ratio
            return A_R * self.gas_pressure(q) + A_ANN * dp
        return A_R * self.gas_pressure(q) - A_ANN * dp

    def step(self, v: float, q: float, h: float) -> float:
        """Advance ``h`` [s] with ``v`` [m/s] and ``q`` [m] held; return the force [N]."""
        p = self.p
        gap = p.q_max - q
        if gap <= 0.0:
            raise ValueError(f"white-box damper: stroke q={q} m reaches q_max={p.q_max} m (no gas volume)")
        a = p.R * v / (p.c_v * gap)
        b = p.lambda_g / (p.m_g * p.c_v)
        c = a - b
        ch = c * h
        growth = math.exp(ch)
        # T_new = T e^{ch} + b T_tube (e^{ch} - 1)/c, with (e^{ch}-1)/c = h for c -> 0
        frac = math.expm1(ch) / c if abs(ch) > 1e-12 else h
        self.T3 = self.T3 * growth + b * p.T_tube * frac
        self.F = self.force(v, q)
        return self.F

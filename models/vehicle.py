"""Quarter truck with driver: DAF 95 rear-axle corner (study section 5.2, appendix E).

States (deviations from static equilibrium, SI, heights positive up)::

    z_s, v_s   chassis (sprung mass m_s = 3721 kg)
    z_u, v_u   axle    (unsprung mass m_u = 707 kg)
    z_d, v_d   driver  (m_d = 80 kg on a seat: k_seat = 80 kN/m, c_seat = 5000 N s/m)
    z_f        road height after the tire-footprint low-pass

Stroke and stroke velocity (positive in compression)::

    q = z_u - z_s,   v = v_u - v_s

Equations (inputs road height ``z_r`` and damper force ``F_d`` held over a step)::

    m_d a_d = -k_seat (z_d - z_s) - c_seat (v_d - v_s)
    m_s a_s =  F_air(q) - (m_s + m_d) g + F_d + k_seat (z_d - z_s) + c_seat (v_d - v_s)
    m_u a_u =  F_tire - F_air(q) - F_d - m_u g
    F_tire  =  max(0, (m_s + m_d + m_u) g + k_t (z_f - z_u))       (lift-off switchable)
    tau_fp dz_f/dt = z_r - z_f,   tau_fp = footprint / (3 V)

**Air spring (our choice; figure 41 of the study is not in our copy).** A polytropic
air spring of effective area ``A_e`` and volume ``V_0`` (bellows plus reservoir) at
static ride height, charged so it carries the static load ``(m_s + m_d) g``::

    F_air(q) = A_e * ( p_abs0 * (V_0 / (V_0 - A_e q))**n - p_atm ),
    p_abs0 = p_atm + (m_s + m_d) g / A_e

with ``A_e = 0.07 m^2``, ``V_0 = 0.026 m^3``, ``n = 1.3``. Its stiffness at ride height,
``k_0 = n p_abs0 A_e^2 / V_0``, is about 154 kN/m, which puts the chassis mode near
1 Hz and the axle mode near 9 Hz (the study: near 1 Hz and near 10 Hz); the test
``tests/test_vehicle.py`` checks both from the linearisation. The spring stiffens in
compression and softens in rebound, as real air springs do.

Integration: classical RK4 over each communication step (optionally split into
``n_sub`` substeps). At 1 ms the fastest eigenvalue (footprint filter at 80 km/h,
1/tau_fp = 222 1/s) gives ``h*lambda = 0.22``, well inside RK4's stability region.
"""
from __future__ import annotations

from dataclasses import dataclass

G = 9.81  # [m/s^2]
P_ATM = 101325.0  # [Pa]


@dataclass
class VehicleParams:
    """Quarter-truck parameters (SI)."""

    m_s: float = 3721.0  # chassis [kg]
    m_u: float = 707.0  # axle [kg]
    m_d: float = 80.0  # driver [kg]
    k_t: float = 2.0e6  # tire [N/m]
    k_seat: float = 8.0e4  # [N/m]
    c_seat: float = 5000.0  # [N s/m]
    A_e: float = 0.07  # air spring effective area [m^2]
    V_0: float = 0.026  # air spring volume at ride height [m^3]
    n_poly: float = 1.3  # polytropic exponent [-]
    footprint: float = 0.3  # tire footprint length [m]
    speed: float = 16.667  # forward speed V [m/s]
    tire_liftoff: bool = True
    n_sub: int = 1

    def __post_init__(self):
        for name in ("m_s", "m_u", "m_d", "k_t", "k_seat", "A_e", "V_0", "n_poly", "speed"):
            if not getattr(self, name) > 0:
                raise ValueError(f"vehicle {name}: must be > 0, got {getattr(self, name)}")
        if self.footprint < 0:
            raise ValueError(f"vehicle footprint: must be >= 0 m, got {self.footprint}")
        if int(self.n_sub) < 1:
            raise ValueError(f"vehicle n_sub: must be >= 1, got {self.n_sub}")

    @property
    def tau_fp(self) -> float:
        """Footprint filter time constant ``footprint / (3 V)`` [s]."""
        return self.footprint / (3.0 * self.speed)

    @property
    def p_abs0(self) -> float:
        """Absolute air-spring pressure at ride height [Pa]."""
        return P_ATM + (self.m_s + self.m_d) * G / self.A_e

    @property
    def k_air0(self) -> float:
        """Air-spring stiffness at ride height [N/m]."""
        return self.n_poly * self.p_abs0 * self.A_e**2 / self.V_0

    def air_force(self, q: float) -> float:
        """Air-spring force [N] (compressive, pushes chassis up) at stroke ``q`` [m]."""
        V = self.V_0 - self.A_e * q
        if V <= 0.0:
            raise ValueError(f"air spring bottomed out: stroke q={q:.4g} m leaves no gas volume")
        return self.A_e * (self.p_abs0 * (self.V_0 / V) ** self.n_poly - P_ATM)


class QuarterTruck:
    """Stateful quarter truck; :meth:`reset` then :meth:`step` per communication step.

    Attributes after a step: ``q`` [m], ``v`` [m/s] (stroke, positive in compression),
    ``a_s``, ``a_u``, ``a_d`` [m/s^2] (up positive), ``F_tire`` [N] (total, compressive).
    """

    def __init__(self, params: VehicleParams | None = None):
        self.p = params or VehicleParams()
        self.x = [0.0] * 7
        self._constants()
        self.reset()

    def reset(self, z_road: float = 0.0) -> None:
        """Static equilibrium on a road at height ``z_road`` [m]."""
        z = float(z_road)
        self.x = [z, 0.0, z, 0.0, z, 0.0, z]
        self.outputs(z, 0.0)

    def _constants(self):
        p = self.p
        self._c = (p.k_seat, p.c_seat, 1.0 / p.m_s, 1.0 / p.m_u, 1.0 / p.m_d, p.k_t, (p.m_s + p.m_u + p.m_d) * G,
                   (p.m_s + p.m_d) * G, p.A_e, p.V_0, p.n_poly, p.A_e * p.p_abs0, p.A_e * P_ATM,
                   bool(p.tire_liftoff), p.tau_fp)

    def _deriv(self, x, z_r, F_d):
        """Derivative of the state and the tire force (plain, readable form)."""
        k_seat, c_seat, ims, imu, imd, k_t, W_tot, W_sd, A_e, V_0, n, Ap0, Apa, lift, tau = self._c
        z_s, v_s, z_u, v_u, z_d, v_d, z_f = x
        V = V_0 - A_e * (z_u - z_s)
        if V <= 0.0:
            raise ValueError(f"air spring bottomed out: stroke q={z_u - z_s:.4g} m leaves no gas volume")
        F_air = Ap0 * (V_0 / V) ** n - Apa - W_sd
        F_seat = k_seat * (z_d - z_s) + c_seat * (v_d - v_s)
        F_t = W_tot + k_t * (z_f - z_u)
        if F_t < 0.0 and lift:
            F_t = 0.0
        dz_f = (z_r - z_f) / tau if tau > 0 else 0.0
        return (v_s, (F_air + F_d + F_seat) * ims, v_u, (F_t - W_tot - F_air - F_d) * imu, v_d, -F_seat * imd,
                dz_f), F_t

    def step(self, z_r: float, F_d: float, h: float) -> None:
        """Advance ``h`` [s] with road height ``z_r`` [m] and damper force ``F_d`` [N] held (RK4)."""
        n_sub = int(self.p.n_sub)
        hs = h / n_sub
        if self._c[-1] <= 0.0:
            self.x[6] = z_r
        d = self._deriv
        for _ in range(n_sub):
            x0, x1, x2, x3, x4, x5, x6 = self.x
            (a0, a1, a2, a3, a4, a5, a6), _ = d(self.x, z_r, F_d)
            g = 0.5 * hs
            (b0, b1, b2, b3, b4, b5, b6), _ = d((x0 + g * a0, x1 + g * a1, x2 + g * a2, x3 + g * a3, x4 + g * a4,
                                                 x5 + g * a5, x6 + g * a6), z_r, F_d)
            (c0, c1, c2, c3, c4, c5, c6), _ = d((x0 + g * b0, x1 + g * b1, x2 + g * b2, x3 + g * b3, x4 + g * b4,
                                                 x5 + g * b5, x6 + g * b6), z_r, F_d)
            (e0, e1, e2, e3, e4, e5, e6), _ = d((x0 + hs * c0, x1 + hs * c1, x2 + hs * c2, x3 + hs * c3,
                                                 x4 + hs * c4, x5 + hs * c5, x6 + hs * c6), z_r, F_d)
            w = hs / 6.0
            self.x = [x0 + w * (a0 + 2.0 * (b0 + c0) + e0), x1 + w * (a1 + 2.0 * (b1 + c1) + e1),
                      x2 + w * (a2 + 2.0 * (b2 + c2) + e2), x3 + w * (a3 + 2.0 * (b3 + c3) + e3),
                      x4 + w * (a4 + 2.0 * (b4 + c4) + e4), x5 + w * (a5 + 2.0 * (b5 + c5) + e5),
                      x6 + w * (a6 + 2.0 * (b6 + c6) + e6)]
        self.outputs(z_r, F_d)

    def outputs(self, z_r: float, F_d: float) -> None:
        """Recompute the output attributes from the state and the held inputs."""
        x = self.x
        k, F_t = self._deriv(x, z_r, F_d)
        self.q = x[2] - x[0]
        self.v = x[3] - x[1]
        self.a_s = k[1]
        self.a_u = k[3]
        self.a_d = k[5]
        self.F_tire = F_t

    def rhs(self, x, z_r: float, F_d: float):
        """Time derivative of the state ``x`` (length-7 sequence); for monolithic references."""
        return self._deriv(x, z_r, F_d)[0]

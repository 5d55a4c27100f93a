"""The study's other controllers (§4.7, §6.6, §6.7) as modes of the Controller FMU.

Every mode is a class with the interface of :class:`models.controller.Controller`:
``reset()``, then ``step(v, F, h, v_s) -> u`` once per sample, with stroke velocity
``v`` [m/s, + compression], measured total force ``F`` [N, + resisting compression]
and chassis velocity ``v_s`` [m/s, up positive; only skyhook and groundhook use it].
After a step: ``u`` [V], ``F_d`` [N], ``f_d`` [-] (desired setting [53]), ``e`` [-]
(normalised error [54]), ``f_c`` [-] (commanded setting, in [0, 1]), ``sat`` (1 when the
command was clipped to 0 or 1, i.e. the voltage is at an end of [40]'s range, 0.5 V or 3.0 V), ``zone`` (mode state,
see each mode). All modes work in the normalised setting space of [53]/[54]: the plant
from the commanded setting ``f_c`` to the setting ``f`` that the force reveals is the
valve ([41]/[42]); ``e = f_d - f`` where the damper has authority.

Modes (:data:`MODES`):

``pid``
    The study's PID [55] (:class:`models.controller.Controller`), unchanged.
``skyhook`` / ``groundhook`` (§4.7, Fig. 16)
    Force demand from the chassis velocity ``v_s`` (skyhook) or the axle velocity
    ``v_u = v + v_s`` (groundhook, ``v = v_u - v_s``). In the study's words
    ``F_d = c_sky * z_chassis'``; in our sign convention the damper pushes the chassis up
    with ``+F``, so the skyhook force on the chassis ``-c_sky v_s`` is the damper force
    ``F_sky = -c_sky v_s`` (magnitude ``c_sky |v_s|``), and the groundhook force on the axle
    ``-c_ground v_u`` is ``F_gnd = +c_ground v_u``. The demand is clipped to what the damper
    can give at the current stroke velocity, ``[min(F_s, F_h), max(F_s, F_h)]``
    (``F_s = n F_soft(v)``, ``F_h = n F_hard(v)``), and turned into the setting by [53]
    (open loop, no force feedback: the semi-active skyhook of the HIL tests). ``sat`` is 1
    when the demand was outside the damper's range.
``overshoot`` / ``overshoot_smooth`` (§6.6, overshoot compensator / no-activity zone)
    The PID, plus: on *entering* ``|v| < v_zone`` with a large acceleration
    (``|a| > a_zone``, ``a`` the stroke acceleration from the sampled ``v`` through a
    first-order filter of ``tau_a``), the command goes to hard (``a > 0``, into
    compression, where [53] is high in our §6.5 polarity) or soft (``a < 0``) and is held
    until ``|v|`` leaves the zone (``zone`` = +1 hard, -1 soft, 0 off). The PID
    integrator is frozen during the hold. ``overshoot`` resumes the PID as it was (the
    study's compensator: its integrator still holds the setting of the previous direction,
    the transient on leaving the zone); ``overshoot_smooth`` resumes bumplessly (the
    integrator is set so that the PID output equals the held command) and blends from the
    held command to the PID linearly over ``exit_time``.
``smith`` / ``smith_aw`` (§6.6, Smith predictor on the valve's dead time)
    A PI (``K_p_smith``, ``K_i_smith``) on ``e_sp = e - (y_0 - y_d)``, where ``y_0`` and
    ``y_d`` are the internal valve model ([42], ``model_tau``, ``model_zeta``,
    ``model_t_d``) without and with its dead time, both driven by the controller's
    command. ``smith``: the textbook form, the model driven by the unclipped PI output and
    no anti-windup, which breaks when the valve saturates (the study: "wrecked by the
    saturation"): the model then predicts a setting the clipped valve never reaches.
    ``smith_aw``: the predictor model includes the saturation (driven by the clipped
    command) and the integrator is conditional (anti-windup). On a linear plant equal to
    the model and without saturation both are exact: the loop is the delay-free loop
    delayed by ``t_d`` (``tests/test_controllers.py``).
``gain_scheduled`` (the PID scheduled on the App. D table)
    The PID with its proportional gain scheduled on ``alpha = T(cell) / T(nominal)``,
    where ``T = 2 zeta tau + t_d`` is the mean delay (first moment of the impulse
    response) of [42] and the cell is the App. D entry (:mod:`models.valve_appd`) for the
    current ``|v|``, stroke direction and switch direction (the controller classifies its
    own command changes with the valve's rule): ``K_p min(1, 1/alpha)``, ``K_i`` and
    ``K_d`` unchanged. A valve ``alpha`` times slower has its phase crossover ``alpha``
    times lower, so the gain that keeps the nominal tuning's margin falls as ``1/alpha``;
    where the cell is faster than nominal the optimised gain is kept (it was optimised
    against tracking noise, not limited by the valve). We also tried the pure time
    scaling ``K_i alpha``, ``K_d alpha`` (the exact answer for a time-scaled valve): it made
    the hump worse (RMS_comp 904 N against the PID's 360 N on the invented App. D table
    used until 2026-12-21, 0.1 ms loop, first 3 s; not re-measured on the study's table) because the integral, which carries the setting across each
    reversal, becomes ten times slower exactly where the valve is slowest. ``zone`` = ``alpha``.
``ekf_smc`` (§6.7 feedback linearisation with sliding mode, [43] EKF)
    An extended Kalman filter (:class:`SettingEKF`) estimates the augmented state
    ``(f, f', w = 1/tau)`` of the valve [42] (``model_zeta``, ``model_t_d`` known) from the
    measured force ``F = F_s(v) + D(v) f`` (noise ``sigma_F``); the controller linearises
    the valve (first-order equivalent time constant ``2 zeta / w``, with the estimated
    ``w``) and imposes a sliding surface on ``s = f_d - f_hat``: the command ``f_c`` is the
    one that moves the model's setting by ``(1 - exp(-lambda h)) s + h K_smc sat(s / phi)``
    in the next sample. Near ``v = 0`` (``D -> 0``) the force carries no information and
    the EKF runs on its model. ``zone`` = estimated ``tau`` [s]. For identification,
    :class:`ValveParameterEKF` also estimates ``zeta`` (state ``(f, f', 1/tau, zeta)``,
    ``t_d`` given), checked against the least-squares fit [44].
``hinf`` (§6.7 H-infinity, not done in the study)
    ``f_c = f_d + K(e)``: feedforward of [53] plus an H-infinity controller ``K`` synthesised
    with python-control (slycot) by mixed sensitivity on the nominal valve [42] with a
    2nd-order Padé dead time; ``W1`` a band weight on the tracking error over 1-8 Hz
    (driver sensitivity; the 1 Hz chassis and 10 Hz axle disturbances sit at and just above
    its edges), ``W2`` on the command, ``W3`` on the complementary sensitivity above 60 Hz
    (robustness to the slower App. D cells). The continuous design is cached in
    :mod:`models.hinf_design` (``scripts/synth_hinf.py`` regenerates and checks it) and
    discretised (Tustin, in plain Python floats: the same bits in every host) at the first sample
    period.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from .controller import Controller, ControllerParams
from .valve import SECOND_ORDER_PRESETS, Valve, ValveParams

MODES: dict[str, str] = {
    "pid": "PID [55] on the error [54] (the study's controller)",
    "skyhook": "skyhook F = -c_sky v_s (force on the chassis -c_sky v_s), clipped to the damper's range, via [53]",
    "groundhook": "groundhook F = c_ground v_u, clipped to the damper's range, via [53]",
    "overshoot": "PID + overshoot compensator / no-activity zone, abrupt exit (the study's)",
    "overshoot_smooth": "PID + overshoot compensator / no-activity zone, bumpless smoothed exit",
    "smith": "Smith predictor on the valve dead time, textbook (no saturation in the model)",
    "smith_aw": "Smith predictor with the saturation in the model and anti-windup",
    "gain_scheduled": "PID with K_p scheduled on the App. D valve cell (|v|, stroke, switch direction)",
    "ekf_smc": "EKF of the setting f (augmented with 1/tau) + feedback linearisation + sliding mode",
    "hinf": "feedforward [53] + H-infinity controller (1-8 Hz tracking weight), discretised",
}


def _clip01(x: float) -> float:
    return 1.0 if x > 1.0 else (0.0 if x < 0.0 else x)


@dataclass
class ModeParams:
    """Parameters of the modes (SI). Defaults are the documented designs."""

    mode: str = "pid"
    c_sky: float = 17500.0  # [N s/m] skyhook gain (total at the wheel)
    c_ground: float = 5000.0  # [N s/m] groundhook gain
    v_zone: float = 0.03  # [m/s] no-activity zone half-width
    a_zone: float = 2.0  # [m/s^2] acceleration that arms the compensator on entry
    tau_a: float = 0.002  # [s] acceleration filter
    exit_time: float = 0.01  # [s] blend on leaving the zone (overshoot_smooth)
    K_p_smith: float = 1.0
    K_i_smith: float = 0.004  # [s]
    model_tau: float = SECOND_ORDER_PRESETS["nominal"][0]  # [s] internal valve model (smith, ekf_smc)
    model_zeta: float = SECOND_ORDER_PRESETS["nominal"][1]
    model_t_d: float = SECOND_ORDER_PRESETS["nominal"][2]  # [s]
    sigma_F: float = 50.0  # [N] EKF measurement noise
    q_0: float = 0.5  # EKF process noise on f [1/sqrt(s)]
    q_f: float = 50.0  # EKF process noise on f' [1/s per sqrt(s)]
    q_w: float = 200.0  # EKF random walk of w = 1/tau [1/s per sqrt(s)]
    lambda_smc: float = 150.0  # [1/s] sliding-surface rate
    K_smc: float = 5.0  # [1/s] switching gain
    phi_smc: float = 0.05  # boundary layer of sat(s/phi)
    schedule_table: dict | None = field(default=None, repr=False)  # App. D table override (tests)

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"mode: must be one of {', '.join(MODES)}, got {self.mode!r}")
        checks = {"skyhook": ("c_sky",), "groundhook": ("c_ground",), "overshoot": ("v_zone", "a_zone", "tau_a"),
                  "overshoot_smooth": ("v_zone", "a_zone", "tau_a", "exit_time"),
                  "smith": ("K_p_smith", "K_i_smith", "model_tau", "model_zeta"),
                  "smith_aw": ("K_p_smith", "K_i_smith", "model_tau", "model_zeta"),
                  "ekf_smc": ("model_tau", "model_zeta", "sigma_F", "lambda_smc", "phi_smc")}
        unit = {"c_sky": "N.s/m", "c_ground": "N.s/m", "v_zone": "m/s", "a_zone": "m/s2", "tau_a": "s",
                "exit_time": "s", "K_i_smith": "s", "model_tau": "s", "sigma_F": "N", "lambda_smc": "1/s"}
        for name in checks.get(self.mode, ()):
            val = getattr(self, name)
            if not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
                raise ValueError(f"{name}: must be > 0 {unit.get(name, '')} for mode {self.mode}, got {val!r}".replace(
                    "  for", " for"))
        if self.mode in ("smith", "smith_aw", "ekf_smc") and not self.model_t_d >= 0:
            raise ValueError(f"model_t_d: must be >= 0 s for mode {self.mode}, got {self.model_t_d!r}")
        if self.mode in ("smith", "smith_aw", "ekf_smc") and not self.model_zeta < 1.0:
            raise ValueError(f"model_zeta: must be < 1 (under-damped valve model) for mode {self.mode}, "
                             f"got {self.model_zeta!r}")


class ModeController(Controller):
    """Base of the modes: the PID's tables, regularisation and output mapping."""

    def __init__(self, params: ControllerParams | None = None, mode: ModeParams | None = None):
        self.m = mode or ModeParams()
        super().__init__(params)

    def reset(self) -> None:
        super().reset()
        self.zone = 0.0


class Pid(ModeController):
    pass


class Skyhook(ModeController):
    """Skyhook / groundhook force demand, clipped to the damper's range, open loop through [53]."""

    def step(self, v, F, h, v_s=0.0):
        p = self.p
        n = p.n_parallel
        F_s = n * self.soft(v)
        F_h = n * self.hard(v)
        D = F_h - F_s
        if self.m.mode == "skyhook":
            F_req = -self.m.c_sky * v_s
        else:
            F_req = self.m.c_ground * (v + v_s)  # v_u = v + v_s
        lo, hi = (F_s, F_h) if F_s <= F_h else (F_h, F_s)
        F_d = hi if F_req > hi else (lo if F_req < lo else F_req)
        den = D * D + p.dF_eps * p.dF_eps
        f_d = ((F_d - F_s) * D + p.f_0 * p.dF_eps * p.dF_eps) / den
        e = (F_d - F) * D / den
        f_c = _clip01(f_d)
        self.F_req = F_req
        self.sat = 1.0 if F_req != F_d else 0.0
        self.raw = f_d
        self._out(F_d, f_d, e, f_c)
        return self.u


class Overshoot(ModeController):
    """PID with the §6.6 overshoot compensator (no-activity zone); abrupt or smoothed exit."""

    def reset(self):
        super().reset()
        self._v_prev = None
        self.a = 0.0
        self._held = 0.0
        self._blend = 0.0  # time left in the exit blend [s]

    def step(self, v, F, h, v_s=0.0):
        p, m = self.p, self.m
        F_d, F_s, D, den = self._targets(v)
        f_d = ((F_d - F_s) * D + p.f_0 * p.dF_eps * p.dF_eps) / den
        e = (F_d - F) * D / den
        if self._v_prev is None:
            self._v_prev = v
        a_raw = (v - self._v_prev) / h if h > 0 else 0.0
        self.a += (a_raw - self.a) * (1.0 - math.exp(-h / m.tau_a)) if h > 0 else 0.0
        inside = abs(v) < m.v_zone
        entering = inside and abs(self._v_prev) >= m.v_zone
        self._v_prev = v
        offset = f_d if p.feedforward else 0.0
        if self.zone == 0.0 and entering and abs(self.a) > m.a_zone:
            self.zone = 1.0 if self.a > 0 else -1.0
            self._held = 1.0 if self.a > 0 else 0.0
        if self.zone != 0.0 and not inside:  # leaving the zone
            self.zone = 0.0
            if m.mode == "overshoot_smooth":
                # bumpless: the PID output (before the clip) equals the held command now
                self.xi = self._held - p.K_p * e - offset
                self._blend = m.exit_time
        if self.zone != 0.0:
            xi = self.xi
            self._pid(e, offset, h, p.K_p, p.K_i, p.K_d)  # keeps the derivative filter running
            self.xi = xi  # integrator frozen during the hold
            f_c = self._held
            self.sat = 1.0
        else:
            f_c = self._pid(e, offset, h, p.K_p, p.K_i, p.K_d)
            if self._blend > 0.0:
                w = self._blend / m.exit_time
                f_c = w * self._held + (1.0 - w) * f_c
                self._blend = max(0.0, self._blend - h)
        self._out(F_d, f_d, e, f_c)
        return self.u


class Smith(ModeController):
    """Smith predictor on the valve's dead time; ``smith_aw`` with saturation in the model and anti-windup."""

    def reset(self):
        super().reset()
        m = self.m
        vp = ValveParams("second_order", m.model_tau, m.model_zeta, m.model_t_d)
        self.model_d = Valve(vp)  # with dead time
        self.model_0 = Valve(ValveParams("second_order", m.model_tau, m.model_zeta, 0.0))  # without
        f0 = 0.0 if self.p.feedforward else self.p.f_0
        self.xi = f0
        self.model_d.reset(self.p.f_0)
        self.model_0.reset(self.p.f_0)

    def smith_step(self, e: float, h: float, offset: float = 0.0) -> float:
        """One sample of the predictor and PI on the measured error ``e``; returns the clipped command."""
        m = self.m
        e_sp = e - (self.model_0.f - self.model_d.f)
        raw = m.K_p_smith * e_sp + self.xi + offset
        f_c = _clip01(raw)
        aw = m.mode == "smith_aw"
        if h > 0.0:  # h = 0: outputs at initialisation, nothing advances
            if not (aw and ((raw > 1.0 and e_sp > 0.0) or (raw < 0.0 and e_sp < 0.0))):
                self.xi += m.K_p_smith / m.K_i_smith * e_sp * h
            u_model = f_c if aw else raw
            self.model_0.step(u_model, h)
            self.model_d.step(u_model, h)
        self.raw = raw
        self.sat = 1.0 if raw != f_c else 0.0
        self.zone = e_sp
        return f_c

    def step(self, v, F, h, v_s=0.0):
        p = self.p
        F_d, F_s, D, den = self._targets(v)
        f_d = ((F_d - F_s) * D + p.f_0 * p.dF_eps * p.dF_eps) / den
        e = (F_d - F) * D / den
        f_c = self.smith_step(e, h, f_d if p.feedforward else 0.0)
        self._out(F_d, f_d, e, f_c)
        return self.u


class GainScheduled(ModeController):
    """PID with ``K_p`` scheduled on the App. D valve cell: ``K_p min(1, 1/alpha)``."""

    def reset(self):
        super().reset()
        from .valve_appd import fill_blanks

        self._table = fill_blanks(self.m.schedule_table) if self.m.schedule_table is not None else None
        tau, zeta, td = SECOND_ORDER_PRESETS["nominal"]
        self.T_ref = 2.0 * zeta * tau + td
        self.anchor = self.p.f_0
        self.switch = "SH"
        self.zone = 1.0

    def alpha(self, v: float) -> float:
        """Mean delay ``2 zeta tau + t_d`` of the App. D cell at ``v`` over the nominal valve's."""
        from .valve_appd import schedule

        tau, zeta, td = schedule(self.switch, v, self._table)
        return (2.0 * zeta * tau + td) / self.T_ref

    def step(self, v, F, h, v_s=0.0):
        from .valve_appd import classify_switch

        p = self.p
        F_d, F_s, D, den = self._targets(v)
        f_d = ((F_d - F_s) * D + p.f_0 * p.dF_eps * p.dF_eps) / den
        e = (F_d - F) * D / den
        a = self.alpha(v)
        f_c = self._pid(e, f_d if p.feedforward else 0.0, h, p.K_p * (1.0 / a if a > 1.0 else 1.0), p.K_i, p.K_d)
        if abs(f_c - self.anchor) > 0.02:  # the valve's switch rule (models.valve_appd), on our own command
            self.switch = classify_switch(self.anchor, f_c)
            self.anchor = f_c
        self.zone = a
        self._out(F_d, f_d, e, f_c)
        return self.u


class SettingEKF:
    """EKF of the valve setting [43]: state ``(f, f', w = 1/tau)`` of [42] with known ``zeta``, dead time.

    ``predict(u_delayed, h)`` propagates the mean exactly over ``h`` with the command
    held (the closed-form under-damped solution, as :func:`models.valve_appd.propagate`)
    and the covariance with the exact Jacobian (the closed form differentiated in ``f``,
    ``f'`` and ``w``); ``update(F, F_s, D)`` fuses a force measurement ``F = F_s + D f``
    (variance ``R``). Process noise ``diag(q_0^2, q_f^2, q_w^2) h``. Written out in scalars
    (the covariance is symmetric: six numbers), a few microseconds per sample.
    """

    def __init__(self, f0: float, tau0: float, zeta: float, R: float, q_f: float, q_w: float, q_0: float = 0.0,
                 P0=(0.04, 1.0, None)):
        if not 0.0 < zeta < 1.0:
            raise ValueError(f"model_zeta: must be in (0, 1), got {zeta}")
        self.zeta = zeta
        self._kz = math.sqrt(1.0 - zeta * zeta)
        self.x = [f0, 0.0, 1.0 / tau0]
        pw = P0[2] if P0[2] is not None else (0.5 / tau0) ** 2
        self._p = [P0[0], 0.0, 0.0, P0[1], 0.0, pw]  # p00, p01, p02, p11, p12, p22
        self.R, self.q_f, self.q_w, self.q_0 = R, q_f, q_w, q_0

    @property
    def P(self) -> list:
        p00, p01, p02, p11, p12, p22 = self._p
        return [[p00, p01, p02], [p01, p11, p12], [p02, p12, p22]]

    def predict(self, u: float, h: float) -> None:
        f, df, w = self.x
        if w < 20.0:  # tau <= 50 ms
            w = 20.0
        z, kz = self.zeta, self._kz
        r = z / kz
        E = math.exp(-z * w * h)
        th = w * kz * h
        c, s = math.cos(th), math.sin(th)
        a11 = E * (c + r * s)
        a12 = E * s / (w * kz)
        a21 = -E * w / kz * s
        a22 = E * (c - r * s)
        e0 = f - u
        # derivatives of the transition in w (dE/dw = -zeta h E, dth/dw = kz h)
        dE = -z * h * E
        kh = kz * h
        d11 = dE * (c + r * s) + E * (-s + r * c) * kh
        d12 = (dE * s + E * c * kh) / (w * kz) - a12 / w
        d21 = -(dE * s + E * c * kh) * w / kz - E * s / kz
        d22 = dE * (c - r * s) + E * (-s - r * c) * kh
        g1 = d11 * e0 + d12 * df
        g2 = d21 * e0 + d22 * df
        self.x = [u + a11 * e0 + a12 * df, a21 * e0 + a22 * df, w]
        p00, p01, p02, p11, p12, p22 = self._p
        m00 = a11 * p00 + a12 * p01 + g1 * p02
        m01 = a11 * p01 + a12 * p11 + g1 * p12
        m02 = a11 * p02 + a12 * p12 + g1 * p22
        m10 = a21 * p00 + a22 * p01 + g2 * p02
        m11 = a21 * p01 + a22 * p11 + g2 * p12
        m12 = a21 * p02 + a22 * p12 + g2 * p22
        self._p = [m00 * a11 + m01 * a12 + m02 * g1 + self.q_0 * self.q_0 * h,
                   m00 * a21 + m01 * a22 + m02 * g2,
                   m02,
                   m10 * a21 + m11 * a22 + m12 * g2 + self.q_f * self.q_f * h,
                   m12,
                   p22 + self.q_w * self.q_w * h]

    def update(self, F: float, F_s: float, D: float) -> None:
        p00, p01, p02, p11, p12, p22 = self._p
        S = D * D * p00 + self.R
        k0, k1, k2 = p00 * D / S, p01 * D / S, p02 * D / S
        res = F - (F_s + D * self.x[0])
        x = self.x
        self.x = [x[0] + k0 * res, x[1] + k1 * res, x[2] + k2 * res]
        q = D * D / S
        self._p = [p00 - q * p00 * p00, p01 - q * p00 * p01, p02 - q * p00 * p02,
                   p11 - q * p01 * p01, p12 - q * p01 * p02, p22 - q * p02 * p02]

    @property
    def tau(self) -> float:
        return 1.0 / self.x[2]


class ValveParameterEKF:
    """Online estimator of the valve's ``tau`` and ``zeta`` [43]: EKF on ``(f, f', w = 1/tau, zeta)``.

    For identification (not in the FMU's hot loop): numpy, Jacobian by central differences
    of the exact closed-form transition; ``t_d`` is known (given) because a dead time is not
    a differentiable state (``tests/test_controllers.py`` compares the estimates with the
    least-squares fit [44] of :func:`cosim.workflows.identify.fit_valve`, which fits ``t_d`` too).
    """

    def __init__(self, f0: float, tau0: float, zeta0: float, R: float, q=(0.5, 50.0, 200.0, 0.5), P0=None):
        import numpy as np

        self.x = np.array([f0, 0.0, 1.0 / tau0, zeta0])
        self.P = np.diag(P0 if P0 is not None else (0.04, 1.0, (0.5 / tau0) ** 2, 0.2 ** 2))
        self.Qd = np.array(q, float) ** 2
        self.R = R

    @staticmethod
    def _f(x, u, h):
        import numpy as np

        from .valve_appd import propagate

        w = min(max(x[2], 20.0), 5000.0)
        z = min(max(x[3], 0.05), 0.98)
        f1, df1 = propagate(x[0], x[1], u, h, 1.0 / w, z)
        return np.array([f1, df1, x[2], x[3]])

    def predict(self, u: float, h: float) -> None:
        import numpy as np

        x = self.x
        J = np.zeros((4, 4))
        for j, dx in enumerate((1e-6, 1e-4, 1e-3 * abs(x[2]) + 1e-6, 1e-5)):
            xp, xm = x.copy(), x.copy()
            xp[j] += dx
            xm[j] -= dx
            J[:, j] = (self._f(xp, u, h) - self._f(xm, u, h)) / (2 * dx)
        self.x = self._f(x, u, h)
        self.P = J @ self.P @ J.T + np.diag(self.Qd * h)

    def update(self, F: float, F_s: float, D: float) -> None:
        import numpy as np

        H = np.array([D, 0.0, 0.0, 0.0])
        S = float(H @ self.P @ H) + self.R
        K = self.P @ H / S
        self.x = self.x + K * (F - F_s - D * self.x[0])
        self.P = (np.eye(4) - np.outer(K, H)) @ self.P

    @property
    def tau(self) -> float:
        return 1.0 / self.x[2]

    @property
    def zeta(self) -> float:
        return float(self.x[3])


class EkfSmc(ModeController):
    """EKF of the setting feeding a feedback-linearising sliding-mode controller (§6.7)."""

    def reset(self):
        super().reset()
        m = self.m
        self.ekf = SettingEKF(self.p.f_0, m.model_tau, m.model_zeta, m.sigma_F ** 2, m.q_f, m.q_w, m.q_0)
        self._hist = None
        self._h = None
        self.zone = m.model_tau

    def smc_command(self, f_hat: float, f_d: float, tau_eq: float, h: float) -> float:
        """Feedback linearisation of the first-order equivalent valve + the sliding law (unclipped)."""
        m = self.m
        s = f_d - f_hat
        a = math.exp(-h / tau_eq)
        sat = s / m.phi_smc
        sat = 1.0 if sat > 1.0 else (-1.0 if sat < -1.0 else sat)
        move = (1.0 - math.exp(-m.lambda_smc * h)) * s + h * m.K_smc * sat
        return f_hat + move / (1.0 - a)

    def step(self, v, F, h, v_s=0.0):
        from collections import deque

        p, m = self.p, self.m
        F_d, F_s, D, den = self._targets(v)
        f_d = ((F_d - F_s) * D + p.f_0 * p.dF_eps * p.dF_eps) / den
        e = (F_d - F) * D / den
        if h <= 0.0:  # outputs at initialisation: the current estimate, nothing advances
            f_c = _clip01(self.ekf.x[0])
            self.raw, self.sat, self.f_hat, self.zone = f_c, 0.0, self.ekf.x[0], 1.0 / self.ekf.x[2]
            self._out(F_d, f_d, e, f_c)
            return self.u
        if self._hist is None or abs(h - self._h) > 1e-9 * h:
            k = max(0, int(round(m.model_t_d / h)))
            last = self._hist[-1] if self._hist else p.f_0
            self._hist = deque([last] * (k + 1), maxlen=k + 1)
            self._h = h
        ekf = self.ekf
        ekf.update(F, F_s, D)  # the force measured at the end of the last sample
        tau_hat = 1.0 / ekf.x[2]
        raw = self.smc_command(ekf.x[0], f_d, 2.0 * m.model_zeta * tau_hat, h)
        f_c = _clip01(raw)
        self._hist.append(f_c)
        ekf.predict(self._hist[0], h)  # the command that reaches the valve after the dead time
        self.raw = raw
        self.sat = 1.0 if raw != f_c else 0.0
        self.f_hat = ekf.x[0]
        self.zone = tau_hat
        self._out(F_d, f_d, e, f_c)
        return self.u


def _inverse(a: list) -> list:
    """Inverse of the square matrix ``a`` (lists of floats) by Gauss-Jordan elimination with partial pivoting."""
    n = len(a)
    m = [list(row) + [1.0 if i == j else 0.0 for j in range(n)] for i, row in enumerate(a)]
    for c in range(n):
        r = max(range(c, n), key=lambda i: abs(m[i][c]))
        if m[r][c] == 0.0:
            raise ZeroDivisionError("singular matrix in the H-infinity discretisation")
        m[c], m[r] = m[r], m[c]
        piv = m[c][c]
        m[c] = [x / piv for x in m[c]]
        for i in range(n):
            if i != c and m[i][c] != 0.0:
                f = m[i][c]
                m[i] = [x - f * y for x, y in zip(m[i], m[c])]
    return [row[n:] for row in m]


class Hinf(ModeController):
    """Feedforward [53] plus the cached H-infinity controller, discretised (Tustin) at the first sample."""

    def reset(self):
        super().reset()
        from . import hinf_design

        self.Ac, self.Bc, self.Cc, self.Dc = hinf_design.A, hinf_design.B, hinf_design.C, hinf_design.D
        self._h = None
        self.x = [0.0] * len(self.Ac)

    def _discretise(self, h: float) -> None:
        """Tustin at step ``h`` [s]: ``M = (I - h/2 A)^-1``, ``Ad = M (I + h/2 A)``, ``Bd = h M B``, ``Cd = C M``,
        ``Dd = D + h/2 C M B``. In plain Python floats (Gauss-Jordan, partial pivoting), not numpy: the design
        has a pole near 6e11 rad/s and ``I - h/2 A`` a condition number near 5e10, so the BLAS kernel's rounding
        (OpenBLAS picks one per CPU, or per ``OPENBLAS_CORETYPE``) moved ``u`` by up to 2e-5 V between two
        hosts of the same FMU on one machine; IEEE arithmetic in a fixed order gives every host the same bits."""
        n = len(self.Ac)
        A = [[float(x) for x in row] for row in self.Ac]
        B = [float(x) for x in self.Bc]  # models.hinf_design: A (n, n), B (n,), C (n,), D a number
        C = [float(x) for x in self.Cc]
        D = float(self.Dc)
        g = 0.5 * h
        M = _inverse([[(1.0 if i == j else 0.0) - g * A[i][j] for j in range(n)] for i in range(n)])
        P = [[(1.0 if i == j else 0.0) + g * A[i][j] for j in range(n)] for i in range(n)]
        MB = [sum(M[i][k] * B[k] for k in range(n)) for i in range(n)]
        # a new step size re-discretises and keeps the state (approximate across the change)
        self._Ad = [[sum(M[i][k] * P[k][j] for k in range(n)) for j in range(n)] for i in range(n)]
        self._Bd = [x * h for x in MB]
        self._Cd = [sum(C[k] * M[k][j] for k in range(n)) for j in range(n)]
        self._Dd = D + sum(c * x for c, x in zip(C, MB)) * g
        self._h = h

    def step(self, v, F, h, v_s=0.0):
        p = self.p
        F_d, F_s, D, den = self._targets(v)
        f_d = ((F_d - F_s) * D + p.f_0 * p.dF_eps * p.dF_eps) / den
        e = (F_d - F) * D / den
        if h <= 0.0:  # outputs at initialisation: the continuous feedthrough, nothing advances
            y = sum(c * xi for c, xi in zip(self.Cc, self.x)) + float(self.Dc) * e
            raw = f_d + y
            f_c = _clip01(raw)
            self.raw, self.sat, self.zone = raw, 1.0 if raw != f_c else 0.0, y
            self._out(F_d, f_d, e, f_c)
            return self.u
        if self._h is None or abs(h - self._h) > 1e-9 * self._h:
            self._discretise(h)
        x = self.x
        y = sum(c * xi for c, xi in zip(self._Cd, x)) + self._Dd * e
        Ad, Bd = self._Ad, self._Bd
        self.x = [sum(a * xj for a, xj in zip(row, x)) + b * e for row, b in zip(Ad, Bd)]
        raw = f_d + y
        f_c = _clip01(raw)
        self.raw = raw
        self.sat = 1.0 if raw != f_c else 0.0
        self.zone = y
        self._out(F_d, f_d, e, f_c)
        return self.u


CLASSES = {"pid": Pid, "skyhook": Skyhook, "groundhook": Skyhook, "overshoot": Overshoot,
           "overshoot_smooth": Overshoot, "smith": Smith, "smith_aw": Smith, "gain_scheduled": GainScheduled,
           "ekf_smc": EkfSmc, "hinf": Hinf}


def make_controller(params: ControllerParams, mode: ModeParams) -> ModeController:
    """The controller of ``mode.mode`` (validated by :class:`ModeParams`)."""
    return CLASSES[mode.mode](params, mode)

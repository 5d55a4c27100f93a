"""ControllableDamper FMU: black-box Öhlins damper (thin wrapper of :mod:`models.damper`).

Ports: ``v`` stroke velocity and ``q`` stroke, positive in **compression**; ``u``
control voltage [V]; ``F`` total force of ``n_parallel`` dampers, positive when it
**resists compression** (a passive damper has ``F*v >= 0``). Below 0.5 V the valve
goes to the fail-safe setting ``f_failsafe`` (default 0.6, the 2 V medium setting).
"""
from cosim_slave import CosimSlave, Var
from models.curves import F_HARD, F_SOFT, N_TABLE, V_GRID
from models.damper import BesingerDamper, ControllableDamper as Model, DamperParams
from models.effects import EffectChain, EffectValues
from models.valve import ValveParams


class ControllableDamper(CosimSlave):
    description = "Controllable (Öhlins) damper: hard/soft interpolation [39], voltage scaling [40], valve dynamics [41]/[42]; cosim project"
    VARIABLES = (
        Var("v", "input", "m/s", "Stroke velocity, positive in compression"),
        Var("q", "input", "m", "Stroke from ride height, positive in compression"),
        Var("u", "input", "V", "Control voltage (0.5 V soft .. 3.0 V hard; below 0.5 V fail-safe)", 1.5),
        Var("F", "output", "N", "Total damper force, positive when resisting compression", depends=("v", "q")),
        Var("f", "output", "1", "Internal setting f (0 soft, 1 hard)"),
        Var("v_sc", "output", "1", "Scaled voltage [40] after the fail-safe rule", depends=("u",)),
        Var("damper_model", "parameter", "", "Damper model: table (interpolation [39] with valve dynamics) | besinger (linear, delayed)", "table", "String"),
        Var("valve", "parameter", "", "Valve model: first_order | minimal | nominal | maximal | custom", "first_order", "String"),
        Var("valve_order", "parameter", "", "custom valve: 1 (eq. [41]) or 2 (eq. [42])", 1, "Integer"),
        Var("tau", "parameter", "s", "custom valve: time constant", 0.0065),
        Var("zeta", "parameter", "1", "custom valve: damping ratio (order 2)", 0.6267),
        Var("t_d", "parameter", "s", "custom valve: dead time", 0.0),
        Var("n_parallel", "parameter", "1", "Number of identical dampers acting in parallel", 2.0),
        Var("u_lo", "parameter", "V", "Voltage of the soft end of the linear range [40]", 0.5),
        Var("u_hi", "parameter", "V", "Voltage of the hard end of the linear range [40]", 3.0),
        Var("u_failsafe", "parameter", "V", "Fail-safe threshold: below it the valve goes to f_failsafe", 0.5),
        Var("gas_spring", "parameter", "", "effect gas_spring on (1) or off (0)", 0, "Integer"),
        Var("F_g0", "parameter", "N", "gas_spring: static force at q = 0", 0.0),
        Var("L_g", "parameter", "m", "gas_spring: gas column length as stroke", 0.3),
        Var("coulomb_friction", "parameter", "", "effect coulomb_friction on (1) or off (0)", 0, "Integer"),
        Var("F_c", "parameter", "N", "coulomb_friction: friction force", 0.0),
        Var("v_s", "parameter", "m/s", "coulomb_friction: smoothing velocity of tanh(v/v_s)", 0.01),
        Var("oil_compressibility", "parameter", "", "effect oil_compressibility on (1) or off (0)", 0, "Integer"),
        Var("tau_c", "parameter", "s", "oil_compressibility: lag time constant of the hydraulic force", 0.002),
        Var("hysteresis", "parameter", "", "effect hysteresis (Dahl) on (1) or off (0)", 0, "Integer"),
        Var("F_h", "parameter", "N", "hysteresis: Dahl loop force", 0.0),
        Var("rho_h", "parameter", "1/m", "hysteresis: Dahl loop stiffness per stroke", 1000.0),
        Var("thermal_fade", "parameter", "", "effect thermal_fade on (1) or off (0)", 0, "Integer"),
        Var("k_fade", "parameter", "1/J", "thermal_fade: fade per dissipated energy", 0.0),
        Var("tau_th", "parameter", "s", "thermal_fade: cooling time constant", 20.0),
        Var("f_failsafe", "parameter", "1", "Setting in fail-safe mode (u < 0.5 V)", 0.6),
        Var("c_soft", "parameter", "N.s/m", "besinger: soft damping of one damper (<= 0: fit to F_soft)", 0.0),
        Var("c_hard", "parameter", "N.s/m", "besinger: hard damping of one damper (<= 0: fit to F_hard)", 0.0),
        Var("t_delay", "parameter", "s", "besinger: delay on the voltage and velocity paths", 0.003),
        Var("besinger_valve", "parameter", "",
            "besinger: valve dynamics before the delay: none (as published) | first_order | minimal | nominal | "
            "maximal", "none", "String"),
        Var("v_table", "parameter", "m/s", "Velocity grid of the curves", V_GRID, size=N_TABLE),
        Var("F_hard", "parameter", "N", "Hard curve of one damper", F_HARD, size=N_TABLE),
        Var("F_soft", "parameter", "N", "Soft curve of one damper", F_SOFT, size=N_TABLE),
    )

    def setup(self, start_time):
        if self.damper_model == "besinger":
            self.model = BesingerDamper(self.c_soft if self.c_soft > 0 else None, self.c_hard if self.c_hard > 0 else None,
                                        self.t_delay, self.n_parallel, self.f_failsafe,
                                        None if self.besinger_valve == "none" else ValveParams.preset(self.besinger_valve))
            self.model.reset(self.u, self.v, self.q)
            return
        if self.damper_model != "table":
            raise ValueError(f"damper_model: must be table or besinger, got {self.damper_model!r}")
        if self.valve == "custom":
            order = int(self.valve_order)
            if order not in (1, 2):
                raise ValueError(f"valve_order: must be 1 or 2, got {order}")
            vp = ValveParams("first_order" if order == 1 else "second_order", self.tau, self.zeta, self.t_d)
        else:
            vp = ValveParams.preset(self.valve)
        self.model = Model(DamperParams(tuple(self.v_table), tuple(self.F_hard), tuple(self.F_soft),
                                        self.n_parallel, vp, self.f_failsafe, self.u_lo, self.u_hi, self.u_failsafe))
        on = tuple(n for n in ("gas_spring", "coulomb_friction", "oil_compressibility", "hysteresis", "thermal_fade")
                   if int(getattr(self, n)))
        if on:
            self.model.effects = EffectChain(EffectValues(on, self.F_g0, self.L_g, self.F_c, self.v_s, self.tau_c,
                                                          self.F_h, self.rho_h, self.k_fade, self.tau_th))
        self.model.reset(self.u, self.v, self.q)

    def outputs(self):
        m = self.model
        self.F, self.f, self.v_sc = m.F, m.f, getattr(m, "v_sc", m.f)

    def step(self, t, h):
        m = self.model
        m.step(self.v, self.q, self.u, h)
        self.F, self.f, self.v_sc = m.F, m.f, getattr(m, "v_sc", m.f)

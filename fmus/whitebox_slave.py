"""WhiteboxDamper FMU: white-box passive monotube damper (thin wrapper of :mod:`models.whitebox`).

Ports: ``v`` stroke velocity, positive in **compression**; ``q`` stroke from **full
extension**, positive in compression; ``T_tube`` tube temperature [K]; ``F`` force of
``n_parallel`` dampers, positive when it **resists compression**; ``T_gas`` gas temperature.
"""
from cosim_slave import CosimSlave, Var
from models.whitebox import WhiteboxDamper as Model, WhiteboxParams

_P = WhiteboxParams()


class WhiteboxDamper(CosimSlave):
    description = "White-box passive monotube damper [32]-[38]: flow regimes, gas spring, gas temperature; cosim project"
    VARIABLES = (
        Var("v", "input", "m/s", "Stroke velocity, positive in compression"),
        Var("q", "input", "m", "Stroke from full extension, positive in compression", 0.2),
        Var("T_tube", "input", "K", "Tube and oil temperature", _P.T_tube),
        Var("F", "output", "N", "Damper force, positive when resisting compression", depends=("v", "q")),
        Var("T_gas", "output", "K", "Gas (nitrogen) temperature T_3"),
        Var("p_gas", "output", "Pa", "Gas pressure p_2 = p_3", depends=("q",)),
        Var("p_b", "parameter", "Pa", "Pressure drop at the start of blow-off", _P.p_b),
        Var("p_r", "parameter", "Pa", "Pressure drop at the start of restriction", _P.p_r),
        Var("v_b", "parameter", "m/s", "Velocity at the start of blow-off", _P.v_b),
        Var("v_r", "parameter", "m/s", "Velocity at the start of restriction", _P.v_r),
        Var("compression_ratio", "parameter", "1", "Compression pressure drop over rebound", _P.compression_ratio),
        Var("m_g", "parameter", "kg", "Gas mass", _P.m_g),
        Var("c_v", "parameter", "J/(kg.K)", "Gas heat capacity at constant volume", _P.c_v),
        Var("lambda_g", "parameter", "W/K", "Heat transfer coefficient gas-tube", _P.lambda_g),
        Var("q_max", "parameter", "m", "Stroke at which the gas volume would vanish", _P.q_max),
        Var("n_parallel", "parameter", "1", "Number of identical dampers in parallel", 1.0),
    )

    def setup(self, start_time):
        self.model = Model(WhiteboxParams(self.p_b, self.p_r, self.v_b, self.v_r, self.compression_ratio, self.m_g,
                                          _P.R, self.c_v, self.lambda_g, self.q_max, self.T_tube))
        self.model.reset(self.q, self.v)

    def outputs(self):
        m = self.model
        self.F = self.n_parallel * m.force(self.v, self.q)
        self.T_gas = m.T3
        self.p_gas = m.gas_pressure(self.q)

    def step(self, t, h):
        m = self.model
        m.p = WhiteboxParams(**{**m.p.__dict__, "T_tube": float(self.T_tube)}) if m.p.T_tube != self.T_tube else m.p
        m.step(self.v, self.q, h)
        self.outputs()

"""Rig FMU: a damper test rig imposing stroke, stroke velocity and control voltage (wraps :mod:`models.rig`).

Outputs ``q`` and ``v`` are positive in **compression**; ``u`` in volts. The outputs at
the end of a step are the rig state at that time.
"""
from cosim_slave import CosimSlave, Var
from models.rig import Rig as Model


class Rig(CosimSlave):
    description = "Damper test rig: VDA sine, constant velocity or CSV replay, with voltage steps; cosim project"
    VARIABLES = (
        Var("q", "output", "m", "Imposed stroke, positive in compression"),
        Var("v", "output", "m/s", "Imposed stroke velocity, positive in compression"),
        Var("u", "output", "V", "Control voltage"),
        Var("mode", "parameter", "", "sine | constant_velocity | csv", "sine", "String",
            choices=("sine", "constant_velocity", "csv")),
        Var("hub", "parameter", "m", "VDA hub of the sine mode: the stroke amplitude (appendix C)", 0.05,
            min=0.0, min_exclusive=True),
        Var("rpm", "parameter", "1", "Eccentric speed of the sine mode [rev/min]", 100.0, min=0.0, min_exclusive=True),
        Var("v0", "parameter", "m/s", "Velocity of the constant-velocity mode", 0.1),
        Var("ramp", "parameter", "s", "Ramp time to v0 (constant-velocity mode)", 0.02),
        Var("q0", "parameter", "m", "Mid stroke position", 0.0),
        Var("u0", "parameter", "V", "Voltage before t_step", 1.5),
        Var("u1", "parameter", "V", "Voltage from t_step on", 1.5),
        Var("t_step", "parameter", "s", "Time of the voltage step (< 0: none)", -1.0),
        Var("csv_file", "parameter", "", "CSV with time, displacement, velocity, voltage (csv mode)", "", "String"),
    )

    def setup(self, start_time):
        self.model = Model(self.mode, self.hub, self.rpm, self.v0, self.ramp, self.q0, self.u0, self.u1,
                           self.t_step, self.csv_file)
        self._t0 = start_time
        self.outputs_at(start_time)

    def outputs_at(self, t):
        self.q, self.v, self.u = self.model.state(t - self._t0)

    def outputs(self):
        self.outputs_at(self._t0)

    def step(self, t, h):
        self.outputs_at(t + h)

"""TestODE: a scalar linear ODE FMU for master tests (built at test time).

``dx/dt = a x + b u`` integrated exactly for an input held over the step;
outputs ``y = x`` (a state output) and ``yd = x + d u`` (direct feedthrough of ``u``).
``fail_at`` / ``nan_at`` [s] (negative: never) make a step raise or output NaN.
"""
import math

from cosim_slave import CosimSlave, Var


class TestODE(CosimSlave):
    description = "Scalar linear ODE for master tests"
    VARIABLES = (
        Var("u", "input", "1", "input"),
        Var("y", "output", "1", "state output x"),
        Var("yd", "output", "1", "feedthrough output x + d u", depends=("u",)),
        Var("a", "parameter", "1/s", "pole", -1.0),
        Var("b", "parameter", "1/s", "input gain", 1.0),
        Var("d", "parameter", "1", "feedthrough gain", 0.0),
        Var("x0", "parameter", "1", "initial state", 0.0),
        Var("fail_at", "parameter", "s", "raise in the step starting at this time (<0: never)", -1.0),
        Var("nan_at", "parameter", "s", "output NaN from this time (<0: never)", -1.0),
    )

    def setup(self, start_time):
        self.x = float(self.x0)
        self.outputs()

    def outputs(self):
        self.y = self.x
        self.yd = self.x + self.d * self.u

    def step(self, t, h):
        if 0 <= self.fail_at <= t + 1e-12:
            raise RuntimeError("requested failure")
        a, b = self.a, self.b
        if a == 0.0:
            self.x += b * self.u * h
        else:
            e = math.exp(a * h)
            self.x = e * self.x + (e - 1.0) / a * b * self.u
        self.outputs()
        if 0 <= self.nan_at <= t + h + 1e-12:
            self.y = float("nan")

"""Trivial FMU for the benchmark floor: as many ports as our biggest, a step that does nothing."""
from cosim_slave import CosimSlave, Var


class Trivial(CosimSlave):
    description = "Benchmark floor: trivial slave"
    VARIABLES = tuple(Var(f"u{i}", "input", "1", "input") for i in range(4)) + tuple(
        Var(f"y{i}", "output", "1", "output") for i in range(8))

    def setup(self, start_time):
        pass

    def outputs(self):
        pass

    def step(self, t, h):
        pass

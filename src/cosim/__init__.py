"""cosim: co-simulation of controllable dampers imitating passive ones.

Layers: :mod:`cosim.scenario` parses and validates scenario YAML into typed records,
:mod:`cosim.fmu` loads FMUs and their model descriptions, :mod:`cosim.master` runs the
fixed-step master algorithm, :mod:`cosim.results` holds and writes results,
:mod:`cosim.metrics` implements the design study's norms, :mod:`cosim.plots` draws,
:mod:`cosim.cli` is the command line.
"""
__version__ = "0.1.0"

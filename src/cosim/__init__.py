"""cosim: co-simulation of controllable dampers imitating passive ones.

Python API (names load lazily, so ``import cosim`` stays fast)::

    import cosim
    r = cosim.run("scenarios/hump_passive.yaml", set={"speed": "30 km/h"}, stop=2.0)
    r.metrics, r.to_pandas(), r.to_xarray(), r.plot()
    cosim.read_results("results/hump_passive")
    cosim.load_scenario("scenarios/hump_passive.yaml")     # or a dict of the YAML schema
    cosim.sweep("sweeps/passive_scale.yaml", serial=True)
    cosim.diagnose("rig.csv", "results/diagnose")             # cosim.workflows.diagnose.diagnose

Layers - the engine: :mod:`cosim.engine.scenario` (YAML -> typed records, validation before
t=0), :mod:`cosim.engine.fmu` (FMU access), :mod:`cosim.engine.units`, :mod:`cosim.engine.master` (the
fixed-step master), :mod:`cosim.engine.results` and :mod:`cosim.engine.output` (results and their
files), :mod:`cosim.engine.ssp`; the workflows: :mod:`cosim.workflows.sweep`, :mod:`cosim.workflows.identify`,
:mod:`cosim.workflows.diagnose`, :mod:`cosim.workflows.report`; around them :mod:`cosim.engine.metrics`,
:mod:`cosim.plots`, :mod:`cosim.api` and :mod:`cosim.cli`.
"""
__version__ = "0.1.0"

#: public name -> module that defines it (imported on first access)
_LAZY = {
    "run": "api", "read_results": "api", "load_scenario": "api", "Result": "api", "Value": "api",
    "sweep": "api", "Scenario": "engine.scenario", "Check": "engine.expectations",
    "SweepResult": "workflows.sweep", "Case": "workflows.sweep",
    "CosimError": "errors", "ScenarioError": "errors", "SimulationError": "errors", "FMUError": "errors",
    "MetricError": "errors", "diagnose": "workflows.diagnose", "DiagnoseResult": "workflows.diagnose",
    "compare": "comparison", "Comparison": "comparison", "DiagnoseError": "workflows.diagnose",
}
__all__ = sorted(_LAZY) + ["__version__"]


def __getattr__(name: str):
    import importlib

    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module 'cosim' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{mod}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))

"""cosim: co-simulation of controllable dampers imitating passive ones.

Python API (names load lazily, so ``import cosim`` stays fast)::

    import cosim
    r = cosim.run("scenarios/hump_passive.yaml", set={"road.speed": "30 km/h"}, stop=2.0)
    r.metrics, r.to_pandas(), r.to_xarray(), r.plot()
    cosim.read_results("results/hump_passive")
    cosim.load_scenario("scenarios/hump_passive.yaml")     # or a dict of the YAML schema
    cosim.sweep("sweeps/passive_scale.yaml", serial=True)
    cosim.diagnose("rig.csv", "results/diagnose")             # cosim.diagnose.diagnose

Layers - the engine: :mod:`cosim.scenario` (YAML -> typed records, validation before
t=0), :mod:`cosim.fmu` (FMU access), :mod:`cosim.units`, :mod:`cosim.master` (the
fixed-step master), :mod:`cosim.results` and :mod:`cosim.output` (results and their
files), :mod:`cosim.ssp`; the workflows: :mod:`cosim.sweep`, :mod:`cosim.identify`,
:mod:`cosim.diagnose`, :mod:`cosim.report`; around them :mod:`cosim.metrics`,
:mod:`cosim.plots`, :mod:`cosim.api` and :mod:`cosim.cli`.
"""
__version__ = "0.1.0"

#: public name -> module that defines it (imported on first access)
_LAZY = {
    "run": "api", "read_results": "api", "load_scenario": "api", "Result": "api", "Value": "api",
    "Scenario": "scenario", "Check": "expectations", "SweepResult": "sweep", "Case": "sweep",
    "CosimError": "errors", "ScenarioError": "errors", "SimulationError": "errors", "FMUError": "errors",
    "MetricError": "errors", "diagnose": "diagnose",
}
__all__ = sorted(_LAZY) + ["sweep", "__version__"]


def __getattr__(name: str):
    import importlib

    if name == "sweep":  # the module cosim.sweep is callable: cosim.sweep(...) runs a sweep
        return importlib.import_module(".sweep", __name__)
    mod = _LAZY.get(name)
    if mod is None:
        raise AttributeError(f"module 'cosim' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{mod}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))

"""Shared base class of our pythonfmu slaves (copied into every FMU's resources).

A slave declares its interface once, as a tuple of :class:`Var` records: name,
causality, unit, description, start value, and (for outputs) the inputs the output
depends on directly. From that one declaration this base class

* registers the pythonfmu variables with explicit getters/setters (so a typo in an
  attribute name fails at instantiation, not silently at run time; PythonFMU binds
  variables to attributes by name string),
* provides fast ``get_real``/``set_real`` for the 1 ms hot loop,
* exposes units, descriptions and dependencies to ``fmus/build.py``, which writes them
  into ``modelDescription.xml`` (pythonfmu cannot write ``unit``, PythonFMU issue #33),
* turns a Python exception in the model into an FMI error with a logged message
  naming the instance, the time and the exception, instead of a crash. No exception
  ever leaves a slave method: when one reaches pythonfmu's C++ layer, that layer
  releases the instance's Python objects, and releases them again in
  ``fmi2FreeInstance`` (a double decref that corrupted the host's heap and crashed it
  later, in garbage collection). Failures in initialisation are logged with status
  error (the master checks the log after every call) and outputs read as NaN.

Array parameters (``size > 1``) are exposed as ``name[1]`` ... ``name[n]`` and stored
as a Python list attribute ``name``.
"""
from __future__ import annotations

import math
import operator
from dataclasses import dataclass

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Initial, Fmi2Status

_CAUS = {
    "input": Fmi2Causality.input,
    "output": Fmi2Causality.output,
    "parameter": Fmi2Causality.parameter,
    "local": Fmi2Causality.local,
}


@dataclass(frozen=True)
class Var:
    """One interface variable (or array of ``size`` variables) of a slave."""

    name: str
    causality: str
    unit: str = "1"
    description: str = ""
    start: object = 0.0
    type: str = "Real"
    size: int = 1
    depends: tuple = ()
    #: physical range (FMI ``min``/``max``, inclusive; ``min_exclusive``: the value must exceed ``min``)
    #: and the allowed values of a String; written into the model description by ``fmus/build.py``
    #: and checked by the scenario validation before t=0
    min: float | None = None
    max: float | None = None
    min_exclusive: bool = False
    choices: tuple = ()
    #: an input that may stay unconnected (it keeps its start value), unless the parameter named in
    #: ``required_when`` (``"mode=skyhook|groundhook"``) has one of the listed values
    optional: bool = False
    required_when: str = ""


class CosimSlave(Fmi2Slave):
    """Base slave: subclasses set ``VARIABLES`` and implement ``setup``/``step``/``outputs``.

    * ``setup(start_time)``: build the plain model from the current parameter values;
    * ``outputs()``: write output attributes from the model state and current inputs;
    * ``step(t, h)``: advance the model by ``h`` and write the outputs.
    """

    VARIABLES: tuple = ()

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self._rget = {}
        self._rset = {}
        self._rname = {}  # vr -> attribute name of a scalar Real variable (fast paths below)
        self._gcache = {}  # tuple of vrs -> operator.attrgetter, or None (general path)
        self._scache = {}  # tuple of vrs -> attribute names for __dict__.update, or None
        self._in_init = False
        self._ready = False
        self._start_time = 0.0
        self._stop_time = None
        for spec in self.VARIABLES:
            self._declare(spec)
        self._load_start_values(kwargs.get("resources"))

    def _load_start_values(self, resources) -> None:
        """Apply ``resources/start_values.json`` (written for calibrated FMUs) over the declared defaults."""
        import json
        import os

        if not resources:
            return
        path = os.path.join(resources, "start_values.json")
        if os.path.isfile(path):
            with open(path) as fh:
                for name, value in json.load(fh).items():
                    if not hasattr(self, name):
                        raise ValueError(f"start_values.json: unknown variable {name!r}")
                    setattr(self, name, list(value) if isinstance(value, list) else value)

    # -- interface declaration -------------------------------------------------
    def _declare(self, spec: Var) -> None:
        caus = _CAUS[spec.causality]
        if spec.causality == "parameter":
            variability = Fmi2Variability.fixed
            initial = None
        elif spec.causality == "input":
            variability = Fmi2Variability.continuous if spec.type == "Real" else Fmi2Variability.discrete
            initial = None
        else:
            variability = Fmi2Variability.continuous if spec.type == "Real" else Fmi2Variability.discrete
            initial = Fmi2Initial.calculated if spec.causality == "output" else None
        cls = {"Real": Real, "Integer": Integer, "String": String}[spec.type]
        if spec.size == 1:
            setattr(self, spec.name, spec.start)
            items = [(spec.name, None)]
        else:
            setattr(self, spec.name, list(spec.start))
            items = [(f"{spec.name}[{i + 1}]", i) for i in range(spec.size)]
        for full, idx in items:
            if idx is None:
                getter = (lambda n=spec.name: getattr(self, n))
                setter = (lambda val, n=spec.name: setattr(self, n, val))
            else:
                getter = (lambda n=spec.name, i=idx: getattr(self, n)[i])
                setter = (lambda val, n=spec.name, i=idx: getattr(self, n).__setitem__(i, val))
            kw = dict(causality=caus, variability=variability, description=spec.description or None,
                      getter=getter, setter=setter)
            if initial is not None:
                kw["initial"] = initial
            var = cls(full, **kw)
            self.register_variable(var, nested=False)
            if spec.type == "Real":
                self._rget[var.value_reference] = getter
                self._rset[var.value_reference] = setter
                if idx is None:
                    self._rname[var.value_reference] = spec.name

    @classmethod
    def interface(cls) -> dict:
        """``{fmi_name: Var}`` for every scalar variable (used by ``fmus/build.py``)."""
        out = {}
        for spec in cls.VARIABLES:
            if spec.size == 1:
                out[spec.name] = spec
            else:
                for i in range(spec.size):
                    out[f"{spec.name}[{i + 1}]"] = spec
        return out

    # -- fast real access --------------------------------------------------------
    # The master asks for the same value references every step: per tuple of vrs,
    # one operator.attrgetter (one C call for all values) or one __dict__.update
    # replaces a Python call per variable. Array elements and class-level
    # attributes (properties) take the general path.
    def _getter_for(self, key):
        names = [self._rname.get(vr) for vr in key]
        if not names or None in names:
            return None
        get = operator.attrgetter(*names)
        return (lambda obj: (get(obj),)) if len(names) == 1 else get

    def _setter_for(self, key):
        names = tuple(self._rname.get(vr) for vr in key)
        if not names or None in names or any(hasattr(type(self), n) for n in names):
            return None
        return names

    def get_real(self, vrs):
        if self._in_init:
            self._init_outputs()
            if not self._ready:
                return [math.nan] * len(vrs)
        key = tuple(vrs)
        try:
            f = self._gcache[key]
        except KeyError:
            f = self._gcache[key] = self._getter_for(key)
        try:
            if f is not None:
                return list(map(float, f(self)))
            g = self._rget
            return [float(g[vr]()) for vr in vrs]
        except Exception as exc:
            self._fail(f"get_real: {type(exc).__name__}: {exc}")
            return [math.nan] * len(vrs)

    def set_real(self, vrs, values):
        key = tuple(vrs)
        try:
            names = self._scache[key]
        except KeyError:
            names = self._scache[key] = self._setter_for(key)
        try:
            if names is not None:
                self.__dict__.update(zip(names, values))
                return
            s = self._rset
            for vr, val in zip(vrs, values):
                s[vr](val)
        except Exception as exc:
            self._fail(f"set_real: {type(exc).__name__}: {exc}")

    # -- FMI life cycle ------------------------------------------------------------
    def setup_experiment(self, start_time, stop_time, tolerance):
        self._start_time = float(start_time)
        self._stop_time = stop_time

    def enter_initialization_mode(self):
        self._in_init = True

    def _init_outputs(self):
        try:
            self.setup(self._start_time)
            self.outputs()
            self._ready = True
        except Exception as exc:  # reported through the FMI logger, status error; never re-raised
            self._ready = False
            self._fail(f"initialisation: {exc}")

    def exit_initialization_mode(self):
        self._in_init = False
        self._init_outputs()

    def do_step(self, current_time, step_size):
        if not self._ready:
            return False
        try:
            self.step(current_time, step_size)
        except Exception as exc:
            self._fail(f"at t={current_time:.6g} s: {type(exc).__name__}: {exc}")
            return False
        return True

    def _fail(self, msg: str) -> None:
        self.log(f"{self.instance_name}: {msg}", Fmi2Status.error)

    # -- to implement ------------------------------------------------------------
    def setup(self, start_time: float) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def outputs(self) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def step(self, t: float, h: float) -> None:  # pragma: no cover - abstract
        raise NotImplementedError


def finite(name: str, value: float) -> float:
    """Return ``value`` or raise naming the variable if it is NaN or infinite."""
    if not math.isfinite(value):
        raise ValueError(f"{name} is not finite ({value})")
    return value

"""Scenario files: parse YAML once into typed records, validate everything before t=0.

A scenario YAML (see ``scenarios/`` for complete examples)::

    name: stochastic_controlled            # optional, default: file stem
    description: ...
    components:                            # instance name -> FMU and parameter values
      road:    {fmu: Road, parameters: {profile: stochastic, speed: 60 km/h, seed: 1}}
      vehicle: {fmu: QuarterTruck, parameters: {speed: 60 km/h}}
    connections:                           # "src.output -> dst.input", or a mapping
      - road.z -> vehicle.z_road           #   {from: a.y, to: b.u, gain: 1.0, offset: 0.0}
    experiment: {start: 0, stop: 60, step: 0.001, algorithm: gauss-seidel}   # or jacobi
                                           # multi-rate: step_multiples: {controller: 10}
    record: {variables: [vehicle.a_d], interval: 0.001}
    metrics:                               # name -> definition (see cosim.metrics.KINDS)
      rms_a_d: {kind: rms, signal: vehicle.a_d}
    expect:                                # metric bounds; makes the file a pytest test
      rms_a_d: {min: 0.3, max: 0.9}

Parameter values may carry units as strings (``"60 km/h"``), converted with pint to
the variable's unit in the FMU's model description; list values set array
parameters ``name[1..n]``. Values are SI otherwise.

:func:`load_scenario` returns a :class:`Scenario` whose fields are typed records
(:class:`Component`, :class:`Connection`, :class:`Experiment`, ...), checked against
the FMUs. Every problem found is collected and raised at once as
:class:`~cosim.errors.ScenarioError`, each located by file:line and
component.variable.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Union

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from .errors import FMUError, Problem, ScenarioError
from .fmu import FMUInfo, VarInfo, locate_fmu, pint_unit, read_fmu, unit_factor, ureg

# --------------------------------------------------------------------------- schema


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class PortMapSpec(_Strict):
    name: str
    unit: str | None = None
    sign: Literal[1, -1] = 1


class ComponentSpec(_Strict):
    fmu: str
    parameters: dict[str, Any] = Field(default_factory=dict)
    ports: dict[str, Union[str, PortMapSpec]] = Field(default_factory=dict)


class ConnectionSpec(_Strict):
    model_config = ConfigDict(extra="forbid", populate_by_name=True)
    src: str = Field(alias="from")
    dst: str = Field(alias="to")
    gain: float = 1.0
    offset: float = 0.0
    convert_units: bool = True


class ExperimentSpec(_Strict):
    start: float = 0.0
    stop: float
    step: float
    algorithm: Literal["gauss-seidel", "jacobi"] = "gauss-seidel"
    order: list[str] | None = None
    step_multiples: dict[str, int] = Field(default_factory=dict)


class RecordSpec(_Strict):
    variables: list[str] = Field(default_factory=list)
    interval: float | None = None


class MetricSpec(_Strict):
    kind: str
    signal: str
    reference: str | None = None
    max_lag: float = 0.02
    lag_step: float | None = None
    t_from: float | None = None
    t_to: float | None = None


class BoundSpec(_Strict):
    min: float | None = None
    max: float | None = None
    reason: str | None = None


class ScenarioSpec(_Strict):
    name: str | None = None
    description: str = ""
    components: dict[str, ComponentSpec]
    connections: list[Union[str, ConnectionSpec]] = Field(default_factory=list)
    experiment: ExperimentSpec
    record: RecordSpec = Field(default_factory=RecordSpec)
    metrics: dict[str, MetricSpec] = Field(default_factory=dict)
    expect: dict[str, BoundSpec] = Field(default_factory=dict)


# --------------------------------------------------------------------------- typed records


@dataclass(frozen=True)
class Port:
    """``component.variable`` with the variable's model-description record.

    For a component with a port map (a supplier FMU in our component's place), ``alias``
    is our quantity's name, and our value is ``scale * raw + shift`` of the FMU's
    variable (unit conversion and sign flip), in unit ``unit``.
    """

    component: str
    var: VarInfo
    alias: str | None = None
    scale: float = 1.0
    shift: float = 0.0
    unit: str | None = None

    @property
    def name(self) -> str:
        return f"{self.component}.{self.alias or self.var.name}"

    @property
    def our_unit(self) -> str | None:
        return self.unit if self.alias else self.var.unit


@dataclass(frozen=True)
class ParamValue:
    """A start value to set before initialisation, already converted to the FMU's unit."""

    var: VarInfo
    value: Any


@dataclass
class Component:
    name: str
    fmu_path: Path
    info: FMUInfo
    params: list[ParamValue] = field(default_factory=list)


@dataclass(frozen=True)
class Connection:
    """``dst = gain * src + offset`` (gain/offset include any unit conversion)."""

    src: Port
    dst: Port
    gain: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True)
class Experiment:
    start: float
    stop: float
    step: float
    n_steps: int
    algorithm: str
    order: tuple[str, ...]
    #: component -> communication step as a multiple of ``step`` (multi-rate; absent = 1)
    step_multiples: dict = field(default_factory=dict)


@dataclass(frozen=True)
class Metric:
    name: str
    kind: str
    signal: str
    reference: str | None
    options: dict


@dataclass(frozen=True)
class Bound:
    min: float | None
    max: float | None
    line: int | None
    reason: str | None = None


@dataclass
class Scenario:
    """A validated scenario, ready for :class:`cosim.master.Master`."""

    name: str
    description: str
    file: Path | None
    components: dict[str, Component]
    connections: list[Connection]
    experiment: Experiment
    record: list[Port]
    record_every: int
    metrics: dict[str, Metric]
    expect: dict[str, Bound]


# --------------------------------------------------------------------------- YAML with lines


class _Lines:
    """Map from a path of keys/indices in the YAML document to its 1-based line."""

    def __init__(self, node):
        self.map: dict[tuple, int] = {}
        if node is not None:
            self._walk(node, ())

    def _walk(self, node, path):
        self.map.setdefault(path, node.start_mark.line + 1)
        if isinstance(node, yaml.MappingNode):
            for k, v in node.value:
                key = k.value
                self.map[path + (key,)] = k.start_mark.line + 1
                self._walk(v, path + (key,))
                self.map[path + (key,)] = k.start_mark.line + 1
        elif isinstance(node, yaml.SequenceNode):
            for i, v in enumerate(node.value):
                self._walk(v, path + (i,))

    def line(self, *path) -> int | None:
        p = tuple(path)
        while p:
            if p in self.map:
                return self.map[p]
            p = p[:-1]
        return self.map.get(())


def _read_yaml(path: Path) -> tuple[Any, _Lines]:
    fname = str(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ScenarioError([Problem(f"cannot read scenario: {exc.strerror}", fname)]) from None
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        msg = f"malformed YAML: {getattr(exc, 'problem', None) or exc}"
        raise ScenarioError([Problem(msg, fname, mark.line + 1 if mark else None)]) from None
    return data, _Lines(node)


# --------------------------------------------------------------------------- loading


_CONN_RE = re.compile(r"^\s*([A-Za-z_][\w]*)\.(\S+)\s*->\s*([A-Za-z_][\w]*)\.(\S+)\s*$")


def load_scenario(path: str | Path, overrides: dict | None = None) -> Scenario:
    """Read, parse and validate a scenario file.

    Parameters
    ----------
    path : str or Path
        The YAML file.
    overrides : dict, optional
        ``{"component.parameter": value}`` applied over the file's parameters, and
        ``{"experiment.stop": value}`` (any experiment field) over the experiment
        (used by sweeps).

    Raises
    ------
    ScenarioError
        With every problem found, each located by file:line and component.variable.
    """
    path = Path(path)
    data, lines = _read_yaml(path)
    return build_scenario(data, lines, path, overrides)


def parse_scenario_text(text: str, name: str = "<string>", base_dir: Path | None = None) -> Scenario:
    """Like :func:`load_scenario` for YAML text (tests, generated scenarios)."""
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        raise ScenarioError([Problem(f"malformed YAML: {getattr(exc, 'problem', None) or exc}", name,
                                     mark.line + 1 if mark else None)]) from None
    fake = Path(base_dir or Path.cwd()) / name
    return build_scenario(data, _Lines(node), fake, None, display=name)


def build_scenario(data: Any, lines: _Lines, path: Path, overrides: dict | None = None,
                   display: str | None = None) -> Scenario:
    """Validate parsed YAML ``data`` into a :class:`Scenario` (see :func:`load_scenario`)."""
    fname = display or str(path)
    problems: list[Problem] = []

    def add(msg, *loc, where=None):
        problems.append(Problem(msg, fname, lines.line(*loc), where))

    if not isinstance(data, dict):
        raise ScenarioError([Problem("a scenario must be a YAML mapping with components, connections and "
                                     "experiment", fname, lines.line())])
    try:
        spec = ScenarioSpec.model_validate(data)
    except ValidationError as exc:
        for err in exc.errors():
            loc = tuple(err["loc"])
            # drop pydantic's union-branch labels from the location
            loc = tuple(x for x in loc if not (isinstance(x, str) and (x in ("str", "ConnectionSpec")
                                                                          or x.startswith("function-"))))
            where = ".".join(str(x) for x in loc) or None
            add(f"{err['msg']}" + (f" (got {err['input']!r})" if err["type"] != "missing" and
                                   not isinstance(err.get("input"), (dict, list)) else ""), *loc, where=where)
        raise ScenarioError(problems) from None

    base = path.parent
    overrides = dict(overrides or {})
    exp_over = {k.split(".", 1)[1]: overrides.pop(k) for k in list(overrides) if k.startswith("experiment.")}
    if exp_over:
        spec = spec.model_copy(update={"experiment": spec.experiment.model_copy(update=exp_over)})
    comps: dict[str, Component] = {}
    for cname, c in spec.components.items():
        if not re.match(r"^[A-Za-z_]\w*$", cname):
            add("component names must be identifiers (letters, digits, _)", "components", cname, where=cname)
            continue
        try:
            fpath = locate_fmu(c.fmu, base)
            info = read_fmu(fpath)
        except FMUError as exc:
            add(str(exc), "components", cname, "fmu", where=cname)
            continue
        comps[cname] = Component(cname, fpath, info)

    # parameters (file values, then overrides)
    param_items = [(cname, pname, value, ("components", cname, "parameters", pname))
                   for cname, c in spec.components.items() for pname, value in c.parameters.items()]
    for key, value in (overrides or {}).items():
        cname, _, pname = key.partition(".")
        param_items.append((cname, pname, value, ()))
    fixed_inputs: set[tuple[str, str]] = set()
    for cname, pname, value, loc in param_items:
        if cname not in comps:
            if cname not in spec.components:
                add(f"unknown component {cname!r}", *loc, where=f"{cname}.{pname}")
            continue
        comp = comps[cname]
        try:
            pvs = _param_values(comp.info, pname, value)
        except ValueError as exc:
            add(str(exc), *loc, where=f"{cname}.{pname}")
            continue
        for pv in pvs:
            comp.params = [p for p in comp.params if p.var.name != pv.var.name] + [pv]
            if pv.var.causality == "input":
                fixed_inputs.add((cname, pv.var.name))

    def port(ref: str, loc, want: str | None) -> Port | None:
        cname, dot, vname = ref.partition(".")
        if not dot or not vname:
            add(f"expected component.variable, got {ref!r}", *loc, where=ref)
            return None
        if cname not in comps:
            if cname not in spec.components:
                add(f"unknown component {cname!r}", *loc, where=ref)
            return None
        pmap = spec.components[cname].ports
        alias = None
        if vname in pmap:
            pm = pmap[vname]
            pm = PortMapSpec(name=pm) if isinstance(pm, str) else pm
            alias, vname = vname, pm.name
        vi = comps[cname].info.variables.get(vname)
        if vi is None:
            near = _close(vname, comps[cname].info.variables)
            add(f"unknown variable {vname!r} of FMU {comps[cname].fmu_path.name}" + (f" (did you mean {near}?)" if near else ""),
                *loc, where=ref)
            return None
        if want == "output" and vi.causality != "output":
            add(f"wrong causality: a connection must start at an output, {ref} is {vi.causality}", *loc, where=ref)
            return None
        if want == "input" and vi.causality != "input":
            add(f"wrong causality: a connection must end at an input, {ref} is {vi.causality}", *loc, where=ref)
            return None
        if alias is None:
            return Port(cname, vi)
        our_unit = pm.unit or vi.unit
        try:
            g, o = unit_factor(vi.unit, our_unit) if vi.type == "Real" else (1.0, 0.0)
        except ValueError as exc:
            add(f"mismatched units in the port map: {cname}.{alias} [{our_unit}] <- {vname} [{vi.unit}]: {exc}", *loc,
                where=ref)
            return None
        return Port(cname, vi, alias, pm.sign * g, pm.sign * o, our_unit)

    conns: list[Connection] = []
    seen_dst: dict[str, int] = {}
    attempted: set[str] = set()  # inputs named by any connection, valid or not (no cascade errors)
    for i, c in enumerate(spec.connections):
        loc = ("connections", i)
        if isinstance(c, str):
            m = _CONN_RE.match(c)
            if not m:
                add(f"connection must read 'component.output -> component.input', got {c!r}", *loc)
                continue
            src_ref, dst_ref, gain, offset, conv = f"{m[1]}.{m[2]}", f"{m[3]}.{m[4]}", 1.0, 0.0, True
        else:
            src_ref, dst_ref, gain, offset, conv = c.src, c.dst, c.gain, c.offset, c.convert_units
        attempted.add(dst_ref.strip())
        s = port(src_ref, loc, "output")
        d = port(dst_ref, loc, "input")
        if s is None or d is None:
            continue
        if s.var.type != d.var.type:
            add(f"wrong type: {s.name} is {s.var.type} but {d.name} is {d.var.type}", *loc, where=d.name)
            continue
        if d.var.type == "Real":
            try:
                ug, uo = unit_factor(s.our_unit, d.our_unit) if conv else (1.0, 0.0)
            except ValueError as exc:
                add(f"mismatched units: {s.name} [{s.our_unit}] -> {d.name} [{d.our_unit}]: {exc}", *loc, where=d.name)
                continue
            # raw_src -> ours_src -> (unit, user gain/offset) -> ours_dst -> raw_dst
            a = gain * ug * s.scale
            b = gain * (ug * s.shift + uo) + offset
            gain, offset = a / d.scale, (b - d.shift) / d.scale
        elif (gain, offset) != (1.0, 0.0):
            add(f"gain/offset need Real variables, {d.name} is {d.var.type}", *loc, where=d.name)
            continue
        if (d.component, d.var.name) in fixed_inputs:
            add(f"input {d.name} is both connected and given a fixed value in parameters", *loc, where=d.name)
            continue
        seen_dst[d.name] = i
        conns.append(Connection(s, d, gain, offset))

    for cname, comp in comps.items():
        for vname, vi in comp.info.variables.items():
            aliases = {(pm if isinstance(pm, str) else pm.name): a for a, pm in spec.components[cname].ports.items()}
            if (vi.causality == "input" and f"{cname}.{vname}" not in attempted
                    and f"{cname}.{aliases.get(vname, vname)}" not in attempted and (cname, vname) not in fixed_inputs):
                add(f"unconnected input {cname}.{vname}: connect it or give it a value under parameters",
                    "components", cname, where=f"{cname}.{vname}")

    # experiment
    e = spec.experiment
    n_steps = 0
    if not (math.isfinite(e.step) and e.step > 0):
        add(f"step must be > 0 s, got {e.step}", "experiment", "step", where="experiment.step")
    elif not e.stop > e.start:
        add(f"stop must be > start, got start={e.start}, stop={e.stop}", "experiment", "stop", where="experiment.stop")
    else:
        ratio = (e.stop - e.start) / e.step
        n_steps = int(round(ratio))
        if not math.isclose(ratio, n_steps, rel_tol=1e-9, abs_tol=1e-9) or n_steps < 1:
            add(f"step {e.step} s does not divide the interval [{e.start}, {e.stop}] s into whole steps "
                f"({ratio:.6g} steps)", "experiment", "step", where="experiment.step")
    order = tuple(comps)
    if e.order is not None:
        missing = [c for c in comps if c not in e.order]
        unknown = [c for c in e.order if c not in spec.components]
        if missing or unknown or len(set(e.order)) != len(e.order):
            add(f"order must list every component once; missing {missing}, unknown {unknown}",
                "experiment", "order", where="experiment.order")
        else:
            order = tuple(e.order)
    multiples: dict[str, int] = {}
    for cname, m in e.step_multiples.items():
        if cname not in spec.components:
            add(f"step_multiples: unknown component {cname!r}", "experiment", "step_multiples", cname,
                where="experiment.step_multiples")
        elif not (isinstance(m, int) and m >= 1):
            add(f"step_multiples.{cname} must be a whole number >= 1, got {m!r}", "experiment", "step_multiples",
                cname, where=f"experiment.step_multiples.{cname}")
        elif n_steps and n_steps % m:
            add(f"step_multiples.{cname} = {m}: the {n_steps} base steps are not a whole number of its "
                f"{m * e.step:g} s steps", "experiment", "step_multiples", cname,
                where=f"experiment.step_multiples.{cname}")
        elif m > 1:
            multiples[cname] = m

    # record
    rec: list[Port] = []
    record_every = 1
    rec_refs = spec.record.variables or [c.src.name for c in conns]
    for i, ref in enumerate(rec_refs):
        p = port(ref, ("record", "variables", i) if spec.record.variables else ("record",), None)
        if p is None:
            continue
        if p.var.type != "Real":
            add(f"only Real variables can be recorded, {p.name} is {p.var.type}", "record", "variables", i, where=p.name)
            continue
        if p.var.causality in ("parameter", "calculatedParameter"):
            add(f"{p.name} is a parameter; record outputs or locals", "record", "variables", i, where=p.name)
            continue
        if p.name not in [r.name for r in rec]:
            rec.append(p)
    if spec.record.interval is not None and n_steps:
        r = spec.record.interval / e.step
        record_every = int(round(r))
        if record_every < 1 or not math.isclose(r, record_every, rel_tol=1e-9):
            add(f"record interval {spec.record.interval} s must be a whole multiple of the step {e.step} s",
                "record", "interval", where="record.interval")
            record_every = 1

    # metrics and expectations
    from .metrics import KINDS

    rec_names = {r.name for r in rec}
    metrics: dict[str, Metric] = {}
    for mname, m in spec.metrics.items():
        loc = ("metrics", mname)
        if m.kind not in KINDS:
            add(f"unknown metric kind {m.kind!r}; known: {', '.join(sorted(KINDS))}", *loc, "kind", where=f"metrics.{mname}")
            continue
        ok = True
        for role, ref in (("signal", m.signal), ("reference", m.reference)):
            if ref is None:
                if role == "reference" and KINDS[m.kind].needs_reference:
                    add(f"metric kind {m.kind} needs a reference signal", *loc, where=f"metrics.{mname}")
                    ok = False
                continue
            if ref not in rec_names:
                add(f"metric {role} {ref} is not recorded (add it to record.variables)", *loc, role,
                    where=f"metrics.{mname}")
                ok = False
        dt_rec = e.step * record_every
        if ok and m.lag_step is not None and n_steps:
            r = m.lag_step / dt_rec
            if round(r) < 1 or not math.isclose(r, round(r), rel_tol=1e-9):
                add(f"lag_step {m.lag_step} s must be a whole multiple of the record interval {dt_rec} s", *loc,
                    "lag_step", where=f"metrics.{mname}")
                ok = False
        if ok and KINDS[m.kind].needs_reference and m.kind.endswith("_comp") and n_steps and \
                m.max_lag >= (e.stop - e.start):
            add(f"max_lag {m.max_lag} s must be shorter than the run ({e.stop - e.start} s)", *loc, "max_lag",
                where=f"metrics.{mname}")
            ok = False
        if ok:
            opts = {"max_lag": m.max_lag, "lag_step": m.lag_step or (e.step * record_every), "t_from": m.t_from,
                    "t_to": m.t_to}
            metrics[mname] = Metric(mname, m.kind, m.signal, m.reference, opts)
    expect: dict[str, Bound] = {}
    for mname, b in spec.expect.items():
        if mname not in spec.metrics:
            add(f"expectation on undefined metric {mname!r}", "expect", mname, where=f"expect.{mname}")
            continue
        if b.min is None and b.max is None:
            add("an expectation needs min and/or max", "expect", mname, where=f"expect.{mname}")
            continue
        if b.min is not None and b.max is not None and b.min > b.max:
            add(f"min {b.min} > max {b.max}", "expect", mname, where=f"expect.{mname}")
            continue
        expect[mname] = Bound(b.min, b.max, lines.line("expect", mname), b.reason)

    # algebraic loops: cycles through direct feedthrough that no ordering can break
    cyc = _algebraic_loop(comps, conns)
    if cyc:
        add("cycle that Gauss-Seidel cannot order (algebraic loop through direct feedthrough): " + " -> ".join(cyc),
            "connections", where=cyc[0])

    if problems:
        raise ScenarioError(problems)
    if e.order is None:
        order = gauss_seidel_order(comps, conns)
    return Scenario(spec.name or path.stem, spec.description, path if display is None else None, comps, conns,
                    Experiment(e.start, e.stop, e.step, n_steps, e.algorithm, order, multiples), rec, record_every, metrics, expect)


def _close(name: str, names) -> str | None:
    import difflib

    m = difflib.get_close_matches(name, list(names), n=1)
    return m[0] if m else None


def _param_values(info: FMUInfo, pname: str, value: Any) -> list[ParamValue]:
    """Convert one YAML parameter entry to typed start values (raises ValueError)."""
    if isinstance(value, list):
        if pname in info.variables:
            vi = info.variables[pname]
            raise ValueError(f"{pname} is {vi.type} [{vi.unit or '1'}], got a list of {len(value)} values")
        names = [f"{pname}[{i + 1}]" for i in range(len(value))]
        if names and names[0] not in info.variables:
            raise ValueError(f"unknown array parameter {pname!r}")
        size = sum(1 for n in info.variables if n.startswith(pname + "[") and n.endswith("]"))
        if size != len(value):
            raise ValueError(f"array parameter {pname} has {size} elements in the FMU, got {len(value)} values")
        return [pv for n, v in zip(names, value) for pv in _param_values(info, n, v)]
    vi = info.variables.get(pname)
    if vi is None:
        near = _close(pname, info.variables)
        raise ValueError(f"unknown variable {pname!r} of FMU {info.path.name}" + (f" (did you mean {near}?)" if near else ""))
    if vi.causality not in ("parameter", "input"):
        raise ValueError(f"{pname} is an {vi.causality}, only parameters and inputs can be given values")
    if vi.variability == "constant":
        raise ValueError(f"{pname} is a constant")
    t = vi.type
    if t == "Real":
        if isinstance(value, bool):
            raise ValueError(f"{pname} is Real, got boolean {value}")
        if isinstance(value, (int, float)):
            return [ParamValue(vi, float(value))]
        if isinstance(value, str):
            try:
                q = ureg().Quantity(value)
            except Exception:
                raise ValueError(f"{pname} is Real [{vi.unit or '1'}], cannot read {value!r} as a number with unit") from None
            try:
                mag = q.to(pint_unit(vi.unit)).magnitude if not isinstance(q, (int, float)) else float(q)
            except Exception:
                raise ValueError(f"mismatched units: {pname} is in {vi.unit or '1'}, got {value!r}") from None
            return [ParamValue(vi, float(mag))]
        raise ValueError(f"{pname} is Real, got {type(value).__name__} {value!r}")
    if t in ("Integer", "Enumeration"):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{pname} is Integer, got {value!r}")
        return [ParamValue(vi, int(value))]
    if t == "Boolean":
        if not isinstance(value, bool):
            raise ValueError(f"{pname} is Boolean, got {value!r}")
        return [ParamValue(vi, value)]
    if t == "String":
        if not isinstance(value, str):
            raise ValueError(f"{pname} is String, got {type(value).__name__} {value!r}")
        return [ParamValue(vi, str(value))]
    raise ValueError(f"{pname}: unsupported type {t}")


def _feedthrough_graph(comps: dict[str, Component], conns: list[Connection]) -> dict[str, list[str]]:
    """Port graph: output -> connected inputs, input -> outputs of its FMU that depend on it."""
    g: dict[str, list[str]] = {}
    for c in conns:
        g.setdefault(c.src.name, []).append(c.dst.name)
    for cname, comp in comps.items():
        for out, deps in comp.info.depends.items():
            ins = deps if deps is not None else [n for n, v in comp.info.variables.items() if v.causality == "input"]
            for i in ins:
                g.setdefault(f"{cname}.{i}", []).append(f"{cname}.{out}")
    return g


def _algebraic_loop(comps, conns) -> list[str] | None:
    g = _feedthrough_graph(comps, conns)
    color: dict[str, int] = {}
    stack: list[str] = []

    def dfs(n):
        color[n] = 1
        stack.append(n)
        for m in g.get(n, []):
            if color.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if color.get(m) is None:
                r = dfs(m)
                if r:
                    return r
        stack.pop()
        color[n] = 2
        return None

    for n in list(g):
        if color.get(n) is None:
            r = dfs(n)
            if r:
                return r
    return None


def gauss_seidel_order(comps: dict[str, Component], conns: list[Connection]) -> tuple[str, ...]:
    """Order in which Gauss-Seidel steps the components.

    Edges run from the FMU that produces a connected output to the one that consumes
    it. An edge whose output has no direct feedthrough (a state output, declared with
    no dependencies) is *strong*: its consumer should step after its producer to see
    the new value. Kahn's algorithm takes components with no incoming edges from
    unordered components; when every remaining component sits on a cycle, it takes the
    one with the fewest incoming strong edges (then fewest edges, then declaration
    order), i.e. it breaks cycles at feedthrough outputs, which are recomputed from
    the held inputs every step anyway.
    """
    names = list(comps)
    inc: dict[str, list[tuple[str, bool]]] = {n: [] for n in names}
    for c in conns:
        if c.src.component != c.dst.component:
            deps = comps[c.src.component].info.depends.get(c.src.var.name)
            inc[c.dst.component].append((c.src.component, deps == ()))
    return tuple(_kahn(names, inc))


def _kahn(names, inc):
    done: list[str] = []
    left = list(names)
    while left:
        ready = [n for n in left if all(src in done or src == n for src, _ in inc[n])]
        if ready:
            pick = ready[0]
        else:
            def key(n):
                pend = [(s, st) for s, st in inc[n] if s not in done and s != n]
                return (sum(1 for _, st in pend if st), len(pend), left.index(n))

            pick = min(left, key=key)
        done.append(pick)
        left.remove(pick)
    return done

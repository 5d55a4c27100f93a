"""SSP 1.0 archives: export a scenario (``cosim export-ssp``) and import any SSP (``cosim run system.ssp``).

Export writes ``SystemStructure.ssd`` (components with their connectors and units,
connections, with ``ssc:LinearTransformation`` where a connection has a gain/offset or
converts units, the default experiment), one ``.ssv`` parameter set per component
(parameter and fixed-input values, bound by ``ssd:ParameterBinding``) and the FMUs
under ``resources/``. A connection's transformation includes any unit conversion; on
import, a connection with a ``LinearTransformation`` is taken as complete, one without
gets the unit conversion implied by its connectors' units. Import reads the same elements, including parameter sets given
inline (``ssd:ParameterValues``) and linear transformations, turns them into a
scenario and validates it like a YAML scenario. SSP has no standard step size: import
takes it from the caller, else from the first FMU's ``DefaultExperiment``.

Export also writes ``ssc:Units`` (every unit a connector or parameter references, with
its SI base-unit exponents) and keeps what SSP has no element for in an annotation of
type ``org.cosim.scenario`` on the default experiment: the step, the algorithm and the
recorded variables with their interval. Other tools ignore it; our import reads it.

Import is tolerant of vendor extensions: prefixes that an archive uses without
declaring them (e.g. ``osp:`` in the Open Simulation Platform's files, which libcosim
accepts) are bound to a placeholder namespace before parsing. ``source`` paths must
stay inside the archive. The extracted files live in a temporary folder that
:func:`open_ssp` (a context manager) removes after use, together with the FMUs'
extraction folders; :func:`import_ssp` leaves removal to the end of the process.

A damaged archive is reported as a :class:`~cosim.errors.ScenarioError` listing all its
problems at once (a missing FMU or ``.ssv``, a bad parameter value or transformation, a
source outside the archive); a file that is not a zip, a damaged member, a malformed or
missing ``SystemStructure.ssd`` or one without ``<ssd:System>`` stop the import at once.
"""
from __future__ import annotations

import contextlib
import re
import shutil
import tempfile
import zipfile
import zlib
from pathlib import Path
from xml.etree import ElementTree as ET

from ..errors import Problem, ScenarioError

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
}
for _p, _u in NS.items():
    ET.register_namespace(_p, _u)
#: annotation type of our own experiment settings (step, algorithm, recording)
COSIM_ANNOTATION = "org.cosim.scenario"
COSIM_NS = "urn:cosim:ssp-annotation:1"
ET.register_namespace("cosim", COSIM_NS)


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def export_ssp(scenario, out: Path) -> Path:
    """Write ``scenario`` (a :class:`~cosim.engine.scenario.Scenario`) as an SSP archive at ``out``."""
    out = Path(out)
    e = scenario.experiment
    if getattr(e, "step_multiples", None):
        from ..errors import FMUError

        raise FMUError(f"{scenario.name}: experiment.step_multiples {dict(e.step_multiples)}: SSP 1.0 has no "
                       "per-component communication step; export it single-rate (cosim export-ssp ... --set "
                       "'experiment.step_multiples={}', or set= in Python) or run the multi-rate one with cosim run")
    root = ET.Element(_q("ssd", "SystemStructureDescription"), version="1.0", name=scenario.name)
    system = ET.SubElement(root, _q("ssd", "System"), name=scenario.name)
    elements = ET.SubElement(system, _q("ssd", "Elements"))
    files: dict[str, bytes] = {}
    used = {}
    for name, comp in scenario.components.items():
        src = f"resources/{comp.fmu_path.name}"
        files[src] = comp.fmu_path.read_bytes()
        c = ET.SubElement(elements, _q("ssd", "Component"), name=name, type="application/x-fmu-sharedlibrary",
                          source=src)
        conns = ET.SubElement(c, _q("ssd", "Connectors"))
        for v in comp.info.variables.values():
            if v.causality in ("input", "output"):
                k = ET.SubElement(conns, _q("ssd", "Connector"), name=v.name, kind=v.causality)
                t = ET.SubElement(k, _q("ssc", {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean"}.get(v.type, "String")))
                if v.type == "Real" and v.unit:
                    t.set("unit", v.unit)
                    used[v.unit] = True
        if comp.params:
            ssv = ET.Element(_q("ssv", "ParameterSet"), version="1.0", name=name)
            ps = ET.SubElement(ssv, _q("ssv", "Parameters"))
            for pv in comp.params:
                p = ET.SubElement(ps, _q("ssv", "Parameter"), name=pv.var.name)
                tag = {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean"}.get(pv.var.type, "String")
                val = str(pv.value).lower() if tag == "Boolean" else (repr(pv.value) if tag == "Real" else str(pv.value))
                attrs = {"value": val}
                if tag == "Real" and pv.var.unit:
                    attrs["unit"] = pv.var.unit
                ET.SubElement(p, _q("ssv", tag), **attrs)
            ssv_name = f"resources/{name}.ssv"
            files[ssv_name] = ET.tostring(ssv, encoding="UTF-8", xml_declaration=True)
            pb = ET.SubElement(c, _q("ssd", "ParameterBindings"))
            ET.SubElement(pb, _q("ssd", "ParameterBinding"), source=ssv_name)
    cons = ET.SubElement(system, _q("ssd", "Connections"))
    for c in scenario.connections:
        el = ET.SubElement(cons, _q("ssd", "Connection"), startElement=c.src.component, startConnector=c.src.var.name,
                           endElement=c.dst.component, endConnector=c.dst.var.name)
        if (c.gain, c.offset) != (1.0, 0.0):
            ET.SubElement(el, _q("ssc", "LinearTransformation"), factor=repr(c.gain), offset=repr(c.offset))
    for comp in scenario.components.values():  # units of parameter values too
        for pv in comp.params:
            if pv.var.type == "Real" and pv.var.unit:
                used[pv.var.unit] = True
    de = ET.SubElement(root, _q("ssd", "DefaultExperiment"), startTime=repr(e.start), stopTime=repr(e.stop))
    ann = ET.SubElement(ET.SubElement(de, _q("ssd", "Annotations")), _q("ssc", "Annotation"), type=COSIM_ANNOTATION)
    exp = ET.SubElement(ann, f"{{{COSIM_NS}}}Experiment", step=repr(e.step), algorithm=e.algorithm)
    rec = ET.SubElement(exp, f"{{{COSIM_NS}}}Record", interval=repr(e.step * scenario.record_every))
    for p in scenario.record:
        ET.SubElement(rec, f"{{{COSIM_NS}}}Variable", name=f"{p.component}.{p.var.name}")
    units = _units_element(used)
    if units is not None:  # ssd:Units follows ssd:System and precedes ssd:DefaultExperiment
        root.insert(list(root).index(de), units)
    files["SystemStructure.ssd"] = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        for k, v in files.items():
            z.writestr(k, v)
    return out


_SI_BASE = ("kg", "m", "s", "A", "K", "mol", "cd")


def _units_element(used: dict):
    """``ssd:Units`` with one ``ssc:Unit`` per name in ``used`` (SI exponents and factor/offset via pint)."""
    from .fmu import pint_unit, ureg

    if not used:
        return None
    el = ET.Element(_q("ssd", "Units"))
    u = ureg()
    for name in used:
        try:
            q = u.Quantity(1.0, pint_unit(name)).to_base_units()
            q0 = u.Quantity(0.0, pint_unit(name)).to_base_units()
        except Exception:  # a unit pint does not know: defined by its name only
            ET.SubElement(el, _q("ssc", "Unit"), name=name)
            continue
        dims = {str(k): v for k, v in q.unit_items()}
        attrs = {}
        for base, key in (("kilogram", "kg"), ("meter", "m"), ("second", "s"), ("ampere", "A"), ("kelvin", "K"),
                          ("mole", "mol"), ("candela", "cd")):
            if dims.get(base):
                attrs[key] = str(int(dims[base]) if float(dims[base]).is_integer() else dims[base])
        factor, offset = float(q.magnitude - q0.magnitude), float(q0.magnitude)
        if factor != 1.0:
            attrs["factor"] = repr(factor)
        if offset != 0.0:
            attrs["offset"] = repr(offset)
        ET.SubElement(ET.SubElement(el, _q("ssc", "Unit"), name=name), _q("ssc", "BaseUnit"), **attrs)
    return el


_PREFIX_RE = re.compile(r"</?([A-Za-z_][\w.-]*):[A-Za-z_]|\s([A-Za-z_][\w.-]*):[A-Za-z_][\w.-]*\s*=")


def _parse_xml(path: Path, fname: str, what: str) -> ET.Element:
    """Parse an SSP XML file; prefixes used without a declaration are bound to a placeholder namespace."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ScenarioError([Problem(f"{what}: cannot read: {exc.strerror}", fname)]) from None
    try:
        return ET.fromstring(data)
    except ET.ParseError as exc:
        first = exc
    if "unbound prefix" in str(first):  # vendor extensions such as OSP's osp: (libcosim reads such files)
        try:
            text = data.decode("utf-8")
        except UnicodeDecodeError:
            text = None
        if text is not None:
            declared = set(re.findall(r"xmlns:([A-Za-z_][\w.-]*)\s*=", text)) | {"xml", "xmlns"}
            used = {a or b for a, b in _PREFIX_RE.findall(text)} - declared
            m = re.search(r"<(?![?!])[^\s>/]+", text)
            if used and m:
                decl = "".join(f' xmlns:{p}="urn:cosim:undeclared:{p}"' for p in sorted(used))
                text = text[:m.end()] + decl + text[m.end():]
                text = re.sub(r"^<\?xml[^>]*\?>", "", text.lstrip("\ufeff"))  # now a str: no encoding declaration
                try:
                    return ET.fromstring(text)
                except ET.ParseError as exc:
                    first = exc
    raise ScenarioError([Problem(f"{what}: malformed XML: {first}", fname,
                                 first.position[0] if getattr(first, "position", None) else None)])


def _inside(tmp: Path, src: str, fname: str, where: str) -> Path:
    """``src`` resolved inside the extracted archive ``tmp``; a path leaving it is an error."""
    if src is None or not src.strip():
        raise ScenarioError([Problem("missing source attribute", fname, None, where)])
    rel = src[len("file:"):] if src.startswith("file:") else src
    p = (tmp / rel).resolve()
    if Path(rel).is_absolute() or not p.is_relative_to(tmp.resolve()):
        raise ScenarioError([Problem(f"source {src!r} points outside the SSP archive; only files inside it are "
                                     "used", fname, None, where)])
    return p


def _value(el):
    for tag, conv in (("Real", float), ("Integer", int), ("Boolean", lambda s: s.strip().lower() in ("true", "1")),
                      ("String", str), ("Enumeration", str)):
        t = el.find(f"ssv:{tag}", NS)
        if t is not None:
            if t.get("value") is None:
                raise ValueError(f"<ssv:{tag}> without a value attribute")
            try:
                return conv(t.get("value"))
            except ValueError:
                raise ValueError(f"{t.get('value')!r} is not a valid {tag}") from None
    raise ValueError("parameter without a value element")


def import_ssp(path: Path, step: float | None = None, stop: float | None = None, algorithm: str | None = None,
               tmp_dir: Path | None = None):
    """Read an SSP archive into a validated :class:`~cosim.engine.scenario.Scenario`.

    Parameters
    ----------
    path : Path
        The ``.ssp`` archive.
    step, stop : float, optional
        Communication step and stop time [s]; override the archive's (our annotation, the
        ``DefaultExperiment``, the first FMU's default step).
    algorithm : {"gauss-seidel", "jacobi"}, optional
        Overrides the archive's (our annotation; else Gauss-Seidel).
    tmp_dir : Path, optional
        Where to extract (must be empty or absent); default a new temporary folder,
        removed at process exit. :func:`open_ssp` removes it right after use.
    """
    path = Path(path)
    fname = str(path)
    if not path.is_file():
        raise ScenarioError([Problem("no such file" if not path.exists() else "not a file", fname)])
    try:
        z = zipfile.ZipFile(path)
    except (OSError, zipfile.BadZipFile) as exc:
        raise ScenarioError([Problem(f"not an SSP archive: {exc}", fname)]) from None
    if tmp_dir is None:
        from .fmu import remove_at_exit

        tmp = Path(tempfile.mkdtemp(prefix="cosim_ssp_"))
        remove_at_exit(tmp)
    else:
        tmp = Path(tmp_dir)
        tmp.mkdir(parents=True, exist_ok=True)
    with z:
        try:
            for info in z.infolist():  # zip entries leaving the folder are skipped (zipfile does so too)
                dest = (tmp / info.filename).resolve()
                if dest.is_relative_to(tmp.resolve()):
                    z.extract(info, tmp)
        except (OSError, zipfile.BadZipFile, EOFError, zlib.error) as exc:  # a damaged member
            raise ScenarioError([Problem(f"damaged SSP archive: {exc}", fname)]) from None
    return _scenario_from(tmp, path, fname, step, stop, algorithm)


@contextlib.contextmanager
def open_ssp(path: Path, step: float | None = None, stop: float | None = None, algorithm: str | None = None):
    """``with open_ssp(p) as scenario: simulate(scenario)``: the extracted archive and the extraction
    folders of its FMUs are removed on leaving the block (also after an error)."""
    from .fmu import forget_extracted

    tmp = Path(tempfile.mkdtemp(prefix="cosim_ssp_"))
    try:
        yield import_ssp(path, step, stop, algorithm, tmp_dir=tmp)
    finally:
        forget_extracted(tmp)
        shutil.rmtree(tmp, ignore_errors=True)


class _SspReader:
    """Reads the parts of one extracted archive ``tmp`` (shown as ``fname``), collecting every problem found in
    ``problems``, in the order found, to be reported at once."""

    def __init__(self, tmp: Path, fname: str):
        self.tmp = tmp
        self.fname = fname
        self.problems: list[Problem] = []

    def bad(self, msg, where=None):
        self.problems.append(Problem(msg, self.fname, None, where))

    def number(self, text, what, where, default=None):
        if text is None or not text.strip():  # an empty attribute counts as absent
            return default
        try:
            return float(text)
        except ValueError:
            self.bad(f"{what} is not a number: {text!r}", where)
            return default

    def inside(self, src, where):
        try:
            return _inside(self.tmp, src, self.fname, where)
        except ScenarioError as exc:
            self.problems.extend(exc.problems)
            return None


def _scenario_from(tmp: Path, path: Path, fname: str, step, stop, algorithm):
    from .scenario import _Lines, build_scenario

    step_given = step is not None
    ssd = tmp / "SystemStructure.ssd"
    if not ssd.is_file():
        raise ScenarioError([Problem("SystemStructure.ssd missing from the archive", fname)])
    root = _parse_xml(ssd, fname, "SystemStructure.ssd")
    system = root.find("ssd:System", NS)
    if system is None:
        raise ScenarioError([Problem("SystemStructure.ssd has no <ssd:System> element", fname)])
    rd = _SspReader(tmp, fname)  # every problem of the archive, reported at once
    comps = _components(rd, system)
    conns = _connections(rd, system)
    de = root.find("ssd:DefaultExperiment", NS)
    ours = de.find(f"ssd:Annotations/ssc:Annotation[@type='{COSIM_ANNOTATION}']/{{{COSIM_NS}}}Experiment", NS) \
        if de is not None else None
    start, stop_, step = _experiment_times(rd, root, de, ours, step, stop)
    rec = ours.find(f"{{{COSIM_NS}}}Record", NS) if ours is not None else None
    interval = rd.number(rec.get("interval"), f"{COSIM_ANNOTATION} annotation record interval", "record.interval") \
        if rec is not None and not step_given else None
    if rd.problems:
        raise ScenarioError(rd.problems)
    if step is None and comps:
        step = _first_fmu_step(comps, fname)
    if step is None or stop_ is None:
        raise ScenarioError([Problem("SSP gives no step size or stop time: pass --step/--stop", fname)])
    experiment = {"start": start, "stop": stop_, "step": step}
    algo = algorithm or (ours.get("algorithm") if ours is not None else None)
    if algo:
        experiment["algorithm"] = algo
    data = {"name": root.get("name") or path.stem, "components": comps, "connections": conns,
            "experiment": experiment}
    if rec is not None:
        data["record"] = {"variables": [v.get("name") for v in rec.findall(f"{{{COSIM_NS}}}Variable")]}
        if interval is not None:
            data["record"]["interval"] = interval
    return build_scenario(data, _Lines(None), path, display=fname)


def _components(rd: _SspReader, system: ET.Element) -> dict:
    """The scenario's components (``{name: {"fmu", "parameters"}}``) from the ``<ssd:Component>`` elements."""
    comps = {}
    for c in system.findall("ssd:Elements/ssd:Component", NS):
        name, src = c.get("name"), c.get("source")
        fmu = rd.inside(src, name)
        if fmu is not None and not fmu.is_file():
            rd.bad(f"component FMU {src!r} is missing from the archive", name)
        params = {}
        for pb in c.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
            ps = _parameter_set(rd, pb, name)
            if ps is None:
                continue
            prefix = pb.get("prefix", "")
            for p in ps.findall("ssv:Parameters/ssv:Parameter", NS):
                pname = p.get("name")
                if prefix and pname.startswith(prefix):
                    pname = pname[len(prefix):]
                try:
                    params[pname] = _value(p)
                except (TypeError, ValueError) as exc:
                    rd.bad(f"bad value: {exc}", f"{name}.{pname}")
        comps[name] = {"fmu": str(fmu) if fmu is not None else "", "parameters": params}
    return comps


def _parameter_set(rd: _SspReader, pb: ET.Element, name: str) -> ET.Element | None:
    """The ``<ssv:ParameterSet>`` of one parameter binding of component ``name``: its ``.ssv`` file or the
    inline ``ParameterValues``; None (the problem recorded) if there is none."""
    if pb.get("source"):
        psrc = pb.get("source")
        ssv = rd.inside(psrc, name)
        if ssv is None:
            return None
        if not ssv.is_file():
            rd.bad(f"parameter set {psrc!r} is missing from the archive", name)
            return None
        try:
            return _parse_xml(ssv, rd.fname, f"parameter set {psrc!r}")
        except ScenarioError as exc:
            rd.problems.extend(Problem(p.message, p.file, p.line, p.where or name) for p in exc.problems)
            return None
    ps = pb.find("ssd:ParameterValues/ssv:ParameterSet", NS)
    if ps is None:
        rd.bad("parameter binding with neither a source nor inline ParameterValues", name)
    return ps


def _connections(rd: _SspReader, system: ET.Element) -> list[dict]:
    """The scenario's connections from the ``<ssd:Connection>`` elements; a ``LinearTransformation`` gives the
    gain and offset and is the whole unit conversion."""
    conns = []
    for c in system.findall("ssd:Connections/ssd:Connection", NS):
        item = {"from": f"{c.get('startElement')}.{c.get('startConnector')}",
                "to": f"{c.get('endElement')}.{c.get('endConnector')}"}
        lt = c.find("ssc:LinearTransformation", NS)
        if lt is not None:
            item["gain"] = rd.number(lt.get("factor"), "LinearTransformation factor", item["to"], 1.0)
            item["offset"] = rd.number(lt.get("offset"), "LinearTransformation offset", item["to"], 0.0)
            item["convert_units"] = False  # the transformation is the whole conversion
        conns.append(item)
    return conns


def _experiment_times(rd: _SspReader, root: ET.Element, de: ET.Element | None, ours: ET.Element | None, step,
                      stop) -> tuple:
    """``(start, stop, step)`` [s] from the caller's ``step``/``stop``, else the ``DefaultExperiment`` ``de``,
    our annotation ``ours`` and OSP's ``FixedStepAlgorithm``; ``stop`` and ``step`` may still be None."""
    start = rd.number(de.get("startTime"), "DefaultExperiment startTime", "experiment.start", 0.0) \
        if de is not None else 0.0
    stop_ = stop if stop is not None else (rd.number(de.get("stopTime"), "DefaultExperiment stopTime",
                                                     "experiment.stop") if de is not None else None)
    if step is None and ours is not None and ours.get("step"):
        step = rd.number(ours.get("step"), f"{COSIM_ANNOTATION} annotation step", "experiment.step")
    if step is None:  # OSP/libcosim's annotation of the default experiment
        fixed = next((el for el in root.iter() if str(el.tag).endswith("}FixedStepAlgorithm")), None)
        if fixed is not None and fixed.get("baseStepSize"):
            step = rd.number(fixed.get("baseStepSize"), "FixedStepAlgorithm baseStepSize", "experiment.step")
    return start, stop_, step


def _first_fmu_step(comps: dict, fname: str) -> float | None:
    """The default step size [s] of the first component's FMU, or None if it gives none."""
    from fmpy import read_model_description

    try:
        first = read_model_description(next(iter(comps.values()))["fmu"], validate=False)
    except Exception as exc:  # fmpy raises plain exceptions for unreadable FMUs
        raise ScenarioError([Problem(f"cannot read the first FMU for its step size: {exc}", fname,
                                     None, next(iter(comps)))]) from None
    if first.defaultExperiment is not None and first.defaultExperiment.stepSize:
        return float(first.defaultExperiment.stepSize)
    return None

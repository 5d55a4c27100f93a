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
"""
from __future__ import annotations

import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

from .errors import Problem, ScenarioError

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
}
for _p, _u in NS.items():
    ET.register_namespace(_p, _u)


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def export_ssp(scenario, out: Path) -> Path:
    """Write ``scenario`` (a :class:`~cosim.scenario.Scenario`) as an SSP archive at ``out``."""
    out = Path(out)
    e = scenario.experiment
    if getattr(e, "step_multiples", None):
        from .errors import FMUError

        raise FMUError(f"{scenario.name}: experiment.step_multiples {dict(e.step_multiples)}: SSP 1.0 has no "
                       "per-component communication step; export a single-rate scenario (override "
                       "experiment.step_multiples to {}) or run the multi-rate one with cosim run")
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
    ET.SubElement(root, _q("ssd", "DefaultExperiment"), startTime=repr(e.start), stopTime=repr(e.stop))
    files["SystemStructure.ssd"] = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        for k, v in files.items():
            z.writestr(k, v)
    return out


def _value(el):
    for tag, conv in (("Real", float), ("Integer", int), ("Boolean", lambda s: s.strip().lower() in ("true", "1")),
                      ("String", str), ("Enumeration", str)):
        t = el.find(f"ssv:{tag}", NS)
        if t is not None:
            return conv(t.get("value"))
    raise ValueError("parameter without a value element")


def import_ssp(path: Path, step: float | None = None, stop: float | None = None):
    """Read an SSP archive into a validated :class:`~cosim.scenario.Scenario`."""
    from fmpy import read_model_description

    from .scenario import _Lines, build_scenario

    path = Path(path)
    fname = str(path)
    try:
        z = zipfile.ZipFile(path)
    except (OSError, zipfile.BadZipFile) as exc:
        raise ScenarioError([Problem(f"not an SSP archive: {exc}", fname)]) from None
    tmp = Path(tempfile.mkdtemp(prefix="cosim_ssp_"))
    z.extractall(tmp)
    ssd = tmp / "SystemStructure.ssd"
    if not ssd.is_file():
        raise ScenarioError([Problem("SystemStructure.ssd missing from the archive", fname)])
    try:
        root = ET.parse(ssd).getroot()
    except ET.ParseError as exc:
        raise ScenarioError([Problem(f"SystemStructure.ssd: malformed XML: {exc}", fname)]) from None
    system = root.find("ssd:System", NS)
    comps = {}
    for c in system.findall("ssd:Elements/ssd:Component", NS):
        name, src = c.get("name"), c.get("source")
        params = {}
        for pb in c.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
            if pb.get("source"):
                ps = ET.parse(tmp / pb.get("source")).getroot()
            else:
                ps = pb.find("ssd:ParameterValues/ssv:ParameterSet", NS)
            prefix = pb.get("prefix", "")
            for p in ps.findall("ssv:Parameters/ssv:Parameter", NS):
                pname = p.get("name")
                if prefix and pname.startswith(prefix):
                    pname = pname[len(prefix):]
                params[pname] = _value(p)
        comps[name] = {"fmu": str(tmp / src), "parameters": params}
    conns = []
    for c in system.findall("ssd:Connections/ssd:Connection", NS):
        item = {"from": f"{c.get('startElement')}.{c.get('startConnector')}",
                "to": f"{c.get('endElement')}.{c.get('endConnector')}"}
        lt = c.find("ssc:LinearTransformation", NS)
        if lt is not None:
            item["gain"] = float(lt.get("factor", 1.0))
            item["offset"] = float(lt.get("offset", 0.0))
            item["convert_units"] = False  # the transformation is the whole conversion
        conns.append(item)
    de = root.find("ssd:DefaultExperiment", NS)
    start = float(de.get("startTime", 0.0)) if de is not None else 0.0
    stop_ = stop if stop is not None else (float(de.get("stopTime")) if de is not None and de.get("stopTime") else None)
    if step is None and comps:
        first = read_model_description(next(iter(comps.values()))["fmu"], validate=False)
        if first.defaultExperiment is not None and first.defaultExperiment.stepSize:
            step = float(first.defaultExperiment.stepSize)
    if step is None or stop_ is None:
        raise ScenarioError([Problem("SSP gives no step size or stop time: pass --step/--stop", fname)])
    data = {"name": root.get("name") or path.stem, "components": comps, "connections": conns,
            "experiment": {"start": start, "stop": stop_, "step": step}}
    return build_scenario(data, _Lines(None), path, display=fname)

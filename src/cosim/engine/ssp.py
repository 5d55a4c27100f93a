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
SSP 1.0 can hold neither a per-component step nor two connections into one input (our
summing): export refuses both, naming them; ``single_rate=True`` exports a multi-rate
scenario with every component at the base step (:func:`single_rate_changes` lists what
that changes). The archive is written to a temporary file next to ``out`` and renamed:
an error leaves no truncated archive.

Import reads an archive, an unzipped archive's folder or its ``.ssd`` file
(:func:`is_ssp_source` tells them from a YAML scenario). It is tolerant of vendor
extensions: prefixes that an archive uses without declaring them (e.g. ``osp:`` in the
Open Simulation Platform's files, which libcosim accepts) are bound to a placeholder
namespace before parsing. ``source`` paths must stay inside the archive (or folder).
From an archive only the members the ``.ssd`` references are extracted (itself, the
components' FMUs, the parameter bindings' ``.ssv`` files), each checked against the zip
headers before anything is written (total size at most ``max_bytes``, a compression
ratio of at most ``max_ratio`` for members above 1 MiB, XML members at most 16 MiB, a
compressed size that fits the member's place in the file) and again while it is written
(bytes actually inflated), so that a zip bomb or a lying header is refused, naming the
member, after at most ``max_bytes`` written. The FMUs' own headers are checked the same
way (their extraction, by :mod:`cosim.engine.fmu`, is bounded by those headers).
The extracted files live in a temporary folder that :func:`open_ssp` (a context
manager) removes after use, together with the FMUs' extraction folders;
:func:`import_ssp` leaves removal to the end of the process (and removes it at once
when the import fails).

A scenario's name chooses its default output folder (``results/<name>``): an SSP's
``SystemStructureDescription name=`` that is not a safe single folder name (a path, ``..``, a
leading ``.`` or ``-``, characters outside ``A-Z a-z 0-9 _ . -``, more than 100 characters) is
sanitised and a warning says so: a third-party tool's descriptive name should not stop a run.

A damaged archive is reported as a :class:`~cosim.errors.ScenarioError` listing all its
problems at once (a missing FMU or ``.ssv``, a bad parameter value or transformation, a
source outside the archive, a component name given twice); a file that is not a zip, a
damaged member, a malformed or missing ``SystemStructure.ssd`` or one without
``<ssd:System>`` stop the import at once.
"""
from __future__ import annotations

import contextlib
import posixpath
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


def single_rate_changes(scenario) -> list[str]:
    """What ``export_ssp(..., single_rate=True)`` changes, one line per component that runs at a multiple of
    the base step (``experiment.step_multiples``), e.g. ``controller: communication step 0.01 s -> 0.001 s
    (was 10 x the base step)``; empty for a single-rate scenario."""
    e = scenario.experiment
    multiples = dict(getattr(e, "step_multiples", None) or {})
    return [f"{c}: communication step {m * e.step:g} s -> {e.step:g} s (was {m} x the base step)"
            for c, m in sorted(multiples.items()) if m != 1]


def _connection_lines(scenario) -> list:
    """The 1-based line of each of ``scenario.connections`` in its YAML file (None where unknown)."""
    n = len(scenario.connections)
    src = scenario.source if isinstance(scenario.source, dict) else {}
    if scenario.file is None or len(src.get("connections") or []) != n:
        return [None] * n
    try:
        from .scenario import read_yaml_text

        _, lines = read_yaml_text(Path(scenario.file).read_bytes(), str(scenario.file))
        return [lines.line("connections", i) for i in range(n)]
    except Exception:  # the file changed or went since it was loaded: the messages go without lines
        return [None] * n


def _export_problems(scenario, single_rate: bool) -> list[Problem]:
    """What SSP 1.0 cannot hold: a per-component step (unless ``single_rate``) and several connections into
    one input (SSP has no summing element; libcosim refuses the archive: "Target variable is already
    connected")."""
    fname = str(scenario.file) if scenario.file is not None else scenario.name
    problems = []
    multiples = {c: m for c, m in (getattr(scenario.experiment, "step_multiples", None) or {}).items() if m != 1}
    if multiples and not single_rate:
        problems.append(Problem(
            f"{multiples}: SSP 1.0 has no per-component communication step; export it "
            "single-rate (cosim export-ssp ... --single-rate, single_rate=True in Python: every component at the "
            "base step; the same as --set 'experiment.step_multiples={}') or run the multi-rate one with cosim run",
            fname, None, "experiment.step_multiples"))
    into: dict[tuple, list[int]] = {}
    for i, c in enumerate(scenario.connections):
        into.setdefault((c.dst.component, c.dst.var.name), []).append(i)
    lines = None
    for (comp, var), idx in into.items():
        if len(idx) < 2:
            continue
        lines = lines or _connection_lines(scenario)
        conns = [scenario.connections[i] for i in idx]
        listed = ", ".join(f"{c.src.name} -> {c.dst.name}" + (f" (line {lines[i]})" if lines[i] else "")
                           for i, c in zip(idx, conns))
        problems.append(Problem(
            f"{len(idx)} connections feed input {comp}.{var}: {listed}; this tool sums them, but SSP 1.0 has no "
            "summing element and allows one connection per input (libcosim refuses such an archive: \"Target "
            "variable is already connected\"); combine the feeding models into one (or add a summing FMU) "
            "to export it, or run the scenario with cosim run", fname, lines[idx[1]], conns[0].dst.name))
    return problems


def _component_element(elements: ET.Element, name: str, comp, files: dict, fmus: dict, used: dict) -> None:
    """Add component ``name`` (its connectors, and its parameter set to ``files``; its FMU to ``fmus``, member
    -> file; the units of its connectors to ``used``) to the ``ssd:Elements`` element."""
    src = f"resources/{comp.fmu_path.name}"
    if src in fmus and Path(fmus[src]).resolve() != Path(comp.fmu_path).resolve():
        src = f"resources/{name}/{comp.fmu_path.name}"  # two different FMUs of one file name
    fmus[src] = comp.fmu_path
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


def export_ssp(scenario, out: Path, single_rate: bool = False) -> Path:
    """Write ``scenario`` (a :class:`~cosim.engine.scenario.Scenario`) as an SSP archive at ``out``.

    Parameters
    ----------
    scenario : Scenario
        A validated scenario.
    out : Path
        The archive to write (a file; its folder is created). Written to a temporary
        file beside it, then renamed: on any error no archive (nor a truncated one) is left.
    single_rate : bool
        Export a multi-rate scenario (``experiment.step_multiples``) with every component
        at the base step, as SSP 1.0 requires; :func:`single_rate_changes` says which
        components' steps that changes (also kept in the archive's annotation). Without
        it a multi-rate scenario is refused.

    Raises
    ------
    ScenarioError
        A multi-rate scenario without ``single_rate``, or several connections into one
        input (SSP 1.0 cannot hold either), each named.
    OutputError
        ``out`` names a folder, or the archive cannot be written.
    """
    from ..errors import OutputError

    out = Path(out)
    if out.is_dir():
        raise OutputError(f"export-ssp: {out} is a folder; name the archive to write, e.g. "
                          f"{out / (scenario.name + '.ssp')}", exit_code=2)
    problems = _export_problems(scenario, single_rate)
    if problems:
        raise ScenarioError(problems)
    e = scenario.experiment
    changed = {c: m for c, m in (getattr(e, "step_multiples", None) or {}).items() if m != 1}
    root = ET.Element(_q("ssd", "SystemStructureDescription"), version="1.0", name=scenario.name)
    system = ET.SubElement(root, _q("ssd", "System"), name=scenario.name)
    elements = ET.SubElement(system, _q("ssd", "Elements"))
    files: dict[str, bytes] = {}
    fmus: dict[str, Path] = {}  # archive member -> FMU file (copied by streaming, not held in memory)
    used = {}
    for name, comp in scenario.components.items():
        _component_element(elements, name, comp, files, fmus, used)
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
    for comp, m in sorted(changed.items()):  # what single_rate changed, for the record (our import ignores it)
        ET.SubElement(exp, f"{{{COSIM_NS}}}SingleRate", component=comp, stepMultiple=str(m))
    units = _units_element(used)
    if units is not None:  # ssd:Units follows ssd:System and precedes ssd:DefaultExperiment
        root.insert(list(root).index(de), units)
    files["SystemStructure.ssd"] = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    _write_atomically(out, files, fmus)
    return out


def _write_atomically(out: Path, files: dict[str, bytes], fmus: dict[str, Path]) -> None:
    """The zip archive ``out`` of ``files`` (member -> bytes) and ``fmus`` (member -> file), written to a
    temporary file in ``out``'s folder and renamed onto ``out``: an error (a full disk, an interrupt) leaves
    ``out`` as it was and no partial file."""
    import os

    from ..errors import OutputError

    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".part", dir=out.parent)
    except OSError as exc:
        raise OutputError(f"export-ssp: cannot write {out}: {exc.strerror or exc}", exit_code=2) from None
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as fh, zipfile.ZipFile(fh, "w", zipfile.ZIP_DEFLATED) as z:
            for k, v in files.items():
                z.writestr(k, v)
            for k, f in fmus.items():
                z.write(f, k)
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)  # mkstemp's file is private; an archive is not
        os.replace(tmp, out)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"export-ssp: cannot write {out}: {exc.strerror or exc}") from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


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
        if path.stat().st_size > MAX_XML_BYTES:
            raise ScenarioError([Problem(f"{what}: {_gib(path.stat().st_size)}, more than the {_gib(MAX_XML_BYTES)} "
                                         "an SSP XML file may have", fname)])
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


#: what an SSP import may write and read (module docstring; docs/ssp.md)
MAX_BYTES = 1 << 30  #: bytes extracted from one archive in all, and declared by the members of one FMU
MAX_RATIO = 200  #: largest uncompressed/compressed size of a member larger than RATIO_FLOOR
RATIO_FLOOR = 1 << 20  #: members up to this size [bytes] may compress any amount (XML compresses well)
MAX_XML_BYTES = 16 << 20  #: one .ssd or .ssv file, parsed in memory
MAX_MEMBERS = 100_000  #: entries in a zip's central directory (each becomes a record in memory)
MAX_DIRECTORY_BYTES = 16 << 20  #: size of a zip's central directory, read into memory whole
_CHUNK = 1 << 20  #: bytes inflated at a time while extracting


def is_ssp_source(path) -> bool:
    """True if ``path`` is to be read as an SSP: an archive (``.ssp``, any case), a system structure file
    (``.ssd``) or a folder (an unzipped archive: :func:`import_ssp` says so if it holds no
    ``SystemStructure.ssd``). Whether it exists is not checked."""
    p = Path(path)
    return p.suffix.lower() in (".ssp", ".ssd") or p.is_dir()


def _gib(n: float) -> str:
    for unit, size in (("GiB", 1 << 30), ("MiB", 1 << 20), ("KiB", 1 << 10)):
        if n >= size:
            v = n / size
            return f"{v:.3g} {unit}" if v < 1000 else f"{v:.0f} {unit}"
    return f"{int(n)} bytes"


def _directory_size(path: Path) -> tuple[int, int] | None:
    """``(entries, bytes)`` of a zip's central directory, from its end record (zip64 too); None if absent."""
    import struct

    with open(path, "rb") as f:
        size = f.seek(0, 2)
        n = min(size, 22 + 0xFFFF)
        f.seek(size - n)
        tail = f.read(n)
        i = tail.rfind(b"PK\x05\x06")
        if i < 0 or len(tail) - i < 22:
            return None
        entries, cd_bytes = struct.unpack("<HI", tail[i + 10:i + 16])
        if (entries == 0xFFFF or cd_bytes == 0xFFFFFFFF) and i >= 20 and tail[i - 20:i - 16] == b"PK\x06\x07":
            f.seek(struct.unpack("<Q", tail[i - 12:i - 4])[0])
            rec = f.read(56)
            if len(rec) == 56 and rec[:4] == b"PK\x06\x06":
                entries, cd_bytes = struct.unpack("<QQ", rec[32:48])
        return entries, cd_bytes


def _directory_problem(path: Path, what: str) -> str | None:
    """Why the zip ``path``'s central directory is not read: more than :data:`MAX_MEMBERS` entries or
    :data:`MAX_DIRECTORY_BYTES` (None if it may be, or if there is no zip end record: zipfile then says so)."""
    cd = _directory_size(path)
    if cd is not None and (cd[0] > MAX_MEMBERS or cd[1] > MAX_DIRECTORY_BYTES):
        return (f"{what} lists {cd[0]} members in a {_gib(cd[1])} central directory; at most {MAX_MEMBERS} "
                f"members and {_gib(MAX_DIRECTORY_BYTES)} are read")
    return None


def _open_zip(path: Path, fname: str) -> zipfile.ZipFile:
    """The SSP archive ``path``, its central directory within :data:`MAX_MEMBERS` and :data:`MAX_DIRECTORY_BYTES`."""
    try:
        why = _directory_problem(path, "SSP archive")
        if why is None:
            return zipfile.ZipFile(path)
    except (OSError, zipfile.BadZipFile, NotImplementedError, ValueError) as exc:
        raise ScenarioError([Problem(f"not an SSP archive: {exc}", fname)]) from None
    raise ScenarioError([Problem(why, fname)])


def _member_space(z: zipfile.ZipFile) -> dict[int, int]:
    """``id(info) -> bytes`` between each member's local header and the next member (or the central directory):
    an upper bound on its compressed size that a lying header cannot raise."""
    infos = sorted(z.infolist(), key=lambda i: i.header_offset)
    end = getattr(z, "start_dir", None)
    if end is None:
        end = z.fp.seek(0, 2) if z.fp is not None else 0
    space = {}
    for k, info in enumerate(infos):
        nxt = infos[k + 1].header_offset if k + 1 < len(infos) else end
        space[id(info)] = nxt - info.header_offset - 30  # 30: the fixed part of the local header
    return space


def _header_problem(info: zipfile.ZipInfo, space: int, limit: int, max_ratio: float) -> str | None:
    """Why member ``info`` is refused from its headers alone (None: it may be extracted, up to ``limit`` bytes)."""
    import stat

    if stat.S_ISLNK(info.external_attr >> 16):
        return "is a symbolic link; members must be regular files"
    if info.compress_size > space:
        return (f"header declares {info.compress_size} compressed bytes, but only {max(space, 0)} fit before the next "
                "member: the zip headers are inconsistent")
    if info.file_size > limit:
        return f"declares {_gib(info.file_size)} uncompressed, more than the {_gib(limit)} a member may have"
    if info.file_size > RATIO_FLOOR and info.file_size > max_ratio * max(info.compress_size, 1):
        return (f"expands from {_gib(info.compress_size)} to {_gib(info.file_size)} (ratio "
                f"{info.file_size / max(info.compress_size, 1):.0f}:1, at most {max_ratio:g}:1 is extracted): "
                "a zip bomb?")
    return None


class _Extractor:
    """Extracts selected members of the zip ``z`` into ``tmp``, at most ``max_bytes`` in all."""

    def __init__(self, z: zipfile.ZipFile, tmp: Path, fname: str, max_bytes: int, max_ratio: float):
        self.z, self.tmp, self.fname = z, tmp, fname
        self.left, self.max_bytes, self.max_ratio = max_bytes, max_bytes, max_ratio
        self.space = _member_space(z)
        self.members: dict[str, list[zipfile.ZipInfo]] = {}
        for info in z.infolist():  # by normalised name; names leaving the archive are never extracted
            n = info.filename.replace("\\", "/")
            if info.is_dir() or n.startswith("/") or re.match(r"[A-Za-z]:", n):
                continue
            n = posixpath.normpath(n)
            if n != ".." and not n.startswith("../"):
                self.members.setdefault(n, []).append(info)

    def refuse(self, name: str, why: str):
        raise ScenarioError([Problem(f"archive member {why}", self.fname, None, name)])

    def check(self, names: dict[str, int]) -> list[str]:
        """Check members ``{name: size limit}`` from their headers, all before any is extracted; returns the
        names present (missing ones are reported by the reader)."""
        present, problems, total = [], [], 0
        for name, limit in names.items():
            infos = self.members.get(name)
            if not infos:
                continue
            if len(infos) > 1:
                problems.append(Problem(f"archive member appears {len(infos)} times; which one is meant is "
                                        "ambiguous", self.fname, None, name))
                continue
            why = _header_problem(infos[0], self.space[id(infos[0])], min(limit, self.max_bytes), self.max_ratio)
            if why:
                problems.append(Problem(f"archive member {why}", self.fname, None, name))
                continue
            total += infos[0].file_size
            present.append(name)
        if not problems and total > self.left:
            big = max(present, key=lambda n: self.members[n][0].file_size)
            problems.append(Problem(f"the referenced members declare {_gib(total)} in all, more than the "
                                    f"{_gib(self.max_bytes)} an import extracts (largest: {big!r}, "
                                    f"{_gib(self.members[big][0].file_size)})", self.fname, None, big))
        if problems:
            raise ScenarioError(problems)
        return present

    def extract(self, name: str, limit: int) -> Path:
        """Write member ``name`` to ``tmp/name``, counting the bytes actually inflated: more than its header
        declared, than ``limit`` or the archive's budget left, or a ratio above ``max_ratio`` stops it."""
        info = self.members[name][0]
        dest = self.tmp.joinpath(*name.split("/"))
        dest.parent.mkdir(parents=True, exist_ok=True)
        cap = min(info.file_size, limit, self.left)
        written = 0
        try:
            with self.z.open(info) as src, open(dest, "wb") as fh:
                while chunk := src.read(_CHUNK):
                    written += len(chunk)
                    if written > cap:
                        dest.unlink()
                        self.refuse(name, f"inflates beyond {_gib(cap)} (its header declares {_gib(info.file_size)}; "
                                          f"{_gib(self.left)} of the import's {_gib(self.max_bytes)} were left)")
                    if written > RATIO_FLOOR and written > self.max_ratio * max(info.compress_size, 1):
                        dest.unlink()
                        self.refuse(name, f"inflates {_gib(info.compress_size)} to more than {_gib(written)} (ratio "
                                          f"above {self.max_ratio:g}:1): a zip bomb?")
                    fh.write(chunk)
        except (OSError, zipfile.BadZipFile, EOFError, zlib.error, NotImplementedError, RuntimeError) as exc:
            dest.unlink(missing_ok=True)  # a damaged member, a lying size (bad CRC), encryption, a full disk
            raise ScenarioError([Problem(f"damaged archive member: {exc} (stopped after {written} of the "
                                         f"{info.file_size} bytes its header declares)", self.fname, None,
                                         name)]) from None
        self.left -= written
        return dest


def _zip_limit_problems(path: Path, fname: str, where: str, max_bytes: int, max_ratio: float) -> list[Problem]:
    """The problems of the FMU (a zip) ``path`` by its headers: more than ``max_bytes`` declared, a member's ratio
    above ``max_ratio``, an oversized central directory. Its extraction (fmpy's zipfile) writes no more than the
    headers declare. A file that is not a zip gives none here: the FMU reader reports it."""
    try:
        why = _directory_problem(path, f"FMU {path.name}")
        if why:
            return [Problem(why, fname, None, where)]
        z = zipfile.ZipFile(path)
    except (OSError, zipfile.BadZipFile, NotImplementedError, ValueError):
        return []
    with z:
        space = _member_space(z)
        total = 0
        for info in z.infolist():
            why = _header_problem(info, space[id(info)], max_bytes, max_ratio) if not info.is_dir() else None
            if why:
                return [Problem(f"FMU {path.name}: member {info.filename!r} {why}", fname, None, where)]
            total += info.file_size
        if total > max_bytes:
            return [Problem(f"FMU {path.name} declares {_gib(total)} in all, more than the {_gib(max_bytes)} an "
                            "import extracts", fname, None, where)]
    return []


def _references(root: ET.Element) -> list[str]:
    """The ``source`` attributes the importer follows: components' FMUs and parameter bindings' files."""
    system = root.find("ssd:System", NS)
    if system is None:
        return []
    refs = []
    for c in system.findall("ssd:Elements/ssd:Component", NS):
        refs.append(c.get("source"))
        refs += [pb.get("source") for pb in c.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS)]
    return [r for r in refs if r and r.strip()]


def _extract_referenced(z: zipfile.ZipFile, tmp: Path, fname: str, max_bytes: int, max_ratio: float) -> ET.Element:
    """Extract ``SystemStructure.ssd`` and what it references from ``z`` into ``tmp`` (within the limits);
    returns the parsed ``.ssd``."""
    ex = _Extractor(z, tmp, fname, max_bytes, max_ratio)
    if not ex.check({"SystemStructure.ssd": MAX_XML_BYTES}):
        raise ScenarioError([Problem("SystemStructure.ssd missing from the archive", fname)])
    root = _parse_xml(ex.extract("SystemStructure.ssd", MAX_XML_BYTES), fname, "SystemStructure.ssd")
    wanted = {}
    base = tmp.resolve()
    for src in _references(root):
        rel = src[len("file:"):] if src.startswith("file:") else src
        p = (base / rel).resolve()
        if Path(rel).is_absolute() or not p.is_relative_to(base) or p == base:
            continue  # reported by the reader
        name = p.relative_to(base).as_posix()
        if name != "SystemStructure.ssd":
            wanted[name] = MAX_XML_BYTES if name.lower().endswith((".ssv", ".ssm", ".ssd")) else max_bytes
    for name in ex.check(wanted):
        ex.extract(name, wanted[name])
    return root


def import_ssp(path: Path, step: float | None = None, stop: float | None = None, algorithm: str | None = None,
               tmp_dir: Path | None = None, *, max_bytes: int = MAX_BYTES, max_ratio: float = MAX_RATIO):
    """Read an SSP into a validated :class:`~cosim.engine.scenario.Scenario`.

    Parameters
    ----------
    path : Path
        The ``.ssp`` archive (any case of the suffix), an unzipped archive's folder (holding
        ``SystemStructure.ssd``) or a ``.ssd`` file (its sources relative to its folder).
        A folder or ``.ssd`` is read in place, nothing extracted; its sources must stay in that folder.
    step, stop : float, optional
        Communication step and stop time [s]; override the archive's (our annotation, the
        ``DefaultExperiment``, the first FMU's default step).
    algorithm : {"gauss-seidel", "jacobi"}, optional
        Overrides the archive's (our annotation; else Gauss-Seidel).
    tmp_dir : Path, optional
        Where to extract (must be empty or absent); default a new temporary folder,
        removed at process exit (at once if the import fails). :func:`open_ssp` removes it right after use.
    max_bytes : int
        Most bytes extracted from the archive in all (default 1 GiB), and most an FMU's
        members may declare.
    max_ratio : float
        Largest compression ratio of a member over 1 MiB (default 200).

    Raises
    ------
    ScenarioError
        Every problem of the archive, located: a member refused by the limits (named), a
        source outside the archive, a missing file, a component name given twice, and the
        scenario's own checks.
    """
    path = Path(path)
    fname = str(path)
    if path.is_dir():
        ssd = path / "SystemStructure.ssd"
        if not ssd.is_file():
            raise ScenarioError([Problem("not an SSP folder: no SystemStructure.ssd in it (a folder to run must be an "
                                         "unzipped SSP archive)", fname)])
        root = _parse_xml(ssd, fname, "SystemStructure.ssd")
        return _scenario_from(path, root, path, fname, step, stop, algorithm, max_bytes, max_ratio, path.name)
    if not path.is_file():
        raise ScenarioError([Problem("no such file" if not path.exists() else "not a file", fname)])
    if path.suffix.lower() == ".ssd":
        root = _parse_xml(path, fname, path.name)
        return _scenario_from(path.parent, root, path, fname, step, stop, algorithm, max_bytes, max_ratio)
    z = _open_zip(path, fname)
    own = tmp_dir is None
    if own:
        from .fmu import remove_at_exit

        tmp = Path(tempfile.mkdtemp(prefix="cosim_ssp_"))
        remove_at_exit(tmp)
    else:
        tmp = Path(tmp_dir)
        tmp.mkdir(parents=True, exist_ok=True)
    try:
        with z:
            root = _extract_referenced(z, tmp, fname, max_bytes, max_ratio)
        return _scenario_from(tmp, root, path, fname, step, stop, algorithm, max_bytes, max_ratio)
    except BaseException:
        if own:  # nothing of a failed import stays in $TMPDIR
            from .fmu import forget_extracted

            forget_extracted(tmp)
            shutil.rmtree(tmp, ignore_errors=True)
        raise


@contextlib.contextmanager
def open_ssp(path: Path, step: float | None = None, stop: float | None = None, algorithm: str | None = None, *,
             max_bytes: int = MAX_BYTES, max_ratio: float = MAX_RATIO):
    """``with open_ssp(p) as scenario: simulate(scenario)``: the extracted archive and the extraction
    folders of its FMUs are removed on leaving the block (also after an error). ``p`` may be an archive, a
    folder or a ``.ssd`` file (see :func:`import_ssp`); a folder's own files are left alone."""
    from .fmu import forget_extracted

    p = Path(path)
    if p.is_dir() or p.suffix.lower() == ".ssd":
        scenario = import_ssp(p, step, stop, algorithm, max_bytes=max_bytes, max_ratio=max_ratio)
        try:
            yield scenario
        finally:
            for comp in scenario.components.values():  # the FMUs' extraction folders, not the folder's files
                forget_extracted(comp.fmu_path)
        return
    tmp = Path(tempfile.mkdtemp(prefix="cosim_ssp_"))
    try:
        yield import_ssp(p, step, stop, algorithm, tmp_dir=tmp, max_bytes=max_bytes, max_ratio=max_ratio)
    finally:
        forget_extracted(tmp)
        shutil.rmtree(tmp, ignore_errors=True)


class _SspReader:
    """Reads the parts of one extracted archive ``tmp`` (shown as ``fname``), collecting every problem found in
    ``problems``, in the order found, to be reported at once."""

    def __init__(self, tmp: Path, fname: str, max_bytes: int = MAX_BYTES, max_ratio: float = MAX_RATIO):
        self.tmp = tmp
        self.fname = fname
        self.max_bytes, self.max_ratio = max_bytes, max_ratio
        self.ssd = tmp / "SystemStructure.ssd"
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


def _safe_name(raw: str | None, fallback: str) -> tuple[str, bool]:
    """``(name, changed)``: ``raw`` as a single folder name (the default output folder is ``results/<name>``).

    Path parts are joined with ``_`` (``..``, ``.`` and empty parts dropped), characters other than
    ``A-Z a-z 0-9 _ . -`` become ``_``, leading dots and dashes go, at most 100 characters are kept (what
    :func:`cosim.engine.runfolder.safe_name` accepts); an empty result is
    the (equally cleaned) ``fallback``, else ``ssp``."""
    def clean(text):
        parts = [q for q in re.split(r"[/\\]+", text) if q not in ("", ".", "..")]
        out = re.sub(r"[^A-Za-z0-9_.-]+", "_", "_".join(parts)).lstrip(".-")[:100]
        return out if out.strip("._-") else ""

    if raw is not None and raw.strip():
        name = clean(raw)
        if name == raw:
            return name, False
        return name or clean(fallback) or "ssp", True
    return clean(fallback) or "ssp", False


def _element_lines(file: Path, tag: str, name: str) -> list[int]:
    """1-based lines of the elements ``<*:tag name="name">`` of ``file`` (empty if it cannot be read again)."""
    from xml.parsers import expat

    lines = []
    parser = expat.ParserCreate()

    def start(el, attrs):
        if (el == tag or el.endswith(":" + tag)) and attrs.get("name") == name:
            lines.append(parser.CurrentLineNumber)

    parser.StartElementHandler = start
    try:
        parser.Parse(file.read_bytes(), True)
    except Exception:  # already parsed once; a second reading that fails only loses the line numbers
        pass
    return lines


def _scenario_from(base: Path, root: ET.Element, path: Path, fname: str, step, stop, algorithm, max_bytes: int,
                   max_ratio: float, stem: str | None = None):
    """The scenario of the parsed ``.ssd`` ``root`` whose sources are relative to the folder ``base``."""
    from .scenario import _Lines, build_scenario

    step_given = step is not None
    system = root.find("ssd:System", NS)
    if system is None:
        raise ScenarioError([Problem("SystemStructure.ssd has no <ssd:System> element", fname)])
    rd = _SspReader(base, fname, max_bytes, max_ratio)  # every problem of the archive, reported at once
    rd.ssd = path if path.suffix.lower() == ".ssd" else base / "SystemStructure.ssd"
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
    raw = root.get("name")
    name, changed = _safe_name(raw, stem or path.stem)
    data = {"name": name, "components": comps, "connections": conns, "experiment": experiment}
    if rec is not None:
        data["record"] = {"variables": [v.get("name") for v in rec.findall(f"{{{COSIM_NS}}}Variable")]}
        if interval is not None:
            data["record"]["interval"] = interval
    scenario = build_scenario(data, _Lines(None), path, display=fname)
    if path.is_file() and path.suffix.lower() != ".ssd":  # extracted into a temporary folder: name the archive
        scenario.origin = {"ssp": str(path), "fmus": {n: c.fmu_path.resolve().relative_to(base.resolve()).as_posix()
                                                      for n, c in scenario.components.items()
                                                      if c.fmu_path.resolve().is_relative_to(base.resolve())}}
    if changed:
        shown = raw if len(raw) <= 80 else raw[:77] + "..."
        scenario.warnings.append(Problem(
            f"SystemStructureDescription name {shown!r} is not a safe folder name (a path, '..' or characters "
            f"other than letters, digits, _ . -): the scenario is named {name!r} (default output folder "
            f"results/{name})", fname, None, "name"))
    return scenario


def _components(rd: _SspReader, system: ET.Element) -> dict:
    """The scenario's components (``{name: {"fmu", "parameters"}}``) from the ``<ssd:Component>`` elements.

    A name given twice is one problem (with the lines of its elements), not the cascade of errors that
    one component silently replacing another would give."""
    comps = {}
    seen: dict[str, int] = {}
    for c in system.findall("ssd:Elements/ssd:Component", NS):
        name, src = c.get("name"), c.get("source")
        if name is None or not name.strip():
            rd.bad("component without a name attribute", f"source {src!r}" if src else None)
            continue
        seen[name] = seen.get(name, 0) + 1
        if seen[name] > 1:
            continue
        fmu = rd.inside(src, name)
        if fmu is not None and not fmu.is_file():
            rd.bad(f"component FMU {src!r} is missing from the archive", name)
        elif fmu is not None:
            rd.problems += _zip_limit_problems(fmu, rd.fname, name, rd.max_bytes, rd.max_ratio)
        params = {}
        for pb in c.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
            ps = _parameter_set(rd, pb, name)
            if ps is None:
                continue
            prefix = pb.get("prefix", "")
            for p in ps.findall("ssv:Parameters/ssv:Parameter", NS):
                pname = p.get("name")
                if pname is None:
                    rd.bad("parameter without a name attribute", name)
                    continue
                if prefix and pname.startswith(prefix):
                    pname = pname[len(prefix):]
                try:
                    params[pname] = _value(p)
                except (TypeError, ValueError) as exc:
                    rd.bad(f"bad value: {exc}", f"{name}.{pname}")
        comps[name] = {"fmu": str(fmu) if fmu is not None else "", "parameters": params}
    for name, n in seen.items():
        if n > 1:
            lines = _element_lines(rd.ssd, "Component", name)
            at = f" (lines {', '.join(map(str, lines))} of {rd.ssd.name})" if len(lines) == n else ""
            rd.bad(f"component name {name!r} is given to {n} components{at}; each component needs its own name", name)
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

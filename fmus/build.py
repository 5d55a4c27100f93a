"""Build our FMUs with pythonfmu, then complete their model descriptions.

Usage: ``python fmus/build.py [--dest build/fmus] [NAME ...]``

pythonfmu writes no ``unit`` attributes (PythonFMU issue #33), no ``UnitDefinitions``,
no output dependencies and no ``InitialUnknowns``. After building, this script
rewrites ``modelDescription.xml`` from each slave's :class:`cosim_slave.Var`
declarations: SI ``UnitDefinitions`` (base-unit exponents), ``unit`` and a description
on every variable, a ``DefaultExperiment``, ``ModelStructure`` outputs with their
direct dependencies, ``InitialUnknowns``, and a ``documentation/index.html`` page
listing ports, units and sign conventions.
"""
from __future__ import annotations

import argparse
import html
import importlib
import io
import os
import sys
import zipfile
from pathlib import Path
from xml.dom.minidom import parseString
from xml.etree import ElementTree as ET

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent

#: FMU name -> slave script in fmus/
SLAVES = {
    "Road": "road_slave.py",
    "QuarterTruck": "vehicle_slave.py",
    "ControllableDamper": "damper_slave.py",
    "PassiveDamper": "passive_slave.py",
    "Controller": "controller_slave.py",
    "WhiteboxDamper": "whitebox_slave.py",
    "Rig": "rig_slave.py",
}

#: SI base-unit exponents of every unit our slaves use.
SI_UNITS = {
    "1": {},
    "m": {"m": 1},
    "m2": {"m": 2},
    "m3": {"m": 3},
    "1/m": {"m": -1},
    "1/s": {"s": -1},
    "1/J": {"kg": -1, "m": -2, "s": 2},
    "s": {"s": 1},
    "kg": {"kg": 1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N/m": {"kg": 1, "s": -2},
    "N.s/m": {"kg": 1, "s": -1},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "Pa": {"kg": 1, "m": -1, "s": -2},
    "K": {"K": 1},
    "W/K": {"kg": 1, "m": 2, "s": -3, "K": -1},
    "J/(kg.K)": {"m": 2, "s": -2, "K": -1},
    "J/K": {"kg": 1, "m": 2, "s": -2, "K": -1},
}

CONVENTION = (
    "Sign convention: stroke q and stroke velocity v are positive in compression; damper force F is "
    "positive when it resists compression (a passive damper has F*v >= 0); heights and accelerations "
    "are positive up. All values SI."
)


def complete_model_description(xml_bytes: bytes, slave_cls, default_experiment=(0.0, 8.0, 0.001)) -> bytes:
    """Return the model description with units, descriptions, dependencies and experiment added."""
    root = ET.fromstring(xml_bytes)
    spec_of = slave_cls.interface()
    mv = root.find("ModelVariables")
    svs = list(mv)
    index = {sv.get("name"): i + 1 for i, sv in enumerate(svs)}
    used = []
    for sv in svs:
        name = sv.get("name")
        spec = spec_of[name]
        if spec.description:
            sv.set("description", spec.description)
        real = sv.find("Real")
        if real is not None:
            if spec.unit not in SI_UNITS:
                raise ValueError(f"{slave_cls.__name__}.{name}: unit {spec.unit!r} has no SI definition in fmus/build.py")
            real.set("unit", spec.unit)
            if spec.unit not in used:
                used.append(spec.unit)
        add_range(sv, spec)
    # UnitDefinitions must precede TypeDefinitions/LogCategories/DefaultExperiment/ModelVariables
    old = root.find("UnitDefinitions")
    if old is not None:
        root.remove(old)
    ud = ET.Element("UnitDefinitions")
    for u in used:
        e = ET.SubElement(ud, "Unit", name=u)
        ET.SubElement(e, "BaseUnit", **{k: str(v) for k, v in SI_UNITS[u].items()})
    children = list(root)
    pos = children.index(root.find("CoSimulation")) + 1
    root.insert(pos, ud)
    de = root.find("DefaultExperiment")
    if de is None:
        de = ET.Element("DefaultExperiment")
        root.insert(list(root).index(mv), de)
    de.set("startTime", repr(default_experiment[0]))
    de.set("stopTime", repr(default_experiment[1]))
    de.set("stepSize", repr(default_experiment[2]))
    ms = root.find("ModelStructure")
    for child in list(ms):
        ms.remove(child)
    outputs = [sv for sv in svs if sv.get("causality") == "output"]
    if outputs:
        out_el = ET.SubElement(ms, "Outputs")
        init_el = ET.SubElement(ms, "InitialUnknowns")
        for sv in outputs:
            spec = spec_of[sv.get("name")]
            deps = " ".join(str(index[d]) for d in spec.depends)
            attrs = {"index": str(index[sv.get("name")]), "dependencies": deps}
            if deps:
                attrs["dependenciesKind"] = " ".join("dependent" for _ in spec.depends)
            ET.SubElement(out_el, "Unknown", **attrs)
            ET.SubElement(init_el, "Unknown", index=str(index[sv.get("name")]))
    for el in root.iter():
        if el.text is not None and not el.text.strip():
            el.text = None
        if el.tail is not None and not el.tail.strip():
            el.tail = None
    return parseString(ET.tostring(root, "UTF-8")).toprettyxml(indent="  ", encoding="UTF-8")


def add_range(sv, spec) -> None:
    """The variable's physical range: FMI ``min``/``max`` on ``<Real>``/``<Integer>``, and what FMI
    cannot say (an exclusive minimum, the allowed values of a String, an input that may stay
    unconnected unless a parameter has given values) as a cosim annotation::

        <Annotations><Tool name="cosim"><Check minExclusive="true" choices="a b c"/></Tool></Annotations>
        <Annotations><Tool name="cosim"><Check optional="true" requiredWhen="mode=skyhook|groundhook"/></Tool></Annotations>
    """
    el = sv.find("Real")
    if el is None:
        el = sv.find("Integer")
    if el is not None:
        fmt = repr if el.tag == "Real" else (lambda x: str(int(x)))
        if spec.min is not None:
            el.set("min", fmt(spec.min))
        if spec.max is not None:
            el.set("max", fmt(spec.max))
    check = {}
    if spec.min_exclusive and spec.min is not None:
        check["minExclusive"] = "true"
    if spec.choices:
        check["choices"] = " ".join(spec.choices)
    if getattr(spec, "optional", False):
        check["optional"] = "true"
    if getattr(spec, "required_when", ""):
        check["requiredWhen"] = spec.required_when
    if check:
        ann = ET.SubElement(sv, "Annotations")
        ET.SubElement(ET.SubElement(ann, "Tool", name="cosim"), "Check", **check)


def documentation_page(name: str, slave_cls) -> str:
    """HTML page of the FMU's ports, parameters, units and conventions."""
    rows = []
    for spec in slave_cls.VARIABLES:
        label = spec.name if spec.size == 1 else f"{spec.name}[1..{spec.size}]"
        start = "" if spec.causality == "output" else (spec.start if spec.size == 1 else "table")
        rows.append(
            f"<tr><td>{html.escape(label)}</td><td>{spec.causality}</td><td>{spec.type}</td>"
            f"<td>{html.escape(spec.unit if spec.type == 'Real' else '')}</td><td>{html.escape(str(start))}</td>"
            f"<td>{html.escape(spec.description)}</td></tr>"
        )
    doc = html.escape((sys.modules[slave_cls.__module__].__doc__ or "").strip())
    return (
        f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{name}</title></head><body>"
        f"<h1>{name}</h1><p>{html.escape(getattr(slave_cls, 'description', ''))}</p><pre>{doc}</pre>"
        f"<p>{CONVENTION}</p><table border='1'><tr><th>variable</th><th>causality</th><th>type</th>"
        f"<th>unit</th><th>start</th><th>description</th></tr>{''.join(rows)}</table>"
        "<p>Built with pythonfmu by the cosim project. The model runs in Python: in a Python host in the "
        f"host's own interpreter, in any other host in the Python it was built with. That Python must be "
        f"{'.'.join(map(str, slave_cls.PYTHON))} or newer and have numpy"
        f"{', and ' + slave_cls.NEEDS_NOTE if slave_cls.NEEDS_NOTE else ''}; "
        "the FMU checks this when it is instantiated and again when initialisation ends, and names a missing "
        "package through the "
        "FMI logger. A failure (a bad parameter, a missing package, an exception in a step, an unknown "
        "value reference) makes that call and every later one return fmi2Error, and the outputs then read "
        "NaN.</p></body></html>"
    )


def python_location() -> list[str]:
    """libpython, PYTHONHOME and PYTHONPATH of this environment, for the loader's ``<model>.python``."""
    import site
    import sysconfig

    libdir, ldlib = sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("LDLIBRARY")
    libpython = str(Path(libdir) / ldlib) if libdir and ldlib and sysconfig.get_config_var("Py_ENABLE_SHARED") else ""
    return [libpython, sys.base_prefix, os.pathsep.join(site.getsitepackages())]


def loader_binary() -> Path | None:
    """Compile ``fmus/loader/fmu_loader.c`` once per version of its source (into build/loader); None when no C
    compiler is found.

    The binary's name carries a hash of the source, and it is compiled to a temporary file that is renamed
    into place: two builds at once (parallel test sessions) never pack a half-written or an older loader."""
    import hashlib
    import shutil
    import subprocess
    import tempfile

    import fmpy

    src = HERE / "loader" / "fmu_loader.c"
    digest = hashlib.sha256(src.read_bytes()).hexdigest()[:12]
    out = ROOT / "build" / "loader" / f"fmu_loader-{digest}.so"
    if out.is_file():
        return out
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        print("build: no C compiler: FMUs keep the plain pythonfmu binary (Python hosts only, and no honest "
              "FMI status: see docs/fmi-hosts.md)", file=sys.stderr)
        return None
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=out.parent, prefix=".fmu_loader-", suffix=".so")
    os.close(fd)
    try:
        subprocess.run([cc, "-O2", "-shared", "-fPIC", "-o", tmp, str(src),
                        f"-I{Path(fmpy.__file__).parent / 'c-code'}", "-ldl", "-lm"], check=True)
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out


def build_script(script: Path, name: str, dest: Path, project_files=(), documentation: bool = True) -> Path:
    """Build the slave class ``name`` of ``script`` into ``dest/name.fmu`` and complete its model description.

    ``cosim_slave.py`` is always packed; ``project_files`` adds more (e.g. ``models/``). pythonfmu builds
    into a temporary folder and the finished FMU replaces ``dest/name.fmu`` in one rename, so a host
    that opens the file while it is rebuilt reads the old FMU or the new one, never a part of one.
    """
    import tempfile

    from pythonfmu import FmuBuilder

    script = Path(script)
    dest.mkdir(parents=True, exist_ok=True)
    for d in (str(HERE), str(ROOT), str(script.parent)):
        if d not in sys.path:
            sys.path.insert(0, d)
    with tempfile.TemporaryDirectory(dir=dest, prefix=f".{name}-") as tmp:
        built = Path(FmuBuilder.build_FMU(script, dest=Path(tmp) / f"{name}.fmu",
                                         project_files=[HERE / "cosim_slave.py", *project_files]))
        fmu = dest / f"{name}.fmu"
        _complete(built, name, script, documentation, Path(tmp) / "complete.fmu")
        os.replace(Path(tmp) / "complete.fmu", fmu)
    return fmu


def _complete(built: Path, name: str, script: Path, documentation: bool, out: Path) -> None:
    """Write ``built`` (pythonfmu's FMU) to ``out`` with the completed model description, the
    documentation page and our loader in front of pythonfmu's binary."""
    fmu = built
    slave_cls = getattr(importlib.import_module(script.stem), name)
    with zipfile.ZipFile(fmu) as z:
        items = {i.filename: z.read(i.filename) for i in z.infolist() if "__pycache__" not in i.filename}
    items["modelDescription.xml"] = complete_model_description(items["modelDescription.xml"], slave_cls)
    if documentation:
        items["documentation/index.html"] = documentation_page(name, slave_cls).encode()
    loader = loader_binary()
    so = f"binaries/linux64/{name}.so"
    if loader is not None and so in items:
        items[f"binaries/linux64/{name}_pythonfmu.so"] = items[so]
        items[so] = loader.read_bytes()
        items[f"binaries/linux64/{name}.python"] = ("\n".join(python_location()) + "\n").encode()
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for fn, data in items.items():
            z.writestr(fn, data)
    out.write_bytes(buf.getvalue())


def build(name: str, dest: Path) -> Path:
    """Build one of our FMUs (:data:`SLAVES`) into ``dest``."""
    return build_script(HERE / SLAVES[name], name, dest, [ROOT / "models"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help=f"FMUs to build (default all: {', '.join(SLAVES)})")
    ap.add_argument("--dest", default=str(ROOT / "build" / "fmus"))
    a = ap.parse_args(argv)
    for n in a.names or list(SLAVES):
        if n not in SLAVES:
            print(f"build: unknown FMU {n!r}; known: {', '.join(SLAVES)}", file=sys.stderr)
            return 2
        print(f"built {build(n, Path(a.dest))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

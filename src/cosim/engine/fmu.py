"""FMU access: finding FMUs, reading model descriptions, units, and fast raw FMI 2.0 calls.

Our master binds fmpy's raw ctypes layer (``fmi2DoStep(component, ...)``) with
preallocated arrays in the hot loop; everything else uses fmpy's Pythonic layer.
"""
from __future__ import annotations

import atexit
import ctypes
import os
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

from fmpy import extract, read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

from ..errors import FMUError

REPO_ROOT = Path(__file__).resolve().parents[3]


def fmu_search_path() -> list[Path]:
    """Folders searched for an FMU given by name: ``$COSIM_FMU_PATH`` (``:``-separated),
    ``./build/fmus`` and the repository's ``build/fmus``."""
    dirs = [Path(p) for p in os.environ.get("COSIM_FMU_PATH", "").split(os.pathsep) if p]
    dirs += [Path.cwd() / "build" / "fmus", REPO_ROOT / "build" / "fmus"]
    out = []
    for d in dirs:
        if d not in out:
            out.append(d)
    return out


def locate_fmu(ref: str, base_dir: Path | None = None) -> Path:
    """Resolve an FMU reference: a path ending in ``.fmu`` (relative to ``base_dir``) or a name.

    Raises
    ------
    FMUError
        If no such file exists; the message lists where it looked.
    """
    if ref.endswith(".fmu") or "/" in ref:
        p = Path(ref)
        if not p.is_absolute() and base_dir is not None:
            p = base_dir / p
        if p.is_file():
            return p.resolve()
        raise FMUError(f"unknown FMU {ref!r}: no file {p}")
    tried = []
    for d in fmu_search_path():
        p = d / f"{ref}.fmu"
        tried.append(str(d))
        if p.is_file():
            return p.resolve()
    import difflib

    have = sorted({f.stem for d in fmu_search_path() if d.is_dir() for f in d.glob("*.fmu")})
    near = difflib.get_close_matches(ref, have, n=1)
    hint = f"did you mean {near[0]!r}? " if near else ""
    raise FMUError(f"unknown FMU {ref!r}: no {ref}.fmu in {', '.join(tried)} ({hint}run 'make fmus' to build ours)")


@dataclass(frozen=True)
class VarInfo:
    """What the master needs of one scalar variable."""

    name: str
    vr: int
    type: str  # Real | Integer | Boolean | String | Enumeration
    causality: str
    variability: str
    unit: str | None
    start: object
    description: str | None
    #: declared range (FMI min/max, inclusive, in the variable's unit) and what FMI cannot say,
    #: from a ``<Tool name="cosim"><Check minExclusive="true" choices="a b"/>`` annotation
    min: float | None = None
    max: float | None = None
    min_exclusive: bool = False
    choices: tuple = ()
    #: an input that may stay unconnected, unless ``required_when`` (``"param=a|b"``) holds
    optional: bool = False
    required_when: str = ""


@dataclass
class FMUInfo:
    """A read FMU: path, model description, variables by name, output dependencies."""

    path: Path
    md: object
    variables: dict[str, VarInfo] = field(default_factory=dict)
    #: output name -> tuple of input names it depends on directly (None: all inputs)
    depends: dict[str, tuple | None] = field(default_factory=dict)

    @property
    def guid(self) -> str:
        return self.md.guid

    @property
    def model_identifier(self) -> str:
        return self.md.coSimulation.modelIdentifier


@lru_cache(maxsize=64)
def _read(path: str, mtime: float) -> FMUInfo:
    try:
        md = read_model_description(path, validate=False)
    except Exception as exc:  # fmpy raises plain Exceptions for bad archives/XML
        raise FMUError(f"FMU {path}: cannot read modelDescription.xml: {exc}") from None
    if md.fmiVersion != "2.0":
        raise FMUError(f"FMU {path}: FMI version {md.fmiVersion}, cosim needs 2.0")
    if md.coSimulation is None:
        raise FMUError(f"FMU {path}: has no CoSimulation interface")
    info = FMUInfo(Path(path), md)
    checks = _cosim_checks(path)
    for v in md.modelVariables:
        unit = v.unit if v.unit is not None else (v.declaredType.unit if v.declaredType is not None else None)
        lo, hi = (_num(getattr(v, "min", None)), _num(getattr(v, "max", None))) if v.type in ("Real", "Integer") \
            else (None, None)
        chk = checks.get(v.name, {})
        info.variables[v.name] = VarInfo(v.name, v.valueReference, v.type, v.causality, v.variability, unit,
                                         v.start, v.description, lo, hi, chk.get("minExclusive") == "true",
                                         tuple(chk.get("choices", "").split()), chk.get("optional") == "true",
                                         chk.get("requiredWhen", ""))
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    for unk in md.outputs:
        deps = unk.dependencies
        info.depends[unk.variable.name] = tuple(d.name for d in deps) if deps is not None else None
    for name, vi in info.variables.items():
        if vi.causality == "output" and name not in info.depends:
            info.depends[name] = tuple(inputs)
    return info


def _num(x) -> float | None:
    try:
        return None if x is None else float(x)
    except (TypeError, ValueError):
        return None


def _cosim_checks(path: str) -> dict[str, dict]:
    """``{variable: attributes}`` of the ``<Annotations><Tool name="cosim"><Check .../>`` elements."""
    import zipfile
    from xml.etree import ElementTree as ET

    try:
        with zipfile.ZipFile(path) as z:
            root = ET.fromstring(z.read("modelDescription.xml"))
    except Exception:  # unreadable: fmpy has reported it already, or it has no checks
        return {}
    out = {}
    for sv in root.iter("ScalarVariable"):
        chk = sv.find("Annotations/Tool[@name='cosim']/Check")
        if chk is not None:
            out[sv.get("name")] = dict(chk.attrib)
    return out


def read_fmu(path: Path) -> FMUInfo:
    """Read (and cache) an FMU's model description."""
    path = Path(path)
    return _read(str(path), path.stat().st_mtime)


_EXTRACTED: dict[tuple, str] = {}
_EXTRACT_LOCK = __import__("threading").Lock()


def extracted_dir(path: Path) -> str:
    """Extract an FMU once per process (cached by path and mtime; one thread at a time).

    Extracted again if its folder has gone: a long sweep or scoring run outlives the
    temporary folders a cleaner (tmpfiles, a user) removes, and a cached path to a
    deleted binary failed every later instantiation of that FMU. Two threads asking at
    once get the same folder (before, each extracted its own and one was never removed);
    an extraction that fails (a corrupt member, a full disk) removes its folder and raises
    :class:`~cosim.errors.FMUError` naming the FMU."""
    import shutil
    import tempfile

    key = (str(path), Path(path).stat().st_mtime)
    with _EXTRACT_LOCK:
        if key not in _EXTRACTED or not Path(_EXTRACTED[key]).is_dir():
            from .ssp import MAX_BYTES, MAX_RATIO, _zip_limit_problems

            # a zip bomb is refused from its headers before anything is written (the limits of an SSP import)
            bomb = _zip_limit_problems(Path(path), str(path), "fmu", MAX_BYTES, MAX_RATIO)
            if bomb:
                raise FMUError(str(bomb[0]))
            _sweep_dead_extractions()
            folder = _extraction_folder() or tempfile.mkdtemp(prefix=f"{_EXTRACT_PREFIX}{os.getpid()}-")
            try:
                _EXTRACTED[key] = extract(str(path), folder)
            except Exception as exc:
                shutil.rmtree(folder, ignore_errors=True)
                raise FMUError(f"FMU {path}: cannot extract: {type(exc).__name__}: {exc}") from None
        return _EXTRACTED[key]


#: extraction folders in $TMPDIR are named ``cosim-fmu-<pid>-XXXX``: a process killed where nothing can
#: clean up (SIGKILL) leaves its folders, and the next cosim process removes those of dead processes
_EXTRACT_PREFIX = "cosim-fmu-"
_swept = [False]


def _sweep_dead_extractions() -> None:
    """Remove ``$TMPDIR/cosim-fmu-<pid>-*`` folders whose process is gone (once per process)."""
    import shutil
    import tempfile

    if _swept[0]:
        return
    _swept[0] = True
    try:
        entries = list(Path(tempfile.gettempdir()).glob(f"{_EXTRACT_PREFIX}*-*"))
    except OSError:
        return
    for d in entries:
        pid = d.name[len(_EXTRACT_PREFIX):].split("-", 1)[0]
        if not pid.isdigit() or int(pid) == os.getpid() or not d.is_dir():
            continue
        try:
            os.kill(int(pid), 0)  # alive (or not ours to signal): keep
        except ProcessLookupError:
            shutil.rmtree(d, ignore_errors=True)
        except OSError:
            pass


#: environment variable naming a folder to extract into (instead of $TMPDIR); a sweep's embedded
#: cluster sets it for its worker processes (:func:`cosim.workflows.sweep.get_client`)
EXTRACT_ROOT_ENV = "COSIM_EXTRACT_ROOT"


def _extraction_folder() -> str | None:
    """A new folder under ``$COSIM_EXTRACT_ROOT`` if that is a folder, else None (fmpy's own in $TMPDIR).

    A process that ends without ``atexit`` (a dask worker stopped by its nanny, a kill) cannot remove
    its extraction folders; under a root its parent owns, the parent removes them."""
    import tempfile

    root = os.environ.get(EXTRACT_ROOT_ENV)
    return tempfile.mkdtemp(dir=root) if root and Path(root).is_dir() else None


def forget_extracted(folder: Path | None = None) -> None:
    """Remove the extraction folders of the FMUs under ``folder`` (default: all) and drop them from the cache.

    Call it once no instance of those FMUs is alive (the CLI does after a run); it also
    runs at interpreter exit. A loaded binary keeps working after its file is removed.
    """
    import shutil

    folder = Path(folder).resolve() if folder is not None else None
    for key in [k for k in _EXTRACTED if folder is None or Path(k[0]).resolve().is_relative_to(folder)]:
        shutil.rmtree(_EXTRACTED.pop(key), ignore_errors=True)


#: other temporary folders of this process (an imported SSP archive's), removed with the extraction folders
_TEMPORARY: list[str] = []


def remove_at_exit(folder: Path) -> None:
    """Have ``folder`` removed by :func:`remove_temporary_folders` (at interpreter exit, or by :func:`leave`)."""
    _TEMPORARY.append(str(folder))


def remove_temporary_folders() -> None:
    """Remove every extraction folder (:func:`forget_extracted`) and every folder given to :func:`remove_at_exit`."""
    import shutil

    forget_extracted()
    while _TEMPORARY:
        shutil.rmtree(_TEMPORARY.pop(), ignore_errors=True)


atexit.register(remove_temporary_folders)


def leave(code: int):
    """Remove this process's temporary folders, then end it with ``os._exit(code)``.

    pythonfmu binaries loaded in a process were seen to corrupt the heap during interpreter
    finalisation (rarely), turning a finished run into an abort, so our entry points (the
    CLI, the test session, the benchmarks) end with ``os._exit``. That skips ``atexit``,
    where the temporary folders would go, so every process that leaves that way must leave
    through here: a run of the test suite left about 55 of fmpy's extraction folders and 10
    imported SSP archives' folders in $TMPDIR."""
    import sys

    remove_temporary_folders()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe: nothing more to say
            pass
    os._exit(code)


class LogSink:
    """Collects FMU log messages per instance (the FMI logger callback).

    Use :meth:`shared`: fmpy's variadic-format proxy keeps **one** process-wide target
    (a C static), so every sink after the first would redirect all FMUs' messages and
    a garbage-collected sink would leave that pointer dangling (heap corruption at the
    next message). One sink lives for the whole process.
    """

    _shared = None

    @classmethod
    def shared(cls) -> "LogSink":
        if cls._shared is None:
            cls._shared = cls()
        return cls._shared

    def clear(self, instances) -> None:
        for n in instances:
            self.messages.pop(n, None)
            self.status.pop(n, None)

    def errors_since(self, instance: str, start: int) -> list[str]:
        """Messages logged by ``instance`` with status error or fatal, from index ``start`` on."""
        msgs = self.messages.get(instance, [])[start:]
        sts = self.status.get(instance, [])[start:]
        return [m for m, s in zip(msgs, sts) if s >= 3 and m]

    def __init__(self):
        self.messages: dict[str, list[str]] = {}
        self.status: dict[str, list[int]] = {}
        self._cb = fmi2CallbackLoggerTYPE(self._log)
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = self._cb
        from fmpy import calloc, free

        self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        try:
            from fmpy.logging import addLoggerProxy

            addLoggerProxy(ctypes.byref(self.callbacks))
        except Exception:  # no proxy on this platform: messages arrive unformatted
            self.proxy = False

    def _log(self, env, instance, status, category, message):
        name = instance.decode("utf-8", "replace") if instance else "?"
        text = message.decode("utf-8", "replace") if message else ""
        self.messages.setdefault(name, []).append(text.strip())
        self.status.setdefault(name, []).append(int(status))

    def last(self, instance: str) -> str | None:
        msgs = self.messages.get(instance) or []
        return msgs[-1] if msgs else None


def instantiate(info: FMUInfo, instance_name: str, sink: LogSink) -> FMU2Slave:
    """Load and instantiate one co-simulation instance (logging on, into ``sink``)."""
    before = len(sink.messages.get(instance_name, []))
    try:
        fmu = FMU2Slave(guid=info.guid, unzipDirectory=extracted_dir(info.path),
                        modelIdentifier=info.model_identifier, instanceName=instance_name)
        fmu.instantiate(callbacks=sink.callbacks, loggingOn=True)
    except FMUError:
        raise
    except Exception as exc:  # fmpy says only "Failed to instantiate model": the FMU's own log says why
        said = "; ".join(m for m in sink.messages.get(instance_name, [])[before:] if m)
        raise FMUError(f"{instance_name}: cannot instantiate FMU {info.path.name}: {said or exc}") from None
    return fmu


def raw_functions(fmu: FMU2Slave) -> dict:
    """The raw ctypes FMI 2.0 functions of an instantiated FMU, by C name (``fmi2DoStep``, ...).

    For hot loops that call ``fn(component, vrs, n, values)`` with preallocated ctypes
    arrays. The one place that reaches into fmpy's private ``_functions`` table.
    """
    return fmu._functions


# Unit conversion lives in cosim.engine.units (the one place); these names stay importable from here.
from .units import pint_unit, unit_factor, ureg  # noqa: E402,F401

"""What a run *is*: the effective scenario document and the FMU files, hashed.

Two runs have the same identity exactly when they simulate the same thing: the same
scenario document after every override (``--set``, ``stop=``, a sweep case and the
sweep's ``experiment:``), the same FMU files byte for byte, and the same cosim version.
The identity goes into each run folder's ``manifest.json`` and names a sweep case, so a
resume never reuses a result computed from anything else.

* :func:`effective_document` -- the validated document as canonical JSON-able data.
* :func:`fmu_digests` -- ``{component: sha256 of its .fmu file}`` (cached on path, size, mtime).
* :func:`scenario_identity` -- ``{"document": ..., "document_sha256": ..., "fmus": ...,
  "cosim_version": ..., "sha256": ...}``; ``sha256`` covers the other fields.
"""
from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

_file_cache: dict[tuple[str, int, int], str] = {}


def _canonical(obj):
    """``obj`` made JSON-able with a stable form (floats by repr, paths as strings, keys sorted later)."""
    if isinstance(obj, dict):
        return {str(k): _canonical(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_canonical(v) for v in obj]
    if isinstance(obj, bool) or obj is None or isinstance(obj, (int, str)):
        return obj
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else repr(obj)
    return str(obj)


def canonical_json(obj) -> str:
    """Sorted, compact JSON of ``obj`` (the form every hash here is taken over)."""
    return json.dumps(_canonical(obj), sort_keys=True, separators=(",", ":"), allow_nan=False)


def sha256_text(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file's bytes (cached on its resolved path, size and modification time)."""
    p = Path(path).resolve()
    st = p.stat()
    key = (str(p), st.st_size, st.st_mtime_ns)
    digest = _file_cache.get(key)
    if digest is None:
        h = hashlib.sha256()
        with p.open("rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
        digest = _file_cache[key] = h.hexdigest()
    return digest


def effective_document(scenario) -> dict:
    """The scenario's document after overrides (``Scenario.source``), canonical, without the file name.

    A scenario built without a document (rare: hand-made records) falls back to its name,
    experiment and components' parameters as validated.
    """
    src = getattr(scenario, "source", None)
    if src is not None:
        return _canonical(src)
    e = scenario.experiment
    return _canonical({
        "name": scenario.name,
        "components": {n: {"fmu": c.fmu_path.name, "parameters": {p.var.name: p.value for p in c.params}}
                       for n, c in scenario.components.items()},
        "experiment": {"start": e.start, "stop": e.stop, "step": e.step, "algorithm": e.algorithm},
    })


def fmu_digests(scenario) -> dict[str, str]:
    """``{component name: SHA-256 of its FMU file}``."""
    return {n: file_sha256(c.fmu_path) for n, c in scenario.components.items()}


def scenario_identity(scenario) -> dict:
    """The identity record of a run of ``scenario`` (see the module docstring)."""
    from .. import __version__

    doc = effective_document(scenario)
    ident = {"document": doc, "document_sha256": sha256_text(canonical_json(doc)), "fmus": fmu_digests(scenario),
             "cosim_version": __version__}
    ident["sha256"] = sha256_text(canonical_json({k: ident[k] for k in ("document_sha256", "fmus", "cosim_version")}))
    return ident

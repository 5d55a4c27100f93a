"""``cosim validate <fmu>``: FMI-standard problems apart from our house-rule advice.

**Problems** (counted in the exit code): what the FMI 2.0 standard requires, or what makes
the FMU unusable here: fmpy's validation of the model description; FMI 2.0; a
co-simulation interface (cosim runs nothing else); every ``unit`` attribute defined in
``UnitDefinitions``; every output listed in ``ModelStructure/Outputs``.

**Warnings** (advice, exit code unaffected): what our own FMUs provide so that other tools
and people can use them well, but the standard leaves optional: a ``DefaultExperiment``;
a description on every variable; a unit on every Real; a ``documentation/index.html``
page; a Linux 64-bit binary (an FMU for other platforms is valid, it just cannot run
here). A valid third-party FMU therefore passes with exit code 0 and a list of warnings.
"""
from __future__ import annotations

import zipfile
from dataclasses import dataclass, field
from pathlib import Path


@dataclass
class Report:
    """``problems``: FMI-standard violations (the exit code); ``warnings``: house-rule advice."""

    problems: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


def check(path: str | Path) -> Report:
    """Problems and warnings of the FMU at ``path``; a file that is not a zip archive raises
    :class:`~cosim.errors.FMUError` (the CLI exits 2)."""
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    path = Path(path)
    if not zipfile.is_zipfile(path):
        from ..errors import FMUError

        raise FMUError(f"{path}: not an FMU: not a zip archive")
    r = Report([f"fmpy: {p}" for p in validate_fmu(str(path))])
    try:
        md = read_model_description(str(path), validate=False)
    except Exception as exc:  # fmpy raises plain exceptions for unreadable archives
        r.problems.append(f"cannot read the model description: {exc}")
        return r
    if md.fmiVersion != "2.0":
        r.problems.append(f"FMI version {md.fmiVersion}, expected 2.0")
    if md.coSimulation is None:
        r.problems.append("no CoSimulation interface")
    if md.defaultExperiment is None:
        r.warnings.append("no DefaultExperiment")
    units = {u.name for u in md.unitDefinitions}
    listed = {u.variable.name for u in md.outputs}
    for v in md.modelVariables:
        if not v.description:
            r.warnings.append(f"{v.name}: no description")
        if v.type == "Real":
            if not v.unit and not (v.declaredType and v.declaredType.unit):
                r.warnings.append(f"{v.name}: Real without a unit")
            elif v.unit and v.unit not in units:
                r.problems.append(f"{v.name}: unit {v.unit!r} not in UnitDefinitions")
        if v.causality == "output" and v.name not in listed:
            r.problems.append(f"{v.name}: output missing from ModelStructure/Outputs")
    with zipfile.ZipFile(path) as z:
        names = set(z.namelist())
    if "documentation/index.html" not in names:
        r.warnings.append("no documentation/index.html")
    if md.coSimulation is not None and f"binaries/linux64/{md.coSimulation.modelIdentifier}.so" not in names:
        r.warnings.append(f"no binaries/linux64/{md.coSimulation.modelIdentifier}.so (cannot run on this platform)")
    return r


def validate(path: str | Path) -> list[str]:
    """The FMI-standard problems of the FMU at ``path`` (empty list: valid); see :func:`check` for the advice."""
    return check(path).problems

"""``cosim validate <fmu>``: fmpy's validation plus our checks; exit code = number of problems.

Our checks (what a tool importing the FMU needs from us): FMI 2.0 co-simulation; a
``DefaultExperiment``; every variable has a description; every Real has a unit that is
defined in ``UnitDefinitions``; every output is listed in ``ModelStructure/Outputs``;
a ``documentation/index.html`` page; a Linux 64-bit binary.
"""
from __future__ import annotations

import zipfile
from pathlib import Path


def validate(path: str | Path) -> list[str]:
    """All problems of the FMU at ``path`` (empty list: valid)."""
    from fmpy import read_model_description
    from fmpy.validation import validate_fmu

    path = Path(path)
    if not zipfile.is_zipfile(path):
        from .errors import FMUError

        raise FMUError(f"{path}: not an FMU: not a zip archive")
    problems = [f"fmpy: {p}" for p in validate_fmu(str(path))]
    try:
        md = read_model_description(str(path), validate=False)
    except Exception as exc:  # fmpy raises plain exceptions for unreadable archives
        return problems + [f"cannot read the model description: {exc}"]
    if md.fmiVersion != "2.0":
        problems.append(f"FMI version {md.fmiVersion}, expected 2.0")
    if md.coSimulation is None:
        problems.append("no CoSimulation interface")
    if md.defaultExperiment is None:
        problems.append("no DefaultExperiment")
    units = {u.name for u in md.unitDefinitions}
    listed = {u.variable.name for u in md.outputs}
    for v in md.modelVariables:
        if not v.description:
            problems.append(f"{v.name}: no description")
        if v.type == "Real":
            if not v.unit and not (v.declaredType and v.declaredType.unit):
                problems.append(f"{v.name}: Real without a unit")
            elif v.unit and v.unit not in units:
                problems.append(f"{v.name}: unit {v.unit!r} not in UnitDefinitions")
        if v.causality == "output" and v.name not in listed:
            problems.append(f"{v.name}: output missing from ModelStructure/Outputs")
    with zipfile.ZipFile(path) as z:
        names = set(z.namelist())
    if "documentation/index.html" not in names:
        problems.append("no documentation/index.html")
    if md.coSimulation is not None and f"binaries/linux64/{md.coSimulation.modelIdentifier}.so" not in names:
        problems.append(f"no binaries/linux64/{md.coSimulation.modelIdentifier}.so")
    return problems

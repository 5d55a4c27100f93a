"""``cosim validate``: zero problems for our FMUs; problems counted in the exit code for a poor one."""
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from cosim.engine.validate import check, validate

OURS = ["Road", "QuarterTruck", "ControllableDamper", "PassiveDamper", "Controller", "WhiteboxDamper", "Rig"]


@pytest.mark.parametrize("name", OURS)
def test_our_fmus_have_no_problems(fmu_dir, name):
    rep = check(fmu_dir / f"{name}.fmu")
    assert rep.problems == [] and rep.warnings == []  # ours keep the house rules too


def test_problems_are_counted_in_the_exit_code(fmu_dir, tmp_path):
    src = fmu_dir / "PassiveDamper.fmu"
    bad = tmp_path / "PassiveDamper.fmu"
    with zipfile.ZipFile(src) as zi, zipfile.ZipFile(bad, "w") as zo:
        for item in zi.infolist():
            data = zi.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = data.replace(b' unit="N"', b"").replace(b'description="Multiplier of the table force"', b"")
                data = data.replace(b' unit="m/s"', b' unit="furlong/fortnight"', 1)  # an undefined unit
            if item.filename != "documentation/index.html":
                zo.writestr(item, data)
    rep = check(bad)
    # house rules are advice; an undefined unit breaks the standard
    assert "F: Real without a unit" in rep.warnings and "scale: no description" in rep.warnings
    assert "no documentation/index.html" in rep.warnings
    assert any("unit 'furlong/fortnight' not in UnitDefinitions" in p for p in rep.problems)
    assert not any("description" in p or "documentation" in p or "without a unit" in p for p in rep.problems)
    assert validate(bad) == rep.problems
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "validate", str(bad)], capture_output=True, text=True)
    n = len(rep.problems)
    assert p.returncode == n and f"{n} problem{'s' if n != 1 else ''} (FMI standard), {len(rep.warnings)} warnings" in p.stdout
    assert "PassiveDamper.fmu: warning: no documentation/index.html" in p.stdout
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "validate", "Controller"], capture_output=True, text=True)
    assert p.returncode == 0 and "0 problems (FMI standard), 0 warnings" in p.stdout


@pytest.mark.parametrize("name", ["Chassis", "Wheel"])
def test_valid_third_party_fmus_pass_with_warnings_only(name):
    """OSP's quarter-truck FMUs (libcosim test data): valid FMI 2.0, but no units, descriptions, docs page."""
    fmu = Path(__file__).parent / "data" / "osp_quarter_truck" / f"{name}.fmu"
    rep = check(fmu)
    assert rep.problems == []
    assert "no documentation/index.html" in rep.warnings and "velocity: Real without a unit" in rep.warnings
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "validate", str(fmu)], capture_output=True, text=True)
    assert p.returncode == 0 and "0 problems (FMI standard)" in p.stdout

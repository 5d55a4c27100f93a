"""``cosim validate``: zero problems for our FMUs; problems counted in the exit code for a poor one."""
import subprocess
import sys
import zipfile

import pytest

from cosim.validate import validate

OURS = ["Road", "QuarterTruck", "ControllableDamper", "PassiveDamper", "Controller", "WhiteboxDamper", "Rig"]


@pytest.mark.parametrize("name", OURS)
def test_our_fmus_have_no_problems(fmu_dir, name):
    assert validate(fmu_dir / f"{name}.fmu") == []


def test_problems_are_counted_in_the_exit_code(fmu_dir, tmp_path):
    src = fmu_dir / "PassiveDamper.fmu"
    bad = tmp_path / "PassiveDamper.fmu"
    with zipfile.ZipFile(src) as zi, zipfile.ZipFile(bad, "w") as zo:
        for item in zi.infolist():
            data = zi.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = data.replace(b' unit="N"', b"").replace(b'description="Multiplier of the table force"', b"")
            if item.filename != "documentation/index.html":
                zo.writestr(item, data)
    probs = validate(bad)
    assert "F: Real without a unit" in probs and "scale: no description" in probs
    assert "no documentation/index.html" in probs
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "validate", str(bad)], capture_output=True, text=True)
    assert p.returncode == len(probs) and f"{len(probs)} problems" in p.stdout
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "validate", "Controller"], capture_output=True, text=True)
    assert p.returncode == 0 and "0 problems" in p.stdout

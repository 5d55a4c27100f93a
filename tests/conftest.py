"""Shared fixtures: the built FMUs, a test-time FMU, and scenario helpers."""
from __future__ import annotations

import sys
from pathlib import Path

import pytest
# Import the real pythonfmu before any FMU is loaded: loading one of our FMUs puts its
# resources folder (which embeds a copy of pythonfmu without the binaries) on sys.path.
from pythonfmu import FmuBuilder  # noqa: F401

ROOT = Path(__file__).resolve().parents[1]
FMU_DIR = ROOT / "build" / "fmus"
sys.path.insert(0, str(ROOT / "fmus"))


@pytest.fixture(scope="session")
def fmu_dir() -> Path:
    names = ["Road", "QuarterTruck", "ControllableDamper", "PassiveDamper", "Controller"]
    missing = [n for n in names if not (FMU_DIR / f"{n}.fmu").is_file()]
    if missing:
        pytest.fail(f"FMUs not built: {missing}; run 'make fmus' (make test does it)")
    return FMU_DIR


@pytest.fixture(scope="session")
def testode_fmu(tmp_path_factory) -> Path:
    """Build tests/fmus/testode_slave.py into a session temp dir (with our model-description completion)."""
    import importlib
    import io
    import zipfile

    from pythonfmu import FmuBuilder

    import build as fmu_build

    sys.path.insert(0, str(ROOT / "tests" / "fmus"))
    dest = tmp_path_factory.mktemp("testfmus")
    fmu = Path(FmuBuilder.build_FMU(ROOT / "tests" / "fmus" / "testode_slave.py", dest=dest / "TestODE.fmu",
                                   project_files=[ROOT / "fmus" / "cosim_slave.py"]))
    cls = getattr(importlib.import_module("testode_slave"), "TestODE")
    with zipfile.ZipFile(fmu) as z:
        items = {i.filename: z.read(i.filename) for i in z.infolist()}
    items["modelDescription.xml"] = fmu_build.complete_model_description(items["modelDescription.xml"], cls)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for k, v in items.items():
            z.writestr(k, v)
    fmu.write_bytes(buf.getvalue())
    return fmu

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


def shared_dir() -> Path:
    """The project's shared/ folder: $COSIM_SHARED, else ``shared/`` beside the repository."""
    import os

    for d in (os.environ.get("COSIM_SHARED"), ROOT.parent / "shared"):
        if d and (Path(d) / "data").is_dir():
            return Path(d)
    raise FileNotFoundError(f"shared/ not found: set COSIM_SHARED or put it at {ROOT.parent / 'shared'}")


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
    import build as fmu_build

    dest = tmp_path_factory.mktemp("testfmus")
    fmu = fmu_build.build_script(ROOT / "tests" / "fmus" / "testode_slave.py", "TestODE", dest)
    return fmu

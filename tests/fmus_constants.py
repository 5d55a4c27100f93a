"""The controller FMU's pinned ultimate point (importing the slave module needs pythonfmu only)."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "fmus"))
from controller_slave import G0_NOMINAL as G0, T0_NOMINAL as T0  # noqa: E402,F401

"""``cosim report study`` end to end: every table and figure, and the study's model ordering."""
import json
import re

import pytest

from cosim.report import study_report


@pytest.fixture(scope="module")
def report(tmp_path_factory, fmu_dir):
    out = tmp_path_factory.mktemp("report")
    study_report(out, progress=lambda m: None)
    return out


def test_report_has_every_table_and_figure(report):
    text = (report / "report.md").read_text()
    for head in ("## Passive reference", "## Tracking error RMS_comp", "## Ziegler-Nichols tuning only",
                 "## Driver acceleration, controlled against passive", "Simulated VDA test", "Warming of a linear",
                 "Least-squares fit [44]", "Automated Ziegler-Nichols", "## Why our numbers differ"):
        assert head in text, head
    for img in re.findall(r"!\[[^\]]*\]\((figures/[^)]+)\)", text):
        assert (report / img).stat().st_size > 10_000, img


def test_tracking_error_ordered_as_in_the_study(report):
    """Study: minimal < nominal < maximal on every road (177 < 266 < 711 N on the stochastic road)."""
    rc = json.loads((report / "report.json").read_text())["rms_comp"]
    for road in ("brick", "hump", "stochastic"):
        assert rc[f"{road}_minimal"] < rc[f"{road}_nominal"] < rc[f"{road}_maximal"], road

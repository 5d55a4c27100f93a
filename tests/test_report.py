"""``cosim report study`` end to end (quick mode: 2-s controlled runs): every table, figure and conclusion,
and report.json in the shape the issue fixes. The full comparison is ``make report`` (about 7 min)."""
import json
import re

import pytest

from cosim.workflows.report import MODELS, ROADS, study_report


@pytest.fixture(scope="module")
def report(tmp_path_factory, fmu_dir):
    out = tmp_path_factory.mktemp("report")
    study_report(out, progress=lambda m: None, quick=True)
    return out


def test_report_has_every_table_and_figure(report):
    text = (report / "report.md").read_text()
    for head in ("## Passive reference", "## Tracking error RMS_comp", "## Ziegler-Nichols tuning only",
                 "## Driver view: fast against slow damper", "Simulated VDA test", "Warming of a linear",
                 "Least-squares fit [44]", "Automated Ziegler-Nichols", "## The study's conclusions, one row each",
                 "## Why our numbers differ"):
        assert head in text, head
    for img in re.findall(r"!\[[^\]]*\]\((figures/[^)]+)\)", text):
        assert (report / img).stat().st_size > 10_000, img


def test_report_json_shape(report):
    d = json.loads((report / "report.json").read_text())
    t = d["tables"]
    assert set(t) >= {"rms_comp", "rms_force", "rms_driver", "zn_only"}
    for road in ROADS:
        for m in MODELS:
            cell = t["rms_comp"][road][m]
            assert set(cell) == {"ours", "study"} and cell["ours"] > 0 and cell["study"] > 0
        assert set(t["rms_force"][road]) == {"ours", "study"}
    assert set(t["zn_only"]["stochastic"]) == set(MODELS)
    ids = {c["id"] for c in d["conclusions"]}
    assert ids >= {"minimal_best_maximal_worst", "first_order_vs_second_order", "optimised_20pct_better_than_zn",
                   "lag_compensation_0_3ms", "fast_vs_slow_driver", "overshoot_at_sign_change", "low_velocity"}
    for c in d["conclusions"]:
        assert c["reproduced"] in ("yes", "no", "partly") and c["study"] and c["ours"] and c["reason"], c


def test_no_typed_numbers_in_the_prose(report):
    """The prose numbers that were once typed by hand are now computed (vehicle modes, white-box blow-off)."""
    from cosim.workflows.report import vehicle_modes
    from models.whitebox import A_ANN, WhiteboxParams

    text = (report / "report.md").read_text()
    f = vehicle_modes()
    assert f"{f[0]:.2f} Hz / {f[1]:.1f} Hz" in text
    assert f"{A_ANN * WhiteboxParams().p_b:.0f} N and {A_ANN * WhiteboxParams().p_r:.0f} N" in text

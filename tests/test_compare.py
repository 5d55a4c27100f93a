"""cosim compare / cosim.compare: passive against controlled in one command (issue 36, item 3)."""
from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import cosim
from cosim.comparison import CompareError

ROOT = Path(__file__).resolve().parents[1]
HUMP = str(ROOT / "scenarios" / "hump_passive.yaml")


@pytest.fixture(scope="module")
def two(fmu_dir, tmp_path_factory):
    d = tmp_path_factory.mktemp("cmp")
    a = cosim.run(HUMP, stop=1.6, out=d / "passive")
    b = cosim.run(HUMP, stop=1.6, set={"damper.scale": 1.5}, out=d / "stiffer")
    return d, a, b


def test_the_table_holds_each_metric_and_signal_with_units_and_deltas(two, tmp_path):
    d, a, b = two
    cmp = cosim.compare([d / "passive", d / "stiffer"], out=tmp_path / "c")
    assert cmp.labels == ["passive", "stiffer"]
    row = cmp["rms_F_d"]
    assert row.unit == "N" and row.values == [float(a.metrics["rms_F_d"]), float(b.metrics["rms_F_d"])]
    assert row.delta[0] == pytest.approx(row.values[1] - row.values[0], rel=1e-15)
    assert row.delta_pct[0] == pytest.approx(100 * row.delta[0] / row.values[0], rel=1e-12)
    rq = cmp["max_abs(vehicle.q)"]  # computed from the data, not copied from the summary
    # the folder holds the CSV at 8 significant digits: half a unit in the 8th digit is 5e-8 relative
    assert rq.unit == "m" and rq.values[0] == pytest.approx(float(np.max(np.abs(a["vehicle.q"]))), rel=5e-8)
    assert cmp["rms(vehicle.F_tire)"].unit == "N"
    assert cmp["rms(damper.F)"].values[1] > cmp["rms(damper.F)"].values[0]  # a stiffer damper, more force
    with (tmp_path / "c" / "compare.csv").open() as fh:
        rows = list(csv.reader(fh))
    assert rows[0][:4] == ["quantity", "unit", "passive [unit]", "stiffer [unit]"]
    assert rows[0][4] == "delta stiffer - passive [unit]" and rows[0][5] == "delta % stiffer [%]"
    j = json.loads((tmp_path / "c" / "compare.json").read_text())
    assert j["reference"] == "passive" and j["runs"][1]["run_id"] == b.metadata["run_id"]
    for n in ("compare_time.png", "compare_psd.png", "compare_fv.png"):
        assert (tmp_path / "c" / n).stat().st_size > 10_000


def test_compare_refuses_one_run_and_an_unfinished_folder(two, tmp_path):
    from cosim.engine.runfolder import ResultsError, RunFolder

    d, _, _ = two
    with pytest.raises(CompareError, match=r"needs at least two runs, got 1"):
        cosim.compare([d / "passive"])
    with RunFolder.begin(tmp_path / "half"):
        pass
    with pytest.raises(ResultsError, match=r"never finished"):
        cosim.compare([d / "passive", tmp_path / "half"])


def test_the_command_prints_the_table(two, tmp_path):
    d, _, _ = two
    r = subprocess.run([sys.executable, "-m", "cosim", "compare", d / "passive", d / "stiffer", "--no-plots",
                        "--out", tmp_path / "o"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "reference  passive" in r.stdout and "rms_F_d" in r.stdout and "% stiffer" in r.stdout
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["compare.csv", "compare.json"]

"""Discrepancy workflow: hidden effects are named, the gap shrinks, nothing spurious is added,
and the real MR-damper data run end to end. The final nrmse comes from re-simulating the written FMU."""
import json
import subprocess
import sys

import numpy as np
import pytest

from cosim.data import DataError, load_rig_data
from cosim.diagnose import diagnose
from cosim.synthetic import make_dataset
from models.effects import CATALOGUE

from conftest import shared_dir

DYKE = shared_dir() / "data" / "dyke-mr-damper" / "dataset.yaml"


def run(tmp_path, effects=(), seed=1, disturbance=None):
    s = make_dataset(tmp_path / "data.csv", effects, seed=seed, disturbance=disturbance)
    return s, diagnose(s.path, tmp_path / "out", progress=lambda m: None)


@pytest.mark.parametrize("effect", list(CATALOGUE))
def test_hidden_effect_is_named_first_and_the_gap_halves(tmp_path, fmu_dir, effect):
    """Randomised parameters (seeded draw), 1 % noise, random stroke and voltage steps."""
    s, rep = run(tmp_path, (effect,), seed=1 + list(CATALOGUE).index(effect))
    assert rep["effects_added"][:1] == [effect], (rep["effects_added"], s.truth)
    assert rep["final"]["nrmse"] <= 0.5 * rep["baseline"]["nrmse"]
    assert rep["final"]["from"] == "re-simulation of damper_calibrated.fmu"
    assert not rep["unexplained"]
    assert (tmp_path / "out" / "damper_calibrated.fmu").is_file()
    assert set(rep["steps"][0]["parameters"]) == {p[0] for p in CATALOGUE[effect]}


def test_no_hidden_effect_adds_nothing(tmp_path, fmu_dir):
    _, rep = run(tmp_path, (), seed=11)
    assert rep["effects_added"] == []
    assert rep["final"]["nrmse"] < 0.02  # the 1 % noise, with fitting error well below it
    assert not rep["unexplained"]


def test_two_hidden_effects_are_both_named(tmp_path, fmu_dir):
    _, rep = run(tmp_path, ("gas_spring", "hysteresis"), seed=12)
    assert set(rep["effects_added"]) == {"gas_spring", "hysteresis"}
    assert rep["final"]["nrmse"] <= 0.5 * rep["baseline"]["nrmse"]


def test_disturbance_outside_the_catalogue_is_reported_unexplained(tmp_path, fmu_dir):
    _, rep = run(tmp_path, (), seed=13, disturbance="sine")
    assert rep["effects_added"] == []
    assert rep["unexplained"] is True
    assert any(abs(f - 13.0) < 1.0 for f in rep["final"]["localisation"]["psd_peaks_hz"][:2])


def test_real_mr_damper_data_end_to_end(tmp_path, fmu_dir):
    """Dyke MR damper (NEES-2012-1158, DOI 10.4231/D3V11VM6X) from its dataset card."""
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "diagnose", str(DYKE), "--out", str(tmp_path), "--quiet"],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    rep = json.loads((tmp_path / "report.json").read_text())
    assert rep["effects_added"], "no effect named on the real data"
    assert rep["final"]["nrmse"] <= 0.75 * rep["baseline"]["nrmse"]  # shrink by at least 25 %
    for f in rep["figures"]:
        assert (tmp_path / f).stat().st_size > 5000
    text = (tmp_path / "report.md").read_text()
    assert "explains it best" in text and "damper_calibrated.fmu" in text


def test_data_errors_name_column_and_row(tmp_path):
    good = "time,displacement,velocity,voltage,force\n0,0,0,0,0\n0.001,0,0,0,1\n0.002,0,0,0,2\n"
    (tmp_path / "a.csv").write_text(good.replace("force", "forse"))
    with pytest.raises(DataError, match=r"a.csv: missing column for force \(expected 'force'"):
        load_rig_data(tmp_path / "a.csv")
    (tmp_path / "b.csv").write_text(good.replace("0.002,0,0,0,2", "0.0005,0,0,0,2"))
    with pytest.raises(DataError, match=r"b.csv: time is not increasing at row 4"):
        load_rig_data(tmp_path / "b.csv")
    (tmp_path / "c.csv").write_text(good.replace("0.001,0,0,0,1", "0.001,0,nan,0,1"))
    with pytest.raises(DataError, match=r"c.csv: column 'velocity' \(velocity\) has a missing or non-numeric value at row 3"):
        load_rig_data(tmp_path / "c.csv")
    card = tmp_path / "card.yaml"
    card.write_text("file: a2.csv\ncolumns: {time: t, displacement: d, velocity: v, voltage: u, force: f}\n"
                    "units: {time: s, displacement: furlongs_per_bar, velocity: m/s, voltage: V, force: N}\n")
    (tmp_path / "a2.csv").write_text("t,d,v,u,f\n0,0,0,0,0\n0.001,0,0,0,1\n")
    with pytest.raises(DataError, match=r"unit 'furlongs_per_bar' of displacement \(column 'd'\) is unknown"):
        load_rig_data(card)
    card.write_text(card.read_text().replace("furlongs_per_bar", "kg"))
    with pytest.raises(DataError, match=r"unit 'kg' of displacement .* not convertible to m"):
        load_rig_data(card)


def test_dataset_card_converts_units():
    d = load_rig_data(DYKE)
    raw = np.genfromtxt(DYKE.parent / "ranran_50.csv", delimiter=",", skip_header=1, max_rows=3)
    assert d.q[1] == pytest.approx(raw[1, 2] / 100)  # D in cm
    assert d.v[1] == pytest.approx(raw[1, 5] / 100)  # V in cm/s
    assert d.F[1] == pytest.approx(raw[1, 6])

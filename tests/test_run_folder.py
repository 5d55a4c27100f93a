"""A run's folder is one unit with provenance (issue 33, findings 2, 3, 5 and the security item 1 of issue 38).

Each test reproduces a way the folder used to load as valid while stale, mixed, truncated or
unfinished, or lost a finished result; each fails on the code before ``cosim.engine.runfolder``.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import cosim
from cosim.engine.runfolder import ResultsError, RunFolder

ROOT = Path(__file__).resolve().parents[1]
HUMP = str(ROOT / "scenarios" / "hump_passive.yaml")
CLI = [sys.executable, "-m", "cosim"]


def cli(*args, cwd=None, **kw):
    return subprocess.run(CLI + [str(a) for a in args], capture_output=True, text=True, cwd=cwd, **kw)


def rows(folder: Path) -> int:
    return (folder / "results.csv").read_text().count("\n") - 1


def test_a_rerun_replaces_the_earlier_runs_files(fmu_dir, tmp_path):
    """The issue's case: a Parquet run at stop 0.3, then a CSV run at stop 0.6 into the same folder.
    Before, read_results preferred the stale results.parquet (301 rows) and paired it with the new summary."""
    out = tmp_path / "o"
    cosim.run(HUMP, stop=0.3, out=out, format="parquet")
    cosim.run(HUMP, stop=0.6, set={"damper.scale": 2.0}, out=out)
    assert not (out / "results.parquet").exists()
    back = cosim.read_results(out)
    assert len(back.time) == 601 and back.metadata["stop"] == 0.6
    assert back.metadata["components"]["damper"]["parameters"]["scale"] == 2.0
    m = json.loads((out / "manifest.json").read_text())
    assert m["status"] == "ok" and m["rows"] == 601 and set(m["files"]) == {"results.csv", "summary.json"}
    assert m["run_id"] == back.metadata["run_id"] and m["identity"]["sha256"] == back.metadata["identity"]["sha256"]


def test_a_stale_results_file_beside_the_manifest_is_refused(fmu_dir, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    cosim.run(HUMP, stop=0.3, out=a, format="parquet")
    cosim.run(HUMP, stop=0.6, out=b)
    (b / "results.parquet").write_bytes((a / "results.parquet").read_bytes())
    with pytest.raises(ResultsError, match=r"results.parquet: not part of run [0-9a-f]{12} .*mixes two runs"):
        cosim.read_results(b)


def test_a_truncated_or_edited_file_is_refused(fmu_dir, tmp_path):
    out = tmp_path / "o"
    cosim.run(HUMP, stop=0.3, out=out)
    text = (out / "results.csv").read_text()
    (out / "results.csv").write_text(text[: len(text) // 2].rsplit("\n", 1)[0] + "\n")  # whole rows: loadtxt took it
    with pytest.raises(ResultsError, match=r"results.csv: \d+ bytes, run [0-9a-f]{12} wrote \d+ \(truncated"):
        cosim.read_results(out)
    (out / "results.csv").write_text(text)
    s = json.loads((out / "summary.json").read_text())
    s["metadata"]["stop"] = 6.0  # what a stale or edited summary claims
    (out / "summary.json").write_text(json.dumps(s, indent=2))
    with pytest.raises(ResultsError, match=r"summary.json: .*(changed since|truncated or changed)"):
        cosim.read_results(out)


def test_a_summary_of_another_run_is_refused_even_with_a_matching_manifest(fmu_dir, tmp_path):
    """Copying a whole other folder's summary and manifest beside this data: the data's hash gives it away."""
    a, b = tmp_path / "a", tmp_path / "b"
    cosim.run(HUMP, stop=1.3, out=a)  # the hump is reached at t = 1 s: the damper force differs after it
    cosim.run(HUMP, stop=1.3, set={"damper.scale": 2.0}, out=b)
    for n in ("summary.json", "manifest.json"):
        (b / n).write_bytes((a / n).read_bytes())
    with pytest.raises(ResultsError, match=r"results.csv: (changed since run|\d+ bytes, run [0-9a-f]{12} wrote)"):
        cosim.read_results(b)


def test_a_killed_run_leaves_the_folder_marked_unfinished(fmu_dir, tmp_path):
    """SIGKILL during a rerun into a finished folder: before, the old 'ok' folder stayed, unmarked."""
    out = tmp_path / "o"
    cosim.run(HUMP, stop=0.3, out=out)
    p = subprocess.Popen(CLI + ["run", HUMP, "--out", str(out), "--stop", "600", "-q"], stderr=subprocess.PIPE)
    deadline = time.time() + 60
    while time.time() < deadline:  # the new run has begun once its manifest says running
        try:
            if json.loads((out / "manifest.json").read_text())["status"] == "running":
                break
        except (OSError, ValueError, KeyError):
            pass
        time.sleep(0.05)
    else:
        pytest.fail("the second run never marked its folder")
    with pytest.raises(ResultsError, match=r"still being written"):
        cosim.read_results(out)
    p.kill()
    p.wait()
    assert not (out / "results.csv").exists()  # the earlier run's data went when the new run began
    with pytest.raises(ResultsError, match=r"run [0-9a-f]{12} started .* never finished \(killed or crashed"):
        cosim.read_results(out)
    r = cli("plot", out)
    assert r.returncode == 2 and "never finished" in r.stderr and "Traceback" not in r.stderr


def test_a_second_run_into_a_busy_folder_is_refused(fmu_dir, tmp_path):
    out = tmp_path / "o"
    with RunFolder.begin(out):
        r = cli("run", HUMP, "--out", out, "--stop", "0.1", "-q")
    assert r.returncode == 2 and "another cosim run is writing into this folder now" in r.stderr
    assert "Traceback" not in r.stderr


def test_old_plots_go_with_the_run_that_drew_them(fmu_dir, tmp_path):
    out = tmp_path / "o"
    r = cli("run", HUMP, "--out", out, "--stop", "1.5", "--plots", "-q")
    assert r.returncode in (0, 1), r.stderr  # 1: an expect: bound of the 8 s run failed on a short one
    assert (out / "force_velocity.png").is_file()
    assert "force_velocity.png" in json.loads((out / "manifest.json").read_text())["plots"]
    r = cli("run", HUMP, "--out", out, "--stop", "0.4")
    assert r.returncode in (0, 1), r.stderr
    assert not list(out.glob("*.png")), list(out.glob("*.png"))
    assert "held run" in r.stderr and "its files are replaced" in r.stderr  # not silent


def test_sigterm_while_writing_keeps_the_finished_result(fmu_dir, tmp_path):
    """SIGTERM as the results are being written: the write completes, then exit 143 (before: the temporary file
    was removed and the folder left empty)."""
    out = tmp_path / "o"
    for attempt in range(4):  # the writing window is short: catch its temporary file
        p = subprocess.Popen(CLI + ["run", HUMP, "--out", str(out), "--stop", str(8 * (attempt + 1)),
                                    "--set", "experiment.step=0.0005", "-q", "--precision", "17"],
                             stderr=subprocess.PIPE, text=True)
        sent = False
        while p.poll() is None:
            if any(out.glob(".results.csv.*.tmp")):
                p.send_signal(signal.SIGTERM)
                sent = True
                break
            time.sleep(0.0005)
        err = p.communicate()[1]
        if sent:
            break
    else:
        pytest.skip("the write finished before its temporary file was seen in 4 tries")  # pragma: no cover
    assert p.returncode == 143, err
    back = cosim.read_results(out)  # complete and proven
    assert back.metadata["status"] == "ok" and back.metadata["n_steps"] == back.metadata["steps_done"]
    assert len(back.time) == round(back.metadata["stop"] / back.metadata["record_interval"]) + 1
    assert "Traceback" not in err


def test_summary_is_strict_json(fmu_dir, tmp_path):
    """A non-finite number in a summary is ``null`` (before, a bare NaN: not JSON)."""
    r = cosim.run(HUMP, stop=0.2)
    r.run.metrics["rms_F_d"] = float("nan")
    r.run.metadata["extra"] = [float("inf"), np.float64("nan")]
    r.write(tmp_path / "o")

    def refuse(c):
        raise ValueError(f"non-JSON constant {c}")

    s = json.loads((tmp_path / "o" / "summary.json").read_text(), parse_constant=refuse)
    assert s["metrics"]["rms_F_d"]["value"] is None and s["metadata"]["extra"] == [None, None]
    back = cosim.read_results(tmp_path / "o")
    assert np.isnan(float(back.metrics["rms_F_d"]))


def test_api_checks_format_before_the_run(fmu_dir, tmp_path, monkeypatch):
    import cosim.engine.master as master

    def never(*a, **k):
        raise AssertionError("simulated before the format was checked")

    monkeypatch.setattr(master, "simulate", never)
    with pytest.raises(ValueError, match=r"format: must be one of csv, parquet, mat, got xlsx"):
        cosim.run(HUMP, stop=0.1, out=tmp_path / "o", format="xlsx")
    with pytest.raises(ValueError, match=r"precision: must be 1..17 significant digits, got 0"):
        cosim.run(HUMP, stop=0.1, out=tmp_path / "o", precision=0)
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("name", ["../../escaped", "/tmp/abs", "a/b", "..", ".hidden"])
def test_scenario_name_cannot_choose_a_folder_outside_results(fmu_dir, tmp_path, name):
    text = Path(HUMP).read_text().replace("name: hump_passive", f"name: {json.dumps(name)}")
    (tmp_path / "w").mkdir()
    f = tmp_path / "w" / "n.yaml"
    f.write_text(text)
    r = cli("run", f, "-q", "--stop", "0.1", cwd=tmp_path / "w")
    assert r.returncode == 2, r.stderr
    assert f"{f}: name: " in r.stderr and "use a plain name, or give the folder with --out" in r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["w"] and sorted(p.name for p in (tmp_path / "w").iterdir()) == ["n.yaml"]
    assert not Path("/tmp/abs").exists() or name != "/tmp/abs"


def test_reference_must_be_a_complete_ok_run(fmu_dir, tmp_path):
    ref = tmp_path / "ref"
    with RunFolder.begin(ref):
        pass  # a run that never finished
    r = cli("run", HUMP, "--out", tmp_path / "o", "--stop", "0.1", "--plots", "--reference", ref, "-q")
    assert r.returncode == 2 and "--reference" in r.stderr and "never finished" in r.stderr
    assert not (tmp_path / "o" / "results.csv").exists()  # refused before t=0

"""Tidy edges of the command line and the FMU loader (issue 38, items 4, 8 and 9); each failed before."""
from __future__ import annotations

import os
import subprocess
import sys
import threading
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HUMP = str(ROOT / "scenarios" / "hump_passive.yaml")
CLI = [sys.executable, "-m", "cosim"]


def cli(*args, **kw):
    return subprocess.run(CLI + [str(a) for a in args], capture_output=True, text=True, timeout=120, **kw)


def test_a_fifo_or_a_device_as_the_scenario_is_refused_at_once(tmp_path):
    """Before, a FIFO blocked forever and /dev/zero was read until memory ran out."""
    fifo = tmp_path / "s.yaml"
    os.mkfifo(fifo)
    r = cli("run", fifo, "-q")
    assert r.returncode == 2 and f"{fifo}: is a FIFO, not a scenario file" in r.stderr
    r = cli("run", "/dev/zero", "-q")
    assert r.returncode == 2 and "/dev/zero: is a device, not a scenario file" in r.stderr
    assert "Traceback" not in r.stderr


def test_an_over_long_out_is_a_usage_error(fmu_dir, tmp_path):
    out = tmp_path / ("a" * 300)
    r = cli("run", HUMP, "-q", "--stop", "0.1", "--out", out)
    assert r.returncode == 2 and "cannot write there: File name too long" in r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr) < 400  # the path is shortened in the message


def test_cosim_info_on_an_fmu_without_variables(tmp_path):
    md = ('<?xml version="1.0" encoding="UTF-8"?>\n<fmiModelDescription fmiVersion="2.0" modelName="Empty" '
          'guid="{1234}"><CoSimulation modelIdentifier="Empty"/><ModelVariables/><ModelStructure/>'
          '</fmiModelDescription>\n')
    fmu = tmp_path / "Empty.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.writestr("modelDescription.xml", md)
    r = cli("info", fmu)
    assert r.returncode == 0 and "no variables" in r.stdout and "Traceback" not in r.stderr


def test_two_threads_extract_an_fmu_once(fmu_dir, tmp_path, monkeypatch):
    """A cache race: two threads extracting at once each made a folder; one was never removed."""
    from cosim.engine import fmu as fmu_mod

    monkeypatch.setenv(fmu_mod.EXTRACT_ROOT_ENV, str(tmp_path))
    monkeypatch.setattr(fmu_mod, "_EXTRACTED", {})
    copy = tmp_path / "Road.fmu"
    copy.write_bytes((fmu_dir / "Road.fmu").read_bytes())
    got, barrier = [], threading.Barrier(4)

    def worker():
        barrier.wait()
        got.append(fmu_mod.extracted_dir(copy))

    ts = [threading.Thread(target=worker) for _ in range(4)]
    [t.start() for t in ts]
    [t.join() for t in ts]
    assert len(set(got)) == 1
    assert sorted(p.name for p in tmp_path.iterdir() if p.is_dir()) == [Path(got[0]).name]


def test_a_failed_extraction_leaves_no_folder(tmp_path, monkeypatch):
    from cosim.engine import fmu as fmu_mod
    from cosim.errors import FMUError

    root = tmp_path / "root"
    root.mkdir()
    monkeypatch.setenv(fmu_mod.EXTRACT_ROOT_ENV, str(root))
    bad = tmp_path / "Bad.fmu"
    with zipfile.ZipFile(bad, "w") as z:
        z.writestr("modelDescription.xml", "<fmiModelDescription/>")
        z.writestr("binaries/linux64/Bad.so", b"\0" * 1000)
    raw = bytearray(bad.read_bytes())
    i = raw.find(b"\0" * 100)  # corrupt the stored member's data: its CRC check fails on extraction
    raw[i:i + 4] = b"XXXX"
    bad.write_bytes(bytes(raw))
    with pytest.raises(FMUError, match=r"Bad.fmu: cannot extract: BadZipFile"):
        fmu_mod.extracted_dir(bad)
    assert list(root.iterdir()) == []


def test_ssp_runs_from_any_case_a_folder_or_its_ssd_and_names_the_archive(fmu_dir, tmp_path):
    """``X.SSP`` was read as YAML, a folder said 'Is a directory', and summary.json named the FMUs by their
    deleted temporary paths."""
    import json

    ssp = tmp_path / "H.SSP"
    r = cli("export-ssp", ROOT / "scenarios" / "hump_passive.yaml", "-o", ssp)
    assert r.returncode == 0, r.stderr
    r = cli("run", ssp, "-q", "--stop", "0.2", "--out", tmp_path / "a")
    assert r.returncode in (0, 1), r.stderr
    md = json.loads((tmp_path / "a" / "summary.json").read_text())["metadata"]
    assert md["file"] == str(ssp) and md["components"]["road"]["fmu"] == f"{ssp}!/resources/Road.fmu"
    assert len(md["components"]["road"]["fmu_sha256"]) == 64
    unz = tmp_path / "unz"
    with zipfile.ZipFile(ssp) as z:
        z.extractall(unz)
    for src in (unz, unz / "SystemStructure.ssd"):
        r = cli("run", src, "-q", "--stop", "0.2", "--out", tmp_path / "b")
        assert r.returncode in (0, 1) and "Traceback" not in r.stderr, r.stderr
    assert sorted(p.name for p in unz.iterdir()) == ["SystemStructure.ssd", "resources"]  # left as it was


def test_an_fmu_that_is_a_zip_bomb_is_refused_before_extraction(tmp_path, monkeypatch):
    """64 MiB of zeros in a 64 kB FMU (ratio about 1000:1, over the 200:1 limit): nothing is written."""
    from cosim.engine import fmu as fmu_mod
    from cosim.errors import FMUError

    root = tmp_path / "root"
    root.mkdir()
    monkeypatch.setenv(fmu_mod.EXTRACT_ROOT_ENV, str(root))
    bomb = tmp_path / "Bomb.fmu"
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", "<fmiModelDescription/>")
        z.writestr("resources/zeros.bin", b"\0" * (64 << 20))
    assert bomb.stat().st_size < 200_000
    with pytest.raises(FMUError, match=r"Bomb.fmu: member 'resources/zeros.bin' .*ratio"):
        fmu_mod.extracted_dir(bomb)
    assert list(root.iterdir()) == []

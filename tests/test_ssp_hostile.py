"""Hostile and rough SSP input (issue 38, items 1, 2, 5, 8, 10; issue 36 item 9): names that are paths, zip
bombs and lying zip headers, upper-case suffixes, unzipped folders and bare .ssd files, duplicate component
names, summed inputs and multi-rate scenarios on export, atomic export."""
import io
import os
import struct
import subprocess
import sys
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

import numpy as np
import pytest

from cosim.engine.master import simulate
from cosim.engine.scenario import load_scenario, parse_scenario_text
from cosim.engine.ssp import (COSIM_NS, MAX_BYTES, NS, export_ssp, import_ssp, is_ssp_source, open_ssp,
                              single_rate_changes)
from cosim.errors import OutputError, ScenarioError

ROOT = Path(__file__).resolve().parents[1]
STOP = 0.05
ZEROS = 8 << 20  # 8 MiB of zeros deflate to about 8 KiB: ratio about 1000:1


@pytest.fixture(scope="module")
def arc(fmu_dir, tmp_path_factory) -> Path:
    return export_ssp(load_scenario(ROOT / "scenarios" / "hump_passive.yaml", overrides={"experiment.stop": STOP}),
                      tmp_path_factory.mktemp("hostile") / "hump.ssp")


def rewrite(src: Path, dst: Path, put: dict | None = None, ssd=None) -> Path:
    """A copy of the archive ``src`` with members replaced or added (``{name: (bytes, compress_type)}``) and
    the .ssd text edited by ``ssd``."""
    put = dict(put or {})
    with zipfile.ZipFile(src) as zi, zipfile.ZipFile(dst, "w") as zo:
        for info in zi.infolist():
            if info.filename in put:
                continue
            data = zi.read(info)
            if ssd is not None and info.filename == "SystemStructure.ssd":
                data = ssd(data.decode()).encode()
            zo.writestr(info, data, compress_type=info.compress_type)
        for name, (data, how) in put.items():
            zo.writestr(name, data, compress_type=how)
    return dst


def lie(path: Path, member: str, file_size: int | None = None, compress_size: int | None = None) -> None:
    """Overwrite the sizes of ``member`` in both its local header and the central directory (a lying header)."""
    b = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as z:
        h, i = z.getinfo(member).header_offset, z.start_dir
    for off, val in ((22, file_size), (18, compress_size)):  # local header: compressed at +18, uncompressed at +22
        if val is not None:
            b[h + off:h + off + 4] = struct.pack("<I", val)
    while b[i:i + 4] == b"PK\x01\x02":  # central directory entries: compressed at +20, uncompressed at +24
        n, e, c = struct.unpack("<HHH", b[i + 28:i + 34])
        if bytes(b[i + 46:i + 46 + n]).decode() == member:
            for off, val in ((24, file_size), (20, compress_size)):
                if val is not None:
                    b[i + off:i + off + 4] = struct.pack("<I", val)
        i += 46 + n + e + c
    path.write_bytes(bytes(b))


def extracted(tmp: Path) -> dict[str, int]:
    return {p.relative_to(tmp).as_posix(): p.stat().st_size for p in tmp.rglob("*") if p.is_file()}


# ----------------------------------------------------------------------------- item 1: the name is a folder name


@pytest.mark.parametrize("raw, safe", [("../../escaped", "escaped"), ("/tmp/abs/evil", "tmp_abs_evil"),
                                       ("a b:c*d", "a_b_c_d"), ("..", "named"), ("...hidden", "hidden"),
                                       ("-rf", "rf"), ("x" * 300, "x" * 100)])
def test_a_name_that_is_a_path_is_sanitised_with_a_warning(arc, tmp_path, raw, safe):
    bad = rewrite(arc, tmp_path / "named.ssp", ssd=lambda t: t.replace('version="1.0" name="hump_passive"',
                                                                         f'version="1.0" name="{raw}"', 1))
    s = import_ssp(bad)
    assert s.name == safe
    shown = raw if len(raw) <= 80 else raw[:77] + "..."  # a long value is not echoed in full
    assert [str(w) for w in s.warnings] == [
        f"{bad}: name: SystemStructureDescription name {shown!r} is not a safe folder name (a path, '..' or characters "
        f"other than letters, digits, _ . -): the scenario is named {safe!r} (default output folder results/{safe})"]
    assert import_ssp(arc).name == "hump_passive" and import_ssp(arc).warnings == []


def test_cli_writes_the_results_of_an_escaping_name_under_results(arc, tmp_path):
    bad = rewrite(arc, tmp_path / "n.ssp", ssd=lambda t: t.replace('name="hump_passive"', 'name="../../escaped"', 1))
    cwd = tmp_path / "a" / "b"
    cwd.mkdir(parents=True)
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(bad), "--quiet", "--stop", "0.01"], cwd=cwd,
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "is not a safe folder name" in p.stderr
    assert (cwd / "results" / "escaped" / "results.csv").is_file()
    assert sorted(x.name for x in (tmp_path / "a").iterdir()) == ["b"]  # nothing written beside the working folder


# ----------------------------------------------------------------------------- item 2: zip bombs, lying headers


def test_a_referenced_bomb_is_refused_from_its_header_before_it_is_written(arc, tmp_path):
    bomb = rewrite(arc, tmp_path / "bomb.ssp", {"resources/PassiveDamper.fmu": (b"\0" * ZEROS, zipfile.ZIP_DEFLATED)})
    assert bomb.stat().st_size < 1.1 * arc.stat().st_size  # small archive, 8 MiB member
    tmp = tmp_path / "x"
    with pytest.raises(ScenarioError, match=r"bomb.ssp: resources/PassiveDamper.fmu: archive member expands from "
                                            r"[\d.]+ KiB to 8 MiB \(ratio \d{3,4}:1, at most 200:1 is extracted\)"):
        import_ssp(bomb, tmp_dir=tmp)
    assert "resources/PassiveDamper.fmu" not in extracted(tmp) and sum(extracted(tmp).values()) < 1 << 20


def test_unreferenced_members_are_not_extracted(arc, tmp_path):
    junk = rewrite(arc, tmp_path / "junk.ssp", {"junk/zeros.bin": (b"\0" * ZEROS, zipfile.ZIP_DEFLATED),
                                                "../outside.txt": (b"x", zipfile.ZIP_STORED)})
    tmp = tmp_path / "x"
    s = import_ssp(junk, tmp_dir=tmp)
    names = set(extracted(tmp))
    assert names == {"SystemStructure.ssd"} | {f"resources/{n}.fmu" for n in ("Road", "QuarterTruck", "PassiveDamper")} \
        | {f"resources/{c}.ssv" for c in s.components if s.components[c].params}
    assert not (tmp_path / "outside.txt").exists()


def test_a_header_declaring_4_gib_is_refused(arc, tmp_path):
    huge = rewrite(arc, tmp_path / "huge.ssp", {"resources/PassiveDamper.fmu": (b"\0" * ZEROS, zipfile.ZIP_DEFLATED)})
    lie(huge, "resources/PassiveDamper.fmu", file_size=0xFFFFFFF0)
    with pytest.raises(ScenarioError, match=r"resources/PassiveDamper.fmu: archive member declares 4 GiB "
                                            r"uncompressed, more than the 1 GiB a member may have"):
        import_ssp(huge)


def test_a_header_understating_the_size_stops_at_the_declared_size(arc, tmp_path):
    """The header says 1000 bytes; the data inflate to 8 MiB. Extraction stops at 1000 bytes (checked while
    writing), the member is refused by name and its partial file removed."""
    small = rewrite(arc, tmp_path / "small.ssp", {"resources/PassiveDamper.fmu": (b"\0" * ZEROS, zipfile.ZIP_DEFLATED)})
    lie(small, "resources/PassiveDamper.fmu", file_size=1000)
    tmp = tmp_path / "x"
    with pytest.raises(ScenarioError, match=r"resources/PassiveDamper.fmu: damaged archive member: Bad CRC-32 .*"
                                            r"\(stopped after \d+ of the 1000 bytes its header declares\)") as ei:
        import_ssp(small, tmp_dir=tmp)
    import re

    assert int(re.search(r"stopped after (\d+) of", str(ei.value))[1]) <= 1000
    assert "resources/PassiveDamper.fmu" not in extracted(tmp)


def test_a_header_overstating_the_compressed_size_is_refused(arc, tmp_path):
    """A compressed size larger than the member's place in the file would let its ratio look harmless."""
    over = rewrite(arc, tmp_path / "over.ssp", {"resources/PassiveDamper.fmu": (b"\0" * ZEROS, zipfile.ZIP_DEFLATED)})
    lie(over, "resources/PassiveDamper.fmu", compress_size=ZEROS)
    with pytest.raises(ScenarioError, match=rf"resources/PassiveDamper.fmu: archive member header declares {ZEROS} "
                                            r"compressed bytes, but only \d+ fit before the next member"):
        import_ssp(over)


def test_the_bytes_actually_inflated_are_counted(arc, tmp_path, monkeypatch):
    """Should a member's stream inflate beyond its header's size (zipfile truncates; another reader might not),
    the count of bytes written stops it."""
    real_open = zipfile.ZipFile.open

    def generous(self, info, *a, **k):
        name = getattr(info, "filename", info)
        if name == "resources/Road.fmu":
            return io.BytesIO(b"\0" * (self.getinfo(name).file_size + (3 << 20)))
        return real_open(self, info, *a, **k)

    monkeypatch.setattr(zipfile.ZipFile, "open", generous)
    tmp = tmp_path / "x"
    with pytest.raises(ScenarioError, match=r"resources/Road.fmu: archive member inflates beyond [\d.]+ KiB \(its "
                                            r"header declares [\d.]+ KiB; 10\d\d MiB of the import's 1 GiB were left\)"):
        import_ssp(arc, tmp_dir=tmp)
    assert "resources/Road.fmu" not in extracted(tmp)


def test_the_total_and_a_bomb_inside_an_fmu_are_limited(arc, fmu_dir, tmp_path):
    with pytest.raises(ScenarioError, match=r"archive member declares 2\d\d KiB uncompressed, more than the 97.7 KiB"):
        import_ssp(arc, max_bytes=100_000)
    with pytest.raises(ScenarioError, match=r"the referenced members declare [\d.]+ KiB in all, more than the "
                                            r"[\d.]+ KiB an import extracts \(largest: 'resources/\w+.fmu'"):
        import_ssp(arc, max_bytes=600_000)
    fmu = io.BytesIO()  # an FMU (stored, not compressed, in the archive) holding 8 MiB of zeros deflated
    with zipfile.ZipFile(fmu_dir / "PassiveDamper.fmu") as zi, zipfile.ZipFile(fmu, "w") as zo:
        for info in zi.infolist():
            zo.writestr(info, zi.read(info))
        zo.writestr("resources/zeros.bin", b"\0" * ZEROS, compress_type=zipfile.ZIP_DEFLATED)
    nested = rewrite(arc, tmp_path / "nested.ssp", {"resources/PassiveDamper.fmu": (fmu.getvalue(), zipfile.ZIP_STORED)})
    with pytest.raises(ScenarioError, match=r"nested.ssp: damper: FMU PassiveDamper.fmu: member 'resources/zeros.bin' "
                                            r"expands from [\d.]+ KiB to 8 MiB \(ratio \d+:1"):
        import_ssp(nested)
    assert MAX_BYTES == 1 << 30


def test_cli_refuses_a_bomb_with_exit_2_and_leaves_nothing_in_tmpdir(arc, tmp_path):
    bomb = rewrite(arc, tmp_path / "bomb.ssp", {"resources/Road.fmu": (b"\0" * ZEROS, zipfile.ZIP_DEFLATED)})
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(tmp), "MPLCONFIGDIR": str(tmp_path / "mpl")}
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "run", str(bomb), "--out", str(tmp_path / "o"), "--quiet"],
                       capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 2 and "resources/Road.fmu: archive member expands" in p.stderr, p.stderr
    assert "Traceback" not in p.stderr
    assert list(tmp.iterdir()) == []


# ----------------------------------------------------------------------------- item 8: what counts as an SSP


def test_upper_case_suffix_folder_and_ssd_are_ssp_sources(arc, tmp_path):
    assert [is_ssp_source(p) for p in ("X.SSP", "x.Ssp", "a/x.ssd", "X.SSD", tmp_path, "x.yaml", "x.ssp.yaml")] \
        == [True, True, True, True, True, False, False]
    up = tmp_path / "X.SSP"
    up.write_bytes(arc.read_bytes())
    ref = simulate(import_ssp(arc))
    folder = tmp_path / "unzipped"
    zipfile.ZipFile(arc).extractall(folder)
    before = extracted(folder)
    for src in (up, folder, folder / "SystemStructure.ssd"):
        with open_ssp(src) as s:
            r = simulate(s)
        np.testing.assert_array_equal(r["vehicle.a_d"], ref["vehicle.a_d"])
    assert extracted(folder) == before  # a folder is read in place and left as it was
    with pytest.raises(ScenarioError, match=rf"{tmp_path / 'empty'}: not an SSP folder: no SystemStructure.ssd in it"):
        (tmp_path / "empty").mkdir()
        import_ssp(tmp_path / "empty")


def test_a_folder_source_outside_the_folder_is_refused(arc, tmp_path):
    folder = tmp_path / "unzipped"
    zipfile.ZipFile(arc).extractall(folder)
    (tmp_path / "Road.fmu").write_bytes((folder / "resources" / "Road.fmu").read_bytes())  # a bait beside it
    ssd = folder / "SystemStructure.ssd"
    ssd.write_text(ssd.read_text().replace('source="resources/Road.fmu"', 'source="../Road.fmu"'))
    with pytest.raises(ScenarioError, match=r"road: source '../Road.fmu' points outside the SSP archive"):
        import_ssp(ssd)


def test_a_duplicate_component_name_is_one_located_problem(arc, tmp_path):
    def twice(text):
        i = text.index("<ssd:Component")
        j = text.index("</ssd:Component>", i) + len("</ssd:Component>")
        return text[:j] + "\n" + text[i:j] + text[j:]

    dup = rewrite(arc, tmp_path / "dup.ssp", ssd=twice)
    with pytest.raises(ScenarioError) as ei:
        import_ssp(dup)
    assert [str(p) for p in ei.value.problems] == [
        f"{dup}: road: component name 'road' is given to 2 components (lines 2, 3 of SystemStructure.ssd); each "
        "component needs its own name"]


# ----------------------------------------------------------------------------- item 10: summed inputs on export


TWO = """name: two_dampers
components:
  road: {fmu: Road, parameters: {profile: hump, speed: 20 km/h}}
  vehicle: {fmu: QuarterTruck, parameters: {speed: 20 km/h}}
  damper: {fmu: PassiveDamper, parameters: {scale: 0.5}}
  damper2: {fmu: PassiveDamper, parameters: {scale: 0.5}}
connections:
  - road.z -> vehicle.z_road
  - damper.F -> vehicle.F_d
  - damper2.F -> vehicle.F_d
  - vehicle.v -> damper.v
  - vehicle.q -> damper.q
  - vehicle.v -> damper2.v
  - vehicle.q -> damper2.q
experiment: {stop: 0.01, step: 0.001}
"""


def test_export_refuses_two_connections_into_one_input_which_libcosim_rejects(fmu_dir, tmp_path, monkeypatch):
    from libcosimpy._internal import get_last_error_message
    from libcosimpy.CosimExecution import CosimExecution

    import cosim.engine.ssp as ssp

    y = tmp_path / "two.yaml"
    y.write_text(TWO)
    s = load_scenario(y)
    out = tmp_path / "two.ssp"
    with pytest.raises(ScenarioError) as ei:
        export_ssp(s, out)
    assert [str(p) for p in ei.value.problems] == [
        f"{y}:10: vehicle.F_d: 2 connections feed input vehicle.F_d: damper.F -> vehicle.F_d (line 9), damper2.F -> "
        "vehicle.F_d (line 10); this tool sums them, but SSP 1.0 has no summing element and allows one connection "
        "per input (libcosim refuses such an archive: \"Target variable is already connected\"); combine the feeding "
        "models into one (or add a summing FMU) to export it, or run the scenario with cosim run"]
    assert list(tmp_path.iterdir()) == [y]
    # the archive the export used to write: libcosim does reject it
    monkeypatch.setattr(ssp, "_export_problems", lambda scenario, single_rate: [])
    export_ssp(s, out)
    with pytest.raises(AssertionError):
        CosimExecution.from_ssp_file(str(out), step_size=1_000_000)
    assert "Target variable is already connected to damper:F" in get_last_error_message()


# ----------------------------------------------------------------------------- issue 36 item 9: single-rate export


def test_single_rate_export_says_what_it_changes_and_runs_in_libcosim_like_our_single_rate_run(fmu_dir, tmp_path):
    """The controlled study scenario is multi-rate (road every 10 base steps). Exported single-rate, libcosim
    (whose fixed-step algorithm is Jacobi) must reproduce our Jacobi run with every component at the base step,
    to rounding; the multi-rate run differs by far more, so the change is real and worth saying."""
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver

    ov = {"experiment.stop": STOP, "record.interval": 1e-4}
    s = load_scenario(ROOT / "scenarios" / "stochastic_nominal.yaml", overrides=ov)
    with pytest.raises(ScenarioError, match=r"experiment.step_multiples: \{'road': 10\}: SSP 1.0 has no per-component "
                                            r"communication step; export it single-rate \(cosim export-ssp ... "
                                            r"--single-rate, single_rate=True in Python"):
        export_ssp(s, tmp_path / "refused.ssp")
    assert single_rate_changes(s) == ["road: communication step 0.001 s -> 0.0001 s (was 10 x the base step)"]
    arc = export_ssp(s, tmp_path / "n.ssp", single_rate=True)
    root = ET.fromstring(zipfile.ZipFile(arc).read("SystemStructure.ssd"))
    kept = root.findall(f".//{{{COSIM_NS}}}SingleRate")
    assert [(k.get("component"), k.get("stepMultiple")) for k in kept] == [("road", "10")]
    assert root.find("ssd:DefaultExperiment", NS) is not None
    ex = CosimExecution.from_ssp_file(str(arc), step_size=100_000)
    obs = CosimObserver.create_time_series()
    ex.add_observer(obs)
    for p in s.record:
        obs.start_time_series(ex.slave_index_from_instance_name(p.component), p.var.vr, CosimVariableType.REAL)
    assert ex.simulate_until(int(STOP * 1e9))
    single = simulate(load_scenario(ROOT / "scenarios" / "stochastic_nominal.yaml",
                                    overrides={**ov, "experiment.algorithm": "jacobi", "experiment.step_multiples": {}}))
    multi = simulate(load_scenario(ROOT / "scenarios" / "stochastic_nominal.yaml",
                                   overrides={**ov, "experiment.algorithm": "jacobi"}))
    n = int(round(STOP / 1e-4))
    for name in ("damper.F", "vehicle.a_d", "controller.u"):
        p = next(q for q in s.record if q.name == name)
        lib = np.array(obs.time_series_real_samples(ex.slave_index_from_instance_name(p.component), p.var.vr,
                                                    from_step=0, sample_count=n)[2])
        ours = single[name][: len(lib)]
        scale = np.abs(ours).max()
        assert len(lib) >= n - 1 and scale > 0, name
        np.testing.assert_allclose(lib, ours, rtol=0, atol=1e-9 * scale, err_msg=name)
        assert np.abs(multi[name][: len(lib)] - ours).max() > 1e-6 * scale, name


# ----------------------------------------------------------------------------- item 5: atomic export, -o a folder


def test_export_is_atomic_and_a_folder_as_output_is_an_error(fmu_dir, tmp_path, monkeypatch):
    s = load_scenario(ROOT / "scenarios" / "hump_passive.yaml", overrides={"experiment.stop": STOP})
    out = tmp_path / "h.ssp"
    out.write_bytes(b"the previous archive")
    real = zipfile.ZipFile.writestr
    calls = []

    def full_disk(self, *a, **k):  # the disk fills up once the first member is written
        calls.append(1)
        if len(calls) > 1:
            raise OSError(28, "No space left on device")
        return real(self, *a, **k)

    monkeypatch.setattr(zipfile.ZipFile, "writestr", full_disk)
    with pytest.raises(OutputError, match=rf"export-ssp: cannot write {out}: No space left on device"):
        export_ssp(s, out)
    monkeypatch.undo()
    assert out.read_bytes() == b"the previous archive" and sorted(tmp_path.iterdir()) == [out]
    export_ssp(s, out)
    mask = os.umask(0)
    os.umask(mask)
    assert zipfile.ZipFile(out).testzip() is None and out.stat().st_mode & 0o777 == 0o666 & ~mask  # not private
    with pytest.raises(OutputError, match=rf"export-ssp: {tmp_path} is a folder; name the archive to write, e.g. "
                                          rf"{tmp_path / 'hump_passive.ssp'}") as ei:
        export_ssp(s, tmp_path)
    assert ei.value.exit_code == 2
    p = subprocess.run([sys.executable, "-m", "cosim.cli", "export-ssp", "scenarios/hump_passive.yaml", "-o",
                        str(tmp_path)], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert p.returncode == 2 and "is a folder; name the archive to write" in p.stderr and "Traceback" not in p.stderr


def test_two_fmus_of_one_file_name_both_go_into_the_archive(fmu_dir, tmp_path):
    other = tmp_path / "other"
    other.mkdir()
    (other / "PassiveDamper.fmu").write_bytes((fmu_dir / "Road.fmu").read_bytes())  # a different FMU, same name
    text = open(ROOT / "scenarios" / "hump_passive.yaml").read().replace("fmu: Road", f"fmu: {other / 'PassiveDamper.fmu'}")
    s = parse_scenario_text(text.replace("stop: 8", f"stop: {STOP}"), base_dir=ROOT)
    arc = export_ssp(s, tmp_path / "two.ssp")
    r = simulate(import_ssp(arc))
    np.testing.assert_array_equal(r["vehicle.a_d"], simulate(s)["vehicle.a_d"])


def test_a_central_directory_with_too_many_entries_is_not_read(arc, tmp_path):
    """zipfile keeps a record per entry in memory: the count is read first from the end record, here a zip64
    one (as past 65535 entries) claiming 200 000 entries, and refused before zipfile reads the directory."""
    with zipfile.ZipFile(arc) as z:
        start = z.start_dir
    data = arc.read_bytes()
    assert data[-22:-18] == b"PK\x05\x06"  # the end record, no comment
    body = data[:-22]
    n, claimed = 200_000, 200_000 * 60
    z64 = struct.pack("<4sQHHIIQQQQ", b"PK\x06\x06", 44, 45, 45, 0, 0, n, n, claimed, start)
    loc = struct.pack("<4sIQI", b"PK\x06\x07", 0, len(body), 1)
    end = struct.pack("<4s4H2LH", b"PK\x05\x06", 0, 0, 0xFFFF, 0xFFFF, 0xFFFFFFFF, 0xFFFFFFFF, 0)
    many = tmp_path / "many.ssp"
    many.write_bytes(body + z64 + loc + end)
    with pytest.raises(ScenarioError, match=rf"many.ssp: SSP archive lists {n} members in a 11.4 MiB central "
                                            r"directory; at most 100000 members and 16 MiB are read"):
        import_ssp(many)

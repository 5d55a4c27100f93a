"""Bad input found before t=0, with a located message and exit code 2, never a traceback.

Traceback paths that were open: ``--out`` naming a file or a read-only folder; binary
files and alias bombs in YAML; non-finite times; damaged SSP archives; ``cosim
validate`` on a non-zip; diagnose on too few rows. Range errors (negative mass,
``n_sub: 0``, a bad profile name) found through the FMUs' declared min/max and
choices. Duplicate YAML keys and duplicated connections, which were silent.
"""
from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import pytest

from cosim.errors import FMUError, ScenarioError
from cosim.engine.scenario import MAX_YAML_NODES, load_scenario, parse_scenario_text

ROOT = Path(__file__).resolve().parents[1]
BASE = (ROOT / "scenarios" / "hump_first_order.yaml").read_text()
COSIM = [sys.executable, "-m", "cosim.cli"]


def cli(*args, cwd=ROOT, **kw) -> subprocess.CompletedProcess:
    return subprocess.run(COSIM + [str(a) for a in args], cwd=cwd, capture_output=True, text=True, timeout=300, **kw)


def problems(text: str, name="s.yaml") -> list[str]:
    with pytest.raises(ScenarioError) as ei:
        parse_scenario_text(text, name=name)
    return [str(p) for p in ei.value.problems]


def line_of(text: str, needle: str, nth: int = 1) -> int:
    hits = [i for i, t in enumerate(text.splitlines(), 1) if needle in t]
    return hits[nth - 1]


# ----------------------------------------------------------------------------- 6. --out


def test_out_naming_a_file_is_invalid_input(fmu_dir, tmp_path):
    f = tmp_path / "afile"
    f.write_text("keep me")
    r = cli("run", "scenarios/hump_passive.yaml", "--out", f, "--quiet")
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert f"cosim: --out {f}: exists and is not a folder" in r.stderr
    assert f.read_text() == "keep me"
    r = cli("sweep", "sweeps/passive_scale.yaml", "--out", f / "sub", "--serial", "--quiet")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert f"--out {f / 'sub'}: cannot write there: Not a directory" in r.stderr


@contextlib.contextmanager
def read_only_dir(tmp_path: Path):
    """A folder this process cannot write: a read-only tmpfs as root (mode bits do not stop root), else chmod."""
    d = tmp_path / "ro"
    d.mkdir()
    if os.geteuid() != 0:
        d.chmod(0o555)
        try:
            yield d
        finally:
            d.chmod(0o755)
        return
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k,ro", "tmpfs", str(d)], capture_output=True).returncode:
        pytest.skip("root without permission to mount a read-only tmpfs")
    try:
        yield d
    finally:
        subprocess.run(["umount", str(d)], check=False)


def test_out_in_a_read_only_folder_is_invalid_input(fmu_dir, tmp_path):
    with read_only_dir(tmp_path) as d:
        r = cli("run", "scenarios/hump_passive.yaml", "--out", d / "results", "--quiet")
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr
    assert f"--out {d / 'results'}: cannot write there: " in r.stderr  # Read-only file system / Permission denied


def test_disk_full_on_a_real_small_filesystem(fmu_dir, tmp_path):
    """A 256 kB tmpfs: results.csv (about 1 MB for 8 s at 1 ms) does not fit; exit 3, no partial file."""
    if os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root (the RLIMIT_FSIZE test in test_faults covers this path)")
    d = tmp_path / "small"
    d.mkdir()
    if subprocess.run(["mount", "-t", "tmpfs", "-o", "size=256k", "tmpfs", str(d)], capture_output=True).returncode:
        pytest.skip("no permission to mount a tmpfs")
    try:
        r = cli("run", "scenarios/hump_passive.yaml", "--out", d, "--quiet")
        left = sorted(p.name for p in d.iterdir())
    finally:
        subprocess.run(["umount", str(d)], check=False)
    assert r.returncode == 3, r.stderr
    assert "Traceback" not in r.stderr
    assert f"cannot write {d / 'results.csv'}: No space left on device" in r.stderr
    assert "results.csv" not in left and not [n for n in left if n.endswith(".tmp")]


# ----------------------------------------------------------------------------- 6. YAML


def test_binary_garbage_is_not_a_text_file(tmp_path):
    p = tmp_path / "x.yaml"
    p.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe")
    with pytest.raises(ScenarioError, match=rf"{p}:1: not a text scenario file: invalid UTF-8 at byte 0"):
        load_scenario(p)
    p.write_bytes(b"name: x\ncomponents: \x00\x01\n")
    with pytest.raises(ScenarioError, match=rf"{p}:2: not a text scenario file: character #x0000"):
        load_scenario(p)


def test_recursive_alias():
    assert problems("components: &c {a: *c}\n") == ["s.yaml:1: recursive YAML alias: a node contains itself"]


def test_alias_bomb_is_refused_quickly():
    lines = ['a: &a ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    for i in range(1, 9):  # 9^9 = 387 420 489 strings if expanded
        lines.append(f"{chr(97 + i)}: &{chr(97 + i)} [" + ", ".join([f"*{chr(96 + i)}"] * 9) + "]")
    ps = problems("\n".join(lines) + "\n")
    assert len(ps) == 1 and f"YAML expands to more than {MAX_YAML_NODES} nodes through aliases" in ps[0]


def test_cli_on_binary_yaml_exits_2_without_traceback(tmp_path):
    p = tmp_path / "x.yaml"
    p.write_bytes(os.urandom(512))
    r = cli("run", p, "--out", tmp_path / "o", "--quiet")
    assert r.returncode == 2 and "Traceback" not in r.stderr and f"{p}:" in r.stderr
    assert not (tmp_path / "o").exists()  # nothing was started


# ----------------------------------------------------------------------------- 6. non-finite times


@pytest.mark.parametrize("old,new,msg", [
    ("stop: 8,", "stop: .inf,", "experiment.stop: stop must be a finite time [s], got inf"),
    ("start: 0.0,", "start: .nan,", "experiment.start: start must be a finite time [s], got nan"),
    ("interval: 0.001", "interval: .nan", "record.interval: record interval must be a finite time > 0 s, got nan"),
    ("interval: 0.001", "interval: .inf", "record.interval: record interval must be a finite time > 0 s, got inf"),
    ("max_lag: 0.02, lag_step", "max_lag: .nan, lag_step", "metrics.rms_comp.max_lag: max_lag must be finite and >= 0 [s], got nan"),
    ("max_lag: 0.02, lag_step", "max_lag: .inf, lag_step", "metrics.rms_comp.max_lag: max_lag must be finite and >= 0 [s], got inf"),
])
def test_non_finite_times_are_located(old, new, msg):
    text = BASE.replace(old, new, 1)
    assert text != BASE
    ps = problems(text)
    assert ps == [f"s.yaml:{line_of(text, new)}: {msg}"]


# ----------------------------------------------------------------------------- 6. SSP archives


@pytest.fixture(scope="module")
def ssp(fmu_dir, tmp_path_factory) -> Path:
    from cosim.engine.ssp import export_ssp

    return export_ssp(load_scenario(ROOT / "scenarios" / "hump_passive.yaml"),
                      tmp_path_factory.mktemp("ssp") / "hump.ssp")


def rewrite(src: Path, dst: Path, drop=(), edit=None) -> Path:
    with zipfile.ZipFile(src) as zi, zipfile.ZipFile(dst, "w") as zo:
        for n in zi.namelist():
            if n in drop:
                continue
            data = zi.read(n)
            if edit and n in edit:
                data = edit[n](data)
            zo.writestr(n, data)
    return dst


def test_ssp_missing_parts_and_bad_values(ssp, tmp_path):
    from cosim.engine.ssp import import_ssp

    names = zipfile.ZipFile(ssp).namelist()
    first_fmu = next(n for n in names if n.endswith(".fmu"))
    ssv = next(n for n in names if n.endswith(".ssv"))
    comp = Path(ssv).stem
    cases = [
        (dict(drop=[first_fmu]), rf"component FMU '{first_fmu}' is missing from the archive"),
        (dict(drop=[ssv]), rf"{comp}: parameter set '{ssv}' is missing from the archive"),
        (dict(edit={"SystemStructure.ssd": lambda b: b.replace(b"ssd:System ", b"ssd:Sistem ", 1).replace(
            b"</ssd:System>", b"</ssd:Sistem>")}), r"SystemStructure.ssd has no <ssd:System> element"),
        (dict(edit={ssv: lambda b: b.replace(b'Real value="', b'Real value="abc', 1)}),
         rf"{comp}\.\w+: bad value: 'abc[^']*' is not a valid Real"),
        (dict(edit={"SystemStructure.ssd": lambda b: b.replace(b'stopTime="', b'stopTime="x', 1)}),
         r"experiment.stop: DefaultExperiment stopTime is not a number"),
    ]
    for i, (how, msg) in enumerate(cases):
        bad = rewrite(ssp, tmp_path / f"bad{i}.ssp", **how)
        with pytest.raises(ScenarioError, match=rf"{bad}: .*{msg}"):
            import_ssp(bad)
    r = cli("run", tmp_path / "bad0.ssp", "--out", tmp_path / "o", "--quiet")
    assert r.returncode == 2 and "Traceback" not in r.stderr and "is missing from the archive" in r.stderr


def test_validate_on_a_non_zip(tmp_path):
    from cosim.engine.validate import validate

    p = tmp_path / "x.fmu"
    p.write_text("not a zip")
    with pytest.raises(FMUError, match=rf"{p}: not an FMU: not a zip archive"):
        validate(p)
    r = cli("validate", p)
    assert r.returncode == 2 and "Traceback" not in r.stderr and "not a zip archive" in r.stderr


@pytest.mark.parametrize("rows", [0, 1, 9])
def test_diagnose_on_too_few_rows(tmp_path, rows):
    from cosim.workflows.data import DataError, load_rig_data

    p = tmp_path / "d.csv"
    p.write_text("time,displacement,velocity,voltage,force\n" +
                 "".join(f"{0.001 * i},0,0,1.5,0\n" for i in range(rows)))
    with pytest.raises(DataError, match=rf"{p}: {rows} data rows?; at least 10 are needed"):
        load_rig_data(p)
    if rows == 1:
        r = cli("diagnose", p, "--out", tmp_path / "o", "--quiet")
        assert r.returncode == 2 and "Traceback" not in r.stderr and "at least 10 are needed" in r.stderr


def test_diagnose_without_our_damper_fmu_stops_before_the_fit(tmp_path, monkeypatch):
    """diagnose's product is our damper FMU, calibrated: without the build it says so (exit 2) before any
    work, instead of a traceback after a fit of minutes (the path that was open)."""
    import cosim.workflows.diagnose as dg

    p = tmp_path / "d.csv"
    p.write_text("time,displacement,velocity,voltage,force\n" +
                 "".join(f"{0.001 * i},0,{i % 7 - 3},1.5,{100 * (i % 7 - 3)}\n" for i in range(500)))
    monkeypatch.setattr(dg, "REPO_ROOT", tmp_path / "nowhere")
    missing = tmp_path / "nowhere" / "build" / "fmus" / "ControllableDamper.fmu"
    with pytest.raises(FMUError, match=rf"{missing} is missing \(run 'make fmus' to build it\)") as ei:
        dg.diagnose(p, tmp_path / "o", progress=lambda m: None)
    assert ei.value.exit_code == 2
    assert not (tmp_path / "o").exists()  # nothing was started


# ----------------------------------------------------------------------------- 7. ranges before t=0


def test_range_errors_are_found_before_t0_all_at_once(fmu_dir):
    text = BASE.replace("parameters: {speed: 20 km/h}", "parameters: {speed: 20 km/h, m_s: -3000 kg, n_sub: 0}") \
               .replace("profile: hump", "profile: humpp")
    line_v, line_r = line_of(text, "m_s: -3000"), line_of(text, "profile: humpp")
    assert problems(text) == [
        f"s.yaml:{line_r}: road.profile: profile = 'humpp' is not one of brick, hump, step_up, stochastic, iso8608, csv "
        "(did you mean 'hump'?)",
        f"s.yaml:{line_v}: vehicle.m_s: m_s = -3000 kg is out of range: must be > 0 kg (declared by FMU QuarterTruck.fmu)",
        f"s.yaml:{line_v}: vehicle.n_sub: n_sub = 0 is out of range: must be >= 1 (declared by FMU QuarterTruck.fmu)",
    ]


def test_range_limits_are_inclusive_or_exclusive_as_declared(fmu_dir):
    ok = BASE.replace("valve: first_order}", "valve: first_order, f_failsafe: 1.0, t_delay: 0.0}")
    parse_scenario_text(ok)  # both ends of [0, 1] and t_delay >= 0 are allowed
    bad = BASE.replace("valve: first_order}", "valve: first_order, f_failsafe: 1.01, n_parallel: 0}")
    line = line_of(bad, "f_failsafe: 1.01")
    assert problems(bad) == [
        f"s.yaml:{line}: damper.f_failsafe: f_failsafe = 1.01 is out of range: must be <= 1 "
        "(declared by FMU ControllableDamper.fmu)",
        f"s.yaml:{line}: damper.n_parallel: n_parallel = 0 is out of range: must be > 0 "
        "(declared by FMU ControllableDamper.fmu)",
    ]


def test_ranges_are_in_the_model_description(fmu_dir):
    """Other tools see FMI min/max; our annotation adds what FMI cannot say."""
    from cosim.engine.fmu import read_fmu

    v = read_fmu(fmu_dir / "QuarterTruck.fmu").variables
    assert (v["m_s"].min, v["m_s"].min_exclusive, v["n_sub"].min) == (0.0, True, 1.0)
    assert read_fmu(fmu_dir / "Road.fmu").variables["profile"].choices == ("brick", "hump", "step_up", "stochastic",
                                                                          "iso8608", "csv")
    md = zipfile.ZipFile(fmu_dir / "QuarterTruck.fmu").read("modelDescription.xml").decode()
    assert '<Integer start="1" min="1"/>' in md


def test_cli_range_error_exits_2_before_t0(fmu_dir, tmp_path):
    p = tmp_path / "neg.yaml"
    p.write_text(BASE.replace("parameters: {speed: 20 km/h}", "parameters: {speed: 20 km/h, m_u: -1}"))
    r = cli("run", p, "--out", tmp_path / "o", "--quiet")
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr and f"{p}:{line_of(p.read_text(), 'm_u: -1')}: vehicle.m_u: m_u = -1 kg" in r.stderr
    assert not (tmp_path / "o").exists()


# ----------------------------------------------------------------------------- 8. silent duplicates


def test_duplicate_yaml_keys_are_errors():
    text = BASE.replace("    parameters: {valve: first_order}", "    parameters: {valve: first_order}\n"
                        "    parameters: {valve: nominal}")
    a, b = line_of(text, "parameters: {valve: first_order}"), line_of(text, "parameters: {valve: nominal}")
    assert problems(text) == [f"s.yaml:{b}: duplicate key 'parameters' (first at line {a}); "
                              "YAML would keep only the last"]
    # every duplicate at once, in flow mappings too
    ps = problems(textwrap.dedent("""\
        name: a
        experiment: {stop: 1, step: 0.1, stop: 2}
        name: b
        """))
    assert ps == ["s.yaml:2: duplicate key 'stop' (first at line 2); YAML would keep only the last",
                  "s.yaml:3: duplicate key 'name' (first at line 1); YAML would keep only the last"]


def test_duplicate_sweep_keys_are_errors(tmp_path):
    from cosim.workflows.sweep import load_sweep

    p = tmp_path / "s.yaml"
    p.write_text(f"base: {ROOT / 'scenarios' / 'hump_passive.yaml'}\ngrid: {{damper.scale: [1]}}\n"
                 "grid: {damper.scale: [2]}\n")
    with pytest.raises(ScenarioError, match=rf"{p}:3: duplicate key 'grid' \(first at line 2\)"):
        load_sweep(p)


def test_duplicated_connection_is_an_error(fmu_dir):
    text = BASE.replace("  - vehicle.v -> damper.v\n", "  - vehicle.v -> damper.v\n  - vehicle.v -> damper.v\n")
    a, b = line_of(text, "vehicle.v -> damper.v"), line_of(text, "vehicle.v -> damper.v", 2)
    assert problems(text) == [
        f"s.yaml:{b}: damper.v: duplicate connection vehicle.v -> damper.v (first at line {a}); connections into "
        "one input are summed, so this would double it (use gain: to scale)"]
    # the mapping form is the same connection
    text = BASE.replace("  - vehicle.v -> damper.v\n", "  - vehicle.v -> damper.v\n  - {from: vehicle.v, to: damper.v}\n")
    assert len(problems(text)) == 1


def test_controller_gains_out_of_range_exit_2_before_t0(fmu_dir, tmp_path):
    """A negative proportional gain (manual or Smith's) and a zero derivative-filter ratio are located input errors
    before t=0 (the FMU declares the ranges), not a run that goes ahead or fails at initialisation."""
    r = cli("run", ROOT / "scenarios" / "stochastic_first_order.yaml", "--set", "controller.tuning=manual",
            "--set", "controller.K_p=-1", "--set", "controller.N_d=0", "--set", "controller.K_p_smith=-1",
            "--stop", "1", "--out", tmp_path / "o", "--quiet")
    assert r.returncode == 2, r.stderr
    for needle in ("controller.K_p: K_p = -1 is out of range: must be >= 0",
                   "controller.N_d: N_d = 0 is out of range: must be > 0",
                   "controller.K_p_smith: K_p_smith = -1 is out of range: must be > 0"):
        assert needle in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "o").exists()


def test_flag_values_are_located_under_their_own_flag(fmu_dir, tmp_path):
    """``--stop`` (and ``--step``) problems name the flag, not ``--set``; a ``--set`` problem still names ``--set``."""
    r = cli("run", ROOT / "scenarios" / "hump_passive.yaml", "--stop", "-1", "--set", "road.sped=3",
            "--out", tmp_path / "o", "--quiet")
    assert r.returncode == 2, r.stderr
    assert "--stop: experiment.stop: stop must be > start" in r.stderr
    assert "--set: road.sped: unknown variable 'sped'" in r.stderr
    assert "Traceback" not in r.stderr


def test_unknown_fmu_is_one_problem_with_a_hint(fmu_dir, tmp_path):
    """A misspelt FMU name is reported once, with the nearest FMU we have; its recorded signals and metrics are not
    reported again as 'not recorded' (they are recorded; the FMU is the problem)."""
    p = tmp_path / "typo.yaml"
    p.write_text((ROOT / "scenarios" / "hump_first_order.yaml").read_text()
                 .replace("fmu: ControllableDamper", "fmu: ControlableDamper"))
    r = cli("run", p, "--out", tmp_path / "o", "--quiet")
    assert r.returncode == 2, r.stderr
    assert "scenario has 1 problem:" in r.stderr, r.stderr
    assert "unknown FMU 'ControlableDamper'" in r.stderr and "did you mean 'ControllableDamper'?" in r.stderr
    assert "not recorded" not in r.stderr and "Traceback" not in r.stderr


def test_bad_reference_folder_is_a_usage_error_before_t0(fmu_dir, tmp_path):
    """``--plots --reference`` with a folder that holds no run: exit 2 naming --reference, nothing run or written."""
    r = cli("run", ROOT / "scenarios" / "hump_passive.yaml", "--stop", "2", "--plots", "--reference", tmp_path / "nope",
            "--out", tmp_path / "o", "--quiet")
    assert r.returncode == 2, r.stderr
    assert f"--reference {tmp_path / 'nope'}:" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o").exists()

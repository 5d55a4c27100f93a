"""Our FMUs end cleanly in a plain fmpy host (issue 11, item 1: heap corruption at exit).

pythonfmu 0.7.0 released its global PyState twice at process exit (a static destructor,
then its library destructor on the freed object). Our loader now releases it first, in
an exit handler registered after the real library is loaded (fmus/loader/fmu_loader.c).
The heavy stress figures (many runs, several at once) are in bench/run.py.
"""
import shutil
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent / "hosts"))
import teardown  # noqa: E402

ALL = ["Road", "QuarterTruck", "ControllableDamper", "PassiveDamper", "Controller", "WhiteboxDamper", "Rig"]


def test_plain_fmpy_runs_of_every_fmu_exit_cleanly_two_at_once(fmu_dir):
    runs = teardown.stress([fmu_dir / f"{n}.fmu" for n in ALL], runs_each=2, parallel=2, n_steps=1000)
    bad = [(r["fmu"], r["rc"], r["output"][-300:]) for r in runs if not r["clean"]]
    assert len(runs) == 2 * len(ALL)
    assert bad == []


def test_master_runs_with_all_fmus_in_one_process_exit_cleanly(fmu_dir):
    from concurrent.futures import ThreadPoolExecutor

    root = Path(__file__).resolve().parents[1] / "scenarios"
    with ThreadPoolExecutor(2) as ex:
        runs = list(ex.map(lambda f: teardown.run_master(root / f, 0.5), ["hump_nominal.yaml", "stochastic_whitebox_passive.yaml"] * 2))
    assert [(r["fmu"], r["rc"], r["output"][-300:]) for r in runs if not r["clean"]] == []


@pytest.mark.skipif(shutil.which("valgrind") is None, reason="valgrind not installed")
def test_no_invalid_access_at_teardown_under_valgrind(fmu_dir):
    # ~25 s: Python and fmpy under memcheck; 10 steps are enough, the fault is in the teardown
    r = teardown.valgrind_run(fmu_dir / "PassiveDamper.fmu", 10)
    assert r["rc"] == 0 and r["ok_printed"]
    assert r["invalid_access_errors"] == []


def test_valgrind_filter_keeps_the_teardown_fault():
    # the report of the unfixed FMU (trimmed), and the loader's strncmp false positive
    log = """==1== Invalid read of size 4
==1==    at 0x9F6C865: finalizePythonInterpreter (in /tmp/x/binaries/linux64/PassiveDamper_pythonfmu.so)
==1==    by 0x400486D: _dl_fini (dl-fini.c:114)
==1==  Address 0x6dd3648 is 8 bytes inside a block of size 128 free'd
==1==
==1== Invalid read of size 8
==1==    at 0x4023C6C: strncmp (strcmp-sse2.S:160)
==1==    by 0x4004BEE: is_dst (dl-load.c:216)
==1==
"""
    errs = teardown.valgrind_errors(log)
    assert len(errs) == 1 and "finalizePythonInterpreter" in errs[0]


def test_dask_sweep_worker_output_is_free_of_corruption_messages(fmu_dir, tmp_path):
    r = teardown.dask_sweep(tmp_path, n_cases=4, stop=0.2, workers=2)
    assert r["rc"] == 0, r["output"]
    assert r["table"]
    assert r["corruption_messages"] == []

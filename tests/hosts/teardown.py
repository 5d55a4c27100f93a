"""Run plain host scripts on our FMUs and judge their exit: used by tests/test_host_teardown.py and bench/run.py.

A run is clean when the process exits 0 and its output holds none of glibc's heap
corruption messages. Under valgrind memcheck, an error counts against the teardown
unless it is the known false positive of glibc's word-wise ``strncmp`` in the dynamic
loader (``is_dst`` while ``dlopen`` reads RPATHs, reported on every dlopen of any
library with an RPATH, before any FMU code runs).
"""
from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

HERE = Path(__file__).resolve().parent
PLAIN = HERE / "fmpy_plain.py"
#: glibc writes its fatal messages ("corrupted double-linked list") to /dev/tty when it can;
#: this makes it write them to stderr, where the checks below read them
ENV = {**os.environ, "LIBC_FATAL_STDERR_": "1", "PYTHONFAULTHANDLER": "0"}

#: what glibc prints when it detects heap corruption (malloc.c), and a generic abort
CORRUPTION = re.compile(r"corrupted|double free|free\(\): invalid|malloc\(\): |munmap_chunk|Aborted|core dumped|"
                        r"Segmentation fault")


def run_plain(fmu: Path, n_steps: int = 1000, timeout: float = 300.0, prefix=()) -> dict:
    """One plain fmpy run of ``fmu``; returns rc, output, wall time and whether it was clean."""
    t0 = time.perf_counter()
    p = subprocess.run([*prefix, sys.executable, str(PLAIN), str(fmu), str(n_steps)], capture_output=True,
                       text=True, timeout=timeout, env=ENV)
    out = p.stdout + p.stderr
    return {"fmu": Path(fmu).stem, "rc": p.returncode, "wall_s": time.perf_counter() - t0,
            "clean": p.returncode == 0 and not CORRUPTION.search(out) and "ok" in p.stdout, "output": out[-2000:]}


def run_master(scenario: Path, stop: float, timeout: float = 300.0) -> dict:
    """A plain Python script running ``scenario`` with our master (all its FMUs in one process), normal exit."""
    code = ("import sys; from cosim.engine.master import simulate; from cosim.engine.scenario import load_scenario; "
            f"r = simulate(load_scenario({str(scenario)!r}, overrides={{'experiment.stop': {stop!r}}})); print('ok')")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout, env=ENV)
    out = p.stdout + p.stderr
    return {"fmu": Path(scenario).stem, "rc": p.returncode, "clean": p.returncode == 0 and not CORRUPTION.search(out)
            and "ok" in p.stdout, "output": out[-2000:]}


def stress(fmus, runs_each: int, parallel: int, n_steps: int = 1000) -> list[dict]:
    """``runs_each`` plain runs of every FMU, ``parallel`` processes at a time (interleaved FMUs)."""
    jobs = [f for _ in range(runs_each) for f in fmus]
    with ThreadPoolExecutor(parallel) as ex:
        return list(ex.map(lambda f: run_plain(f, n_steps), jobs))


def valgrind_errors(log: str) -> list[str]:
    """Error blocks of a memcheck log that are invalid reads/writes/frees, minus the loader's strncmp false positive."""
    blocks, cur = [], None
    for line in log.splitlines():
        m = re.match(r"==\d+== (.*)$", line)
        if not m:
            continue
        text = m.group(1)
        if re.match(r"(Invalid (read|write|free)|Mismatched free|Source and destination overlap)", text):
            cur = [text]
            blocks.append(cur)
        elif cur is not None and text.strip():
            cur.append(text.strip())
        else:
            cur = None
    return ["\n".join(b) for b in blocks if not any("is_dst (dl-load.c" in x for x in b[:3])]


def valgrind_run(fmu: Path, n_steps: int, timeout: float = 600.0) -> dict:
    """One plain fmpy run under memcheck (PYTHONMALLOC=malloc so that every Python block is tracked).

    Only addressability is checked (``--undef-value-errors=no``: CPython is full of benign
    uninitialised-value reports, and this halves the run time); invalid reads, writes and
    frees are all still reported.
    """
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        logf = Path(d) / "vg.log"
        env = {**ENV, "PYTHONMALLOC": "malloc"}
        t0 = time.perf_counter()
        p = subprocess.run(["valgrind", "--tool=memcheck", "--leak-check=no", "--undef-value-errors=no", f"--log-file={logf}", sys.executable,
                            str(PLAIN), str(fmu), str(n_steps)], capture_output=True, text=True, timeout=timeout, env=env)
        log = logf.read_text()
    errs = valgrind_errors(log)
    return {"fmu": Path(fmu).stem, "steps": n_steps, "rc": p.returncode, "wall_s": time.perf_counter() - t0,
            "ok_printed": "ok" in p.stdout, "invalid_access_errors": errs,
            "teardown_frames_seen": "finalizePythonInterpreter" in log}


def dask_sweep(out: Path, n_cases: int, stop: float, workers: int = 2) -> dict:
    """``cosim sweep`` on an embedded LocalCluster of ``workers`` processes; their output is this process's.

    Worker processes inherit the command's stdout/stderr, so every corruption message a
    worker prints at its exit is in the captured output.
    """
    root = HERE.parents[1]
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    scales = [round(0.6 + 0.8 * i / max(1, n_cases - 1), 4) for i in range(n_cases)]
    (out / "sweep.yaml").write_text(
        f"name: teardown\nbase: {root / 'scenarios' / 'stochastic_first_order.yaml'}\nexperiment: {{stop: {stop}}}\n"
        f"grid:\n  controller.scale: {scales}\nmetrics: [rms_comp]\n")
    cosim = Path(sys.executable).parent / "cosim"
    t0 = time.perf_counter()
    p = subprocess.run([str(cosim), "sweep", str(out / "sweep.yaml"), "--out", str(out / "res"), "--workers",
                        str(workers), "--quiet"], capture_output=True, text=True, timeout=900, env=ENV)
    text = p.stdout + p.stderr
    return {"rc": p.returncode, "cases": n_cases, "workers": workers, "wall_s": time.perf_counter() - t0,
            "corruption_messages": CORRUPTION.findall(text), "table": (out / "res" / "table.csv").is_file(),
            "output": text[-1500:]}


def valgrind_c_host(fmu_dir: Path, work: Path, n_steps: int = 200, timeout: float = 600.0) -> dict:
    """tests/c_host/host.c (dlopen RTLD_LOCAL, no Python in the process until our loader brings it) on
    Controller.fmu under memcheck, with a clean environment; invalid accesses as in :func:`valgrind_errors`."""
    import math

    import fmpy
    from fmpy import extract, read_model_description

    root = HERE.parents[1]
    work = Path(work)
    work.mkdir(parents=True, exist_ok=True)
    exe = work / "c_host"
    subprocess.run(["gcc", "-O2", "-o", str(exe), str(root / "tests" / "c_host" / "host.c"),
                    f"-I{Path(fmpy.__file__).parent / 'c-code'}", "-ldl", "-lm"], check=True)
    fmu = Path(fmu_dir) / "Controller.fmu"
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    unz = extract(str(fmu), str(work / "unz"))
    args = [str(exe), unz, md.coSimulation.modelIdentifier, md.guid, str(vr["v"]), str(vr["F"]), str(vr["u"]),
            "-500.0", "0.05", repr(2 * math.pi * 2), "0.001", str(n_steps)]
    logf = work / "vg.log"
    t0 = time.perf_counter()
    p = subprocess.run(["valgrind", "--tool=memcheck", "--leak-check=no", "--undef-value-errors=no",
                        f"--log-file={logf}", *args], capture_output=True, text=True, timeout=timeout,
                       env={"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/root")})
    return {"host": "c_host (RTLD_LOCAL)", "fmu": "Controller", "steps": n_steps, "rc": p.returncode,
            "wall_s": time.perf_counter() - t0, "invalid_access_errors": valgrind_errors(logf.read_text())}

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

#: what glibc prints when it detects heap corruption (malloc.c), and a generic abort
CORRUPTION = re.compile(r"corrupted|double free|free\(\): invalid|malloc\(\): |munmap_chunk|Aborted|core dumped|"
                        r"Segmentation fault")


def run_plain(fmu: Path, n_steps: int = 1000, timeout: float = 300.0, prefix=()) -> dict:
    """One plain fmpy run of ``fmu``; returns rc, output, wall time and whether it was clean."""
    t0 = time.perf_counter()
    p = subprocess.run([*prefix, sys.executable, str(PLAIN), str(fmu), str(n_steps)], capture_output=True,
                       text=True, timeout=timeout, env={**os.environ, "PYTHONFAULTHANDLER": "0"})
    out = p.stdout + p.stderr
    return {"fmu": Path(fmu).stem, "rc": p.returncode, "wall_s": time.perf_counter() - t0,
            "clean": p.returncode == 0 and not CORRUPTION.search(out) and "ok" in p.stdout, "output": out[-2000:]}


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
    """One plain fmpy run under memcheck (PYTHONMALLOC=malloc so that every Python block is tracked)."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        logf = Path(d) / "vg.log"
        env = {**os.environ, "PYTHONMALLOC": "malloc"}
        t0 = time.perf_counter()
        p = subprocess.run(["valgrind", "--tool=memcheck", "--leak-check=no", f"--log-file={logf}", sys.executable,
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
                        str(workers), "--quiet"], capture_output=True, text=True, timeout=900)
    text = p.stdout + p.stderr
    return {"rc": p.returncode, "cases": n_cases, "workers": workers, "wall_s": time.perf_counter() - t0,
            "corruption_messages": CORRUPTION.findall(text), "table": (out / "res" / "table.csv").is_file(),
            "output": text[-1500:]}

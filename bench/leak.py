"""Memory per instantiate/free cycle of an FMU in one process (issue 38, item 11).

Usage: ``python bench/leak.py [--cycles 1000] [--out results/leak.json] [FMU ...]`` (default: our
Controller, ControllableDamper and QuarterTruck FMUs, and the C supplier damper of ``tests/supplier``
built with gcc as a plain C reference).

Each FMU runs in a fresh process: ``FMU2Slave(...)`` (dlopen), ``instantiate``, ``setupExperiment``,
``enterInitializationMode``, ``exitInitializationMode``, ten ``doStep`` of 1 ms, ``terminate``,
``freeInstance`` (fmi2FreeInstance, then dlclose), ``cycles`` times. The resident set size (``VmRSS``
of ``/proc/self/status``) is read after :data:`WARMUP` cycles and after the last; the growth per
cycle is ``(RSS_end - RSS_warm) / (cycles - WARMUP)`` in bytes. RSS moves in pages (4 KiB), so the
resolution of the figure is 4096 / (cycles - WARMUP) bytes per cycle.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
WARMUP = 100

CHILD = r"""
import json, sys
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

path, cycles, warm = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
md = read_model_description(path)
unz = extract(path)

def rss():
    for line in open("/proc/self/status"):
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024

marks = {}
for k in range(cycles):
    f = FMU2Slave(guid=md.guid, unzipDirectory=unz, modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName="x")
    f.instantiate()
    f.setupExperiment(startTime=0.0)
    f.enterInitializationMode()
    f.exitInitializationMode()
    for i in range(10):
        f.doStep(currentCommunicationPoint=i * 1e-3, communicationStepSize=1e-3)
    f.terminate()
    f.freeInstance()
    if k + 1 == warm:
        marks["warm"] = rss()
marks["end"] = rss()
print(json.dumps(marks))
"""


def supplier_fmu(d: Path) -> Path:
    """The C supplier damper of ``tests/supplier`` (a plain C FMU), built with gcc."""
    import fmpy

    sys.path.insert(0, str(ROOT))
    from models.curves import F_HARD, F_SOFT, N_TABLE, V_GRID

    def arr(name, xs):
        return f"static const double {name}[{N_TABLE}] = {{{', '.join(repr(float(x)) for x in xs)}}};\n"

    (d / "tables.h").write_text(f"#define N_TABLE {N_TABLE}\n" + arr("V_TABLE", V_GRID) + arr("F_HARD", F_HARD)
                                + arr("F_SOFT", F_SOFT))
    so = d / "SupplierDamper.so"
    subprocess.run(["gcc", "-O2", "-shared", "-fPIC", "-o", str(so), str(ROOT / "tests" / "supplier" / "supplier_damper.c"),
                    f"-I{Path(fmpy.__file__).parent / 'c-code'}", f"-I{d}", "-lm"], check=True)
    fmu = d / "SupplierDamper.fmu"
    with zipfile.ZipFile(fmu, "w") as z:
        z.write(ROOT / "tests" / "supplier" / "modelDescription.xml", "modelDescription.xml")
        z.write(so, "binaries/linux64/SupplierDamper.so")
    return fmu


def measure(fmu: Path, cycles: int) -> dict:
    p = subprocess.run([sys.executable, "-c", CHILD, str(fmu), str(cycles), str(WARMUP)], capture_output=True,
                       text=True, timeout=3600)
    if p.returncode != 0:
        return {"fmu": fmu.name, "error": p.stderr.strip().splitlines()[-1:] or [f"exit {p.returncode}"]}
    m = json.loads(p.stdout.strip().splitlines()[-1])
    n = cycles - WARMUP
    return {"fmu": fmu.name, "cycles": cycles, "warmup": WARMUP, "rss_warm_bytes": m["warm"], "rss_end_bytes": m["end"],
            "bytes_per_cycle": (m["end"] - m["warm"]) / n, "resolution_bytes_per_cycle": 4096 / n}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("fmus", nargs="*", type=Path)
    ap.add_argument("--cycles", type=int, default=1000)
    ap.add_argument("--out", type=Path, default=ROOT / "results" / "leak.json")
    a = ap.parse_args(argv)
    if a.cycles <= WARMUP:
        ap.error(f"--cycles must exceed the {WARMUP} warm-up cycles")
    with tempfile.TemporaryDirectory() as tmp:
        fmus = a.fmus or [ROOT / "build" / "fmus" / f"{n}.fmu" for n in ("Controller", "ControllableDamper",
                                                                          "QuarterTruck")] + [supplier_fmu(Path(tmp))]
        rows = [measure(f, a.cycles) for f in fmus]
    res = {"command": "python bench/leak.py --cycles %d" % a.cycles, "results": rows}
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(res, indent=2))
    for r in rows:
        print(json.dumps(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())

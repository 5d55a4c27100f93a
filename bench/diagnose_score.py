"""Score ``cosim diagnose`` on rig records from physics it does not contain (tests/rigphysics.py).

    .venv/bin/python bench/diagnose_score.py --out bench/diagnose_score.json [--workers 2] [--quick]
    .venv/bin/python bench/diagnose_score.py --seed-offset 1000 --out bench/diagnose_score_fresh.json

Each record: an independent damper (asymmetric bleed/blow-off table damper with a
setting-dependent law, a knee damper far from linear in the setting at continuous voltage
levels, or our WhiteboxDamper FMU replayed on the Rig), one hidden
effect, none, two, or one from outside the catalogue (a 35 Hz mount resonance);
sampling 500 Hz - 5 kHz; band-limited random, sine sweep, VDA sines or voltage-step
excitation; noise 0.5-3 %; seeded effect sizes. The targets of issue 9: the right set
named in >= 90 %, a false effect on no-effect records in <= 5 %, final nrmse <= 1.5x
the (true) noise floor when the effect is in the catalogue.
"""
from __future__ import annotations

import argparse
import subprocess
import json
import os
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
# one BLAS thread per worker: the workers are the parallelism (2 workers x 2 BLAS threads on 2 cores
# oversubscribe, and each record's time then doubles); set before numpy is imported anywhere
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


def specs(quick: bool = False, seed_offset: int = 0):
    """The scored records; ``seed_offset`` > 0 draws the same design (effects, excitations, rates, noise) with
    other seeds: other dampers, effect sizes, excitations and noise, none of them seen while tuning the workflow."""
    from rigphysics import TABLE_EFFECTS, Spec

    exc = ["random", "sweep", "vda", "steps"]
    fss = [500.0, 1000.0, 2000.0, 5000.0]
    noises = [0.005, 0.01, 0.02, 0.03]
    out, k = [], 0

    def add(**kw):
        nonlocal k
        kw.setdefault("excitation", exc[k % 4])
        kw.setdefault("fs", fss[(k // 2) % 4])
        kw.setdefault("noise", noises[(k // 3) % 4])
        out.append(Spec(seed=k + seed_offset, **kw))
        k += 1

    for _ in range(6):
        add(damper="table")
    for e in TABLE_EFFECTS:
        for _ in range(4):
            add(damper="table", effects=(e,))
    for pair in (("coulomb_friction", "valve_dead_time"), ("gas_spring", "hysteresis"),
                 ("oil_compressibility", "thermal_fade")):
        add(damper="table", effects=pair)
    for _ in range(2):
        add(damper="table", outside="mount_resonance")
    for eff in ((), (), ("coulomb_friction",), ("hysteresis",), ("oil_compressibility",),
                ("coulomb_friction", "hysteresis")):
        add(damper="whitebox", effects=eff)
    add(damper="whitebox", outside="mount_resonance")
    # a knee damper far from linear in the setting, at continuous voltage levels (the five-table family)
    for eff in ((), (), ("coulomb_friction",), ("gas_spring",)):
        add(damper="geometric", effects=eff)
    if quick:
        out = out[::5]
    return out


def run_one(spec):
    from rigphysics import generate, score

    from cosim.workflows.diagnose import diagnose

    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        truth = generate(spec, d)
        t_gen = time.perf_counter() - t0
        try:
            rep = diagnose(truth.path, Path(d) / "out", progress=lambda m: None)
        except Exception as exc:  # a crash is a wrong answer, recorded
            return {"record": spec.label, "right": False, "error": f"{type(exc).__name__}: {exc}",
                    "false_effect": False, "final_ok": None, "expected": sorted(truth.expected)}
        row = score(truth, rep)
        row["generate_s"] = t_gen
        return row


def code_commit() -> str:
    """The commit that was scored (``git describe --always --dirty``): a score is a property of the code."""
    p = subprocess.run(["git", "describe", "--always", "--dirty"], cwd=ROOT, capture_output=True, text=True)
    return p.stdout.strip() or "unknown"


def summarise(rows: list[dict]) -> dict:
    n = len(rows)
    none = [r for r in rows if not r.get("error") and r["expected"] in ([], ["gas_spring"])
            and "mount_resonance" not in r["record"] and r["record"].split("/")[1] == "none"]
    in_cat = [r for r in rows if r.get("final_ok") is not None]
    return {"records": n, "right_share": sum(r["right"] for r in rows) / n,
            "false_effect_share_on_no_effect_records": (sum(r["false_effect"] for r in none) / len(none)) if none else None,
            "no_effect_records": len(none),
            "final_within_1_5x_noise_share": (sum(r["final_ok"] for r in in_cat) / len(in_cat)) if in_cat else None,
            "errors": sum(bool(r.get("error")) for r in rows),
            "targets": {"right_share": ">= 0.90", "false_effect_share": "<= 0.05", "final_within_1_5x_noise": "all"}}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=str(ROOT / "bench" / "diagnose_score.json"))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--quick", action="store_true", help="every fifth record")
    ap.add_argument("--damper", choices=["table", "whitebox", "geometric"],
                    help="only the records of this damper (e.g. geometric: the knee damper of the five-table family)")
    ap.add_argument("--seed-offset", type=int, default=0,
                    help="draw the records with seeds shifted by this much (a fresh set, not the tuned one)")
    a = ap.parse_args(argv)
    sp = [s for s in specs(a.quick, a.seed_offset) if a.damper in (None, s.damper)]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(a.workers) as ex:
        rows = list(ex.map(run_one, sp))
    summary = summarise(rows)
    summary["wall_time_s"] = time.perf_counter() - t0
    summary["seed_offset"] = a.seed_offset
    summary["commit"] = code_commit()
    summary["subset"] = {"quick": a.quick, "damper": a.damper}
    Path(a.out).write_text(json.dumps({"summary": summary, "rows": rows}, indent=1, default=str))
    for r in rows:
        print(f"{'ok ' if r['right'] else 'BAD'} {r['record']:60s} expected {r['expected']} named {r.get('named')} "
              f"final/noise {r.get('final_over_noise', float('nan')):.2f} {r.get('error', '')}")
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()

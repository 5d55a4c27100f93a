"""Score ``cosim diagnose`` on 25 records of a blind generator (``gen.py`` here).

    .venv/bin/python bench/blind/run.py --out bench/blind/score.json [ID ...]

``gen.py`` was written by a helper session from a short description of the task only (knee
damper whose shape changes with the setting, continuous voltage levels, hidden effects in its
own forms: Stribeck friction, polytropic accumulator, Bouc-Wen loop, pure dead time, an
exponential thermal fade, an *exact* series compliance solved by Newton), without reading
``tests/rigphysics.py`` or the fitting code. It is the check on physics nobody tuned the
workflow on; the first run (before the five-table family) is quoted in the README. One
record at a time, each through the CLI as a user runs it (``wall_s``: the whole command).
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(HERE))
import gen  # noqa: E402

sys.path.insert(0, str(HERE.parent))
from diagnose_score import code_commit  # noqa: E402  (one definition of the scored commit)

RECS = [
 dict(id='r00', seed=1, effects=['oil_compliance','thermal_fade'], kind='random', fs=1000, noise=0.01),  # pilot
 dict(id='r01', seed=11, effects=[], kind='random', fs=1000, noise=0.01),
 dict(id='r02', seed=12, effects=[], kind='sweep', fs=500, noise=0.02),
 dict(id='r03', seed=13, effects=[], kind='segments', fs=2000, noise=0.005),
 dict(id='r04', seed=14, effects=[], kind='random', fs=5000, noise=0.03),
 dict(id='r05', seed=21, effects=['coulomb_friction'], kind='random', fs=1000, noise=0.01, size={'coulomb_friction':0.15}),
 dict(id='r06', seed=22, effects=['coulomb_friction'], kind='segments', fs=2000, noise=0.02, size={'coulomb_friction':0.4}),
 dict(id='r07', seed=31, effects=['gas_spring'], kind='sweep', fs=1000, noise=0.01, size={'gas_spring':0.3}),
 dict(id='r08', seed=32, effects=['gas_spring'], kind='random', fs=500, noise=0.02, size={'gas_spring':0.1}),
 dict(id='r09', seed=41, effects=['hysteresis'], kind='random', fs=1000, noise=0.01, size={'hysteresis':0.3}),
 dict(id='r10', seed=42, effects=['hysteresis'], kind='segments', fs=5000, noise=0.02, size={'hysteresis':0.15}),
 dict(id='r11', seed=51, effects=['valve_dead_time'], kind='random', fs=1000, noise=0.01),
 dict(id='r12', seed=52, effects=['valve_dead_time'], kind='segments', fs=2000, noise=0.02),
 dict(id='r13', seed=61, effects=['thermal_fade'], kind='sweep', fs=1000, noise=0.01, size={'thermal_fade':0.15}),
 dict(id='r14', seed=62, effects=['thermal_fade'], kind='random', fs=500, noise=0.03, size={'thermal_fade':0.25}),
 dict(id='r15', seed=71, effects=['oil_compliance'], kind='random', fs=1000, noise=0.005, k=2e6),
 dict(id='r16', seed=72, effects=['oil_compliance'], kind='sweep', fs=2000, noise=0.01),
 dict(id='r17', seed=81, effects=['coulomb_friction','gas_spring'], kind='random', fs=1000, noise=0.01, size={'coulomb_friction':0.2,'gas_spring':0.25}),
 dict(id='r18', seed=82, effects=['thermal_fade','hysteresis'], kind='segments', fs=1000, noise=0.015, size={'thermal_fade':0.15,'hysteresis':0.25}),
 dict(id='r19', seed=91, effects=[], kind='sweep', fs=1000, noise=0.01),
 dict(id='r20', seed=92, effects=[], kind='segments', fs=500, noise=0.03),
 dict(id='r21', seed=63, effects=['thermal_fade'], kind='random', fs=1000, noise=0.01, size={'thermal_fade':0.2}),
 dict(id='r22', seed=73, effects=['oil_compliance'], kind='segments', fs=1000, noise=0.01, k=1e6),
 dict(id='r23', seed=83, effects=['valve_dead_time','gas_spring'], kind='random', fs=2000, noise=0.01, size={'gas_spring':0.2}),
 dict(id='r24', seed=74, effects=['oil_compliance'], kind='random', fs=5000, noise=0.01, k=4e6),
]
MAP = {'oil_compliance': 'oil_compressibility', 'field_hysteresis': 'hysteresis', 'bouc_wen': 'hysteresis'}


def summarize_rounds(rep):
    out = []
    for r in rep.get('rounds', []):
        sig = [(s['effect'], round(s['t'], 2), s['evidence']) for s in r.get('signatures', [])]
        tried = [(t['effect'], t.get('tier'), round(t['nrmse_held'], 4) if t.get('nrmse_held') is not None else None,
                  round(t['gain'], 3) if t.get('gain') is not None else None, t['accepted'], t.get('rejected_because'))
                 for t in r.get('tried', [])]
        out.append(dict(step=r['step'], nrmse_held=r['nrmse_held'], signatures=sig, tried=tried))
    return out

def run_one(R, work: Path) -> dict:
    csv = work / f"{R['id']}.csv"
    spec = gen.make(R['seed'], R['effects'], R['kind'], R['fs'], R['noise'], R.get('size'), str(csv), R.get('k'))
    outd = work / R['id']
    env = dict(os.environ, OPENBLAS_NUM_THREADS='1', OMP_NUM_THREADS='1')
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, '-m', 'cosim', 'diagnose', str(csv), '--out', str(outd), '-q'],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=1200)
    wall = time.perf_counter() - t0
    row = dict(id=R['id'], spec=spec, hidden=sorted(MAP.get(e, e) for e in R['effects']),
               status='ok' if p.returncode == 0 else f'rc={p.returncode}: {p.stderr[-500:]}', wall_s=wall)
    rp = outd / 'report.json'
    if p.returncode == 0 and rp.exists():
        rep = json.loads(rp.read_text())
        named = sorted(set(MAP.get(e, e) for e in rep['effects_added']))
        row.update(named_raw=rep['effects_added'], named=named, correct=named == row['hidden'],
                   false_effects=sorted(set(named) - set(row['hidden'])),
                   missed=sorted(set(row['hidden']) - set(named)),
                   family=rep['baseline']['family']['chosen'],
                   baseline_nrmse=rep['baseline']['nrmse'], final_nrmse=rep['final']['nrmse'],
                   tool_noise_floor=rep['noise_floor_nrmse'], unexplained=rep['unexplained'],
                   tool_wall_s=rep['wall_time_s'], noise_nrmse=spec['noise_nrmse'],
                   ratio=rep['final']['nrmse'] / spec['noise_nrmse'], rounds=summarize_rounds(rep))
    return row


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument('--out', default=str(HERE / 'score.json'))
    ap.add_argument('ids', nargs='*')
    a = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for R in RECS:
            if a.ids and R['id'] not in a.ids:
                continue
            row = run_one(R, Path(d))
            rows.append(row)
            print(R['id'], row['hidden'], row.get('named'), round(row.get('ratio', float('nan')), 2),
                  round(row['wall_s']), row['status'][:80], flush=True)
    ok = [r for r in rows if 'ratio' in r]
    none = [r for r in ok if not r['hidden']]
    summary = dict(records=len(rows), right=sum(r['correct'] for r in ok),
                   false_effect_records=sum(bool(r['false_effects']) for r in ok),
                   false_on_no_effect=sum(bool(r['false_effects']) for r in none), no_effect_records=len(none),
                   final_within_1_5x_noise=sum(r['ratio'] <= 1.5 for r in ok),
                   wall_s_total=sum(r['wall_s'] for r in rows), commit=code_commit())
    Path(a.out).write_text(json.dumps(dict(summary=summary, rows=rows), indent=1, default=float))
    print(json.dumps(summary))


if __name__ == '__main__':
    main()

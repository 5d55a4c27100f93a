"""Optimise the PID gains [55] on RMS_comp and cache them in ``models/optimised_gains.py``.

Usage (from the repository root, FMUs built)::

    .venv/bin/python scripts/optimise_gains.py [--valve nominal] [--step 0.0001] [--span 10] [--maxfev 40]

Objective: ``RMS_comp(F - F_d)`` [51] (lags 0-20 ms in 1 ms steps) of the controlled
Öhlins damper imitating the DAF 95 damper on the stochastic road at 60 km/h, **seed 2**
(the study scenarios use seed 1, so the tuning is judged on a road it was not fitted
to), over the first ``--span`` seconds, with the valve model ``--valve`` (the study
tuned on the nominal model and used that tuning for every valve) and the controller
sampled every ``--step`` seconds (vehicle and damper at 0.1 ms, road at 1 ms). The
search is scipy's Nelder-Mead on ``log(K_p), log(K_i), log(K_d)``, started at the
Ziegler-Nichols gains of the same loop; it runs the real co-simulation (the FMUs) for
every evaluation. The result is merged into ``models/optimised_gains.py`` (rebuild the
FMUs afterwards: ``make fmus``).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

BASE = 1e-4


def objective_scenario(valve: str, step: float, span: float, gains):
    from cosim.engine.scenario import load_scenario

    K_p, K_i, K_d = gains
    mult = int(round(step / BASE))
    return load_scenario(ROOT / "scenarios" / f"stochastic_{valve}.yaml", overrides={
        "experiment.stop": span, "experiment.step": BASE,
        "experiment.step_multiples": {"road": 10, **({"controller": mult} if mult > 1 else {})},
        "road.seed": 2, "controller.tuning": "manual", "controller.K_p": K_p, "controller.K_i": K_i,
        "controller.K_d": K_d, "controller.tuning_step": step})


def main(argv=None) -> int:
    import numpy as np
    from scipy.optimize import minimize

    from cosim.errors import CosimError
    from cosim.engine.master import simulate
    from models.controller import pid_gains
    from models.tuning import ultimate_point
    from models.valve import ValveParams

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--valve", default="nominal")
    ap.add_argument("--step", type=float, default=1e-4, help="controller sample period [s]")
    ap.add_argument("--span", type=float, default=10.0, help="simulated seconds per evaluation")
    ap.add_argument("--maxfev", type=int, default=40)
    a = ap.parse_args(argv)
    up = ultimate_point(ValveParams.preset(a.valve), a.step)
    zn = pid_gains("ziegler_nichols", up.g_0, up.T_0)
    log = []

    def J(x):
        g = tuple(float(v) for v in np.exp(x))
        try:
            r = simulate(objective_scenario(a.valve, a.step, a.span, g))
            val = float(r.metrics["rms_comp"])
        except CosimError:
            val = 1e6  # a diverging loop is the worst possible tuning
        log.append((g, val))
        print(f"  K_p={g[0]:.4g} K_i={g[1]:.4g} s K_d={g[2]:.4g} s  RMS_comp={val:.2f} N", flush=True)
        return val

    t0 = time.perf_counter()
    x0 = np.log(zn)
    J0 = J(x0)
    res = minimize(J, x0, method="Nelder-Mead",
                   options={"maxfev": a.maxfev, "xatol": 0.02, "fatol": 0.2, "initial_simplex":
                            [x0, x0 + [0.5, 0, 0], x0 + [0, 0.5, 0], x0 + [0, 0, 0.5]]})
    best = tuple(float(v) for v in np.exp(res.x))
    print(f"ZN {zn} -> {J0:.2f} N; optimised {best} -> {res.fun:.2f} N ({res.nfev} evaluations, "
          f"{time.perf_counter() - t0:.0f} s)")
    path = ROOT / "models" / "optimised_gains.py"
    ns: dict = {}
    exec(path.read_text(), ns)
    gains = dict(ns["GAINS"])
    info = dict(ns.get("INFO", {}))
    key = (a.valve, round(a.step, 9))
    gains[key] = tuple(round(v, 6) for v in best)
    info[key] = {"rms_comp_N": round(float(res.fun), 3), "zn_gains": [round(v, 6) for v in zn],
                 "rms_comp_zn_N": round(J0, 3), "evaluations": int(res.nfev), "span_s": a.span}
    body = ("\n".join(f"    {k!r}: {v!r}," for k, v in sorted(gains.items())))
    ibody = ("\n".join(f"    {k!r}: {json.dumps(v)}," for k, v in sorted(info.items())))
    text = path.read_text()
    head = text[: text.index("OBJECTIVE =")]
    path.write_text(head + f"OBJECTIVE = {OBJECTIVE!r}\n"
                    f"GAINS: dict[tuple[str, float], tuple[float, float, float]] = {{\n{body}\n}}\n"
                    f"#: per key: objective at the optimum and at the Ziegler-Nichols start\n"
                    f"INFO: dict = {{\n{ibody}\n}}\n")
    print(f"written {path}")
    from cosim.engine.fmu import leave

    leave(0)  # removes the temporary folders, then os._exit: see cosim.engine.fmu.leave


OBJECTIVE = ("RMS_comp(F - F_d) [51], lags 0-20 ms, stochastic road seed 2 at 60 km/h, first span seconds "
             "(see INFO), vehicle and damper at 0.1 ms, road at 1 ms, controller at the key's step; "
             "scipy.optimize Nelder-Mead on log gains from Ziegler-Nichols")

if __name__ == "__main__":
    raise SystemExit(main())

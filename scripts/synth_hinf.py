"""Synthesise the H-infinity controller of the ``hinf`` mode and cache it in ``models/hinf_design.py``.

Usage: ``python scripts/synth_hinf.py [--check]`` (needs python-control and slycot, the
``test`` extra). ``--check`` synthesises again and exits 1 if the cached design differs.

Design (normalised setting space, see :mod:`models.controllers`): plant ``G`` = nominal
valve [42] (tau 4.2 ms, zeta 0.6267) times a 2nd-order Padé approximation of its 2.9 ms
dead time; mixed sensitivity ``|| W1 S ; W2 K S ; W3 T ||_inf < gamma`` with

* ``W1 = g bw s / (s^2 + bw s + w0^2) + 0.05 / (s / (2 pi 0.2) + 1)``: a band weight of peak
  ``g`` between 1 and 8 Hz (``w0 = 2 pi sqrt(8) rad/s``, ``bw = 2 pi 7 rad/s``: the -3 dB
  points at 1 and 8 Hz), driver sensitivity (ISO 2631, study §5.4); the chassis (1 Hz)
  and axle (10 Hz) disturbances sit at its edges; a small low-frequency floor keeps the
  problem regular (the feedforward of [53] provides the static setting);
* ``W2 = 0.1``: the command effort;
* ``W3 = (s / wT + 0.05) / (s / (20 wT) + 1)``, ``wT = 2 pi 60 rad/s``: small complementary
  sensitivity above 60 Hz, robustness to the slower valve cells of App. D.

``g`` is the largest of 2, 3, 4, 5 that gives ``gamma < 1``.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
OUT = ROOT / "models" / "hinf_design.py"


def weights(g: float):
    import control as ct

    w0 = 2 * np.pi * np.sqrt(8.0)
    bw = 2 * np.pi * 7.0
    W1 = ct.ss(ct.tf([g * bw, 0], [1, bw, w0 ** 2]) + ct.tf([0.05], [1 / (2 * np.pi * 0.2), 1]))
    W2 = ct.ss(ct.tf([0.1], [1]))
    wT = 2 * np.pi * 60
    W3 = ct.ss(ct.tf([1 / wT, 0.05], [1 / (20 * wT), 1]))
    return W1, W2, W3


def plant():
    import control as ct

    from models.valve import SECOND_ORDER_PRESETS

    tau, z, td = SECOND_ORDER_PRESETS["nominal"]
    num, den = ct.pade(td, 2)
    return ct.ss(ct.tf([1], [tau ** 2, 2 * z * tau, 1]) * ct.tf(num, den))


PEAKS = (2.0, 3.0, 4.0, 5.0)


def synthesise(peaks=PEAKS):
    import warnings

    import control as ct

    G = plant()
    best = None
    for g in peaks:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            K, _, info = ct.mixsyn(G, *weights(g))
        gamma = float(info[0])
        if gamma < 1.0:
            best = (g, gamma, K)
    if best is None:
        raise RuntimeError("no weight peak g gives gamma < 1")
    g, gamma, K = best
    f = np.array([1.0, 2.0, 4.0, 8.0, 10.0])
    # |S| from the two frequency responses (no closed-loop realisation, which is ill-conditioned here)
    S_mag = np.abs(np.array([1.0 / (1.0 + complex(G(1j * 2 * np.pi * fi)) * complex(K(1j * 2 * np.pi * fi)))
                             for fi in f]))
    cl_stable = bool(np.all(np.real(ct.poles(ct.feedback(ct.minreal(G * K, verbose=False), 1))) < 0))
    return {"g": g, "gamma": gamma, "A": np.asarray(K.A).tolist(), "B": np.asarray(K.B)[:, 0].tolist(),
            "C": np.asarray(K.C)[0].tolist(), "D": float(np.asarray(K.D)[0, 0]), "S_1_2_4_8_10_Hz": S_mag.tolist(),
            "closed_loop_stable": cl_stable}


def render(d: dict) -> str:
    return f'''"""Cached H-infinity controller of the ``hinf`` mode (data; regenerate with ``scripts/synth_hinf.py``).

Continuous-time state space ``x' = A x + B e``, ``y = C x + D e`` from the normalised error
[54] to the setting correction; mixed sensitivity on the nominal valve with a Padé dead
time (see the script). ``G_PEAK``: the 1-8 Hz weight peak; ``GAMMA``: the achieved
H-infinity norm; ``S_BAND``: ``|S|`` of the continuous loop at 1, 2, 4, 8, 10 Hz.
"""

G_PEAK = {d["g"]!r}
GAMMA = {d["gamma"]!r}
S_BAND = {d["S_1_2_4_8_10_Hz"]!r}
CLOSED_LOOP_STABLE = {d["closed_loop_stable"]!r}
A = {d["A"]!r}
B = {d["B"]!r}
C = {d["C"]!r}
D = {d["D"]!r}
'''


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="compare with the cached design, exit 1 if different")
    a = ap.parse_args(argv)
    if a.check:  # the cached peak and the next one up (which must give gamma >= 1): two syntheses, not four
        from models import hinf_design as c

        d = synthesise(tuple(g for g in PEAKS if c.G_PEAK <= g <= c.G_PEAK + 1.0))
        ok = abs(c.GAMMA - d["gamma"]) <= 1e-6 * d["gamma"] and c.G_PEAK == d["g"]
        print(f"cached gamma {c.GAMMA:.6g}, fresh {d['gamma']:.6g}: {'same' if ok else 'DIFFERENT'}")
        return 0 if ok else 1
    d = synthesise()
    OUT.write_text(render(d))
    print(f"wrote {OUT}: g = {d['g']}, gamma = {d['gamma']:.4g}, |S| 1-10 Hz = "
          f"{[round(x, 3) for x in d['S_1_2_4_8_10_Hz']]}, stable = {d['closed_loop_stable']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

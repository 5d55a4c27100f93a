"""Cached PID gains from ``scripts/optimise_gains.py`` (data; regenerate with that script, do not edit).

``GAINS[(valve, step)] = (K_p, K_i [s], K_d [s])``: the gains minimising RMS_comp(F - F_d)
on the optimisation road (see :data:`OBJECTIVE`), for the loop with the named valve model
and the controller sampled every ``step`` seconds.
"""

OBJECTIVE = "RMS_comp(F - F_d) [51], lags 0-20 ms, stochastic road seed 2 at 60 km/h, first span seconds (see INFO), vehicle and damper at 0.1 ms, road at 1 ms, controller at the key's step; scipy.optimize Nelder-Mead on log gains from Ziegler-Nichols"
GAINS: dict[tuple[str, float], tuple[float, float, float]] = {
    ('nominal', 0.0001): (2.032039, 0.003071, 0.002886),
    ('nominal', 0.001): (2.78778, 0.003636, 0.001315),
}
#: per key: objective at the optimum and at the Ziegler-Nichols start
INFO: dict = {
    ('nominal', 0.0001): {"rms_comp_N": 297.055, "zn_gains": [1.282495, 0.009071, 0.002268], "rms_comp_zn_N": 370.794, "evaluations": 30, "span_s": 10.0},
    ('nominal', 0.001): {"rms_comp_N": 379.354, "zn_gains": [1.153583, 0.009672, 0.002418], "rms_comp_zn_N": 495.4, "evaluations": 30, "span_s": 10.0},
}

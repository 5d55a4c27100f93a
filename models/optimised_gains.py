"""Cached PID gains from ``scripts/optimise_gains.py`` (data; regenerate with that script, do not edit).

``GAINS[(valve, step)] = (K_p, K_i [s], K_d [s])``: the gains minimising RMS_comp(F - F_d)
on the optimisation road (see :data:`OBJECTIVE`), for the loop with the named valve model
and the controller sampled every ``step`` seconds.
"""

OBJECTIVE = "not yet optimised"
GAINS: dict[tuple[str, float], tuple[float, float, float]] = {}

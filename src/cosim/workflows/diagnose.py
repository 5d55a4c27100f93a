"""Discrepancy workflow: ``cosim diagnose DATA --out DIR``.

Measured rig data (stroke ``q`` and velocity ``v`` positive in compression, voltage
``u``, force ``F`` positive when resisting compression) are put beside our damper
model, the disagreement is located, the missing physical effect is named from
evidence, added to the model, and the gap is shown to shrink in a re-simulation of the
calibrated FMU.

1. **Baseline first** (:mod:`cosim.workflows.baseline`): monotone soft/hard force-velocity tables
   with free compression and rebound branches, a convex bleed zone and a common value at
   rest, interpolated by a fitted first-order valve on the scaled voltage - any real
   damper's static characteristic, on a grid refined where the fitted curves bend. A
   record at constant voltage gets one table and no valve.
2. **Disagreement**: ``nrmse = rms(F_model - F_meas) / std(F_meas)`` over the fit part
   (first ``fit_fraction`` = 70 % of the samples in motion, :func:`cosim.workflows.baseline.fit_split`)
   and the held-out part (the rest), which
   the fit never sees.
3. **Evidence** (:mod:`cosim.workflows.signatures`): each catalogue effect has a signature test on
   the current residual (friction: a jump across v = 0; gas spring: correlation with
   stroke; hysteresis: loop opening; oil compressibility: a velocity-driven lag, checked
   against a resonance by band; valve dead time / second order: residual after voltage
   steps; thermal fade: drift across time). Only effects with evidence are fitted.
4. **Fit and select**: each candidate is added and refitted (its own and the accepted
   effects' time constants free, and the valve's for a valve effect or a force lag, which
   the baseline's valve time constant absorbed in part); the one with the lowest held-out nrmse is accepted if (a) it lowers the held-out nrmse by at least
   ``min_gain`` (5 %) relative, (b) it removes at least 25 % of the held-out excess over
   the noise floor (``nrmse^2 - floor^2``) or lowers the held-out nrmse by twice
   ``min_gain``, and (c) its parameters are physical and not
   at a search bound; otherwise the report says which rule rejected it. When no candidate
   with evidence (t >= 5) is accepted, those with weak evidence (3 <= t < 5) are tried with
   twice the gain required. Repeat on the new residual; each later round first refits the
   accepted effects as a candidate is fitted (:func:`refit_current`), so that a candidate
   is credited only with what its own term adds.
5. **Noise floor** (:func:`cosim.workflows.signatures.noise_floor`): the measurement noise from the
   best model's residual (robust spread of its first difference), as nrmse. Within 1.15x
   of it only candidates with strong evidence (``t >= T_NEAR_FLOOR`` = 7) are tried, and the
   gain they need is half of what is left above the floor (at least 1 %, at most ``min_gain``); a final
   nrmse above 1.5x of it is **unexplained**. With a step voltage the switch instants are
   located inside their sample intervals (:meth:`cosim.workflows.baseline.Model.locate_switches`)
   after the baseline and after each accepted effect (a dead time is traded against them
   by sub-sample shifts); with the effects chosen, the voltage-indexed families (three
   tables, then five) are tried once more (:func:`revisit_family`); when the selection ended unexplained or on
   a candidate at its search bound it is run again on the richer families (:func:`retry_family`); and when the
   final is above 1.15x the floor, the knots are placed again on the final tables (:func:`revisit_knots`) and
   a final series compliance is refitted with lighter table smoothing (:func:`revisit_smoothing`).
6. **Add it to the model**: ``damper_calibrated.fmu`` is our damper FMU with the fitted
   tables and the accepted effects as start values; ``final.nrmse`` comes from
   re-simulating it through the master on the measured inputs (a ``Rig`` FMU replaying
   them), not from the fitting code.

**Output, all or nothing.** Every file (``damper_calibrated.fmu``, ``damper_calibrated.yaml``, the figures,
``report.md``, ``report.json``) is first written into a hidden staging folder inside ``out``; the FMU is
re-simulated and verified there (:func:`verify_resimulation`), and only then is the set moved into ``out``
(:func:`_commit`), with ``report.json`` last: it is the mark of a complete set, and it names the FMU's GUID
and how it was verified. An error or a signal (SIGINT, SIGTERM: :mod:`cosim.engine.interrupt`) before that
leaves ``out`` as it was (a folder this call created is removed again); a signal during the move is held
until the set is complete, then raised (:class:`~cosim.errors.Interrupted`, exit 130/143).
"""
from __future__ import annotations

import json
import math
import numbers
import os
import shutil
import tempfile
import time
import uuid
import zipfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .baseline import EFFECT_PARAMS, LINEAR_UNITS, NONLINEAR, FitResult, Model, Record, hat_matrix
from .data import DataError, RigData, load_rig_data
from ..engine import interrupt
from ..engine.fmu import REPO_ROOT
from ..engine.results import atomic_write, prepare_out_dir
from ..errors import CosimError, FMUError, Interrupted, OutputError, SimulationError
from .signatures import T_EVIDENCE, noise_floor, signatures

#: samples analysed at most (after decimation): 60 s at 1 kHz; longer records are cut (the report says so)
MAX_SAMPLES = 60_000
#: alternative forms of one physical effect: at most one of each pair in a model
VARIANTS = ({"hysteresis", "field_hysteresis", "bouc_wen"}, {"oil_compressibility", "oil_compliance"})
FAMILY = {"field_hysteresis": "hysteresis", "bouc_wen": "hysteresis", "oil_compliance": "oil_compressibility"}
VALVE_ONLY = ("valve_dead_time", "valve_second_order", "field_hysteresis")
#: candidates fitted with the valve's time constant free: a valve effect, or a force lag, which the baseline's
#: valve time constant absorbed in part while it was missing
LAGS_WITH_VALVE = ("valve_dead_time", "valve_second_order", "oil_compressibility", "oil_compliance")
NO_EFFECT_FACTOR = 1.15
UNEXPLAINED_FACTOR = 1.5
EXCESS_SHARE = 0.25


class DiagnoseError(CosimError, ValueError):
    """An option of :func:`diagnose` outside its range: names the option, the constraint and the value (exit 2)."""

    exit_code = 2


def _real(x) -> bool:
    return isinstance(x, numbers.Real) and not isinstance(x, bool)


def check_options(fs: float | None = None, min_gain: float = 0.05, max_effects: int = 3,
                  duration: float | None = None) -> None:
    """Refuse options :func:`diagnose` cannot honour, before any work, with a :class:`DiagnoseError` naming each.

    ``fs`` None or a finite rate > 0 [Hz]; ``min_gain`` a finite fraction in [0, 1) (a relative held-out
    improvement: at 1 or above, or NaN, no effect could ever be accepted); ``max_effects`` an integer >= 0
    (0: the baseline only); ``duration`` None (the whole record) or a finite time > 0 [s]."""
    problems = []
    if fs is not None and not (_real(fs) and math.isfinite(fs) and fs > 0):
        problems.append(f"fs (--fs) must be a finite sampling rate > 0 Hz, or None for 1000 Hz; got {fs!r}")
    if not (_real(min_gain) and math.isfinite(min_gain) and 0 <= min_gain < 1):
        problems.append(f"min_gain (--min-gain) must be a finite fraction in [0, 1), the relative held-out "
                        f"improvement an effect must bring (0.05 = 5 %); got {min_gain!r}")
    if not (isinstance(max_effects, numbers.Integral) and not isinstance(max_effects, bool) and max_effects >= 0):
        problems.append(f"max_effects (--max-effects) must be an integer >= 0 (0: the baseline only); "
                        f"got {max_effects!r}")
    if duration is not None and not (_real(duration) and math.isfinite(duration) and duration > 0):
        problems.append(f"duration (--duration) must be a finite time > 0 s, or None for the whole record; "
                        f"got {duration!r}")
    if problems:
        raise DiagnoseError("diagnose: " + "; ".join(problems))


@dataclass(frozen=True, eq=False)
class DiagnoseResult(Mapping):
    """What :func:`diagnose` (and ``cosim.diagnose``) returns: the report, typed, and its files.

    A read-only mapping over the content of ``report.json`` (``result["final"]["nrmse"]``),
    with typed views of what an engineer asks first. nrmse = rms(F_model - F_meas) /
    std(F_meas), dimensionless; force in N, positive when it resists compression.

    * ``folder``: where ``report.json``, ``report.md``, the plots, ``damper_calibrated.fmu``
      and ``damper_calibrated.yaml`` were written;
    * ``parameters``: the calibrated ControllableDamper FMU's parameter values (SI), as in
      ``damper_calibrated.yaml``;
    * ``effects``, ``baseline_nrmse``, ``final_nrmse``, ``noise_floor_nrmse``,
      ``unexplained``, ``fmu``, ``figures``: from the report.
    """

    report: dict
    folder: Path
    parameters: dict = field(default_factory=dict)

    def __getitem__(self, key):
        return self.report[key]

    def __iter__(self):
        return iter(self.report)

    def __len__(self):
        return len(self.report)

    @property
    def effects(self) -> tuple[str, ...]:
        """The catalogue effects added, in the order they were added."""
        return tuple(self.report["effects_added"])

    @property
    def baseline_nrmse(self) -> float:
        return float(self.report["baseline"]["nrmse"])

    @property
    def final_nrmse(self) -> float:
        """Of the re-simulated calibrated FMU (or of the fitting model when re-simulation is off)."""
        return float(self.report["final"]["nrmse"])

    @property
    def noise_floor_nrmse(self) -> float:
        return float(self.report["noise_floor_nrmse"])

    @property
    def unexplained(self) -> bool:
        """Final nrmse above ``UNEXPLAINED_FACTOR`` times the noise floor."""
        return bool(self.report["unexplained"])

    @property
    def fmu(self) -> Path:
        return Path(self.report["final"]["fmu"])

    @property
    def figures(self) -> list[Path]:
        return [self.folder / f for f in self.report.get("figures", [])]


@dataclass
class Prepared:
    """Data ready for fitting: the record, the voltage range and whether a valve acts."""

    data: RigData
    rec: Record
    u_lo: float
    u_hi: float
    has_valve: bool


def check_data(d: RigData, n_params: int = 80) -> None:
    """Reject data the workflow cannot judge, with a :class:`DataError` naming the problem.

    Too few rows (fewer than 10 per model parameter), a constant force or velocity, and a
    time column whose scale contradicts the velocity (``v`` against ``dq/dt``: a factor near
    1000 means milliseconds declared as seconds)."""
    src = d.source or "data"
    n = len(d.t)
    if n < 10 * n_params:
        raise DataError(f"{src}: {n} row{'s' if n != 1 else ''}, the workflow needs at least {10 * n_params} "
                        f"(10 per model parameter, {n_params} parameters)")
    for name, x, unit in (("force", d.F, "N"), ("velocity", d.v, "m/s"), ("displacement", d.q, "m")):
        if not np.ptp(x) > 0:
            raise DataError(f"{src}: column {name} is constant ({x[0]:g} {unit}): nothing to fit")
    dqdt = np.gradient(d.q, d.t)
    ratio = float(np.dot(d.v, dqdt) / max(np.dot(dqdt, dqdt), 1e-300))
    if not 0.2 < ratio < 5.0:
        hint = (" - the time column looks like milliseconds declared as seconds" if 300 < ratio < 3000 else
                " - the time column looks like seconds declared as milliseconds" if 3e-4 < ratio < 3e-3 else "")
        raise DataError(f"{src}: velocity is {ratio:.4g} x the derivative of the displacement over the time "
                        f"column (expected 1){hint}; check the time, displacement and velocity units")
    if d.fs < 50.0:
        raise DataError(f"{src}: sampling rate {d.fs:.3g} Hz is below 50 Hz; a damper record needs more "
                        f"(is the time column in the declared unit?)")


def _cut(d: RigData, sl: slice, meta: dict) -> RigData:
    """The samples ``sl`` of ``d`` as copies (a view would keep the whole record in memory)."""
    return RigData(*(None if x is None else np.array(x[sl]) for x in (d.t, d.q, d.v, d.u, d.F, d.T)), d.source, meta)


def prepare(path, fs: float | None = None, duration: float | None = None) -> Prepared:
    """Load and check the record; above 1.5 kHz (or above ``fs``) keep every k-th sample (k the integer
    ratio to about 1 kHz, or to ``fs``). Plain decimation, no filter: the noise stays white, and the
    model, which is sampled like the record, stays exact on the coarser grid."""
    raw = load_rig_data(path)
    if len(raw.t) < 2:
        raise DataError(f"{raw.source}: {len(raw.t)} row: the workflow needs a time series")
    check_data(raw)
    target = fs if fs is not None else 1000.0
    k = int(raw.fs // target) if raw.fs > 1.5 * target else 1
    data, n_raw = raw, len(raw.t)
    if k > 1:
        data = _cut(raw, slice(0, None, k), {**raw.meta, "decimated_by": k})
    del raw  # the cut copies: a 2 M-row record's columns (80 MB) are not held by views for the whole run
    if duration is not None:
        data = data.window(data.t[0], data.t[0] + duration)
    if len(data.t) > MAX_SAMPLES:  # a long record: its first MAX_SAMPLES samples (fit 70 %, held-out 30 %)
        data = _cut(data, slice(0, MAX_SAMPLES), {**data.meta, "analysed_samples": MAX_SAMPLES,
                                                   "record_samples": n_raw})
    check_data(data)
    u_lo, u_hi = voltage_range(data.u)
    has_valve = u_hi - u_lo > 0.05
    if not has_valve:
        u_hi = u_lo + 1.0
    data = uniform_time(data)
    rec = Record(data.t - data.t[0], data.q, data.v, data.u, data.F)
    return Prepared(data, rec, u_lo, u_hi, has_valve)


#: width [samples] of the running median whose extremes give the voltage range (:func:`voltage_range`)
U_RANGE_MEDIAN = 5


def voltage_range(u: np.ndarray) -> tuple[float, float]:
    """The measured voltage range ``(u_lo, u_hi)`` [V] that the fitted setting maps to 0 and 1.

    The extremes of a running median of :data:`U_RANGE_MEDIAN` samples: a level held for three samples
    or more is inside the range, while a one- or two-sample spike is not (the Dyke record's command
    overshoots by 0.09 V for one sample at each switch). Quantiles would cut off a real level: blind r21
    holds 2.99 V for its last 0.2 s (1 % of the record), so its 99th percentile, 2.82 V, clipped the
    setting there and left 130 N of residual in that held-out span. ``u`` shape (n,)."""
    from scipy.ndimage import median_filter

    m = median_filter(np.asarray(u, float), size=min(U_RANGE_MEDIAN, len(u)), mode="nearest")
    return float(m.min()), float(m.max())


def uniform_time(data: RigData) -> RigData:
    """The record on a uniform time grid, as the fit and the re-simulation assume it.

    The step is the mean step ``(t[-1] - t[0]) / (n - 1)``. Time stamps within half a step of
    that grid (rounded stamps, e.g. 0.1 ms resolution at 3 kHz) are replaced by it; the largest
    deviation is kept as ``meta["time_jitter_s"]``. Taking the first interval as the step, with
    such stamps, put the replay 20 samples out of step after 12 s. Sampling that strays further
    is resampled onto the grid (:meth:`RigData.resample`, ``meta["resampled_hz"]``)."""
    import dataclasses

    n = len(data.t)
    h = float(data.t[-1] - data.t[0]) / (n - 1)
    grid = data.t[0] + np.arange(n) * h
    jitter = float(np.max(np.abs(data.t - grid)))
    if jitter > 0.5 * h:
        return data.resample(1.0 / h)
    return dataclasses.replace(data, t=grid, meta={**data.meta, "time_jitter_s": jitter})


MID_GAIN = 0.05


#: the voltage-indexed families tried after the soft/hard pair, by their interior tables (``Model.mid``)
FAMILIES = {1: "voltage-indexed family: soft, mid (f = 0.5), hard tables, piecewise linear in f",
            3: "voltage-indexed family of five tables, the control curves of a cubic B-spline in f (through soft at f = 0 "
               "and hard at f = 1)"}


def _family_model(prep: Prepared, model: Model, mid: int) -> Model:
    """A model with ``mid`` interior tables on ``model``'s knots, switch instants and compliance start."""
    m = Model(prep.rec, prep.u_lo, prep.u_hi, has_valve=True, mid=mid)
    m.set_knots(model.knots, model.v_conv)
    m.c_start = getattr(model, "c_start", None)
    if model.switch_idx is not None:
        m.phi = model.phi.copy()
        m._set_valve_voltage()
    return m


def fit_baseline(prep: Prepared):
    """The baseline: soft/hard tables [39] on refined knots; a voltage-indexed family (a third, f = 0.5
    table; then five tables at f = 0, 0.25, 0.5, 0.75, 1) replaces it when it lowers the held-out nrmse of the
    best so far by at least ``MID_GAIN`` (5 %) relative. Returns ``(model, fit, family report)``."""
    rec = prep.rec
    model = Model(rec, prep.u_lo, prep.u_hi, has_valve=prep.has_valve)
    base = model.fit(())
    base = model.locate_switches(base)
    model.refine_knots(base)
    base = model.fit((), base.nonlinear)
    base = model.polish_knots(base)
    base = model.locate_switches(base)
    fam = {"linear_in_f_nrmse_held": base.nrmse_held, "chosen": "soft/hard tables, linear in f [39]"}
    if not prep.has_valve:
        return model, base, fam
    best_m, best = model, base
    for mid, key in ((1, "three_level_nrmse_held"), (3, "five_level_nrmse_held")):
        m = _family_model(prep, model, mid)
        b = m.locate_switches(m.fit((), base.nonlinear))
        fam[key] = b.nrmse_held
        if b.nrmse_held < (1.0 - MID_GAIN) * best.nrmse_held:
            fam["chosen"] = FAMILIES[mid]
            best_m, best = m, b
        elif mid == 1:
            break  # no gain from a mid table: the force is linear in the setting, five tables would not help
    return best_m, best, fam


def revisit_family(prep: Prepared, model: Model, fit: FitResult, family: dict):
    """With the effects in place, try the next voltage-indexed families again (a valve effect, a gas spring or a
    loop can hide what more tables gain at the baseline): each replaces the current one when it lowers the
    held-out nrmse of the final model by at least ``MID_GAIN``, and the next is tried only after a gain (soft/hard,
    then three tables, then five). Updates ``family``; returns ``(model, fit)``."""
    if not prep.has_valve:
        return model, fit
    while (nxt := {0: 1, 1: 3}.get(model.mid)) is not None:
        m3 = _family_model(prep, model, nxt)
        try:
            f3 = m3.locate_switches(m3.fit(fit.effects, dict(fit.nonlinear), max_nfev=15))
        except (ValueError, np.linalg.LinAlgError):
            return model, fit
        tag = {1: "three_level", 3: "five_level"}[nxt]
        family[f"{tag}_final_nrmse_held"] = f3.nrmse_held
        family.setdefault("final_nrmse_held_before_revisit", fit.nrmse_held)
        if not (f3.nrmse_held < (1.0 - MID_GAIN) * fit.nrmse_held and all(
                _physical(f3, e, m3.std) is None for e in f3.effects)):
            break
        family["chosen"] = FAMILIES[nxt] + " (chosen with the effects in place)"
        model, fit = m3, f3
    return model, fit


def retry_family(prep: Prepared, model: Model, base: FitResult, selection: tuple, family: dict, min_gain: float,
                 max_effects: int, progress=print):
    """When the selection stopped on a candidate rejected only for a parameter at its search bound, or ended
    **unexplained** (above ``UNEXPLAINED_FACTOR`` x the noise floor), run it again on the next richer
    voltage-indexed families (three, then five tables). A 6 % gas spring under a geometric sweep (tuned s49)
    ended at 4.5x the floor with nothing named beside three tables (the spring took it to 3.3x), beside five to
    1.0x; blind r16 (a compliance) and r18 (a loop and a fade) ended at 5.7x and 4.3x, rerun at 1.15x and
    1.10x with the right effects. A static curve too poor for the record
    makes an effect's fit run away: a 20 % exponential thermal fade (blind r21) fitted beside soft/hard tables ran
    tau_th to its 500 s bound (held-out 0.106), beside five tables it took 19.8 s (true 19.5 s, held-out 0.013); the
    baseline could not show the richer family's gain, which the fade hid (1.6 %). Not run when the selection ended
    within ``NO_EFFECT_FACTOR`` x the noise floor: there a bound is the answer (a dead time of zero), not a runaway,
    and the rerun cost the 2 M-row benchmark 2 x 400 s for nothing. The new selection is kept when it
    lowers the held-out nrmse by ``MID_GAIN`` (the best family of those that do); its rounds are added to the report, marked ``family_retry``.
    Returns ``(model, base, selection)``."""
    final, steps, rounds, floor = selection
    last = rounds[-1]["tried"] if rounds else []
    if final.nrmse_held <= NO_EFFECT_FACTOR * floor:  # at the noise floor a richer family has nothing to explain
        return model, base, selection
    bound = any((t.get("rejected_because") or "").endswith("at its search bound") for t in last)
    if not prep.has_valve or model.mid == 3 or not (bound or final.nrmse_held > UNEXPLAINED_FACTOR * floor):
        return model, base, selection
    best = None
    for nxt in {0: (1, 3), 1: (3,)}[model.mid]:
        m = _family_model(prep, model, nxt)
        try:
            b = m.locate_switches(m.fit((), base.nonlinear))
            f2, s2, r2, fl2 = select_effects(m, b, prep.has_valve, min_gain, max_effects, progress)
        except (ValueError, np.linalg.LinAlgError):
            continue
        family.setdefault("family_retry", []).append({"family": FAMILIES[nxt], "effects": list(f2.effects),
                                                      "nrmse_held": f2.nrmse_held})
        if f2.effects and f2.nrmse_held < (1.0 - MID_GAIN) * (final if best is None else best[2][0]).nrmse_held:
            best = (nxt, m, (f2, s2, r2, fl2), b)
    if best is None:
        return model, base, selection
    nxt, m, (f2, s2, r2, fl2), b = best
    family["chosen"] = FAMILIES[nxt] + " (chosen when a candidate ran to a bound beside the baseline's)"
    for r in r2:
        r["family_retry"] = FAMILIES[nxt]
    return m, b, (f2, s2, rounds + r2, min(floor, fl2))


def revisit_knots(model: Model, fit: FitResult, family: dict) -> FitResult:
    """Run when the final held-out nrmse is above ``NO_EFFECT_FACTOR`` x the noise floor. With the effects in
    place, place the knots again where the fitted tables bend (:meth:`Model.refine_knots`,
    then :meth:`Model.polish_knots`): the baseline placed them on a curve that a lag or a loop had smeared. Kept
    when the held-out nrmse falls by at least ``MID_GAIN`` with every effect still physical; returns the fit."""
    k0, vc0 = model.knots.copy(), model.v_conv
    try:
        model.refine_knots(fit)
        f2 = model.polish_knots(model.fit(fit.effects, dict(fit.nonlinear), max_nfev=15))
    except (ValueError, np.linalg.LinAlgError):
        f2 = None
    family["knots_replaced_with_effects"] = False
    if f2 is not None and f2.nrmse_held < (1.0 - MID_GAIN) * fit.nrmse_held and all(
            _physical(f2, e, model.std) is None for e in f2.effects):
        family["knots_replaced_with_effects"] = True
        family["knots_final_nrmse_held"] = [fit.nrmse_held, f2.nrmse_held]
        return f2
    model.set_knots(k0, vc0)
    return fit


def revisit_smoothing(model: Model, fit: FitResult, family: dict) -> FitResult:
    """Run, after :func:`revisit_knots`, when the final model has a series compliance (``oil_compliance``) and its
    held-out nrmse is above ``NO_EFFECT_FACTOR`` x the noise floor. The compliance's tables are fitted under a
    heavy slope-smoothness weight (:data:`cosim.workflows.baseline.COMPLIANCE_SMOOTH_WEIGHT`), which keeps its
    fixed point off spiky tables but spreads a sharp blow-off knee over several knots; refit once with
    :data:`cosim.workflows.baseline.COMPLIANCE_REVISIT_WEIGHT`, from the final parameters. The named effects do
    not change. Kept when the held-out nrmse falls by at least ``MID_GAIN`` with every effect physical (the
    model keeps the lighter weight); otherwise the weight and the fit are restored. Records the outcome in
    ``family["compliance_smoothing"]``; returns the fit."""
    from .baseline import COMPLIANCE_REVISIT_WEIGHT

    w0 = model.compliance_smooth
    model.compliance_smooth = COMPLIANCE_REVISIT_WEIGHT
    try:
        f2 = model.fit(fit.effects, dict(fit.nonlinear), max_nfev=15)
    except (ValueError, np.linalg.LinAlgError):
        f2 = None
    kept = bool(f2 is not None and f2.nrmse_held < (1.0 - MID_GAIN) * fit.nrmse_held and all(
        _physical(f2, e, model.std) is None for e in f2.effects))
    family["compliance_smoothing"] = {"weight_before": w0, "weight_tried": COMPLIANCE_REVISIT_WEIGHT,
                                      "nrmse_held": [fit.nrmse_held, None if f2 is None else f2.nrmse_held],
                                      "kept": kept}
    if kept:
        return f2
    model.compliance_smooth = w0
    return fit


def evidence(model: Model, fit: FitResult, has_valve: bool):
    """Signature tests on the residual of ``fit`` (:func:`cosim.workflows.signatures.signatures`)."""
    rec = model.rec
    soft, hard = fit.tables(model.M)
    dF_valve = (hat_matrix(rec.v, model.knots) @ (hard - soft)) * fit.f
    r = rec.F - fit.F
    band = max(0.25 * model.v_conv, float(np.quantile(np.abs(rec.v), 0.03)))
    return signatures(r, t=rec.t, q=rec.q, v=rec.v, u=rec.u, f=fit.f, F_model=fit.F, dF_valve=dF_valve,
                      F_meas=rec.F, v_band=band, effects_on=fit.effects, has_valve=has_valve)


def _physical(fit: FitResult, effect: str, std: float) -> str | None:
    """Why the fitted parameters of ``effect`` are unphysical or at a bound, or None."""
    nl_names, lin_names = EFFECT_PARAMS[effect]
    bad = [n for n in nl_names if n in fit.at_bound]
    if bad:
        return ", ".join(f"{n} = {fit.nonlinear[n]:.4g} {NONLINEAR[n][0]} at its search bound" for n in bad)
    contrib = [fit.linear.get(n, 0.0) * fit.column_rms.get(n, 0.0) for n in lin_names]
    if lin_names and max(contrib) <= 1e-3 * std:
        return ", ".join(f"{n} = {fit.linear.get(n, 0.0):.3g} {LINEAR_UNITS[n]} at its bound 0 (the physical sign)"
                         for n in lin_names)
    return None


def _params_report(fit: FitResult, effect: str) -> dict:
    nl_names, lin_names = EFFECT_PARAMS[effect]
    out = {}
    for n in nl_names:
        unit, lo, hi, *_ = NONLINEAR[n]
        out[n] = {"value": fit.nonlinear[n], "unit": unit, "at_bound": n in fit.at_bound}
    for n in lin_names:
        out[n] = {"value": fit.linear.get(n, 0.0), "unit": LINEAR_UNITS[n], "at_bound": fit.linear.get(n, 0.0) <= 0}
    return out


T_WEAK = 3.0
#: within NO_EFFECT_FACTOR of the noise floor, a candidate needs t >= T_NEAR_FLOOR (a local effect, e.g. a
#: small friction jump, barely moves the global nrmse but its signature stays unmistakable). On the 16
#: no-effect records of the score and of a fresh draw (``bench/diagnose_score.py --seed-offset 1000``) the
#: largest signed t of any signature was 5.1; friction that the tables had mostly absorbed showed 8.9-20
T_NEAR_FLOOR = 7.0
#: near the floor the held-out gain required is half of what is left above the floor, ``1 - floor/nrmse``,
#: and at least this (the 5 % of ``min_gain`` may be more than is left: a friction at 1.01x the floor)
NEAR_FLOOR_MIN_GAIN = 0.01


def _candidates(sigs, current: FitResult, has_valve: bool, t_min: float, tried: set) -> list:
    """Catalogue effects (with their variants) whose signature has the predicted sign and ``t >= t_min``."""
    cands = []
    for s in sigs:
        ok = (s.evidence and _signed_t(s) >= t_min) if t_min >= T_EVIDENCE else (not s.evidence and _signed_t(s) >= t_min)
        if ok and s.effect not in current.effects:
            cands.append(s.effect)
            if s.effect == "hysteresis":
                cands += ["field_hysteresis", "bouc_wen"] if has_valve else ["bouc_wen"]
            if s.effect == "oil_compressibility":
                cands.append("oil_compliance")
    return [c for c in dict.fromkeys(cands) if (has_valve or c not in VALVE_ONLY) and c not in current.effects
            and c not in tried and not any(len({c, *current.effects} & group) > 1 for group in VARIANTS)]


def _signed_t(s) -> float:
    """The signature's t in the direction its effect predicts (thermal fade: a negative trend)."""
    return -s.t if s.effect == "thermal_fade" else s.t


def _judge(model: Model, current: FitResult, cands: list, floor: float, min_gain: float, excess_share: float,
           rnd: dict, label: str, escape_gain: float):
    """Fit ``cands``, record each in ``rnd['tried']`` with its verdict; return ``(effect, fit)`` of the best
    accepted one or None."""
    fits = fit_candidates(model, current, cands)
    chosen = None
    for e, ft in sorted(fits.items(), key=lambda kv: kv[1].nrmse_held):
        gain = 1.0 - ft.nrmse_held / current.nrmse_held
        ex0 = current.nrmse_held ** 2 - floor ** 2
        ex1 = ft.nrmse_held ** 2 - floor ** 2
        why = _physical(ft, e, model.std)
        if why is None and gain < min_gain:
            why = f"held-out nrmse improves by {100 * gain:.1f} % (< {100 * min_gain:.2g} % required)"
        if why is None and ex0 > 0 and (ex0 - ex1) < excess_share * ex0 and gain < escape_gain:
            why = (f"removes {100 * (ex0 - ex1) / ex0:.0f} % of the held-out excess over the noise floor "
                   f"(< {100 * excess_share:.0f} % required, or a gain of {100 * escape_gain:.0f} %)")
        rnd["tried"].append({"effect": e, "tier": label, "nrmse_fit": ft.nrmse_fit, "nrmse_held": ft.nrmse_held,
                             "gain": gain, "parameters": _params_report(ft, e),
                             "accepted": why is None and chosen is None, "rejected_because": why})
        if why is None and chosen is None:
            chosen = (e, ft)
    return chosen


def _fit_candidate(args):
    model, current, c = args
    new = () if c is None else (c,)
    free = tuple(p for e in new + current.effects for p in EFFECT_PARAMS[e][0]) + (
        ("tau",) if any(e in LAGS_WITH_VALVE for e in new + current.effects) else ())
    effects = current.effects + new
    # a compliance's fixed point starts from the accepted compliance's slope, else from the static tables'
    model.c_start = (model.compliance_slope(current.p, current.f, current.nonlinear) if "oil_compliance" in
                     current.effects else None)
    fit = model.fit(effects, dict(current.nonlinear), free=free, max_nfev=15)
    if c == "oil_compliance":
        # a second start: the constant lag's tables (already lagged) and k_oil = median slope / tau_c. The
        # compliance's cost is rough in the tables' slope; on a VDA record with k_s = 1.1e6 N/m the static start
        # ended at held-out 0.088 and this one at 0.024 (the constant lag: 0.079)
        keep = model.c_start
        try:
            lag = _fit_candidate((model, current, "oil_compressibility"))
            c0 = model.compliance_slope(lag.p, lag.f)
            lo, hi, _ = model.nl_bounds("k_oil")
            nl = {**current.nonlinear, **{k: v for k, v in lag.nonlinear.items() if k != "tau_c"}}
            nl["k_oil"] = float(np.clip(np.median(np.maximum(c0, 1.0)) / lag.nonlinear["tau_c"], lo, hi))
            model.c_start = c0
            other = model.fit(effects, nl, free=free, max_nfev=15)
            if other.nrmse_fit < fit.nrmse_fit:
                fit = other
        except (ValueError, np.linalg.LinAlgError):
            pass
        finally:
            model.c_start = keep
    return fit


def refit_current(model: Model, current: FitResult) -> FitResult | None:
    """``current`` refitted as a candidate is (its effects' parameters free, from its values), so that a
    candidate is credited only with what its own term adds: a compliance fit can still improve on another
    pass, and a candidate fitted beside it would otherwise take that gain (a tiny Dahl loop of 9 N credited
    with 78 % beside a series compliance). Returns the refit when its fit-part nrmse is lower and it stays
    physical, else None."""
    if not current.effects:
        return None
    try:
        again = _fit_candidate((model, current, None))
    except (ValueError, np.linalg.LinAlgError):
        return None
    if again.nrmse_fit < current.nrmse_fit and all(_physical(again, e, model.std) is None for e in again.effects):
        return again
    return None


def fit_candidates(model: Model, current: FitResult, cands: list, workers: int = 1) -> dict:
    """Fit each candidate added to ``current``: the new effect's and the accepted effects' nonlinear
    parameters are free (and the valve time constant for a valve effect or a force lag, :data:`LAGS_WITH_VALVE`),
    all linear ones refitted."""
    return {c: _fit_candidate((model, current, c)) for c in cands}


def _settle_valve(model: Model, ft: FitResult, e: str) -> FitResult:
    """An accepted valve effect with located switches: the dead time shifted by sub-sample steps (switches
    re-located each time), then the effect's parameters and the valve's refitted until neither moves."""
    # a dead time and the switch instants trade against each other (the blends are bounded to one
    # sample): try the dead time shifted by a fraction of a sample, re-locating the switches each time
    if "valve_dead_time" in ft.effects:
        h = model.rec.h
        for dt in (-0.5 * h, -0.25 * h, 0.25 * h, 0.5 * h):
            nl2 = {**ft.nonlinear, "t_d": max(ft.nonlinear["t_d"] + dt, 0.0)}
            keep = model.phi.copy()
            trial = model.locate_switches(model.fit(ft.effects, nl2, free=()))
            if trial.nrmse_fit < ft.nrmse_fit:
                ft = FitResult(ft.effects, nl2, trial.linear, trial.F, trial.f, trial.p, trial.nrmse_fit,
                               trial.nrmse_held, ft.at_bound, ft.n_params, ft.has_valve, ft.mid,
                               trial.column_rms)
            else:
                model.phi = keep
                model._set_valve_voltage()
    # then alternate until neither moves
    for _ in range(2):
        again = model.fit(ft.effects, ft.nonlinear, max_nfev=10,
                          free=tuple(EFFECT_PARAMS[e][0]) + ("tau",))
        if again.nrmse_fit >= ft.nrmse_fit or _physical(again, e, model.std) is not None:
            break
        ft = model.locate_switches(again)
    return ft


def _refit_round(model: Model, current: FitResult, sigs, steps: list, rnd: dict, has_valve: bool, floor: float):
    """A later round's start: the accepted effects refitted (:func:`refit_current`); when that is kept, the steps'
    parameters, the round's nrmse and signatures follow it, and ``rnd['stop']`` is set if it is now within
    ``NO_EFFECT_FACTOR`` of the floor without strong evidence. Returns ``(current, sigs, near_floor)``."""
    again = refit_current(model, current)
    if again is None:
        return current, sigs, current.nrmse_held <= NO_EFFECT_FACTOR * floor
    rnd["refit"] = {"nrmse_held_before": current.nrmse_held, "nrmse_held": again.nrmse_held}
    current = again
    steps[-1]["nrmse_fit_after"], steps[-1]["nrmse_held_after"] = current.nrmse_fit, current.nrmse_held
    for st in steps:  # the values the calibrated FMU gets
        st["parameters"] = _params_report(current, st["name"])
    rnd["nrmse_held"] = current.nrmse_held
    sigs = evidence(model, current, has_valve)
    rnd["signatures"] = [s.as_dict() for s in sigs]
    near_floor = _stop_near_floor(current, sigs, floor, rnd, " (after refitting the accepted effects)")
    return current, sigs, near_floor


def _stop_near_floor(current: FitResult, sigs, floor: float, rnd: dict, how: str = "") -> bool:
    """Whether ``current`` is within ``NO_EFFECT_FACTOR`` of the noise floor; sets ``rnd['stop']`` when it is and
    no signature has strong evidence (t >= ``T_NEAR_FLOOR``)."""
    near_floor = current.nrmse_held <= NO_EFFECT_FACTOR * floor
    if near_floor and not any(s.evidence and _signed_t(s) >= T_NEAR_FLOOR for s in sigs):
        rnd["stop"] = (f"held-out nrmse {current.nrmse_held:.4f}{how} is within {NO_EFFECT_FACTOR}x the noise floor "
                       f"{floor:.4f}: nothing left to explain")
    return near_floor


def select_effects(model: Model, base: FitResult, has_valve: bool, min_gain: float, max_effects: int,
                   progress=print):
    """Greedy evidence-then-fit selection (module docstring, steps 3-5). Returns
    ``(final fit, steps, rounds, floor_nrmse)``."""
    current = base
    steps, rounds = [], []
    floor = noise_floor(model.rec.F - base.F) / model.std
    while len(current.effects) < max_effects:
        sigs = evidence(model, current, has_valve)
        floor = min(floor, noise_floor(model.rec.F - current.F) / model.std)
        rnd = {"step": len(steps) + 1, "nrmse_held": current.nrmse_held, "noise_floor_nrmse": floor,
               "signatures": [s.as_dict() for s in sigs], "tried": []}
        rounds.append(rnd)
        near_floor = _stop_near_floor(current, sigs, floor, rnd)
        if rnd.get("stop"):
            break
        if rounds[:-1]:
            current, sigs, near_floor = _refit_round(model, current, sigs, steps, rnd, has_valve, floor)
            if rnd.get("stop"):
                break
        chosen = None
        tiers = ((T_EVIDENCE, 1.0, "evidence"), (T_WEAK, 2.0, "weak evidence (t >= 3): twice the gain required"))
        if near_floor:  # a local effect can hide in a global nrmse: only strong evidence is followed
            tiers = ((T_NEAR_FLOOR, 1.0, f"strong evidence (t >= {T_NEAR_FLOOR:.0f}) within "
                                         f"{NO_EFFECT_FACTOR}x the noise floor"),)
        tried_any = False
        for t_min, strict, label in tiers:
            cands = _candidates(sigs, current, has_valve, t_min, tried={t["effect"] for t in rnd["tried"]})
            if not cands:
                continue
            tried_any = True
            need = strict * min_gain
            if near_floor:
                need = min(need, max(NEAR_FLOOR_MIN_GAIN, 0.5 * (1.0 - floor / current.nrmse_held)))
            chosen = _judge(model, current, cands, floor, need, EXCESS_SHARE, rnd, label,
                            escape_gain=2 * min_gain)
            if chosen is not None:
                break
        if chosen is None:
            rnd["stop"] = ("every candidate with evidence was rejected (see 'rejected_because')" if tried_any else
                           "no signature test shows evidence of a further catalogue effect")
            break
        e, ft = chosen
        if "oil_compliance" in ft.effects:
            model.c_start = model.compliance_slope(ft.p, ft.f, ft.nonlinear)
        joint = model.fit(ft.effects, ft.nonlinear)  # everything free once the effect is accepted
        if joint.nrmse_fit <= ft.nrmse_fit and _physical(joint, e, model.std) is None:
            ft = joint
        ft = model.locate_switches(ft)
        if model.switch_idx is not None and e in ("valve_dead_time", "valve_second_order"):
            ft = _settle_valve(model, ft, e)
        progress(f"step {len(steps) + 1}: {e} held-out {current.nrmse_held:.4f} -> {ft.nrmse_held:.4f}")
        steps.append({"name": e, "parameters": _params_report(ft, e), "nrmse_fit_before": current.nrmse_fit,
                      "nrmse_fit_after": ft.nrmse_fit, "nrmse_held_before": current.nrmse_held,
                      "nrmse_held_after": ft.nrmse_held,
                      "evidence": next((s.as_dict() for s in sigs if s.effect == FAMILY.get(e, e)), None)})
        current = ft
    floor = min(floor, noise_floor(model.rec.F - current.F) / model.std)
    return current, steps, rounds, floor


def write_parameters_yaml(params: dict, path: Path) -> Path:
    """Write the fitted parameters as a scenario component's ``parameters:`` mapping (YAML, SI units).

    Dumped from the mapping with :func:`yaml.safe_dump` (not text formatting), so the file
    reads back as the same values: ``load_scenario`` with ``{"fmu": "ControllableDamper",
    "parameters": yaml.safe_load(path)}`` builds the calibrated damper."""
    import yaml

    clean = {k: (list(map(float, v)) if isinstance(v, (list, tuple)) else
                 float(v) if isinstance(v, float) else v) for k, v in params.items()}
    text = ("# Parameters of our ControllableDamper FMU fitted by cosim diagnose (SI units; use under a "
            "component's parameters)\n" + yaml.safe_dump(clean, sort_keys=False, width=100))
    return atomic_write(Path(path), lambda fh: fh.write(text))


def fmu_parameters(prep: Prepared, model: Model, fit: FitResult) -> dict:
    """Start values of our ControllableDamper FMU that reproduce ``fit`` (names as in the FMU).

    The FMU adds ``F_g0 L_g / (L_g - q)`` for the gas spring, ``F_g0`` at ``q = 0``; the fit's
    gas column is zero at ``q = 0`` (``c0`` carries the rest force), so the tables are
    shifted by ``-F_g0``."""
    soft, hard = fit.tables(model.M)
    if not prep.has_valve:
        hard = soft
    nl, lin = fit.nonlinear, fit.linear
    shift = lin.get("F_g0", 0.0) if "gas_spring" in fit.effects else 0.0
    out = {
        "n_parallel": 1.0, "u_lo": prep.u_lo, "u_hi": prep.u_hi, "u_failsafe": prep.u_lo - 1e6,
        "valve": "custom", "valve_order": 2 if "valve_second_order" in fit.effects else 1,
        "tau": nl["tau"], "zeta": nl.get("zeta", 0.6267), "t_d": nl.get("t_d", model.t_sample),
        "v_table": [float(x) for x in model.knots],
        "F_hard": [float(x - shift) for x in hard], "F_soft": [float(x - shift) for x in soft],
        "mid_curve": {0: 0, 1: 1, 3: 2}[fit.mid],
    }
    for x, tab in fit.inner_tables(model.M).items():
        out[{0.5: "F_mid", 0.25: "F_q1", 0.75: "F_q3"}[x]] = [float(v - shift) for v in tab]
    for e in ("gas_spring", "coulomb_friction", "oil_compressibility", "hysteresis", "thermal_fade", "fluid_inertia"):
        out[e] = 1 if e in fit.effects or (e == "hysteresis" and ("field_hysteresis" in fit.effects
                                                                   or "bouc_wen" in fit.effects)) or (
            e == "oil_compressibility" and "oil_compliance" in fit.effects) else 0
    if "field_hysteresis" in fit.effects:
        out["F_h_hard"] = lin["F_h_hard"]
    for k in ("L_g", "tau_g", "v_s", "tau_c", "rho_h", "k_fade", "tau_th", "k_oil"):
        if k in nl:
            out[k] = nl[k]
    for k in ("F_g0", "F_c", "F_h", "m_e"):
        if k in lin:
            out[k] = lin[k]
    if "field_hysteresis" not in fit.effects and ("hysteresis" in fit.effects or "bouc_wen" in fit.effects):
        out["F_h_hard"] = lin["F_h"]
    if "bouc_wen" in fit.effects:
        out["n_h"] = nl["n_h"]
    return out


def base_damper_fmu() -> Path:
    """Our ControllableDamper FMU, the template of ``damper_calibrated.fmu``.

    Raises :class:`FMUError` (exit 2) naming the path when it has not been built; ``diagnose``
    checks this before the fit, so a missing build costs nothing."""
    path = REPO_ROOT / "build" / "fmus" / "ControllableDamper.fmu"
    if not path.is_file():
        raise FMUError(f"diagnose writes damper_calibrated.fmu from our damper FMU, and {path} is missing "
                       "(run 'make fmus' to build it)")
    return path


def write_calibrated_fmu(params: dict, out: Path, base_fmu: Path | None = None, guid: str | None = None) -> Path:
    """Copy our damper FMU with ``params`` as start values (resources/start_values.json + model description)
    into ``out/damper_calibrated.fmu``, all or nothing (:func:`cosim.engine.results.atomic_write`). ``guid``:
    the new FMU's GUID (default a fresh UUID4)."""
    from xml.etree import ElementTree as ET

    base_fmu = base_fmu or base_damper_fmu()
    with zipfile.ZipFile(base_fmu) as z:
        items = {i.filename: z.read(i.filename) for i in z.infolist()}
    root = ET.fromstring(items["modelDescription.xml"])
    root.set("guid", guid or str(uuid.uuid4()))
    root.set("modelName", "ControllableDamper (calibrated by cosim diagnose)")
    flat = {}
    for k, v in params.items():
        if isinstance(v, list):
            for i, x in enumerate(v):
                flat[f"{k}[{i + 1}]"] = x
        else:
            flat[k] = v
    seen = set()
    for sv in root.find("ModelVariables"):
        name = sv.get("name")
        if name in flat:
            el = next(iter(sv))
            val = flat[name]
            el.set("start", f"{val:.17g}" if isinstance(val, float) else str(val))
            seen.add(name)
    missing = set(flat) - seen
    if missing:
        raise ValueError(f"calibrated FMU: parameters not in the FMU: {sorted(missing)}")
    items["modelDescription.xml"] = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
    items["resources/start_values.json"] = json.dumps(params, indent=1).encode()

    def write(fh):
        with zipfile.ZipFile(fh, "w", zipfile.ZIP_DEFLATED) as z:
            for k, v in items.items():
                z.writestr(k, v)

    return atomic_write(Path(out) / "damper_calibrated.fmu", write, mode="wb")


def resimulate(fmu: Path, rec: Record, out: Path, u: np.ndarray | None = None) -> np.ndarray:
    """Replay the measured inputs into the written FMU through the master; return the simulated force [N].

    ``u`` [V], shape (n,), replaces the measured voltage: the step voltage with each switch sample set
    to the zero-order-hold equivalent of its located instant (:meth:`cosim.workflows.baseline.Model.locate_switches`)."""
    from ..engine.master import simulate
    from ..engine.scenario import load_scenario

    csv = out / "replay.csv"
    np.savetxt(csv, np.column_stack([rec.t, rec.q, rec.v, rec.u if u is None else u]), delimiter=",",
               header="time,displacement,velocity,voltage", comments="", fmt="%.17g")
    h = rec.h
    n = len(rec.t) - 1
    # the same typed records and checks as a scenario file (cosim.engine.scenario), built from a mapping
    doc = {"name": "replay",
           "components": {"rig": {"fmu": "Rig", "parameters": {"mode": "csv", "csv_file": str(csv)}},
                          "damper": {"fmu": str(fmu)}},
           "connections": ["rig.q -> damper.q", "rig.v -> damper.v", "rig.u -> damper.u"],
           "experiment": {"start": 0.0, "stop": n * h, "step": h, "algorithm": "gauss-seidel",
                          "order": ["rig", "damper"]},
           "record": {"variables": ["damper.F"]}}
    r = simulate(load_scenario(doc))
    return np.asarray(r["damper.F"])


def verify_resimulation(F: np.ndarray, rec: Record) -> str:
    """Check the calibrated FMU's re-simulated force ``F`` [N]: one finite value per sample of ``rec``.

    Returns the sentence the report gives as the FMU's verification; raises
    :class:`~cosim.errors.SimulationError` (exit 3) naming the sample otherwise."""
    F = np.asarray(F, dtype=float)
    n = len(rec.t)
    if F.shape != (n,):
        k = min(F.size, n) - 1
        raise SimulationError(f"the re-simulation of the calibrated FMU gave {F.size} values of damper.F for a "
                              f"record of {n} samples", "damper", float(rec.t[max(k, 0)]), max(k, 0), "F")
    bad = np.flatnonzero(~np.isfinite(F))
    if bad.size:
        i = int(bad[0])
        raise SimulationError(f"the calibrated FMU's force is {F[i]} (non-finite) in its re-simulation",
                              "damper", float(rec.t[i]), i, "F")
    return (f"re-simulated through the master on the measured inputs (a Rig FMU replaying them): it loaded, ran "
            f"all {n} samples ({float(rec.t[-1] - rec.t[0]):.6g} s) and gave a finite force at each")


#: the files of a diagnose, in the order :func:`_commit` moves them into the output folder (figures go
#: after the parameters); ``report.json`` last, the mark of a complete set
_FIRST, _LAST = ("damper_calibrated.yaml",), ("damper_calibrated.fmu", "report.md", "report.json")


def _commit(stage: Path, out: Path, figures: list[str]) -> None:
    """Move the complete set of files from ``stage`` into ``out`` (same file system: each move is a rename).

    The previous ``report.json`` and ``report.md`` are removed first and the new ``report.json`` is moved
    last, so a folder with a ``report.json`` always holds the complete set that report describes. Run it
    inside :func:`cosim.engine.interrupt.deferred`. A move that fails removes what was moved and raises
    :class:`~cosim.errors.OutputError` naming the file."""
    moved, n = [], "report.json"
    try:
        for n in ("report.json", "report.md"):
            (out / n).unlink(missing_ok=True)
        for n in (*_FIRST, *figures, *_LAST):
            os.replace(stage / n, out / n)
            moved.append(n)
    except OSError as exc:
        for m in moved:
            (out / m).unlink(missing_ok=True)
        raise OutputError(f"cannot write {out / n}: {exc.strerror or exc} (nothing of this diagnose is left in "
                          f"{out})") from None


def localise(rec: Record, F_model: np.ndarray, std: float, n_fit: int) -> dict:
    """Where ``F_model - F_meas`` concentrates: velocity bands (accelerating vs decelerating), 1 s windows, PSD peaks."""
    from ..engine.metrics import psd

    r = F_model - rec.F
    fs = 1.0 / rec.h
    acc = np.gradient(rec.v, rec.h)
    qs = np.unique(np.quantile(rec.v, np.linspace(0, 1, 11)))
    bands = []
    for a, b in zip(qs[:-1], qs[1:]):
        sel = (rec.v >= a) & (rec.v <= b)
        up, dn = sel & (acc > 0), sel & (acc <= 0)
        bands.append({"v_lo": float(a), "v_hi": float(b), "rms": float(np.sqrt(np.mean(r[sel] ** 2))),
                      "mean": float(np.mean(r[sel])),
                      "mean_accelerating": float(np.mean(r[up])) if up.any() else None,
                      "mean_decelerating": float(np.mean(r[dn])) if dn.any() else None})
    n_win = max(1, int(len(r) / fs))
    edges = np.linspace(0, len(r), n_win + 1).astype(int)
    win = [{"t0": float(rec.t[a]), "t1": float(rec.t[b - 1]), "rms": float(np.sqrt(np.mean(r[a:b] ** 2)))}
           for a, b in zip(edges[:-1], edges[1:]) if b > a]
    spec = psd(r, rec.h, segment=min(2.0, 0.25 * rec.t[-1]))
    top = np.argsort(spec.psd[1:])[::-1][:5] + 1
    return {"velocity_bands": bands, "max_band_bias_over_std": float(max(abs(b["mean"]) for b in bands) / std),
            "time_windows_worst": sorted(win, key=lambda w: -w["rms"])[:5],
            "psd_peaks_hz": [float(spec.f[i]) for i in top], "mean_residual": float(np.mean(r))}


def diagnose(data_path: str | Path, out: str | Path, fs: float | None = None, min_gain: float = 0.05,
             max_effects: int = 3, duration: float | None = None, progress=print,
             resimulate_fmu: bool = True) -> DiagnoseResult:
    """Run the whole workflow (module docstring); write ``report.json``, ``report.md``, plots and the FMU.

    ``fs`` [Hz]: records sampled above 1.5x this rate keep every k-th sample (default 1000 Hz);
    ``min_gain``: relative held-out improvement an effect must bring, in [0, 1); ``max_effects``: effects
    added at most (>= 0); ``duration`` [s]: analyse only the record's first ``duration`` seconds. Options
    outside their range raise :class:`DiagnoseError` before any work (:func:`check_options`).

    The files appear in ``out`` all together, once the calibrated FMU is re-simulated and verified and the
    report is complete (module docstring, "Output, all or nothing"); an error or a signal before that
    leaves ``out`` as it was.

    Returns a :class:`DiagnoseResult` (a read-only mapping over the content of ``report.json``)."""
    check_options(fs, min_gain, max_effects, duration)
    t_start = time.perf_counter()
    out = Path(out)
    base_damper_fmu()  # before any work: the fit's product is this FMU, calibrated
    made = [d for d in (out, *out.parents) if not d.exists()]  # the folders this call creates
    committed = [False]
    try:
        prepare_out_dir(out, option="out")
        return _diagnose(data_path, out, fs, min_gain, max_effects, duration, progress, resimulate_fmu, t_start,
                         committed)
    except BaseException as exc:
        with interrupt.deferred():
            if not committed[0]:
                for d in made:  # innermost first; a folder something else wrote into stays
                    try:
                        d.rmdir()
                    except OSError:
                        break
            if isinstance(exc, Interrupted):
                progress(f"{exc}: " + (f"the complete report and calibrated FMU are in {out}" if committed[0] else
                                       f"nothing written to {out}"))
        raise


def _definitions(model) -> dict:
    """The report's ``definitions`` block (nrmse, the fit/held-out split, the noise floor, "unexplained")."""
    rec = model.rec
    return {"nrmse": "rms(F_model - F_meas) / std(F_meas), std over the whole record",
            "split": f"fit on the first {100 * model.n_fit / len(rec.t):.0f} % of the record "
                     f"(t < {rec.t[model.n_fit]:.3f} s: {100 * model.fit_fraction:.0f} % of the samples in motion; "
                     f"samples with the rig at rest do not count in placing the split), held-out = the rest",
            "noise_floor": "robust spread of the first difference of the best model's residual / sqrt(2), as nrmse",
            "unexplained": f"final nrmse > {UNEXPLAINED_FACTOR} x noise floor"}


def _data_section(prep, model) -> dict:
    """The report's ``data`` block: the record as analysed, its attribution and the switch instants."""
    rec = prep.rec
    return {"source": prep.data.source, "samples": len(rec.t), "fs_hz": 1 / rec.h,
            "decimated_by": prep.data.meta.get("decimated_by", 1),
            "record_samples": prep.data.meta.get("record_samples", len(rec.t)),
            "time_jitter_s": prep.data.meta.get("time_jitter_s"),
            "resampled_hz": prep.data.meta.get("resampled_hz"),
            "u_lo": prep.u_lo, "u_hi": prep.u_hi, "valve": prep.has_valve,
            "attribution": attribution(prep.data),
            "switch_instants": (None if model.switch_idx is None else {
                "count": int(len(model.switch_idx)),
                "blend_phi": [float(x) for x in model.phi],
                "rule": "step voltage: each switch located inside its sample interval from the force; the "
                        "re-simulation replays u_old + phi (u_new - u_old) at the switch sample"})}


def _diagnose(data_path, out: Path, fs, min_gain, max_effects, duration, progress, resimulate_fmu, t_start,
              committed: list) -> DiagnoseResult:
    """:func:`diagnose` once its options are checked and ``out`` exists; sets ``committed[0]`` when the files are
    in ``out``."""
    from . import plots_diagnose
    from ..engine.fmu import forget_extracted

    prep = prepare(data_path, fs, duration)
    rec = prep.rec
    progress(f"data: {len(rec.t)} samples at {1 / rec.h:.1f} Hz from {prep.data.source}")
    model, base, family = fit_baseline(prep)
    progress(f"baseline nrmse {model.nrmse(base.F):.4f} (held-out {base.nrmse_held:.4f}, {family['chosen']})")
    final_fit, steps, rounds, floor = select_effects(model, base, prep.has_valve, min_gain, max_effects, progress)
    model, base, (final_fit, steps, rounds, floor) = retry_family(prep, model, base, (final_fit, steps, rounds, floor),
                                                                  family, min_gain, max_effects, progress)
    model, final_fit = revisit_family(prep, model, final_fit, family)
    if final_fit.effects and final_fit.nrmse_held > NO_EFFECT_FACTOR * floor:  # something left to explain
        final_fit = revisit_knots(model, final_fit, family)
        if "oil_compliance" in final_fit.effects:
            final_fit = revisit_smoothing(model, final_fit, family)
    params = fmu_parameters(prep, model, final_fit)
    guid = str(uuid.uuid4())
    with interrupt.deferred():  # the staging folder exists only under its name, removed below
        stage = Path(tempfile.mkdtemp(prefix=".diagnose-", suffix=".tmp", dir=out))
    try:
        interrupt.check()
        fmu = write_calibrated_fmu(params, stage, guid=guid)
        write_parameters_yaml(params, stage / "damper_calibrated.yaml")
        if resimulate_fmu:
            progress("re-simulating damper_calibrated.fmu through the master")
            try:
                F_final = resimulate(fmu, rec, stage, u=model.u_valve)
            finally:
                with interrupt.deferred():
                    forget_extracted(stage)  # its extraction folder goes with the staged FMU
            verification, verified = verify_resimulation(F_final, rec), True
            source = "re-simulation of damper_calibrated.fmu"
        else:
            F_final, source = final_fit.F, "fitting model (re-simulation switched off)"
            verification, verified = "not re-simulated (re-simulation switched off): the FMU is unverified", False
        final_nrmse = model.nrmse(F_final)
        unexplained = bool(final_nrmse > UNEXPLAINED_FACTOR * floor)
        loc0 = localise(rec, base.F, model.std, model.n_fit)
        loc1 = localise(rec, F_final, model.std, model.n_fit)
        report = {
            "data": _data_section(prep, model),
            "definitions": _definitions(model),
            "baseline": {"nrmse": model.nrmse(base.F), "nrmse_fit": base.nrmse_fit, "nrmse_held": base.nrmse_held,
                         "tau_s": base.nonlinear["tau"], "c0_N": base.linear["c0"], "family": family,
                         "v_table": [float(x) for x in model.knots], "v_convex_zone_m_s": model.v_conv,
                         "localisation": loc0},
            "effects_added": [s["name"] for s in steps],
            "steps": steps,
            "rounds": rounds,
            "final": {"nrmse": final_nrmse, "nrmse_fit_model": model.nrmse(final_fit.F),
                      "fmu": str(out / "damper_calibrated.fmu"), "fmu_guid": guid, "verified": verified,
                      "verification": verification, "from": source, "localisation": loc1},
            "noise_floor_nrmse": floor,
            "unexplained": unexplained,
            "min_gain": min_gain,
            "max_effects": int(max_effects),
            "duration_s": None if duration is None else float(duration),
            "wall_time_s": time.perf_counter() - t_start,
        }
        figs = plots_diagnose.all_plots(rec, model, base.F, F_final, stage)
        report["figures"] = [p.name for p in figs]
        text = json.dumps(report, indent=2, default=_json_default)
        atomic_write(stage / "report.md", lambda fh: fh.write(markdown(report)))
        atomic_write(stage / "report.json", lambda fh: fh.write(text))
        interrupt.check()  # a signal held so far: nothing is moved into out
        with interrupt.deferred():  # a signal now is held until the set is complete
            _commit(stage, out, report["figures"])
            committed[0] = True
    finally:
        with interrupt.deferred():
            shutil.rmtree(stage, ignore_errors=True)
    interrupt.check()  # a signal during the move: the set is complete, stop with its exit code now
    return DiagnoseResult(report, out, params)


def _json_default(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(type(x))


def attribution(d: RigData) -> str | None:
    """The dataset card's attribution (source, DOI), if the card or its README carries one."""
    card = d.meta.get("card")
    if not card:
        return None
    import yaml

    try:
        c = yaml.safe_load(Path(card).read_text()) or {}
    except (OSError, yaml.YAMLError):
        return None
    for key in ("attribution", "citation", "source"):
        if c.get(key):
            return str(c[key]).strip()
    readme = Path(card).parent / "README.md"
    if readme.is_file():
        text = readme.read_text()
        i = text.find("Source:")
        if i >= 0:
            return " ".join(text[i:].split("\n\n")[0].split())
    return None


def markdown(rep: dict) -> str:
    """The engineer's report (Markdown): definitions, baseline, evidence, decisions, parameters, figures."""
    b, f = rep["baseline"]["nrmse"], rep["final"]["nrmse"]
    fl = rep["noise_floor_nrmse"]
    L = ["# Discrepancy report", "",
         f"Data: `{rep['data']['source']}`, {rep['data']['samples']} samples at {rep['data']['fs_hz']:.0f} Hz"
         + ("" if rep["data"]["valve"] else " (constant voltage: one curve, no valve)") + "."]
    if rep["data"].get("attribution"):
        L += ["", f"Attribution: {rep['data']['attribution']}"]
    sw = rep["data"].get("switch_instants")
    if sw:
        L += ["", f"Voltage: a step signal with {sw['count']} switches, each located inside the sample interval "
                  f"where it first shows (blend phi: 1 = at the previous sample, 0 = at this one); the re-simulation "
                  f"replays that blended voltage."]
    d = rep["definitions"]
    L += ["", "## Definitions", "", f"- nrmse = {d['nrmse']}.", f"- Split: {d['split']}.",
          f"- Noise floor: {d['noise_floor']}; here **{fl:.4f}**.", f"- Unexplained: {d['unexplained']}.", "",
          "## Baseline", "",
          f"{rep['baseline']['family']['chosen']}; monotone tables (free compression and rebound branches, convex bleed zone "
          f"|v| <= {rep['baseline']['v_convex_zone_m_s']:.3f} m/s, common rest force c0 = "
          f"{rep['baseline']['c0_N']:.1f} N) with a first-order valve, tau = {1e3 * rep['baseline']['tau_s']:.2f} ms. "
          f"nrmse {b:.4f} (fit {rep['baseline']['nrmse_fit']:.4f}, held-out {rep['baseline']['nrmse_held']:.4f}); "
          f"largest velocity-band mean residual {rep['baseline']['localisation']['max_band_bias_over_std']:.4f} "
          f"of std(F)."]
    for rnd in rep["rounds"]:
        L += ["", f"## Round {rnd['step']} (held-out nrmse {rnd['nrmse_held']:.4f}, noise floor "
              f"{rnd['noise_floor_nrmse']:.4f})", "", "| effect | signature test | value | t | evidence |",
              "|---|---|---|---|---|"]
        if rnd.get("refit"):
            L[-2:-2] = [f"The accepted effects were refitted first, as a candidate is (held-out "
                        f"{rnd['refit']['nrmse_held_before']:.4f} -> {rnd['refit']['nrmse_held']:.4f}), so a "
                        f"candidate's gain is its own.", ""]
        for s in rnd["signatures"]:
            L.append(f"| {s['effect']} | {s['test']} | {s['value']:.4g} {s['unit']} | {s['t']:.1f} | "
                     f"{'yes' if s['evidence'] else 'no'} |")
        notes = sorted({s["note"] for s in rnd["signatures"] if s["note"]})
        L += [f"- {n}" for n in notes]
        if rnd["tried"]:
            L += ["", "| candidate | held-out nrmse | gain | parameters | decision |", "|---|---|---|---|---|"]
            for t in rnd["tried"]:
                ps = ", ".join(f"{k} = {v['value']:.4g} {v['unit']}" + (" **(at bound)**" if v["at_bound"] else "")
                               for k, v in t["parameters"].items())
                dec = "accepted" if t["accepted"] else f"rejected: {t['rejected_because'] or 'a better one was accepted'}"
                L.append(f"| {t['effect']} | {t['nrmse_held']:.4f} | {100 * t['gain']:.1f} % | {ps} | {dec} |")
        if rnd.get("stop"):
            L += ["", f"Stop: {rnd['stop']}."]
    L += ["", "## Result", ""]
    fin = rep["final"]
    if "verification" in fin:
        L += [f"`damper_calibrated.fmu` (GUID {fin['fmu_guid']}): {fin['verification']}.", ""]
    if rep["effects_added"]:
        L.append(f"Added: **{', '.join(rep['effects_added'])}**. Re-simulating the written `damper_calibrated.fmu` "
                 f"through the master gives nrmse **{f:.4f}** (baseline {b:.4f}, {100 * (1 - f / b):.0f} % lower).")
    else:
        L.append(f"No catalogue effect added. Re-simulated `damper_calibrated.fmu` (baseline only): nrmse {f:.4f}.")
    L.append("")
    L.append(f"**Unexplained residual**: final nrmse {f:.4f} is above {UNEXPLAINED_FACTOR} x the noise floor "
             f"{fl:.4f}; peaks of its spectrum at "
             + ", ".join(f"{x:.1f}" for x in rep["final"]["localisation"]["psd_peaks_hz"][:3]) + " Hz."
             if rep["unexplained"] else
             f"The final nrmse {f:.4f} is within {UNEXPLAINED_FACTOR} x the noise floor {fl:.4f}: nothing unexplained.")
    if rep["steps"]:
        L += ["", "| effect | parameter | value | unit | at bound |", "|---|---|---|---|---|"]
        for s in rep["steps"]:
            for k, v in s["parameters"].items():
                L.append(f"| {s['name']} | {k} | {v['value']:.5g} | {v['unit']} | {'yes' if v['at_bound'] else 'no'} |")
    L += [""] + [f"![{p}]({p})" for p in rep.get("figures", [])]
    return "\n".join(L) + "\n"

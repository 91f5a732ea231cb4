"""Model selection: which effects the record asks for.

Every candidate effect set is fitted (:mod:`.fitting`), selected by the
Bayesian information criterion, effects whose parameters are not significant
dropped, and the residual's whiteness checked (Ljung–Box): structure left
that no candidate removes is reported as ``unexplained``. The baseline is the
published shoegear model: linear with viscous damping only, fitted to the
same record.

Units: SI (m, s, N, kg).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..shoegear import decay_time, natural_frequency
from .diagnosis import diagnose
from .fitting import (_DAMPING_LAWS, FitResult, _cubic_starts, _dense_decay, _fit_job, _map, _ordered, _PARAMS,
                      _refit, _refit_job, _start_from, _starts, _stiction_fits, _stiction_from_static, _w_scan,
                      fit_candidate)
from .signal import decrement_analysis, locate_change, noise_level, oscillation_frequency

__all__ = ["DynamicResult", "identify_dynamic", "CANDIDATES", "BIC_MARGIN", "MIN_ENERGY_SHARE"]

#: ΔBIC by which a richer model must win to be preferred
BIC_MARGIN = 10.0
#: a damping mechanism that dissipates less than this share of the record's
#: energy is not reported as present, however small its standard error
MIN_ENERGY_SHARE = 0.01


@dataclass
class DynamicResult:
    """Everything :func:`identify_dynamic` found (see CONTRACT §3 ``dynamic``)."""

    oscillation_frequency: float
    periods: list
    t_change: float
    baseline: FitResult
    selected: FitResult
    candidates: list
    decrement: dict
    decay_time_measured: float
    decay_time_baseline: float
    decay_time_selected: float
    natural_frequency: float
    rest_deflection: float
    unexplained: bool
    noise: float
    diagnosis: str = ""
    published: dict | None = None


#: when the record shows a non-linear spring the two best get a cubic term too
CANDIDATES = (
    ("viscous_damping",),
    ("coulomb_friction",),
    ("viscous_damping", "coulomb_friction"),
    ("coulomb_friction", "stiction"),
    ("viscous_damping", "coulomb_friction", "stiction"),
    ("quadratic_damping",),
    ("viscous_damping", "quadratic_damping"),
    ("viscous_damping", "end_stop"),
    ("viscous_damping", "coulomb_friction", "end_stop"),
)


def _param_significant(fit: FitResult, e) -> bool:
    """The effect's parameter is at least three standard errors from zero."""
    if e == "end_stop":
        return fit.impacts > 0  # any restitution, even 0, is a real stop, if the model meets it
    if fit.energy_share.get(e, 1.0) < MIN_ENERGY_SHARE:
        return False  # statistically there, physically nothing
    name = _PARAMS[e][0]
    v = fit.params[name]
    se = fit.stderr.get(name + "_stderr", np.nan)
    if e == "stiction":
        fc = fit.params.get("coulomb_friction_N", 0.0)
        if "stiction_force_N_interval" in fit.params:
            # proved by the record: the plate stopped where the net force exceeded
            # the sliding friction by more than three of its standard errors (and 1 %)
            excess = fit.params["stiction_force_N_interval"][0] - fc
            se_fc = fit.stderr.get("coulomb_friction_N_stderr", np.nan)
            return bool(np.isfinite(se_fc) and excess > 3 * se_fc and excess > 0.01 * fc)
        v = v - fc
    return bool(np.isfinite(se) and abs(v) >= 3 * se and abs(v) > 1e-9)


def _significant(fit: FitResult) -> bool:
    """Every effect's parameter is at least three standard errors from zero."""
    return all(_param_significant(fit, e) for e in fit.effects)


@dataclass
class _Record:
    """One record under identification: its samples and what the signal analysis found."""

    t: np.ndarray
    d: np.ndarray
    load_after: float
    d_start: float
    noise: float
    stiffness: float
    dec: dict
    init: dict
    base: dict
    w0: float
    tc0: float


def _analyse(t, d, stiffness, threshold_force, load_after, cubic_stiffness):
    """Signal analysis of a record: noise, change, frequency, decrement, starting values."""
    t = np.asarray(t, float)
    d = np.asarray(d, float)
    ok = np.isfinite(t) & np.isfinite(d)
    t, d = t[ok], d[ok]
    if t.size < 30:
        raise ValueError(f"only {t.size} usable frames: too few for a free-vibration record")
    noise = max(noise_level(d), 1e-7)
    tc0, d_start = locate_change(t, d, noise)
    pre = t < tc0 - 0.02
    if pre.sum() >= 10:  # at rest before the change: the frames' own scatter is the noise
        noise = max(float(np.std(d[pre])), 1e-7)
    f_osc, periods = oscillation_frequency(t, d, tc0)
    if not np.isfinite(f_osc):
        raise ValueError("fewer than two oscillation cycles after the load change")
    w0 = 2 * math.pi * f_osc
    m0 = stiffness / w0**2
    dec = decrement_analysis(t, d, tc0, stiffness, m0)
    # when the record stops moving (5 noise levels, at least 20 µm, from where it ends)
    tail = float(np.median(d[t >= t[-1] - 0.3]))
    moving = np.flatnonzero(np.abs(d - tail) > max(5 * noise, 20e-6))
    t_still = float(t[moving[-1]]) if moving.size else float(t[-1])
    init = {"w": w0, "w_measured": w0, "tc": tc0, "t_still": t_still,
            "viscous_damping": max(2 * dec.get("zeta", 0.02) * math.sqrt(stiffness * m0), 0.05),
            "coulomb_friction": max(dec.get("coulomb_N", 0.2), 0.05),
            "stiction": 0.2,
            "quadratic_damping": max(dec.get("quadratic", 1.0), 0.5),
            "cubic_stiffness": cubic_stiffness,
            "end_stop": 0.5}
    base = {"k": stiffness, "F0": threshold_force, "k3": 0.0}  # cubic: only as a fitted effect
    rec = _Record(t, d, load_after, d_start, noise, stiffness, dec, init, base, w0, tc0)
    return rec, f_osc, periods


def _candidate_sets(rec: _Record, candidates, cubic_stiffness):
    """The candidate sets the record can show, and whether a cubic spring may be tried."""
    t, d, dec, tc0 = rec.t, rec.d, rec.dec, rec.tc0
    reaches_stop = bool(np.min(d[t >= tc0]) < 1.5e-3)
    # the costly (numerically integrated) candidates only where the record can show them
    tv = dec.get("t_values", [0, 0, 0])
    # significant, and not negligible: at the largest amplitude the quadratic
    # term carries at least a tenth of the decrement
    h_max = 0.5 * (float(np.max(d[t >= tc0])) - float(np.min(d[t >= tc0])))
    total = abs(dec.get("a0", 0)) + abs(dec.get("a1", 0)) * h_max + abs(dec.get("a2", 0)) * h_max**2
    may_quadratic = tv[2] > 3 and dec.get("a2", 0) * h_max**2 > 0.1 * total
    may_cubic = (cubic_stiffness != 0.0 or (abs(dec.get("half_period_amplitude_t", 0)) > 4
                                             and abs(dec.get("half_period_change", 0)) > 2e-3))
    sets = []
    for eff in candidates:
        if "end_stop" in eff and not reaches_stop:
            continue
        if "quadratic_damping" in eff and not may_quadratic:
            continue
        if "cubic_stiffness" in eff and not may_cubic:
            continue
        sets.append(tuple(eff))
    return list(dict.fromkeys(sets)), may_cubic


def _fit_best(rec: _Record, eff, base, init):
    """The best of a set's fits from its starting points (None if every start fails)."""
    best_fit = None
    for start in _starts(eff, init, rec.dec, rec.stiffness):
        try:
            f = fit_candidate(eff, rec.t, rec.d, base, start, rec.load_after, rec.d_start, rec.noise)
        except (ValueError, RuntimeError):
            continue
        if best_fit is None or f.bic < best_fit.bic:
            best_fit = f
    return best_fit


def _stage1(rec: _Record, sets, bx, init, stiction=True):
    """The damping laws; stiction on top of its dry-friction parent, by the discrete search."""
    t, d, noise = rec.t, rec.d, rec.noise
    out = [f for f in (_fit_best(rec, e, bx, init) for e in sets if "cubic_stiffness" not in e and "stiction" not in e)
           if f is not None]
    for eff in sets if stiction else ():
        if "stiction" in eff and "cubic_stiffness" not in eff:
            parent = next((f for f in out if f.effects == tuple(x for x in eff if x != "stiction")), None)
            # a parent that already fits to the noise leaves stiction nothing to explain
            if parent is not None and parent.rms > 1.5 * noise:
                tries = _stiction_fits(parent, t, d, bx, init, rec.load_after, rec.d_start, noise)
                if tries:
                    best_try = min(tries, key=lambda f: f.bic)
                    out.append(best_try)
                    # the try may have left the parent's local minimum (the stop moved,
                    # the rest followed): the parent's effects again, from there
                    if best_try.rms < parent.rms:
                        again = _refit(best_try, parent.effects, t, d, bx, init, rec.load_after, rec.d_start,
                                       noise)
                        if again is not None and again.bic < parent.bic:
                            out[out.index(parent)] = again
    return out


def _held_cubic_laws(rec: _Record, sets, cubic_stiffness, kt):
    """The laws with the static cubic spring held: parents of stage 2 only (their
    spring is not what their effects say, so they are not candidates)."""
    w0 = rec.w0
    base1 = dict(rec.base, k3=cubic_stiffness)
    w_h = w0 * math.sqrt(rec.stiffness / kt) if kt > 0 else w0
    lo_w, hi_w = sorted((w0, w_h))
    ws = _w_scan(("coulomb_friction",), rec.init, rec.t, rec.d, base1, rec.load_after, rec.d_start,
                 np.linspace(0.9 * lo_w, 1.1 * hi_w, 61), n_best=1)
    init_h = dict(rec.init, w=ws[0] if ws else w_h)
    return sorted(_stage1(rec, sets, base1, init_h, stiction=False), key=lambda f: f.bic)


def _cubic_stage(rec: _Record, fits, held, static_cubic, kt, workers):
    """Stage 2: a cubic spring added to the two best laws (in parallel), each started
    from its law's solution and an ω scan; returns the new fits and the best one."""
    t, d, base, init, noise = rec.t, rec.d, rec.base, rec.init, rec.noise
    la, ds = rec.load_after, rec.d_start
    fits.sort(key=lambda f: f.bic)
    if static_cubic:
        # free the held cubic term, from each of the two best held-cubic laws
        jobs = [(par, _ordered(par.effects + ("cubic_stiffness",)), t, d, base, init, la, ds, noise)
                for par in held[:2]]
        cubic_fits = [g for g in _map(_refit_job, jobs, workers) if g is not None]
    else:
        parents = [f for f in fits if "stiction" not in f.effects][:2]
        jobs = []
        for par in parents:
            eff3 = _ordered(par.effects + ("cubic_stiffness",))
            start = _start_from(par, init, tc=par.t_change, dF=par.shoe.threshold_force - base["F0"])
            for st in _cubic_starts(eff3, start, t, d, base, la, ds, kt, par):
                jobs.append((eff3, t, d, base, st, la, ds, noise))
        cubic_fits = [g for g in _map(_fit_job, jobs, workers) if g is not None]
    current = min(cubic_fits, key=lambda g: g.bic) if cubic_fits else None
    fits.extend(g for g in cubic_fits if g is not current)
    return current


def _eliminate(rec: _Record, fits, current, workers):
    """Greedy backward elimination from the best cubic model: drop each other effect
    in turn (keeping a damping law: the record decays), keep the best reduced fit,
    repeat (at most 3 levels). A dry-friction term or a stop can mimic an
    amplitude-dependent frequency, so the best law without the cubic term may hold
    one effect too many."""
    for _ in range(3):
        if current is None:
            break
        fits.append(current)
        subsets = [tuple(x for x in current.effects if x != e and not (e == "coulomb_friction"
                                                                      and x == "stiction"))
                   for e in current.effects if e != "cubic_stiffness"]
        subsets = [eff for eff in subsets if set(eff) & set(_DAMPING_LAWS)]
        jobs = [(current, eff, rec.t, rec.d, rec.base, rec.init, rec.load_after, rec.d_start, rec.noise)
                for eff in subsets]
        reduced = [g for g in _map(_refit_job, jobs, workers) if g is not None]
        fits.extend(reduced)
        if not reduced:
            break
        best_red = min(reduced, key=lambda g: g.bic)
        if best_red.bic > current.bic + BIC_MARGIN:
            break
        current = best_red if len(best_red.effects) > 1 else None
        if current is not None:
            fits.pop()  # it is appended again at the top of the loop


def _choose(fits):
    """The admissible fit of lowest BIC, pruned while a nested model is within the margin."""
    by_effects = {f.effects: f for f in fits}
    admissible = [f for f in fits if f.effects == ("viscous_damping",) or _significant(f)]
    admissible.sort(key=lambda f: f.bic)
    best = admissible[0]
    # nested pruning: drop an effect while the model without it is within the margin
    changed = True
    while changed and len(best.effects) > 1:
        changed = False
        for e in best.effects:
            sub = by_effects.get(tuple(x for x in best.effects if x != e))
            if e == "coulomb_friction" and "stiction" in best.effects:
                continue
            if sub is not None and sub.bic < best.bic + BIC_MARGIN:
                best, changed = sub, True
                break
    return best


def _static_stiction(rec: _Record, fits, best, static_rest_force, static_stick_slip):
    """Stiction named from the static records where the decay cannot show it."""
    if (static_rest_force is not None and "coulomb_friction" in best.effects and "stiction" not in best.effects
            and "cubic_stiffness" not in best.effects):
        from .static import STICK_SLIP_MIN
        fc, se = best.params["coulomb_friction_N"], best.stderr.get("coulomb_friction_N_stderr", np.inf)
        beyond = static_rest_force - fc > max(STICK_SLIP_MIN, 0.01 * fc, 3 * se)
        s_fit = (_stiction_from_static(best, static_rest_force, rec.load_after, float(rec.t[-1]), static_stick_slip)
                 if static_stick_slip or beyond else None)
        if s_fit is not None:
            fits.append(s_fit)
            best = s_fit
    return best


def _result(rec: _Record, f_osc, periods, baseline, best, fits, unexplained):
    """Decay times (measured, baseline, selected) and the natural frequency: the DynamicResult."""
    t, d = rec.t, rec.d
    t_end = float(t[-1])
    td_base, _ = _dense_decay(baseline.shoe, baseline.t_change, rec.d_start, rec.load_after, t_end)
    td_sel, d_rest = _dense_decay(best.shoe, best.t_change, rec.d_start, rec.load_after, t_end)
    # measured: on the record itself, lightly smoothed (5 frames)
    k5 = np.ones(5) / 5
    ds = np.convolve(d, k5, mode="same")
    ds[:2], ds[-2:] = d[:2], d[-2:]
    d_final_meas = float(np.median(d[t >= t_end - 0.3]))
    td_meas = decay_time(t, ds, best.t_change, d_final_meas)
    return DynamicResult(
        oscillation_frequency=f_osc, periods=periods, t_change=best.t_change, baseline=baseline,
        selected=best, candidates=fits, decrement=rec.dec, decay_time_measured=td_meas,
        decay_time_baseline=td_base, decay_time_selected=td_sel,
        natural_frequency=natural_frequency(best.shoe, d_rest), rest_deflection=d_rest,
        unexplained=unexplained, noise=rec.noise)


def identify_dynamic(t, d, *, stiffness, threshold_force, load_before, load_after, cubic_stiffness=0.0,
                     weighed_mass=None, static_friction=None, static_rest_force=None, static_stick_slip=False,
                     candidates=CANDIDATES,
                     workers: int | None = None) -> DynamicResult:
    """Identify a free-vibration record (module docstring).

    Parameters
    ----------
    t, d : array_like
        Frame times [s] and plate deflections [m]; NaN frames are dropped.
    stiffness, threshold_force : float
        Static plate stiffness [N/m] and threshold [N].
    load_before, load_after : float
        Loads before and after the change [N].
    cubic_stiffness : float
        Static cubic term [N/m^3] if the static data support one.
    weighed_mass : float, optional
        ``[rig] moving_mass_kg`` [kg], for the diagnosis.
    static_friction : float, optional
        Friction from the static records [N], for the diagnosis.
    static_rest_force : float, optional
        The largest net force at which the plate rested in the static records,
        less two standard errors (:attr:`StaticResult.max_rest_force`) [N]: a
        lower bound of the break-away force.
    static_stick_slip : bool
        The static records scatter inside the friction band beyond their noise
        (:attr:`StaticResult.stick_slip`): stiction is then named from them
        where the decay cannot show it (:func:`_static_stiction`).
    candidates : sequence of tuple
        Effect sets to try.
    workers : int, optional
        Local processes for independent fits (default: up to 2 of the CPUs).
    """
    if workers is None:
        import os
        workers = min(2, os.cpu_count() or 1)
    rec, f_osc, periods = _analyse(t, d, stiffness, threshold_force, load_after, cubic_stiffness)
    sets, may_cubic = _candidate_sets(rec, candidates, cubic_stiffness)
    fits = _stage1(rec, sets, rec.base, rec.init)
    static_cubic = cubic_stiffness != 0.0
    # the measured frequency is the tangent stiffness's near the swing's centre, k + 3 k3 d²
    d_end = float(np.median(rec.d[rec.t >= rec.t[-1] - 0.5]))
    kt = stiffness + 3 * cubic_stiffness * d_end**2
    held = _held_cubic_laws(rec, sets, cubic_stiffness, kt) if static_cubic else []
    if may_cubic:
        current = _cubic_stage(rec, fits, held, static_cubic, kt, workers)
        _eliminate(rec, fits, current, workers)
    baseline = next(f for f in fits if f.effects == ("viscous_damping",))
    best = _choose(fits)
    best = _static_stiction(rec, fits, best, static_rest_force, static_stick_slip)
    unexplained = bool(best.ljung_box_p < 1e-6 and best.rms > 5 * rec.noise)
    res = _result(rec, f_osc, periods, baseline, best, fits, unexplained)
    res.diagnosis = diagnose(res, weighed_mass, static_friction, stiffness)
    return res

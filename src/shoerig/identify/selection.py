"""Model selection: which effects the records ask for, searched over every combination.

The candidates are *every* physically meaningful set of the five effects with
or without viscous damping (:func:`effect_sets`: stiction needs Coulomb
friction, and a record must come to rest: viscous damping or Coulomb friction, quadratic drag alone never stops it — 40
sets), not a list that mirrors any generator. A free response costs well
under a millisecond, so every set is fitted on every record
(:func:`fit_record`), from warm starts on the lattice: each set from the
best-fitting of its subsets one effect smaller, a cubic spring from its
linear parent after an ω scan, stiction by the discrete search on top of
the best dry-friction fits. Sets a record cannot show are not fitted, with
the reason (a stop the plate never comes near; stiction on a parent that
already fits to the error level: their twin's fit stands for them).

:func:`select` then chooses *jointly* over all records of a campaign (the
shoe is the same in each): the sum over records of ``BIC_eff`` (on each
record's effective sample size, :mod:`.significance`), every named effect
significant in at least one record, nested sets preferred within
``BIC_MARGIN``, and an effect named only if it also passes its practical
threshold; smaller ones are reported as negligible with their bound. The
best model's residual is ``unexplained`` when it keeps structure beyond the
record's estimated error. The baseline is the published shoegear model:
linear with viscous damping only, fitted to the same record.

Units: SI (m, s, N, kg).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..shoegear import EFFECT_PARAMETER, EFFECTS, decay_time, natural_frequency
from .diagnosis import diagnose
from .fitting import (_PARAMS, FailedFit, FitResult, _cubic_starts, _dense_decay, _ordered, _start_from, _starts,
                      common_interval,
                      _stop_starts,
                      _stiction_fits, _stiction_from_static, fit_candidate)
from .signal import (across_path_scatter, correlation_time, decrement_analysis, last_moving_time, locate_change,
                     moving_extrema, noise_level, oscillation_frequency, still_scatter)
from .significance import (BIC_MARGIN, PRACTICAL, SIGNED_EFFECTS, UNEXPLAINED_FACTOR, ErrorModel, criterion,
                           param_significant, pooled_measure, consistency_ratio,
                           practical_measure, scale_stderr)

__all__ = ["DynamicResult", "RecordFits", "Selection", "NotFitted", "effect_sets", "fit_record", "select",
           "signs_disagree", "SIGNED_EFFECTS",
           "cross_starts", "joint_starts", "rescale_fit", "rescale_record",
           "record_result", "identify_dynamic", "BIC_MARGIN", "DAMPING_LAWS"]

#: effects that dissipate energy: a decaying record needs at least one
DAMPING_LAWS = ("viscous_damping", "coulomb_friction", "quadratic_damping")
#: effect -> the Shoegear attribute of its parameter
EFFECT_PARAMETER_NAMES = {e: p.name for e, p in EFFECT_PARAMETER.items()}
#: a record whose plate stays this far below the stop [m] cannot show it
STOP_REACH = 1.5e-3
#: the stiction search runs on this many of the best dry-friction fits
STICTION_PARENTS = 6
#: the stiction search from another record's shoe runs on this many of that record's best dry-friction sets
CROSS_STICTION_PARENTS = 6


def effect_sets():
    """Every physically meaningful effect set (CONTRACT §3 vocabulary), in EFFECTS order.

    Friction none / Coulomb / Coulomb with stiction, times with or without each
    of viscous damping, quadratic damping, a cubic spring and a stop with
    restitution; viscous damping or Coulomb friction (quadratic drag alone never brings the plate to rest, its amplitude falls as 1/t): 40 sets.
    """
    out = []
    for fr in ((), ("coulomb_friction",), ("coulomb_friction", "stiction")):
        for mask in range(16):
            eff = set(fr) | {e for b, e in enumerate(("viscous_damping", "quadratic_damping", "cubic_stiffness",
                                                      "end_stop")) if mask >> b & 1}
            # quadratic drag alone never brings the plate to rest (the amplitude falls as 1/t)
            if eff & {"viscous_damping", "coulomb_friction"}:
                out.append(tuple(e for e in EFFECTS if e in eff))
    return out


@dataclass
class NotFitted:
    """A candidate set not fitted on a record, and why.

    ``stands_for`` is the set whose fit stands in for it (the record cannot
    tell them apart), or None when the set is simply unavailable on it.
    """

    effects: tuple
    reason: str
    stands_for: tuple | None = None
    status: str = "not_fitted"


@dataclass
class DynamicResult:
    """Everything the identification of one record found (see CONTRACT §3 ``dynamic``)."""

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
    error: ErrorModel | None = None
    negligible: list = field(default_factory=list)
    not_shown: list = field(default_factory=list)
    time: np.ndarray | None = field(default=None, repr=False)
    criteria: dict = field(default_factory=dict)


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
    #: (set, superset, superset's RMS) refits the backward pass has made: the same refit from the
    #: same start lands where it landed (the fits are deterministic), so it is not made again
    tried: set = field(default_factory=set)


def _analyse(t, d, stiffness, threshold_force, load_after, cubic_stiffness, w_hint=None):
    """Signal analysis of a record: noise, change, frequency, decrement, starting values.

    ``w_hint`` [rad/s]: the angular frequency another record of the same shoe
    shows, used when this one has fewer than three complete cycles to measure.
    """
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
    t_still = last_moving_time(t, d, noise)   # (the record's stop: the frequency is the moving part's)
    f_osc, periods = oscillation_frequency(t, d, tc0, t_still)
    w_flight = _flight_frequency(t, d, tc0, d_start, noise, stiffness, threshold_force, load_after)
    if w_flight is not None:
        # released below the threshold onto the stop: what it shows there is its bouncing, not the
        # spring's oscillation (random_protocol seed 1148, restitution 0.69: the bounces read as an
        # oscillation at 11 times ω, and the fits crawled through light-mass models for 20 minutes)
        f_osc, periods = float("nan"), []
        w0 = float(w_hint) if w_hint is not None else w_flight
    elif w_hint is not None and (not np.isfinite(f_osc) or len(periods) < 3):
        w0 = float(w_hint)
    elif not np.isfinite(f_osc):
        # under a full period (heavy damping or friction stops the plate) and no other record
        # has shown one: the half periods between the extrema start the fit, or, with one
        # extremum, the time to it (dry friction leaves the half period as it is; viscous
        # damping lengthens it by 1/√(1-ζ²), which the fit then takes out)
        et, _ = moving_extrema(t, d, tc0, t_still)
        half = float(np.mean(np.diff(et))) if et.size >= 2 else (float(et[0] - tc0) if et.size else 0.0)
        if not half > 0:
            raise ValueError("no oscillation after the load change (not one extremum)")
        w0 = math.pi / half
    else:
        w0 = 2 * math.pi * f_osc
    m0 = stiffness / w0**2
    dec = decrement_analysis(t, d, tc0, stiffness, m0)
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



def flies_onto_stop(d, d_start, noise, threshold_force, load_after) -> bool:
    """Whether a record is a flight onto the stop: released at rest from ``d_start`` [m] to a load
    below the threshold [N], the plate reaches the stop (its deflections ``d`` [m] after the change
    come within a tenth of the start, or five noise levels [m], of it). A plate already on its stop
    has no flight; one that friction holds short of the stop is not one."""
    return bool(load_after is not None and load_after < threshold_force and d_start > 10.0 * noise
                and np.size(d) and float(np.min(d)) <= max(0.1 * d_start, 5.0 * noise))


def _flight_frequency(t, d, tc0, d_start, noise, stiffness, threshold_force, load_after):
    """The angular frequency [rad/s] a release below the threshold shows by its flight onto the stop
    (None for any other record): the load's equilibrium ``d_eq = (load_after - F0)/k`` lies beyond
    the stop (d < 0), so the plate, released at rest from ``d_start`` [m], reaches the stop at
    ``cos(ω t) = -d_eq / (d_start - d_eq)`` (undamped), before its half period: ``π / t`` would
    overstate ω. (A campaign of such releases only, random_protocol seed 1038: the half period
    read from the flight started the fits at 2.2 times ω, and they stayed 29-299 µm off. In a
    campaign the records that oscillate give the start instead, and one of flights only is
    refused: :func:`.records.identify_dynamic_records`; this start is a lone record's.)"""
    d_eq = (load_after - threshold_force) / stiffness
    after = t > tc0
    if not (after.sum() >= 3 and flies_onto_stop(d[after], d_start, noise, threshold_force, load_after)):
        return None
    d_min = float(np.min(d[after]))
    hit = np.flatnonzero(after & (d <= d_min + 3.0 * noise + 0.02 * d_start))
    t_flight = float(t[hit[0]] - tc0) if hit.size else 0.0
    if not t_flight > 0:
        return None
    return math.acos(min(max(-d_eq / (d_start - d_eq), -1.0), 1.0)) / t_flight


def _static_stiction(rec: _Record, fits, best, static_rest_force, static_stick_slip, static_law_cubic=False,
                     campaign_friction=None):
    """Stiction named from the static records where the decay cannot show it.

    The static rest forces are measured from a spring law: with a cubic spring only
    when that law has its cubic term (``static_law_cubic``: the static F-test, or the
    decays' law, :func:`.static.against_law`). They are a campaign's observation, so
    they are measured against the shoe's sliding friction as the campaign determines
    it (``campaign_friction`` = (Fc, stderr) [N], :func:`campaign_friction`), not
    against one record's: a record that stops within a few cycles trades its friction
    against its centre (issue #12: 0.64 N there, 0.778 N in the two other records and
    0.775 N from the statics), and a rest force above that poor value is no break-away."""
    if (static_rest_force is not None and "coulomb_friction" in best.effects and "stiction" not in best.effects
            and ("cubic_stiffness" not in best.effects or static_law_cubic)):
        from .static import STICK_SLIP_MIN
        fc, se = best.params["coulomb_friction_N"], best.stderr.get("coulomb_friction_N_stderr", np.inf)
        if campaign_friction is not None:
            fc, se = campaign_friction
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


def _fit_set(rec: _Record, eff, starts, fixed=None):
    """The best fit of ``eff`` over ``starts``; a FailedFit with the reason if every start fails."""
    best, reason = None, "no starting point"
    for start in starts:
        try:
            f = fit_candidate(eff, rec.t, rec.d, rec.base, start, rec.load_after, rec.d_start, rec.noise, fixed)
        except (ValueError, RuntimeError) as e:
            reason = f"{type(e).__name__}: {e}"
            continue
        if best is None or f.bic < best.bic:
            best = f
    return best if best is not None else FailedFit(tuple(eff), reason)


def _warm(rec: _Record, prev: FitResult, **extra):
    """Starting values from a fitted neighbour on the lattice."""
    return _start_from(prev, rec.init, w=math.sqrt(prev.shoe.stiffness / prev.shoe.equivalent_mass),
                       tc=prev.t_change, dF=prev.shoe.threshold_force - rec.base["F0"], **extra)


def _ok(f):
    return isinstance(f, FitResult)


def _closest_approach(t, d, tc0):
    """The closest the plate can have come to the stop (deflection 0) after the change [m].

    A plate that meets the stop does so at speed and rebounds between two frames, which then see
    it well away from it (issue #12, seed 1704: one impact, the lowest frame 1.6 mm below the
    stop at 100 fps). Between frames i and i+1 the plate moves at most at the speed of the
    intervals beside them (s: the larger of the travels from frame i-1 to i and from i+1 to
    i+2); going down to x and back up within that frame, (d_i - x) + (d_i+1 - x) <= s, so
    x >= (d_i + d_i+1 - s) / 2. The smallest of these and of the frames themselves. A plate
    that turns short of the stop keeps its bound near its lowest frame (a turn 3 mm short at
    20 mm amplitude, 5 Hz, 100 fps: 2.1 mm). A gate only: it decides whether the stop sets are
    fitted; a stop is named only where the fitted model meets it."""
    dd = d[t >= tc0]
    if dd.size < 4:
        return float(np.min(d))
    step = np.abs(np.diff(dd))  # step[i]: frame i to i+1
    s = np.maximum(np.r_[0.0, step[:-1]], np.r_[step[1:], 0.0])  # beside interval i: step[i-1], step[i+1]
    between = 0.5 * (dd[:-1] + dd[1:] - s)
    return float(min(np.min(dd), np.min(between)))


def _fit_linear_laws(rec: _Record, sets, reaches_stop, fits):
    """Level 1: every set without a cubic spring or stiction, smallest first, each warm-started
    from the best-fitting of its fitted subsets one effect smaller."""
    for eff in sorted((s for s in sets if "stiction" not in s and "cubic_stiffness" not in s), key=len):
        if "end_stop" in eff and not reaches_stop:
            twin = tuple(x for x in eff if x != "end_stop")
            fits[eff] = NotFitted(eff, f"the plate stays more than {STOP_REACH * 1e3:g} mm below the stop: a stop "
                                       "it does not meet has no effect on this record", twin)
            continue
        subs = [fits[s] for s in fits if len(s) == len(eff) - 1 and set(s) < set(eff) and _ok(fits[s])]
        if len(eff) == 1 or eff == ("viscous_damping", "coulomb_friction"):
            starts = list(_starts(eff, rec.init, rec.dec, rec.stiffness))
        else:
            starts = []
        best_sub = min(subs, key=lambda f: f.rms) if subs else None
        if best_sub is not None:
            starts.append(_warm(rec, best_sub))
        if "end_stop" in eff:
            # from the same law without the stop too (its parameters fit the swings between the
            # impacts), and from a scan of ω and the restitution there (the restitution decides at
            # which reversal a dry-friction plate stops, _stop_starts): the best subset alone can
            # be another stop set in a wrong basin (set 33 of draw 0: viscous + Coulomb + stop
            # warm from Coulomb + stop ended 0.73 mm off, from viscous + Coulomb 1.2 µm)
            law = fits.get(tuple(x for x in eff if x != "end_stop"))
            base = _warm(rec, law) if _ok(law) else (starts[-1] if starts else rec.init)
            if _ok(law) and law is not best_sub:
                starts.append(base)
            starts += _stop_starts(eff, base, rec.t, rec.d, rec.base, rec.load_after, rec.d_start,
                                   n_best=2 if len(eff) == 2 else 1)
        fits[eff] = _fit_set(rec, eff, starts or [rec.init])


def _fit_cubic_springs(rec: _Record, sets, fits, cubic_stiffness, kt, shows_curvature):
    """Level 2: a cubic spring added to every fitted linear law, started from the law's
    solution after an ω scan (the fit's basin in ω is narrow with a cubic spring).

    Only where the data can show a non-linear spring (``shows_curvature``: the static
    records' F-test admits a cubic term, or the record's half period changes with its
    amplitude, :func:`.signal.decrement_analysis`); else the cubic sets are recorded
    as not fitted, with that reason.
    """
    parents = sorted((s for s in sets if "stiction" not in s and "cubic_stiffness" not in s), key=len)
    ranked = sorted((fits[s] for s in parents if _ok(fits.get(s))), key=lambda f: f.bic)
    top = {f.effects for f in ranked[:1]}
    for s in parents:
        eff3 = _ordered(s + ("cubic_stiffness",))
        if eff3 not in sets:
            continue
        par = fits.get(s)
        if not shows_curvature:
            fits[eff3] = NotFitted(eff3, "neither the static records (F-test) nor this record's half periods "
                                         "(against amplitude) show a non-linear spring")
            continue
        if isinstance(par, NotFitted):
            fits[eff3] = NotFitted(eff3, par.reason, None if par.stands_for is None
                                   else _ordered(par.stands_for + ("cubic_stiffness",)))
            continue
        if not _ok(par):
            fits[eff3] = FailedFit(eff3, f"its linear parent {'+'.join(s)} failed")
            continue
        start = _warm(rec, par, cubic_stiffness=cubic_stiffness)
        sts = _cubic_starts(eff3, start, rec.t, rec.d, rec.base, rec.load_after, rec.d_start, kt, par,
                            n_best=2 if s in top else 1)
        fits[eff3] = _fit_set(rec, eff3, sts)


def _backward_pass(rec: _Record, fits, only_stiction=False):
    """Refit every set whose fit a superset one effect larger beats by more than 10 % in RMS,
    from that superset's solution (its extra effect dropped): a warm start from below can
    leave a set in a local minimum (a dry-friction model stopping at the wrong reversal)
    that its superset, with the extra parameter near zero, does not have."""
    # stiction sets only where the record shows a break-away force (a stiction fit beats every fit
    # without it by 10 % in RMS): elsewhere they are forced fits the selection never names, and
    # refitting them costs as much as the whole lattice
    stic_ok = [f.rms for s, f in fits.items() if "stiction" in s and _ok(f)]
    plain = [f.rms for s, f in fits.items() if "stiction" not in s and _ok(f)]
    shows = bool(stic_ok and plain and min(stic_ok) < 0.9 * min(plain))
    for eff in sorted((s for s in fits if _ok(fits[s]) and (not only_stiction or "stiction" in s)
                       and ("stiction" not in s or shows)), key=len, reverse=True):
        cur = fits[eff]
        # a stiction set from its stiction supersets, the break-away force held at the superset's
        # (issue #12, seed 2335: Coulomb + stiction + cubic at 3200 µm on a record whose viscous
        # superset fits it to 0.87 µm with a 0.02 N·s/m viscous term); a set without stiction
        # from its supersets without it (dropping stiction is not an extra term going to zero)
        stic = "stiction" in eff
        sups = [fits[s] for s in fits if len(s) == len(eff) + 1 and set(eff) < set(s)
                and ("stiction" in s) == stic and _ok(fits[s])
                and (not stic or "stiction_force_N_interval" in fits[s].params)]
        if not sups:
            continue
        sup = min(sups, key=lambda f: f.rms)
        key = (eff, sup.effects, cur.rms, sup.rms)
        if sup.rms < 0.9 * cur.rms and key not in rec.tried:
            rec.tried.add(key)
            fixed = {"stiction_force": sup.shoe.breakaway_force} if stic else None
            f = _fit_set(rec, eff, [_warm(rec, sup)], fixed)
            if _ok(f) and f.rms < cur.rms:
                fits[eff] = f


#: why a stiction set was not searched (:func:`_fit_stiction`); :func:`_complete_stiction_up` may
#: reach it from a stiction subset
_NOT_SEARCHED = (f"the stiction search runs on the {STICTION_PARENTS} best dry-friction fits of this record; "
                 "this parent is not among them")


def _fit_stiction(rec: _Record, sets, fits, err_level):
    """Level 3: stiction by the discrete search, on the best dry-friction fits."""
    parents = [s for s in sets if "coulomb_friction" in s and "stiction" not in s]
    ranked = sorted((s for s in parents if _ok(fits.get(s))), key=lambda s: fits[s].bic)
    chosen = ranked[:STICTION_PARENTS]
    for s in parents:
        eff = _ordered(s + ("stiction",))
        par = fits.get(s)
        if isinstance(par, NotFitted):
            fits[eff] = NotFitted(eff, par.reason, None if par.stands_for is None
                                  else _ordered(par.stands_for + ("stiction",)))
        elif not _ok(par):
            fits[eff] = FailedFit(eff, f"its dry-friction parent {'+'.join(s)} failed")
        elif par.rms <= 1.5 * err_level:
            fits[eff] = NotFitted(eff, "its dry-friction parent already fits to the record's error level: the "
                                       "record cannot show a break-away force", s)
        elif s not in chosen:
            fits[eff] = NotFitted(eff, _NOT_SEARCHED)
        else:
            try:
                tries = _stiction_fits(par, rec.t, rec.d, rec.base, rec.init, rec.load_after, rec.d_start,
                                       rec.noise)
            except (ValueError, RuntimeError) as e:
                fits[eff] = FailedFit(eff, f"the stiction search on {'+'.join(s)}: {type(e).__name__}: {e}")
                continue
            fits[eff] = (min(tries, key=lambda f: f.bic) if tries else
                         NotFitted(eff, "no reversal of the parent's decay can stop the plate with a break-away "
                                        "force above its sliding friction", s))


def _complete_stiction(rec: _Record, sets, fits):
    """Stiction sets the search did not reach, fitted from the best stiction fit's
    neighbours: its subsets one and two effects smaller (the break-away force held
    at the found value), so that the nested choice can drop what stiction made redundant."""
    found = [f for s, f in fits.items() if "stiction" in s and _ok(f)]
    if not found:
        return
    frontier = [min(found, key=lambda f: f.bic)]
    for _ in range(2):
        nxt = []
        for par in frontier:
            for e in par.effects:
                if e in ("stiction", "coulomb_friction"):
                    continue
                sub = _drop(par.effects, e)
                if sub not in sets or _ok(fits.get(sub)) or not set(sub) & set(DAMPING_LAWS):
                    continue
                if isinstance(fits.get(sub), NotFitted) and fits[sub].stands_for is not None:
                    continue
                fixed = {"stiction_force": par.shoe.breakaway_force} if "stiction_force_N_interval" in par.params \
                    else None
                f = _fit_set(rec, sub, [_warm(rec, par)], fixed)
                fits[sub] = f
                if _ok(f):
                    nxt.append(f)
        frontier = nxt


def _complete_stiction_up(rec: _Record, sets, fits):
    """Stiction sets the search did not reach (their dry-friction parent is not among the best:
    :data:`_NOT_SEARCHED`), fitted from the best fitted stiction set one effect smaller (its
    solution, the break-away force held at its value where the search bounded it), smallest
    sets first, so that every stiction set above a found one is reached. The true set's parent
    can rank low where the others, without stiction, stop the plate at the wrong reversal (set
    35 of draw 7: viscous + Coulomb + stiction + quadratic + stop, the parent without stiction
    outside the best six on one record, so the set was available on two records of three)."""
    for eff in sorted((x for x in sets if "stiction" in x), key=len):
        cur = fits.get(eff)
        if not (isinstance(cur, NotFitted) and cur.reason == _NOT_SEARCHED):
            continue
        subs = [fits[x] for x in fits if "stiction" in x and len(x) == len(eff) - 1 and set(x) < set(eff)
                and _ok(fits[x])]
        if not subs:
            continue
        par = min(subs, key=lambda f: f.bic)
        fixed = ({"stiction_force": par.shoe.breakaway_force} if "stiction_force_N_interval" in par.params
                 else None)
        f = _fit_set(rec, eff, [_warm(rec, par)], fixed)
        if _ok(f):
            fits[eff] = f


@dataclass
class RecordFits:
    """Every candidate fitted on one record, and the record's error model."""

    rec: _Record
    f_osc: float
    periods: list
    fits: dict
    err: ErrorModel
    load_step: float
    reaches_stop: bool
    shows_curvature: bool = False

    def value(self, eff):
        """``BIC_eff`` of set ``eff`` on this record, following stand-ins; None if unavailable."""
        seen = set()
        while eff not in seen:
            seen.add(eff)
            f = self.fits.get(eff)
            if _ok(f):
                return criterion(f, self.err)
            if isinstance(f, NotFitted) and f.stands_for is not None:
                eff = f.stands_for
                continue
            return None
        return None

    def fit(self, eff):
        """The fit that stands for ``eff`` on this record (None if unavailable)."""
        seen = set()
        while eff not in seen:
            seen.add(eff)
            f = self.fits.get(eff)
            if _ok(f):
                return f
            if isinstance(f, NotFitted) and f.stands_for is not None:
                eff = f.stands_for
                continue
            return None
        return None


def fit_record(t, d, *, stiffness, threshold_force, load_before, load_after, cubic_stiffness=0.0,
               sets=None, w_hint=None, curvature=None, across=None) -> RecordFits:
    """Fit every candidate set to one free-vibration record (module docstring).

    Parameters
    ----------
    t, d : array_like
        Frame times [s] and plate deflections [m]; NaN frames are dropped.
    stiffness, threshold_force : float
        Plate stiffness [N/m] and threshold [N] (static, or the decay centres').
    load_before, load_after : float
        Loads before and after the change [N].
    cubic_stiffness : float
        Static cubic term [N/m^3] (a starting value of the cubic fits) if the static data support one.
    sets : sequence of tuple, optional
        Candidate sets (default :func:`effect_sets`).
    w_hint : float, optional
        Angular frequency [rad/s] from another record of the campaign, for a record
        too short-lived to measure its own (fewer than three cycles).
    curvature : bool, optional
        True: fit the cubic-spring sets whatever this record shows (another record of
        the same shoe showed a non-linear spring). Default: decided by this record and
        the static curvature (``cubic_stiffness``).
    across : array_like, optional
        The marker's across-path coordinate [m] in the same frames (a camera track's
        ``x``), for the moving frames' error level (:attr:`ErrorModel.across`).
    """
    rec, f_osc, periods = _analyse(t, d, stiffness, threshold_force, load_after, cubic_stiffness, w_hint)
    sets = [tuple(s) for s in (sets or effect_sets())]
    reaches_stop = bool(_closest_approach(rec.t, rec.d, rec.tc0) < STOP_REACH)
    d_end = float(np.median(rec.d[rec.t >= rec.t[-1] - 0.5]))
    kt = stiffness + 3 * cubic_stiffness * d_end**2  # the tangent stiffness near the swing's end
    fits = {}
    _fit_linear_laws(rec, sets, reaches_stop, fits)
    dec = rec.dec
    own = bool(cubic_stiffness != 0.0 or (abs(dec.get("half_period_amplitude_t", 0)) > 4
                                           and abs(dec.get("half_period_change", 0)) > 2e-3))
    still = still_scatter(rec.t, rec.d, rec.tc0, rec.init["t_still"])
    level = max(noise_level(rec.d), still if np.isfinite(still) else 0.0, rec.noise)
    linear = [f for f in fits.values() if _ok(f)]
    # every linear law leaves the record unexplained (a record that stops within a few
    # cycles cannot show its half periods changing): the spring law is what is tried next
    own = own or bool(linear and min(f.rms for f in linear) > UNEXPLAINED_FACTOR * level)
    shows_curvature = own or bool(curvature)
    _fit_cubic_springs(rec, sets, fits, cubic_stiffness, kt, shows_curvature)
    _backward_pass(rec, fits)
    ok = [f for f in fits.values() if _ok(f)]
    if not ok:
        raise ValueError("no candidate model could be fitted to the record: "
                         + "; ".join(f"{'+'.join(f.effects)}: {f.reason}" for f in fits.values()))
    _fit_stiction(rec, sets, fits, level)
    _complete_stiction(rec, sets, fits)
    _complete_stiction_up(rec, sets, fits)
    _backward_pass(rec, fits, only_stiction=True)
    # the error's correlation from the best-fitting candidate's residual (the closest to the error alone)
    best = min((f for f in fits.values() if _ok(f)), key=lambda f: f.rms)
    xs = float("nan")
    if across is not None:
        a = np.asarray(across, float)
        keep = np.isfinite(np.asarray(t, float)) & np.isfinite(np.asarray(d, float))
        if a.shape == np.shape(t):
            xs = across_path_scatter(rec.t, rec.d, a[keep], rec.tc0, rec.init["t_still"])
    err = ErrorModel(frame=noise_level(rec.d), still=still, residual=best.rms,
                     tau=correlation_time(best.residual), n=int(rec.t.size),
                     frame_interval=float(np.median(np.diff(rec.t))), across=xs)
    for f in fits.values():
        if _ok(f):
            scale_stderr(f, err)
    fits = {s: fits[s] for s in sets if s in fits}
    return RecordFits(rec, f_osc, periods, fits, err, float(load_after - load_before), reaches_stop,
                      shows_curvature)


def cross_starts(records) -> int:
    """Refit, on each record, the sets it fits poorly from another record's good fit of them.

    The shoe is the same in every record: where a set (or the fit standing for it) explains
    another record to its error level but leaves more than three times this record's error
    level here — or was not fitted here for the search's budget (a stiction set whose parent
    is not among the best) — this record's fit is restarted from the other's parameters (its
    own load change time kept). A hard record (one impact on the stop, a stop within a cycle)
    then starts where an easy one converged. A break-away force is held at the other
    record's value. Updates ``records`` in place; returns the number of fits improved.

    A record's refits need only the other records' fits and its own as they were: they run side
    by side (:func:`_refit_side_by_side`) and are applied in the sets' order, as one by one.
    """
    improved = 0
    for r in records:
        tasks = []
        level = max(r.err.level, r.rec.noise)
        plain = [f.rms for s, f in r.fits.items() if "stiction" not in s and _ok(f)]
        # the stiction search from another record's shoe only where no set without stiction explains
        # this record, on the parents the other records rank best
        explained = bool(plain) and min(plain) <= 1.5 * level
        ranked = {s for o in records if o is not r
                  for s in sorted((s for s in o.fits if "coulomb_friction" in s and "stiction" not in s
                                   and o.value(s) is not None), key=o.value)[:CROSS_STICTION_PARENTS]}
        for eff, f in list(r.fits.items()):
            if _ok(f) and f.rms <= 3 * level:
                continue
            if isinstance(f, NotFitted) and f.stands_for is not None:
                continue  # this record cannot tell the set from its twin
            donors = []
            for o in records:
                if o is r:
                    continue
                g = o.fit(eff) or o.fit(tuple(x for x in eff if x != "end_stop"))
                if g is not None and g.rms <= 1.5 * _explained_level(o):
                    donors.append(g)
            if not donors:
                continue
            # a donor that fitted this very set (or it without the stop) before one whose set stands
            # for it there (set 37 of draw 0: the step's viscous + Coulomb + stiction + cubic, 5.8 µm,
            # not the small release's viscous + Coulomb + cubic, 4.1 µm, where stiction cannot show)
            same = (tuple(eff), tuple(x for x in eff if x != "end_stop"))
            g = min(donors, key=lambda x: (tuple(x.effects) not in same, x.rms))
            fixed = None
            if "stiction" in eff and "stiction" not in g.effects:
                if explained or tuple(x for x in eff if x != "stiction") not in ranked:
                    continue
                # the donor's record cannot show the break-away force (its decay ends before the
                # net force falls inside it: the set without stiction stands for it there), but
                # its shoe is this one's: the stiction search here from the donor's parameters,
                # at the reversals nearest where this record stops (issue #12, seeds 1964, 2077:
                # only the large release shows stiction, and its own dry-friction parents, poor
                # there, put the search at the wrong reversals)
                tasks.append((eff, f, _cross_stiction, (r.rec, eff, g, f)))
                continue
            if "stiction" in eff:
                if "stiction_force_N_interval" not in g.params:
                    continue
                fixed = {"stiction_force": g.shoe.breakaway_force}
            w = math.sqrt(g.shoe.stiffness / g.shoe.equivalent_mass)
            # from the donor's shoe at this record's located change, and (the poor fit may have moved
            # its change time: 7.5 ms late on set 16 of draw 3, where its swing is then 1.8 mm off)
            # at the poor fit's change time and centre
            starts = [_start_from(g, r.rec.init, w=w, tc=r.rec.tc0, dF=g.shoe.threshold_force - r.rec.base["F0"])]
            if _ok(f):
                starts.append(_start_from(g, r.rec.init, w=w, tc=f.t_change,
                                          dF=f.shoe.threshold_force - r.rec.base["F0"]))
            if "end_stop" in eff and "end_stop" not in g.effects:
                # a donor that never met the stop says nothing of the restitution (_stop_starts)
                starts += _stop_starts(eff, starts[0], r.rec.t, r.rec.d, r.rec.base, r.rec.load_after,
                                       r.rec.d_start, n_best=1)
            tasks.append((eff, f, _fit_set, (r.rec, eff, starts, fixed)))
        for (eff, f, _, _), new in zip(tasks, _refit_side_by_side([t[2:] for t in tasks], least=4)):
            if _ok(new) and (not _ok(f) or new.rms < f.rms):
                scale_stderr(new, r.err)
                r.fits[eff] = new
                improved += 1
        _update_error(r)
    return improved


#: processes for a record's independent refits (:func:`cross_starts`, :func:`backward_starts`)
REFIT_WORKERS = 2


def _call(job):
    fn, args = job
    return fn(*args)


def _refit_side_by_side(jobs, least: int = 2):
    """``[fn(*args) for fn, args in jobs]`` on :data:`REFIT_WORKERS` forked processes
    (:func:`shoerig.parallel.map_records`: the records' data are inherited, not pickled); in
    this process for fewer than ``least`` jobs (a fork costs about what one refit does)."""
    from ..parallel import map_records

    return map_records(_call, jobs, REFIT_WORKERS if len(jobs) >= least else 1)


def _explained_level(o: RecordFits) -> float:
    """The residual [m] of a fit that explains record ``o`` as well as the data allow: its error
    level (still scatter, frame noise), or its best fit's residual where that is larger but still
    within ``UNEXPLAINED_FACTOR`` of it. A moving marker is measured worse than a still one (its
    smear, the lens-model residual over the swing: 7 µm rms where the still frames scatter by
    2 µm, issue #12 set 16 of draw 3), so the still scatter alone would refuse every fit of
    such a record as a donor of starting values."""
    level = max(o.err.level, o.rec.noise)
    best = min((f.rms for f in o.fits.values() if _ok(f)), default=float("inf"))
    return best if level < best <= UNEXPLAINED_FACTOR * level else level


def _cross_stiction(rec: _Record, eff, donor: FitResult, cur):
    """A stiction set ``eff`` on ``rec`` from ``donor``, a fit without stiction of another record
    (the set without stiction stands for ``eff`` there): the parent set fitted here from the
    donor's parameters, then the stiction search on it at the reversals nearest where this record
    stops (:func:`.fitting._stiction_fits`). The best try, or None."""
    parent = tuple(x for x in eff if x != "stiction")
    start = _start_from(donor, rec.init, w=math.sqrt(donor.shoe.stiffness / donor.shoe.equivalent_mass),
                        tc=cur.t_change if _ok(cur) else rec.tc0,
                        dF=(cur.shoe.threshold_force if _ok(cur) else donor.shoe.threshold_force) - rec.base["F0"])
    par = _fit_set(rec, parent, [start])
    if not _ok(par):
        return None
    try:
        tries = _stiction_fits(par, rec.t, rec.d, rec.base, rec.init, rec.load_after, rec.d_start, rec.noise,
                               t_still=rec.init["t_still"])
    except (ValueError, RuntimeError):
        return None
    return min(tries, key=lambda f: f.bic) if tries else None


def backward_starts(records) -> int:
    """The backward pass (:func:`_backward_pass`) again on each record after the cross and joint
    starts: those can bring a superset down to the record's error level (a large release that
    meets the stop, issue #12 seed 1632: viscous + Coulomb + quadratic + stop at 0.82 µm) while
    the set one effect smaller stays in the wrong basin it was first fitted in (2042 µm); a set
    that its superset with the extra effect near zero beats is a set not yet fitted. Updates
    ``records`` in place (new fits' standard errors scaled to the record's error); returns the
    number of fits improved."""
    improved = 0
    # (each record's pass reads and changes only its own fits: the records side by side)
    for r, (changed, tried) in zip(records, _refit_side_by_side([(_backward_changes, (r,)) for r in records])):
        r.rec.tried = tried
        for eff, f in changed:
            r.fits[eff] = f
            scale_stderr(f, r.err)
            improved += 1
        if improved:
            _update_error(r)
    return improved


def _backward_changes(r: RecordFits):
    """:func:`_backward_pass` on a copy of record ``r``'s fits: the fits it replaced
    ``[(set, fit), ...]`` in the sets' order, and the record's tried starts after it."""
    fits = dict(r.fits)
    _backward_pass(r.rec, fits)
    return [(eff, f) for eff, f in fits.items() if f is not r.fits.get(eff)], r.rec.tried


def joint_starts(records, effects, shoe) -> int:
    """Refit, on each record, the set ``effects`` and its subsets one effect smaller from the
    campaign's joint fit (``shoe``: the shared parameters, :func:`.joint.joint_fit`) where the
    record's own fit leaves more than 1.5 times its error level.

    A record whose own fit stopped at a wrong reversal, or traded its centre against its
    friction, starts where the shoe explains the other records. Where the shoe has no
    break-away force (a joint fit while the records move, or of the set without the stiction the
    static records named) but the records' fits of the set with stiction bound one
    (:func:`_records_breakaway`), those stiction sets are refitted too with the force held there,
    and sets with the stop also start from a restitution scan. Updates ``records`` in place;
    returns the number of fits improved.
    """
    improved = 0
    wanted = [tuple(effects)] + [_drop(effects, e) for e in effects if e not in ("stiction",)]
    held = shoe.breakaway_force if shoe.stiction_force is not None else None
    if held is None and "coulomb_friction" in effects and "stiction" not in effects:
        # a shoe fitted while its records move (:func:`.joint.joint_fit` ``moving_only``) has no
        # break-away force: the records' own stiction fits bound it, and a record whose fit is poor
        # restarts with its stiction sets held there (set 36 of draw 9: the large release, which
        # the joint fit left out, 482 µm rms)
        held = _records_breakaway(records, _ordered(tuple(effects) + ("stiction",)), shoe.stiffness)
        if held is not None:
            wanted += [_ordered(e + ("stiction",)) for e in wanted if "coulomb_friction" in e]
    for r in records:
        level = max(r.err.level, r.rec.noise)
        for eff in wanted:
            if not set(eff) & {"viscous_damping", "coulomb_friction"}:
                continue
            cur = r.fit(eff)
            if cur is not None and cur.rms <= 1.5 * level:
                continue
            if cur is None and not isinstance(r.fits.get(eff), FailedFit):
                continue  # not available on this record (a stop it never meets), or not fitted
            own = tuple(cur.effects) if cur is not None else tuple(eff)
            start = dict(r.rec.init, w=math.sqrt(r.rec.base["k"] / shoe.equivalent_mass),
                         tc=cur.t_change if cur is not None else r.rec.tc0,
                         dF=shoe.threshold_force - r.rec.base["F0"])
            for e in own:
                if e == "stiction":
                    continue
                start[e] = getattr(shoe, EFFECT_PARAMETER_NAMES[e]) * r.rec.base["k"] / shoe.stiffness \
                    if e != "end_stop" else shoe.restitution
            fixed = ({"stiction_force": held * r.rec.base["k"] / shoe.stiffness}
                     if "stiction" in own and held is not None else None)
            if "stiction" in own and fixed is None:
                continue
            starts = [start]
            if "end_stop" in own and shoe.stiction_force is None:
                # under dry friction the restitution decides at which reversal the plate stops, and
                # a shoe fitted while its records move may not have met the stop (its restitution a
                # flat direction: 0.95 in set 36 of draw 9)
                starts += _stop_starts(own, start, r.rec.t, r.rec.d, r.rec.base, r.rec.load_after,
                                       r.rec.d_start, n_best=2, fixed=fixed)
            new = _fit_set(r.rec, own, starts, fixed)
            if _ok(new) and (cur is None or new.rms < cur.rms):
                scale_stderr(new, r.err)
                r.fits[own] = new
                improved += 1
        _update_error(r)
    return improved


def _records_breakaway(records, eff, stiffness):
    """A break-away force [N] at plate stiffness ``stiffness`` [N/m] from the records' fits of the
    stiction set ``eff``: the middle of their intervals' intersection, else the median of their
    middles; None where no record has one."""
    los, his = [], []
    for r in records:
        f = r.fit(eff)
        if f is None or "stiction_force_N_interval" not in f.params:
            continue
        s = stiffness / r.rec.base["k"]
        lo, hi = f.params["stiction_force_N_interval"]
        los.append(lo * s)
        his.append(hi * s)
    if not los:
        return None
    common = common_interval(los, his)
    return 0.5 * (common[0] + common[1]) if common else float(np.median([0.5 * (a + b) for a, b in zip(los, his)]))


def _update_error(r: RecordFits) -> None:
    """Re-estimate a record's correlation time from its (possibly improved) best fit, and rescale
    its fits' standard errors to it."""
    best = min((f for f in r.fits.values() if _ok(f)), key=lambda f: f.rms)
    tau = correlation_time(best.residual)
    if tau == r.err.tau:
        return
    ratio = math.sqrt(tau / r.err.tau)
    for f in r.fits.values():
        if _ok(f):
            for k in f.stderr:
                if not (k == "stiction_force_N_stderr" and "stiction_force_N_interval" in f.params):
                    f.stderr[k] *= ratio
    r.err = replace(r.err, residual=best.rms, tau=tau)


@dataclass
class Held:
    """A record whose load changed by ``load_step`` [N] while the plate never left its rest.

    The plate was at rest before the change, its net force somewhere inside the band
    ``±F_s`` that dry friction holds (``F_s`` the break-away force); after the change the net
    force moved by ``load_step`` and stayed inside it. So ``2 F_s ≥ load_step``: the shoe has dry
    friction, and a break-away force of at least half the step. A shoe with no dry friction
    moves under any load change (by ``load_step / k``: millimetres, not noise); one whose
    break-away force is its sliding friction (no stiction) needs ``F_c ≥ load_step / 2``.
    """

    name: str
    load_step: float

    @property
    def breakaway_bound(self) -> float:
        """The smallest break-away force that can hold the plate through the step [N]."""
        return 0.5 * self.load_step


#: relative margin on a set's sliding friction before a held record rules it out for want of
#: stiction: the sliding friction is measured to a few per cent in a record that stops within a
#: swing (its fit trades the friction against the record's centre)
HELD_MARGIN = 0.1


def held_consistent(records, eff, held) -> bool:
    """Can a shoe of effect set ``eff`` hold the plate through the ``held`` records' load steps
    (:class:`Held`)? Not without dry friction; only where the set's break-away force reaches half
    the largest step, within :data:`HELD_MARGIN` and three standard errors: its sliding friction
    without stiction (:func:`campaign_friction`, the median over the records), its fitted
    break-away force with it (:func:`campaign_breakaway`; a force a record only bounds counts by
    its interval's upper end). A set whose records fix neither stands."""
    if not held:
        return True
    if "coulomb_friction" not in eff:
        return False
    fc = campaign_breakaway(records, eff) if "stiction" in eff else campaign_friction(records, eff)
    if fc is None:
        return True
    need = max(h.breakaway_bound for h in held)
    se = fc[1] if np.isfinite(fc[1]) else 0.0
    return need <= fc[0] * (1.0 + HELD_MARGIN) + 3.0 * se


@dataclass
class Selection:
    """The joint choice over a campaign's records.

    Attributes
    ----------
    effects : tuple of str
        The effects named.
    negligible : list of dict
        ``{effect, bound, threshold, measure}``: statistically present, practically not.
    criteria : dict
        ``"+".join(effects)`` -> summed ``BIC_eff`` of every available set [-].
    statistical : tuple
        The set chosen before the practical thresholds.
    held : list of Held
        Records whose load changed while the plate never moved (the sets
        that cannot hold it are not chosen: :func:`held_consistent`).
    held_used : bool
        Whether they ruled sets out (False where no admissible set could hold
        the plate: the fits decided alone).
    """

    effects: tuple
    negligible: list
    criteria: dict
    statistical: tuple
    held: list = field(default_factory=list)
    held_used: bool = False


def _joint(records, eff):
    vals = [r.value(eff) for r in records]
    return None if any(v is None for v in vals) else float(sum(vals))


def _drop(eff, e):
    """``eff`` without effect ``e`` (stiction goes with Coulomb friction)."""
    return tuple(x for x in eff if x != e and not (e == "coulomb_friction" and x == "stiction"))


def signs_disagree(fits, e) -> bool:
    """Records that measure effect ``e``'s parameter significantly (three correlation-scaled
    standard errors) with opposite signs: the shoe is the same in every record, so such a term
    is each record's own error (the camera's lens-model residual, its smear over a fast swing),
    not a property of the shoe. A value the fit held (a record that shows no curvature keeps the
    campaign's law: standard error 0) is not a measurement. Only for :data:`SIGNED_EFFECTS`;
    ``fits`` may hold None."""
    if e not in SIGNED_EFFECTS:
        return False
    name = _PARAMS[e][0]
    # (each record against its own errors, not the records' spread: opposite signs that each record
    # measures are the sharper statement, and records that disagree inflate the spread so far that
    # it would hide them — set 9 of draw 1's three values above give a Birge ratio of 5.3; the
    # set is then refused by :func:`_admissible` either way)
    signs = {math.copysign(1.0, f.params[name]) for f in fits
             if f is not None and e in f.effects and f.stderr.get(name + "_stderr", 0.0) > 0  # (measured, not held)
             and param_significant(f, e)}
    return len(signs) > 1


def _admissible_effect(records, eff, e) -> bool:
    """:func:`_admissible`'s test of one effect ``e`` of set ``eff``."""
    shown = [r.fit(eff) for r in records]
    ratio = consistency_ratio(shown, e)
    return (any(f is not None and e in f.effects and param_significant(f, e, ratio) for f in shown)
            and not signs_disagree(shown, e))


def _admissible(records, eff):
    """Every effect of ``eff`` significant on at least one record that can show it, and a signed one
    with one sign wherever it is (:func:`signs_disagree`); significant against the spread of the
    records' estimates where that exceeds their errors (:func:`.significance.consistency_ratio`)."""
    return all(_admissible_effect(records, eff, e) for e in eff) and bool(set(eff) & set(DAMPING_LAWS))


def _prune(records, best, crit, held=(), required=()):
    """Drop an effect while the set without it is within ``BIC_MARGIN`` (and can hold the
    ``held`` records); never one of ``required``."""
    changed = True
    while changed and len(best) > 1:
        changed = False
        for e in best:
            if e in required:
                continue
            sub = _drop(best, e)
            if (sub in crit and set(sub) & set(DAMPING_LAWS) and crit[sub] < crit[best] + BIC_MARGIN
                    and held_consistent(records, sub, held)):
                best, changed = sub, True
                break
    return best


def _practical(records, best, crit, travel, held=(), required=()):
    """Remove effects below their practical threshold (the smallest first); list them as negligible
    (never one that a ``held`` record needs: :func:`held_consistent`, nor one of ``required``)."""
    negligible = []
    while True:
        worst = None
        for e in best:
            if e in required:
                continue
            fits = [(f, r) for r in records if (f := r.fit(best)) is not None and e in f.effects]
            vals = [practical_measure(f, e, r.load_step, travel) for f, r in fits]
            if not vals:
                continue
            # the size that matters is the size where the effect is measured: a record that shows it
            # significantly (set 18 of draw 0: viscous damping 0.017 ± 0.001 N s/m in the large
            # release, a fraction of a percent of its energy, and 0.26 ± 0.27 in the small one,
            # 2 % "there" but not measured)
            ratio = consistency_ratio([f for f, _ in fits], e)
            shown = [v for v, (f, r) in zip(vals, fits) if param_significant(f, e, ratio)]
            # (no record measures it, against the records' spread: the smallest value, not a lone
            # record's claim — a set reached by pruning is not checked for admissibility again)
            value = max(v[0] for v in shown) if shown else min(v[0] for v in vals)
            bound = max(v[1] for v in vals)
            if e in SIGNED_EFFECTS and (pooled := pooled_measure([r.fit(best) for r in records], e, travel)):
                value, bound = pooled
            thr = PRACTICAL[e][0]
            sub = _drop(best, e)
            if value < thr and sub in crit and set(sub) & set(DAMPING_LAWS) and held_consistent(records, sub, held):
                if worst is None or value / thr < worst[1] / thr:
                    worst = (e, value, bound, sub)
        if worst is None:
            return best, negligible
        e, value, bound, best = worst
        negligible.append({"effect": e, "value": value, "bound": bound, "threshold": PRACTICAL[e][0],
                           "measure": PRACTICAL[e][1]})


def select(records, travel: float, held=(), required=()) -> Selection:
    """Choose the effect set jointly over ``records`` (RecordFits); ``travel`` [m] is the
    largest deflection measured (static and dynamic), for the cubic term's threshold; ``held``
    the records whose load changed while the plate never moved (:class:`Held`): only sets that
    can hold the plate through them are chosen, where any admissible one can; ``required`` effects
    that other evidence proves (the static records' spring law): only sets with them are chosen,
    where any admissible one has them, and they are neither pruned nor called negligible."""
    held = found = list(held)
    sets = list(dict.fromkeys(s for r in records for s in r.fits))
    crit = {s: v for s in sets if (v := _joint(records, s)) is not None}
    adm = [s for s in crit if _admissible(records, s) or s == ("viscous_damping",)]
    if not adm:
        raise ValueError("no candidate set is available on every record")
    if held:
        # stiction that no decay can show (every record's fit of the set stands for the set without
        # it: the plate stops at the same reversal either way) but that a held record proves: the
        # set without it is admissible and cannot hold the plate, so the set is the one with
        # stiction, its criterion its parent's (set 27 of draw 12: viscous + Coulomb + quadratic
        # fits both decays to 2 µm with 0.74 N of sliding friction; the 3.0 N step a record did not
        # follow needs 1.5 N; the set chosen instead, viscous + Coulomb + stiction, left 90-127 µm)
        for s in crit:
            parent = tuple(x for x in s if x != "stiction")
            if ("stiction" in s and s not in adm and parent in adm and not held_consistent(records, parent, held)
                    and all((f := r.fit(s)) is not None and "stiction" not in f.effects for r in records)):
                adm.append(s)
    holding = [s for s in adm if held_consistent(records, s, held)]
    if held and not holding:
        held = []   # (no fitted set can hold the plate: the records' fits decide alone)
    adm = holding if held else adm
    proved = [s for s in crit if all(e in s for e in required) and set(s) & set(DAMPING_LAWS)
              and (s in adm or all(x in required or _admissible_effect(records, s, x) for x in s))
              and (not held or held_consistent(records, s, held))]
    if required and proved:
        adm = proved
    else:
        required = ()
    best = min(adm, key=lambda s: crit[s])
    best = _prune(records, best, crit, held, required)
    stat = best
    best, negligible = _practical(records, best, crit, travel, held, required)
    best = _prune(records, best, crit, held, required) if negligible else best
    return Selection(best, negligible, {"+".join(s): v for s, v in crit.items()}, stat, found, bool(held))


def _unexplained(fit: FitResult, err: ErrorModel) -> bool:
    """Structure beyond the record's own error: the residual is not white and its RMS
    exceeds ``UNEXPLAINED_FACTOR`` times the error level (still frames, frame noise, and the
    moving marker's scatter across its path: :attr:`ErrorModel.moving_level`)."""
    from .signal import ljung_box
    return bool(fit.rms > UNEXPLAINED_FACTOR * err.moving_level and ljung_box(fit.residual) < 1e-6)


def campaign_friction(records, effects):
    """The shoe's sliding friction (Fc, stderr) [N] from a campaign's records: the median over
    the records of their fits of ``effects`` (and the median standard error).

    The friction is the same in every record, but a record that stops within a few cycles
    fixes it poorly: its fit trades the friction against the record's centre (its own
    threshold) and can settle in that wrong basin with a Jacobian standard error that says
    nothing of it (issue #12, seed 1448: 0.733 ± 0.000015 N there, 0.782 N in the two other
    records and 0.779 N from the statics). The median is the estimate that one such record
    of three cannot move; neither a weighting by the standard errors nor one record's value
    is. None without Coulomb friction or a fitted record."""
    if "coulomb_friction" not in effects:
        return None
    return _campaign_median(records, effects, lambda f: (f.params["coulomb_friction_N"],
                                                         f.stderr.get("coulomb_friction_N_stderr", np.inf))
                            if "coulomb_friction" in f.effects else None)


def campaign_breakaway(records, effects):
    """The shoe's break-away force (Fs, stderr) [N] from a campaign's records' fits of ``effects``
    (a set with stiction): the medians over the records, as :func:`campaign_friction`; a record
    that only bounds it (``stiction_force_N_interval``) gives its interval's upper end, with no
    error. None without stiction or a record whose fit gives the force."""
    if "stiction" not in effects:
        return None

    def force(f):
        if "stiction_force_N" not in f.params:
            return None
        if "stiction_force_N_interval" in f.params:
            # a force the record only bounds: as large as its interval's upper end, no more
            return float(f.params["stiction_force_N_interval"][1]), 0.0
        return f.params["stiction_force_N"], f.stderr.get("stiction_force_N_stderr", np.inf)

    return _campaign_median(records, effects, force)


def _campaign_median(records, effects, pick):
    """The medians of ``pick(fit) -> (value, stderr) or None`` over the records' fits of
    ``effects``; None where no record gives one."""
    got = [v for r in records if (f := r.fit(effects)) is not None and (v := pick(f)) is not None]
    return (float(np.median([v for v, _ in got])), float(np.median([e for _, e in got]))) if got else None


def record_result(rf: RecordFits, sel: Selection, *, weighed_mass=None, static_friction=None,
                  static_rest_force=None, static_stick_slip=False, static_law_cubic=False,
                  campaign_friction=None) -> DynamicResult:
    """The DynamicResult of one record for the jointly selected set (``campaign_friction``:
    :func:`campaign_friction`, for stiction from the static records)."""
    rec = rf.rec
    best = rf.fit(sel.effects)
    baseline = rf.fit(("viscous_damping",))
    if baseline is None:
        raise ValueError("the baseline (viscous damping only) could not be fitted: "
                         + getattr(rf.fits.get(("viscous_damping",)), "reason", "unknown"))
    fits = [f for f in rf.fits.values()]
    best = _static_stiction(rec, fits, best, static_rest_force, static_stick_slip, static_law_cubic,
                            campaign_friction)
    res = _result(rec, rf.f_osc, rf.periods, baseline, best, fits, _unexplained(best, rf.err))
    res.error = rf.err
    res.negligible = sel.negligible
    res.not_shown = [e for e in sel.effects if e not in best.effects]
    res.time = rec.t
    res.criteria = {"+".join(s): v for s in rf.fits if (v := rf.value(s)) is not None}
    res.diagnosis = diagnose(res, weighed_mass, static_friction, rec.stiffness)
    return res


def identify_dynamic(t, d, *, stiffness, threshold_force, load_before, load_after, cubic_stiffness=0.0,
                     weighed_mass=None, static_friction=None, static_rest_force=None, static_stick_slip=False,
                     travel=None, sets=None, workers=None) -> DynamicResult:
    """Identify one free-vibration record on its own (:func:`fit_record`, :func:`select`).

    Parameters as :func:`fit_record`, plus ``weighed_mass`` [kg] and
    ``static_friction`` [N] for the diagnosis, ``static_rest_force`` [N] and
    ``static_stick_slip`` for stiction shown by the static records
    (:func:`_static_stiction`), ``travel`` [m] for the cubic term's practical
    threshold (default: the record's largest deflection). ``workers`` is
    accepted for compatibility (the fits run in this process).
    """
    rf = fit_record(t, d, stiffness=stiffness, threshold_force=threshold_force, load_before=load_before,
                    load_after=load_after, cubic_stiffness=cubic_stiffness, sets=sets)
    travel = float(np.max(rf.rec.d)) if travel is None else travel
    sel = select([rf], travel)
    return record_result(rf, sel, weighed_mass=weighed_mass, static_friction=static_friction,
                         static_rest_force=static_rest_force, static_stick_slip=static_stick_slip)


#: FitResult parameters that are not forces (they keep their value when the force scale changes)
_UNSCALED = ("restitution", "stop_deflection_mm")


def rescale_fit(f, sigma: float, load_after: float):
    """The same motion with every force scaled by ``sigma`` (and the mass with it).

    ``m d'' = P − F0 − k d − …`` with the mass, the spring law and every damping and friction
    force multiplied by ``sigma`` is the same equation once the threshold is moved so that
    ``P − F0`` scales too (``F0' = P − sigma (P − F0)``; the load ``P`` [N] is known): the
    trajectory, hence the residual, the information criterion and the energy shares, are
    unchanged. A restitution and a stop position are not forces. FitResults only; others as given.
    """
    if not _ok(f):
        return f
    sh = f.shoe
    shoe = replace(sh, equivalent_mass=sh.equivalent_mass * sigma, stiffness=sh.stiffness * sigma,
                   threshold_force=load_after - sigma * (load_after - sh.threshold_force),
                   cubic_stiffness=sh.cubic_stiffness * sigma, viscous_damping=sh.viscous_damping * sigma,
                   quadratic_damping=sh.quadratic_damping * sigma, coulomb_friction=sh.coulomb_friction * sigma,
                   stiction_force=None if sh.stiction_force is None else sh.stiction_force * sigma)

    def sc(d, strip=""):
        out = {}
        for k, v in d.items():
            base = k[:-len(strip)] if strip and k.endswith(strip) else k
            if base in _UNSCALED:
                out[k] = v
            elif isinstance(v, (list, tuple)):
                out[k] = [x * sigma for x in v]
            else:
                out[k] = v * sigma
        return out

    return replace(f, shoe=shoe, params=sc(f.params), stderr=sc(f.stderr, "_stderr"))


def rescale_record(rf: RecordFits, stiffness: float, threshold_force: float, cubic_stiffness: float = 0.0):
    """A record's fits carried to the plate stiffness ``stiffness`` [N/m] and threshold
    ``threshold_force`` [N] without refitting (:func:`rescale_fit`: one record cannot tell a force
    scale, so every fit is as good at the new one); its analysis' starting values scaled too.
    ``cubic_stiffness`` [N/m³] becomes the start of later cubic fits."""
    rec = rf.rec
    sigma = stiffness / rec.base["k"]
    P = rec.load_after
    init = dict(rec.init)
    for e in ("viscous_damping", "coulomb_friction", "quadratic_damping", "stiction"):
        init[e] = init[e] * sigma
    init["cubic_stiffness"] = cubic_stiffness
    dec = dict(rec.dec)
    for key in ("coulomb_N", "quadratic"):
        if key in dec:
            dec[key] = dec[key] * sigma
    new_rec = replace(rec, stiffness=stiffness, base={"k": stiffness, "F0": threshold_force, "k3": 0.0},
                      init=init, dec=dec)
    fits = {s: rescale_fit(f, sigma, P) for s, f in rf.fits.items()}
    return replace(rf, rec=new_rec, fits=fits)

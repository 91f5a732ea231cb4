"""Campaign-level identification: every record of a campaign together.

The static points from the static tracks, the decay-centre stiffness where the
static records stick-slip (:func:`stiffness_from_decays`), every dynamic
record identified with it, and the paper's published model where the
campaign says it is the paper's rig. :func:`identify_records` returns the
``identification.json`` content (CONTRACT §3).

Units: SI inside; ``_mm`` only in the returned dictionaries.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pathlib import Path

import numpy as np

from .. import paper as P

from ..errors import ShoerigInputError
from ..shoegear import EFFECTS, Lever, Shoegear
from .fitting import _dense_decay, _simulate_record
from .joint import JointRecord, joint_fit, start_from_records
from .selection import (Held, backward_starts, campaign_friction, cross_starts, fit_record, flies_onto_stop,
                        joint_starts, record_result, rescale_record, select)
from .signal import NoMotion, last_moving_time, locate_change, noise_level, oscillation_frequency
from .significance import PRACTICAL
from .static import StaticPoint, against_law, identify_static

__all__ = ["DecayStiffness", "stiffness_from_decays", "published_model", "identify_records", "fit_json"]



@dataclass
class DecayStiffness:
    """Plate stiffness and threshold from decay centres (:func:`stiffness_from_decays`).

    Attributes
    ----------
    stiffness, stiffness_stderr : float
        ``k`` [N/m].
    threshold_force, threshold_force_stderr : float
        ``F0`` [N].
    centres : ndarray
        Each record's centre, where the spring balances its load [m].
    cubic_stiffness : float or None
        ``k3`` [N/m³] when the law through the centres is cubic (then a start of the refits).
    """

    stiffness: float
    stiffness_stderr: float
    threshold_force: float
    threshold_force_stderr: float
    centres: np.ndarray
    cubic_stiffness: float | None = None
    #: what fixed it: "centres" (a line or cubic through them) or "frequencies" (each centre's tangent frequency too)
    method: str = "centres"


#: frames with a lower tracking quality [0, 1] are left out of the identification
MIN_QUALITY = 0.5

def stiffness_from_decays(results, loads_after, static, min_span=2.0):
    """Plate stiffness [N/m] and threshold [N] from the centres of two or more free decays.

    A decay oscillates about the position where the spring balances the
    load after the change, ``F0 + k d = P`` (dry friction shifts each half
    swing's centre by ``±Fc/k`` symmetrically; the fitted model places the
    centre to the frame noise). Two records at different loads therefore fix
    ``k`` exactly, where static records with stiction cannot (they rest
    anywhere inside the friction band). A straight line through the centres
    by weighted least squares, each centre known to ~noise / √frames.

    Parameters
    ----------
    results : sequence of DynamicResult
    loads_after : sequence of float
        Their loads after the change [N].
    static : StaticResult
        Used only when it shows stick-slip and no curvature (a linear spring);
        otherwise its slope stands and this returns None.
    min_span : float
        Loads must span at least this [N] (else None).

    Returns
    -------
    DecayStiffness or None
    """
    # a centre is known to the noise only where the record's model explains it: a record left
    # ``unexplained`` (its best model misses the physics) places its centre where that model
    # trades it against its misfit (issue #12, seed 1929: k 65 % off through two such records),
    # so it is left out, and with fewer than two records left the static slope stands
    keep = [i for i, r in enumerate(results) if not getattr(r, "unexplained", False)]
    results = [results[i] for i in keep]
    P = np.asarray(loads_after, float)[keep]
    if not static.stick_slip or len(results) < 2 or np.ptp(P) < min_span:
        return None
    if static.cubic_supported or any(r.selected.shoe.cubic_stiffness != 0.0 for r in results):
        return _cubic_from_frequencies(results, P) or _cubic_from_decays(results, P)
    centres = np.array([(p - r.selected.shoe.threshold_force) / r.selected.shoe.stiffness
                        for r, p in zip(results, P)])
    A = np.column_stack([np.ones_like(centres), centres])
    (F0, k), *_ = np.linalg.lstsq(A, P, rcond=None)
    if not k > 0:
        return None
    # a centre's error as a load error k·σ on its point
    sig = np.array([k * r.noise / math.sqrt(max(r.selected.residual.size, 1)) for r in results])
    cov = np.linalg.pinv(A.T @ (A / sig[:, None] ** 2))
    return DecayStiffness(float(k), float(math.sqrt(cov[1, 1])), float(F0), float(math.sqrt(cov[0, 0])), centres)


def _cubic_from_frequencies(results, P):
    """The spring law of a cubic spring from each decay's centre *and* its tangent frequency there
    (:func:`.joint.start_from_records`): ``ω_i² = (k + 3 k3 c_i²) / m`` is a line in ``c_i²`` (each
    record's frequency is known to ~1e-5 whatever force scale it was fitted with) and the loads,
    known forces, then fix ``m`` and ``F0`` by a line through the records. Three centres alone
    determine ``F0, k, k3`` exactly, with nothing to spare (issue #12, seeds 2075, 2150: k 22 % and
    37 % off that way). None when not determined."""
    recs = [JointRecord(np.zeros(1), np.zeros(1), p, r.selected, max(r.error.level, r.noise)) for r, p in zip(results, P)]
    st = start_from_records(recs)
    if st is None:
        return None
    k, F0, k3, m = st
    c = np.array([_centre_of(r.selected.shoe, p) for r, p in zip(results, P)])
    # standard errors as the centres' (:func:`stiffness_from_decays`): each centre a load error k·σ/√n
    A = np.column_stack([np.ones_like(c), c])
    sig = np.array([k * r.noise / math.sqrt(max(r.selected.residual.size, 1)) for r in results])
    cov = np.linalg.pinv(A.T @ (A / sig[:, None] ** 2))
    return DecayStiffness(float(k), float(math.sqrt(cov[1, 1])), float(F0), float(math.sqrt(cov[0, 0])), c,
                          float(k3), "frequencies")


def _centre_of(shoe, load):
    from .joint import _centre
    return _centre(shoe, load)


def _cubic_from_decays(results, P):
    """The spring law ``P = F0 + k c + k3 c³`` through three or more decay centres (a cubic spring
    with stick-slip: the static curvature is as poor as the static slope). Each record's centre
    solves its own fitted law at its load. None with fewer than three records."""
    if len(results) < 3:
        return None
    from scipy.optimize import brentq
    centres = []
    for r, p in zip(results, P):
        sh = r.selected.shoe
        f = lambda c, sh=sh, p=p: sh.threshold_force + sh.stiffness * c + sh.cubic_stiffness * c**3 - p  # noqa: E731
        try:
            centres.append(brentq(f, -0.05, 0.2))
        except ValueError:
            return None
    c = np.array(centres)
    A = np.column_stack([np.ones_like(c), c, c**3])
    (F0, k, k3), *_ = np.linalg.lstsq(A, P, rcond=None)
    if not k > 0:
        return None
    sig = np.array([k * r.noise / math.sqrt(max(r.selected.residual.size, 1)) for r in results])
    cov = np.linalg.pinv(A.T @ (A / sig[:, None] ** 2))
    return DecayStiffness(float(k), float(math.sqrt(cov[1, 1])), float(F0), float(math.sqrt(cov[0, 0])), c,
                          float(k3), "frequencies")


def published_model(stiffness, mass, lever, t, d, t_change, d_start, load_after, threshold_force):
    """The paper's FEM shoegear (0.5 N·m·s/rad viscous, §5) run on this record.

    The rotational damping becomes ``c = 0.5 / a²`` at the plate.
    """
    c = P.ROTATIONAL_DAMPING_N_M_S_PER_RAD / lever.pivot_to_plate**2
    shoe = Shoegear(mass, stiffness, threshold_force, viscous_damping=c)
    model = _simulate_record(shoe, t_change, d_start, load_after, t)
    td, _ = _dense_decay(shoe, t_change, d_start, load_after, float(t[-1]))
    return {"viscous_damping_N_s_per_m": c, "equivalent_mass_kg": mass,
            "rms_residual_mm": float(np.sqrt(np.mean((model - d) ** 2)) * 1e3), "decay_time_s": td}


def fit_json(f, decay) -> dict:
    """A fit's ``baseline``/``selected`` entry (CONTRACT §3): parameters SI, residual [mm], decay [s]."""
    out = {"effects": list(f.effects), "parameters": {**f.params, **f.stderr,
                                                      "equivalent_mass_kg": f.shoe.equivalent_mass,
                                                      "threshold_force_N": f.shoe.threshold_force},
           "rms_residual_mm": f.rms * 1e3, "decay_time_s": decay, "bic": f.bic,
           "ljung_box_p": f.ljung_box_p, "load_change_time_s": f.t_change,
           "start_deflection_mm": f.d_start * 1e3}
    return out


#: fewest static records with a measured frame the static identification needs (a threshold and a
#: slope: two loads at rest on the stop or above it, and one more to see the bend)
MIN_STATIC_RECORDS = 3


def static_points(camp, static_tracks: dict, min_quality: float = MIN_QUALITY, left_out=None):
    """One :class:`StaticPoint` per static record: the median height [m] of its good frames.

    A record none of whose frames was measured (the marker not found, or too little of it) is an
    error; with a list ``left_out`` it is left out instead and ``{"name", "reason"}`` appended,
    while :data:`MIN_STATIC_RECORDS` records remain (a marker the camera loses at one load should
    not cost the campaign).
    """
    pts, lost = [], []
    for rec in camp.static:
        tr = static_tracks[rec.index]
        ok = np.isfinite(tr.y) & (tr.quality >= min_quality)
        if ok.sum() < 1:
            lost.append((rec, f"{rec.video}: the marker was not found in any frame"))
            continue
        y = tr.y[ok]
        pts.append(StaticPoint(rec.load, rec.direction, float(np.median(y)), float(np.std(y)), int(ok.sum())))
    if not camp.static:
        raise ShoerigInputError(f"{camp.folder}: no static records: the plate stiffness and the stop "
                                "position come from them")
    if lost and (left_out is None or len(pts) < MIN_STATIC_RECORDS):
        extra = "" if left_out is None else f" (and {len(pts)} static records left, under {MIN_STATIC_RECORDS})"
        raise ShoerigInputError(lost[0][1] + extra)
    if left_out is not None:
        left_out.extend({"name": Path(str(rec.video)).name, "reason": why} for rec, why in lost)
    return pts


def static_json(S) -> dict:
    """The ``static`` section of ``identification.json`` from a StaticResult."""
    st = {"plate_stiffness_N_per_m": S.plate_stiffness, "plate_stiffness_N_per_m_stderr": S.plate_stiffness_stderr,
          "spring_stiffness_N_per_m": S.spring_stiffness, "threshold_force_N": S.threshold_force,
          "threshold_force_N_stderr": S.threshold_force_stderr, "friction_force_N": S.friction_force,
          "friction_force_N_stderr": S.friction_force_stderr, "points": S.points,
          "curvature": {"supported": S.cubic_supported, "f_test_p_value": S.cubic_p_value},
          "table2": S.table, "stop_height_mm": S.stop_height * 1e3, "rms_residual_N": S.rms_residual,
          "noise_force_N": S.noise_force, "stick_slip": S.stick_slip, "max_rest_force_N": S.max_rest_force}
    if S.cubic_supported:
        st["cubic_stiffness_N_per_m3"] = S.cubic_stiffness
        st["cubic_stiffness_N_per_m3_stderr"] = S.cubic_stiffness_stderr
    return st


def _fit_one(kw):
    """:func:`~.selection.fit_record` on one record's keywords; the ValueError it raises is returned."""
    try:
        return fit_record(**kw)
    except ValueError as e:
        return e


def fit_records(jobs, workers=None):
    """:func:`~.selection.fit_record` on each of ``jobs`` (keyword dicts), side by side on
    ``workers`` processes (default: the CPUs this process may use, at most one per record).

    The records of a campaign are independent until the joint selection: each fit costs seconds
    (a few hundred output-error fits), and the machine's other cores are idle. Forked processes
    (:func:`shoerig.parallel.map_records`: the compiled model and the records' arrays are
    inherited, not pickled; one process where a pool cannot start). Returns the RecordFits, or
    the ValueError a record raised, in the order of ``jobs``."""
    import os

    from ..parallel import map_records

    if workers is None:
        workers = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return map_records(_fit_one, jobs, workers)


class Kept(list):
    """The prepared records of :func:`identify_dynamic_records` (its ``keep``), with ``held``: the
    records the plate did not follow (:class:`~.selection.Held`)."""

    def __init__(self, *args):
        super().__init__(*args)
        self.held = []


def identify_dynamic_records(camp, dynamic_tracks: dict, S, k, F0, min_quality: float = MIN_QUALITY, k3=None,
                             joint=None, left_out=None, previous=None, keep=None):
    """Every dynamic record identified with plate stiffness ``k`` [N/m] and threshold ``F0`` [N].

    Every candidate set is fitted on every record (:func:`~.selection.fit_record`)
    and the effect set is chosen jointly over all of them
    (:func:`~.selection.select`: the shoe is the same in each record).

    ``joint``: a :class:`~.joint.JointFit` of the campaign, whose shared parameters restart the
    fits a record leaves poor (:func:`~.selection.joint_starts`).

    A record that shows no free vibration (the plate never leaves its rest, or shows not one
    extremum after the change) is left out while another record remains; one under a full
    period starts from another record's frequency, or, with none, from its own half periods:
    ``left_out`` (a list) receives ``{"name", "reason"}`` for each; with none left, the first
    record's reason is the error.

    ``previous``: the ``keep`` of an earlier call on the same records (with another ``k``): its fits
    are carried to ``k``, ``F0`` by scaling the forces (:func:`~.selection.rescale_record`: one record
    cannot tell a force scale, so each fit is exactly as good at the new one) instead of being
    fitted again; ``keep`` (a list) receives this call's prepared records.

    Returns a list of ``(record, track, good-frame mask, deflection [m], DynamicResult)``
    and the :class:`~.selection.Selection`.
    """
    if previous is not None:
        return _identify_again(camp, dynamic_tracks, S, k, F0, k3, joint, previous, keep)
    data, failed, held = [], [], []
    for rec in camp.dynamic:
        tr = dynamic_tracks[rec.name]
        if not np.all(np.isfinite(tr.time)):
            raise ShoerigInputError(f"{_source(rec)}: no frame times (a folder of frames needs a timestamps file)")
        ok = np.isfinite(tr.y) & (tr.quality >= min_quality)
        d = S.stop_height - tr.y[ok]
        t = tr.time[ok]
        try:
            nl = max(noise_level(d), 1e-7)
            f, periods = (oscillation_frequency(t, d, locate_change(t, d, nl)[0], last_moving_time(t, d, nl))
                          if ok.sum() >= 30 and np.ptp(d) > 0 else (float("nan"), []))
        except ValueError as e:
            failed.append((rec, str(e)))
            if isinstance(e, NoMotion) and rec.load_before is not None and rec.load_after is not None:
                # a load change the plate did not follow: held by friction (selection.Held), where a
                # free plate would have moved five times as far as the departure it is searched for
                # (locate_change: 10 noise levels and 50 µm; a step of a few hundredths of a newton
                # moves a free plate by less)
                # (both loads above the threshold: below it the plate rests on its stop, and a
                # change there moves nothing, friction or not)
                lb, la = float(rec.load_before), float(rec.load_after)
                step = abs(la - lb)
                if min(lb, la) > F0 and step / k >= 5.0 * max(10.0 * nl, 5e-5):
                    held.append(Held(rec.name, step))
            continue
        # (a release below the threshold that reaches the stop, as selection._flight_frequency
        # judges it: the periods of its bounces there are no measure of the spring's frequency;
        # a plate that friction holds short of the stop is not one. Whether it ends resting there
        # is not the test: stiction may hold it just above after its bounces — seed 2443, whose
        # bounces then started every record's fit at their frequency)
        below = d.size >= 5 and flies_onto_stop(d, float(np.median(d[:5])), nl, F0, rec.load_after)
        data.append((0 if below else len(periods), rec, tr, ok, d, below))
    flights = [x[5] for x in data]
    data = [x[:5] for x in data]
    if data and all(flights):
        # every record that moved released the plate below its threshold: it flies onto the stop
        # and rests there, and no record shows the spring's free vibration. A flight of a few
        # frames does not tell the damping laws apart (random_protocol seeds 1481, 1925, 2295:
        # viscous damping named, alone, for Coulomb friction with stiction or a cubic spring)
        raise ShoerigInputError(
            "no free-vibration record: every dynamic record that moved ("
            + ", ".join(str(_source(r) or r.name) for _, r, *_ in data)
            + f") changes the load to below the threshold ({F0:.1f} N), so the plate flies onto its stop "
            "and rests there; the damping cannot be identified from those flights. Add a release or a "
            "step that ends above the threshold")
    # the records with the most cycles first: their frequency starts the short-lived ones'
    # (where the cycles tie, the records' own order: a flight's start from its flight time is
    # exact, a decay that stops within a swing starts from its half periods, and neither is the
    # better donor always; a review's "flights last" was not kept untested)
    order = sorted(range(len(data)), key=lambda i: -data[i][0])
    prepared, w_hint = [None] * len(data), None
    law = S.cubic_stiffness if k3 is None else k3

    def job(i, hint):
        _, rec, tr, ok, d = data[i]
        return dict(t=tr.time[ok], d=d, stiffness=k, threshold_force=F0, load_before=rec.load_before,
                    load_after=rec.load_after, cubic_stiffness=law, w_hint=hint, across=tr.x[ok])

    # a record with three cycles or more measures its own frequency (the hint is not used): those
    # are fitted side by side, the others after them with the first's frequency
    # (the first record fitted gives the hint; once it is known, the records still to fit need
    # nothing from each other: they too are fitted side by side)
    own = [i for i in order if data[i][0] >= 3]
    done = dict(zip(own, fit_records([job(i, None) for i in own])))
    later = []
    for i in order:
        if i not in done:
            if w_hint is not None:
                later.append(i)
                continue
            done[i] = _fit_one(job(i, None))
        rf = done[i]
        if w_hint is None and not isinstance(rf, ValueError):
            best = min((f for f in rf.fits.values() if getattr(f, "status", "fitted") == "fitted"),
                       key=lambda f: f.rms)
            w_hint = math.sqrt(best.shoe.stiffness / best.shoe.equivalent_mass)
    done.update(zip(later, fit_records([job(i, w_hint) for i in later])))
    for i in order:
        rf = done[i]
        rec = data[i][1]
        if isinstance(rf, ValueError):
            failed.append((rec, str(rf)))
            continue
        prepared[i] = data[i][1:] + (rf,)
    prepared = [p for p in prepared if p is not None]
    if failed and (not prepared or left_out is None):
        rec, why = failed[0]
        raise ShoerigInputError(f"{_source(rec)}: {why}")
    if left_out is not None:
        left_out[:] = [{"name": rec.name, "reason": why} for rec, why in failed]
    if not prepared:
        return [], None
    _share_curvature(prepared, k, F0, w_hint)
    return _select_records(camp, S, prepared, joint, keep, held)


def _identify_again(camp, dynamic_tracks, S, k, F0, k3, joint, previous, keep):
    """:func:`identify_dynamic_records` from an earlier call's fits, carried to ``k``, ``F0``
    (the records the plate did not follow: as ``previous`` found them)."""
    held = getattr(previous, "held", [])
    prepared = [(rec, tr, ok, d, rescale_record(rf, k, F0, k3 or 0.0)) for rec, tr, ok, d, rf in previous]
    if prepared and k3:
        # a cubic term the campaign's law now has: its sets fitted where this record had not shown one
        w_hint = max((p[4].rec.w0 for p in prepared), default=None)
        for i, (rec, tr, ok, d, rf) in enumerate(prepared):
            if rf.shows_curvature:
                continue
            prepared[i] = (rec, tr, ok, d, fit_record(tr.time[ok], d, stiffness=k, threshold_force=F0,
                                                      load_before=rec.load_before, load_after=rec.load_after,
                                                      cubic_stiffness=k3, w_hint=w_hint, curvature=True,
                                                      across=tr.x[ok]))
    if not prepared:
        return [], None
    return _select_records(camp, S, prepared, joint, keep, held)


def _select_records(camp, S, prepared, joint, keep, held=()):
    """The campaign-level starts, the joint selection and each record's result (see
    :func:`identify_dynamic_records`); ``held``: the :class:`~.selection.Held` records."""
    if keep is not None:
        keep[:] = prepared
        if isinstance(keep, Kept):
            keep.held = list(held)
    if joint is not None:
        joint_starts([p[4] for p in prepared], joint.effects, joint.shoe)
    cross_starts([p[4] for p in prepared])  # the same shoe: a hard record starts where an easy one converged
    backward_starts([p[4] for p in prepared])  # a set its superset (improved by those starts) now beats
    travel = max([p["deflection_mm"] * 1e-3 for p in S.points] + [float(np.max(p[3])) for p in prepared])
    # the spring law the static records measure (their F-test, no stick-slip, and practical over
    # their own travel): a fact of the shoe the decays need not show (random_protocol seed 1112:
    # -2303 ± 0.9 N/m³ from seven static loads, 4.8 % of the spring force over 75 mm, and one small
    # decay beside two flights onto the stop, whose BIC dropped it)
    static_travel = max([p["deflection_mm"] * 1e-3 for p in S.points] + [0.0])
    required = (("cubic_stiffness",) if S.cubic_supported and not S.stick_slip and S.plate_stiffness > 0
                and abs(S.cubic_stiffness) * static_travel**2 / S.plate_stiffness >= PRACTICAL["cubic_stiffness"][0]
                else ())
    try:
        sel = select([p[4] for p in prepared], travel, held=held, required=required)
    except ValueError as e:
        raise ShoerigInputError(f"{camp.folder}: {e}") from None
    res = []
    fc_campaign = campaign_friction([p[4] for p in prepared], sel.effects)
    for rec, tr, ok, d, rf in prepared:
        R = record_result(rf, sel, weighed_mass=camp.rig.moving_mass, static_friction=S.friction_force,
                          static_rest_force=S.max_rest_force, static_stick_slip=S.stick_slip,
                          static_law_cubic=S.cubic_supported, campaign_friction=fc_campaign)
        res.append((rec, tr, ok, d, R))
    # stiction the static records show (stick-slip) where the decays cannot: named for the campaign
    # when the records' decays bound it (:func:`~.selection._static_stiction`)
    if any("stiction" in r[4].selected.effects for r in res) and "stiction" not in sel.effects:
        sel.effects = tuple(e for e in EFFECTS if e in set(sel.effects) | {"stiction"})
    return res, sel


def _share_curvature(prepared, k, F0, w_hint):
    """A non-linear spring shown by one record is fitted on every record (the same spring).

    A record that stops within a few cycles (stiction, strong friction) cannot show
    its half periods changing with amplitude, and stick-slip static records hide the
    curvature from the F-test; the cubic sets are then refitted on such records,
    started from the cubic term of the record that showed it (the same base
    stiffness ``k`` [N/m] and threshold ``F0`` [N] in every record). Updates
    ``prepared`` in place.
    """
    showing = [p[4] for p in prepared if p[4].shows_curvature]
    if not showing or len(showing) == len(prepared):
        return
    cubic = [f for rf in showing for s, f in rf.fits.items() if "cubic_stiffness" in s and getattr(f, "status", "") == "fitted"]
    if not cubic:
        return
    k3 = min(cubic, key=lambda f: f.rms).shoe.cubic_stiffness
    redo = [i for i, p in enumerate(prepared) if not p[4].shows_curvature]
    jobs = [dict(t=tr.time[ok], d=d, stiffness=k, threshold_force=F0, load_before=rec.load_before,
                 load_after=rec.load_after, cubic_stiffness=k3, w_hint=w_hint, curvature=True, across=tr.x[ok])
            for rec, tr, ok, d, _ in (prepared[i] for i in redo)]
    for i, new in zip(redo, fit_records(jobs)):
        if isinstance(new, ValueError):
            raise new
        prepared[i] = prepared[i][:4] + (new,)


def _source(rec):
    """The file a record's track came from (its video, or its track CSV)."""
    return getattr(rec, "video", None) or getattr(rec, "track", None)


def _decay_stiffness_json(st, S, lever, from_decays, n_runs, joint=False):
    """Replace the static stiffness in ``st`` by the decay centres' (keeping the static one beside)."""
    k_dec = from_decays.stiffness
    st.update({"plate_stiffness_static_N_per_m": S.plate_stiffness,
               "plate_stiffness_static_N_per_m_stderr": S.plate_stiffness_stderr,
               "threshold_force_static_N": S.threshold_force,
               "plate_stiffness_N_per_m": k_dec, "plate_stiffness_N_per_m_stderr": from_decays.stiffness_stderr,
               "threshold_force_N": from_decays.threshold_force,
               "threshold_force_N_stderr": from_decays.threshold_force_stderr,
               "spring_stiffness_N_per_m": float(lever.spring_stiffness(k_dec)),
               "stiffness_source": ((f"a joint fit of the shared parameters to {n_runs} free decays"
                                     if joint else f"the centres of {n_runs} free decays"
                                     + (" and their tangent frequencies there" if from_decays.method == "frequencies"
                                        else ""))
                                    + " (the static records show stick-slip, so their slope is not used)"),
               "decay_centres_mm": [float(c * 1e3) for c in from_decays.centres]})
    if from_decays.cubic_stiffness is not None:
        st["cubic_stiffness_static_N_per_m3"] = S.cubic_stiffness
        st["cubic_stiffness_N_per_m3"] = from_decays.cubic_stiffness


def record_json(camp, rec, tr, ok, d, R, note: str = "") -> dict:
    """One ``dynamic`` entry of ``identification.json`` (CONTRACT §3)."""
    sel = fit_json(R.selected, R.decay_time_selected)
    if R.unexplained:
        sel["effects"].append("unexplained")
    sel["negligible"] = [dict(x) for x in R.negligible]
    sel["not_shown"] = list(R.not_shown)
    floor = 0.5 * float(np.median(np.diff(tr.time)))
    err_b = abs(R.decay_time_baseline - R.decay_time_measured)
    err_s = max(abs(R.decay_time_selected - R.decay_time_measured), floor)
    return {
        "name": rec.name,
        "oscillation_frequency_Hz": R.oscillation_frequency,
        "periods_s": R.periods,
        "natural_frequency_Hz": R.natural_frequency,
        "decay_time_s": R.decay_time_selected,
        "decay_time_measured_s": R.decay_time_measured,
        "equivalent_mass_kg": R.selected.shoe.equivalent_mass,
        "weighed_mass_kg": camp.rig.moving_mass,
        "rest_deflection_mm": R.rest_deflection * 1e3,
        "load_change_time_s": R.t_change,
        "noise_mm": R.noise * 1e3,
        "baseline": dict(fit_json(R.baseline, R.decay_time_baseline), model="linear_viscous"),
        "selected": sel,
        "gain": {"rms_residual_ratio": R.baseline.rms / R.selected.rms,
                 "decay_time_error_ratio": err_b / err_s},
        "diagnosis": R.diagnosis + note,
        "decrement": R.decrement,
        "candidates": [candidate_json(f, R.criteria) for f in sorted(R.candidates, key=_candidate_order)],
        "frames_used": int(ok.sum()),
        "frames_lost": int((~ok).sum()),
        "error_model": R.error.to_dict() if R.error is not None else None,
        "residual": {"time_s": [float(x) for x in R.time], "residual_mm": [float(x) * 1e3 for x in R.selected.residual]}
        if R.time is not None else None,
    }


def _candidate_order(f):
    st = getattr(f, "status", "fitted")
    return ({"fitted": 0, "not_fitted": 1, "failed": 2}.get(st, 3), getattr(f, "bic", 0.0))


def candidate_json(f, criteria=None) -> dict:
    """A row of the candidate table: a fitted set (with its ``bic_eff``), or a failed or
    unfitted one with its reason."""
    st = getattr(f, "status", "fitted")
    if st != "fitted":
        row = {"effects": list(f.effects), "rms_residual_mm": None, "bic": None, "status": st, "reason": f.reason}
        if getattr(f, "stands_for", None) is not None:
            row["stands_for"] = list(f.stands_for)
        return row
    row = {"effects": list(f.effects), "rms_residual_mm": f.rms * 1e3, "bic": f.bic, "status": "fitted"}
    if criteria is not None and "+".join(f.effects) in criteria:
        row["bic_eff"] = criteria["+".join(f.effects)]
    return row


def paper_published(lever, tr, ok, d, R, rec) -> dict:
    """The paper's own FEM shoegear (§5) on this record: 11300 N/m, 0.5 N·m·s/rad, simulated at 2.19 Hz."""
    k_pub = lever.plate_stiffness(P.SPRING_STIFFNESS_N_PER_M)
    m_pub = k_pub / (2 * np.pi / P.PUBLISHED_PERIOD_S) ** 2
    out = published_model(k_pub, m_pub, lever, tr.time[ok], d, R.t_change, R.selected.d_start,
                          rec.load_after, R.selected.shoe.threshold_force)
    out["source"] = ("paper §5: spring 11300 N/m via the lever, rotational damping "
                     "0.5 N·m·s/rad, mass from its simulated 0.4575 s period")
    return out


def identify_records(camp, static_tracks: dict, dynamic_tracks: dict, *, min_quality: float = MIN_QUALITY) -> dict:
    """``identification.json`` content (CONTRACT §3) from the tracks of a campaign's records.

    Parameters
    ----------
    camp : Campaign
    static_tracks : dict
        record index -> track (``y`` [mm, up], ``quality``) of each static record.
    dynamic_tracks : dict
        record name -> track (``time`` [s], ``y``, ``quality``) of each dynamic record.
    min_quality : float
        Frames with a lower tracking quality are left out [-].
    """
    lever = Lever(camp.rig.pivot_to_plate, camp.rig.pivot_to_spring)
    static_left_out = []   # static records none of whose frames was measured
    pts = static_points(camp, static_tracks, min_quality, left_out=static_left_out)
    S = identify_static(pts, lever)
    st = static_json(S)
    st["records_left_out"] = static_left_out
    out = {"campaign": camp.name, "static": st, "dynamic": []}
    left_out = []  # records that show no free vibration, with the reason
    prepared = Kept()
    runs, sel = identify_dynamic_records(camp, dynamic_tracks, S, S.plate_stiffness, S.threshold_force,
                                         min_quality, left_out=left_out, keep=prepared)
    # stick-slip: the static points rest anywhere inside the friction band, so their
    # slope is only as good as that scatter; two or more decay centres fix k exactly
    joint = _joint(runs, sel, S)
    from_decays = (DecayStiffness(joint.stiffness, joint.stiffness_stderr, joint.threshold_force,
                                  joint.threshold_force_stderr, joint.centres,
                                  joint.cubic_stiffness if "cubic_stiffness" in joint.effects else None)
                   if joint is not None else
                   stiffness_from_decays([r[4] for r in runs], [r[0].load_after for r in runs], S))
    note = ""
    if from_decays is not None:
        _decay_stiffness_json(st, S, lever, from_decays, len(runs), joint=joint is not None)
        S_law = against_law(S, from_decays.stiffness, from_decays.threshold_force,
                            from_decays.cubic_stiffness or 0.0)
        runs, sel = identify_dynamic_records(camp, dynamic_tracks, S_law, from_decays.stiffness,
                                             from_decays.threshold_force, min_quality,
                                             k3=from_decays.cubic_stiffness, joint=joint, left_out=left_out,
                                             previous=prepared)
        note = (f" The static records show stick-slip, so their slope ({S.plate_stiffness:.1f} N/m) is not "
                f"trusted: the plate stiffness, {st['plate_stiffness_N_per_m']:.1f} N/m, comes from "
                + (f"a joint fit of the {len(runs)} free decays (shared parameters)." if joint is not None else
                   f"the centres of the {len(runs)} free decays."))
    for rec, tr, ok, d, R in runs:
        item = record_json(camp, rec, tr, ok, d, R, note)
        if getattr(camp, "paper_rig", False):  # the campaign says it is the paper's rig ([campaign] paper_rig)
            item["published"] = paper_published(lever, tr, ok, d, R, rec)
        out["dynamic"].append(item)
    if sel is not None:
        out["selection"] = selection_json(sel, runs)
        out["selection"]["records_left_out"] = list(left_out)
    if joint is not None and sel is not None and tuple(sel.effects) != tuple(joint.effects):
        # the shared parameters reported are the finally selected set's
        joint = _joint(runs, sel, S) or joint
    if joint is not None:
        out["joint"] = joint_json(joint, runs)
    return out


def _joint(runs, sel, S, min_span=2.0):
    """The joint fit of the selected set over the dynamic records (:func:`.joint.joint_fit`),
    where the static records stick-slip (their slope and curvature are then poor) and the
    records' loads after the change span at least ``min_span`` [N]; else None.

    With dry friction, where that fit is refused, the set without stiction is fitted to each
    record while it moves (``moving_only``): the result's effects may then lack the selection's
    stiction."""
    if sel is None or not S.stick_slip or len(runs) < 2 or np.ptp([r[0].load_after for r in runs]) < min_span:
        return None
    effects = tuple(sel.effects)
    fits = [R.selected for rec, tr, ok, d, R in runs]

    def fit(effects, fits, moving_only=False):
        recs = [JointRecord(tr.time[ok], d, rec.load_after, f, max(R.error.level, R.noise), R.error.tau)
                for (rec, tr, ok, d, R), f in zip(runs, fits)]
        # fitted while the records move, the solver starts farther from the records' own fits (each
        # was made with its stop): set 36 of draw 9 converged to k within 0.01 % in 200 evaluations,
        # not in 60
        return joint_fit(recs, effects, moving_only=moving_only, max_nfev=200 if moving_only else 60)

    if "stiction" not in effects:
        J = fit(effects, fits)
        if J is None and "coulomb_friction" in effects:
            # the static records stick-slip, so the decays too may stop where a break-away force
            # holds them, which the decays' own set may not name (set 29 of draw 9: the large release
            # 31 µm off under the shared shoe, refused; k then 4.7 % off from the decays' centres)
            J = fit(effects, fits, moving_only=True)
        return J
    plain = (tuple(e for e in effects if e != "stiction"), [_without_stiction(f) for f in fits])
    J = None
    if "stiction" not in sel.statistical:
        # stiction named from the static records alone: no decay shows it (each stops where its
        # sliding friction stops it; the break-away force is set inside an interval that changes
        # nothing of the motion), so the decays' shared parameters are those of the set without it.
        # Holding one break-away force in every record's model stops some early and the joint fit
        # is refused (issue #12, seed 2075: k then 22 % off from three decay centres)
        J = fit(*plain)
    if J is None and any("stiction_force_N_interval" in f.params for f in fits):
        # a record that stops within a swing can need its break-away force while its model with one
        # effect less fits it as well as the data tell (set 29 of draw 8: a 14 mm release stuck at its
        # first reversal; without stiction the shared shoe leaves the large release 77 µm off and the
        # joint fit is refused, k then 6.3 % off from the decays' centres)
        J = fit(effects, fits)
    if J is None:
        # one held break-away force can stop a record a reversal early or late as the shared
        # parameters move: the shoe without it, fitted to each record while it moves (set 36 of
        # draw 7: refused with the large release 244 µm off; k then 7.8 % off from the centres)
        J = fit(*plain, moving_only=True)
    return J


def _without_stiction(f):
    """A fit whose stiction the static records named (the decay the same without it) as its parent."""
    from dataclasses import replace
    if "stiction" not in f.effects:
        return f
    params = {k: v for k, v in f.params.items() if not k.startswith("stiction_force")}
    stderr = {k: v for k, v in f.stderr.items() if not k.startswith("stiction_force")}
    return replace(f, effects=tuple(e for e in f.effects if e != "stiction"), params=params, stderr=stderr,
                   shoe=replace(f.shoe, stiction_force=None))


def joint_json(J, runs) -> dict:
    """The ``joint`` section: the shared parameters fitted to every dynamic record together."""
    return {"effects": list(J.effects), "parameters": {**J.params, **J.stderr},
            "records": [{"name": runs[i][0].name, "load_change_time_s": tc, "rms_residual_mm": rms * 1e3,
                         "centre_mm": float(c * 1e3)}
                        for i, tc, rms, c in zip(J.used, J.t_change, J.rms, J.centres)],
            "records_left_out": [runs[i][0].name for i in range(len(runs)) if i not in J.used],
            "moving_only": bool(J.moving_only),
            "method": ("one least-squares fit of the shared parameters (mass, spring law, damping, friction, stop) "
                       "to the free-vibration records their own fits explain (to three error levels), each weighted by "
                       "its error level; each record's own load-change time; "
                       + ("each record only while it moves (up to its last moving frame: the same motion without its "
                          "break-away force, which is not fitted; rms_residual_mm over those frames)"
                          if J.moving_only else "one break-away force held inside every record's interval"))}


def selection_json(sel, runs) -> dict:
    """The campaign-level ``selection`` section: the jointly named effects, the negligible ones
    with their bounds, the criterion of every set available on all records."""
    return {"effects": list(sel.effects),
            "unexplained": [rec.name for rec, _, _, _, R in runs if R.unexplained],
            "negligible": [dict(x) for x in sel.negligible],
            "statistically_selected": list(sel.statistical),
            "held_records": [{"name": h.name, "load_step_N": h.load_step, "breakaway_bound_N": h.breakaway_bound,
                              "used": bool(sel.held_used)} for h in sel.held],
            "criterion": "sum over records of BIC on the effective sample size (n / correlation time)",
            "bic_eff": dict(sorted(sel.criteria.items(), key=lambda kv: kv[1]))}

"""Joint fit of the shared parameters over a campaign's free-vibration records.

Every record of a campaign is the same shoe: its mass, spring law (threshold
``F0``, stiffness ``k``, cubic term ``k3``), damping, friction and stop are
shared, and only the time of each load change is the record's own. One record
alone cannot fix the scale of the forces: ``m d'' = P − F0 − k d − …`` divided
by any factor is the same motion with every force (and the mass) scaled, so a
record's fit with a wrong ``k`` is as good as with the right one and every
force it reports carries the error. Two or more records at different loads
remove that freedom (the load differences are known forces), so a fit of the
shared parameters to all records together determines ``k`` — and ``k3`` — from
the decays themselves, where stick-slip spoils the static records' slope and
curvature (:func:`joint_fit`).

A break-away force (stiction) only decides at which reversal the plate stops;
each record bounds it to an interval (:func:`.fitting.stiction_interval`). The
joint fit holds one break-away force for all records, inside every record's
interval (:func:`_held_breakaway`), and reports the intersection of the
intervals the fitted model gives.

The fit runs in stages, each from the last: every record's own threshold and
load-change time under the shared parameters (a threshold scan first: a wrong
stopping reversal is a step no gradient climbs); the shared shape with each
record's own threshold and the mass held; the scale from the loads; then all
shared. Only records their own fits explain take part.

Units: SI (m, s, N, kg).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq, least_squares

from ..shoegear import EFFECT_PARAMETER, Shoegear, free_response
from .signal import last_moving_time
from .fitting import (STEPS_PER_PERIOD, _stderr, central_jacobian, common_interval, dense_events, se_steps,
                      stiction_interval)

__all__ = ["JointRecord", "JointFit", "joint_fit", "start_from_records"]

#: shared force-like parameters that scale with the forces (all but the restitution)
_SCALED = ("cubic_stiffness", "viscous_damping", "quadratic_damping", "coulomb_friction")


@dataclass
class JointRecord:
    """One record as the joint fit sees it.

    Attributes
    ----------
    t, d : ndarray
        Frame times [s] and plate deflections [m] (finite).
    load_after : float
        Load after the change [N].
    fit : FitResult
        The record's own fit of the effect set (its starting point).
    level : float
        The record's error level [m] (the residual's weight is ``1 / level``).
    tau : float
        The record's residual correlation time [frames] (standard errors scaled by √τ).
    """

    t: np.ndarray
    d: np.ndarray
    load_after: float
    fit: object
    level: float
    tau: float = 1.0


@dataclass
class JointFit:
    """The shared parameters fitted to every record together (:func:`joint_fit`).

    Attributes
    ----------
    effects : tuple of str
    shoe : Shoegear
        The shared shoe [SI]; its break-away force the middle of the records'
        common interval (None without stiction).
    stiffness, stiffness_stderr : float
        ``k`` [N/m].
    threshold_force, threshold_force_stderr : float
        ``F0`` [N].
    cubic_stiffness, cubic_stiffness_stderr : float
        ``k3`` [N/m³] (0 without a cubic spring).
    params, stderr : dict
        CONTRACT §3 names -> shared values [SI] and their standard errors.
    t_change : list of float
        Each record's load-change time [s].
    rms : list of float
        Each record's RMS residual [m].
    residuals : list of ndarray
        Data minus model per record [m].
    centres : ndarray
        Each record's centre, where the shared spring law balances its load [m].
    stiction_interval : tuple or None
        Break-away forces [N] that stop every record where it stops.
    start_stiffness : float
        The ``k`` [N/m] the records' own fits were made with.
    used : list of int
        The records fitted (indices into the records given; the per-record lists follow them).
    moving_only : bool
        Fitted to each record only while it moves (``rms`` and ``residuals`` then cover those
        frames alone; no break-away force).
    """

    effects: tuple
    shoe: Shoegear
    stiffness: float
    stiffness_stderr: float
    threshold_force: float
    threshold_force_stderr: float
    cubic_stiffness: float
    cubic_stiffness_stderr: float
    params: dict
    stderr: dict
    t_change: list
    rms: list
    residuals: list = field(repr=False, default_factory=list)
    centres: np.ndarray = field(default_factory=lambda: np.zeros(0))
    stiction_interval: tuple | None = None
    start_stiffness: float = float("nan")
    used: list = field(default_factory=list)
    moving_only: bool = False


def _centre(shoe: Shoegear, load: float) -> float:
    """Deflection [m] where ``shoe``'s spring law balances ``load`` [N] (its decay's centre)."""
    f = lambda c: shoe.threshold_force + shoe.stiffness * c + shoe.cubic_stiffness * c**3 - load  # noqa: E731
    try:
        return float(brentq(f, -0.1, 0.3))
    except ValueError:
        return float((load - shoe.threshold_force) / shoe.stiffness)


def _held_breakaway(records, m):
    """One break-away force [N] for every record, in the interval that stops each record where its
    own fit stops it (:func:`.fitting.stiction_interval` on that fit's trajectory, scaled to the
    shared mass ``m`` [kg]; a record whose own fit has sliding friction only bounds it too): the
    middle of the common interval, else the median of the records' own values; None if no record
    shows stiction."""
    los, his, vals = [], [], []
    for r in records:
        s = m / r.fit.shoe.equivalent_mass
        if "stiction" in r.fit.effects:
            vals.append(r.fit.shoe.breakaway_force * s)
        if "coulomb_friction" not in r.fit.effects:
            continue
        traj = dense_events(r.fit.shoe, r.load_after, r.fit.t_change, r.fit.d_start, float(r.t[-1]))
        lo, hi = stiction_interval(traj, r.fit.shoe, r.load_after, r.fit.d_start)
        los.append(lo * s)
        his.append(hi * s)
    if not vals:
        return None
    common = common_interval(los, his)
    return 0.5 * (common[0] + common[1]) if common else float(np.median(vals))


def _moving(r: JointRecord, margin: float = 0.05) -> np.ndarray:
    """Frames up to ``margin`` [s] after the record's last moving frame
    (:func:`.signal.last_moving_time` at the record's error level)."""
    return r.t <= last_moving_time(r.t, r.d, r.level) + margin


def start_from_records(records) -> tuple | None:
    """Starting ``(k [N/m], F0 [N], k3 [N/m³], m [kg])`` of the joint fit from the records' own fits.

    What one record determines well, whatever stiffness it was fitted with, is the
    motion's own scale-free content: its centre ``c_i`` (where its spring law
    balances its load) and the tangent frequency there,
    ``ω_i² = (k + 3 k3 c_i²) / m``. Across records at different loads these give
    ``k/m`` and ``k3/m`` by a straight line in ``c_i²`` (a cubic spring; the mean
    of ``ω_i²`` for a linear one), and the loads then fix the scale: the spring
    law ``P_i = F0 + m (ω² c_i + (k3/m) c_i³)`` is a straight line in ``(F0, m)``.
    None when not determined (fewer than two records, coincident centres, a
    non-positive mass or stiffness).
    """
    # only records their own fit explains (to three error levels) place a centre and a frequency
    good = [r for r in records if r.fit.rms <= 3 * r.level]
    records = good if len(good) >= 2 else list(records)
    if len(records) < 2:
        return None
    c = np.array([_centre(r.fit.shoe, r.load_after) for r in records])
    w2 = np.array([(r.fit.shoe.stiffness + 3 * r.fit.shoe.cubic_stiffness * ci**2) / r.fit.shoe.equivalent_mass
                   for r, ci in zip(records, c)])
    P = np.array([r.load_after for r in records])
    cubic = any("cubic_stiffness" in r.fit.effects for r in records)
    if cubic and np.ptp(c**2) > 0:
        A = np.column_stack([np.ones_like(c), 3 * c**2])
        (a, b), *_ = np.linalg.lstsq(A, w2, rcond=None)  # k/m, k3/m
    else:
        a, b = float(np.mean(w2)), 0.0
    x = a * c + b * c**3
    if not a > 0 or np.ptp(x) <= 0:
        return None
    A = np.column_stack([np.ones_like(x), x])
    (F0, m), *_ = np.linalg.lstsq(A, P, rcond=None)
    k0 = records[0].fit.shoe.stiffness
    if not m > 0 or not 0.3 * k0 < a * m < 3 * k0:
        return None
    return float(a * m), float(F0), float(b * m), float(m)


def _shared_start(records, m, k3, effects):
    """The shared parameter vector's start: each record's fit scaled to mass ``m`` [kg]
    (the same motion with every force scaled), then the median over the records."""
    vals = {e: [] for e in _SCALED + ("end_stop",)}
    for r in records:
        s = m / r.fit.shoe.equivalent_mass
        for e in _SCALED:
            if e in r.fit.effects and e != "cubic_stiffness":
                vals[e].append(getattr(r.fit.shoe, EFFECT_PARAMETER[e].name) * s)
        if "end_stop" in r.fit.effects:
            vals["end_stop"].append(r.fit.shoe.restitution)
    start = {"m": m, "cubic_stiffness": k3}
    for e in effects:
        if e in ("stiction", "cubic_stiffness"):
            continue
        start[e] = float(np.median(vals[e])) if vals[e] else 0.05
    return start


def joint_fit(records, effects, *, start=None, max_nfev=60, moving_only=False) -> JointFit | None:
    """Fit the shared parameters of ``effects`` to every record together.

    Parameters
    ----------
    records : sequence of JointRecord
        Two or more records of one shoe at different loads.
    effects : tuple of str
        The effect set (CONTRACT §3 vocabulary).
    start : tuple, optional
        ``(k [N/m], F0 [N], k3 [N/m³], m [kg])`` to start from (default
        :func:`start_from_records`).
    max_nfev : int
        Budget of the least-squares solver (function evaluations; each runs
        every record once, well under a millisecond a record).
    moving_only : bool
        Fit and judge each record only while it moves, up to its last moving
        frame: where the plate is held by a break-away force (stiction) the
        motion up to that stop is the same without it, and what is fitted is
        the rest of the shoe (``effects`` then has no stiction). One held
        break-away force can stop a record a reversal early or late as the
        shared parameters move, a step no gradient climbs (set 36 of draw 7:
        the large release 244 µm off, refused, and k 7.8 % off from the
        decays' centres).

    Returns
    -------
    JointFit, or None when the start is not determined, the fit fails, or the
    shared model leaves a record more than 1.5 times its own fit's RMS (and
    three error levels): the records are then not explained as one shoe.

    Notes
    -----
    Parameter vector: ``[k, m, F0, (effect parameters but the break-away
    force)…, t_c,1 … t_c,n]``; residuals ``(model − data) / level`` of every
    record, concatenated. One break-away force is held for every record
    (:func:`_held_breakaway`, at least the shared sliding friction). Standard errors from a central-difference
    Jacobian (infinite where the records do not determine a parameter), scaled by the residual's
    RMS and by √τ (the records' mean correlation time).
    """
    records = list(records)
    effects = tuple(effects)
    # a record its own fit leaves unexplained (more than three error levels) would dominate the sum
    # from a false minimum: the shared parameters come from the records the model explains
    used = [i for i, r in enumerate(records) if r.fit.rms <= 3 * r.level]
    if len(used) < 2:
        used = list(range(len(records)))
    records = [records[i] for i in used]
    start = start or start_from_records(records)
    if start is None:
        return None
    k, F0, k3, m = start
    cubic = "cubic_stiffness" in effects
    sh = _shared_start(records, m, k3 if cubic else 0.0, effects)
    free = [e for e in effects if e != "stiction"]
    n = len(records)
    held = _held_breakaway(records, m) if "stiction" in effects else None
    held = [held] * len(records)
    if moving_only and "stiction" in effects:
        raise ValueError("moving_only fits the shoe without its break-away force: drop stiction from effects")
    windows = ([_moving(r, 0.0) for r in records] if moving_only else
               [_moving(r) for r in records] if "coulomb_friction" in effects else
               [np.ones(r.t.size, bool) for r in records])

    def bounds(k, m, F0s):
        lo = [0.5 * k, 0.3 * m] + [f - 20.0 for f in F0s]
        hi = [2.0 * k, 3.0 * m] + [f + 20.0 for f in F0s]
        for e in free:
            p = EFFECT_PARAMETER[e]
            a, b = p.lower, p.upper
            if e == "cubic_stiffness":
                a, b = max(a, -30.0 * k), min(b, 400.0 * k)
            lo.append(a)
            hi.append(b)
        lo += [r.fit.t_change - 0.05 for r in records]
        hi += [r.fit.t_change + 0.05 for r in records]
        return np.array(lo, float), np.array(hi, float)

    def unpack(x, nf0):
        """(shoe per record, tc per record) from ``[k, m, F0 (1 or n), effects…, tc…]``."""
        F0s = x[2:2 + nf0] if nf0 == n else np.full(n, x[2])
        j = 2 + nf0
        kw = {EFFECT_PARAMETER[e].name: float(v) for e, v in zip(free, x[j:j + len(free)])}
        out = []
        for h, f0 in zip(held, F0s):
            fs = None if h is None else max(h, kw.get("coulomb_friction", 0.0))
            out.append(Shoegear(float(x[1]), float(x[0]), float(f0), stiction_force=fs, **kw))
        return out, x[j + len(free):]

    def resid(x, nf0=1, win=False, mass=None, fill=1.0):
        win = win or moving_only
        if mass is not None:  # stage 1: the mass held (the records alone leave the scale free)
            x = np.r_[x[0], mass, x[1:]]
        parts = []
        sh_, tcs = unpack(x, nf0)
        for r, shoe, tc, w in zip(records, sh_, tcs, windows):
            t, d = (r.t[w], r.d[w]) if win else (r.t, r.d)
            try:
                mod = free_response(shoe, r.load_after, float(tc), r.fit.d_start, t,
                                    steps_per_period=STEPS_PER_PERIOD)
            except (ValueError, RuntimeError):
                mod = np.full(t.shape, fill)
            parts.append((mod - d) / r.level)
        return np.concatenate(parts)

    def solve(x0, lo, hi, nf0=1, mass=None, **kw):
        x0 = np.clip(x0, lo + 1e-12, hi - 1e-12)
        # the solver's variable scales in physical terms: k and m to a percent, a threshold to
        # 0.01 N, a load-change time to a millisecond (|x| would make 120 N or 0.5 s steps)
        scale = np.r_[0.01 * x0[0], [] if mass is not None else [0.01 * x0[1]], np.full(nf0, 0.01),
                      np.maximum(np.abs(x0[-n - len(free):-n]), 1e-3), np.full(n, 1e-3)]
        kw = dict(kw, nf0=nf0, mass=mass)
        if any(w.sum() < w.size for w in windows) and not moving_only:
            # with dry friction a model that stops one reversal early or late costs a whole half
            # swing: fitted first while each record still moves (as the records' own fits are)
            x0 = least_squares(resid, x0, bounds=(lo, hi), x_scale=scale, diff_step=1e-5, max_nfev=max_nfev,
                               xtol=1e-10, ftol=1e-10, kwargs=dict(kw, win=True)).x
        return least_squares(resid, x0, bounds=(lo, hi), x_scale=scale, diff_step=1e-5, max_nfev=max_nfev,
                             xtol=1e-10, ftol=1e-10, kwargs=kw)

    try:
        # stage 1: each record keeps its own threshold (its centre), the mass held: the records' own
        # fits are then nearly a solution, and the shared damping, friction and spring shape are
        # reconciled (a record too short-lived to place its centre takes it from the shared friction)
        F0s = [r.load_after - m / r.fit.shoe.equivalent_mass * (r.load_after - r.fit.shoe.threshold_force)
               for r in records]
        x1 = np.array([k, m] + F0s + [sh[e] for e in free] + [r.fit.t_change for r in records], float)
        lo, hi = bounds(k, m, F0s)
        # stage 0: each record's threshold and load-change time alone, the shared values held (a record
        # whose own fit traded its centre against its friction is first re-placed under the shared one)
        for i in range(n):
            idx = np.array([2 + i, 2 + n + len(free) + i])

            def one(y, i=i, idx=idx, win=False):
                x = x1.copy()
                x[idx] = y
                r = records[i]
                w = windows[i] if win or moving_only else slice(None)
                shoe = unpack(x, n)[0][i]
                try:
                    mod = free_response(shoe, r.load_after, float(x[idx[1]]), r.fit.d_start, r.t[w],
                                        steps_per_period=STEPS_PER_PERIOD)
                except (ValueError, RuntimeError):
                    return np.full(r.t[w].shape, 1.0)
                return (mod - r.d[w]) / r.level

            y0 = x1[idx].copy()
            # the threshold scanned first (a wrong stopping reversal is a step the solver cannot climb):
            # over the friction band and a little beyond, at a hundredth of it
            band = 2.0 * max(sh.get("coulomb_friction", 0.0), held[i] or 0.0) + 0.05
            grid = y0[0] + np.linspace(-band, band, 81)
            cost = [float(np.sum(one(np.array([g, y0[1]])) ** 2)) for g in grid]
            y0[0] = grid[int(np.argmin(cost))]
            if windows[i].sum() < windows[i].size and not moving_only:
                y0 = least_squares(one, y0, bounds=(lo[idx], hi[idx]), x_scale=[0.01, 1e-3], diff_step=1e-6,
                                   max_nfev=30, kwargs={"win": True}).x
            x1[idx] = least_squares(one, y0, bounds=(lo[idx], hi[idx]), x_scale=[0.01, 1e-3], diff_step=1e-6,
                                    max_nfev=30).x
        keep = np.r_[0, np.arange(2, x1.size)]
        s1 = solve(x1[keep], lo[keep], hi[keep], nf0=n, mass=m)
        x1 = np.r_[s1.x[0], m, s1.x[1:]]
        # the scale: the loads are known forces, so P_i = F0 + σ (P_i − F0_i) fixes σ and F0
        a = np.array([r.load_after for r in records]) - x1[2:2 + n]
        P = np.array([r.load_after for r in records])
        (F0, sig), *_ = np.linalg.lstsq(np.column_stack([np.ones(n), a]), P, rcond=None)
        if not 0.3 < sig < 3.0:
            return None
        eff = x1[2 + n:2 + n + len(free)].copy()
        for i, e in enumerate(free):
            if e != "end_stop":
                eff[i] *= sig
        held = [None if h is None else h * sig for h in held]
        # stage 2: every parameter but the load-change times shared
        x2 = np.r_[x1[0] * sig, m * sig, F0, eff, x1[2 + n + len(free):]]
        lo, hi = bounds(x1[0] * sig, m * sig, [F0])
        sol = solve(x2, lo, hi, nf0=1)
    except (ValueError, RuntimeError):
        return None
    x = sol.x
    nfree = 3 + len(free)
    r_all = resid(x)
    if not np.all(np.isfinite(r_all)):
        return None
    n_res, p = r_all.size, len(x)
    s2 = float(r_all @ r_all) / max(n_res - p, 1)
    tau = float(np.mean([max(r.tau, 1.0) for r in records]))
    # the standard errors as a record's own fit's (:func:`.fitting.central_jacobian`, :func:`.fitting._stderr`):
    # a central difference at 1e-3 steps, and infinite for a direction the records do not determine (a
    # restitution no record fitted meets: 0.95 ± 1e-13 from the pseudo-inverse, set 36 of draw 9)
    steps = se_steps(x, np.full(p, 1e-3), range(nfree, p))   # (the load-change times' steps in seconds)
    se = _stderr(central_jacobian(lambda y: resid(y, fill=np.nan), x, lo, hi, steps), s2 * max(n_res - p, 1),
                 n_res, p) * math.sqrt(tau)
    fitted, _ = unpack(x, 1)
    res, rms = [], []
    for r, shoe, tc, w in zip(records, fitted, x[nfree:], windows):
        t, d = (r.t[w], r.d[w]) if moving_only else (r.t, r.d)
        e = d - free_response(shoe, r.load_after, float(tc), r.fit.d_start, t, steps_per_period=STEPS_PER_PERIOD)
        res.append(e)
        rms.append(float(math.sqrt(np.mean(e**2))))
        own = r.fit.rms
        if moving_only:  # the record's own fit over the same frames
            o = d - free_response(r.fit.shoe, r.load_after, r.fit.t_change, r.fit.d_start, t,
                                  steps_per_period=STEPS_PER_PERIOD)
            own = float(math.sqrt(np.mean(o**2)))
        if rms[-1] > max(1.5 * own, 3 * r.level):
            return None  # the shared model does not explain a record its own fit explains: not one shoe's
    interval = None
    if "stiction" in effects:
        los, his = [], []
        for r, shoe, tc in zip(records, fitted, x[nfree:]):
            if shoe.stiction_force is None:
                continue
            traj = dense_events(shoe, r.load_after, float(tc), r.fit.d_start, float(r.t[-1]))
            a, b = stiction_interval(traj, shoe, r.load_after, r.fit.d_start)
            los.append(a)
            his.append(b)
        if los:
            interval = common_interval(los, his) or (min(los), max(his))
    kw = {EFFECT_PARAMETER[e].name: float(v) for e, v in zip(free, x[3:nfree])}
    shared = Shoegear(float(x[1]), float(x[0]), float(x[2]),
                      stiction_force=None if interval is None else 0.5 * (interval[0] + interval[1]), **kw)
    params = {EFFECT_PARAMETER[e].key: float(v) for e, v in zip(free, x[3:nfree])}
    stderr = {EFFECT_PARAMETER[e].key + "_stderr": float(s) for e, s in zip(free, se[3:nfree])}
    params.update(equivalent_mass_kg=float(x[1]), plate_stiffness_N_per_m=float(x[0]), threshold_force_N=float(x[2]))
    stderr.update(equivalent_mass_kg_stderr=float(se[1]), plate_stiffness_N_per_m_stderr=float(se[0]),
                  threshold_force_N_stderr=float(se[2]))
    if interval is not None:
        params["stiction_force_N"] = shared.stiction_force
        params["stiction_force_N_interval"] = [float(interval[0]), float(interval[1])]
    i3 = free.index("cubic_stiffness") + 3 if cubic else None
    return JointFit(effects, shared, float(x[0]), float(se[0]), float(x[2]), float(se[2]),
                    float(x[i3]) if cubic else 0.0, float(se[i3]) if cubic else 0.0, params, stderr,
                    [float(v) for v in x[nfree:]], rms, res,
                    np.array([_centre(shared, r.load_after) for r in records]), interval,
                    float(records[0].fit.shoe.stiffness), used, moving_only)

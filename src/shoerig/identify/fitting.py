"""Output-error fitting of one effect set to a free-vibration record.

Each candidate is fitted by least squares on the event-driven simulation of
:mod:`shoerig.shoegear` (no smoothed sign function;
:func:`~shoerig.shoegear.free_response`, compiled), the plate stiffness held
at its static value (or the decay centres', see
:func:`shoerig.identify.records.stiffness_from_decays`). Stiction is fitted
by a discrete search over the reversal at which the plate stops (the
residual is a step function of the break-away force, which the record bounds
to an interval), or taken from the static records' stick-slip where the
decay cannot show it. Starting values, bounds and ω scans live here too.

A fit that cannot be made raises :class:`FitError` with its reason; the
selection records it (``status: "failed"``) instead of dropping it.

Units: SI (m, s, N, kg); ``_mm`` only in returned dictionaries.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import least_squares

from ..shoegear import EFFECT_PARAMETER, EFFECTS, Shoegear, decay_time, free_response, spring_force
from .signal import ljung_box
from .trf import EFFECT_CODE, available, trf_record

__all__ = ["FitResult", "FitError", "fit_candidate", "stiction_interval", "fit_trajectory"]

# effect -> (contract parameter name, SI->output scale, lower, upper): from the one registry
_PARAMS = {e: (p.key, p.scale, p.lower, p.upper) for e, p in EFFECT_PARAMETER.items()}


@dataclass
class FitResult:
    """One candidate fitted to the record.

    Attributes
    ----------
    effects : tuple of str
    shoe : Shoegear
        The fitted plate-equivalent model.
    t_change : float
        Fitted time of the load change [s].
    params : dict
        CONTRACT §3 parameter names -> values (SI, restitution [-]).
    stderr : dict
        Same names + ``_stderr`` [same units].
    rms : float
        RMS residual [m].
    bic : float
        Bayesian information criterion [-].
    n_params : int
    residual : ndarray
        Data minus model at the frames [m].
    ljung_box_p : float
        p-value of the Ljung–Box test on the residual (20 lags) [-].
    impacts : int
        Stop impacts of the fitted model over the record.
    energy_share : dict
        Share of the dissipated energy per damping mechanism [-].
    note : str
        How an effect was established when not by this fit alone.
    status : str
        ``"fitted"`` (a :class:`FailedFit` says ``"failed"``).
    """

    effects: tuple
    shoe: Shoegear
    t_change: float
    d_start: float
    params: dict
    stderr: dict
    rms: float
    bic: float
    n_params: int
    residual: np.ndarray = field(repr=False, default=None)
    ljung_box_p: float = 1.0
    impacts: int = 0
    energy_share: dict = field(default_factory=dict)
    note: str = ""
    status: str = "fitted"


#: RK4 steps per small-oscillation period in the fits' free response: the
#: integration error (~1.6e-8 of the swing at 200) stays far below the
#: effect of the finite-difference parameter steps (~1e-5 of the swing)
STEPS_PER_PERIOD = 200


class FitError(ValueError):
    """A candidate that could not be fitted; the message says why."""


@dataclass
class FailedFit:
    """A candidate whose fit failed, kept for the candidate table.

    Attributes
    ----------
    effects : tuple of str
    reason : str
        Why (the :class:`FitError` or solver message).
    """

    effects: tuple
    reason: str
    status: str = "failed"


def _free(effects, fixed=None) -> tuple:
    """The effects whose parameter is in the fit's vector: all but a break-away force ``fixed`` holds."""
    held = bool(fixed) and "stiction_force" in fixed
    return tuple(e for e in effects if not (e == "stiction" and held))


def _unpack(x, effects, base, fixed=None):
    """Parameter vector -> (Shoegear, t_change).

    ``fixed`` may hold ``stiction_force`` [N]: the break-away force is then not
    in ``x`` (see :func:`_stiction_fits`).
    """
    fixed = fixed or {}
    w, tc, dF = x[0], x[1], x[2]
    kw = dict(equivalent_mass=base["k"] / w**2, stiffness=base["k"], threshold_force=base["F0"] + dF,
              cubic_stiffness=base.get("k3", 0.0))
    i = 3
    fc = 0.0
    for e in _free(effects, fixed):
        v = x[i]
        i += 1
        if e == "stiction":
            v = fc + v  # fitted as the excess over the sliding friction
        elif e == "coulomb_friction":
            fc = v
        kw[EFFECT_PARAMETER[e].name] = v
    if "stiction" in effects and "coulomb_friction" not in effects:
        raise ValueError("stiction needs coulomb_friction")
    if "stiction" in effects and "stiction_force" in fixed:
        kw["stiction_force"] = max(float(fixed["stiction_force"]), fc)
    return Shoegear(**kw), tc


def _simulate_record(shoe, tc, d_start, load_after, t):
    """Model deflection [m] at times t: at rest until tc, then free after the change.

    :func:`shoerig.shoegear.free_response`: the event-driven simulation of
    every effect, compiled (a 5 s record in well under a millisecond, error
    ~1e-10 m). The output-error fit differentiates this by finite
    differences, so the integration error must stay far below the parameter
    steps' effect (~1e-5 of the swing): with LSODA at rtol 1e-8 or 1e-9 the fit
    of a Coulomb + cubic record stopped in a false minimum (residual 2× the noise).
    """
    return free_response(shoe, load_after, tc, d_start, t, steps_per_period=STEPS_PER_PERIOD)


def stiction_interval(traj, shoe, load_after, d_start):
    """The break-away forces [N] that stop a free decay where ``traj`` stops.

    After a sudden change to a constant load the plate sticks at the first
    velocity reversal whose net static force ``|P - F_s(d)|`` is within the
    break-away force, so the model's stick happens for every break-away
    force from ``max(|net| at the stick, Fc)`` up to (not including) the
    ``|net|`` of the reversal before it (or of the release, if it stuck at
    its first reversal). Between those, a free decay cannot tell break-away
    forces apart. Returns ``(low, high)``; when the plate is still moving at
    the end of ``traj``, or has come to rest on its stop with the net force
    onto it (the stop holds it whatever its friction), ``low`` is ``Fc`` and
    ``high`` the ``|net|`` of its last reversal (it went on there).
    """
    _, _, lo, hi = _stops(traj, shoe, load_after, d_start)[-1]
    return float(lo), float(hi)


def _stops(traj, shoe, load_after, d_start) -> list:
    """Every place a free decay ``traj`` could stop, in order: ``(time [s], kind, low, high)``
    with the break-away forces ``[low, high)`` [N] that stop the plate there.

    A ``"reversal"`` it went on from (``low`` its net force, or the sliding friction if larger);
    then the ``"stick"`` where it stopped (``low`` the net force there, or the friction), or, if
    it is still moving at the end of ``traj``, ``"moving"`` at time ∞ with ``low`` the friction,
    or, if it came to rest on the stop, ``"rest_on_stop"`` with ``low`` the friction: the stop
    holds the plate whatever its break-away force (a release to a load below the preload: the
    net force there, 14.8 N, taken for a break-away force held it at its earlier reversals and
    the fit was 349 µm off, where the set without stiction fitted to 1.1 µm).
    ``high`` is always the ``|net|`` of the reversal before (or of the release).
    """
    fc = shoe.coulomb_friction
    last = abs(load_after - float(spring_force(d_start, shoe)))
    out = []
    for i, ev in enumerate(traj.events):
        if ev[1] == "reversal":
            out.append((ev[0], "reversal", max(abs(ev[3]), fc), last))
            last = abs(ev[3])
        elif ev[1] == "stick":
            out.append((ev[0], "stick", max(abs(load_after - float(spring_force(ev[2], shoe))), fc), last))
            return out
        elif ev[1] == "rest_on_stop" and i == len(traj.events) - 1:   # (for good: nothing follows)
            out.append((ev[0], "rest_on_stop", fc, last))
            return out
    out.append((math.inf, "moving", fc, last))
    return out


def _stiction_fits(prev: FitResult, t, d, base, init, load_after, d_start, noise, n_try=3, t_still=None):
    """Stiction added to a dry-friction fit, one fit per candidate stopping reversal.

    The residual is a step function of the break-away force (it only decides
    at which reversal the plate stops), so it is not fitted by gradients: for
    the dry-friction model's own stop and each of the last ``n_try`` reversals
    before it (those the record can show: a quarter period before its end),
    the break-away force is held at the middle of the interval that stops the
    plate there and the rest is fitted; the information criterion then
    chooses among them and against no stiction at all.

    The parent's own stop is a candidate because a parent without stiction
    can stop at the right reversal only with its sliding friction raised to
    that reversal's net force, which shrinks every swing before it (set 38 of
    draw 8: a step stopping at the right reversal, 641 µm rms; held there by
    a break-away force, the friction falls back and the fit reaches 7.7 µm).
    A reversal the parent passed with its net force at its friction is
    stopped there by any break-away force above the friction (the interval's
    low end is the friction, not the net force).
    """
    shoe, tc = prev.shoe, prev.t_change
    t_end = float(t[-1])
    traj = dense_events(shoe, load_after, tc, d_start, t_end)
    quarter = 0.5 * math.pi * math.sqrt(shoe.equivalent_mass / shoe.stiffness)
    # candidate stops the record can show: (time [s], break-away interval [lo, hi) [N] that stops the plate there)
    shown = [s for s in _stops(traj, shoe, load_after, d_start) if s[0] < t_end - quarter]
    own = int(bool(shown) and shown[-1][1] in ("stick", "rest_on_stop"))
    stops = [(ts, lo, hi) for ts, _, lo, hi in shown]
    effects = _ordered(prev.effects + ("stiction",))
    out = []
    tries = stops[-(n_try + own):]
    if t_still is not None and stops:
        # the record's own stop (its last moving frame, ``t_still`` [s]) names the reversal: the
        # candidates of ``prev`` nearest to it (a parent started from another record's shoe
        # runs on for cycles after the plate here has stuck; its last reversals are not it)
        tries = sorted(stops, key=lambda s: abs(s[0] - t_still))[:n_try + own]
    for _, lo, hi in tries:
        if not hi > lo:
            continue
        start = _start_from(prev, init, w=math.sqrt(shoe.stiffness / shoe.equivalent_mass), tc=tc,
                            dF=shoe.threshold_force - base["F0"])
        try:
            out.append(fit_candidate(effects, t, d, base, start, load_after, d_start, noise,
                                     fixed={"stiction_force": 0.5 * (lo + hi)}))
        except (ValueError, RuntimeError):
            continue
    return out


def fit_candidate(effects, t, d, base, init, load_after, d_start, noise, fixed=None) -> FitResult:
    """Output-error least-squares fit of one effect set.

    Parameters
    ----------
    effects : tuple of str
    t, d : ndarray
        Frame times [s] and deflections [m] (finite).
    base : dict
        ``k`` [N/m], ``F0`` [N] (static), optional ``k3`` [N/m^3].
    init : dict
        Starting values: ``w`` [rad/s], ``tc`` [s], and per effect.
    load_after : float
        Load after the change [N].
    d_start : float
        Rest deflection before the change [m].
    noise : float
        Frame noise [m] (floor of the residual scale).
    fixed : dict, optional
        ``stiction_force`` [N]: the break-away force held, not fitted. The
        record constrains it only to an interval (between the net forces of
        the last reversal and of the stick), where the residual is flat:
        :func:`_stiction_fits` chooses the interval, and the result carries it
        as ``stiction_force_N_interval``.
    """
    effects = tuple(effects)
    fixed = fixed or {}
    free = _free(effects, fixed)
    x0, lo, hi = _bounds(free, init, base)
    failures = []

    def resid(x, tt=t, dd=d, fill=1.0):
        try:
            shoe, tc = _unpack(x, effects, base, fixed)
            return _simulate_record(shoe, tc, d_start, load_after, tt) - dd
        except (ValueError, RuntimeError) as e:
            # a trial point the model cannot run: steer the optimiser away (recorded; a
            # solution that cannot run raises FitError below). For the standard errors' steps
            # it is NaN: no slope (a fill of 1 m would read as a steep one)
            failures.append(str(e))
            return np.full(dd.shape, fill)

    scale = np.maximum(np.abs(x0), 1e-3)
    codes, held = _compiled(effects, fixed, t)

    def solve(x0, max_nfev, tt, dd):
        # least_squares(trf, exact, 2-point at diff_step 1e-5, x_scale, bounds): compiled where
        # the model is the compiled one (:mod:`.trf`, the same algorithm line for line), else SciPy's
        if codes is not None and COMPILED_FITS:
            return trf_record(x0, lo, hi, scale, codes=codes, k=base["k"], F0=base["F0"], k3=base.get("k3", 0.0),
                              fixed_fb=-1.0 if held is None else held,
                              d_start=d_start, load=load_after, t=tt, d=dd, spp=STEPS_PER_PERIOD, diff_step=1e-5,
                              max_nfev=max_nfev, xtol=1e-9, ftol=1e-9)
        return least_squares(resid, x0, bounds=(lo, hi), x_scale=scale, diff_step=1e-5, max_nfev=max_nfev,
                             xtol=1e-9, ftol=1e-9, kwargs={"tt": tt, "dd": dd}).x

    t_still = init.get("t_still")
    if ("coulomb_friction" in effects and t_still is not None and t_still < t[-1] - 0.05
            and np.count_nonzero(t <= t_still) > 3 * len(x0)):
        # with dry friction the model stops at a reversal: one reversal early or late
        # costs a whole half swing, a step the optimiser cannot climb. Fitted first
        # while the record still moves, the stop then falls at the right reversal
        win = t <= t_still
        x0 = solve(x0, 60, t[win], d[win])
    # a flat direction (a friction term a record does not show) would otherwise
    # keep the optimiser crawling: converged fits need 10–20 iterations
    xs = solve(x0, 80, t, d)
    try:
        shoe, tc = _unpack(xs, effects, base, fixed)
        r = _simulate_record(shoe, tc, d_start, load_after, t) - d
    except (ValueError, RuntimeError) as e:
        raise FitError(f"the model at the solver's end point cannot be simulated: {e}") from None
    if not np.all(np.isfinite(r)):
        raise FitError("the fitted model's trajectory is not finite")
    n = r.size
    rss = float(r @ r)
    p = len(x0) + (len(effects) - len(free))  # a held break-away force was chosen: it counts
    bic = n * math.log(max(rss / n, 1e-30)) + p * math.log(n)
    se = _stderr(central_jacobian(lambda x: resid(x, fill=np.nan), xs, lo, hi, se_steps(xs, scale, (1,))),
                 rss, n, p)
    params, stderr = {}, {}
    for i, e in enumerate(free):
        name = _PARAMS[e][0]
        v = xs[3 + i]
        if e == "stiction":
            v = shoe.breakaway_force
        params[name] = float(v)
        stderr[name + "_stderr"] = float(se[3 + i])
    impacts, share = _model_summary(shoe, tc, effects, fixed, params, stderr, t, load_after, d_start)
    return FitResult(effects, shoe, float(tc), d_start, params, stderr, math.sqrt(rss / n), bic, p, -r,
                     ljung_box(-r), impacts, share)


#: the record fits' least squares compiled (:mod:`.trf`); False: SciPy's, the reference
COMPILED_FITS = True


def _compiled(effects, fixed, t):
    """The compiled fit's terms (:mod:`.trf`): the :data:`.trf.EFFECT_CODE` of the free effects and
    the break-away force [N] the fit holds (:func:`_unpack`; None where it is free or absent), or
    ``(None, None)`` where it does not apply (no compiled kernel, an unsorted clock, stiction
    without friction, a negative held force)."""
    held = float(fixed["stiction_force"]) if fixed and "stiction" in effects and "stiction_force" in fixed else None
    if (not available() or not np.all(np.diff(t) >= 0) or (held is not None and not held >= 0.0)
            or ("stiction" in effects and "coulomb_friction" not in effects)):   # (_unpack refuses that)
        return None, None
    return [EFFECT_CODE[e] for e in _free(effects, fixed)], held


def _bounds(free, init, base):
    """Start vector and bounds: ``[ω, t_change, ΔF0]`` then one per free effect (SI)."""
    w_meas = init.get("w_measured", init["w"])
    x0 = [init["w"], init["tc"], init.get("dF", 0.0)]
    # the oscillation frequency is measured to ~0.1 %: ω stays within -20/+25 %,
    # and damping below 0.6 of critical (a record that oscillates is far below)
    lo = [0.8 * w_meas, init["tc"] - 0.05, -20.0]
    hi = [1.25 * w_meas, init["tc"] + 0.05, 20.0]
    c_max = 0.6 * 2 * math.sqrt(base["k"] * base["k"] / w_meas**2)
    for e in free:
        _, _, a, b = _PARAMS[e]
        if e == "viscous_damping":
            b = c_max
        elif e == "cubic_stiffness":
            # a spring law that stays a spring over a shoe's travel (< 0.1 m): the tangent
            # stiffness k + 3 k3 d² stays positive and below ~13 k (the registry's ±1e7 N/m³
            # would let a fit wander where one free response costs a thousand steps a period)
            a, b = max(a, -30.0 * base["k"]), min(b, 400.0 * base["k"])
        x0.append(float(np.clip(init.get(e, 0.1), a, b)))
        lo.append(a)
        hi.append(b)
    x0 = np.clip(np.array(x0, float), np.array(lo) + 1e-12, np.array(hi) - 1e-12)
    return x0, lo, hi


#: a direction of the scaled Jacobian whose singular value is under this fraction of the largest
#: is one the record does not determine
_NULL_RCOND = 1e-9


#: relative step of the Jacobian the standard errors come from (:func:`central_jacobian`)
SE_STEP = 1e-3
#: its step of a load-change time [s] (absolute: a record's clock may start anywhere)
SE_STEP_TIME = 5e-4


def se_steps(x, scale, times=()):
    """The steps of :func:`central_jacobian`: ``SE_STEP × max(|x|, scale)``, and
    :data:`SE_STEP_TIME` for the parameters at indices ``times`` (load-change times [s])."""
    h = SE_STEP * np.maximum(np.abs(np.asarray(x, float)), np.asarray(scale, float))
    h[list(times)] = SE_STEP_TIME
    return h


def central_jacobian(fun, x, lo, hi, steps):
    """Central-difference Jacobian of ``fun`` at ``x`` with steps ``steps`` (:func:`se_steps`),
    for the standard errors.

    The solver's own Jacobian (forward differences at steps of 1e-5) is no measure of what the
    data determine where the model is not smooth: with dry friction the plate stops at a
    reversal, a fitted solution sits on the edge of that stop, and a forward step across it
    reads a jump as a steep slope. Set 29 of draw 8: a release stopping within one swing gave a
    cubic term +5013 ± 4 N/m³ from the solver's Jacobian, ± 12 000 from this one, and the
    record's residual is indeed flat, 1.67–1.69 µm, for any cubic term from −3560 to +5012.
    Steps of 1e-3 of each parameter are where the slopes no longer depend on the step. A step
    that would leave the bounds, or where the model cannot run (``fun`` returns non-finite
    values there), is taken one-sided; with neither side the column is zero (an infinite
    standard error, :func:`_stderr`). ``fun`` returns the residual vector.
    """
    x = np.asarray(x, float)
    f0 = np.asarray(fun(x), float)
    J = np.zeros((f0.size, x.size))
    for j in range(x.size):
        h = float(steps[j])
        up, down = min(x[j] + h, hi[j]), max(x[j] - h, lo[j])
        xp, xm = x.copy(), x.copy()
        xp[j], xm[j] = up, down
        fp = f0 if up == x[j] else np.asarray(fun(xp), float)
        fm = f0 if down == x[j] else np.asarray(fun(xm), float)
        if not np.all(np.isfinite(fp)):
            fp, up = f0, x[j]
        if not np.all(np.isfinite(fm)):
            fm, down = f0, x[j]
        if up - down > 0:
            J[:, j] = (fp - fm) / (up - down)
    return J


def common_interval(los, his):
    """The intersection ``(max(los), min(his))`` of intervals ``[lo, hi)`` [N], or None if empty."""
    return (max(los), min(his)) if los and max(los) < min(his) else None


def _stderr(J, rss, n, p):
    """Standard errors from the Jacobian at the solution (white-residual scale).

    The columns are scaled to unit norm first (ω, a force and a cubic term differ by orders of
    magnitude); a parameter the record does not determine (a zero column, or weight on a
    direction whose singular value is under :data:`_NULL_RCOND` of the largest) gets an infinite
    standard error. A pseudo-inverse gives such a direction zero variance instead: a cubic term
    held by nothing in a small release read 528 ± 8e-7 N/m³, "significant".
    """
    try:
        s2 = rss / max(n - p, 1)
        J = np.asarray(J, float)
        norms = np.linalg.norm(J, axis=0)
        se = np.full(J.shape[1], np.inf)
        live = np.isfinite(norms) & (norms > 0)
        if not live.any():
            return se
        _, S, Vt = np.linalg.svd(J[:, live] / norms[live], full_matrices=False)
        good = S > _NULL_RCOND * S.max()
        cov = (Vt[good].T / S[good] ** 2) @ Vt[good]
        out = np.sqrt(np.abs(np.diag(cov)) * s2) / norms[live]
        out[(Vt[~good] ** 2).sum(axis=0) > 1e-6] = np.inf
        se[live] = out
        return se
    except (np.linalg.LinAlgError, ValueError):
        return np.full(p, np.nan)


def free_response_impacts(shoe, load, t0, d0, t):
    """:func:`shoerig.shoegear.free_response` at sorted times ``t`` [s], and its number of stop impacts."""
    from .. import shoegear as sg
    kern = sg._free_response_compiled or sg._free_response_kernel
    out, impacts = kern(float(shoe.equivalent_mass), float(shoe.stiffness), float(shoe.cubic_stiffness),
                        float(shoe.threshold_force), float(shoe.viscous_damping), float(shoe.quadratic_damping),
                        float(shoe.coulomb_friction), float(shoe.breakaway_force), float(shoe.restitution),
                        float(shoe.stop_deflection), float(load), float(t0), float(d0), 0.0,
                        np.ascontiguousarray(t, float), float(STEPS_PER_PERIOD), sg._REST_SPEED)
    return out, int(impacts)


@dataclass
class _DenseEvents:
    """Reversals and the stick of a free response, from the compiled model on a dense grid.

    ``events`` as :func:`shoerig.shoegear.simulate`'s: ``(t, "reversal", d, net)``,
    ``(t, "stick", d, 0.0)``, ``(t, "impact", d, 0.0)``, ``(t, "rest_on_stop", d, 0.0)``
    [s, m, N]. A fraction of the
    cost of the event-driven DOP853 run, which may chatter for seconds on a stop.
    """

    events: list


def dense_events(shoe, load, t0, d0, t_end, dt=2e-4) -> _DenseEvents:
    """:class:`_DenseEvents` of the plate released at ``t0`` [s] from ``d0`` [m] under ``load`` [N]."""
    tt = np.arange(t0, t_end + dt, dt)
    if tt.size < 4:
        return _DenseEvents([])
    dd, _ = free_response_impacts(shoe, load, t0, d0, tt)
    v = np.diff(dd)
    ev = []
    still = np.abs(v) < 1e-13
    # the first sample from which the plate never moves again
    moving = np.flatnonzero(~still)
    i_stick = int(moving[-1]) + 1 if moving.size else 0
    sign = np.sign(v)
    for i in range(1, min(i_stick, v.size)):
        if sign[i] != 0 and sign[i - 1] != 0 and sign[i] != sign[i - 1]:
            d = float(dd[i])
            # a bounce off the stop reverses the plate between two samples, within a step's travel
            # of the stop (a reversal in flight does so at rest: within a step's far smaller travel)
            if d <= shoe.stop_deflection + max(abs(float(v[i - 1])), abs(float(v[i]))) + 1e-9:
                ev.append((float(tt[i]), "impact", d, 0.0))
            else:
                ev.append((float(tt[i]), "reversal", d, float(load - spring_force(d, shoe))))
    if i_stick < v.size:
        d = float(dd[i_stick])
        # (come to rest on the stop with the net force onto it, the stop holds it whatever the
        # friction: not a stick)
        on_stop = d <= shoe.stop_deflection + 1e-9 and load - float(spring_force(d, shoe)) <= 0.0
        ev.append((float(tt[i_stick]), "rest_on_stop" if on_stop else "stick", d, 0.0))
    return _DenseEvents(ev)


def _model_summary(shoe, tc, effects, fixed, params, stderr, t, load_after, d_start):
    """What the fitted model does over the record: stop impacts, and the share of the
    dissipated energy that each damping mechanism takes [-]; a held break-away force's
    interval [N] is added to ``params``/``stderr``."""
    if "stiction" in effects and "stiction_force" in fixed:
        traj = dense_events(shoe, load_after, tc, d_start, float(t[-1]))
        lo, hi = stiction_interval(traj, shoe, load_after, d_start)
        params["stiction_force_N"] = shoe.breakaway_force
        params["stiction_force_N_interval"] = [lo, hi]
        # the record says only "between lo and hi": a uniform distribution's deviation
        stderr["stiction_force_N_stderr"] = (hi - lo) / math.sqrt(12)
    if "end_stop" in effects:
        params["stop_deflection_mm"] = shoe.stop_deflection * 1e3
    # the compiled free response on a dense grid (0.5 ms): velocity by differences
    tt = np.arange(tc, float(t[-1]), 5e-4)
    if tt.size < 3:
        return 0, {e: 0.0 for e in effects if e in ("viscous_damping", "coulomb_friction", "quadratic_damping")}
    dd, impacts = free_response_impacts(shoe, load_after, tc, d_start, tt)
    vv = np.abs(np.gradient(dd, tt))
    power = {"viscous_damping": shoe.viscous_damping * vv**2, "coulomb_friction": shoe.coulomb_friction * vv,
             "quadratic_damping": shoe.quadratic_damping * vv**3}
    work = {e: float(np.trapezoid(pw, tt)) for e, pw in power.items() if e in effects}
    total = sum(work.values())
    share = {e: (w / total if total > 0 else 0.0) for e, w in work.items()}
    return impacts, share


def _ordered(effects):
    return tuple(e for e in EFFECTS if e in effects)


def _starts(effects, init, dec, k):
    """Starting points: the decrement estimates, and for viscous + dry friction
    the two ends of their trade-off (all dry, mostly viscous)."""
    yield init
    if "viscous_damping" in effects and "coulomb_friction" in effects:
        w = init["w"]
        m = k / w**2
        # the whole decrement as dry friction, or as viscous damping
        yield dict(init, viscous_damping=0.02 * 2 * math.sqrt(k * m),
                   coulomb_friction=max(dec.get("coulomb_N", 0.2), 0.05) * 1.5)
        yield dict(init, viscous_damping=min(max(init["viscous_damping"], 0.05) * 3 + 0.5,
                                             0.3 * 2 * math.sqrt(k * m)),
                   coulomb_friction=0.3 * max(dec.get("coulomb_N", 0.2), 0.05))


def _refit_job(args):
    return _refit(*args)


def _w_scan(eff, start, t, d, base, load_after, d_start, grid, n_best=2):
    """The ``n_best`` deepest local minima of the residual over ω [rad/s] on ``grid``.

    The other parameters are held at ``start``. With a cubic spring the fit's
    basin in ω is narrow (±2 % on the drawn rigs) and the frequency the record
    shows is not the small-oscillation one; each point costs one simulation
    (well under a millisecond), a fit started in the wrong basin ~100.
    """
    cost = np.full(len(grid), np.inf)
    for n, w in enumerate(grid):
        x = [w, start["tc"], start.get("dF", 0.0)] + [float(start.get(e, 0.1)) for e in eff]
        try:
            shoe, tc = _unpack(np.array(x), eff, base)
            r = _simulate_record(shoe, tc, d_start, load_after, t) - d
        except (ValueError, RuntimeError):
            continue
        cost[n] = float(r @ r)
    c = np.r_[np.inf, cost, np.inf]
    minima = [n for n in range(len(grid)) if c[n + 1] <= c[n] and c[n + 1] <= c[n + 2] and np.isfinite(c[n + 1])]
    minima.sort(key=lambda n: cost[n])
    return [float(grid[n]) for n in minima[:n_best]]


def _stop_starts(eff, start, t, d, base, load_after, d_start, n_best=2, fixed=None):
    """Starting values for a set with the cable stop: the ``n_best`` deepest minima of the residual
    over a grid of ω (0.8–1.2 of the start's) and restitution (0.05–0.95), the other parameters
    held at ``start``.

    With dry friction the plate stops at a reversal that the restitution decides, and a bounce
    too weak or too strong moves every later swing by a half period: a step the optimiser cannot
    climb (issue #12, set 16 of draw 3, two impacts, e = 0.64: started at 0.5 the fit ends 1.85 mm
    rms off, at 0.64 or 0.8 15 µm). The bounces also shorten the period the record shows, so
    ω is scanned with it. 21 × 10 simulations (each well under a millisecond) against the
    fits (~100 simulations each) it saves. Starts are returned best first; ``start`` itself is not
    among them. ``fixed``: a held break-away force, as :func:`fit_candidate`'s."""
    if "end_stop" not in eff:
        return []
    ws = np.linspace(0.8, 1.2, 21) * start["w"]
    es = np.linspace(0.05, 0.95, 10)
    cost = np.full((ws.size, es.size), np.inf)
    for i, w in enumerate(ws):
        for j, e in enumerate(es):
            x = [w, start["tc"], start.get("dF", 0.0)] + [float(e if x == "end_stop" else start.get(x, 0.1))
                                                        for x in _free(eff, fixed)]
            try:
                shoe, tc = _unpack(np.array(x), eff, base, fixed)
                r = _simulate_record(shoe, tc, d_start, load_after, t) - d
            except (ValueError, RuntimeError):
                continue
            cost[i, j] = float(r @ r)
    pad = np.pad(cost, 1, constant_values=np.inf)
    core = pad[1:-1, 1:-1]
    minima = np.isfinite(core)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            if di or dj:
                minima &= core <= pad[1 + di:pad.shape[0] - 1 + di, 1 + dj:pad.shape[1] - 1 + dj]
    idx = sorted(zip(*np.nonzero(minima)), key=lambda ij: cost[ij])
    return [dict(start, w=float(ws[i]), end_stop=float(es[j])) for i, j in idx[:n_best]]


def _cubic_starts(eff3, start, t, d, base, load_after, d_start, kt, par, n_best=2):
    """Starting values for a cubic-spring fit: ω scanned from 0.85 of the parent's
    linear or the tangent frequency at rest (the lower) to 1.15 of the higher, the
    cubic term at its starting value."""
    w_lin = math.sqrt(par.shoe.stiffness / par.shoe.equivalent_mass)
    w_tan = w_lin * math.sqrt(base["k"] / kt) if kt > 0 else w_lin
    lo, hi = sorted((w_lin, w_tan))
    ws = _w_scan(eff3, start, t, d, base, load_after, d_start, np.linspace(0.85 * lo, 1.15 * hi, 61), n_best)
    return [dict(start, w=w) for w in ws] or [start]


def _fit_job(args):
    try:
        return fit_candidate(*args)
    except (ValueError, RuntimeError):
        return None


#: effects that dissipate energy: a decaying record needs at least one
_DAMPING_LAWS = ("viscous_damping", "coulomb_friction", "quadratic_damping")


def _map(func, jobs, workers):
    """Map over independent fits, on ``workers`` local processes when more than one."""
    if workers <= 1 or len(jobs) <= 1:
        return [func(j) for j in jobs]
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=mp.get_context("fork")) as ex:
        return list(ex.map(func, jobs))


def _start_from(prev: FitResult, init, **overrides):
    """Starting values: ``init`` with a previous fit's effect parameters (stiction as Fs − Fc)."""
    start = dict(init, **overrides)
    for e in prev.effects:
        v = prev.params[_PARAMS[e][0]]
        start[e] = v - prev.params.get("coulomb_friction_N", 0.0) if e == "stiction" else v
    return start


def _refit(prev: FitResult, effects, t, d, base, init, load_after, d_start, noise):
    """Fit ``effects`` starting from a previous fit's solution."""
    start = _start_from(prev, init, w=math.sqrt(prev.shoe.stiffness / prev.shoe.equivalent_mass),
                        tc=prev.t_change, dF=prev.shoe.threshold_force - base["F0"])
    fixed = None
    if "stiction" in effects and "stiction_force_N_interval" in prev.params:
        fixed = {"stiction_force": prev.params["stiction_force_N"]}
    try:
        return fit_candidate(effects, t, d, base, start, load_after, d_start, noise, fixed)
    except (ValueError, RuntimeError):
        return None


def _dense_decay(shoe, tc, d_start, load_after, t_end):
    """Decay time [s] and final rest [m] of a model, on a dense trajectory."""
    horizon = max(t_end, tc + 30.0)
    # the compiled free response at 400 steps a period (~1e-9 of the swing): the
    # event-driven DOP853 run can chatter for seconds on a stop
    tt = np.arange(tc, horizon, 1e-3)
    dd = free_response(shoe, load_after, tc, d_start, tt)
    d_final = float(dd[-1])
    return decay_time(tt, dd, tc, d_final), d_final


def _stiction_from_static(fit: FitResult, rest_force, load_after, t_end, scatter: bool):
    """Stiction named from the static records' stick-slip, bounded by the decay.

    Called when the static records scatter inside the friction band far
    beyond their noise (``scatter``; stick-slip: with sliding friction alone
    a slowly approached plate rests at the band's edge), or rest beyond the
    sliding friction's band. The plate rested there with
    net forces up to ``rest_force`` [N] (a lower bound, less two standard
    errors of the line it is measured from): the break-away force is at least
    that and at least the sliding friction. The free decay (fitted by ``fit``,
    a dry-friction model) stopped at a reversal, so it is below the net force
    of the reversal before. If the bounds agree, the model with stiction is
    ``fit`` with the break-away force at the middle of the interval (the
    decay, hence the residual, is the same). Else None.
    """
    fc = fit.params["coulomb_friction_N"]
    traj = dense_events(fit.shoe, load_after, fit.t_change, fit.d_start, t_end)
    lo_dyn, hi = stiction_interval(traj, fit.shoe, load_after, fit.d_start)
    lo = max(rest_force, lo_dyn)
    if not hi > lo:
        return None
    fs = 0.5 * (lo + hi)
    params = dict(fit.params, stiction_force_N=fs, stiction_force_N_interval=[lo, hi])
    stderr = dict(fit.stderr, stiction_force_N_stderr=(hi - lo) / math.sqrt(12))
    note = ("The free decay alone cannot show this break-away force (the plate stops at the same reversal "
            "without it); the static records do"
            + (": they scatter inside the friction band far beyond their noise, where with sliding friction "
               "alone a slowly loaded plate rests at the band's edge (stick-slip). " if scatter else ". ")
            + (f"The plate rested there with net forces of at least {rest_force:.3f} N, beyond the {fc:.3f} N of "
               "sliding friction; " if rest_force > fc else "")
            + f"the decay bounds the break-away force below {hi:.3f} N.")
    return replace(fit, effects=_ordered(fit.effects + ("stiction",)), params=params, stderr=stderr,
                   shoe=replace(fit.shoe, stiction_force=fs), note=note)


def fit_trajectory(fit: dict, static: dict, load_after: float, t):
    """A fitted model's deflection [m] at times t [s], from its ``identification.json`` entry.

    ``fit`` is a ``baseline`` or ``selected`` entry (parameters, load-change
    time, start deflection), ``static`` the ``static`` section (stiffness,
    cubic term). Before the load change the plate rests at the start deflection.
    """
    base = Shoegear(equivalent_mass=1.0, stiffness=float(static["plate_stiffness_N_per_m"]),
                    threshold_force=float(static["threshold_force_N"]),
                    cubic_stiffness=float(static.get("cubic_stiffness_N_per_m3", 0.0)))
    shoe = Shoegear.from_dict(fit["parameters"], base=base)
    return _simulate_record(shoe, float(fit["load_change_time_s"]), float(fit["start_deflection_mm"]) * 1e-3,
                            float(load_after), np.asarray(t, float))

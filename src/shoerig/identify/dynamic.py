"""Dynamic identification: what the linear-viscous model gets wrong, and the model the data ask for.

From a free-vibration record (deflection against time after a sudden load
change) this module

1. locates the load change and measures the oscillation frequency from the
   first three complete cycles (interpolated mid-level crossings, as the
   paper's §5 does);
2. runs a decrement analysis (Feeny & Liang): the half-cycle amplitude drop
   ``ΔH`` against the amplitude ``H`` is ``ΔH = a0 + a1 H + a2 H²`` — a
   constant drop is dry (Coulomb) friction (``a0 = 2 Fc/k``), a proportional
   one viscous damping, a quadratic one quadratic damping; these are the
   starting values;
3. fits each candidate effect set by output-error least squares on the
   event-driven simulation of :mod:`shoerig.shoegear` (no smoothed sign
   function; :func:`~shoerig.shoegear.free_response`, compiled), the plate
   stiffness held at its static value (or at the decay centres' one, see
   :func:`stiffness_from_decays`, when the static records stick-slip); stiction by a discrete search over
   the reversal at which the plate stops (the residual is a step function of
   the break-away force, which the record bounds to an interval), and from
   the static records' stick-slip where the decay cannot show it;
4. selects by the Bayesian information criterion, drops effects whose
   parameters are not significant, and checks the residual's whiteness
   (Ljung–Box): structure left that no candidate removes is reported as
   ``unexplained``.

The baseline is the published shoegear model: linear with viscous damping
only, fitted to the same record.

References: B. Feeny and J. W. Liang, "A decrement method for the
simultaneous estimation of Coulomb and viscous friction", J. Sound Vib.
197(4), 1996, doi:10.1006/jsvi.1996.0548.

Units: SI (m, s, N, kg); ``_mm`` only in returned dictionaries.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import stats
from scipy.optimize import least_squares

from ..shoegear import (EFFECT_PARAMETER, LoadProtocol, Shoegear, decay_time, free_response, natural_frequency,
                        simulate, spring_force)

__all__ = ["FitResult", "DynamicResult", "locate_change", "oscillation_frequency", "extrema",
           "decrement_analysis", "fit_candidate", "identify_dynamic", "stiffness_from_decays", "DecayStiffness",
           "CANDIDATES"]

#: ΔBIC by which a richer model must win to be preferred
BIC_MARGIN = 10.0
#: a damping mechanism that dissipates less than this share of the record's
#: energy is not reported as present, however small its standard error
MIN_ENERGY_SHARE = 0.01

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


# --------------------------------------------------------------- signal bits
def noise_level(d):
    """Frame-to-frame noise [m] from second differences (robust: MAD)."""
    dd = np.diff(np.asarray(d, float), 2)
    return float(1.4826 * np.median(np.abs(dd - np.median(dd))) / math.sqrt(6))


def locate_change(t, d, noise):
    """First estimate of the load-change time [s] and the rest deflection before it [m].

    The plate is at rest before the change: the change is where the record
    first leaves the initial level by more than ``max(10 noise, 0.05 mm)``,
    stepped back to where the departure extrapolates to zero (the motion
    starts quadratically: ``Δd ∝ (t - tc)²``).
    """
    n0 = max(5, min(20, len(d) // 20))
    d0 = float(np.median(d[:n0]))
    thr = max(10 * noise, 5e-5)
    out = np.nonzero(np.abs(d - d0) > thr)[0]
    if out.size == 0:
        raise ValueError("the record never leaves its initial position: no load change found")
    i = int(out[0])
    j = min(i + 3, len(d) - 1)
    # fit Δd = a (t - tc)^2 through two samples past the departure
    y1, y2 = abs(d[i] - d0), abs(d[j] - d0)
    if y2 > y1 > 0 and j > i:
        r = math.sqrt(y1 / y2)
        tc = (t[i] - r * t[j]) / (1 - r)
        tc = float(np.clip(tc, t[max(i - 5, 0)], t[i]))
    else:
        tc = float(t[max(i - 1, 0)])
    pre = t < tc - 0.02
    if pre.sum() >= 3:
        d0 = float(np.median(d[pre]))
    return tc, d0


def extrema(t, d, t_from):
    """Times [s] and values [m] of successive extrema after ``t_from`` (parabolic refinement)."""
    sel = np.nonzero(t >= t_from)[0]
    tt, dd = t[sel], d[sel]
    out_t, out_d = [], []
    noise = noise_level(d)
    for k in range(1, len(dd) - 1):
        a, b, c = dd[k - 1], dd[k], dd[k + 1]
        if (b > a and b >= c) or (b < a and b <= c):
            den = a - 2 * b + c
            off = 0.5 * (a - c) / den if den != 0 else 0.0
            off = float(np.clip(off, -1, 1))
            h = (tt[k + 1] - tt[k - 1]) / 2
            out_t.append(tt[k] + off * h)
            out_d.append(b - 0.25 * (a - c) * off)
    # keep only alternating extrema that differ by more than the noise
    et, ed = [], []
    for x, y in zip(out_t, out_d):
        if ed and abs(y - ed[-1]) < 6 * noise + 2e-6:
            continue
        if len(ed) >= 2 and (ed[-1] - ed[-2]) * (y - ed[-1]) > 0:  # same direction: replace
            et[-1], ed[-1] = x, y
            continue
        et.append(x)
        ed.append(y)
    return np.array(et), np.array(ed)


def oscillation_frequency(t, d, t_change):
    """Frequency [Hz] from the first three complete cycles, and the periods [s].

    Crossings of the mid-level between successive extrema, linearly
    interpolated between frames (paper §5: 0.474, 0.470, 0.472 s).
    """
    et, ed = extrema(t, d, t_change)
    cross = []
    for k in range(len(et) - 1):
        level = 0.5 * (ed[k] + ed[k + 1])
        sel = np.nonzero((t > et[k]) & (t <= et[k + 1]))[0]
        if sel.size < 1:
            continue
        i0 = max(sel[0] - 1, 0)
        seg_t, seg_d = t[i0:sel[-1] + 1], d[i0:sel[-1] + 1] - level
        s = np.nonzero(np.sign(seg_d[:-1]) != np.sign(seg_d[1:]))[0]
        if s.size:
            j = s[0]
            f = seg_d[j] / (seg_d[j] - seg_d[j + 1])
            cross.append(seg_t[j] + f * (seg_t[j + 1] - seg_t[j]))
    cross = np.array(cross)
    if cross.size < 7:
        periods = np.diff(cross[::2]) if cross.size >= 3 else np.array([])
    else:
        periods = cross[2:7:2] - cross[0:5:2]
    if periods.size == 0:
        return float("nan"), []
    return float(1.0 / periods.mean()), [float(p) for p in periods]


def decrement_analysis(t, d, t_change, stiffness, mass):
    """Feeny–Liang decrement: half-cycle amplitude drop against amplitude.

    Returns
    -------
    dict
        ``a0, a1, a2`` of ``ΔH = a0 + a1 H + a2 H²`` [m, -, 1/m], the
        implied ``coulomb_N = a0 k / 2``, ``zeta`` from ``a1``, ``quadratic``
        from ``a2``, and the R² of purely linear (constant-drop) and purely
        geometric (proportional) decay.
    """
    et, ed = extrema(t, d, t_change)
    H = 0.5 * np.abs(np.diff(ed))
    out = {"n_half_cycles": int(H.size)}
    if H.size < 4:
        return out
    dH = H[:-1] - H[1:]
    Hm = 0.5 * (H[:-1] + H[1:])
    keep = Hm > 1e-4
    dH, Hm = dH[keep], Hm[keep]
    if dH.size < 3:
        return out
    A = np.column_stack([np.ones_like(Hm), Hm, Hm**2])
    coef, *_ = np.linalg.lstsq(A, dH, rcond=None)
    out.update(a0=float(coef[0]), a1=float(coef[1]), a2=float(coef[2]))
    res = dH - A @ coef
    if dH.size > 3:
        cov = float(res @ res) / (dH.size - 3) * np.linalg.pinv(A.T @ A)
        se = np.sqrt(np.abs(np.diag(cov)))
        out["t_values"] = [float(c / s_) if s_ > 0 else float("inf") for c, s_ in zip(coef, se)]
    # does the half period change with amplitude (a non-linear spring)?
    half = np.diff(et)
    if half.size >= 4:
        Hh = H[: half.size]
        B = np.column_stack([np.ones_like(Hh), Hh**2])
        cf, *_ = np.linalg.lstsq(B, half, rcond=None)
        rr = half - B @ cf
        se_b = math.sqrt(max(float(rr @ rr), 1e-30) / max(half.size - 2, 1) * np.linalg.pinv(B.T @ B)[1, 1])
        out["half_period_amplitude_t"] = float(cf[1] / se_b) if se_b > 0 else 0.0
        out["half_period_change"] = float(cf[1] * Hh.max() ** 2 / cf[0])
    out["coulomb_N"] = max(0.0, float(coef[0])) * stiffness / 2
    r = float(np.clip(1 - coef[1], 1e-6, 1))
    lam = -math.log(r)  # per half cycle: π ζ / sqrt(1-ζ²)
    out["zeta"] = lam / math.sqrt(math.pi**2 + lam**2)
    out["quadratic"] = max(0.0, 0.75 * float(coef[2]) * mass)
    # which of the two pure laws describes the decay better
    n = np.arange(H.size)
    lin = np.polyfit(n, H, 1)
    geo = np.polyfit(n, np.log(H), 1)
    ss = np.sum((H - H.mean()) ** 2)
    out["r2_linear_decay"] = float(1 - np.sum((H - np.polyval(lin, n)) ** 2) / ss)
    out["r2_geometric_decay"] = float(1 - np.sum((H - np.exp(np.polyval(geo, n))) ** 2) / ss)
    out["drop_per_cycle_mm"] = float(-2 * lin[0] * 1e3)
    out["ratio_per_cycle"] = float(math.exp(2 * geo[0]))
    return out


# ------------------------------------------------------------------ fitting
def _ljung_box(r, lags=20):
    r = np.asarray(r, float) - np.mean(r)
    n = r.size
    if n < 3 * lags:
        return 1.0
    den = float(r @ r)
    if den == 0:
        return 1.0
    ac = np.array([float(r[:-k] @ r[k:]) / den for k in range(1, lags + 1)])
    q = n * (n + 2) * np.sum(ac**2 / (n - np.arange(1, lags + 1)))
    return float(stats.chi2.sf(q, lags))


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
    for e in effects:
        if e == "stiction" and "stiction_force" in fixed:
            continue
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
    return free_response(shoe, load_after, tc, d_start, t)


def stiction_interval(traj, shoe, load_after, d_start):
    """The break-away forces [N] that stop a free decay where ``traj`` stops.

    After a sudden change to a constant load the plate sticks at the first
    velocity reversal whose net static force ``|P - F_s(d)|`` is within the
    break-away force, so the model's stick happens for every break-away
    force from ``max(|net| at the stick, Fc)`` up to (not including) the
    ``|net|`` of the reversal before it (or of the release, if it stuck at
    its first reversal). Between those, a free decay cannot tell break-away
    forces apart. Returns ``(low, high)``; when the plate is still moving at
    the end of ``traj``, ``low`` is ``Fc`` and ``high`` the ``|net|`` of its
    last reversal (it went on there).
    """
    net0 = abs(load_after - float(spring_force(d_start, shoe)))
    last = net0
    for ev in traj.events:
        if ev[1] == "reversal":
            last = abs(ev[3])
        elif ev[1] == "stick":
            net = abs(load_after - float(spring_force(ev[2], shoe)))
            return float(max(net, shoe.coulomb_friction)), float(last)
    return float(shoe.coulomb_friction), float(last)


def _stiction_fits(prev: FitResult, t, d, base, init, load_after, d_start, noise, n_try=3):
    """Stiction added to a dry-friction fit, one fit per candidate stopping reversal.

    The residual is a step function of the break-away force (it only decides
    at which reversal the plate stops), so it is not fitted by gradients: for
    each of the last ``n_try`` reversals before the dry-friction model's own
    stop (those the record can show: a quarter period before its end), the
    break-away force is held at the middle of the interval that stops the
    plate there and the rest is fitted; the information criterion then
    chooses among them and against no stiction at all.
    """
    shoe, tc = prev.shoe, prev.t_change
    t_end = float(t[-1])
    traj = simulate(shoe, LoadProtocol.constant(load_after), t_end, d0=d_start, t0=tc, rtol=1e-7, atol=1e-11)
    quarter = 0.5 * math.pi * math.sqrt(shoe.equivalent_mass / shoe.stiffness)
    nets = [abs(load_after - float(spring_force(d_start, shoe)))]
    times = []
    for ev in traj.events:
        if ev[1] == "stick":
            break
        if ev[1] == "reversal" and ev[0] < t_end - quarter:
            nets.append(abs(ev[3]))
            times.append(ev[0])
    effects = _ordered(prev.effects + ("stiction",))
    out = []
    for i in range(len(times), max(len(times) - n_try, 0), -1):
        lo, hi = nets[i], nets[i - 1]
        if not hi > lo > shoe.coulomb_friction:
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
    free = tuple(e for e in effects if not (e == "stiction" and "stiction_force" in fixed))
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
        x0.append(float(np.clip(init.get(e, 0.1), a, b)))
        lo.append(a)
        hi.append(b)
    x0 = np.clip(np.array(x0, float), np.array(lo) + 1e-12, np.array(hi) - 1e-12)

    def resid(x, tt=t, dd=d):
        try:
            shoe, tc = _unpack(x, effects, base, fixed)
            return _simulate_record(shoe, tc, d_start, load_after, tt) - dd
        except (ValueError, RuntimeError):
            return np.full(dd.shape, 1.0)

    scale = np.maximum(np.abs(x0), 1e-3)
    t_still = init.get("t_still")
    if ("coulomb_friction" in effects and t_still is not None and t_still < t[-1] - 0.05
            and np.count_nonzero(t <= t_still) > 3 * len(x0)):
        # with dry friction the model stops at a reversal: one reversal early or late
        # costs a whole half swing, a step the optimiser cannot climb. Fitted first
        # while the record still moves, the stop then falls at the right reversal
        win = t <= t_still
        x0 = least_squares(resid, x0, bounds=(lo, hi), x_scale=scale, diff_step=1e-5, max_nfev=60, xtol=1e-9,
                           ftol=1e-9, kwargs={"tt": t[win], "dd": d[win]}).x
    # a flat direction (a friction term a record does not show) would otherwise
    # keep the optimiser crawling: converged fits need 10–20 iterations
    sol = least_squares(resid, x0, bounds=(lo, hi), x_scale=scale, diff_step=1e-5, max_nfev=80,
                        xtol=1e-9, ftol=1e-9)
    r = sol.fun
    n = r.size
    rss = float(r @ r)
    p = len(x0) + (len(effects) - len(free))  # a held break-away force was chosen: it counts
    bic = n * math.log(max(rss / n, 1e-30)) + p * math.log(n)
    shoe, tc = _unpack(sol.x, effects, base, fixed)
    # standard errors from the Jacobian at the solution
    try:
        J = sol.jac
        s2 = rss / max(n - p, 1)
        cov = s2 * np.linalg.pinv(J.T @ J)
        se = np.sqrt(np.abs(np.diag(cov)))
    except (np.linalg.LinAlgError, ValueError):
        se = np.full(p, np.nan)
    params, stderr = {}, {}
    for i, e in enumerate(free):
        name = _PARAMS[e][0]
        v = sol.x[3 + i]
        if e == "stiction":
            v = shoe.breakaway_force
        params[name] = float(v)
        stderr[name + "_stderr"] = float(se[3 + i])
    # what the fitted model does over the record: stop impacts, and the share of
    # the dissipated energy that each damping mechanism takes
    traj = simulate(shoe, LoadProtocol.constant(load_after), float(t[-1]), d0=d_start, t0=tc, rtol=1e-7,
                    atol=1e-11)
    if "stiction" in effects and "stiction_force" in fixed:
        lo, hi = stiction_interval(traj, shoe, load_after, d_start)
        params["stiction_force_N"] = shoe.breakaway_force
        params["stiction_force_N_interval"] = [lo, hi]
        # the record says only "between lo and hi": a uniform distribution's deviation
        stderr["stiction_force_N_stderr"] = (hi - lo) / math.sqrt(12)
    impacts = sum(1 for ev in traj.events if ev[1] == "impact")
    if "end_stop" in effects:
        params["stop_deflection_mm"] = shoe.stop_deflection * 1e3
    tt = np.linspace(tc, float(t[-1]), 20001)
    vv = np.abs(traj(tt)[1])
    power = {"viscous_damping": shoe.viscous_damping * vv**2, "coulomb_friction": shoe.coulomb_friction * vv,
             "quadratic_damping": shoe.quadratic_damping * vv**3}
    work = {e: float(np.trapezoid(pw, tt)) for e, pw in power.items() if e in effects}
    total = sum(work.values())
    share = {e: (w / total if total > 0 else 0.0) for e, w in work.items()}
    return FitResult(effects, shoe, float(tc), d_start, params, stderr, math.sqrt(rss / n), bic, p, -r,
                     _ljung_box(-r), impacts, share)


#: candidate damping laws; each is fitted when the record can show it, and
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


def _ordered(effects):
    from ..shoegear import EFFECTS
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
    traj = simulate(shoe, LoadProtocol.constant(load_after), horizon, d0=d_start, t0=tc, rtol=1e-8,
                    atol=1e-12)
    tt = np.arange(tc, horizon, 1e-3)
    dd = traj(tt)[0]
    d_final = traj.final_state[0]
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
    traj = simulate(fit.shoe, LoadProtocol.constant(load_after), t_end, d0=fit.d_start, t0=fit.t_change,
                    rtol=1e-7, atol=1e-11)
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
        (:attr:`StaticResult.stick_slip`). A free decay often stops at the same
        reversal with or without stiction, so that it cannot show a weak
        break-away force; the static records can: when they scatter, or rest
        with net forces beyond the decay's sliding friction (by more than
        ``STICK_SLIP_MIN``, 1 % and three standard errors), stiction is named,
        bounded below by them and above by the decay.
    candidates : sequence of tuple
        Effect sets to try.
    workers : int, optional
        Local processes for independent fits (default: up to 2 of the CPUs).
    """
    if workers is None:
        import os
        workers = min(2, os.cpu_count() or 1)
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
    # where the static records show curvature, the damping laws are compared
    # with the static cubic spring held (a law fitted with the wrong spring
    # takes up its amplitude-dependent frequency with spurious effects); the
    # cubic term is then freed in stage 2, and only those fits are candidates
    static_cubic = cubic_stiffness != 0.0
    base1 = dict(base, k3=cubic_stiffness) if static_cubic else base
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
    sets = list(dict.fromkeys(sets))

    def fit_best(eff, base=base, init=init):
        best_fit = None
        for start in _starts(eff, init, dec, stiffness):
            try:
                f = fit_candidate(eff, t, d, base, start, load_after, d_start, noise)
            except (ValueError, RuntimeError):
                continue
            if best_fit is None or f.bic < best_fit.bic:
                best_fit = f
        return best_fit

    # stage 1: the damping laws; stiction on top of its dry-friction parent,
    # by the discrete search
    def stage1(bx, stiction=True, init=init):
        out = [f for f in (fit_best(e, bx, init) for e in sets if "cubic_stiffness" not in e and "stiction" not in e)
               if f is not None]
        for eff in sets if stiction else ():
            if "stiction" in eff and "cubic_stiffness" not in eff:
                parent = next((f for f in out if f.effects == tuple(x for x in eff if x != "stiction")), None)
                # a parent that already fits to the noise leaves stiction nothing to explain
                if parent is not None and parent.rms > 1.5 * noise:
                    tries = _stiction_fits(parent, t, d, bx, init, load_after, d_start, noise)
                    if tries:
                        best_try = min(tries, key=lambda f: f.bic)
                        out.append(best_try)
                        # the try may have left the parent's local minimum (the stop moved,
                        # the rest followed): the parent's effects again, from there
                        if best_try.rms < parent.rms:
                            again = _refit(best_try, parent.effects, t, d, bx, init, load_after, d_start, noise)
                            if again is not None and again.bic < parent.bic:
                                out[out.index(parent)] = again
        return out

    fits = stage1(base)
    # the laws with the static cubic spring held: parents of stage 2 only (their
    # spring is not what their effects say, so they are not candidates)
    held = []
    # the measured frequency is the tangent stiffness's near the swing's centre, k + 3 k3 d²
    d_end = float(np.median(d[t >= t[-1] - 0.5]))
    kt = stiffness + 3 * cubic_stiffness * d_end**2
    if static_cubic:
        w_h = w0 * math.sqrt(stiffness / kt) if kt > 0 else w0
        lo_w, hi_w = sorted((w0, w_h))
        ws = _w_scan(("coulomb_friction",), init, t, d, base1, load_after, d_start,
                     np.linspace(0.9 * lo_w, 1.1 * hi_w, 61), n_best=1)
        init_h = dict(init, w=ws[0] if ws else w_h)
        held = sorted(stage1(base1, stiction=False, init=init_h), key=lambda f: f.bic)
    # stage 2: a cubic spring added to the two best laws (in parallel), each
    # started from its law's solution and an ω scan; then each
    # of the best one's effects is tried without (a dry-friction term or a stop
    # can mimic an amplitude-dependent frequency, so the best law without the
    # cubic term may hold one effect too many)
    if may_cubic:
        fits.sort(key=lambda f: f.bic)
        if static_cubic:
            # free the held cubic term, from each of the two best held-cubic laws
            jobs = [(par, _ordered(par.effects + ("cubic_stiffness",)), t, d, base, init, load_after, d_start,
                     noise) for par in held[:2]]
            cubic_fits = [g for g in _map(_refit_job, jobs, workers) if g is not None]
        else:
            parents = [f for f in fits if "stiction" not in f.effects][:2]
            jobs = []
            for par in parents:
                eff3 = _ordered(par.effects + ("cubic_stiffness",))
                start = _start_from(par, init, tc=par.t_change, dF=par.shoe.threshold_force - base["F0"])
                for st in _cubic_starts(eff3, start, t, d, base, load_after, d_start, kt, par):
                    jobs.append((eff3, t, d, base, st, load_after, d_start, noise))
            cubic_fits = [g for g in _map(_fit_job, jobs, workers) if g is not None]
        current = min(cubic_fits, key=lambda g: g.bic) if cubic_fits else None
        fits.extend(g for g in cubic_fits if g is not current)
        # greedy backward elimination from the best cubic model: drop each other
        # effect in turn (keeping a damping law: the record decays), keep the best
        # reduced fit, repeat (at most 3 levels)
        for _ in range(3):
            if current is None:
                break
            fits.append(current)
            subsets = [tuple(x for x in current.effects if x != e and not (e == "coulomb_friction"
                                                                          and x == "stiction"))
                       for e in current.effects if e != "cubic_stiffness"]
            subsets = [eff for eff in subsets if set(eff) & set(_DAMPING_LAWS)]
            jobs = [(current, eff, t, d, base, init, load_after, d_start, noise) for eff in subsets]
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
    baseline = next(f for f in fits if f.effects == ("viscous_damping",))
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
    if (static_rest_force is not None and "coulomb_friction" in best.effects and "stiction" not in best.effects
            and "cubic_stiffness" not in best.effects):
        from .static import STICK_SLIP_MIN
        fc, se = best.params["coulomb_friction_N"], best.stderr.get("coulomb_friction_N_stderr", np.inf)
        beyond = static_rest_force - fc > max(STICK_SLIP_MIN, 0.01 * fc, 3 * se)
        s_fit = (_stiction_from_static(best, static_rest_force, load_after, float(t[-1]), static_stick_slip)
                 if static_stick_slip or beyond else None)
        if s_fit is not None:
            fits.append(s_fit)
            best = s_fit
    unexplained = bool(best.ljung_box_p < 1e-6 and best.rms > 5 * noise)

    t_end = float(t[-1])
    td_base, _ = _dense_decay(baseline.shoe, baseline.t_change, d_start, load_after, t_end)
    td_sel, d_rest = _dense_decay(best.shoe, best.t_change, d_start, load_after, t_end)
    # measured: on the record itself, lightly smoothed (5 frames)
    k5 = np.ones(5) / 5
    ds = np.convolve(d, k5, mode="same")
    ds[:2], ds[-2:] = d[:2], d[-2:]
    d_final_meas = float(np.median(d[t >= t_end - 0.3]))
    td_meas = decay_time(t, ds, best.t_change, d_final_meas)
    res = DynamicResult(
        oscillation_frequency=f_osc, periods=periods, t_change=best.t_change, baseline=baseline,
        selected=best, candidates=fits, decrement=dec, decay_time_measured=td_meas,
        decay_time_baseline=td_base, decay_time_selected=td_sel,
        natural_frequency=natural_frequency(best.shoe, d_rest), rest_deflection=d_rest,
        unexplained=unexplained, noise=noise)
    res.diagnosis = _diagnosis(res, weighed_mass, static_friction, stiffness)
    return res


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
    """

    stiffness: float
    stiffness_stderr: float
    threshold_force: float
    threshold_force_stderr: float
    centres: np.ndarray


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
    P = np.asarray(loads_after, float)
    if not static.stick_slip or static.cubic_supported or len(results) < 2 or np.ptp(P) < min_span:
        return None
    if any(r.selected.shoe.cubic_stiffness != 0.0 for r in results):
        return None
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


def published_model(stiffness, mass, lever, t, d, t_change, d_start, load_after, threshold_force):
    """The paper's FEM shoegear (0.5 N·m·s/rad viscous, §5) run on this record.

    The rotational damping becomes ``c = 0.5 / a²`` at the plate.
    """
    c = 0.5 / lever.pivot_to_plate**2
    shoe = Shoegear(mass, stiffness, threshold_force, viscous_damping=c)
    model = _simulate_record(shoe, t_change, d_start, load_after, t)
    td, _ = _dense_decay(shoe, t_change, d_start, load_after, float(t[-1]))
    return {"viscous_damping_N_s_per_m": c, "equivalent_mass_kg": mass,
            "rms_residual_mm": float(np.sqrt(np.mean((model - d) ** 2)) * 1e3), "decay_time_s": td}


def _diagnosis(res: DynamicResult, weighed_mass, static_friction, k):
    b, s = res.baseline, res.selected
    dec = res.decrement
    parts = []
    parts.append(
        f"The published linear model with viscous damping only fits this record with an RMS residual of "
        f"{b.rms * 1e3:.3f} mm and predicts that the plate settles within 1 mm in {res.decay_time_baseline:.2f} s; "
        f"the record settles in {res.decay_time_measured:.2f} s.")
    if "r2_linear_decay" in dec:
        law = "linearly (a constant drop per cycle)" if dec["r2_linear_decay"] > dec["r2_geometric_decay"] \
            else "geometrically (a constant ratio per cycle)"
        parts.append(
            f"The successive amplitudes fall {law}: R² {dec['r2_linear_decay']:.4f} for a constant drop of "
            f"{dec['drop_per_cycle_mm']:.2f} mm per cycle against {dec['r2_geometric_decay']:.4f} for a constant "
            f"ratio of {dec['ratio_per_cycle']:.3f}.")
    if s.effects == b.effects:
        parts.append("No candidate explains the record better than viscous damping: the published model stands.")
    else:
        names = ", ".join(e.replace("_", " ") for e in s.effects)
        cause = []
        if "coulomb_friction" in s.effects:
            cause.append(f"dry (Coulomb) friction of {s.params['coulomb_friction_N']:.3f} N at the plate"
                         + (f" (the static records' loading/unloading gap gives {static_friction:.3f} N)"
                            if static_friction is not None else ""))
        if "stiction" in s.effects:
            iv = s.params.get("stiction_force_N_interval")
            cause.append(f"a break-away force of {s.params['stiction_force_N']:.3f} N above it (stiction"
                         + (f"; the data bound it to {iv[0]:.3f}–{iv[1]:.3f} N" if iv else "") + ")")
        if "quadratic_damping" in s.effects:
            cause.append(f"quadratic (velocity-squared) damping of {s.params['quadratic_damping_N_s2_per_m2']:.2f} "
                         "N·s²/m²")
        if "cubic_stiffness" in s.effects:
            kind = "hardening" if s.params["cubic_stiffness_N_per_m3"] > 0 else "softening"
            cause.append(f"a {kind} spring (k3 = {s.params['cubic_stiffness_N_per_m3']:.0f} N/m³)")
        if "end_stop" in s.effects:
            cause.append(f"impacts on the cable stop (restitution {s.params['restitution']:.2f})")
        parts.append(
            f"The cause is {'; '.join(cause) or names}. The model with {names} reduces the residual "
            f"{b.rms / s.rms:.1f}-fold to {s.rms * 1e3:.4f} mm and predicts settling in {res.decay_time_selected:.2f} s.")
    if s.note:
        parts.append(s.note)
    if res.unexplained:
        parts.append("Structure remains in the residual that no candidate removes (Ljung–Box p < 1e-6): "
                     "reported as 'unexplained'.")
    m = s.shoe.equivalent_mass
    if weighed_mass:
        f_rigid = math.sqrt(k / weighed_mass) / (2 * math.pi)
        parts.append(
            f"Stiffness and frequency imply an equivalent mass of {m:.3f} kg at the plate, {weighed_mass / m:.1f} times "
            f"less than the {weighed_mass:g} kg weighed; with the weighed mass at the plate the lever would swing at "
            f"{f_rigid:.2f} Hz, not {res.oscillation_frequency:.2f} Hz. The weighed parts do not all move with the "
            "plate's full travel, or the stiffness the vibration feels is higher than the static one: the "
            "published numbers do not close under a rigid-lever model.")
    return " ".join(parts)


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

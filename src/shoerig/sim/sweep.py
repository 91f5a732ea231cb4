"""Speed sweep: one pass per speed, contact statistics, and the speed-limit criterion (paper §8).

:func:`run_pass` runs one speed of a :class:`~shoerig.sim.scenario.Scenario`
(FEM, or the §2–4 modal model); :func:`pass_statistics` reduces a pass to a
``sweep.csv`` row; :func:`recommend_speed` applies the criterion. The
default criterion (EN 50367 style) judges the flat section between the end
ramps: the shoe never loses contact there and ``F_mean - 3σ > 0``; the entry
and exit ramps are reported separately and do not decide.

Units: SI except where a name says ``_kmh``, ``_mm``.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import replace

import numpy as np

from ..errors import ParameterError
from ..shoegear import Shoegear
from .fem import build_rail
from .modal import ModalSystem, simulate_modal
from .. import paper as _paper
from .passage import PassResult, Profile, simulate_pass, warm_up, working_deflection
from .scenario import Scenario, ScenarioError

__all__ = ["run_pass", "pass_statistics", "recommend_speed", "run_sweep", "CRITERION", "SWEEP_COLUMNS",
           "run_table", "contact_region", "PAPER_SWEEP", "refine_limit", "pass_bands", "first_failure",
           "refine_sweep", "MARGIN_COLUMNS", "phase_grid"]

#: What ``simulation.json``'s ``margin_curve`` keeps of each evaluated speed.
MARGIN_COLUMNS = ["speed_kmh", "contact_force_margin_N", "contact_force_mean_N", "contact_force_std_N",
                  "loss_of_contact_count", "passes_criterion"]

#: The columns of ``sweep.csv`` fixed by CONTRACT §3 (more follow them).
SWEEP_COLUMNS = ["speed_kmh", "contact_force_mean_N", "contact_force_std_N", "contact_force_max_N",
                 "contact_force_min_N", "loss_of_contact_count", "loss_of_contact_time_s",
                 "plate_acceleration_max_m_s2", "rail_acceleration_max_m_s2"]

CRITERION = {
    "name": "flat_section_contact",
    "text": ("on the flat section between the end ramps: no loss of contact, and mean contact force minus "
             "three standard deviations above zero (EN 50367 style); the ramps are reported separately"),
    "region": "flat section (profile rise zero)",
    "sigma_factor": 3.0,
}

#: What the paper reports of its speed study (§8, Figs. 25–29; REFERENCE_VALUES.md): the one copy in paper.py.
PAPER_SWEEP = _paper.SWEEP

#: Where the shoe at rest on a rigid rail would still press the surface: the
#: rise leaves it at least this much deflection [m]; elsewhere (beyond the
#: ramps' far ends) leaving the rail is not a loss of contact.
_CONTACT_MARGIN = 2e-3


_MESHES: dict = {}


def _mesh(scn: Scenario):
    """The scenario's rail mesh; the last one is kept, so passes of one rail at several speeds share it
    (and with it the factorised operators, :func:`~shoerig.sim.passage.simulate_pass` ``whole_steps``)."""
    r = scn.rail
    key = (r.length, r.bending_stiffness, r.mass_per_length, tuple(r.supports), r.support_stiffness,
           scn.run.element_length)
    if key not in _MESHES:
        _MESHES.clear()
        _MESHES[key] = build_rail(r.length, r.bending_stiffness, r.mass_per_length, r.supports,
                                  r.support_stiffness, element_length=scn.run.element_length)
    return _MESHES[key]


def run_pass(scn: Scenario, speed_kmh: float, *, solver: str = "sparse", shoe: Shoegear | None = None,
             judged_only: bool = False) -> PassResult:
    """One pass at a speed [km/h]: FEM with penalty contact, or the modal model (``[run] method``).

    ``judged_only`` stops the pass at the end of the flat section (or up to
    one step after it, so that every speed takes steps of exactly the time
    step and the factorised rail is reused): the exit ramp cannot change
    what happened before it (the criterion's statistics are the same to the
    resampling of the steps), and it is 13 % of the paper rail. The Monte
    Carlo uses it; ``sweep.csv`` keeps whole passes.
    """
    v = float(speed_kmh) / 3.6
    shoe = shoe or scn.shoegear()
    prof = scn.rail.profile_model()
    if scn.run.method == "modal":
        return _modal_pass(scn, v, shoe)
    x_end = None
    if judged_only:
        xb = prof.flat_section()[1]
        x_end = xb if xb < scn.rail.length else None
    return simulate_pass(_mesh(scn), v, shoe=shoe, nominal_force=scn.nominal_contact_force,
                         constant_force=(scn.shoe_model == "constant_force"), profile=prof,
                         **scn.run.contact_kwargs(), time_step=scn.run.time_step,
                         output_points=scn.run.output_points, rail_damping=scn.rail.rayleigh_damping,
                         solver=solver, x_end=x_end, whole_steps=judged_only)


def _modal_pass(scn: Scenario, v: float, shoe: Shoegear | None) -> PassResult:
    if scn.shoe_model == "constant_force":
        mass, ks, c = 1e-9, 0.0, 0.0
        dw = float("nan")
    else:
        if shoe.coulomb_friction or shoe.cubic_stiffness or shoe.quadratic_damping or shoe.stiction_force:
            raise ScenarioError(f"{scn.source}: [run].method = 'modal' is the paper's linear model (spring, "
                                "viscous damping, permanent contact); the shoe has friction or a nonlinear "
                                "law: use method = 'fem'")
        if np.any(scn.rail.profile_model().rise != 0) or scn.rail.irregularity:
            raise ScenarioError(f"{scn.source}: [run].method = 'modal' has no profile or irregularity: "
                                "use method = 'fem'")
        mass, ks, c = shoe.equivalent_mass, shoe.stiffness, shoe.viscous_damping
        dw = working_deflection(shoe, scn.nominal_contact_force)
    L = scn.rail.length
    sysm = ModalSystem(scn.rail.mass_per_length, scn.rail.bending_stiffness, L, mass, ks, c, scn.nominal_contact_force)
    steps = max(10, int(math.ceil(L / v / scn.run.time_step)))
    r = simulate_modal(sysm, v, modes=scn.run.modes, steps=steps)
    pts = np.asarray(scn.run.output_points, float)
    U = np.stack([r.deflection(x) for x in pts], axis=1) if pts.size else np.empty((len(r.t), 0))
    A = np.stack([r.acceleration(x) for x in pts], axis=1) if pts.size else np.empty((len(r.t), 0))
    mu = r.shoe_displacement
    d = dw - mu
    vel = np.gradient(d, r.t)
    acc = np.gradient(vel, r.t)
    xs = np.linspace(0, L, 97)
    amax = np.abs(np.stack([r.acceleration(x) for x in xs], axis=1)).max(axis=1)
    return PassResult(r.t, v * r.t, r.contact_force, d, vel, acc, U, A, amax, pts, v, float(r.t[1] - r.t[0]), dw)


def contact_region(res: PassResult, profile: Profile):
    """Masks (flat, entry ramp, exit ramp) of the samples where the shoe should touch the rail."""
    xa, xb = profile.flat_section()
    x = res.x
    reach = np.isfinite(res.working_deflection)
    expected = (res.working_deflection - profile(x) > _CONTACT_MARGIN) if reach else np.ones_like(x, bool)
    flat = (x >= xa) & (x <= xb)
    return flat & expected, (x < xa) & expected, (x > xb) & expected


def _losses(f, mask, h):
    """Loss-of-contact count and time [s] within a mask, after the first contact there."""
    idx = np.flatnonzero(mask)
    if idx.size == 0:
        return 0, 0.0
    on = f[idx] > 0
    if not on.any():
        return 1, float(idx.size * h)
    first = int(np.argmax(on))
    on = on[first:]
    count = int(np.sum(on[:-1] & ~on[1:]))
    return count, float(np.sum(~on) * h)


def pass_statistics(res: PassResult, profile: Profile, speed_kmh: float, sigma_factor: float = 3.0) -> dict:
    """One ``sweep.csv`` row: statistics on the flat section, the ramps separately."""
    flat, entry, exit_ = contact_region(res, profile)
    f = res.contact_force
    h = res.time_step
    if not flat.any():
        raise ParameterError("the pass never reaches the flat section: check the profile")
    ff = f[flat]
    n_loss, t_loss = _losses(f, flat, h)
    e_loss, _ = _losses(f, entry, h)
    x_loss, _ = _losses(f, exit_, h)
    rail_acc = np.abs(res.rail_acc[flat]).max() if res.rail_acc.shape[1] else np.abs(res.rail_acc_max[flat]).max()
    mean, std = float(ff.mean()), float(ff.std())
    row = {
        "speed_kmh": float(speed_kmh),
        "contact_force_mean_N": mean,
        "contact_force_std_N": std,
        "contact_force_max_N": float(ff.max()),
        "contact_force_min_N": float(ff.min()),
        "loss_of_contact_count": n_loss,
        "loss_of_contact_time_s": t_loss,
        "plate_acceleration_max_m_s2": float(np.abs(res.acceleration[flat]).max()),
        "rail_acceleration_max_m_s2": float(rail_acc),
        "contact_force_margin_N": mean - sigma_factor * std,
        "entry_ramp_loss_of_contact_count": e_loss,
        "entry_ramp_contact_force_max_N": float(f[entry].max()) if entry.any() else float("nan"),
        "exit_ramp_loss_of_contact_count": x_loss,
        "exit_ramp_contact_force_max_N": float(f[exit_].max()) if exit_.any() else float("nan"),
        "pass_contact_force_max_N": float(f.max()),
        "pass_plate_acceleration_max_m_s2": float(np.abs(res.acceleration).max()),
        "rail_acceleration_max_all_nodes_m_s2": float(res.rail_acc_max[flat].max()),
        "rail_displacement_max_mm": float(np.abs(res.rail_u).max() * 1e3) if res.rail_u.size else float("nan"),
        "time_step_s": h,
    }
    row["passes_criterion"] = bool(n_loss == 0 and row["contact_force_margin_N"] > 0)
    return row


def recommend_speed(rows) -> dict:
    """The criterion's verdict over a sweep.

    Returns ``recommended_speed_kmh``: the highest speed of the sweep such
    that it and every lower speed pass (None if the lowest fails);
    ``first_failing_speed_kmh``; and ``limit_interpolated_kmh``, where the
    margin ``F_mean - 3σ`` crosses zero by linear interpolation between the
    last passing and the first failing speed (that speed itself when the
    failure is a loss of contact, which cannot be interpolated).
    """
    rows = sorted(rows, key=lambda r: r["speed_kmh"])
    rec, fail = None, None
    for r in rows:
        if r["passes_criterion"]:
            rec = r["speed_kmh"]
        else:
            fail = r
            break
    interp = rec
    if fail is not None and rec is not None:
        prev = next(r for r in rows if r["speed_kmh"] == rec)
        m0, m1 = prev["contact_force_margin_N"], fail["contact_force_margin_N"]
        if fail["loss_of_contact_count"] == 0 and m1 <= 0 < m0:
            interp = rec + (fail["speed_kmh"] - rec) * m0 / (m0 - m1)
        else:
            interp = rec if fail["loss_of_contact_count"] else fail["speed_kmh"]
    elif fail is None and rows:
        interp = rows[-1]["speed_kmh"]
    reason = None
    if fail is not None:
        reason = (f"{fail['loss_of_contact_count']} loss(es) of contact on the flat section"
                  if fail["loss_of_contact_count"] else
                  f"mean - 3σ = {fail['contact_force_margin_N']:.1f} N <= 0")
    return {"recommended_speed_kmh": rec,
            "first_failing_speed_kmh": None if fail is None else fail["speed_kmh"],
            "failure": reason,
            "limit_interpolated_kmh": interp,
            "all_pass": fail is None}


def _key(v) -> float:
    """Speeds as dictionary keys: bisection midpoints rounded to 1e-6 km/h."""
    return round(float(v), 6)


def phase_grid(lo: float, hi: float, step_kmh: float) -> list:
    """Speeds [km/h] from ``lo`` to ``hi``, uniform in 1/v, ``step_kmh`` apart at ``lo``.

    Why 1/v: the pass/fail alternation comes from the entry ringing (the
    29 Hz plate-on-contact mode on the paper rail) meeting the ramp's kink
    a distance ``d`` later, i.e. ``f d / v`` cycles later: bands have equal
    widths in 1/v, so they are ``v²``-times wider at high speed. The paper
    rail's bands at 45 km/h are ~3 km/h wide, at 100 km/h ~8 km/h. A grid
    uniform in 1/v resolves them alike everywhere with few points (1 km/h
    at 40 km/h: 31 speeds up to 160 km/h; 2 km/h: 16).
    """
    if not 0 < lo < hi or not step_kmh > 0:
        raise ParameterError(f"phase_grid: need 0 < lo < hi and a positive step, got {lo}, {hi}, {step_kmh}")
    delta = step_kmh / (lo * (lo + step_kmh))      # 1/lo - 1/(lo + step)
    out, k = [], 0
    while True:
        inv = 1.0 / lo - k * delta
        if inv <= 1.0 / hi + 1e-12:
            break
        out.append(_key(1.0 / inv))
        k += 1
    return out + [_key(hi)]


def pass_bands(rows, *, tolerance_kmh: float | None = None) -> dict:
    """Pass bands, the lowest failing speed and the margin curve of evaluated speeds.

    Parameters
    ----------
    rows : iterable of dict
        Rows with ``speed_kmh`` [km/h], ``passes_criterion`` and the margin
        columns (:data:`MARGIN_COLUMNS`), any order.
    tolerance_kmh : float
        The refinement's tolerance, recorded with the result [km/h].

    Returns
    -------
    dict
        ``pass_bands_kmh``: ``[[first, last], ...]``, each a run of passing
        evaluated speeds with no failing one between [km/h];
        ``lowest_failing_speed_kmh`` (None: every speed passes);
        ``speed_limit_kmh``: the highest evaluated speed below the lowest
        failing one (None: the lowest speed fails); ``margin_curve``: one
        dict per evaluated speed (:data:`MARGIN_COLUMNS`), by speed.
    """
    pts = sorted(rows, key=lambda r: r["speed_kmh"])
    bands, cur = [], None
    for r in pts:
        if r["passes_criterion"]:
            cur = [r["speed_kmh"], r["speed_kmh"]] if cur is None else [cur[0], r["speed_kmh"]]
        elif cur is not None:
            bands.append(cur)
            cur = None
    if cur is not None:
        bands.append(cur)
    fail = next((r["speed_kmh"] for r in pts if not r["passes_criterion"]), None)
    below = [r["speed_kmh"] for r in pts if fail is None or r["speed_kmh"] < fail]
    return {"speed_limit_kmh": below[-1] if below else None,
            "lowest_failing_speed_kmh": fail,
            "pass_bands_kmh": bands,
            "refine_tolerance_kmh": tolerance_kmh,
            "margin_curve": [{k: r.get(k) for k in MARGIN_COLUMNS} for r in pts]}


def refine_limit(evaluate, rows, *, tolerance_kmh: float = 1.0, step_kmh: float = 5.0,
                 speed_range_kmh=None) -> dict:
    """Every pass band's edges to ``tolerance_kmh``: a margin grid, then bisection of each edge.

    Parameters
    ----------
    evaluate : callable
        ``evaluate(speeds) -> rows``: the criterion's rows (``speed_kmh``
        [km/h], ``passes_criterion``, margins) at a list of speeds [km/h];
        called with every new speed of one round at once (they may run in
        parallel).
    rows : list of dict
        Speeds already evaluated (the grid sweep).
    tolerance_kmh : float
        Each edge is bracketed by a passing and a failing speed at most this
        far apart [km/h].
    step_kmh : float
        Spacing of the margin grid at the lowest speed [km/h]; the grid is
        uniform in 1/v (:func:`phase_grid`). A band narrower than the grid's
        spacing where it lies can be missed (the grid is what finds bands,
        the bisection only sharpens them).
    speed_range_kmh : (float, float)
        Lowest and highest speed [km/h]; default the rows' range.

    Returns
    -------
    dict
        :func:`pass_bands` of every evaluated speed, plus ``margin_step_kmh``,
        ``speed_range_kmh`` and ``evaluations`` (speeds added here).

    Notes
    -----
    An edge between a passing speed ``a`` and a failing ``b`` is halved
    ``ceil(log2((b - a) / tolerance))`` times; all edges of one round are
    evaluated together. The criterion is not monotone in speed (the entry
    ringing cancels at some speeds), so every edge is refined, not only the
    first.
    """
    if not tolerance_kmh > 0 or not step_kmh > 0:
        raise ParameterError("refine_limit: tolerance and step must be positive [km/h]")
    known = {_key(r["speed_kmh"]): r for r in rows}
    if not known and speed_range_kmh is None:
        raise ParameterError("refine_limit: no rows and no speed range")
    lo, hi = speed_range_kmh or (min(known), max(known))
    grid = phase_grid(lo, hi, step_kmh)
    added = 0

    def take(speeds):
        nonlocal added
        new = sorted({_key(v) for v in speeds} - set(known))
        if new:
            for r in evaluate(new):
                known[_key(r["speed_kmh"])] = r
            added += len(new)

    take(grid)
    while True:
        pts = sorted(v for v in known if lo - 1e-9 <= v <= hi + 1e-9)
        mids = [0.5 * (a + b) for a, b in zip(pts, pts[1:])
                if known[a]["passes_criterion"] != known[b]["passes_criterion"] and b - a > tolerance_kmh + 1e-9]
        if not mids:
            break
        take(mids)
    inside = [r for v, r in known.items() if lo - 1e-9 <= v <= hi + 1e-9]
    return {**pass_bands(inside, tolerance_kmh=tolerance_kmh), "margin_step_kmh": step_kmh,
            "speed_range_kmh": [lo, hi], "evaluations": added}


def first_failure(evaluate, speeds, *, tolerance_kmh: float = 2.0, floor_kmh: float | None = None) -> dict:
    """The lowest failing speed: walk the speeds upward to the first failure, then bisect.

    Parameters
    ----------
    evaluate : callable
        ``evaluate(speed) -> row`` at one speed [km/h].
    speeds : sequence of float
        The coarse grid [km/h], walked from the lowest.
    tolerance_kmh : float
        Final bracket width [km/h].
    floor_kmh : float
        A lower speed [km/h] tried only when the lowest grid speed fails
        (then bisected between the two if it passes); None: the lowest
        grid speed is the floor.

    Returns
    -------
    dict
        ``recommended_speed_kmh`` / ``first_failing_speed_kmh``: the grid's
        verdict (as :func:`recommend_speed`); ``speed_limit_kmh`` /
        ``lowest_failing_speed_kmh``: the bracket after bisection (the
        passing and the failing end); ``rows`` (every evaluated speed, by
        speed) and ``evaluations``.

    Notes
    -----
    Cost: the grid speeds up to the first failure, then
    ``ceil(log2(spacing / tolerance))`` passes. Only the first edge is
    refined: the draw's limit is the lowest failure, and speeds above it do
    not change it.
    """
    rows = []
    a = b = None
    for v in sorted(speeds):
        rows.append(evaluate(v))
        if not rows[-1]["passes_criterion"]:
            b = v
            break
        a = v
    grid_a, grid_b = a, b
    if a is None and b is not None and floor_kmh is not None and floor_kmh < b:
        rows.append(evaluate(floor_kmh))
        if rows[-1]["passes_criterion"]:
            a = floor_kmh
        else:
            b = floor_kmh
    if a is not None and b is not None:
        while b - a > tolerance_kmh + 1e-9:
            m = _key(0.5 * (a + b))
            rows.append(evaluate(m))
            if rows[-1]["passes_criterion"]:
                a = m
            else:
                b = m
    return {"recommended_speed_kmh": grid_a, "first_failing_speed_kmh": grid_b,
            "speed_limit_kmh": a, "lowest_failing_speed_kmh": b,
            "rows": sorted(rows, key=lambda r: r["speed_kmh"]), "evaluations": len(rows)}


def refine_sweep(scn: Scenario, rows, *, workers: int | None = None, progress: bool = False,
                 shoe: Shoegear | None = None) -> dict:
    """:func:`refine_limit` of a scenario's sweep with its ``[run]`` settings (passes in parallel)."""
    u = scn.run

    def evaluate(speeds):
        sub = replace(scn, run=replace(u, speeds_kmh=tuple(speeds)))
        out, _ = run_sweep(sub, workers=workers, progress=progress, shoe=shoe, keep_runs=False)
        return out

    lo, hi = min(u.speeds_kmh), max(u.speeds_kmh)
    return refine_limit(evaluate, rows, tolerance_kmh=u.refine_tolerance_kmh, step_kmh=u.margin_step_kmh,
                        speed_range_kmh=(lo, hi))


def _job(args):
    scn, speed, solver, shoe = args
    res = run_pass(scn, speed, solver=solver, shoe=shoe)
    return speed, res


def run_sweep(scn: Scenario, *, workers: int | None = None, progress: bool = False, solver: str = "sparse",
              shoe: Shoegear | None = None, keep_runs: bool = True):
    """Run every speed of the scenario; speeds in parallel processes.

    Parameters
    ----------
    workers : int
        Processes (default: one per core, at most one per speed); 1 runs here.
    keep_runs : bool
        Return the passes' time histories (else only the rows).

    Returns
    -------
    rows : list of dict
        ``sweep.csv`` rows, by speed.
    runs : dict
        speed [km/h] -> :class:`PassResult` (empty unless ``keep_runs``).
    """
    speeds = list(scn.run.speeds_kmh)
    workers = workers or min(len(speeds), os.cpu_count() or 1)
    prof = scn.rail.profile_model()
    jobs = [(scn, s, solver, shoe) for s in sorted(speeds, key=lambda s: -1.0 / s)]  # longest first
    rows, runs = {}, {}
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(jobs), desc="speed sweep", unit="speed", leave=False)

    def take(speed, res):
        rows[speed] = pass_statistics(res, prof, speed)
        if keep_runs:
            runs[speed] = res
        if bar is not None:
            bar.update(1)
            bar.set_postfix_str(f"{speed:g} km/h")

    try:
        if workers <= 1 or len(jobs) == 1:
            for j in jobs:
                take(*_job(j))
        else:
            warm_up()  # compile or load the kernel once, before the workers fork (they inherit it)
            with ProcessPoolExecutor(max_workers=workers) as ex:
                futs = [ex.submit(_job, j) for j in jobs]
                for fu in as_completed(futs):
                    take(*fu.result())
    finally:
        if bar is not None:
            bar.close()
    return [rows[s] for s in sorted(rows)], {s: runs[s] for s in sorted(runs)}


def run_table(res: PassResult) -> dict:
    """Columns of ``runs/<speed>.csv`` (CONTRACT §3)."""
    cols = {"time_s": res.t, "x_contact_m": res.x, "contact_force_N": res.contact_force,
            "plate_deflection_mm": res.deflection * 1e3}
    for j, x in enumerate(res.output_points):
        cols[f"rail_u_{x:g}_mm"] = res.rail_u[:, j] * 1e3
    cols["plate_acceleration_m_s2"] = res.acceleration
    return cols

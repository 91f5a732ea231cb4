"""The speed limit under uncertainty: the scenario's assumptions and the identification's errors.

What is drawn
    Every input of the scenario's ``[uncertainty]`` table
    (:class:`~shoerig.sim.scenario.UncertaintySpec`: ramp gradient and
    transition, working height, support and contact stiffness, contact and rail
    damping, the shoe's parameters beyond their standard errors), and every
    shoe parameter that the identification estimated with a standard error
    (normal about the estimate, truncated at ±3σ; the mass follows the
    stiffness, ``m = k/ω²``, since the vibration fixes the frequency far better
    than either). The identification's parameters form one group
    (``identification``) in the sensitivity analysis.

How
    The draws are Saltelli's design for Sobol indices
    (:func:`SALib.sample.sobol.sample`, a scrambled Sobol' sequence, first and
    total order, no second order): ``N (G + 2)`` evaluations for ``G`` inputs
    or groups and ``N`` base samples (a power of 2). Each row is a valid draw
    from the inputs' joint distribution, so the same evaluations give the
    limit's distribution (quantiles over all of them) and, through
    :func:`SALib.analyze.sobol.analyze`, the first-order and total Sobol
    indices of the limit.

One evaluation
    The drawn scenario's lowest failing speed (:func:`~shoerig.sim.sweep.first_failure`):
    a grid uniform in 1/v (:func:`~shoerig.sim.sweep.phase_grid`, ``[uncertainty]
    walk_step_kmh`` fine at the sweep's lowest speed: the pass/fail bands have
    equal widths in 1/v) walked upward to its first failure, then bisection to
    ``[uncertainty] limit_tolerance_kmh``; where the grid's lowest speed
    already fails, the bottom of ``[uncertainty] speed_range_kmh`` is tried
    and bisected to. Passes stop at the end of the flat
    section (the exit ramp cannot change the criterion) and use
    ``[uncertainty] time_step_s`` when given.

The robust limit is the lowest failing speed over every evaluation: the lowest
speed that fails somewhere in the stated ranges, as far as the draws found it
(a sampled estimate, not a proof: a narrower failing corner can exist).

Many simulations: they run on local processes by default, or on a Dask
distributed cluster given its scheduler address. The draws are made up front
from one seeded generator, and results are gathered in order, so the same
seed gives the same answer on any executor.
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import replace

import numpy as np

from ..errors import ShoerigInputError
from ..shoegear import PARAMETERS, Shoegear
from .scenario import Scenario, UncertainInput, UncertaintySpec, apply_inputs
from .sweep import first_failure, pass_statistics, phase_grid, run_pass

__all__ = ["uncertain_parameters", "identification_inputs", "saltelli_draws", "evaluate_draw", "run_many",
           "monte_carlo", "sobol_indices", "SAMPLER"]

#: How long to try to reach a Dask scheduler before giving up.
CONNECT_TIMEOUT = "10s"

#: The sampler, as the results name it.
SAMPLER = ("SALib.sample.sobol.sample: Saltelli's scheme on a scrambled Sobol' sequence (scipy.stats.qmc), "
           "first and total order (calc_second_order=False)")

#: The identification's parameters that the Monte Carlo may vary (the mass follows the stiffness;
#: the stop's position is measured statically, not estimated with an error).
_VARIED = [p for p in PARAMETERS if p.name not in ("equivalent_mass", "stop_deflection")]


def uncertain_parameters(ident: dict, shoe: Shoegear, which: str = "selected", record: int = 0):
    """The parameters of ``shoe`` with a standard error in ``identification.json``.

    Stiffness and threshold read their errors from the static section, the
    laws from the dynamic record's ``which`` model (registry keys,
    :data:`shoerig.shoegear.PARAMETERS`).

    Returns
    -------
    list of dict
        ``{name (CONTRACT key), attribute, value (SI), stderr (SI)}``.
    """
    st = ident.get("static", {})
    model = ident.get("dynamic", [{}])[record].get(which, {}).get("parameters", {})
    out = []
    for p in _VARIED:
        src = st if p.effect is None else model
        se = src.get(f"{p.key}_stderr")
        val = getattr(shoe, p.name)
        if se is None or val is None or not math.isfinite(float(se)) or float(se) <= 0:
            continue
        out.append({"name": p.key, "attribute": p.name, "value": float(val), "stderr": float(se) / p.scale})
    return out


def identification_inputs(params, exclude=()) -> list:
    """:func:`uncertain_parameters` as normal :class:`UncertainInput` s (key's unit), minus ``exclude`` keys."""
    from ..shoegear import parameter

    out = []
    for p in params:
        if p["name"] in exclude:
            continue
        sc = parameter(p["name"]).scale
        out.append(UncertainInput("shoegear", p["name"], "normal", (p["value"] * sc, p["stderr"] * sc),
                                  reason="identification: estimate ± standard error"))
    return out


def _base_samples(n: int, groups: int) -> int:
    """Saltelli's N: the largest power of 2 with N (G + 2) <= n, at least 2."""
    return max(2, 2 ** int(math.floor(math.log2(max(n, 1) / (groups + 2)))) if n >= groups + 2 else 2)


def _problem(inputs, group_of):
    names = [i.name for i in inputs]
    prob = {"num_vars": len(inputs), "names": names, "bounds": [[0.0, 1.0]] * len(inputs)}
    groups = [group_of.get(i.name, i.name) for i in inputs]
    if len(set(groups)) < len(groups):
        prob["groups"] = groups
    return prob


def saltelli_draws(inputs, base_samples: int, seed: int, group_of=None):
    """Saltelli's design mapped through each input's inverse CDF.

    Parameters
    ----------
    inputs : list of UncertainInput
    base_samples : int
        N, a power of 2.
    seed : int
        Seeds the scrambling of the Sobol' sequence.
    group_of : dict
        input name -> group name (inputs in one group count as one factor).

    Returns
    -------
    problem : dict
        SALib's problem (unit-cube bounds, the groups).
    values : ndarray (N (G + 2), len(inputs))
        Drawn values, in each key's unit (or factors for ``relative``).
    """
    from SALib.sample import sobol as sobol_sample

    prob = _problem(inputs, group_of or {})
    groups = set(prob.get("groups") or prob["names"])
    if len(groups) == 1 and len(inputs) > 1:
        # one factor (SALib would then treat every column as its own): the same number of rows,
        # N (1 + 2), from the scrambled Sobol' sequence itself; its index is 1 by definition
        from scipy.stats import qmc

        m = int(math.ceil(math.log2(3 * base_samples)))
        U = qmc.Sobol(d=len(inputs), scramble=True, seed=seed).random_base2(m)[:3 * base_samples]
    else:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)   # scipy's balance note: N is a power of 2 anyway
            U = sobol_sample.sample(prob, base_samples, calc_second_order=False, scramble=True, seed=seed)
    vals = np.column_stack([inp.ppf(U[:, j]) for j, inp in enumerate(inputs)]) if inputs else U
    return prob, vals


def sobol_indices(problem: dict, y, seed: int = 0) -> list:
    """First-order and total Sobol indices of ``y`` [km/h] (SALib, 95 % bootstrap half-widths).

    Returns a list of ``{input, S1, S1_conf, ST, ST_conf}``, one per input
    or group; all zero when ``y`` does not vary.
    """
    from SALib.analyze import sobol as sobol_analyze

    names = list(dict.fromkeys(problem.get("groups") or problem["names"]))
    y = np.asarray(y, float)
    if not np.ptp(y) > 0:
        return [{"input": g, "S1": 0.0, "S1_conf": 0.0, "ST": 0.0, "ST_conf": 0.0} for g in names]
    if len(names) == 1:   # a single factor explains all the variance
        return [{"input": names[0], "S1": 1.0, "S1_conf": 0.0, "ST": 1.0, "ST_conf": 0.0}]
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        si = sobol_analyze.analyze(problem, y, calc_second_order=False, num_resamples=200, conf_level=0.95,
                                   print_to_console=False, seed=seed)
    return [{"input": g, "S1": float(si["S1"][i]), "S1_conf": float(si["S1_conf"][i]),
             "ST": float(si["ST"][i]), "ST_conf": float(si["ST_conf"][i])} for i, g in enumerate(names)]


def evaluate_draw(scn: Scenario, values=(), speeds=(), tolerance_kmh: float = 2.0, time_step: float | None = None,
                  floor_kmh: float | None = None, element_length: float | None = None):
    """The lowest failing speed of one drawn scenario.

    Parameters
    ----------
    scn : Scenario
        The nominal scenario (its shoe the identified one).
    values : sequence of (UncertainInput, float)
        The draw (:func:`~shoerig.sim.scenario.apply_inputs`).
    speeds : sequence of float
        The grid walked upward [km/h].
    tolerance_kmh : float
        Bisection tolerance [km/h].
    time_step : float
        The passes' time step [s] (None: the scenario's).
    floor_kmh : float
        Tried only when the lowest grid speed fails [km/h].
    element_length : float
        The rail's element length [m] (None: the scenario's).

    Returns
    -------
    dict
        :func:`~shoerig.sim.sweep.first_failure` without its rows, plus
        ``passes`` (number of passes) and ``steps`` (time steps in all).
    """
    s = apply_inputs(scn, dict(values)) if values else scn
    s = replace(s, run=replace(s.run, output_points=(), time_step=time_step or s.run.time_step,
                               element_length=element_length or s.run.element_length))
    prof = s.rail.profile_model()
    steps = 0

    def evaluate(v):
        nonlocal steps
        res = run_pass(s, v, judged_only=True)
        steps += len(res.t) - 1
        return pass_statistics(res, prof, v)

    out = first_failure(evaluate, speeds, tolerance_kmh=tolerance_kmh, floor_kmh=floor_kmh)
    rows = out.pop("rows")
    fail = next((r for r in rows if not r["passes_criterion"]), None)
    out["failure"] = None if fail is None else (
        f"{fail['loss_of_contact_count']} loss(es) of contact" if fail["loss_of_contact_count"]
        else f"mean - 3σ = {fail['contact_force_margin_N']:.1f} N <= 0")
    out["passes"] = out.pop("evaluations")
    out["steps"] = steps
    return out


def _evaluate_job(args):
    return evaluate_draw(*args)


def run_many(func, items, *, workers: int | None = None, scheduler: str | None = None, progress: bool = False,
             desc: str = "simulations"):
    """``[func(x) for x in items]`` on local processes, or on a Dask cluster at ``scheduler``.

    Results come back in the order of ``items`` whatever finishes first.
    """
    items = list(items)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(items), desc=desc, unit="run", leave=False)
    results = [None] * len(items)
    try:
        if scheduler:
            try:
                from distributed import Client, as_completed
            except ImportError:
                raise ShoerigInputError("--scheduler needs Dask: pip install 'shoerig[dask]'") from None
            try:
                client = Client(scheduler, timeout=CONNECT_TIMEOUT)
            except (OSError, TimeoutError) as e:
                raise ShoerigInputError(f"--scheduler {scheduler}: cannot reach the Dask scheduler ({e})") from None
            with client:
                futs = client.map(func, items, pure=False)
                index = {f.key: i for i, f in enumerate(futs)}
                for fu in as_completed(futs):
                    results[index[fu.key]] = fu.result()
                    if bar is not None:
                        bar.update(1)
        else:
            workers = workers or (os.cpu_count() or 1)
            if workers <= 1 or len(items) <= 1:
                for i, it in enumerate(items):
                    results[i] = func(it)
                    if bar is not None:
                        bar.update(1)
            else:
                from concurrent.futures import ProcessPoolExecutor, as_completed as done

                from .passage import warm_up

                warm_up()  # compile or load the kernel once, before the workers fork (they inherit it)
                with ProcessPoolExecutor(max_workers=min(workers, len(items))) as ex:
                    futs = {ex.submit(func, it): i for i, it in enumerate(items)}
                    for fu in done(futs):
                        results[futs[fu]] = fu.result()
                        if bar is not None:
                            bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return results


def _quantile(values, q, method="linear"):
    return float(np.quantile(np.asarray(values, float), q, method=method))


def monte_carlo(scn: Scenario, shoe: Shoegear | None = None, params=(), *, n: int = 200,
                base_samples: int | None = None, seed: int = 0, workers=None, scheduler=None, progress=False,
                level: float = 0.9) -> dict:
    """The speed limit's distribution, its Sobol indices and the robust limit.

    Parameters
    ----------
    scn : Scenario
        With its ``[uncertainty]`` table (or none: only the identification's errors).
    shoe : Shoegear
        The identified shoe (default the scenario's).
    params : list of dict
        From :func:`uncertain_parameters` (may be empty).
    n : int
        Budget of evaluations: N is the largest power of 2 with
        ``N (G + 2) <= n`` (at least 2), unless ``base_samples`` or
        ``[uncertainty] base_samples`` gives it.
    seed : int
    level : float
        Probability content of the reported intervals (central; 0.9: 5–95 %).

    Returns
    -------
    dict
        The ``montecarlo.json`` content: ``speed_limit_median_kmh`` and
        ``speed_limit_interval_kmh`` (the refined limits' median and
        quantiles), ``robust_limit_kmh`` (lowest failing speed anywhere) and
        ``robust_speed_limit_kmh`` (lowest passing limit), ``sobol`` (indices
        per input or group), ``samples`` (each draw's inputs and results),
        ``nominal``; and, as before, ``recommended_speed_kmh`` /
        ``interval_kmh`` (median and quantiles of each draw's highest sweep
        speed at or below its refined limit: grid speeds, 0 where none) and
        ``limit_interpolated_kmh`` / ``limit_interval_kmh`` (equal to the
        refined ones). Per draw, ``first_failing_speed_kmh`` is the first
        failing speed of its walk (a 1/v-grid speed).
    """
    if n < 1:
        raise ShoerigInputError("Monte Carlo: at least one draw")
    if shoe is not None and shoe is not scn.shoe:
        scn = scn.with_shoe(shoe, scn.shoe_source)
    unc = scn.uncertainty or UncertaintySpec()
    own = list(unc.inputs)
    drawn_shoe_keys = {i.key for i in own if i.section == "shoegear"}
    ident = identification_inputs(params, exclude=drawn_shoe_keys)
    inputs = own + ident
    group_of = {i.name: "identification" for i in ident}
    groups = list(dict.fromkeys(group_of.get(i.name, i.name) for i in inputs))
    if not inputs:
        raise ShoerigInputError("Monte Carlo: nothing is uncertain (no [uncertainty] table, no standard errors)")
    N = base_samples or unc.base_samples or _base_samples(n, len(groups))
    problem, vals = saltelli_draws(inputs, N, seed, group_of)
    lo, hi = unc.speed_range_kmh or (min(scn.run.speeds_kmh), max(scn.run.speeds_kmh))
    # walk up from the sweep's lowest speed on a 1/v grid; the range's bottom only where that fails
    v0 = max(float(lo), float(min(scn.run.speeds_kmh)))
    grid = phase_grid(v0, float(hi), unc.walk_step_kmh) if v0 < hi else [float(hi)]
    floor = float(lo) if lo < grid[0] else None
    tol, dt, le = unc.limit_tolerance_kmh, unc.time_step, unc.element_length
    jobs = [(scn, (), grid, tol, dt, floor, le)] + [(scn, tuple(zip(inputs, map(float, row))), grid, tol, dt, floor, le)
                                                    for row in vals]
    res = run_many(_evaluate_job, jobs, workers=workers, scheduler=scheduler, progress=progress,
                   desc="Monte Carlo")
    sweep = sorted(float(v) for v in scn.run.speeds_kmh)
    for r in res:   # the recommended speed on the sweep's grid: the highest grid speed at or below the limit
        lim = r["speed_limit_kmh"]
        r["recommended_speed_kmh"] = max((v for v in sweep if lim is not None and v <= lim + 1e-9), default=None)
    nominal, mc = res[0], res[1:]
    q_lo, q_hi = (1 - level) / 2, 1 - (1 - level) / 2
    # censored at the ends of the searched range: no passing speed -> the lowest, all pass -> the highest
    limit = np.array([lo if r["speed_limit_kmh"] is None else r["speed_limit_kmh"] for r in mc], float)
    rec = [r["recommended_speed_kmh"] or 0.0 for r in mc]   # as before: no passing grid speed counts as 0
    fails = [r["lowest_failing_speed_kmh"] for r in res if r["lowest_failing_speed_kmh"] is not None]
    safe = [lo if r["speed_limit_kmh"] is None else r["speed_limit_kmh"] for r in res]
    med, interval = _quantile(limit, 0.5), [_quantile(limit, q_lo), _quantile(limit, q_hi)]
    worst = None
    if fails:
        worst_i = min(range(len(res)), key=lambda i: (res[i]["lowest_failing_speed_kmh"] is None,
                                                       res[i]["lowest_failing_speed_kmh"] or 0.0))
        worst = None if worst_i == 0 else {i.name: float(v) for i, v in zip(inputs, vals[worst_i - 1])}
    return {
        "draws": len(mc), "seed": seed, "level": level, "parameters": list(params),
        "inputs": [{"name": i.name, "group": group_of.get(i.name, i.name), "distribution": i.distribution,
                    "parameters": list(i.parameters), "relative": i.relative, "reason": i.reason} for i in inputs],
        "sampler": {"method": SAMPLER, "base_samples": N, "factors": len(groups), "evaluations": len(mc),
                    "seed": seed},
        "settings": {"limit_tolerance_kmh": tol, "time_step_s": dt or scn.run.time_step,
                     "element_length_m": le or scn.run.element_length,
                     "speed_range_kmh": [lo, hi], "grid_kmh": grid, "floor_kmh": floor,
                     "passes": "each stops at the end of the flat section"},
        "nominal": {**{k: nominal[k] for k in ("recommended_speed_kmh", "first_failing_speed_kmh",
                                               "speed_limit_kmh", "lowest_failing_speed_kmh", "failure")},
                    "limit_interpolated_kmh": nominal["speed_limit_kmh"]},
        "samples": [{**{i.name: float(v) for i, v in zip(inputs, row)},
                     **{k: r[k] for k in ("recommended_speed_kmh", "first_failing_speed_kmh", "speed_limit_kmh",
                                          "lowest_failing_speed_kmh", "failure", "passes")}}
                    for row, r in zip(vals, mc)],
        "speed_limit_median_kmh": med,
        "speed_limit_interval_kmh": interval,
        "robust_limit_kmh": min(fails) if fails else None,
        "robust_speed_limit_kmh": float(min(safe)),
        "robust_limit_draw": worst,
        "recommended_speed_kmh": _quantile(rec, 0.5, "nearest"),
        "interval_kmh": [_quantile(rec, q_lo, "nearest"), _quantile(rec, q_hi, "nearest")],
        "limit_interpolated_kmh": med,
        "limit_interval_kmh": interval,
        "draws_with_no_passing_speed": int(sum(r["speed_limit_kmh"] is None for r in mc)),
        "draws_passing_every_speed": int(sum(r["lowest_failing_speed_kmh"] is None for r in mc)),
        "sobol": {"output": "speed_limit_kmh", "variance_kmh2": float(np.var(limit)),
                  "indices": sobol_indices(problem, limit, seed)},
        "sensitivity": [],   # the former ±2σ one-at-a-time runs: replaced by "sobol"
        "passes": int(sum(r["passes"] for r in res)),
        "steps": int(sum(r["steps"] for r in res)),
    }

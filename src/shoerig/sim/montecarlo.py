"""The speed limit with confidence: identification uncertainty through the rail simulator.

Each uncertain shoegear parameter that the identification estimated with a
standard error is drawn from a normal distribution about its estimate
(clipped to its admissible range); the equivalent mass follows the stiffness
(``m = k/ω²``: the vibration fixes the frequency far better than either), and
every drawn shoe is run through the scenario's speed sweep. One-at-a-time
runs at ±2σ give the sensitivity to each parameter.

A drawn shoe's sweep stops at its first failing speed (the recommended speed
cannot depend on faster ones), but always runs through ``through_kmh`` so that
sensitivities compare like with like.

Many simulations: they run on local processes by default, or on a Dask
distributed cluster given its scheduler address. The draws are made up front
from one seeded generator, and results are gathered in order, so the same
seed gives the same answer on any executor.
"""

from __future__ import annotations

import math
import os
from dataclasses import replace

import numpy as np

from ..errors import ShoerigInputError
from .scenario import Scenario, ShoeSpec
from .sweep import pass_statistics, recommend_speed, run_pass

__all__ = ["uncertain_parameters", "draw_samples", "evaluate_shoe", "run_many", "monte_carlo"]

#: How long to try to reach a Dask scheduler before giving up.
CONNECT_TIMEOUT = "10s"

#: (ShoeSpec attribute, identification section, parameter name) of the parameters the MC varies.
_SOURCES = [
    ("plate_stiffness", "static", "plate_stiffness_N_per_m"),
    ("threshold_force", "static", "threshold_force_N"),
    ("viscous_damping", "model", "viscous_damping_N_s_per_m"),
    ("coulomb_friction", "model", "coulomb_friction_N"),
    ("stiction_force", "model", "stiction_force_N"),
    ("quadratic_damping", "model", "quadratic_damping_N_s2_per_m2"),
    ("cubic_stiffness", "model", "cubic_stiffness_N_per_m3"),
    ("restitution", "model", "restitution"),
]


def uncertain_parameters(ident: dict, spec: ShoeSpec, which: str = "selected", record: int = 0):
    """The parameters of ``spec`` with a standard error in ``identification.json``.

    Returns a list of dicts ``{name, attribute, value, stderr}`` (value as in
    ``spec``, SI).
    """
    st = ident.get("static", {})
    model = ident.get("dynamic", [{}])[record].get(which, {}).get("parameters", {})
    out = []
    for attr, where, key in _SOURCES:
        src = st if where == "static" else model
        se = src.get(f"{key}_stderr")
        val = getattr(spec, attr)
        if se is None or val is None or not math.isfinite(float(se)) or float(se) <= 0:
            continue
        out.append({"name": key, "attribute": attr, "value": float(val), "stderr": float(se)})
    return out


def _clip(spec: ShoeSpec, attr, value):
    if attr in ("viscous_damping", "coulomb_friction", "quadratic_damping"):
        value = max(value, 0.0)
    if attr == "restitution":
        value = min(max(value, 0.0), 0.99)
    if attr == "plate_stiffness":
        value = max(value, 1e-6)
    return value


def _apply(spec: ShoeSpec, changes: dict) -> ShoeSpec:
    new = spec
    for attr, v in changes.items():
        new = replace(new, **{attr: _clip(spec, attr, v)})
    if "plate_stiffness" in changes:  # the frequency is what the vibration measured: m follows k
        new = replace(new, equivalent_mass=spec.equivalent_mass * new.plate_stiffness / spec.plate_stiffness)
    if new.stiction_force is not None and new.stiction_force < new.coulomb_friction:
        new = replace(new, stiction_force=new.coulomb_friction)
    return new


def draw_samples(spec: ShoeSpec, params, n: int, seed: int):
    """``n`` shoes drawn about ``spec`` (independent normals, one seeded generator)."""
    rng = np.random.default_rng(seed)
    z = rng.standard_normal((n, len(params)))
    return [_apply(spec, {p["attribute"]: p["value"] + p["stderr"] * zi for p, zi in zip(params, row)})
            for row in z]


def evaluate_shoe(scn: Scenario, spec: ShoeSpec, through_kmh: float = 0.0) -> dict:
    """Sweep one shoe in ascending speed until its first failure (and at least through ``through_kmh``)."""
    s = scn.with_shoe(spec, "monte carlo")
    prof = s.rail.profile_model()
    rows = []
    for v in sorted(s.run.speeds_kmh):
        rows.append(pass_statistics(run_pass(s, v), prof, v))
        if not rows[-1]["passes_criterion"] and v >= through_kmh:
            break
    verdict = recommend_speed(rows)
    return {"rows": rows, **verdict}


def _evaluate_job(args):
    return evaluate_shoe(*args)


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


def _quantile(values, q):
    return float(np.quantile(np.asarray(values, float), q))


def monte_carlo(scn: Scenario, spec: ShoeSpec, params, *, n: int = 24, seed: int = 0, workers=None,
                scheduler=None, progress=False, level: float = 0.9) -> dict:
    """Recommended speed with an interval, and its sensitivity to each parameter.

    Parameters
    ----------
    scn : Scenario
    spec : ShoeSpec
        The identified shoe (the estimates).
    params : list of dict
        From :func:`uncertain_parameters`.
    n : int
        Monte Carlo draws.
    seed : int
    level : float
        Probability content of the reported interval (central).

    Returns
    -------
    dict
        ``nominal`` (the estimate's sweep), ``samples`` (per draw: the drawn
        values, recommended and interpolated speed), ``recommended_speed_kmh``
        (median over draws) with ``interval_kmh``, the same for
        ``limit_interpolated_kmh``, and ``sensitivity`` (per parameter, the
        verdict at -2σ and +2σ and the change of the contact-force margin at
        the nominal recommended speed).
    """
    if n < 1:
        raise ShoerigInputError("Monte Carlo: at least one draw")
    nominal_full = evaluate_shoe(scn, spec)
    through = nominal_full["first_failing_speed_kmh"] or max(scn.run.speeds_kmh)
    draws = draw_samples(spec, params, n, seed)
    oat = []
    for p in params:
        for k in (-2.0, 2.0):
            oat.append((p, k, _apply(spec, {p["attribute"]: p["value"] + k * p["stderr"]})))
    jobs = [(scn, s, through) for s in draws] + [(scn, s, through) for _, _, s in oat]
    res = run_many(_evaluate_job, jobs, workers=workers, scheduler=scheduler, progress=progress,
                   desc="Monte Carlo")
    mc, sens_runs = res[:n], res[n:]
    lo, hi = (1 - level) / 2, 1 - (1 - level) / 2
    # a draw with no passing speed counts as 0 km/h (and is counted separately)
    rec = [r["recommended_speed_kmh"] or 0.0 for r in mc]
    lim = [r["limit_interpolated_kmh"] or 0.0 for r in mc]
    ref_speed = nominal_full["recommended_speed_kmh"]

    def margin(r, speed):
        for row in r["rows"]:
            if row["speed_kmh"] == speed:
                return row["contact_force_margin_N"]
        return None

    m0 = margin(nominal_full, ref_speed) if ref_speed is not None else None
    sens = []
    for i, p in enumerate(params):
        lo_r, hi_r = sens_runs[2 * i], sens_runs[2 * i + 1]
        ml = margin(lo_r, ref_speed) if ref_speed is not None else None
        mh = margin(hi_r, ref_speed) if ref_speed is not None else None
        sens.append({"parameter": p["name"], "value": p["value"], "stderr": p["stderr"],
                     "recommended_at_minus_2sigma_kmh": lo_r["recommended_speed_kmh"],
                     "recommended_at_plus_2sigma_kmh": hi_r["recommended_speed_kmh"],
                     "limit_interpolated_at_minus_2sigma_kmh": lo_r["limit_interpolated_kmh"],
                     "limit_interpolated_at_plus_2sigma_kmh": hi_r["limit_interpolated_kmh"],
                     "margin_change_per_sigma_N": (None if ml is None or mh is None else (mh - ml) / 4.0)})
    none_pass = sum(r["recommended_speed_kmh"] is None for r in mc)
    return {
        "draws": n, "seed": seed, "level": level, "parameters": params,
        "nominal": {k: nominal_full[k] for k in ("recommended_speed_kmh", "first_failing_speed_kmh",
                                                 "limit_interpolated_kmh", "failure")},
        "nominal_margin_N": m0,
        "samples": [{**{p["name"]: getattr(s, p["attribute"]) for p in params},
                     "equivalent_mass_kg": s.equivalent_mass,
                     "recommended_speed_kmh": r["recommended_speed_kmh"],
                     "limit_interpolated_kmh": r["limit_interpolated_kmh"],
                     "first_failing_speed_kmh": r["first_failing_speed_kmh"]} for s, r in zip(draws, mc)],
        "recommended_speed_kmh": _quantile(rec, 0.5),
        "interval_kmh": [_quantile(rec, lo), _quantile(rec, hi)],
        "limit_interpolated_kmh": _quantile(lim, 0.5),
        "limit_interval_kmh": [_quantile(lim, lo), _quantile(lim, hi)],
        "draws_with_no_passing_speed": none_pass,
        "sensitivity": sens,
    }

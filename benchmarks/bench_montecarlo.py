"""Benchmark: the paper scenario's continuous limit, its distribution, Sobol indices and robust limit (issue #13).

Identifies the example campaign at the repository root, puts the identified
shoe into the paper scenario, then

1. the 7-speed grid sweep and its refinement (margin every 5 km/h, every
   pass band's edges bisected to 1 km/h): the pass bands and the limit;
2. the Monte Carlo over the preset's ``[uncertainty]`` ranges and the
   identification's standard errors: Saltelli's design with N base samples
   (``--base-samples``, default 16: N (G + 2) evaluations), each evaluation
   the drawn scenario's lowest failing speed to 2 km/h; the limit's
   distribution, SALib's first-order and total Sobol indices, the robust limit;
3. with ``--executors``: the same small Monte Carlo (N = 2) on 1 and 2 local
   processes and a 2-worker local Dask cluster, checking the results agree.

Run by hand:

    python benchmarks/bench_montecarlo.py [--base-samples 16] [--workers 2] [--executors]
"""

from __future__ import annotations

import argparse
import json
import resource
import time
from pathlib import Path

from shoerig.campaign import load_campaign
from shoerig.pipeline import identify_campaign
from shoerig.sim.montecarlo import monte_carlo, uncertain_parameters
from shoerig.sim.scenario import load_scenario, shoegear_from_identification
from shoerig.sim.sweep import refine_sweep, run_pass, run_sweep


def _cpu():
    """CPU seconds used so far by this process and its finished children (the process pools' workers)."""
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def _reference_pass(scn):
    """CPU seconds of one reference pass (paper rail, 100 km/h, 1e-4 s, whole pass), measured here."""
    t0 = time.process_time()
    run_pass(scn, 100.0)
    return time.process_time() - t0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--base-samples", type=int, default=16)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--executors", action="store_true")
    ap.add_argument("--skip-refine", action="store_true")
    a = ap.parse_args()
    root = Path(__file__).resolve().parents[1]
    t0 = time.perf_counter()
    ident = identify_campaign(load_campaign(root)).to_json()
    scn = load_scenario("paper")
    shoe = shoegear_from_identification(ident, scn.shoe)
    scn = scn.with_shoe(shoe, "example campaign (selected model)")
    params = uncertain_parameters(ident, shoe)
    out = {"identify_s": time.perf_counter() - t0, "shoe": shoe.to_dict()}
    print(f"identified in {out['identify_s']:.1f} s: {shoe}", flush=True)

    ref_cpu = _reference_pass(scn)
    out["reference_pass_cpu_s"] = ref_cpu
    print(f"reference pass (100 km/h, 1e-4 s): {ref_cpu:.2f} CPU s", flush=True)
    if not a.skip_refine:
        t0, c0 = time.perf_counter(), _cpu()
        rows, _ = run_sweep(scn, workers=a.workers, keep_runs=False)
        t_grid, c_grid = time.perf_counter() - t0, _cpu() - c0
        ref = refine_sweep(scn, rows, workers=a.workers)
        t_ref, c_ref = time.perf_counter() - t0 - t_grid, _cpu() - c0 - c_grid
        out["refine"] = {"grid_s": t_grid, "grid_cpu_s": c_grid, "refine_s": t_ref, "refine_cpu_s": c_ref,
                         "grid_passes": len(rows), **ref}
        print(f"grid {t_grid:.1f} s ({c_grid:.1f} CPU s), refinement {t_ref:.1f} s ({c_ref:.1f} CPU s, "
              f"{ref['evaluations']} passes): bands {ref['pass_bands_kmh']}, limit {ref['speed_limit_kmh']} km/h, "
              f"lowest failing {ref['lowest_failing_speed_kmh']} km/h", flush=True)

    t0, c0 = time.perf_counter(), _cpu()
    mc = monte_carlo(scn, shoe, params, base_samples=a.base_samples, seed=0, workers=a.workers, progress=True)
    dt, cpu = time.perf_counter() - t0, _cpu() - c0
    out["montecarlo"] = {"wall_s": dt, "cpu_s": cpu, "cpu_per_evaluation_s": cpu / (mc["draws"] + 1),
                         "cpu_per_evaluation_in_reference_passes": cpu / (mc["draws"] + 1) / ref_cpu, **mc}
    print(f"Monte Carlo: {mc['draws']} evaluations + nominal in {dt:.1f} s wall, {cpu:.1f} CPU s "
          f"({mc['passes']} passes, {mc['steps']} steps): limit median {mc['speed_limit_median_kmh']:.1f} km/h, "
          f"5-95 % {mc['speed_limit_interval_kmh']}, robust limit {mc['robust_limit_kmh']} km/h", flush=True)
    for s in mc["sobol"]["indices"]:
        print(f"  {s['input']:40s} S1 {s['S1']:+.3f} ± {s['S1_conf']:.3f}   ST {s['ST']:+.3f} ± {s['ST_conf']:.3f}")

    if a.executors:
        import distributed

        res = {}
        for kind, w in (("local", 1), ("local", 2), ("dask", 2)):
            t0 = time.perf_counter()
            if kind == "local":
                r = monte_carlo(scn, shoe, params, base_samples=2, seed=0, workers=w)
            else:
                with distributed.LocalCluster(n_workers=w, threads_per_worker=1, processes=True,
                                              dashboard_address=None) as cl:
                    t0 = time.perf_counter()  # cluster start-up excluded
                    r = monte_carlo(scn, shoe, params, base_samples=2, seed=0, scheduler=cl.scheduler_address)
            res[f"{kind}_{w}"] = {"wall_s": time.perf_counter() - t0, "result": r}
        ref = res["local_1"]["result"]
        out["executors"] = {k: {"wall_s": v["wall_s"], "same_as_local_1": v["result"] == ref} for k, v in res.items()}
        print(json.dumps(out["executors"], indent=1))
    Path(__file__).with_name("results_montecarlo.json").write_text(json.dumps(out, indent=1, default=str))


if __name__ == "__main__":
    main()

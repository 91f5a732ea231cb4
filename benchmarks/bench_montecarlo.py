"""Benchmark: Monte Carlo speed limit, scaling with workers, local processes against Dask (issue #6).

Identifies the example campaign at the repository root, then runs the same
Monte Carlo (paper scenario, 8 draws + one-at-a-time runs, seed 0) on 1 and 2
local processes and on a local Dask cluster with 1 and 2 workers, checking
that every configuration gives the same result.

Run by hand:

    python benchmarks/bench_montecarlo.py [--draws 8]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from shoerig.campaign import load_campaign
from shoerig.pipeline import identify_campaign
from shoerig.sim.montecarlo import monte_carlo, uncertain_parameters
from shoerig.sim.scenario import load_scenario, shoegear_from_identification


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--draws", type=int, default=8)
    a = ap.parse_args()
    root = Path(__file__).resolve().parents[1]
    ident = identify_campaign(load_campaign(root)).to_json()
    scn = load_scenario("paper")
    spec = shoegear_from_identification(ident, scn.shoe)
    scn = scn.with_shoe(spec, "example campaign")
    params = uncertain_parameters(ident, spec)
    res, ref = {}, None
    import distributed

    configs = [("local", 1), ("local", 2), ("dask", 1), ("dask", 2)]
    for kind, w in configs:
        t0 = time.perf_counter()
        if kind == "local":
            r = monte_carlo(scn, spec, params, n=a.draws, seed=0, workers=w)
        else:
            with distributed.LocalCluster(n_workers=w, threads_per_worker=1, processes=True,
                                          dashboard_address=None) as cl:
                t0 = time.perf_counter()  # cluster start-up excluded
                r = monte_carlo(scn, spec, params, n=a.draws, seed=0, scheduler=cl.scheduler_address)
        dt = time.perf_counter() - t0
        same = ref is None or r == ref
        ref = ref or r
        res[f"{kind}_{w}"] = {"wall_s": dt, "same_as_first": same}
        print(f"{kind:5s} {w} worker(s): {dt:6.1f} s, same result as the first: {same}", flush=True)
    base = res["local_1"]["wall_s"]
    for k, v in res.items():
        v["speedup_vs_local_1"] = base / v["wall_s"]
    res["runs"] = 1 + a.draws + 2 * len(params)
    res["result"] = {k: ref[k] for k in ("recommended_speed_kmh", "interval_kmh", "limit_interval_kmh")}
    Path(__file__).with_name("results_montecarlo.json").write_text(json.dumps(res, indent=1))
    print(json.dumps(res, indent=1))


if __name__ == "__main__":
    main()

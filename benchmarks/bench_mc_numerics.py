"""Do the Monte Carlo draws' numerics decide their limits? The same draws at two rail meshes.

Each draw of the ``paper`` preset's ``[uncertainty]`` design (Saltelli, N base
samples, seed 0; the preset's own inputs, not the identification's errors) is
evaluated as the Monte Carlo does (walk on the 1/v grid, bisection, passes at
``[uncertainty] time_step_s``) with rail elements of each given length, and
the limits are compared draw by draw. ``--identified`` puts the example
campaign's identified shoe in the preset first (as bench_montecarlo.py does).

    python benchmarks/bench_mc_numerics.py --base-samples 8 --out benchmarks/results_mc_numerics.json
    python benchmarks/bench_mc_numerics.py --base-samples 8 --identified --out …

One process; CPU seconds per mesh (``time.process_time``, this process only)
are the cost measure: the ratio between the two meshes, measured in the same
run, is what to read.
"""

import argparse
import copy
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from shoerig.sim import montecarlo as mc
from shoerig.sim.passage import warm_up
from shoerig.sim.scenario import load_scenario, scenario_from_dict
from shoerig.sim.sweep import phase_grid


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--base-samples", type=int, default=8)
    ap.add_argument("--elements", default="0.1,0.2", help="element lengths [m], comma-separated")
    ap.add_argument("--identified", action="store_true", help="the example campaign's identified shoe")
    ap.add_argument("--out", type=Path)
    a = ap.parse_args(argv)
    warm_up()
    base = load_scenario("paper")
    if a.identified:
        from shoerig.campaign import load_campaign
        from shoerig.pipeline import identify_campaign
        from shoerig.sim.scenario import shoegear_from_identification

        ident = identify_campaign(load_campaign(Path(__file__).resolve().parents[1])).to_json()
        base = base.with_shoe(shoegear_from_identification(ident, base.shoe), "example campaign (selected model)")
    unc = base.uncertainty
    inputs = list(unc.inputs)
    _, vals = mc.saltelli_draws(inputs, a.base_samples, 0, {})
    lo, hi = unc.speed_range_kmh
    grid = phase_grid(float(min(base.run.speeds_kmh)), float(hi), unc.walk_step_kmh)
    out = {"shoe": base.shoe.to_dict(), "draws": len(vals), "time_step_s": unc.time_step, "meshes": {}}
    for le in (float(x) for x in a.elements.split(",")):
        d = copy.deepcopy(base.data)
        d["run"]["element_length_m"] = le
        scn = replace(scenario_from_dict(d, f"elements {le} m"), uncertainty=unc).with_shoe(base.shoe, base.shoe_source)
        c0 = time.process_time()
        res = [mc.evaluate_draw(scn, tuple(zip(inputs, map(float, row))), grid, unc.limit_tolerance_kmh, unc.time_step,
                                float(lo)) for row in vals]
        out["meshes"][str(le)] = {"cpu_s": time.process_time() - c0,
                                  "limits": [[r["speed_limit_kmh"], r["lowest_failing_speed_kmh"]] for r in res]}
        print(f"{le} m: {out['meshes'][str(le)]['cpu_s']:.1f} CPU s", flush=True)
    ref = next(iter(out["meshes"].values()))
    for key, m in list(out["meshes"].items())[1:]:
        differ = [i for i, (p, q) in enumerate(zip(ref["limits"], m["limits"])) if p != q]
        lim = [np.array([x[0] if x[0] is not None else lo for x in mm["limits"]]) for mm in (ref, m)]
        m["draws_differing"] = differ
        m["cpu_ratio"] = m["cpu_s"] / ref["cpu_s"]
        m["largest_limit_difference_kmh"] = float(np.max(np.abs(lim[0] - lim[1])))
        print(f"{key} m against the first: {len(differ)} of {len(vals)} draws differ, largest limit difference "
              f"{m['largest_limit_difference_kmh']:.2f} km/h, CPU ratio {m['cpu_ratio']:.2f}", flush=True)
    if a.out:
        a.out.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

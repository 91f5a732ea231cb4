"""Benchmark: the paper scenario's 7-speed sweep (issue #5).

Measures, in one run:

1. the sweep on parallel processes (the default) and serially: wall time and
   simulated time over wall time;
2. the solver against a straightforward dense implementation (the effective
   stiffness as a dense matrix, ``numpy.linalg.solve`` every step) on the
   same pass (160 km/h; the dense one is too slow for the whole sweep), as a
   per-step time ratio;
3. the sweep's results beside the paper's Figs. 25–29, and their
   sensitivity to the assumptions the paper leaves open (support stiffness,
   ramp shape, the identified friction).

Run by hand:

    python benchmarks/bench_simulate.py
"""

from __future__ import annotations

import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from shoerig.sim.scenario import load_scenario
from shoerig.sim.sweep import recommend_speed, run_pass, run_sweep

COLS = ["contact_force_mean_N", "contact_force_std_N", "contact_force_min_N", "contact_force_max_N",
        "loss_of_contact_count", "plate_acceleration_max_m_s2", "rail_acceleration_max_m_s2"]


def table(rows):
    head = "| km/h | mean [N] | std [N] | min [N] | max [N] | losses | plate acc [m/s²] | rail acc [m/s²] | pass |"
    out = [head, "|" + "---:|" * 9]
    for r in rows:
        out.append(f"| {r['speed_kmh']:.0f} | {r['contact_force_mean_N']:.1f} | {r['contact_force_std_N']:.1f} | "
                   f"{r['contact_force_min_N']:.1f} | {r['contact_force_max_N']:.1f} | {r['loss_of_contact_count']} | "
                   f"{r['plate_acceleration_max_m_s2']:.1f} | {r['rail_acceleration_max_m_s2']:.2f} | "
                   f"{'yes' if r['passes_criterion'] else 'no'} |")
    return "\n".join(out)


def main():
    scn = load_scenario("paper")
    res = {}
    t0 = time.perf_counter()
    rows, runs = run_sweep(scn, workers=2)
    wall_par = time.perf_counter() - t0
    sim_time = sum(float(r.t[-1]) for r in runs.values())
    steps = sum(len(r.t) - 1 for r in runs.values())
    t0 = time.perf_counter()
    rows_serial, _ = run_sweep(scn, workers=1, keep_runs=False)
    wall_ser = time.perf_counter() - t0
    assert rows_serial == rows
    res["sweep"] = {"wall_parallel_2_s": wall_par, "wall_serial_s": wall_ser, "simulated_s": sim_time,
                    "steps": steps, "rows": rows, "verdict": recommend_speed(rows)}

    t0 = time.perf_counter()
    a = run_pass(scn, 160)
    t_sparse = time.perf_counter() - t0
    t0 = time.perf_counter()
    b = run_pass(scn, 160, solver="dense")
    t_dense = time.perf_counter() - t0
    res["dense"] = {"speed_kmh": 160, "steps": len(a.t) - 1, "sparse_s": t_sparse, "dense_s": t_dense,
                    "ratio": t_dense / t_sparse,
                    "max_contact_force_difference_N": float(np.max(np.abs(a.contact_force - b.contact_force)))}

    variants = {
        "supports 1e7 N/m (10 000 N/mm)": replace(scn, rail=replace(scn.rail, support_stiffness=1e7)),
        "ramps 1:100 (60 mm over 6 m)": replace(scn, rail=replace(scn.rail, profile=(
            (0.0, 0.06), (6.0, 0.0), (17.2, 0.0), (23.2, 0.06)))),
        "Coulomb friction 0.38 N (as identified on the rig)": scn.with_shoe(
            replace(scn.shoe, coulomb_friction=0.38, viscous_damping=0.12), "identified"),
    }
    res["sensitivity"] = {}
    for name, s in variants.items():
        r, _ = run_sweep(s, workers=2, keep_runs=False)
        res["sensitivity"][name] = {"rows": r, "verdict": recommend_speed(r)}

    Path(__file__).with_name("results_simulate.json").write_text(json.dumps(res, indent=1, default=float))
    sw, de = res["sweep"], res["dense"]
    print(f"sweep: {sw['steps']} steps, {sw['simulated_s']:.2f} s simulated; parallel (2) {sw['wall_parallel_2_s']:.2f} s "
          f"({sw['simulated_s'] / sw['wall_parallel_2_s']:.3f} simulated s per s), serial {sw['wall_serial_s']:.2f} s "
          f"(x{sw['wall_serial_s'] / sw['wall_parallel_2_s']:.2f})")
    print(f"dense vs banded at 160 km/h ({de['steps']} steps): {de['dense_s']:.2f} s vs {de['sparse_s']:.2f} s, "
          f"ratio {de['ratio']:.1f}, max force difference {de['max_contact_force_difference_N']:.1e} N")
    print(table(rows))
    print(sw["verdict"])
    for name, v in res["sensitivity"].items():
        print(f"\n{name}: {v['verdict']}")
        print(table(v["rows"]))


if __name__ == "__main__":
    main()

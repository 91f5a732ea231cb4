"""Benchmark: the paper scenario's 7-speed sweep (issues #5, #13).

Measures, in one run:

0. the compiled time loop (issue #13) against the Python stepper it
   replaces: the 7-speed sweep on 2 processes with each engine, back to back;
   the largest contact-force difference between them; the first call in a
   fresh process, with an empty Numba cache (compilation) and with the cache
   written (loading);
4. the contact-stiffness convergence (issue #13 item 3): the sweep at k_c from
   5e4 to 1e9 N/m, the time step following the contact period, for the paper
   preset as it is, with contact damping and a little rail damping, and with
   rounded ramp ends too;
5. the paper's two contact points (§7, Fig. 24) beside one.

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

    python benchmarks/bench_simulate.py            # everything (~10 min on an idle machine)
    python benchmarks/bench_simulate.py engines    # only the compiled-vs-Python timings (0.)
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np

from shoerig.sim.passage import Profile, simulate_pass
from shoerig.sim.scenario import RailSpec, load_scenario
from shoerig.sim.sweep import _mesh, recommend_speed, run_pass, run_sweep

KC = [5e4, 1e5, 1e6, 1e7, 1e8, 1e9]
#: contact damping ratio of the convergence study: restitution 0.45 of the plate on the rail
ZETA = 0.3
#: stiffness-proportional rail damping of the study [s]: ζ = βω/2 = 1 % at 106 Hz, 0.27 % at 29 Hz
BETA = 3e-5
#: ramp-end transition radius of the rounded variant [m] (v²/R = 30 m/s² at 140 km/h < N/m = 88 m/s²)
RADIUS = 50.0

_FIRST_CALL = """
import time; t0 = time.perf_counter()
from shoerig.sim.scenario import RailSpec, load_scenario
from shoerig.sim.sweep import run_pass
t1 = time.perf_counter()
scn = load_scenario("paper")
run_pass(scn, 160)
t2 = time.perf_counter()
run_pass(scn, 160)
t3 = time.perf_counter()
print(t1 - t0, t2 - t1, t3 - t2)
"""


def first_call(cache_dir=None):
    """(import, first 160 km/h pass, second pass) [s] in a fresh process."""
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    out = subprocess.run([sys.executable, "-c", _FIRST_CALL], env=env, capture_output=True, text=True, check=True)
    return [float(x) for x in out.stdout.split()]


def _engine_job(args):
    scn, kmh, engine = args
    res = simulate_pass(_mesh(scn), kmh / 3.6, shoe=scn.shoegear(), nominal_force=scn.nominal_contact_force,
                        profile=scn.rail.profile_model(), **scn.run.contact_kwargs(), time_step=scn.run.time_step,
                        output_points=scn.run.output_points, rail_damping=scn.rail.rayleigh_damping, engine=engine)
    return kmh, res.contact_force


def engine_sweep(scn, engine, workers=2):
    """The 7 speeds with one engine on ``workers`` processes: (wall [s], {speed: contact force})."""
    jobs = [(scn, s, engine) for s in sorted(scn.run.speeds_kmh, key=lambda s: -1.0 / s)]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers) as ex:
        out = dict(ex.map(_engine_job, jobs))
    return time.perf_counter() - t0, out


@dataclass(frozen=True)
class RoundedRail(RailSpec):
    """The scenario's rail with its profile's kinks rounded to ``radius`` [m] (run_pass reads profile_model)."""

    radius: float = 0.0

    def profile_model(self) -> Profile:
        p = super().profile_model()
        return Profile(p.x, p.rise, p.irregularity, radius=self.radius)


def rounded(scn, radius):
    rail = scn.rail
    return replace(scn, rail=RoundedRail(**{f.name: getattr(rail, f.name) for f in fields(rail)}, radius=radius))


def convergence(scn, label):
    out = []
    for kc in KC:
        s = replace(scn, run=replace(scn.run, contact_stiffness=kc))
        t0 = time.perf_counter()
        rows, _ = run_sweep(s, workers=2, keep_runs=False)
        out.append({"k_c": kc, "wall_s": time.perf_counter() - t0, "rows": rows, "verdict": recommend_speed(rows)})
        print(f"  {label}: k_c {kc:.0e} done in {out[-1]['wall_s']:.1f} s", flush=True)
    return out


def conv_table(runs):
    speeds = [r["speed_kmh"] for r in runs[0]["rows"]]
    head = ("| k_c [N/m] | h [µs] | recommended [km/h] | " + " | ".join(f"{v:.0f}" for v in speeds)
            + " | mean at 40 / 160 [N] |")
    out = [head, "|" + "---:|" * (4 + len(speeds))]
    for c in runs:
        rows, v = c["rows"], c["verdict"]
        cells = [f"{r['contact_force_std_N']:.1f}" + (f" ({r['loss_of_contact_count']})" if r["loss_of_contact_count"] else "")
                 for r in rows]
        out.append(f"| {c['k_c']:.0e} | {rows[0]['time_step_s'] * 1e6:.1f} | {v['recommended_speed_kmh']} | "
                   + " | ".join(cells) + f" | {rows[0]['contact_force_mean_N']:.2f} / {rows[-1]['contact_force_mean_N']:.2f} |")
    return "\n".join(out)


def side_by_side(a, b):
    head = "| km/h | std 1 pt [N] | std 2 pts [N] | min 1 pt [N] | min 2 pts [N] | losses 1 pt | losses 2 pts | plate acc 1 / 2 [m/s²] | pass 1 / 2 |"
    out = [head, "|" + "---:|" * 9]
    for r, q in zip(a, b):
        out.append(f"| {r['speed_kmh']:.0f} | {r['contact_force_std_N']:.1f} | {q['contact_force_std_N']:.1f} | "
                   f"{r['contact_force_min_N']:.1f} | {q['contact_force_min_N']:.1f} | {r['loss_of_contact_count']} | "
                   f"{q['loss_of_contact_count']} | {r['plate_acceleration_max_m_s2']:.1f} / "
                   f"{q['plate_acceleration_max_m_s2']:.1f} | {'yes' if r['passes_criterion'] else 'no'} / "
                   f"{'yes' if q['passes_criterion'] else 'no'} |")
    return "\n".join(out)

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
    # 0. compiled vs Python, back to back; first calls in fresh processes
    with tempfile.TemporaryDirectory() as tmp:
        cold = first_call(tmp)
    warm = first_call()
    run_sweep(scn, workers=1, keep_runs=False)      # the kernel loaded here, as in any session
    t_py, f_py = engine_sweep(scn, "python")
    t_nb, f_nb = engine_sweep(scn, "numba")
    t0 = time.perf_counter()
    run_sweep(scn, workers=2, keep_runs=False)
    t_sweep = time.perf_counter() - t0
    t0 = time.perf_counter()
    run_sweep(scn, workers=1, keep_runs=False)
    t_sweep1 = time.perf_counter() - t0
    res["engines"] = {
        "python_2_processes_s": t_py, "numba_2_processes_s": t_nb, "ratio": t_py / t_nb,
        "run_sweep_2_processes_s": t_sweep, "run_sweep_1_process_s": t_sweep1,
        "max_contact_force_difference_N": {str(k): float(np.max(np.abs(f_py[k] - f_nb[k]))) for k in f_py},
        "fresh_process_empty_cache_s": {"import": cold[0], "first_pass_160": cold[1], "second_pass_160": cold[2]},
        "fresh_process_cache_written_s": {"import": warm[0], "first_pass_160": warm[1], "second_pass_160": warm[2]},
    }
    print(json.dumps(res["engines"], indent=1), flush=True)
    if "engines" in sys.argv[1:]:                    # only this part: merged into the stored results
        path = Path(__file__).with_name("results_simulate.json")
        old = json.loads(path.read_text()) if path.exists() else {}
        old["engines"] = res["engines"]
        path.write_text(json.dumps(old, indent=1, default=float))
        return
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

    # 4. contact-stiffness convergence
    damped = replace(scn, rail=replace(scn.rail, rayleigh_damping=(0.0, BETA)),
                     run=replace(scn.run, contact_damping_ratio=ZETA))
    res["convergence"] = {
        "paper preset (undamped contact, no rail damping, kinked ramps)": convergence(scn, "preset"),
        f"contact ζ = {ZETA}, rail β = {BETA:g} s, kinked ramps": convergence(damped, "damped"),
        f"contact ζ = {ZETA}, rail β = {BETA:g} s, ramp ends rounded R = {RADIUS:g} m": convergence(
            rounded(damped, RADIUS), "rounded"),
    }
    # 5. two contact points beside one
    two = replace(scn, run=replace(scn.run, contact_points=2))
    r1, _ = run_sweep(scn, workers=2, keep_runs=False)
    r2, _ = run_sweep(two, workers=2, keep_runs=False)
    d1, _ = run_sweep(rounded(damped, RADIUS), workers=2, keep_runs=False)
    d2, _ = run_sweep(rounded(replace(damped, run=replace(damped.run, contact_points=2)), RADIUS), workers=2,
                      keep_runs=False)
    res["two_points"] = {"preset": {"one": r1, "two": r2, "verdicts": [recommend_speed(r1), recommend_speed(r2)]},
                         "damped_rounded": {"one": d1, "two": d2,
                                            "verdicts": [recommend_speed(d1), recommend_speed(d2)]}}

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
    for name, runs in res["convergence"].items():
        print(f"\nconvergence, {name} (flat-section std [N], losses in brackets):")
        print(conv_table(runs))
    for name, v in res["two_points"].items():
        print(f"\none vs two contact points, {name}: {v['verdicts'][0]['recommended_speed_kmh']} / "
              f"{v['verdicts'][1]['recommended_speed_kmh']} km/h")
        print(side_by_side(v["one"], v["two"]))


if __name__ == "__main__":
    main()

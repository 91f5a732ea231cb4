"""Benchmark: identification accuracy and time (issue #4).

Part 1, noise-free tracks: for each effect set and seed, the virtual rig's
true plate positions plus 1 µm white noise (the tracker's error on the paper
campaign is 0.9 µm RMS) are identified; the errors against truth and the
identification time (tracking excluded) are tabulated.

Part 2, the paper preset through the whole video pipeline (render, calibrate,
track, identify): the published-model discrepancy and the gain.

Run by hand:

    python benchmarks/bench_identify.py [--seeds 1 2 3]
    python benchmarks/bench_identify.py --stiction-seeds 1 25 --out benchmarks/results_stiction.json
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from shoerig.campaign import load_campaign
from shoerig.identify.dynamic import identify_dynamic, stiffness_from_decays
from shoerig.identify.static import StaticPoint, identify_static
from shoerig.pipeline import calibrate_campaign, identify_tracks, track_video
from shoerig.rig.virtual import draw_config, make_campaign, preset, simulate_dynamic, simulate_static
from shoerig.shoegear import decay_time

SETS = [("viscous_damping",), ("coulomb_friction",), ("viscous_damping", "coulomb_friction"),
        ("coulomb_friction", "stiction"), ("viscous_damping", "quadratic_damping"),
        ("viscous_damping", "cubic_stiffness"), ("coulomb_friction", "cubic_stiffness"),
        ("viscous_damping", "end_stop")]


def _static_points(cfg, rng):
    """The rig's static records as 20 frames of true height plus 1 µm noise each."""
    pts = []
    for st in cfg.static_tests:
        _, _, d = simulate_static(cfg, st, np.arange(20) / cfg.fps)
        y = -(d + rng.normal(0, 1e-6, d.shape))
        pts.append(StaticPoint(st.load, st.direction, float(np.mean(y)), float(np.std(y)), 20))
    return pts


def noise_free(seeds):
    rows = []
    for seed in seeds:
        for eff in SETS:
            cfg = draw_config(seed, eff)
            rng = np.random.RandomState(seed)
            pts = _static_points(cfg, rng)
            test = cfg.dynamic_tests[0]
            traj, _ = simulate_dynamic(cfg, test)
            long, _ = simulate_dynamic(cfg, test, extra=60.0)
            records = []
            for tst in cfg.dynamic_tests:  # two releases where stiction is drawn
                tr_, _ = simulate_dynamic(cfg, tst)
                tt_ = np.arange(int(tst.duration * cfg.fps)) / cfg.fps
                records.append((tst, tt_, tr_(tt_)[0] + rng.normal(0, 1e-6, tt_.shape)))
            t0 = time.perf_counter()
            S = identify_static(pts, cfg.lever)
            k_use, f0_use = S.plate_stiffness, S.threshold_force

            def ident(k_, f0_):
                return [identify_dynamic(tt_, dd_, stiffness=k_, threshold_force=f0_, load_before=tst.load_before,
                                         load_after=tst.load_after, cubic_stiffness=S.cubic_stiffness,
                                         static_rest_force=S.max_rest_force, static_stick_slip=S.stick_slip)
                        for tst, tt_, dd_ in records]
            Rs = ident(k_use, f0_use)
            # as shoerig identify does (pipeline.identify_tracks)
            dec = stiffness_from_decays(Rs, [tst.load_after for tst, _, _ in records], S)
            if dec is not None:
                k_use, f0_use = dec.stiffness, dec.threshold_force
                Rs = ident(k_use, f0_use)
            R = Rs[0]
            dt = time.perf_counter() - t0
            s = cfg.shoe
            fn = math.sqrt((s.stiffness + 3 * s.cubic_stiffness * R.rest_deflection**2) / s.equivalent_mass) / (2 * math.pi)
            tt = np.arange(0, test.duration + 60, 1e-3)
            td = decay_time(tt, long(tt)[0], test.t_change, long.final_state[0])
            p = R.selected.params
            row = {"seed": seed, "effects": "+".join(cfg.effects), "named": "+".join(R.selected.effects),
                   "ok": tuple(R.selected.effects) == cfg.effects,
                   "k_err_%": 100 * (k_use / s.stiffness - 1),
                   "k_from": "decay centres" if k_use != S.plate_stiffness else "static",
                   "records": len(records),
                   "fn_err_%": 100 * (R.natural_frequency / fn - 1),
                   "Fc_err_%": 100 * (p["coulomb_friction_N"] / s.coulomb_friction - 1) if "coulomb_friction_N" in p else None,
                   "c_err_%": 100 * (p["viscous_damping_N_s_per_m"] / s.viscous_damping - 1)
                   if "viscous_damping_N_s_per_m" in p else None,
                   "decay_err_s": R.decay_time_selected - td if np.isfinite(td) else None,
                   "seconds": dt}
            rows.append(row)
            print(json.dumps(row), flush=True)
    return rows


def stiction_sweep(seeds):
    """Stiction over many seeds: naming, the break-away interval, the static slope's error in sigmas."""
    rows = []
    for seed in seeds:
        cfg = draw_config(seed, ["stiction"])
        rng = np.random.RandomState(seed)
        pts = _static_points(cfg, rng)
        S = identify_static(pts, cfg.lever)
        Rs = []
        for test in cfg.dynamic_tests:  # the rig films two releases when stiction is drawn
            traj, _ = simulate_dynamic(cfg, test)
            t = np.arange(int(round(test.duration * cfg.fps))) / cfg.fps
            d = traj(t)[0] + rng.normal(0, 1e-6, t.shape)
            Rs.append(identify_dynamic(t, d, stiffness=S.plate_stiffness, threshold_force=S.threshold_force,
                                       load_before=test.load_before, load_after=test.load_after,
                                       cubic_stiffness=S.cubic_stiffness, static_rest_force=S.max_rest_force,
                                       static_stick_slip=S.stick_slip))
        R = Rs[0]
        dec = stiffness_from_decays(Rs, [t.load_after for t in cfg.dynamic_tests], S)
        s = cfg.shoe
        iv = R.selected.params.get("stiction_force_N_interval")
        row = {"seed": seed, "named": all(tuple(r.selected.effects) == cfg.effects for r in Rs),
               "interval": iv, "breakaway_N": s.breakaway_force,
               "interval_holds_truth": bool(iv is not None and iv[0] <= s.breakaway_force <= iv[1]),
               "k_err_%": 100 * (S.plate_stiffness / s.stiffness - 1),
               "k_err_sigmas": (S.plate_stiffness - s.stiffness) / S.plate_stiffness_stderr,
               "stick_slip": S.stick_slip,
               "k_decays_err_%": None if dec is None else 100 * (dec.stiffness / s.stiffness - 1),
               "F0_decays_err_N": None if dec is None else dec.threshold_force - s.threshold_force}
        rows.append(row)
        print(json.dumps(row), flush=True)
    print(json.dumps({"named": sum(r["named"] for r in rows), "interval": sum(r["interval_holds_truth"] for r in rows),
                      "within_2_sigma": sum(abs(r["k_err_sigmas"]) < 2 for r in rows),
                      "within_3_sigma": sum(abs(r["k_err_sigmas"]) < 3 for r in rows),
                      "k_decays_within_0.5%": sum(r["k_decays_err_%"] is not None and abs(r["k_decays_err_%"]) < 0.5
                                                  for r in rows),
                      "k_decays_max_abs_err_%": max((abs(r["k_decays_err_%"]) for r in rows
                                                     if r["k_decays_err_%"] is not None), default=None),
                      "of": len(rows)}))
    return rows


def paper_video():
    cfg = preset("paper")
    with tempfile.TemporaryDirectory() as tmp:
        truth = make_campaign(cfg, Path(tmp) / "c", progress=False)
        camp = load_campaign(Path(tmp) / "c")
        cal = calibrate_campaign(camp)
        maps = cal.plate_maps()
        st = {r.index: track_video(r.video, cal, maps=maps) for r in camp.static}
        dy = {r.name: track_video(r.video, cal, maps=maps) for r in camp.dynamic}
        t0 = time.perf_counter()
        ident = identify_tracks(camp, st, dy)
        dt = time.perf_counter() - t0
    d = ident["dynamic"][0]
    out = {"identification_seconds_tracking_excluded": dt,
           "truth": {"k": truth["shoegear"]["plate_stiffness_N_per_m"], "Fc": truth["shoegear"]["friction_force_N"],
                     "c": truth["parameters"]["viscous_damping_N_s_per_m"],
                     "fn": truth["dynamic"][0]["natural_frequency_Hz"], "decay": truth["dynamic"][0]["decay_time_s"],
                     "m": truth["shoegear"]["equivalent_mass_kg"]},
           "static": {k: ident["static"][k] for k in ("plate_stiffness_N_per_m", "spring_stiffness_N_per_m",
                                                      "threshold_force_N", "friction_force_N")},
           "table2": ident["static"]["table2"],
           "dynamic": {k: d[k] for k in ("oscillation_frequency_Hz", "periods_s", "natural_frequency_Hz",
                                         "decay_time_s", "decay_time_measured_s", "equivalent_mass_kg", "gain")},
           "baseline": {k: d["baseline"][k] for k in ("rms_residual_mm", "decay_time_s")} |
                       {"c": d["baseline"]["parameters"]["viscous_damping_N_s_per_m"]},
           "selected": {"effects": d["selected"]["effects"], "rms_residual_mm": d["selected"]["rms_residual_mm"],
                        "parameters": d["selected"]["parameters"]},
           "published": d.get("published"), "diagnosis": d["diagnosis"]}
    print(json.dumps(out, indent=1))
    return out


def main(argv=None):
    p = argparse.ArgumentParser()
    p.add_argument("--seeds", type=int, nargs="*", default=[1, 2, 3])
    p.add_argument("--out", default=None)
    p.add_argument("--stiction-seeds", type=int, nargs=2, metavar=("FIRST", "LAST"), default=None,
                   help="only the stiction sweep over seeds FIRST..LAST")
    a = p.parse_args(argv)
    if a.stiction_seeds:
        rows = stiction_sweep(range(a.stiction_seeds[0], a.stiction_seeds[1] + 1))
        if a.out:
            Path(a.out).write_text(json.dumps({"stiction": rows}, indent=1))
        return 0
    rows = noise_free(a.seeds)
    paper = paper_video()
    if a.out:
        Path(a.out).write_text(json.dumps({"noise_free": rows, "paper_video": paper}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

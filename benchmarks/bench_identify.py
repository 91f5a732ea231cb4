"""Benchmark: naming, false positives, parameter errors, detectability and time (issue #12).

Part 1, confusion over every effect set: for each of the 40 physically
meaningful sets (drawn as the virtual rig draws them) and each seed, the rig's
three records (large release, small release, upward step) and 12 static
records, as tracks with a realistic *correlated* camera error (AR(1) 0.6 µm at
0.9 per frame, 0.5 µm drift, 0.6 µm position-dependent lens residual, 0.25 µm
quantisation, 1e-4 scale error shared by the campaign:
tests/_synthetic_tracks.py), identified jointly as ``shoerig identify`` does
(:func:`shoerig.identify.records.identify_records`).

Part 2, detectability: each effect's magnitude scanned on a rig with viscous
damping (Coulomb friction for the viscous scan), at the paper's noise.

Part 3, through video (render, calibrate, track, identify): the ``paper``
preset and a few uniform random draws, with the time tracking included.

Run by hand (1 process; a part at a time if you like):

    python benchmarks/bench_identify.py --confusion 5 --out benchmarks/results_identify.json
    python benchmarks/bench_identify.py --confusion 2 --protocol random --out benchmarks/results_identify_protocols.json
    python benchmarks/bench_identify.py --detectability --video 3 --out benchmarks/results_identify_video.json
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

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from _synthetic_tracks import campaign_tracks, expected_effects  # noqa: E402

from shoerig.identify.records import identify_records  # noqa: E402
from shoerig.rig.virtual import ALL_EFFECT_SETS, DynamicTest, draw_config  # noqa: E402
from shoerig.shoegear import EFFECTS  # noqa: E402

DURATIONS = (5.0, 4.0, 4.0)


def _row(cfg, out, truth, seconds, exp=None):
    s = cfg.shoe
    sel = out["selection"]
    exp = expected_effects(cfg, truth) if exp is None else exp
    named = tuple(sel["effects"])
    d0 = out["dynamic"][0]
    d_rest = d0["rest_deflection_mm"] * 1e-3
    fn = math.sqrt((s.stiffness + 3 * s.cubic_stiffness * d_rest**2) / s.equivalent_mass) / (2 * math.pi)
    p = d0["selected"]["parameters"]
    return {"seed": cfg.seed, "effects": "+".join(cfg.effects), "expected": "+".join(exp), "named": "+".join(named),
            "ok": named == tuple(exp),
            "false_positives": [e for e in named if e not in exp],
            "missed": [e for e in exp if e not in named],
            "negligible": [(n["effect"], n["value"], n["bound"]) for n in sel["negligible"]],
            "unexplained": sel["unexplained"],
            "k_err_%": 100 * (out["static"]["plate_stiffness_N_per_m"] / s.stiffness - 1),
            "fn_err_%": 100 * (d0["natural_frequency_Hz"] / fn - 1),
            "Fc_err_%": 100 * (p["coulomb_friction_N"] / s.coulomb_friction - 1)
            if "coulomb_friction_N" in p and s.coulomb_friction > 0 else None,
            "c_err_%": 100 * (p["viscous_damping_N_s_per_m"] / s.viscous_damping - 1)
            if "viscous_damping_N_s_per_m" in p and s.viscous_damping > 0 else None,
            "seconds": seconds}


def baseline_identify(pkg_dir):
    """``identify_records`` of another copy of the package (a directory ``…/shoerig_base`` holding an
    older ``shoerig`` tree under that name), for timings against a baseline in the same run."""
    import importlib
    sys.path.insert(0, str(Path(pkg_dir).resolve().parent))
    mod = importlib.import_module(Path(pkg_dir).name + ".identify.records")
    return mod.identify_records


def _timed(fn, camp, st, dy):
    t0 = time.perf_counter()
    try:
        out = fn(camp, st, dy)
        return out, time.perf_counter() - t0, None
    except Exception as e:  # noqa: BLE001 - a failure is a result
        return None, time.perf_counter() - t0, f"{type(e).__name__}: {e}"


def confusion(n_seeds, out_rows, level=1.0, offset=0, baseline=None, baseline_every=0, protocol="fixed"):
    """``baseline``: another ``identify_records`` run on the same tracks, right after this one, for
    the first draw of every ``baseline_every``-th set (its named set and time in ``row["baseline"]``).
    ``protocol``: :func:`~shoerig.rig.virtual.draw_config`'s (``"random"``: each campaign its own
    records, at their own lengths)."""
    for j, eff in enumerate(ALL_EFFECT_SETS):
        for i in range(offset, offset + n_seeds):
            seed = 1000 + 37 * j + i
            cfg = draw_config(seed, eff, protocol=protocol)
            camp, st, dy, truth = campaign_tracks(cfg, seed, level=level,
                                                  durations=DURATIONS if protocol == "fixed" else None)
            t0 = time.perf_counter()
            try:
                out = identify_records(camp, st, dy)
                row = _row(cfg, out, truth, time.perf_counter() - t0)
                if baseline is not None and baseline_every and j % baseline_every == 0 and i == offset:
                    bout, bsec, berr = _timed(baseline, camp, st, dy)
                    row["baseline"] = {"seconds": bsec, "error": berr,
                                       "named": "+".join(bout["selection"]["effects"]) if bout else "",
                                       "ok": bool(bout) and tuple(bout["selection"]["effects"]) == tuple(
                                           row["expected"].split("+"))}
            except Exception as e:  # a failure is a result here: counted, not hidden
                row = {"seed": seed, "effects": "+".join(cfg.effects), "expected": "+".join(expected_effects(cfg, truth)),
                       "named": "", "ok": False, "false_positives": [], "missed": list(expected_effects(cfg, truth)),
                       "negligible": [], "unexplained": [], "k_err_%": None, "fn_err_%": None, "Fc_err_%": None,
                       "c_err_%": None, "seconds": time.perf_counter() - t0, "error": f"{type(e).__name__}: {e}"}
            out_rows.append(row)
            print(json.dumps(row), flush=True)


#: detectability scans: effect -> (base set, Shoegear field, magnitudes [SI])
SCANS = {
    "coulomb_friction": (("viscous_damping", "coulomb_friction"), "coulomb_friction", [0.01, 0.03, 0.06, 0.1, 0.2]),
    "viscous_damping": (("viscous_damping", "coulomb_friction"), "viscous_damping", [0.01, 0.03, 0.1, 0.3, 1.0]),
    "quadratic_damping": (("viscous_damping", "quadratic_damping"), "quadratic_damping", [0.1, 0.3, 1.0, 3.0, 10.0]),
    "cubic_stiffness": (("viscous_damping", "cubic_stiffness"), "cubic_stiffness", [3.0, 10.0, 30.0, 100.0, 300.0, 1000.0]),
    "stiction": (("coulomb_friction", "stiction"), "stiction_force", [1.05, 1.2, 1.5, 2.0]),  # x Fc
    "end_stop": (("viscous_damping", "end_stop"), "restitution", [0.02, 0.05, 0.1, 0.2]),
}


def detectability(out_rows, seeds=(501, 502)):
    for effect, (eff, field, mags) in SCANS.items():
        for seed in seeds:
            for m in mags:
                cfg0 = draw_config(seed, eff)
                v = m * cfg0.shoe.coulomb_friction if effect == "stiction" else m
                cfg = draw_config(seed, eff, magnitudes={field: v})
                t0 = time.perf_counter()
                try:
                    camp, st, dy, truth = campaign_tracks(cfg, seed, durations=DURATIONS)
                    t0 = time.perf_counter()
                    out = identify_records(camp, st, dy)
                    row = _row(cfg, out, truth, time.perf_counter() - t0)
                except Exception as e:  # a failure is a result here: counted, not hidden
                    row = {"seed": seed, "effects": "+".join(cfg.effects), "named": "", "ok": False,
                           "false_positives": [], "negligible": [], "seconds": time.perf_counter() - t0,
                           "error": f"{type(e).__name__}: {e}"}
                row.update(scan=effect, magnitude=v, named_effect=effect in row["named"].split("+"))
                out_rows.append(row)
                print(json.dumps(row), flush=True)


def detectability_summary(rows):
    """Per scanned effect and rig: the smallest magnitude named, the largest not named, and every
    campaign named with an effect its rig does not have (a wrong name, never acceptable)."""
    out = {}
    for effect in SCANS:
        for seed in sorted({r["seed"] for r in rows if r["scan"] == effect}):
            rs = sorted((r for r in rows if r["scan"] == effect and r["seed"] == seed), key=lambda r: r["magnitude"])
            named = [r["magnitude"] for r in rs if r["named_effect"]]
            out[f"{effect}@{seed}"] = {
                "smallest_named": min(named) if named else None,
                "largest_not_named": max((r["magnitude"] for r in rs if not r["named_effect"]), default=None),
                "negligible_below": [r["magnitude"] for r in rs if not r["named_effect"]
                                     and effect in [n[0] for n in r["negligible"]]],
                "wrong_names": [(r["magnitude"], r["false_positives"]) for r in rs if r["false_positives"]],
                "errors": [(r["magnitude"], r["error"]) for r in rs if "error" in r]}
    return out


def video(n_draws, out_rows, look=None):
    """Through the whole chain; the rig's records shortened to 4/3/3 s to bound the rendering."""
    from shoerig.campaign import load_campaign
    from shoerig.pipeline import identify_campaign
    from shoerig.rig.virtual import make_campaign, preset

    cfgs = [preset("paper")] + [draw_config(700 + i) for i in range(n_draws)]
    for cfg in cfgs:
        if not cfg.paper_rig:
            cfg = cfg.with_(dynamic_tests=tuple(DynamicTest(t.name, t.load_before, t.load_after, t_change=0.5,
                                                            duration=dur)
                                                for t, dur in zip(cfg.dynamic_tests, (4.0, 3.0, 3.0))))
        if look is not None:
            cfg = cfg.with_(look=look)
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            truth = make_campaign(cfg, Path(tmp) / "c", progress=False)
            t_render = time.perf_counter() - t0
            camp = load_campaign(Path(tmp) / "c")
            t0 = time.perf_counter()
            ident, _, _ = identify_campaign(camp)
            dt = time.perf_counter() - t0
        exp = list(cfg.effects)
        if "end_stop" in exp and not any(r["impacts"] for r in truth["dynamic"]):
            exp.remove("end_stop")
        row = _row(cfg, ident, truth["dynamic"], dt, exp=tuple(exp))
        row.update(video=True, render_seconds=t_render, paper_rig=cfg.paper_rig,
                   published="published" in ident["dynamic"][0])
        out_rows.append(row)
        print(json.dumps(row), flush=True)


def summary(rows):
    """Named exactly, false positives per effect (over the campaigns without it), worst errors, time."""
    out = {"campaigns": len(rows), "named_exactly": sum(r["ok"] for r in rows)}
    fp = {}
    for e in EFFECTS:
        without = [r for r in rows if e not in r["expected"].split("+")]
        fp[e] = {"false_positives": sum(e in r["false_positives"] for r in without), "of": len(without)}
    out["false_positives"] = fp
    out["missed"] = {e: sum(e in r["missed"] for r in rows) for e in EFFECTS}
    for key in ("k_err_%", "fn_err_%", "Fc_err_%", "c_err_%"):
        vals = [abs(r[key]) for r in rows if r[key] is not None]
        out[f"max_abs_{key}"] = max(vals) if vals else None
        out[f"median_abs_{key}"] = float(np.median(vals)) if vals else None
    out["seconds_mean"] = float(np.mean([r["seconds"] for r in rows]))
    out["seconds_max"] = float(np.max([r["seconds"] for r in rows]))
    out["unexplained_campaigns"] = sum(bool(r["unexplained"]) for r in rows)
    out["seconds_median"] = float(np.median([r["seconds"] for r in rows]))
    b = [r for r in rows if "baseline" in r]
    if b:
        out["baseline"] = {"campaigns": len(b), "named_exactly": sum(r["baseline"]["ok"] for r in b),
                           "named_exactly_here": sum(r["ok"] for r in b),
                           "seconds_mean": float(np.mean([r["baseline"]["seconds"] for r in b])),
                           "seconds_mean_here": float(np.mean([r["seconds"] for r in b])),
                           "seconds_max": float(np.max([r["baseline"]["seconds"] for r in b])),
                           "seconds_max_here": float(np.max([r["seconds"] for r in b]))}
    return out


def main(argv=None):
    p = argparse.ArgumentParser()
    p.add_argument("--confusion", type=int, default=0, metavar="SEEDS", help="seeds per effect set")
    p.add_argument("--seed-offset", type=int, default=0, help="first seed index per set (runs in parts)")
    p.add_argument("--protocol", choices=("fixed", "random"), default="fixed",
                   help="the rig's three records, or each campaign's own drawn records (random_protocol)")
    p.add_argument("--detectability", action="store_true")
    p.add_argument("--video", type=int, default=-1, metavar="DRAWS",
                   help="the paper preset and DRAWS random draws through video")
    p.add_argument("--baseline-pkg", default=None, metavar="DIR",
                   help="a copy of an older shoerig package renamed DIR (e.g. /tmp/base/shoerig_base) run "
                        "on the same tracks for timings")
    p.add_argument("--baseline-every", type=int, default=2, help="baseline on the first draw of every Nth set")
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    res = {}
    if a.confusion:
        rows = []
        base = baseline_identify(a.baseline_pkg) if a.baseline_pkg else None
        # the compiled free response is built (or loaded from its cache) before any timing
        from shoerig.shoegear import Shoegear, free_response
        free_response(Shoegear(1.0, 300.0, 100.0), 110.0, 0.1, 0.0, np.linspace(0, 1, 50))
        if base is not None:
            fr = sys.modules[Path(a.baseline_pkg).name + ".shoegear"]
            fr.free_response(fr.Shoegear(1.0, 300.0, 100.0), 110.0, 0.1, 0.0, np.linspace(0, 1, 50))
        confusion(a.confusion, rows, offset=a.seed_offset, baseline=base, baseline_every=a.baseline_every,
                  protocol=a.protocol)
        res["confusion"] = rows
        res["confusion_summary"] = summary(rows)
        print(json.dumps(res["confusion_summary"], indent=1), flush=True)
    if a.detectability:
        rows = []
        detectability(rows)
        res["detectability"] = rows
        res["detectability_summary"] = detectability_summary(rows)
        print(json.dumps(res["detectability_summary"], indent=1), flush=True)
    if a.video >= 0:
        rows = []
        video(a.video, rows)
        res["video"] = rows
        res["video_summary"] = summary(rows)
        print(json.dumps(res["video_summary"], indent=1), flush=True)
    if a.out:
        Path(a.out).write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

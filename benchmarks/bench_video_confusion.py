"""Confusion over every effect set through video: render, calibrate, track, identify (issue #12 item 8).

For each of the virtual rig's 40 effect sets and each draw, a rig with random
parameters (``draw_config(seed, effects)``) filmed with a random look of the
vision issue (``random_look(seed, envelope=True)``: polarity, arm and stroke,
tilt, paint near the marker, textures, light, noise, JPEG), written as a
campaign, then ``identify_campaign`` on it exactly as ``shoerig identify``
runs (tracking included in the time). Rows are appended to a JSON-lines file
as campaigns finish, so an interrupted run resumes where it stopped.

    python benchmarks/bench_video_confusion.py --draws 1 --workers 2 --out benchmarks/results_video_confusion.jsonl
    # or render first (slow, no identification code involved), identify later:
    python benchmarks/bench_video_confusion.py --draws 1 --render-only --campaigns /tmp/vc --out x
    python benchmarks/bench_video_confusion.py --draws 1 --campaigns /tmp/vc --out benchmarks/results_video_confusion.jsonl

Expected = the hidden set, less a stop the plate never met (the rig's truth
says whether it did). The summary (``--summary``) prints the table's numbers.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

SEED0 = 5000


def _seed(j: int, i: int) -> int:
    return SEED0 + 41 * j + i


def _render(j: int, i: int, folder: Path):
    """The campaign of set j, draw i in ``folder`` (rendered unless already there); its config, truth, seconds."""
    from shoerig.io import read_json
    from shoerig.rig.looks import random_look
    from shoerig.rig.virtual import ALL_EFFECT_SETS, draw_config, make_campaign

    seed = _seed(j, i)
    cfg = draw_config(seed, ALL_EFFECT_SETS[j]).with_(look=random_look(seed, envelope=True))
    stamp = folder.parent / f"{folder.name}.render_seconds"
    if (folder / "truth.json").is_file():
        return cfg, read_json(folder / "truth.json"), float(stamp.read_text()) if stamp.is_file() else None
    t0 = time.perf_counter()
    truth = make_campaign(cfg, folder, progress=False)   # written atomically: whole or not at all
    seconds = time.perf_counter() - t0
    stamp.write_text(f"{seconds:.3f}")
    return cfg, truth, seconds


def campaign_row(job):
    """Render one campaign (or take it from ``--campaigns``) and identify it; a failure is a result."""
    j, i, keep, render_only = job
    from bench_identify import _row

    from shoerig.campaign import load_campaign
    from shoerig.pipeline import identify_campaign

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(keep) / f"set{j:02d}_draw{i}" if keep else Path(tmp) / "c"
        cfg, truth, t_render = _render(j, i, folder)
        if render_only:
            return {"set_index": j, "draw": i, "render_seconds": t_render, "rendered_only": True}
        exp = [e for e in cfg.effects
               if e != "end_stop" or any(r.get("impacts") for r in truth["dynamic"])]
        t0 = time.perf_counter()
        try:
            ident = identify_campaign(load_campaign(folder)).to_json()
            row = _row(cfg, ident, truth["dynamic"], time.perf_counter() - t0, exp=tuple(exp))
        except Exception as e:  # noqa: BLE001 - the failure is the result
            row = {"seed": cfg.seed, "effects": "+".join(cfg.effects), "expected": "+".join(exp), "named": "",
                   "ok": False, "false_positives": [], "missed": exp, "seconds": time.perf_counter() - t0,
                   "error": f"{type(e).__name__}: {e}"}
    row.update(set_index=j, draw=i, look=cfg.look.name, render_seconds=t_render, video=True)
    return row


def summary(rows) -> dict:
    from shoerig.shoegear import EFFECTS

    n = len(rows)
    ok = sum(r["ok"] for r in rows)
    fp = {}
    for e in EFFECTS:
        lacking = [r for r in rows if e not in r["expected"].split("+")]
        fp[e] = [sum(e in r.get("false_positives", []) for r in lacking), len(lacking)]
    def q(key):
        v = sorted(abs(r[key]) for r in rows if r["ok"] and r.get(key) is not None)
        return {"median": v[len(v) // 2], "worst": v[-1], "n": len(v)} if v else None
    secs = [r["seconds"] for r in rows]
    return {"campaigns": n, "named_exactly": ok, "false_positives": fp,
            "k_err_%": q("k_err_%"), "fn_err_%": q("fn_err_%"), "Fc_err_%": q("Fc_err_%"),
            "identify_seconds_mean": sum(secs) / max(n, 1), "identify_seconds_worst": max(secs, default=None),
            "render_seconds_mean": (sum(r["render_seconds"] for r in rows if r["render_seconds"])
                                    / max(sum(1 for r in rows if r["render_seconds"]), 1)),
            "errors": [r["seed"] for r in rows if "error" in r],
            "misses": [(r["expected"], r["named"]) for r in rows if not r["ok"]]}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--draws", type=int, default=1, help="draws of each of the 40 sets")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", type=Path, required=True, help="JSON-lines file (appended; resumed)")
    p.add_argument("--summary", action="store_true", help="only summarise --out")
    p.add_argument("--campaigns", type=Path, help="keep the rendered campaigns here (and reuse those already there)")
    p.add_argument("--render-only", action="store_true", help="only render into --campaigns")
    p.add_argument("--sets", help="comma-separated set indices (default: all 40)")
    p.add_argument("--first-draw", type=int, default=0, help="first draw index to run (draws before it are skipped)")
    a = p.parse_args(argv)
    if a.render_only and not a.campaigns:
        p.error("--render-only needs --campaigns")
    from shoerig.rig.virtual import ALL_EFFECT_SETS

    sets = [int(x) for x in a.sets.split(",")] if a.sets else list(range(len(ALL_EFFECT_SETS)))
    draws = range(a.first_draw, a.draws)

    done = []
    if a.out.exists():
        done = [json.loads(line) for line in a.out.read_text().splitlines() if line.strip()]
    if a.render_only:
        jobs = [(j, i, str(a.campaigns), True) for i in draws for j in sets]
        with ProcessPoolExecutor(max_workers=a.workers) as ex:
            for fu in as_completed([ex.submit(campaign_row, jb) for jb in jobs]):
                r = fu.result()
                print(f"set {r['set_index']:2d} draw {r['draw']}: "
                      + ("already there" if r["render_seconds"] is None else f"{r['render_seconds']:.0f} s"), flush=True)
        return 0
    if not a.summary:
        have = {(r["set_index"], r["draw"]) for r in done}
        jobs = [(j, i, str(a.campaigns) if a.campaigns else None, False)
                for i in draws for j in sets if (j, i) not in have]
        print(f"{len(jobs)} campaigns to run ({len(have)} already in {a.out})", flush=True)
        with ProcessPoolExecutor(max_workers=a.workers) as ex, a.out.open("a") as f:
            futs = [ex.submit(campaign_row, jb) for jb in jobs]
            for fu in as_completed(futs):
                row = fu.result()
                f.write(json.dumps(row) + "\n")
                f.flush()
                done.append(row)
                rs = "kept" if row["render_seconds"] is None else f"{row['render_seconds']:.0f} s"
                print(f"{len(done):4d} {'ok  ' if row['ok'] else 'MISS'} {row['expected']:60s} -> {row['named']}"
                      f"  (render {rs}, identify {row['seconds']:.1f} s)", flush=True)
    print(json.dumps(summary(done), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

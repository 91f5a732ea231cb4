"""Through-video confusion with the tracks cached: re-run the identification alone on rendered campaigns.

Each campaign of ``bench_video_confusion.py --campaigns DIR`` is calibrated and
tracked once (the tracks pickled in ``--tracks``), then identified from the
cache, so a change to the identification is measured on the same tracks in
seconds a campaign instead of re-tracking. Rows as ``bench_video_confusion.py``
(JSON lines); ``seconds`` is the identification's alone. Summarise with
``bench_video_confusion.py --summary --out OUT``. Run by hand:

    python benchmarks/bench_video_cached.py --campaigns /tmp/vc --tracks /tmp/tracks --draws 0,1 --out x.jsonl
"""

from __future__ import annotations

import argparse
import json
import pickle
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE.parent / "tests"))

from bench_identify import _row  # noqa: E402
from bench_video_confusion import _render  # noqa: E402


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--campaigns", type=Path, required=True, help="the rendered campaigns (setJJ_drawI)")
    p.add_argument("--tracks", type=Path, required=True, help="cache of the tracks (created if missing)")
    p.add_argument("--draws", default="0", help="comma-separated draw indices")
    p.add_argument("--sets", default=None, help="comma-separated set indices (default: all 40)")
    p.add_argument("--out", type=Path, required=True, help="JSON-lines file (overwritten)")
    p.add_argument("--track-only", action="store_true",
                   help="only fill the cache (no identification): the identification code can change meanwhile")
    a = p.parse_args(argv)
    import shoerig.pipeline as P
    from shoerig.campaign import load_campaign

    a.tracks.mkdir(parents=True, exist_ok=True)
    sets = [int(x) for x in a.sets.split(",")] if a.sets else range(40)
    with a.out.open("w") as fh:
        for i in (int(x) for x in a.draws.split(",")):
            for j in sets:
                folder = a.campaigns / f"set{j:02d}_draw{i}"
                if not (folder / "truth.json").is_file():
                    continue
                cfg, truth, t_render = _render(j, i, folder)
                exp = tuple(e for e in cfg.effects
                            if e != "end_stop" or any(r.get("impacts") for r in truth["dynamic"]))
                cache = a.tracks / f"{folder.name}.pkl"
                camp = load_campaign(folder)
                t0 = time.perf_counter()
                try:
                    if cache.is_file():
                        st, dy = pickle.loads(cache.read_bytes())
                    else:
                        st, dy, _ = P.track_campaign(camp, P.calibrate_campaign(camp))
                        cache.write_bytes(pickle.dumps((st, dy)))
                    t1 = time.perf_counter()
                    if a.track_only:
                        print(f"{j:3d} {i} tracked in {t1 - t0:.0f} s", flush=True)
                        continue
                    ident = P.identify_tracks(camp, st, dy)
                    row = _row(cfg, ident, truth["dynamic"], time.perf_counter() - t1, exp=exp)
                except Exception as e:  # noqa: BLE001 - the failure is the result
                    row = {"seed": cfg.seed, "effects": "+".join(cfg.effects), "expected": "+".join(exp),
                           "named": "", "ok": False, "false_positives": [], "missed": list(exp),
                           "seconds": time.perf_counter() - t0, "error": f"{type(e).__name__}: {e}"}
                row.update(set_index=j, draw=i, render_seconds=t_render, video=True)
                fh.write(json.dumps(row, default=float) + "\n")
                fh.flush()
                print(f"{j:3d} {i} {'ok  ' if row['ok'] else 'MISS'} {row['expected']} -> {row['named']}"
                      f" {row.get('error', '')}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

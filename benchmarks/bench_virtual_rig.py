"""Benchmark: making the ``paper`` virtual campaign (issue #2).

12 static records (20 frames each) and a 5 s, 100 fps, 800x600 dynamic
record, plus 14 calibration images and the plane image. Reports the wall
time and what dominates it (cProfile, cumulative time of the main stages).

Run by hand (not part of the test suite):

    python benchmarks/bench_virtual_rig.py
"""

from __future__ import annotations

import cProfile
import pstats
import sys
import tempfile
import time
from pathlib import Path

from shoerig.rig.virtual import make_campaign, preset

STAGES = {
    "shoegear physics (simulate)": ("shoegear.py", "simulate"),
    "frame rendering (PlateRenderer.radiance)": ("render.py", "radiance"),
    "sensor noise (sensor)": ("render.py", "sensor"),
    "JPEG encoding (MjpgAviWriter.write)": ("io.py", "write"),
    "calibration images (render_board_image)": ("render.py", "render_board_image"),
    "renderer set-up (PlateRenderer.__init__)": ("render.py", "__init__"),
}


def main():
    cfg = preset("paper")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "paper"
        prof = cProfile.Profile()
        t0 = time.perf_counter()
        prof.enable()
        make_campaign(cfg, out, progress=False)
        prof.disable()
        wall = time.perf_counter() - t0
        size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    st = pstats.Stats(prof)
    n_frames = cfg.static_frames * len(cfg.static_tests) + int(sum(t.duration for t in cfg.dynamic_tests) * cfg.fps)
    print(f"paper campaign: {len(cfg.static_tests)} static x {cfg.static_frames} frames + "
          f"{cfg.dynamic_tests[0].duration:g} s at {cfg.fps:g} fps ({n_frames} frames), "
          f"{cfg.n_calibration} calibration images")
    print(f"wall time: {wall:.1f} s   ({size / 1e6:.1f} MB written)")
    print("stage                                       cumulative s   share")
    for name, (fname, func) in STAGES.items():
        cum = sum(v[3] for k, v in st.stats.items() if k[0].endswith(fname) and k[2] == func)
        print(f"  {name:<42s} {cum:8.1f}   {100 * cum / wall:5.1f} %")
    return 0


if __name__ == "__main__":
    sys.exit(main())

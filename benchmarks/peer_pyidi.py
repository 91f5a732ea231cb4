"""Run pyidi's Lucas–Kanade on frames given as a .npy file (executed in pyidi's own venv).

pyidi needs opencv-contrib-python, which cannot share an environment with
shoerig's opencv-python-headless, so the benchmark calls this script with
another interpreter: ``python peer_pyidi.py FRAMES.npy POINTS.json OUT.json``.
POINTS.json: {"points": [[row, col], ...], "roi": [h, w]}. OUT.json gets the
displacements [px] (axis 0 = row, axis 1 = col) and the wall time of
get_displacements (frames already in memory: no decoding).
"""

import json
import sys
import tempfile
import time

import numpy as np
import pyidi

frames = np.load(sys.argv[1])
cfg = json.load(open(sys.argv[2]))
with tempfile.TemporaryDirectory() as root:
    video = pyidi.VideoReader(frames, root=root)
    lk = pyidi.LucasKanade(video)
    lk.set_points(np.array(cfg["points"], float))
    lk.configure(roi_size=tuple(cfg["roi"]), int_order=cfg.get("int_order", 3), verbose=0, show_pbar=False)
    t0 = time.perf_counter()
    d = lk.get_displacements(autosave=False) if "autosave" in lk.get_displacements.__code__.co_varnames \
        else lk.get_displacements()
    dt = time.perf_counter() - t0
json.dump({"displacements": np.asarray(d).tolist(), "seconds": dt, "pyidi": pyidi.__version__},
          open(sys.argv[3], "w"))

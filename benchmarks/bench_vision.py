"""Benchmark: tracking accuracy and speed against peers (issue #3).

For each imaging condition a virtual dynamic record (the paper's rig, a
140 N -> 130 N release) is rendered, the camera calibrated from its own
chessboard images, and the marker tracked by

- shoerig (``shoerig.pipeline.track_video``),
- OpenCV template matching (TM_CCOEFF_NORMED on a template cut from the first
  frame, parabolic sub-pixel peak), and
- pyidi's Lucas–Kanade (on an ROI around the marker), run in its own venv
  (``--pyidi-python``) because it needs opencv-contrib-python,

all mapped to the plate plane through the same calibration. Reported per
condition: RMS of y_mm against truth after removing a constant offset, the
scale error (slope of tracked vs true y minus one), and frames per second.
Also: the decode-only time of each video in the same run (tracking cost
ratio), and smoke tests on footage no one here rendered
(``../shared/external/pyidi_data``).

Run by hand:

    python benchmarks/bench_vision.py --pyidi-python /path/to/venv/bin/python
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from shoerig.campaign import load_campaign
from shoerig.io import FrameSource
from shoerig.pipeline import calibrate_campaign, track_video
from shoerig.rig.render import Imaging
from shoerig.rig.virtual import DEFAULT_CAMERA, DynamicTest, make_campaign, preset
from shoerig.vision.camera import CameraModel
from shoerig.vision.track import find_marker

HERE = Path(__file__).resolve().parent
PYIDI_DATA = HERE.parent.parent / "shared" / "external" / "pyidi_data"


def _camera(dist):
    return CameraModel(DEFAULT_CAMERA.camera_matrix, np.array(dist, float), DEFAULT_CAMERA.image_size)


CONDITIONS = [
    ("paper campaign (5 s, 100 fps)", {}, 5.0),
    ("noise: low (read 0.5 DN, 80 e-/DN)", {"imaging": Imaging(read_noise=0.5, gain=80.0)}, 2.0),
    ("noise: high (read 3 DN, 5 e-/DN)", {"imaging": Imaging(read_noise=3.0, gain=5.0)}, 2.0),
    ("blur: 8 ms exposure", {"imaging": Imaging(exposure=0.008)}, 2.0),
    ("distortion: none", {"camera": _camera([0, 0, 0, 0, 0])}, 2.0),
    ("distortion: strong (k1 -0.35, k2 0.4)", {"camera": _camera([-0.35, 0.4, 5e-4, -4e-4, 0])}, 2.0),
    ("flicker: 10 %", {"imaging": Imaging(flicker_amplitude=0.10)}, 2.0),
    ("frame rate: 50 fps", {"fps": 50.0}, 2.0),
    ("frame rate: 200 fps", {"fps": 200.0}, 2.0),
    # within a Lucas–Kanade ROI's reach: a 131 -> 130 N release, 3.8 mm ≈ 17 px
    ("small vibration (131 -> 130 N)", {"loads": (131.0, 130.0)}, 2.0),
]


def _errors(y_mm, truth_mm):
    ok = np.isfinite(y_mm)
    e = y_mm[ok] - truth_mm[ok]
    slope = np.polyfit(truth_mm[ok], y_mm[ok], 1)[0]
    return float(np.std(e)), float(slope - 1), float(np.max(np.abs(e - e.mean()))), int(ok.sum())


def _template_track(video, u0, v0, half):
    """OpenCV template matching with a parabolic sub-pixel peak on a video (decoded as it goes); (u, v) [px]."""
    return _template_frames(FrameSource(video), u0, v0, half)


def _pyidi(python, frames, points, roi, tmp, int_order=3):
    np.save(tmp / "frames.npy", frames)
    (tmp / "points.json").write_text(json.dumps({"points": points, "roi": roi, "int_order": int_order}))
    subprocess.run([python, str(HERE / "peer_pyidi.py"), str(tmp / "frames.npy"), str(tmp / "points.json"),
                    str(tmp / "out.json")], check=True, capture_output=True)
    out = json.loads((tmp / "out.json").read_text())
    return np.array(out["displacements"]), out["seconds"], out["pyidi"]


def run_conditions(python, only=None):
    rows = []
    for name, changes, duration in CONDITIONS:
        if only and only not in name:
            continue
        changes = dict(changes)
        before, after = changes.pop("loads", (140.0, 130.0))
        cfg = preset("paper").with_(
            static_tests=(), n_calibration=10,
            dynamic_tests=(DynamicTest("release", before, after, t_change=0.3, duration=duration),), **changes)
        with tempfile.TemporaryDirectory() as tmpd:
            tmp = Path(tmpd)
            truth = make_campaign(cfg, tmp / "c", progress=False)
            camp = load_campaign(tmp / "c")
            cal = calibrate_campaign(camp)
            video = camp.dynamic[0].video
            ty = np.array(truth["dynamic"][0]["frames"]["y_mm_exposure_mean"])
            n = len(ty)
            # decoding alone, in the same run
            t0 = time.perf_counter()
            cap = cv2.VideoCapture(str(video))
            while cap.read()[0]:
                pass
            t_dec = time.perf_counter() - t0
            maps = cal.plate_maps()
            t0 = time.perf_counter()
            res = track_video(video, cal, maps=maps)
            t_sr = time.perf_counter() - t0
            sr = _errors(res.y * 1e3, ty)
            # the same, on frames already in memory (as pyidi is timed)
            frames_mem = list(FrameSource(video))
            from shoerig.vision.track import track_frames
            t0 = time.perf_counter()
            track_frames(frames_mem, maps)
            t_mem = time.perf_counter() - t0
            # peers start from shoerig's detection of the marker in frame 0
            first = next(iter(FrameSource(video)))
            c = find_marker(first)
            half = c.half_length + 4
            t0 = time.perf_counter()
            tu, tv = _template_track(video, c.u, c.v, half)
            t_tm = time.perf_counter() - t0
            tm_y = cal.pixels_to_plate(np.column_stack([tu, tv]))[:, 1] * 1e3
            tm = _errors(tm_y, ty)
            py = None
            if python:
                frames = np.stack(list(FrameSource(video)))
                roi = int(2 * round(half) + 1)
                ui, vi = int(round(c.u)), int(round(c.v))
                d, t_py, ver = _pyidi(python, frames, [[vi, ui]], [roi, roi], tmp)
                pu = ui + d[0, :, 1]
                pv = vi + d[0, :, 0]
                py_y = cal.pixels_to_plate(np.column_stack([pu, pv]))[:, 1] * 1e3
                py = _errors(py_y, ty) + (n / t_py,)
        rows.append({"condition": name, "frames": n, "shoerig": sr + (n / t_sr,), "shoerig_in_memory_fps": n / t_mem,
                     "template": tm + (n / t_tm,),
                     "pyidi": py, "decode_fps": n / t_dec, "track_over_decode": t_sr / t_dec,
                     "calib_rms_px": cal.rms_reprojection_px})
        print(json.dumps(rows[-1]), flush=True)
    return rows


def smoke(python):
    """Footage no one here rendered."""
    out = {}
    if not PYIDI_DATA.exists():
        return out
    truth = np.load(PYIDI_DATA / "data_synthetic_generated.npy")[:, :10]
    with tempfile.TemporaryDirectory() as tmpd:
        tmp = Path(tmpd)
        (tmp / "syn").mkdir()
        for k in range(10):
            (tmp / "syn" / f"im_{k}.png").write_bytes((PYIDI_DATA / f"data_synthetic_img_{k}.png").read_bytes())
        res = track_video(tmp / "syn", None, roi=(20, 20, 30, 30), shape="any", polarity="dark")
        du, dv = res.x - res.x[0], res.y - res.y[0]
        out["synthetic_shoerig"] = {"rms_x_px": float(np.sqrt(np.mean((du - truth[1]) ** 2))),
                                    "rms_y_px": float(np.sqrt(np.mean((dv - truth[2]) ** 2))),
                                    "ratio_x": float(np.polyfit(truth[1], du, 1)[0])}
        if python:
            frames = np.stack([cv2.imread(str(PYIDI_DATA / f"data_synthetic_img_{k}.png"), -1) for k in range(10)])
            for order in (1, 3):
                d, _, _ = _pyidi(python, frames.astype(np.float64), [[35, 35]], [17, 17], tmp, int_order=order)
                out[f"synthetic_pyidi_int{order}"] = {
                    "rms_x_px": float(np.sqrt(np.mean((d[0, :, 1] - truth[1]) ** 2))),
                    "rms_y_px": float(np.sqrt(np.mean((d[0, :, 0] - truth[2]) ** 2)))}
        # the real Photron clip: 75 frames, 640x40, 8-bit (header in data_showcase.cih)
        raw = np.fromfile(PYIDI_DATA / "data_showcase.mraw", np.uint8).reshape(75, 40, 640)
        (tmp / "show").mkdir()
        for k, f in enumerate(raw):
            cv2.imwrite(str(tmp / "show" / f"f_{k:03d}.png"), f)
        roi = (300, 8, 40, 14)  # a stretch of the upper bright bar (rows 11-17)
        res = track_video(tmp / "show", None, roi=roi, shape="any", polarity="bright")
        ok = np.isfinite(res.y)
        out["showcase_shoerig"] = {"found": int(ok.sum()), "frames": len(res.y),
                                   "y_range_px": float(np.nanmax(res.y) - np.nanmin(res.y))}
        if python:
            d, _, _ = _pyidi(python, raw.astype(np.float64), [[int(round(res.y[0])), 320]], [11, 31], tmp)
            ys = res.y - res.y[0]
            yp = d[0, :, 0]
            out["showcase_vs_pyidi"] = {"rms_difference_px": float(np.sqrt(np.nanmean((ys - yp) ** 2))),
                                        "correlation": float(np.corrcoef(ys[ok], yp[ok])[0, 1]),
                                        "pyidi_y_range_px": float(np.ptp(yp))}
    print(json.dumps(out, indent=1))
    return out


# ------------------------------------------------------------------ looks
def _look_cases():
    """(factor, look, render options) for --looks: the test grid, the cases not yet at the
    bar, and random draws from the full family and from the stated envelope."""
    sys.path.insert(0, str(HERE.parent / "tests"))
    from test_looks import GRID, NOT_YET

    from shoerig.rig.looks import random_look

    cases = [(n, lk, dict(kw)) for n, lk, kw in GRID]
    cases += [(n, lk, dict(kw)) for n, (lk, kw, _) in NOT_YET.items()]
    cases += [(f"random in envelope, seed {s}", random_look(s, envelope=True), {}) for s in range(8)]
    cases += [(f"random, full family, seed {s}", random_look(s), {}) for s in range(8)]
    return cases


def _to_plate(maps, u, v):
    """Plate coordinates [m] of image points [px] by bilinear interpolation of the maps."""
    X, Y, _ = maps
    out = []
    for uu, vv in zip(u, v):
        if not (np.isfinite(uu) and np.isfinite(vv)):
            out.append((np.nan, np.nan))
            continue
        j, i = int(np.floor(uu)), int(np.floor(vv))
        fx, fy = uu - j, vv - i
        val = []
        for M in (X, Y):
            val.append((1 - fx) * (1 - fy) * M[i, j] + fx * (1 - fy) * M[i, j + 1]
                       + (1 - fx) * fy * M[i + 1, j] + fx * fy * M[i + 1, j + 1])
        out.append(tuple(val))
    return np.array(out)


def _template_frames(frames, u0, v0, half):
    """Template matching on an iterable of frames: the template is cut from the first frame at (u0, v0),
    each frame searched within 60 px of the last position, the peak refined by a parabola; (u, v) [px]."""
    half = int(round(half))
    us, vs = [], []
    tpl = None
    pos = np.array([u0, v0])

    def para(a, b, c):
        den = a - 2 * b + c
        return 0.0 if den == 0 else 0.5 * (a - c) / den

    for g in frames:
        if tpl is None:
            ui, vi = int(round(u0)), int(round(v0))
            tpl = g[vi - half:vi + half + 1, ui - half:ui + half + 1].copy()
            off = np.array([u0 - ui, v0 - vi])  # template centre's sub-pixel offset
        R = half + 60
        ui, vi = int(round(pos[0])), int(round(pos[1]))
        x0, y0 = max(0, ui - R), max(0, vi - R)
        win = g[y0:min(g.shape[0], vi + R + 1), x0:min(g.shape[1], ui + R + 1)]
        res = cv2.matchTemplate(win, tpl, cv2.TM_CCOEFF_NORMED)
        _, _, _, (mx, my) = cv2.minMaxLoc(res)
        dx = para(res[my, mx - 1], res[my, mx], res[my, mx + 1]) if 0 < mx < res.shape[1] - 1 else 0.0
        dy = para(res[my - 1, mx], res[my, mx], res[my + 1, mx]) if 0 < my < res.shape[0] - 1 else 0.0
        pos = np.array([x0 + mx + dx + half, y0 + my + dy + half]) + off
        us.append(pos[0])
        vs.append(pos[1])
    return np.array(us), np.array(vs)


def _look_errors(xy, truth):
    """(rms, worst frame, scale error, found) of plate positions [m] against truth [m]."""
    e = xy - truth
    ok = np.isfinite(e[:, 0])
    if ok.sum() < 3:
        return None, None, None, int(ok.sum())
    ec = e[ok] - e[ok].mean(0)
    d = np.sqrt((ec ** 2).sum(1))
    scale = np.polyfit(truth[ok, 1], xy[ok, 1], 1)[0] - 1
    return float(np.sqrt((d ** 2).mean())), float(d.max()), float(scale), int(ok.sum())


#: looks pyidi is run on (each call costs about a minute here: numba compiles in a fresh process)
PYIDI_LOOKS = {"paper", "dark on light", "tilt +30°", "ring crossing the arms", "ring + strong distortion (k1 -0.24)",
               "lighting gradient 40 %", "stroke 8 % of arm", "JPEG quality 50", "soft shadow across it"}


def run_looks(python, n_frames=12, only=None):
    """Accuracy and speed per look factor: shoerig, template matching, pyidi."""
    from shoerig.rig.looks import render_look_frames
    from shoerig.vision.track import track_frames

    rows = []
    for name, look, kw in _look_cases():
        if only and only not in name:
            continue
        travel = kw.pop("travel", 0.018)
        ds = np.linspace(0.0, travel, n_frames)
        frames, maps, truth = render_look_frames(look, ds, **kw)
        row = {"factor": name, "frames": n_frames, "arm_px": None}
        t0 = time.perf_counter()
        try:
            res = track_frames(frames, maps)
            t_sr = time.perf_counter() - t0
            sr = _look_errors(np.column_stack([res.x, res.y]), truth)
            row["shoerig"] = {"rms_um": sr[0] and sr[0] * 1e6, "worst_um": sr[1] and sr[1] * 1e6,
                              "scale_pct": sr[2] and sr[2] * 100, "found": sr[3], "fps": n_frames / t_sr}
        except LookupError as e:
            row["shoerig"] = {"error": str(e)[:120], "found": 0}
        # peers start from the true first position (they have no detector of their own)
        X, Y, _ = maps
        i, j = np.unravel_index(np.argmin((X - truth[0, 0]) ** 2 + (Y - truth[0, 1]) ** 2), X.shape)
        L_px = (look.half_length or 0.008) / math.sqrt(float(maps[2][i, j]))
        row["arm_px"] = L_px
        half = L_px + 4
        t0 = time.perf_counter()
        try:
            tu, tv = _template_frames(frames, float(j), float(i), half)
            t_tm = time.perf_counter() - t0
            tm = _look_errors(_to_plate(maps, tu, tv), truth)
            row["template"] = {"rms_um": tm[0] and tm[0] * 1e6, "worst_um": tm[1] and tm[1] * 1e6,
                               "scale_pct": tm[2] and tm[2] * 100, "fps": n_frames / t_tm}
        except Exception as e:  # the template leaves the frame
            row["template"] = {"error": str(e)[:80]}
        if python and name in PYIDI_LOOKS:
            with tempfile.TemporaryDirectory() as tmpd:
                roi = int(2 * round(half) + 1)
                try:
                    d, t_py, ver = _pyidi(python, np.stack(frames).astype(np.float64), [[int(i), int(j)]],
                                          [roi, roi], Path(tmpd))
                    py = _look_errors(_to_plate(maps, j + d[0, :, 1], i + d[0, :, 0]), truth)
                    row["pyidi"] = {"rms_um": py[0] and py[0] * 1e6, "worst_um": py[1] and py[1] * 1e6,
                                    "scale_pct": py[2] and py[2] * 100, "fps": n_frames / t_py}
                except Exception as e:
                    row["pyidi"] = {"error": str(e)[:80]}
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def speed_ratio(n=240):
    """Tracking time over decode time on one MJPG record of ``n`` frames at 800x600 (the rig's size).

    Also the ratios without the whole-frame detection of the first frame
    (``shoerig.vision.track.find_candidates``, timed where the tracker calls it
    and subtracted): a fixed start-up cost, not a per-frame one.
    """
    import shoerig.vision.track as track_mod
    from shoerig.rig.looks import PAPER, FrameWriter, render_look_frames

    det = [0.0, 0.0]   # wall, CPU of the detections in the current run [s]
    find = track_mod.find_candidates

    def timed_find(*a, **k):
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            return find(*a, **k)
        finally:
            det[0] += time.perf_counter() - t0
            det[1] += time.process_time() - c0

    # a decaying 2.12 Hz swing of ±25 mm (±110 px) about the frame centre
    ds = 0.025 * np.sin(2 * np.pi * 2.12 * np.arange(n) / 100.0) * np.exp(-np.arange(n) / 300)
    frames, maps, truth = render_look_frames(PAPER, ds, size=(800, 600))
    out = {}
    with tempfile.TemporaryDirectory() as tmpd:
        video = Path(tmpd) / "v.avi"
        with FrameWriter(video, 100.0, (800, 600), "mjpg", 85) as w:
            for f in frames:
                w.write(f)
        ratios, cpu, nodet = [], [], []
        track_mod.find_candidates = timed_find
        try:
            for _ in range(3):  # the machine is shared: best of three of each
                t0, c0 = time.perf_counter(), time.process_time()
                cap = cv2.VideoCapture(str(video))
                while cap.read()[0]:
                    pass
                t_dec, c_dec = time.perf_counter() - t0, time.process_time() - c0
                det[:] = [0.0, 0.0]
                t0, c0 = time.perf_counter(), time.process_time()
                res = track_video(video, None, maps=maps)
                t_tr, c_tr = time.perf_counter() - t0, time.process_time() - c0
                ratios.append((t_tr / t_dec, t_dec, t_tr))
                # CPU time of the whole process: tracking's includes its decoding thread
                cpu.append((c_tr / c_dec, c_dec, c_tr))
                nodet.append(((t_tr - det[0]) / t_dec, (c_tr - det[1]) / c_dec, det[0]))
        finally:
            track_mod.find_candidates = find
        r = min(ratios)
        rc = min(cpu)
        sr = _look_errors(np.column_stack([res.x, res.y]), truth)
        out = {"frames": n, "track_over_decode": r[0], "decode_s": r[1], "track_s": r[2],
               "all_ratios": [x[0] for x in ratios], "cpu_track_over_decode": rc[0], "cpu_decode_s": rc[1],
               "cpu_track_s": rc[2], "all_cpu_ratios": [x[0] for x in cpu],
               "rms_um": sr[0] * 1e6, "worst_um": sr[1] * 1e6,
               "track_over_decode_without_first_detection": min(x[0] for x in nodet),
               "cpu_track_over_decode_without_first_detection": min(x[1] for x in nodet),
               "first_detection_s": [x[2] for x in nodet]}
    print(json.dumps(out), flush=True)
    return out


def crlb_contrast(contrast_dn=10.0, read_noise=2.0):
    """Cramér–Rao bound of the centre for the low-contrast look, from the marker's own pixels.

    The look of ``tests/test_looks.py`` (paint ``contrast_dn`` [DN] above the
    plate, read noise ``read_noise`` [DN], no shot noise) rendered without
    noise, quantisation or flicker (the renderer's sensor replaced by its
    noise-free mean, ``brightness · radiance``) at the plate's rest and ±2 µm;
    the plate texture is left out (the bound is the marker's, the estimator
    uses only the marker). Fisher information about the centre's y from the
    pixels within 1.5 arm lengths of it, ``J = Σ (∂I/∂y)² / σ²`` with
    ``σ² = read_noise² + 1/12`` (quantisation); known levels and blur, so a
    lower bound for any unbiased estimator that does not know them. The
    marker is symmetric, so ``J_xx ≈ J_yy`` and the 2-D rms bound is
    ``√(2/J)``. Returns the bound per axis and 2-D [m].
    """
    from dataclasses import replace
    from unittest import mock

    import shoerig.rig.render as rr
    from shoerig.rig.looks import Look, render_look_frames

    look = replace(Look(name="grid"), marker_value=0.2 + contrast_dn / 245, read_noise=read_noise, gain=1e6,
                   plate_texture=0.0)
    h = 2e-6
    with mock.patch.object(rr, "sensor", lambda L, im, t, rng, ph=0.0: (im.brightness * L).astype(np.float64)):
        fr, maps, truth = render_look_frames(look, [-h, h, 0.0], imaging=Imaging(flicker_amplitude=0.0))
    dy = truth[1, 1] - truth[0, 1]
    dIdy = (fr[1] - fr[0]) / dy
    X, Y, _ = maps
    near = np.hypot(X - truth[2, 0], Y - truth[2, 1]) < 1.5 * 0.008
    J = float((dIdy[near] ** 2).sum()) / (read_noise ** 2 + 1.0 / 12.0)
    out = {"contrast_dn": contrast_dn, "read_noise_dn": read_noise, "crlb_per_axis_um": 1e6 / math.sqrt(J),
           "crlb_2d_rms_um": 1e6 * math.sqrt(2.0 / J),
           "pixels": int((np.abs(dIdy[near]) > 1e-3 * np.abs(dIdy[near]).max()).sum())}
    print(json.dumps(out), flush=True)
    return out


def looks_markdown(res):
    """The --looks results as the RESULTS.md table (one row per look factor)."""
    def f(v, fmt):
        return "—" if v is None else format(v, fmt)

    lines = ["| look factor | arm [px] | shoerig found | shoerig rms [µm] | worst frame [µm] | scale err [%] "
             "| template rms [µm] | template scale [%] | pyidi LK rms [µm] | pyidi scale [%] | fps shoerig "
             "| fps template | fps pyidi |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for r in res["looks"]:
        sr, tm, py = r["shoerig"], r.get("template", {}), r.get("pyidi") or {}
        lines.append(f"| {r['factor']} | {f(r['arm_px'], '.0f')} | {sr.get('found', 0)}/{r['frames']} "
                     f"| {f(sr.get('rms_um'), '.2f')} | {f(sr.get('worst_um'), '.2f')} | {f(sr.get('scale_pct'), '+.4f')} "
                     f"| {f(tm.get('rms_um'), '.1f')} | {f(tm.get('scale_pct'), '+.3f')} "
                     f"| {f(py.get('rms_um'), '.1f')} | {f(py.get('scale_pct'), '+.3f')} "
                     f"| {f(sr.get('fps'), '.0f')} | {f(tm.get('fps'), '.0f')} | {f(py.get('fps'), '.0f')} |")
    return "\n".join(lines)


def main(argv=None):
    from shoerig.vision.track import keep_heap

    keep_heap()  # as the command line does (shoerig.cli.main)
    p = argparse.ArgumentParser()
    p.add_argument("--pyidi-python", default=None, help="python of a venv with pyidi installed")
    p.add_argument("--only", default=None, help="run the conditions whose name contains this")
    p.add_argument("--looks", action="store_true",
                   help="accuracy per scene look factor (issue #11) and the track/decode ratio instead")
    p.add_argument("--speed", action="store_true",
                   help="only the track/decode ratio (wall and CPU) on a 240-frame 800x600 MJPG record")
    p.add_argument("--crlb", action="store_true",
                   help="only the Cramér–Rao bound of the 10 DN / 2 DN noise look (crlb_contrast)")
    p.add_argument("--out", default=None, help="write the results as JSON here")
    a = p.parse_args(argv)
    if a.crlb:
        crlb_contrast()
        return 0
    if a.speed:
        sp = speed_ratio()
        if a.out:
            Path(a.out).write_text(json.dumps({"speed": sp}, indent=1))
        return 0
    if a.looks:
        rows = run_looks(a.pyidi_python, only=a.only)
        sp = speed_ratio()
        if a.out:
            Path(a.out).write_text(json.dumps({"looks": rows, "speed": sp}, indent=1))
        print(looks_markdown({"looks": rows}))
        return 0
    rows = run_conditions(a.pyidi_python, a.only)
    sm = smoke(a.pyidi_python)
    if a.out:
        Path(a.out).write_text(json.dumps({"conditions": rows, "smoke": sm}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The camera's own motion, measured on the scenery and taken out of the track (shoerig.vision.steady).

The scenes are drawn here, independently of the virtual rig and of the module's bilinear samples:
the rig's background (a field of Gaussian spots and sharp-edged parts, brackets and bolt heads,
supersampled at any sub-pixel shift), a plate of its own spots that moves by tens of pixels, and a
'+' on the plate; the camera's shift moves all of it.
"""

import functools

import numpy as np

from shoerig.vision.steady import MIN_MOTION_PX, SceneryShift, camera_motion
from shoerig.vision.track import track_frames

H, W = 240, 320


def _spots(rng, n, x0, x1, y0, y1):
    return (rng.uniform(x0, x1, n), rng.uniform(y0, y1, n), rng.uniform(3.0, 9.0, n), rng.uniform(-45, 45, n))


def _field(xx, yy, spots):
    out = np.zeros_like(xx)
    for x, y, s, a in zip(*spots):
        out += a * np.exp(-((xx - x) ** 2 + (yy - y) ** 2) / (2 * s * s))
    return out


def _frame(du, dv, plate_dy, rng, bg, pl, parts):
    """One 8-bit frame: the scene seen by a camera shifted by (du, dv) [px], the plate moved down
    by plate_dy [px]; 4x4 samples a pixel at the plate's and the marker's edges."""
    ss = 4
    o = (np.arange(ss) + 0.5) / ss - 0.5
    yy, xx = np.mgrid[0:H, 0:W].astype(float)
    img = np.zeros((H, W))
    for oy in o:
        for ox in o:
            x, y = xx + ox - du, yy + oy - dv          # scene coordinates of the sample
            val = 120.0 + _field(x, y, bg)
            for bx, by, bw, bh, level in parts:      # the rig's brackets and bolt heads
                val = np.where((np.abs(x - bx) < bw) & (np.abs(y - by) < bh), level, val)
            py = y - plate_dy                          # plate coordinates
            on = (x > 120) & (x < 220) & (py > 40) & (py < 200)
            plate = 150.0 + _field(x, py, pl)
            plus = on & (((np.abs(x - 170) < 18) & (np.abs(py - 120) < 3))
                         | ((np.abs(x - 170) < 3) & (np.abs(py - 120) < 18)))
            val = np.where(on, plate, val)
            val = np.where(plus, 40.0, val)
            img += val
    img /= ss * ss
    img += rng.normal(0.0, 2.0, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


@functools.lru_cache(maxsize=None)
def _record(n, shake, seed=3):
    rng = np.random.default_rng(seed)
    bg = _spots(rng, 70, -10, W + 10, -10, H + 10)
    pl = _spots(rng, 25, 120, 220, 40, 200)
    parts = [(rng.uniform(10, 110) if k % 2 else rng.uniform(230, 310), rng.uniform(10, 230),
              rng.uniform(3, 14), rng.uniform(3, 14), rng.uniform(40, 220)) for k in range(14)]
    du = shake * np.sin(2 * np.pi * np.arange(n) / 17.0)
    dv = 0.8 * shake * np.cos(2 * np.pi * np.arange(n) / 23.0)
    plate = 15.0 * np.sin(2 * np.pi * np.arange(n) / 11.0)
    frames = [_frame(du[i], dv[i], plate[i], rng, bg, pl, parts) for i in range(n)]
    return frames, du, dv, plate


def test_the_camera_motion_is_measured_on_the_scenery_not_the_plate():
    frames, du, dv, _ = _record(24, shake=0.35)
    S = SceneryShift(frames[0])
    m = camera_motion(np.array([S.update(g) for g in frames]))
    assert m.applied, m.reason
    # against frame 0 (the reference pose); the plate's tiles, moving by up to 15 px, are left out.
    # 0.06 px (13 µm at 0.22 mm/px) is 1.5 times the standard error the result reports for itself
    # (0.038 px over 30 frames; measured 0.042 px); the camera's motion it takes out is 0.41 px rms
    eu, ev = m.du - (du - du.mean()), m.dv - (dv - dv.mean())   # (about the record's mean pose)
    assert float(np.sqrt(np.mean(eu ** 2 + ev ** 2))) < 0.06, (eu, ev)


def test_a_steady_camera_is_left_alone():
    frames, *_ = _record(24, shake=0.0)
    S = SceneryShift(frames[0])
    m = camera_motion(np.array([S.update(g) for g in frames]))
    assert not m.applied, m.reason
    assert m.rms_px < MIN_MOTION_PX


def test_the_track_is_corrected_for_the_camera_motion():
    yy, xx = np.mgrid[0:H, 0:W].astype(float)
    maps = (xx, -yy, np.ones_like(xx))   # "plate coordinates" = pixels, y up

    def err(shake, steady):
        frames, du, dv, plate = _record(24, shake=shake)
        tr = track_frames(frames, maps, steady=steady)
        assert np.all(np.isfinite(tr.y))
        # the marker's place, y up [px]: plate row 120 moved down by the plate, seen through the
        # camera's mean pose (the correction takes out the motion about the record's mean, not
        # about its first frame: a static record's mean stays where the shake averages it)
        truth = -(120.0 + plate + dv.mean())
        return float(np.sqrt(np.mean((tr.y - truth) ** 2)))

    still = err(0.0, True)               # the tracker's own error on this scene (0.094 px)
    assert err(0.0, False) == still      # a steady camera: nothing is changed
    shaken, corrected = err(0.35, False), err(0.35, True)
    # without the correction the track carries the camera's vertical motion (0.2 px rms about its
    # mean); with it, the tracker's error (on other sub-pixel phases than the still scene's) and the
    # correction's (under 0.06 px, the test above) add at worst
    assert shaken > 0.18, shaken
    assert corrected < still + 0.06, (corrected, still)


def test_the_scenery_is_what_stays_put_across_records():
    # the records' first frames, the plate at five loads: the tiles it covers in any of them are not
    # scenery; a view that is all plate (the hugged marker of test_marker_choice, a slow plate) would
    # otherwise read as a moving camera
    from shoerig.vision.steady import scenery_tiles

    rng = np.random.default_rng(9)
    bg = _spots(rng, 70, -10, W + 10, -10, H + 10)
    pl = _spots(rng, 25, 120, 220, 40, 200)
    parts = [(rng.uniform(10, 110) if k % 2 else rng.uniform(230, 310), rng.uniform(10, 230),
              rng.uniform(3, 14), rng.uniform(3, 14), rng.uniform(40, 220)) for k in range(14)]
    firsts = [_frame(0.0, 0.0, dy, rng, bg, pl, parts) for dy in (0.0, -30.0, -15.0, 15.0, 30.0)]
    keep = scenery_tiles(firsts)
    S = SceneryShift(firsts[0])
    cx = dict(zip(S.ids.tolist(), S.centres[:, 0]))
    on_plate = {i for i, x in cx.items() if 120 < x < 220}     # (centred on the plate's columns)
    clear = {i for i, x in cx.items() if x < 120 - 20 or x > 220 + 20}   # (clear of them by half a tile)
    assert keep and not (keep & on_plate), (keep, on_plate)
    assert len(keep & clear) >= 0.8 * len(clear), (keep, clear)
    assert scenery_tiles(firsts[:3]) is None                                # too few records to tell
    # a plate that moves little between records (under a pixel: its tiles fit every first frame)
    # is told from the scenery by moving apart from the median tile
    near = [_frame(0.0, 0.0, dy, rng, bg, pl, parts) for dy in (0.0, 0.5, -0.5, 1.0, -1.0)]
    # (the tiles wholly on the plate: one across its side edge, which this motion runs along, shows
    # that edge standing still)
    inside = {i for i, x in cx.items() if 140 < x < 200}
    assert inside and not (scenery_tiles(near) & inside), scenery_tiles(near) & inside
    # and the plate's path may be left out outright
    assert not (scenery_tiles(firsts, exclude=(0, 0, 160, H)) & {i for i, x in cx.items() if x < 160})


def test_each_records_mean_pose_is_referred_to_the_campaigns():
    # a camera that moved between records (or shakes slowly, so that each short record sits at its
    # own phase): every record still and steady within itself, its pose off the first record's by
    # up to 0.75 px. Each record's track is referred to the campaign's pose, not to its own mean
    # (independent campaign c6: 20-frame statics whose mean poses differed by up to 0.6 px, and a
    # release onto the stop fitted 62.8 µm off its rest there)
    from shoerig.vision.steady import scenery_tiles

    yy, xx = np.mgrid[0:H, 0:W].astype(float)
    maps = (xx, -yy, np.ones_like(xx))   # "plate coordinates" = pixels, y up
    rng = np.random.default_rng(9)
    bg = _spots(rng, 70, -10, W + 10, -10, H + 10)
    pl = _spots(rng, 25, 120, 220, 40, 200)
    parts = [(rng.uniform(10, 110) if k % 2 else rng.uniform(230, 310), rng.uniform(10, 230),
              rng.uniform(3, 14), rng.uniform(3, 14), rng.uniform(40, 220)) for k in range(14)]
    plate = (0.0, -30.0, -15.0, 15.0, 30.0)

    def campaign(ou, ov):
        recs = [[_frame(u, v, dy, rng, bg, pl, parts) for _ in range(5)] for u, v, dy in zip(ou, ov, plate)]
        sc = scenery_tiles([r[0] for r in recs])
        out = []
        for i, r in enumerate(recs):
            tr = track_frames(r, maps, steady=True, scenery=sc.at(i))
            raw = track_frames(r, maps)
            # the marker's place, y up [px], seen through the first record's pose
            out.append((float(np.mean(tr.y)) + 120.0 + plate[i] + ov[0], tr.camera,
                        float(np.mean(raw.y)) + 120.0 + plate[i] + ov[0]))
        return sc, out

    # (in quarter pixels: the scene's sharp-edged parts, 4 x 4 samples a pixel, are drawn at the
    # same place for any shift within a quarter of a pixel; 0.15 px read as 0.25-0.29 on them)
    ou, ov = (0.0, 0.25, 0.0, -0.25, 0.25), (0.25, 0.5, -0.25, 0.0, -0.5)
    sc, out = campaign(ou, ov)
    # each first frame's pose from the first one's, to three of the standard errors the poses
    # report for themselves (0.02-0.035 px here: 8 tiles of scenery, one frame, 2 DN of noise)
    for p, u, v in zip(sc.poses, ou, ov):
        assert abs(p[0] - (u - ou[0])) <= 3 * p[2] and abs(p[1] - (v - ov[0])) <= 3 * p[2], (p, u, v)
        assert p[2] < 0.04                                   # (and the poses are that precise)
    # every record's mean where the first record's pose puts it: 0.08 px is the pose's 0.04 and the
    # tracker's own error on this still scene (0.094 px a frame, test above, over 5 frames)
    errs = [e for e, *_ in out]
    assert max(abs(e) for e in errs) < 0.08, errs
    assert all(c.applied for _, c, _ in out[1:]), [c.reason for _, c, _ in out]
    assert not out[0][1].applied          # (the first record is the campaign's pose)
    # uncorrected, the records' means carry the poses, 0.25-0.75 px apart
    assert max(abs(r) for *_, r in out) > 0.6, [r for *_, r in out]
    # a camera that stayed put: no record is corrected
    _, still = campaign((0.0,) * 5, (0.0,) * 5)
    assert not any(c.applied for _, c, _ in still), [c.reason for _, c, _ in still]
    assert max(abs(e) for e, *_ in still) < 0.08

"""Tracking a grid of scene looks against the renderer's truth (issue #11).

Each case renders a few frames of the plate moving 18 mm (80 px) through a
small camera at the paper's scale (≈ 0.22 mm/px, the true camera: no
calibration error) and tracks them with no hint about the look. Errors are
the 2-D distance to the true centre after removing the mean (a constant
offset is not a tracking error: the plate frame's origin is arbitrary);
scale is the slope of tracked against true y, minus one.

The issue's bar: ≤ 5 µm rms and ≤ 0.05 % scale error on every look. Cases
the tracker does not meet yet are strict ``xfail`` with the measured number,
so that they fail the suite the day they pass (and are then promoted).
"""

import math
from dataclasses import replace

import numpy as np
import pytest

from shoerig.rig.looks import PAPER, Look, random_look, render_look_frames
from shoerig.vision.track import track_frames

L8 = 0.008          # the paper's arm half length [m]
PIX = 2.2e-4        # the paper's scale [m/px]
BAR_RMS = 5e-6      # the bar [m]
BAR_SCALE = 5e-4    # the bar [-]


def _track(look, n=6, travel=0.018, **kw):
    ds = np.linspace(0.0, travel, n)
    frames, maps, truth = render_look_frames(look, ds, **kw)
    res = track_frames(frames, maps)
    e = np.column_stack([res.x, res.y]) - truth
    ok = np.isfinite(e[:, 0])
    if not ok.any():
        return ok, math.inf, math.inf, res
    ec = e[ok] - e[ok].mean(0)
    rms = math.sqrt((ec ** 2).sum(1).mean()) if ok.sum() else math.inf
    scale = np.polyfit(truth[ok, 1], res.y[ok], 1)[0] - 1 if ok.sum() > 2 else math.inf
    return ok, rms, scale, res


B = Look(name="grid")
#: each factor at its extremes (name, look, render options)
GRID = [
    ("paper", PAPER, {}),
    ("dark on light", replace(B, polarity="dark", marker_value=0.1, plate_value=0.7), {}),
    ("tilt +30°", replace(B, tilt=math.radians(30)), {}),
    ("tilt -30°", replace(B, tilt=math.radians(-30)), {}),
    ("stroke 8 % of arm", replace(B, half_width=0.04 * L8), {}),
    ("stroke 40 % of arm", replace(B, half_width=0.2 * L8), {}),
    ("arm 12 px", replace(B, half_length=12 * PIX, half_width=0.2 * 12 * PIX), {}),
    # arms under 8 px: found by the image fit of blobs the masks' width test refuses, measured by
    # the fit of the whole '+' image (shoerig.vision.small; the profile fits measured no frame):
    # 1.26, 1.15 and 3.73 µm
    ("arm 5 px", replace(B, half_length=5 * PIX, half_width=0.2 * 5 * PIX), {}),
    ("arm 5 px tilted 28°", replace(B, half_length=5 * PIX, half_width=0.2 * 5 * PIX, tilt=0.5), {}),
    ("arm 6 px, dark, stroke 16 %", replace(B, polarity="dark", marker_value=0.1, plate_value=0.7,
                                            half_length=6 * PIX, half_width=0.08 * 6 * PIX), {}),
    # 1.6 px bars on 8 px arms: by the image fit (the profile fits: 17.4 µm); 1.44 µm
    ("arm 8 px, stroke 20 %", replace(B, half_length=8 * PIX, half_width=0.1 * 8 * PIX), {}),
    # thin bars on arms of 13-25 px: by the image fit (the profile fits' stations see a pixel of paint
    # across a bar: 22.7 µm), other paint weighed out by Tukey's biweight; 1.11 µm
    ("arm 16 px, stroke 8 %", replace(B, half_length=16 * PIX, half_width=0.04 * 16 * PIX), {}),
    # a ring of the bars' width crossing thin arms (a crosshair): 1 frame of 6 before (the
    # detector's three strongest crossing points were the ring's junctions); 3.04 µm
    ("arm 14 px, stroke 8 %, ring crossing the arms",
     replace(B, half_length=14 * PIX, half_width=0.04 * 14 * PIX, ring=(0.7 * 14 * PIX, 0.04 * 14 * PIX)), {}),
    # a box of 0.8 bar widths at the arm tips: 1333 µm before (a 16 px jump measured where the
    # box's edge meets a bar, a T: now refused by the arms' balance); 1.11 µm
    ("arm 16 px, stroke 8 %, box touching the arm tips",
     replace(B, half_length=16 * PIX, half_width=0.04 * 16 * PIX, box=(16 * PIX, 0.8 * 0.04 * 16 * PIX)), {}),
    # a ring and a box: 39.7 µm and 3 frames of 6 before (found from frame 3 on: the frames before
    # are now tracked back from there); 0.86 µm
    ("arm 20 px, stroke 8 %, ring and box",
     replace(B, half_length=20 * PIX, half_width=0.04 * 20 * PIX, ring=(0.85 * 20 * PIX, 0.6 * 0.04 * 20 * PIX),
             box=(1.05 * 20 * PIX, 0.6 * 0.04 * 20 * PIX)), {}),
    ("arm 150 px", replace(B, half_length=150 * PIX, half_width=0.15 * 150 * PIX),
     {"size": (400, 420), "travel": 0.004}),
    ("ring crossing the arms", replace(B, ring=(0.7 * L8, 0.6e-3)), {}),
    ("box touching the arm tips", replace(B, box=(L8, 0.5e-3)), {}),
    ("x, T, L and a bolt beside it", replace(B, distractors=True), {}),
    ("lighting gradient 40 %", replace(B, gradient=(0.4, 0.6)), {}),
    ("vignetting 0.5, high noise", replace(B, vignetting=0.5, read_noise=3.0, gain=5.0), {}),
    ("JPEG quality 50", replace(B, jpeg_quality=50, codec="mjpg"), {}),
    ("textured plate", replace(B, plate_texture=0.05, plate_noise=0.04), {}),
    ("ring + strong distortion (k1 -0.24)", replace(B, ring=(0.7 * L8, 0.6e-3)),
     {"focal": 600.0, "distance": 0.1333, "dist": (-0.24, 0, 0, 0, 0), "offset_px": (90, -60)}),
    # a 16 px jump before any velocity is known: followed by cross-correlation of the
    # last frame's neighbourhood, not by re-detection (which the line defeats); 3.1 µm
    ("line crossing an arm", replace(B, line=(0.5, 0.002, 0.5e-3)), {}),
    # the detector caps runs longer than the four arms' (the line's two rays); the
    # bins where the line enters a bar's band on one side are left out; 1.3 µm
    ("line through the crossing", replace(B, line=(0.5, 0.0, 0.5e-3)), {}),
    # clipped pixels censored: left out of the bars' profile fit (a clipped pixel
    # reads min(k·c, 1), not c: 10.9 µm with the edge integrals alone); 1.7 µm
    ("saturated paint", replace(B, brightness=400.0), {}),
    # the profile fit's levels are each 4 px station's own (a penumbra 3 mm wide runs
    # along the horizontal bar): 37 µm, 0.5 % with level planes alone; 1.5 µm
    ("soft shadow across it", replace(B, shadow=(0.5, 0.3, 0.001, 0.003)), {}),
    # the same (some pixels clip under it: light times one paint-to-plate ratio);
    # 6.4 µm, 0.08 % with level planes alone; 0.9 µm
    ("highlight", replace(B, highlight=(0.4, L8, 0.3 * L8, 0.2 * L8)), {}),
]

#: factors where the bar is not met yet: measured numbers (benchmarks/RESULTS.md)
NOT_YET = {
    "arm 13 px, stroke 20 %, a ring twice the bars' width": (
        replace(B, half_length=13 * PIX, half_width=0.1 * 13 * PIX, ring=(0.7 * 13 * PIX, 0.2 * 13 * PIX)), {},
        "a ring twice the bars' width leaves 1-3 px of each arm beyond it and 3 px inside: the image fit "
        "takes the ring for the bars (so the profile fits measure it), whose four slices a bar are "
        "pulled by the ring, 92-224 µm off in 4 of 6 frames; outside random_look's family "
        "(rings up to 1.2 bar widths)"),
    "contrast 10 DN at 2 DN noise": (replace(B, marker_value=0.2 + 10 / 245, read_noise=2.0, gain=1e6), {},
                                     "bar below the Cramér–Rao bound: 7.2 µm rms here (session 13); the bound from the marker's "
                                     "own pixels is 5.3 µm 2-D rms (3.8 µm per axis, bench_vision.py --crlb), so no "
                                     "unbiased estimator meets 5 µm (the profile fit is at 1.5x the bound)"),
}


@pytest.mark.parametrize("name,look,kw", GRID, ids=[g[0] for g in GRID])
def test_look_grid_meets_the_bar(name, look, kw):
    kw = dict(kw)
    travel = kw.pop("travel", 0.018)
    ok, rms, scale, res = _track(look, travel=travel, **kw)
    assert ok.all()                       # every frame shows the whole marker: none may be lost
    assert rms <= BAR_RMS                 # the bar: 5 µm rms at 0.22 mm/px
    if travel >= 0.01:                    # the scale is only resolved over a long travel
        assert abs(scale) <= BAR_SCALE    # the bar: 0.05 %


@pytest.mark.parametrize("name", list(NOT_YET))
def test_look_grid_not_yet(name):
    look, kw, reason = NOT_YET[name]
    ok, rms, scale, res = (None, math.inf, math.inf, None)
    try:
        ok, rms, scale, res = _track(look, **kw)
    except LookupError:
        pass
    if ok is not None and ok.all() and rms <= BAR_RMS and abs(scale) <= BAR_SCALE:
        pytest.fail(f"{name} now meets the bar ({rms * 1e6:.2f} µm): move it to GRID")
    pytest.xfail(reason)


#: random combinations of every factor inside the tracker's stated envelope
#: (shoerig.rig.looks.ENVELOPE); combined factors add up, so the tolerance is
#: looser than the bar: 10 µm, twice the bar (the benchmark's worst in-envelope
#: combination: 8 µm)
RANDOM_TOL = 10e-6
# seed 2 (a ring crossing the arms and a box, tilted 25°): measured since the level
# fits' spread is taken about the residuals' median (the ring covers a fifth of the
# level ring); 6.9 µm
# seed 4 (a box 0.2 mm beyond the arm tips under a 47 % lighting gradient): its last frame was lost
# (the bar-line fit refused the arm-end bins, the box's paint); measured since a frame the still-paint
# fit loses is measured again as smeared paint (these frames jump 3.6 mm): 4.81 µm rms
RANDOM_SEEDS = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15]
# seed 11 (a ring crossing the arms near their ends, a box 1.4 arms out): measured since
# the detector's thresholds are a ladder of offsets (3.8 µm); it was lost after its first frame
RANDOM_KNOWN_BAD = {}


@pytest.mark.parametrize("seed", RANDOM_SEEDS + sorted(RANDOM_KNOWN_BAD))
def test_random_looks(seed):
    look = random_look(seed, envelope=True)
    if seed in RANDOM_KNOWN_BAD:
        try:
            ok, rms, scale, res = _track(look)
        except LookupError:
            pytest.xfail(RANDOM_KNOWN_BAD[seed])
        if ok.all() and rms <= RANDOM_TOL:
            pytest.fail(f"seed {seed} now passes: move it to RANDOM_SEEDS")
        pytest.xfail(RANDOM_KNOWN_BAD[seed])
    ok, rms, scale, res = _track(look)
    assert ok.all()                       # inside the envelope every frame is found
    assert rms <= RANDOM_TOL              # see RANDOM_TOL
    assert abs(scale) <= 1e-3             # twice the bar: combined factors (measured ≤ 0.053 %)


def test_paper_look_renders_as_before():
    # the default look must not change the paper campaign: the renderer with
    # look=PAPER takes exactly the path it took before looks existed
    frames_a, _, _ = render_look_frames(PAPER, [0.0, 0.01], seed=3)
    frames_b, _, _ = render_look_frames(replace(PAPER), [0.0, 0.01], seed=3)
    assert all(np.array_equal(a, b) for a, b in zip(frames_a, frames_b))
    dark = replace(B, polarity="dark", marker_value=0.1, plate_value=0.7)
    frames_c, _, _ = render_look_frames(dark, [0.0, 0.01], seed=3)
    assert not np.array_equal(frames_a[0], frames_c[0])  # a look really changes the scene


def test_polarity_is_decided_per_record():
    from shoerig.vision.detect import find_candidates

    bright, _, _ = render_look_frames(PAPER, [0.0])
    dark, _, _ = render_look_frames(replace(B, polarity="dark", marker_value=0.1, plate_value=0.7), [0.0])
    assert find_candidates(bright[0])[0].polarity == "bright"
    assert find_candidates(dark[0])[0].polarity == "dark"


@pytest.mark.parametrize("polarity", ["bright", "dark"])
def test_a_marker_smeared_by_a_fast_plate_is_tracked(polarity):
    """A plate swinging 40 mm at 5 Hz (up to 0.63 m/s, 28 px a frame) through a 2 ms exposure at
    100 fps smears its thinnest bars (stroke 8 % of the arm: 3.3 px) over 6 px. Before the
    smeared-paint measurement the tracker lost 2 (bright) and 16 (dark) of the 40 frames, those
    of the fastest motion: the very frames that show an impact on the stop (issue #12's missed
    stops through video)."""
    fps, f, amp, shutter, k = 100.0, 5.0, 0.020, 0.2, 7
    t = np.arange(40) / fps
    sub = t[:, None] + (np.arange(k) / (k - 1) - 0.5)[None, :] * shutter / fps   # sub-exposure instants
    d = amp - amp * np.cos(2 * math.pi * f * sub)
    L = 0.0045
    look = replace(Look(name="smeared"), half_length=L, half_width=0.08 * L)
    if polarity == "dark":
        look = replace(look, polarity="dark", marker_value=0.1, plate_value=0.64)
    frames, maps, truth = render_look_frames(look, d, size=(288, 420), offset_px=(0.0, -80.0), seed=2)
    res = track_frames(frames, maps)
    assert np.all(res.quality >= 0.5)   # identification's MIN_QUALITY: every frame is used
    e = res.y - truth[:, 1]
    e = e - e.mean()
    # measured 1.95 / 4.45 µm rms, worst 4.8 / 19.6 µm (the smeared bars' centroid against the
    # exposure's mean centre; 3.3 px bars under 6 px of smear): twice that
    assert math.sqrt(np.mean(e ** 2)) < 10e-6
    assert np.max(np.abs(e)) < 40e-6


@pytest.mark.parametrize("polarity", ["bright", "dark"])
@pytest.mark.parametrize("stroke", [0.06, 0.045])
def test_thin_bars_smeared_by_a_fast_plate_are_tracked(polarity, stroke):
    """The plate of the test above with bars of 2.5 and 1.8 px (stroke 6 and 4.5 % of a 20.5 px arm),
    which the whole-image fit measures: smeared over 5.6 px, a third of the arm. Before that fit
    modelled the smear, the tracker kept 4-12 of these 40 frames (session 13)."""
    fps, f, amp, shutter, k = 100.0, 5.0, 0.020, 0.2, 7
    t = np.arange(40) / fps
    sub = t[:, None] + (np.arange(k) / (k - 1) - 0.5)[None, :] * shutter / fps
    d = amp - amp * np.cos(2 * math.pi * f * sub)
    L = 0.0045
    look = replace(Look(name="smeared"), half_length=L, half_width=stroke * L)
    if polarity == "dark":
        look = replace(look, polarity="dark", marker_value=0.1, plate_value=0.64)
    frames, maps, truth = render_look_frames(look, d, size=(288, 420), offset_px=(0.0, -80.0), seed=2)
    res = track_frames(frames, maps)
    good = res.quality >= 0.5
    # measured 40 of 40 in each case: two lost would still leave every swing's extremes
    assert good.sum() >= 38
    e = res.y[good] - truth[good, 1]
    e = e - e.mean()
    # measured 2.15-2.87 µm rms, worst 4.7-9.9 µm: twice that (the worst frames are at the
    # turnarounds, where the smear is uneven and a still fit may be kept)
    assert math.sqrt(np.mean(e ** 2)) < 6e-6
    assert np.max(np.abs(e)) < 20e-6


@pytest.mark.parametrize("polarity", ["bright", "dark"])
def test_an_accelerating_smear_is_measured_to_the_bar(polarity):
    """A 30 mm swing at 5 Hz through a 6 ms exposure at 100 fps: the plate moves up to 2.8 mm
    (13 px) while the shutter is open, and accelerates, so the smear is uneven. The bars' profile
    fit (a blurred edge) was then off by tens of µm (51 µm rms, worst 148 µm): a bar whose profile
    is blurred beyond the camera's own is measured by its edge integrals over a band widened by
    the smear its blur shows."""
    fps, f, amp, shutter, k = 100.0, 5.0, 0.015, 0.6, 7
    t = np.arange(40) / fps
    sub = t[:, None] + (np.arange(k) / (k - 1) - 0.5)[None, :] * shutter / fps
    d = amp - amp * np.cos(2 * math.pi * f * sub)
    look = PAPER if polarity == "bright" else replace(Look(name="g"), polarity="dark", marker_value=0.1,
                                                      plate_value=0.7)
    frames, maps, truth = render_look_frames(look, d, size=(288, 400), offset_px=(0.0, -60.0), seed=2)
    res = track_frames(frames, maps)
    assert np.all(res.quality >= 0.5)
    e = res.y - truth[:, 1]
    e = e - e.mean()
    assert math.sqrt(np.mean(e ** 2)) <= BAR_RMS   # the bar (measured 2.51 / 2.49 µm)
    assert np.max(np.abs(e)) < 15e-6               # measured 6.1 / 6.9 µm: twice that and more

"""Rule 7 across a campaign: the plate's path, the marker's angle along it, and a marker that the
lever turns past the detector's tilt limit.

The scenes are drawn here by code independent of the virtual rig's renderer (polygons filled at
8x and averaged down, a Gaussian blur, seeded noise), so nothing of the rig's look is assumed.
"""

import math

import cv2
import numpy as np
import pytest

from shoerig.pipeline import choose_markers, track_video
from shoerig.vision.detect import MAX_TILT, MarkerCandidate, find_candidates, on_path, plate_path

SS = 8  # supersampling of the drawings [-]


def _cross_poly(u, v, L, w, angle):
    """The two bars of a '+' at (u, v) [px], arm L, half width w, arms at ``angle`` [rad] from the
    image axes (image coordinates: u right, v down), as two rectangles' corners [px]."""
    c, s = math.cos(angle), math.sin(angle)
    out = []
    for a, b in ((L, w), (w, L)):
        pts = [(-a, -b), (a, -b), (a, b), (-a, b)]
        out.append([(u + x * c - y * s, v + x * s + y * c) for x, y in pts])
    return out


def _fill(hi, polys, value):
    """Fill polygons [px] into an 8x drawing ``hi``: low-resolution x is high-resolution
    (x + 0.5)·SS - 0.5 (pixel centres), with 4 bits of sub-pixel."""
    for p in polys:
        q = np.round(((np.array(p) + 0.5) * SS - 0.5) * 16).astype(np.int32)
        cv2.fillPoly(hi, [q], float(value), cv2.LINE_8, shift=4)


def _finish(hi, rng):
    """The 8x drawing averaged down, blurred (0.8 px) and given 2 DN of noise [uint8]."""
    img = cv2.resize(hi, (hi.shape[1] // SS, hi.shape[0] // SS), interpolation=cv2.INTER_AREA)
    img = cv2.GaussianBlur(img, (0, 0), 0.8)
    img += rng.normal(0.0, 2.0, img.shape).astype(np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _scene(marker_at, marker_angle, seed, size=(600, 800), L=18.0, w=2.6):
    """One frame [uint8]: a mid-grey textured plate, a bright '+' (the marker), a bright 'x' painted
    at 45° off the path, and three dark cross-head bolts on light discs (rig scenery)."""
    rng = np.random.default_rng(seed)
    H, W = size
    hi = np.full((H * SS, W * SS), 0.0, np.float32)

    _fill(hi, [[(0, 0), (W, 0), (W, H), (0, H)]], 90)
    _fill(hi, _cross_poly(120.0, 150.0, 20.0, 4.0, math.pi / 4), 190)            # an 'x' (a '+' at 45°)
    for bu, bv in ((700.0, 90.0), (70.0, 520.0), (690.0, 470.0)):
        cv2.circle(hi, (int((bu + 0.5) * SS), int((bv + 0.5) * SS)), 16 * SS, 200.0, -1)
        _fill(hi, _cross_poly(bu, bv, 10.0, 1.8, 0.0), 40)
    _fill(hi, _cross_poly(marker_at[0], marker_at[1], L, w, marker_angle), 200)
    return _finish(hi, rng)


def _path_pose(k, n):
    """Marker centre [px] and angle [rad] of record k of n: the plate moves down 340 px and turns
    from 28° to 44° (a marker painted at 28° on a lever that turns 16°)."""
    f = k / (n - 1)
    return (405.0 + 12.0 * math.sin(math.pi * f), 120.0 + 340.0 * f), math.radians(28.0 + 16.0 * f)


def test_the_path_keeps_to_the_choices_that_agree_and_predicts_the_angle():
    def c(u, v, ang, pol="bright", L=20.0):
        return MarkerCandidate(u, v, L, 3.0, ang, 400, 0.9, pol)

    on = [c(400.0 + 0.02 * v, v, math.radians(28.0 + 0.04 * (v - 100))) for v in range(100, 420, 40)]
    stray = c(650.0, 470.0, math.radians(31.0))   # a choice made on other paint in one record
    path = plate_path(on + [stray])
    # the stray choice does not tilt the line: every true place is inside, the stray one outside
    # (a least-squares line through all nine passes up to 78 px from the true places; two arms is
    # 40 px, so three of them would fall outside it)
    assert on_path(on + [stray], path) == on
    # the angle the lever gives at a place past the last choice (v = 470: 42.8°), to 0.5°: the
    # choices' angles lie on the line exactly
    assert math.degrees(path.angle_at(409.4, 470.0)) == pytest.approx(42.8, abs=0.5)
    assert path.angle_ok(c(409.4, 470.0, math.radians(42.0)))
    # 30° is 12.8° off the prediction there: not the marker (the tolerance is 6°)
    assert not path.angle_ok(c(409.4, 470.0, math.radians(30.0)))
    # folded angles: 46° is reported as -44°, still 3.2° from the prediction
    assert path.angle_ok(c(409.4, 470.0, math.radians(-44.0)))


def test_a_marker_turned_past_the_tilt_limit_is_found_along_its_path(tmp_path):
    n = 8
    videos, truth = [], []
    for k in range(n):
        at, ang = _path_pose(k, n)
        d = tmp_path / f"rec{k}"
        d.mkdir()
        cv2.imwrite(str(d / "frame_00000.png"), _scene(at, ang, seed=k))
        videos.append(d)
        truth.append((at, ang))
    # without the campaign, the last four records' marker (37.1°–44°) is not found: the whole-image
    # search accepts tilts up to 36° (a 'x' is a '+' at 45°)
    for k in range(4, n):
        g = cv2.imread(str(videos[k] / "frame_00000.png"), cv2.IMREAD_GRAYSCALE)
        (u, v), _ = truth[k]
        assert not any(math.hypot(c.u - u, c.v - v) < 5 for c in find_candidates(g, threads=False))
        assert math.degrees(truth[k][1]) > math.degrees(MAX_TILT)
    choices = choose_markers(videos)
    for k, v in enumerate(videos):
        c = choices[v]
        (u0, v0), ang = truth[k]
        assert c is not None, k
        # the detector's centre is good to a pixel or two (its ideal '+' is fitted on a mask)
        assert math.hypot(c.u - u0, c.v - v0) < 2.5, (k, c)
        # and its angle to about 2° (1° rays, the fit's plateau); -44° is 46° folded
        assert abs((math.degrees(c.angle - ang) + 45) % 90 - 45) < 3.0, (k, c)


def test_the_tracker_follows_a_marker_at_44_degrees_from_its_choice(tmp_path):
    # a record whose marker is at 44° in the image, moving 0.37 px a frame down and 0.11 px right:
    # measured from the choice (no search: the single-frame search does not find it), tracked to a
    # few hundredths of a pixel
    d = tmp_path / "rec"
    d.mkdir()
    (u0, v0), ang = _path_pose(7, 8)
    steps = [(u0 + 0.11 * i, v0 + 0.37 * i) for i in range(12)]
    for i, at in enumerate(steps):
        cv2.imwrite(str(d / f"frame_{i:05d}.png"), _scene(at, ang, seed=100 + i))
    g = cv2.imread(str(d / "frame_00000.png"), cv2.IMREAD_GRAYSCALE)
    start = [c for c in find_candidates(g, (u0 - 60, v0 - 60, 120, 120), polarity="bright", threads=False,
                                        max_tilt=math.pi / 4) if math.hypot(c.u - u0, c.v - v0) < 3][0]
    L = start.half_length
    win = (int(u0 - 2 * L), int(v0 - 2 * L), int(4 * L) + 1, int(4 * L) + 1)
    tr = track_video(d, None, roi=win, start=start, max_tilt=math.pi / 4)
    got = np.column_stack([tr.x, tr.y])
    want = np.array(steps)
    assert np.all(np.isfinite(got))
    err = np.hypot(*(got - want).T)
    # 2 DN noise on a 200/90 DN '+' with 18 px arms: the sub-pixel fits reach a few hundredths of
    # a pixel; 0.1 px is three times what the straight '+' of test_vision meets
    assert float(np.sqrt(np.mean(err ** 2))) < 0.1, err


def _ringed_scene(at, angle, seed, L=26.0, w=5.0, size=(240, 240)):
    """A dark '+' inside a dark ring through its arms' ends and a dark box about that [uint8]:
    nearly half the plate next to the arms is other paint."""
    rng = np.random.default_rng(seed)
    H, W = size
    hi = np.full((H * SS, W * SS), 170.0, np.float32)

    u, v = at
    cc = (int(round(((u + 0.5) * SS - 0.5) * 16)), int(round(((v + 0.5) * SS - 0.5) * 16)))
    c, s = math.cos(angle), math.sin(angle)
    for r in (1.3 * L, 1.3 * L - 3.0):   # the box: its outer square painted, its inner one plate again
        sq = [(u + x * c - y * s, v + x * s + y * c) for x, y in ((-r, -r), (r, -r), (r, r), (-r, r))]
        _fill(hi, [sq], 50.0 if r == 1.3 * L else 170.0)
    cv2.circle(hi, cc, int(round((L + 1.5) * SS * 16)), 50.0, int(3.0 * SS), cv2.LINE_8, shift=4)
    _fill(hi, _cross_poly(u, v, L, w, angle), 50.0)
    return _finish(hi, rng)


def test_a_marker_hugged_by_a_ring_and_a_box_is_measured_in_every_frame(tmp_path):
    # a ring through the arms' ends and a box about it put nearly half of the level ring around the
    # '+' on other paint; every frame is measured, at full quality (the first frame's coverage is
    # measured as the later ones': before, every frame after the first fell under quality 0.5 or
    # was lost, sets 0/7 and 18/5 of the video benchmark)
    d = tmp_path / "rec"
    d.mkdir()
    steps = [(118.3 + 0.15 * i, 121.6 + 0.3 * i) for i in range(8)]
    ang = 0.5
    for i, at in enumerate(steps):
        cv2.imwrite(str(d / f"frame_{i:05d}.png"), _ringed_scene(at, ang, seed=200 + i))
    # started from the marker as it is (the detector's arm, which the ring and the box can lengthen
    # by a few pixels, is not what this test is about)
    start = MarkerCandidate(steps[0][0], steps[0][1], 26.0, 5.0, ang, 0, 0.9, "dark")
    tr = track_video(d, None, roi=(60, 60, 120, 120), start=start)
    got = np.column_stack([tr.x, tr.y])
    assert np.all(np.isfinite(got)) and np.all(np.asarray(tr.quality) > 0.9), tr.quality
    err = np.hypot(*(got - np.array(steps)).T)
    # as the straight '+' above (0.1 px), on a larger, higher-contrast '+'
    assert float(np.sqrt(np.mean(err ** 2))) < 0.1, err


def test_a_small_marker_the_image_fit_cannot_measure_is_measured_by_its_bars(tmp_path):
    # a 12 px arm is measured by the fit of its whole image (arms under MEASURE_ARM_PX), which models
    # no other paint: in a ring and a box it measures nothing. Where the way the arm's length chose
    # measures nothing in the first frame, the tracker takes the other (set 17 of draw 6: a 12.6 px
    # arm, every frame of its step record lost before)
    from shoerig.pipeline import pixel_maps
    from shoerig.vision.small import MEASURE_ARM_PX
    from shoerig.vision.track import MarkerTracker, measure_plus

    L, w, ang = 12.0, 1.7, 0.5
    assert L < MEASURE_ARM_PX
    steps = [(118.3 + 0.15 * i, 121.6 + 0.3 * i) for i in range(5)]
    frames = [_ringed_scene(at, ang, seed=300 + i, L=L, w=w) for i, at in enumerate(steps)]
    X, Y, A = pixel_maps((240, 240))
    win = np.s_[60:180, 60:180]
    g = 255.0 - frames[0][win].astype(np.float32)
    assert measure_plus(g, X[win], Y[win], A[win], steps[0], ang, L, w, image=True, zero=255.0) is None
    tr = MarkerTracker(X, Y, A, roi=(60, 60, 120, 120), start=MarkerCandidate(*steps[0], L, w, ang, 0, 0.9, "dark"))
    got = [tr.update(f) for f in frames]
    assert tr.image is False and all(m is not None for m in got)
    err = [math.hypot(m.u - s[0], m.v - s[1]) for m, s in zip(got, steps)]
    # the profile fits on 3.4 px bars with 2 DN noise: within a tenth of a pixel, as above (0.15: the
    # ring crosses the band's ends on 12 px arms)
    assert max(err) < 0.15, err


def test_the_first_search_takes_only_what_the_campaign_accepts(tmp_path):
    # a record left to the tracker (rule 7 found nothing like the marker in its first frame) is
    # searched with rule 7's test: paint that fails it is not tracked, whatever it looks like alone
    from shoerig.pipeline import pixel_maps
    from shoerig.vision.track import track_frames

    (u0, v0), ang = _path_pose(2, 8)
    frames = [_scene((u0, v0 + 0.2 * i), ang, seed=400 + i) for i in range(12)]
    maps = pixel_maps((600, 800))
    box = (300, 100, 250, 300)
    near = lambda c: math.hypot(c.u - u0, c.v - v0) < 30   # noqa: E731  (where rule 7 would look)
    tr = track_frames(iter(frames), maps, roi=box, region=box, accept=near)
    assert abs(tr.x[0] - u0) < 0.2 and abs(tr.y[0] - v0) < 0.2
    with pytest.raises(LookupError, match="no '\\+' marker found in frames 0-9"):
        track_frames(iter(frames), maps, roi=box, region=box, accept=lambda c: not near(c))


def _boxed_scene(at, angle, seed, L=13.5, w=2.1, size=(320, 320), blur=0.8):
    """A dark '+' crossed by a thin dark ring at 0.74 of its arms and framed by a dark box 2 px
    beyond their ends (set 29 of the video benchmark's draw 11), on a light plate [uint8]."""
    rng = np.random.default_rng(seed)
    H, W = size
    hi = np.full((H * SS, W * SS), 150.0, np.float32)
    u, v = at
    c, s = math.cos(angle), math.sin(angle)
    for r, val in ((1.27 * L + 1.6, 25.0), (1.27 * L - 1.6, 150.0)):   # the box's outer and inner squares
        sq = [(u + x * c - y * s, v + x * s + y * c) for x, y in ((-r, -r), (r, -r), (r, r), (-r, r))]
        _fill(hi, [sq], val)
    cc = (int(round(((u + 0.5) * SS - 0.5) * 16)), int(round(((v + 0.5) * SS - 0.5) * 16)))
    cv2.circle(hi, cc, int(round(0.74 * L * SS * 16)), 25.0, int(2.2 * SS), cv2.LINE_8, shift=4)
    _fill(hi, _cross_poly(u, v, L, w, angle), 25.0)
    img = cv2.resize(hi, (W, H), interpolation=cv2.INTER_AREA)
    img = cv2.GaussianBlur(img, (0, 0), blur)
    img += rng.normal(0.0, 2.0, img.shape).astype(np.float32)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("angle_deg", [19.0, -6.0, 0.0])
def test_paint_touching_the_arms_ends_does_not_lengthen_them(angle_deg):
    # the box, 2 px beyond the arms' ends, is one blob with the '+' once smoothed and thresholded:
    # the rays along the arms ran on into it (arms read 20 px for 13.5) and the ideal '+' of that
    # length scored under MIN_SCORE, so the marker went unfound (set 29 of draw 11, exit 2). The
    # image along each arm still shows the gap: the arm is measured to where its paint ends.
    at, L = (160.3, 159.6), 13.5
    img = _boxed_scene(at, math.radians(angle_deg), seed=7)
    cands = [c for c in find_candidates(img) if c.polarity == "dark"]
    assert cands, "no dark '+' found"
    best = cands[0]
    # the crossing within a pixel (the detector's integer crossing points), the arm within 15 %
    # (the half-intensity point along a blurred arm end moves by about a pixel)
    assert math.hypot(best.u - at[0], best.v - at[1]) < 1.5, best
    assert abs(best.half_length / L - 1) < 0.15, best

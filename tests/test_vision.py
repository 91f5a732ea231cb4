"""Calibration and tracking against the virtual rig's truth and known shifts."""

import math

import cv2
import numpy as np
import pytest

from shoerig.campaign import load_campaign
from shoerig.cli import main
from shoerig.errors import ShoerigInputError
from shoerig.io import VideoSink
from shoerig.pipeline import calibrate_campaign, track_video
from shoerig.rig.render import Imaging, PlateRenderer, SceneGeometry
from shoerig.rig.virtual import DEFAULT_CAMERA
from shoerig.shoegear import Lever
from shoerig.vision.calibration import calibrate, calibration_from_json, calibration_to_json
from shoerig.vision.camera import CameraModel, pose_look_at, project_plane_points
from shoerig.vision.detect import find_candidates
from shoerig.vision.track import MarkerTracker, find_marker


@pytest.fixture(scope="module")
def calibrated(small_campaign):
    cfg, out, truth = small_campaign
    camp = load_campaign(out)
    return camp, calibrate_campaign(camp), truth


def _truth_camera(truth):
    c = truth["camera"]
    cam = CameraModel(np.array(c["camera_matrix"]), np.array(c["dist_coeffs"]), tuple(c["image_size"]))
    return cam, np.array(c["plate_plane_rvec"]), np.array(c["plate_plane_tvec_m"])


def test_calibration_recovers_the_virtual_camera(calibrated):
    camp, cal, truth = calibrated
    cam_t, rvec, tvec = _truth_camera(truth)
    assert cal.rms_reprojection_px < 0.1  # sub-pixel corners on anti-aliased renders
    assert all(p["used"] for p in cal.per_image)
    K, Kt = cal.camera.camera_matrix, cam_t.camera_matrix
    assert K[0, 0] == pytest.approx(Kt[0, 0], rel=0.005)  # 6 views: the 0.5 %
    # the plate frame: truth positions seen through the true camera map back to themselves
    fr = truth["dynamic"][0]["frames"]
    P = np.column_stack([fr["x_mm"], fr["y_mm"]]) * 1e-3
    px = project_plane_points(P, cam_t, rvec, tvec)
    back = cal.pixels_to_plate(px)
    err = (back - P) * 1e3
    assert np.max(np.abs(err - err.mean(0))) < 0.01        # mm: well under the 0.02 mm tracking budget
    slope = np.polyfit(P[:, 1], back[:, 1], 1)[0]
    assert abs(slope - 1) < 5e-4                           # scale: half the 0.1 %
    assert np.max(np.abs(err.mean(0))) < 0.05              # the origin is the grid centre, as in truth


def test_camera_json_round_trip(calibrated, tmp_path):
    camp, cal, truth = calibrated
    d = calibration_to_json(cal)
    for key in ("camera_matrix", "dist_coeffs", "rms_reprojection_px", "image_size", "plane", "mm_per_px"):
        assert key in d  # CONTRACT §3
    back = calibration_from_json(d)
    pts = np.array([[100.0, 200.0], [400.0, 300.0]])
    np.testing.assert_allclose(back.pixels_to_plate(pts), cal.pixels_to_plate(pts), atol=1e-12)
    assert d["mm_per_px"] == pytest.approx(truth["camera"]["mm_per_px"], rel=0.01)


def test_tracking_accuracy_on_a_virtual_record(calibrated):
    camp, cal, truth = calibrated
    rec = camp.dynamic[0]
    res = track_video(rec.video, cal, timestamps=rec.timestamps)
    fr = truth["dynamic"][0]["frames"]
    np.testing.assert_allclose(res.time, fr["time_s"], atol=1e-9)  # the timestamps file, not the fps
    hidden = np.array(fr["marker_hidden_fraction"])
    assert np.sum(hidden == 1.0) >= 5             # the occluder really hides it in some frames
    found = np.isfinite(res.y)
    assert not np.any(found & (hidden > 0.6))     # hidden frames are flagged, never filled in
    assert np.all(res.quality[~found] == 0)
    assert np.all(found[hidden == 0])             # everything visible is found
    ty = np.array(fr["y_mm_exposure_mean"])
    e = res.y[found] * 1e3 - ty[found]
    assert np.std(e) < 0.02                       # the RMS target [mm]
    slope = np.polyfit(ty[found], res.y[found] * 1e3, 1)[0]
    assert abs(slope - 1) < 1e-3                  # the 0.1 % scale target


def _flat_plus(shape=(160, 200), centre=(97.3, 81.6), L=30.0, w=6.0, angle=0.06):
    """A bright '+' on a dark ground, anti-aliased by 8x8 supersampling."""
    S = 8
    h, wd = shape
    vv, uu = np.mgrid[0:h * S, 0:wd * S]
    u = (uu + 0.5) / S - 0.5 - centre[0]
    v = (vv + 0.5) / S - 0.5 - centre[1]
    c, s = math.cos(angle), math.sin(angle)
    a, b = c * u + s * v, -s * u + c * v
    m = ((np.abs(a) <= L) & (np.abs(b) <= w)) | ((np.abs(a) <= w) & (np.abs(b) <= L))
    img = 40 + 170 * m.reshape(h, S, wd, S).mean(axis=(1, 3))
    return img


@pytest.mark.parametrize("shift", [(0.3, -0.45), (-0.77, 0.12), (0.5, 0.5)])
def test_subpixel_shift_is_recovered(shift):
    # the shift is imposed by rendering (8x8 supersampled) rather than by
    # fourier_shift: a hard-edged '+' is not band-limited, so a Fourier shift
    # adds Gibbs ringing that is not in any real image
    c0 = (97.3, 81.6)
    img = _flat_plus(centre=c0)
    shifted = _flat_plus(centre=(c0[0] + shift[0], c0[1] + shift[1]))
    h, w = img.shape
    vv, uu = np.mgrid[0:h, 0:w].astype(float)
    tr = MarkerTracker(uu, vv, np.ones_like(uu))  # "plane" = the image itself, in pixels
    rng = np.random.RandomState(7)
    meas = []
    for im in (img, shifted):
        noisy = np.clip(np.rint(im + rng.normal(0, 1.0, im.shape)), 0, 255).astype(np.uint8)
        tr.cand = None
        tr.pos = None
        meas.append(tr.update(noisy))
    d = np.array([meas[1].x - meas[0].x, meas[1].y - meas[0].y])
    # 1 DN noise on a 170 DN marker of ~2000 px: precision ~0.003 px
    np.testing.assert_allclose(d, shift, atol=0.01)


@pytest.mark.parametrize("shift", [(0.3, -0.45), (-0.77, 0.12)])
def test_subpixel_shift_is_recovered_with_saturated_paint(shift):
    # paint twice as bright as the sensor's range: every pixel more than ~half
    # covered reads 255 (min(k·c, 1) with k ≈ 2), so only the edges' unclipped
    # pixels say where the edges are (censored fit; the edge integrals of the
    # clipped coverage are off by 0.02 px here)
    c0 = (97.3, 81.6)
    h, w = 160, 200
    vv, uu = np.mgrid[0:h, 0:w].astype(float)
    tr = MarkerTracker(uu, vv, np.ones_like(uu))
    rng = np.random.RandomState(11)
    meas = []
    for c in (c0, (c0[0] + shift[0], c0[1] + shift[1])):
        im = 40 + 2.0 * 170 * (_flat_plus(centre=c) - 40) / 170
        noisy = np.clip(np.rint(im + rng.normal(0, 1.0, im.shape)), 0, 255).astype(np.uint8)
        assert (noisy == 255).mean() > 0.02   # the paint really is clipped
        tr.cand = None
        tr.pos = None
        meas.append(tr.update(noisy))
    d = np.array([meas[1].x - meas[0].x, meas[1].y - meas[0].y])
    # as for unclipped paint (1 DN noise, ~2000 px of edges): 0.01 px
    np.testing.assert_allclose(d, shift, atol=0.01)


def _bar_profile_image(light, n0=0.37, slope=0.01, w=4.1, blur=0.6, seed=5):
    """Pixels across one bar (pixel units): area-sampled, Gaussian blur (61-point quadrature), light times paint."""
    from shoerig.vision.track import _split_fraction

    t, n = [v.ravel() for v in np.meshgrid(np.arange(-30.0, 31.0), np.arange(-9.0, 10.0))]
    z, zw = np.polynomial.hermite_e.hermegauss(61)
    zw = zw / zw.sum()
    d = n - (n0 + slope * t)
    c = sum(wj * (_split_fraction(d + w + blur * zj, (1.0, 0.0)) - _split_fraction(d - w + blur * zj, (1.0, 0.0)))
            for zj, wj in zip(z, zw))
    y = light(t, n) * (0.25 + 0.7 * c) + np.random.RandomState(seed).normal(0, 0.002, t.size)
    return t, n, y


def test_bar_profile_fit_follows_a_penumbra_along_the_bar():
    from shoerig.vision.profile import fit_bar_profile

    # a shadow's penumbra (6 px wide, half the light) crossing the bar at 17°
    def pen(t, n):
        return 1.0 - 0.25 * (1.0 + np.tanh((n * math.cos(0.3) + t * math.sin(0.3) - 1.0) / 3.0))

    t, n, y = _bar_profile_image(pen)
    st = np.floor((t - t.min()) / 4.0).astype(int)
    one = np.ones_like(t)
    glob = fit_bar_profile(t, n, y, one, 0.0, 0.0, 4.0, (1.0, 0.0), 1.0)
    local = fit_bar_profile(t, n, y, one, 0.0, 0.0, 4.0, (1.0, 0.0), 1.0, stations=st)
    light = fit_bar_profile(t, n, y, one, 0.0, 0.0, 4.0, (1.0, 0.0), 1.0, stations=st, ratio=2.0)
    # 0.02 px: a station's light is linear across the bar, the penumbra's tanh is
    # not (measured 0.008 px; 0.002 noise on 0.7 contrast adds < 0.001 px)
    assert abs(local["n0"] - 0.37) < 0.02
    assert abs(light["n0"] - 0.37) < 0.02
    assert abs(glob["n0"] - 0.37) > 0.1   # one offset and contrast for the bar cannot follow it (0.29 px)
    t, n, y = _bar_profile_image(lambda t, n: np.ones_like(t))
    flat = fit_bar_profile(t, n, y, one, 0.0, 0.0, 4.0, (1.0, 0.0), 1.0)
    flat_light = fit_bar_profile(t, n, y, one, 0.0, 0.0, 4.0, (1.0, 0.0), 1.0, stations=st, ratio=2.0)
    # uniform light: the model is exact up to its 15-point blur quadrature against the
    # 61-point truth and the noise (measured 0.0002 px, 0.0003 px): 0.002 px
    assert abs(flat["n0"] - 0.37) < 0.002
    assert abs(flat_light["n0"] - 0.37) < 0.002
    assert abs(flat["blur"] - 0.6) < 0.005                    # the blur, measured (0.5999 px)
    assert abs(flat_light["contrast"] - 0.7 / 0.25) < 0.01    # the paint-to-plate ratio R = 2.8 (2.7976)


def test_marker_found_among_distractors_and_rejects_them():
    geom = SceneGeometry()
    pose = pose_look_at((0.01, 0.02, 0.40), (0.0, -0.004, 0.0), roll=0.01)
    r = PlateRenderer(DEFAULT_CAMERA, *pose, geom, Lever(), Imaging(), seed=5)
    rng = np.random.default_rng(0)
    for d in (0.0, 0.04, 0.08):
        img = r.frame([d], 0.0, rng)
        c = find_marker(img)
        p = r.marker_pixel(d)[0]
        assert c is not None and math.hypot(c.u - p[0], c.v - p[1]) < 1.0
    # without the marker (an occluder over the plate), nothing of the marker's size is
    # reported (as when re-acquiring it); what is '+'-like is only the screws' dark slots
    img = r.frame([0.04], 0.0, rng, occluders=((-0.2, -0.2, 0.035, 0.2),))
    assert find_marker(img, expected_half_length=c.half_length) is None
    assert all(k.polarity == "dark" and k.half_length < 0.5 * c.half_length for k in find_candidates(img))


def test_bad_inputs_give_clear_errors(calibrated, tmp_path, capsys):
    camp, cal, truth = calibrated
    cam_file = tmp_path / "camera.json"
    from shoerig.io import write_json
    write_json(cam_file, calibration_to_json(cal))
    junk = tmp_path / "junk.avi"
    junk.write_bytes(b"RIFF not really a video")
    assert main(["track", str(junk), "--camera", str(cam_file), "--quiet"]) == 2
    assert "not a video OpenCV can read" in capsys.readouterr().err
    blank = tmp_path / "blank.avi"
    with VideoSink(blank, 100, cal.camera.image_size) as s:
        for _ in range(12):
            s.write(np.full((cal.camera.image_size[1], cal.camera.image_size[0]), 90, np.uint8))
    assert main(["track", str(blank), "--camera", str(cam_file), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "blank.avi" in err and "no '+' marker" in err
    # a board that does not match inner_corners
    imgs = [cv2.imread(str(p), 0) for p in camp.camera.calibration_images]
    with pytest.raises(ShoerigInputError, match="only 0 of"):
        calibrate(imgs, (7, 5), 0.012, imgs[0], image_names=[p.name for p in camp.camera.calibration_images])
    with pytest.raises(ShoerigInputError, match="plane.png: no 9x6 board"):
        calibrate(imgs, (9, 6), 0.012, np.full_like(imgs[0], 128), plane_name="plane.png")


def test_cli_calibrate_and_track(small_campaign, tmp_path, capsys):
    cfg, out, truth = small_campaign
    cam = tmp_path / "camera.json"
    assert main(["calibrate", str(out), "--out", str(cam)]) == 0
    csv_path = tmp_path / "t.csv"
    rec = truth["static"][1]
    assert main(["track", str(out / rec["video"]), "--camera", str(cam), "--out", str(csv_path), "--quiet"]) == 0
    import pandas as pd
    df = pd.read_csv(csv_path)
    assert list(df.columns[:5]) == ["frame", "time_s", "x_mm", "y_mm", "quality"]
    assert df["y_mm"].mean() == pytest.approx(rec["y_mm"], abs=0.02)  # static record at its true height
    np.testing.assert_allclose(df["time_s"], np.arange(len(df)) / cfg.fps, atol=1e-6)


def test_candidates_that_stay_put_across_records_are_scenery():
    # rule 6: paint on the rig's frame stays at its pixel in every record, the plate's marker does not
    from shoerig.vision.detect import MarkerCandidate, not_scenery, select_marker

    def c(u, v, L=14.0, pol="dark", score=0.9):
        return MarkerCandidate(u, v, L, 3.0, 0.0, 100, score, pol)

    bolts = [c(714, 463), c(722, 104), c(70, 518)]
    marker = c(406, 122, 25.0, "bright", 0.86)
    others = [bolts + [c(406, 122 + 9 * k, 25.0, "bright")] for k in range(1, 4)]   # the plate lower each record
    assert not_scenery(bolts + [marker], others) == [marker]
    assert select_marker(not_scenery(bolts + [marker], others)) is marker
    assert not_scenery(bolts + [marker], [bolts + [marker]] * 3) == []              # nothing moved
    # missing from more than 10 % of the other records: it moved
    assert not_scenery(bolts, [bolts[:2]] * 2) == [bolts[2]]
    # missed in one record of twelve (noise, a passing arm): still scenery
    assert not_scenery(bolts + [marker], [bolts[:2] + [marker]] + others * 4) == [marker]
    # a plate resting at its stop in a few records' first frames still moved
    assert not_scenery([marker], [[marker]] * 3 + others * 3) == [marker]
    # within 2 px, the same polarity and an arm within 25 % is "the same thing in place"
    assert not_scenery([c(10, 10), c(50, 50)], [[c(11.5, 10), c(60, 50)]] * 2) == [c(50, 50)]
    assert not_scenery([c(10, 10), c(50, 50)], [[c(10, 10, pol="bright"), c(50, 50)]] * 2) == [c(10, 10)]
    assert not_scenery([c(10, 10), c(50, 50)], [[c(10, 10, 20.0), c(50, 50)]] * 2) == [c(10, 10)]
    assert not_scenery([marker], []) == [marker]                                     # no other record to ask
    assert not_scenery(bolts, [bolts]) == bolts                                      # one is too few to ask


def test_compiled_level_plane_matches_the_numpy_fit():
    # the level planes' robust fit (compiled, one pass a round) against the numpy
    # reference: a plane with a fifth of its pixels covered by other paint
    from shoerig.vision.track import _nb_robust_plane, _robust_fit

    rng = np.random.RandomState(3)
    dx, dy = rng.uniform(-0.01, 0.01, 800), rng.uniform(-0.01, 0.01, 800)
    g = 60.0 + 900.0 * dx - 400.0 * dy + rng.normal(0, 2.0, 800)
    g[:160] += 80.0
    g = g.astype(np.float32)
    idx = np.arange(3, 800, 2)
    p, sig, ok = _nb_robust_plane(dx, dy, g, idx, 1)
    ref_p, ref_sig = _robust_fit(np.stack((np.ones(idx.size), dx[idx], dy[idx])), g[idx], 1)
    assert ok
    np.testing.assert_allclose(p, ref_p, rtol=1e-9, atol=1e-9)
    assert sig == pytest.approx(ref_sig, rel=1e-9)
    assert abs(p[0] - 60.0) < 0.5 and sig < 3.0     # the paint left out: the plate's plane and noise


def test_small_spd_solves_match_lapack():
    # the hand-written Cholesky solves of the profile fit's 4x4 station systems
    from shoerig.vision.profile import _schur_sub, _spd_solve

    rng = np.random.RandomState(1)
    for n in (2, 4, 5, 6):
        J = rng.normal(size=(3 * n, n))
        M = J.T @ J + 1e-6 * np.eye(n)
        r = rng.normal(size=n)
        np.testing.assert_allclose(_spd_solve(M, r), np.linalg.solve(M, r), rtol=1e-9, atol=1e-12)
    A = M[:4, :4].copy()
    B = rng.normal(size=(4, 4))
    H = np.eye(4) * 50.0
    _schur_sub(A, B, H)
    np.testing.assert_allclose(H, np.eye(4) * 50.0 - B.T @ np.linalg.solve(A, B), rtol=1e-9, atol=1e-9)
    sing = np.zeros((2, 2))
    sing[0, 0] = 1.0      # not positive definite: LAPACK's LU decides (here: singular)
    with pytest.raises(Exception):
        _spd_solve(sing, np.ones(2))


def test_measure_plus_takes_a_window_or_its_pixel_list():
    # measure_plus on the window's 2-D views and on the same pixels as 1-D lists
    from shoerig.vision.track import measure_plus

    img = _flat_plus(centre=(97.3, 81.6)).astype(np.float32)
    h, w = img.shape
    vv, uu = np.mgrid[0:h, 0:w].astype(float)
    one = np.ones_like(uu)
    args = dict(width_ref=None, jacobian=np.eye(2))
    r2 = measure_plus(img, uu, vv, one, (97.0, 82.0), 0.06, 30.0, 6.0, **args)
    r1 = measure_plus(img.ravel(), uu.ravel(), vv.ravel(), one.ravel(), (97.0, 82.0), 0.06, 30.0, 6.0, **args)
    assert r2 is not None and r1 is not None
    assert (r1["x"], r1["y"]) == (r2["x"], r2["y"])
    assert abs(r2["x"] - 97.3) < 0.01 and abs(r2["y"] - 81.6) < 0.01


def _blob_scenes():
    """Smoothed first frames of three random looks and the paper's, and their blobs at every threshold."""
    from shoerig.rig.looks import PAPER, random_look, render_look_frames
    from shoerig.vision import detect as D

    for look in (PAPER, random_look(2), random_look(7, envelope=True), random_look(13)):
        g = render_look_frames(look, [0.0], size=(640, 480))[0][0]
        yield look, g, cv2.GaussianBlur(g, (5, 5), 1.0), D


def test_compiled_distance_transform_is_opencvs():
    # _plus_possible's chamfer transform must be OpenCV's to the bit, or its screen
    # could drop a blob the fit would keep: every blob up to the screened size
    checked = 0
    for _, _, blur, D in _blob_scenes():
        for pol in ("bright", "dark"):
            for bw in D._masks(blur, pol, D._noise(blur))[::3]:
                n, lab, st, _ = cv2.connectedComponentsWithStats(bw, connectivity=8)
                for k in range(1, n):
                    l, t, w, h = st[k, :4]
                    if max(w, h) > D._POSSIBLE_MAX_PX or w * h < 4:
                        continue
                    sub = np.zeros((h + 4, w + 4), np.uint8)
                    sub[2:-2, 2:-2] = lab[t:t + h, l:l + w] == k
                    assert np.array_equal(D._chamfer5(sub), cv2.distanceTransform(sub, cv2.DIST_L2, 5))
                    checked += 1
    assert checked > 1000


def test_histogram_noise_and_percentiles_are_numpys():
    # the detector's noise and range from histograms, equal to numpy's median and percentile
    for _, g, blur, D in _blob_scenes():
        for img in (blur, 255 - blur, g):
            assert D._percentiles_u8(img, (1, 99.9)) == list(np.percentile(img, (1, 99.9)))
        lap = cv2.Laplacian(blur, cv2.CV_32F)
        ref = 1.4826 * float(np.median(np.abs(lap - np.median(lap)))) / math.sqrt(20.0)
        assert D._noise(blur) == ref


def test_blob_screen_drops_only_what_the_fit_would_drop(monkeypatch):
    # the compiled screen (_plus_possible) and the compiled ray tests (_arms_kernel) change
    # nothing: with the screen passing every blob the candidates are the same, to the bit
    from shoerig.vision import detect as D

    for look, g, _, _ in _blob_scenes():
        fast = find_candidates(g, threads=False)
        with monkeypatch.context() as m:
            m.setattr(D, "_plus_possible", lambda lab, ids, *a: np.ones(ids.size, bool))
            slow = find_candidates(g, threads=False)
        assert fast == slow and fast, look.name
        assert find_candidates(g, threads=True) == fast    # the two polarities' threads: the same list


def test_more_blobs_than_16_bit_labels_hold(monkeypatch):
    # over 65535 blobs the 16-bit labelling raises and the 32-bit one takes over: the same
    # candidates (OpenCV's own overflow error, forced here: a real frame needs ~10^5 blobs
    # after the smoothing and closing, which no scene in the tests has)
    from shoerig.vision import detect as D

    _, g, _, _ = next(iter(_blob_scenes()))
    ref = find_candidates(g, threads=False)
    real = cv2.connectedComponentsWithStats
    calls = []

    def overflowing(img, connectivity=8, ltype=cv2.CV_32S):
        calls.append(ltype)
        if ltype == cv2.CV_16U:
            raise cv2.error("label type overflow")
        return real(img, connectivity=connectivity, ltype=ltype)

    monkeypatch.setattr(D.cv2, "connectedComponentsWithStats", overflowing)
    assert find_candidates(g, threads=False) == ref and ref
    assert calls.count(cv2.CV_32S) == calls.count(cv2.CV_16U) > 0


def test_rule_7_has_no_path_when_the_polarities_tie():
    # as many bright as dark choices mark no polarity: no path to go by (a tie once went to
    # whichever polarity the process's string hashing put first, and so did the choice)
    from shoerig.vision.detect import MarkerCandidate, on_path

    def c(u, v, pol, L=20.0):
        return MarkerCandidate(u, v, L, 3.0, 0.0, 400, 0.9, pol)

    marker = [c(400, 100 + 40 * k, "bright") for k in range(3)]
    assert on_path([c(400, 200, "bright"), c(400, 200, "dark")], marker) == [c(400, 200, "bright")]
    tied = marker[:2] + [c(700, 100, "dark"), c(700, 180, "dark")]
    assert on_path([c(400, 300, "bright"), c(700, 140, "dark")], tied) is None
    # a tie where only one polarity's choices move (the other's: paint in records that show
    # one scene): the moving one marks the path
    still = [c(700, 100, "dark"), c(700.5, 100.2, "dark")]
    assert on_path([c(400, 130, "bright"), c(700, 100, "dark")], marker[:2] + still) == [c(400, 130, "bright")]
    import os
    import subprocess
    import sys
    for seed in ("0", "1", "2", "3"):   # the same answer whatever the hash seed
        code = ("from shoerig.vision.detect import MarkerCandidate as M, on_path as o; "
                "c = lambda u, v, p: M(u, v, 20.0, 3.0, 0.0, 400, 0.9, p); "
                "print(o([c(400, 300, 'bright')], [c(400, 100, 'bright'), c(400, 140, 'bright'), "
                "c(700, 100, 'dark'), c(700, 180, 'dark')]))")
        out = subprocess.run([sys.executable, "-c", code], env={**os.environ, "PYTHONHASHSEED": seed},
                             capture_output=True, text=True, check=True).stdout.strip()
        assert out == "None", seed

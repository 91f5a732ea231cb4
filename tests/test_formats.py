"""The formats a rig camera writes, and the inputs that must be refused (issue #11)."""

import math
import shutil

import cv2
import numpy as np
import pytest

from shoerig.cli import main
from shoerig.errors import ShoerigInputError
from shoerig.io import FrameSource, VideoSink
from shoerig.pipeline import track_video
from shoerig.rig.looks import PAPER, FrameWriter, render_look_frames


@pytest.fixture(scope="module")
def clip():
    """Eight frames of the paper look moving 4 mm, with the true image positions [px]."""
    ds = np.linspace(0.0, 0.004, 8)
    frames, maps, truth = render_look_frames(PAPER, ds, size=(160, 176), seed=1)
    X, Y, _ = maps
    # true image position of the marker: invert the maps locally (nearest pixel + Jacobian)
    uv = []
    for x, y in truth:
        i, j = np.unravel_index(np.argmin((X - x) ** 2 + (Y - y) ** 2), X.shape)
        J = np.array([[X[i, j + 1] - X[i, j], X[i + 1, j] - X[i, j]], [Y[i, j + 1] - Y[i, j], Y[i + 1, j] - Y[i, j]]])
        du, dv = np.linalg.solve(J, [x - X[i, j], y - Y[i, j]])
        uv.append((j + du, i + dv))
    return frames, np.array(uv)


def _write(path, frames, codec):
    with FrameWriter(path, 50.0, (frames[0].shape[1], frames[0].shape[0]), codec, 90) as w:
        for f in frames:
            w.write(f)


@pytest.mark.parametrize("codec,tol", [
    ("mjpg", 0.03),     # JPEG at quality 90 moves edges by about a hundredth of a pixel, plus noise
    ("mp4v", 0.06),     # MPEG-4 part 2 at OpenCV's default bit rate: blockier than MJPG 90
    ("ffv1", 0.02),     # lossless: 3x the tracker's precision on the renderer's noise (0.005 px rms)
    ("png", 0.02),      # lossless: as ffv1
    ("tiff16", 0.02),   # lossless, 16-bit: as ffv1
])
def test_formats_track_alike(clip, tmp_path, codec, tol):
    frames, uv = clip
    path = tmp_path / ("v" + FrameWriter.suffix(codec))
    _write(path, frames, codec)
    src = FrameSource(path, keep_depth=True)
    first = next(iter(src))
    if codec == "tiff16":
        assert first.dtype == np.uint16          # kept at full depth for the tracker
    res = track_video(path, None)
    assert np.all(np.isfinite(res.x))
    d = np.column_stack([res.x, res.y]) - uv
    assert np.max(np.abs(d - d.mean(0))) < tol   # tol: see the parameter's comment [px]


def test_colour_frames_are_read_as_grey(clip, tmp_path):
    frames, uv = clip
    folder = tmp_path / "colour"
    folder.mkdir()
    for k, f in enumerate(frames):  # a tinted colour camera: grey = OpenCV's luma weights
        bgr = np.dstack([f, np.clip(f * 0.9, 0, 255), np.clip(f * 1.05, 0, 255)]).astype(np.uint8)
        cv2.imwrite(str(folder / f"img_{k}.png"), bgr)
    for k in range(8, 11):  # numeric order: img_10 after img_9
        shutil.copy(folder / "img_7.png", folder / f"img_{k}.png")
    res = track_video(folder, None)
    assert len(res.x) == 11 and np.all(np.isfinite(res.x))
    d = np.column_stack([res.x, res.y])[:8] - uv
    assert np.max(np.abs(d - d.mean(0))) < 0.02   # colour→grey rounding: 0.5 DN on a 150 DN marker


def test_truncated_video_is_exit_2_naming_the_last_good_frame(clip, tmp_path, capsys):
    frames, _ = clip
    good = tmp_path / "good.avi"
    with VideoSink(good, 50, (frames[0].shape[1], frames[0].shape[0])) as s:
        for _ in range(4):
            for f in frames:
                s.write(f)
    cut = tmp_path / "cut.avi"
    cut.write_bytes(good.read_bytes()[: int(good.stat().st_size * 0.6)])
    assert main(["track", str(cut), "--quiet", "--out", str(tmp_path / "t.csv")]) == 2
    err = capsys.readouterr().err
    assert "cut.avi" in err and "truncated" in err and "last good frame" in err
    # a frame folder with an unreadable frame names it and the frame before
    folder = tmp_path / "frames"
    folder.mkdir()
    for k, f in enumerate(frames[:5]):
        cv2.imwrite(str(folder / f"f_{k:02d}.png"), f)
    (folder / "f_03.png").write_bytes(b"not a png")
    with pytest.raises(ShoerigInputError, match=r"f_03.png.*last good frame 2"):
        list(FrameSource(folder))


def _plus(img, cu, cv, L, w, value):
    vv, uu = np.mgrid[0:img.shape[0], 0:img.shape[1]]
    a, b = np.abs(uu - cu), np.abs(vv - cv)
    img[((a <= L) & (b <= w)) | ((a <= w) & (b <= L))] = value


def test_ambiguous_marker_is_exit_2_naming_record_frame_and_candidates(tmp_path, capsys):
    rng = np.random.RandomState(3)
    folder = tmp_path / "two_markers"
    folder.mkdir()
    for k in range(3):
        img = np.full((120, 240), 60.0)
        _plus(img, 60.3, 60.2, 25, 5, 200)    # two equal painted '+': the rule cannot choose
        _plus(img, 180.1, 59.7, 25, 5, 200)
        img = np.clip(img + rng.normal(0, 1, img.shape), 0, 255).astype(np.uint8)
        cv2.imwrite(str(folder / f"f_{k}.png"), img)
    assert main(["track", str(folder), "--quiet", "--out", str(tmp_path / "t.csv")]) == 2
    err = capsys.readouterr().err
    assert "two_markers" in err and "frame 0" in err and "marker_roi_px" in err
    import re

    pos = sorted((float(u), float(v)) for u, v in re.findall(r"\((\d+), (\d+)\) px", err))
    assert len(pos) == 2   # both candidates, each within 2 px (the detector's integer crossing point)
    assert np.allclose(pos, [(60.3, 60.2), (180.1, 59.7)], atol=2.0)
    # with a ROI around one of them the rule decides
    assert main(["track", str(folder), "--quiet", "--roi", "150,20,60,80", "--out", str(tmp_path / "t.csv")]) == 0
    import pandas as pd

    df = pd.read_csv(tmp_path / "t.csv")
    # the right one: its hard-edged raster spans columns 156-205, centre 180.5 (1 DN noise: ±0.01 px)
    assert math.isclose(df["u_px"].mean(), 180.5, abs_tol=0.02)


def test_calibrate_a_campaign_with_only_a_camera(small_campaign, tmp_path, capsys):
    cfg, out, truth = small_campaign
    camp = tmp_path / "before_filming"
    shutil.copytree(out / "calibration", camp / "calibration")
    cal_list = ", ".join(f'"calibration/{p.name}"' for p in sorted((out / "calibration").glob("cal_*.png")))
    (camp / "campaign.toml").write_text(
        "[camera]\n"
        f"calibration_images = [{cal_list}]\n"
        'plane_image = "calibration/plane.png"\n'
        "board = { inner_corners = [9, 6], square_mm = 12.0 }\n"
        'marker = { polarity = "bright", arm_mm = 8.0, stroke_mm = 3.0 }\n')
    assert main(["calibrate", str(camp), "--out", str(tmp_path / "camera.json")]) == 0
    assert (tmp_path / "camera.json").exists()
    # identify still needs records, and says so
    assert main(["identify", str(camp), "--out", str(tmp_path / "id")]) == 2
    # a bad marker key is refused with its name
    (camp / "campaign.toml").write_text((camp / "campaign.toml").read_text().replace('"bright"', '"shiny"'))
    assert main(["calibrate", str(camp), "--out", str(tmp_path / "camera2.json")]) == 2
    assert "[camera].marker.polarity" in capsys.readouterr().err


def _record(folder, marker_v, *, extra=(), noise_seed=0, n=2):
    """A frame folder: a bright '+' (arm 20 px) on a moving plate, dark crosses (arm 12 px) on the rig."""
    rng = np.random.RandomState(noise_seed)
    folder.mkdir()
    for k in range(n):
        img = np.full((300, 400), 90.0)
        img[int(marker_v) - 40:int(marker_v) + 40, 120:280] = 130.0     # the plate, moving with the load
        _plus(img, 200.2, marker_v, 20, 3, 230)                        # its marker
        for cu, cv_ in ((40.3, 40.1), (360.2, 40.4), (40.1, 260.3)):    # cross-head screws on the frame
            _plus(img, cu, cv_, 12, 3, 20)
        for cu, cv_, L, value in extra:
            _plus(img, cu, cv_, L, 3, value)
        img = np.clip(img + rng.normal(0, 1, img.shape), 0, 255).astype(np.uint8)
        cv2.imwrite(str(folder / f"f_{k}.png"), img)
    return folder


def test_rule_7_leaves_paint_that_stays_put_while_the_marker_moves(tmp_path):
    # three records whose plate rests at its stop (the marker out of view) show one scene: the
    # screws and a large dark '+' painted on the rig; three others show the bright marker moving
    # (issue #12, set 12 of draw 2: as many dark as bright choices, so no path, and two records
    # refused). The moving polarity marks the path; the resting records are left to the tracker.
    from shoerig.pipeline import choose_markers

    places = [100.0, 150.0, 200.0]
    moving = [_record(tmp_path / f"m{k}", v, noise_seed=k) for k, v in enumerate(places)]
    def rest(name, paints):
        out = []
        for k in range(3):
            folder = tmp_path / f"{name}{k}"
            folder.mkdir()
            rng = np.random.RandomState(20 + k)
            img = np.full((300, 400), 90.0)
            for cu, cv_ in ((40.3, 40.1), (360.2, 40.4), (40.1, 260.3)):
                _plus(img, cu, cv_, 12, 3, 20)
            for cu, cv_ in paints:
                _plus(img, cu, cv_, 45, 3, 20)
            for j in range(2):
                cv2.imwrite(str(folder / f"f_{j}.png"),
                            np.clip(img + rng.normal(0, 1, img.shape), 0, 255).astype(np.uint8))
            out.append(folder)
        return out

    resting = rest("s", [(330.0, 230.0)])
    ch = choose_markers(moving + resting)
    for v, want in zip(moving, places):
        assert ch[v].polarity == "bright" and abs(ch[v].v - want) <= 2   # integer crossing
    assert all(ch[v] is None for v in resting)
    # two such paints alike, so each resting record is ambiguous on its own (set 13 of draw 2):
    # every one of its candidates stays put off the path, so it is left to the tracker too
    resting = rest("a", [(330.0, 230.0), (330.0, 90.0)])
    ch = choose_markers(moving + resting)
    assert all(ch[v] is None for v in resting) and all(ch[v] is not None for v in moving)


def test_campaign_marker_choice_rules_6_and_7(tmp_path):
    # the screws score as well as the marker in a frame alone (rule 3 cannot choose); across
    # records they stay put (rule 6) and the marker moves along one path (rule 7)
    from shoerig.pipeline import AmbiguousMarkerInput, choose_markers
    from shoerig.vision.detect import AmbiguousMarkerError, find_candidates, select_marker

    places = [80.0, 110.0, 140.0, 170.0, 200.0]
    vids = [_record(tmp_path / f"r{k}", v, noise_seed=k) for k, v in enumerate(places)]
    # a record where a larger dark '+' (paint on the rig seen once, e.g. a passing tool) wins rule 2
    vids.append(_record(tmp_path / "odd", 150.0, extra=[(330.0, 200.0, 45, 20)], noise_seed=9))
    g = cv2.imread(str(vids[-1] / "f_0.png"), cv2.IMREAD_GRAYSCALE)
    assert select_marker(find_candidates(g)).half_length > 40        # alone, the frame's rule picks it
    ch = choose_markers(vids)
    for v, want in zip(vids, places + [150.0]):
        c = ch[v]
        assert c.polarity == "bright" and abs(c.u - 200.2) <= 2 and abs(c.v - want) <= 2   # integer crossing
    # a record whose first frame shows only the rig's screws (the marker hidden): not chosen,
    # left to the tracker's search of the plate's region (before, exit 2: the screws compete)
    hidden = _record(tmp_path / "hidden", 150.0, noise_seed=12)
    img = np.full((300, 400), 90.0)
    for cu, cv_ in ((40.3, 40.1), (360.2, 40.4), (40.1, 260.3)):
        _plus(img, cu, cv_, 12, 3, 20)
    cv2.imwrite(str(hidden / "f_0.png"), np.clip(img, 0, 255).astype(np.uint8))
    ch = choose_markers(vids[:5] + [hidden])
    assert ch[hidden] is None and all(ch[v] is not None for v in vids[:5])
    # two moving markers alike: the rule cannot decide, exit 2 naming the record and frame
    twin = [_record(tmp_path / f"t{k}", v, extra=[(200.2, v + 60, 20, 230)], noise_seed=k)
            for k, v in enumerate(places[:3])]
    with pytest.raises(AmbiguousMarkerInput, match=r"t0.*frame 0.*marker_roi_px"):
        choose_markers(twin)
    # a '+' unlike the campaign's marker in one record (another polarity, size and place) is not
    # chosen: that frame shows other paint, and the tracker searches the plate's path (before
    # session 11 this exited 2, and records whose marker the detector missed while other paint
    # showed were refused: sets 11/5, 19/5 and 31/6 of the video benchmark)
    lone = _record(tmp_path / "lone", 150.0, noise_seed=11)
    img = np.full((300, 400), 90.0)      # its first frame: the screws, and only a large dark '+' besides
    for cu, cv_ in ((40.3, 40.1), (360.2, 40.4), (40.1, 260.3)):
        _plus(img, cu, cv_, 12, 3, 20)
    _plus(img, 330.0, 200.0, 45, 3, 20)
    cv2.imwrite(str(lone / "f_0.png"), np.clip(img, 0, 255).astype(np.uint8))
    ch = choose_markers(vids[:5] + [lone])
    assert ch[lone] is None and all(ch[v] is not None for v in vids[:5])
    with pytest.raises(AmbiguousMarkerError):
        select_marker(find_candidates(cv2.imread(str(vids[0] / "f_0.png"), cv2.IMREAD_GRAYSCALE)))

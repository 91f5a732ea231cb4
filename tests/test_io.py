"""File output: MJPG AVI that OpenCV reads back, and atomic writes."""

import cv2
import numpy as np
import pytest

from shoerig.errors import ShoerigInputError
from shoerig.io import VideoSink, atomic_dir, write_json


def test_mjpg_avi_round_trip(tmp_path):
    rng = np.random.RandomState(0)
    frames = [cv2.GaussianBlur(rng.randint(0, 255, (120, 160)).astype(np.uint8), (0, 0), 3) for _ in range(7)]
    path = tmp_path / "v.avi"
    with VideoSink(path, 97.5, (160, 120), quality=90) as sink:
        for f in frames:
            sink.write(f)
    cap = cv2.VideoCapture(str(path))
    assert cap.get(cv2.CAP_PROP_FPS) == pytest.approx(97.5)
    assert cap.get(cv2.CAP_PROP_FRAME_COUNT) == 7
    got = []
    while True:
        ok, f = cap.read()
        if not ok:
            break
        got.append(f[:, :, 0].astype(float))
    assert len(got) == 7
    for g, f in zip(got, frames):
        assert np.mean(np.abs(g - f)) < 2.0  # JPEG at quality 90 on smooth content


def test_png_frames_folder(tmp_path):
    with VideoSink(tmp_path / "frames", 100, (16, 8)) as sink:
        for k in range(3):
            sink.write(np.full((8, 16), k, np.uint8))
    names = sorted(p.name for p in (tmp_path / "frames").iterdir())
    assert names == ["frame_00000.png", "frame_00001.png", "frame_00002.png"]


def test_failed_video_leaves_nothing(tmp_path):
    with pytest.raises(RuntimeError):
        with VideoSink(tmp_path / "v.avi", 100, (16, 8)) as sink:
            sink.write(np.zeros((8, 16), np.uint8))
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_atomic_dir_all_or_nothing(tmp_path):
    out = tmp_path / "camp"
    with pytest.raises(RuntimeError):
        with atomic_dir(out) as tmp:
            write_json(tmp / "truth.json", {"a": 1})
            raise RuntimeError("interrupted")
    assert not out.exists() and list(tmp_path.iterdir()) == []
    with atomic_dir(out) as tmp:
        write_json(tmp / "truth.json", {"a": 1})
    assert (out / "truth.json").exists()
    (out / "notes.txt").write_text("keep")
    with pytest.raises(ShoerigInputError):
        with atomic_dir(out):
            pass
    with atomic_dir(out, overwrite=True) as tmp:
        write_json(tmp / "truth.json", {"a": 2})
    assert (out / "notes.txt").read_text() == "keep"  # only the campaign's own entries are replaced
    assert '"a": 2' in (out / "truth.json").read_text()
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "truth.json"]


def test_first_frame_of_a_folder_is_the_trackers_first(tmp_path):
    # frames numbered without padding: the marker is chosen in the frame the tracker starts from
    from shoerig.io import FrameSource, read_first_frame

    for i in (9, 10, 11):
        cv2.imwrite(str(tmp_path / f"{i}.png"), np.full((8, 8), 10 * i, np.uint8))
    first = next(iter(FrameSource(tmp_path)))
    assert int(first[0, 0]) == int(read_first_frame(tmp_path)[0, 0]) == 90

"""Smoke tests on footage no one here rendered (../shared/external/pyidi_data).

pyidi's synthetic frames carry their own truth, but were made by
interpolating a shifted image (there is ringing inside the black squares),
not by area sampling as a camera does; an area-coverage estimator reads such
motion short. So these check sign, axes and agreement, not metrology.
"""

from pathlib import Path

import cv2
import numpy as np
import pytest

from shoerig.pipeline import track_video

DATA = Path(__file__).resolve().parents[2] / "shared" / "external" / "pyidi_data"
pytestmark = pytest.mark.skipif(not DATA.exists(), reason="shared/external/pyidi_data not present")


def test_pyidi_synthetic_frames(tmp_path):
    for k in range(10):
        (tmp_path / f"im_{k}.png").write_bytes((DATA / f"data_synthetic_img_{k}.png").read_bytes())
    truth = np.load(DATA / "data_synthetic_generated.npy")[:, :10]
    res = track_video(tmp_path, None, roi=(20, 20, 30, 30), shape="any", polarity="dark")
    assert np.all(np.isfinite(res.x))
    du, dv = res.x - res.x[0], res.y - res.y[0]
    # same sign and axes as the truth, and proportional to it
    assert np.corrcoef(du, truth[1])[0, 1] > 0.99
    assert np.corrcoef(dv, truth[2])[0, 1] > 0.9     # y moves only 0.025 px: 12-bit noise matters
    ratio = np.polyfit(truth[1], du, 1)[0]
    assert 0.7 < ratio < 1.1                          # 0.81 measured: interpolated, not area-sampled frames


def test_real_photron_clip(tmp_path):
    raw = np.fromfile(DATA / "data_showcase.mraw", np.uint8).reshape(75, 40, 640)  # header: data_showcase.cih
    for k, f in enumerate(raw):
        cv2.imwrite(str(tmp_path / f"f_{k:03d}.png"), f)
    res = track_video(tmp_path, None, roi=(300, 8, 40, 14), shape="any", polarity="bright")
    assert np.all(np.isfinite(res.y))
    assert np.ptp(res.x) < 1e-3  # along a bright bar the position is unobservable and held (px)
    # independent estimate: the vertical centroid of the bar's profile over the same columns
    seg = raw[:, 9:20, 305:336].astype(float)
    w = np.clip(seg - np.minimum(seg[:, :1], seg[:, -1:]), 0, None)
    yc = (w * np.arange(9, 20)[None, :, None]).sum((1, 2)) / w.sum((1, 2))
    assert np.corrcoef(res.y, yc)[0, 1] > 0.9  # 0.95 measured (pyidi's LK: 0.98)

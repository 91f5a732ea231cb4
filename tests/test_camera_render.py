"""Camera model and renderer: the image of the marker is the camera model's projection."""

import math

import cv2
import numpy as np
import pytest

from shoerig.rig.render import (MARKER_VALUE, PLATE_VALUE, Imaging, PlateRenderer, SceneGeometry,
                                board_object_points, render_board_image)
from shoerig.rig.virtual import DEFAULT_CAMERA, _calibration_poses, preset
from shoerig.shoegear import Lever
from shoerig.vision.camera import (CameraModel, pixels_to_plane, plane_pixel_grid, pose_look_at,
                                   project_plane_points)

CAM = DEFAULT_CAMERA
POSE = pose_look_at((0.015, 0.02, 0.40), (0.0, -0.004, 0.0), roll=0.03)


def test_pixels_to_plane_inverts_projection():
    rng = np.random.RandomState(1)
    pts = rng.uniform(-0.06, 0.06, (200, 2))
    px = project_plane_points(pts, CAM, *POSE)
    back = pixels_to_plane(px, CAM, *POSE)
    assert np.max(np.abs(back - pts)) < 1e-10  # 0.1 nm: iterative undistortion to 1e-14


def test_plane_pixel_grid_samples_project_back_to_their_pixels():
    X, Y = plane_pixel_grid(CAM, *POSE, supersample=2)
    rng = np.random.RandomState(2)
    i = rng.randint(0, X.shape[0], 2000)
    j = rng.randint(0, X.shape[1], 2000)
    px = project_plane_points(np.column_stack([X[i, j], Y[i, j]]).astype(float), CAM, *POSE)
    expect = np.column_stack([(j + 0.5) / 2 - 0.5, (i + 0.5) / 2 - 0.5])
    # bicubic interpolation of the inverse distortion plus float32 storage (~2e-5 px)
    assert np.max(np.abs(px - expect)) < 1e-3


def _expected_marker_centroid(renderer, d, n=400):
    """Image-area-weighted centroid [px] of the ideal '+' through cv2.projectPoints.

    Independent of the renderer's inverse mapping: sample the marker in its own
    plane, project forward, weight each sample by the local image-area Jacobian.
    """
    g = renderer.geom
    hl, hw = g.marker_half_length, g.marker_half_width
    u = (np.arange(n) + 0.5) / n * 2 * hl - hl
    U, Wv = np.meshgrid(u, u)
    inside = ((np.abs(U) <= hl) & (np.abs(Wv) <= hw)) | ((np.abs(U) <= hw) & (np.abs(Wv) <= hl))
    U, Wv = U[inside], Wv[inside]
    cx, cy, phi = renderer.plate_pose(np.array([d]))
    c, s = math.cos(phi[0]), math.sin(phi[0])
    X = cx[0] + c * U - s * Wv
    Y = cy[0] + s * U + c * Wv
    h = 1e-6
    p = project_plane_points(np.column_stack([X, Y]), renderer.cam, renderer.rvec, renderer.tvec)
    px = project_plane_points(np.column_stack([X + h, Y]), renderer.cam, renderer.rvec, renderer.tvec)
    py = project_plane_points(np.column_stack([X, Y + h]), renderer.cam, renderer.rvec, renderer.tvec)
    jac = np.abs((px[:, 0] - p[:, 0]) * (py[:, 1] - p[:, 1]) - (px[:, 1] - p[:, 1]) * (py[:, 0] - p[:, 0]))
    return (p * jac[:, None]).sum(0) / jac.sum()


def _rendered_centroid(L, near, half=40):  # the + spans ±36 px; stay inside the rotated plate
    u0, v0 = int(round(near[0])), int(round(near[1]))
    win = L[v0 - half:v0 + half + 1, u0 - half:u0 + half + 1]
    w = (win - PLATE_VALUE) / (MARKER_VALUE - PLATE_VALUE)  # marker coverage of each pixel
    vv, uu = np.mgrid[v0 - half:v0 + half + 1, u0 - half:u0 + half + 1]
    return np.array([(w * uu).sum() / w.sum(), (w * vv).sum() / w.sum()])


@pytest.fixture(scope="module")
def flat_renderer():
    geom = SceneGeometry(plate_texture=0.0)
    return PlateRenderer(CAM, *POSE, geom, Lever(), Imaging(supersample=4), seed=0)


@pytest.mark.parametrize("d", [0.0, 0.037, 0.078])
def test_marker_image_position_is_the_projection_of_the_true_position(flat_renderer, d):
    L = flat_renderer.radiance([d])
    expect = _expected_marker_centroid(flat_renderer, d)
    got = _rendered_centroid(L, flat_renderer.marker_pixel(d)[0])
    # 4x4 supersampling with box-coverage edges: residual aliasing well below 0.01 px
    assert np.max(np.abs(got - expect)) < 0.01
    # and the projected centre of the marker is within perspective bias of the centroid
    assert np.max(np.abs(flat_renderer.marker_pixel(d)[0] - expect)) < 0.1


def test_motion_blur_is_the_average_over_the_exposure(flat_renderer):
    ds = np.linspace(0.030, 0.0318, 13)  # 1.8 mm during the exposure: about 8 px of travel
    L = flat_renderer.radiance(ds)
    expect = np.mean([_expected_marker_centroid(flat_renderer, d) for d in ds], axis=0)
    got = _rendered_centroid(L, expect)
    # the blur kernel is splatted bilinearly at quarter-pixel samples
    assert np.max(np.abs(got - expect)) < 0.02


def test_sensor_noise_level_matches_its_model():
    im = Imaging(read_noise=1.0, gain=20.0, flicker_amplitude=0.0)
    from shoerig.rig.render import sensor
    L = np.full((300, 300), 0.5, np.float32)
    rng = np.random.default_rng(3)
    img = sensor(L, im, 0.0, rng).astype(float)
    dn = 0.5 * im.brightness
    assert img.mean() == pytest.approx(dn, abs=0.05)  # 90k samples: σ/√n ≈ 0.01 DN
    assert img.std() == pytest.approx(math.sqrt(dn / im.gain + 1.0 + 1 / 12), rel=0.02)  # + quantisation


def test_opencv_calibration_recovers_the_true_focal_length():
    cfg = preset("paper")
    rng = np.random.default_rng(11)
    obj = board_object_points(cfg.inner_corners, cfg.square).astype(np.float32)
    objs, imgs = [], []
    for rv, tv in _calibration_poses(cfg, rng, 12):
        img = render_board_image(CAM, rv, tv, cfg.inner_corners, cfg.square, cfg.imaging, rng)
        ok, corners = cv2.findChessboardCornersSB(img, cfg.inner_corners, flags=cv2.CALIB_CB_ACCURACY)
        assert ok
        objs.append(obj)
        imgs.append(corners.astype(np.float32))
    rms, K, dist, _, _ = cv2.calibrateCamera(objs, imgs, CAM.image_size, None, None)
    assert rms < 0.1  # sub-pixel corners on anti-aliased, noisy renders
    assert K[0, 0] == pytest.approx(CAM.camera_matrix[0, 0], rel=0.005)  # the 0.5 %
    assert K[1, 1] == pytest.approx(CAM.camera_matrix[1, 1], rel=0.005)


def test_camera_model_rejects_bad_matrix():
    with pytest.raises(ValueError):
        CameraModel(np.eye(2), np.zeros(5), (10, 10))


def test_shapes_evaluated_in_their_windows_equal_the_shapes_everywhere():
    # the renderer evaluates the arm, the plate and the board only where they can cover a sample; the
    # coverage beyond is exactly zero, so the result must equal evaluating the signed distances everywhere
    from shoerig.rig import render as R

    geom = SceneGeometry()
    Y, X = (np.mgrid[0:500, 0:1400].astype(np.float32) * np.float32(1.2e-4)) - np.float32([[[0.03]], [[0.12]]])
    fp = 1.2e-4
    for cx, cy, phi in ((0.0, 0.0, 0.0), (0.004, -0.003, 0.25), (-0.01, 0.005, -0.3)):
        alpha, val = R._moving_layer(X, Y, cx, cy, phi, geom, fp)
        c, s = math.cos(phi), math.sin(phi)
        u, w = c * (X - cx) + s * (Y - cy), -s * (X - cx) + c * (Y - cy)
        hu, hw = geom.plate_half_size
        a_arm = R._coverage(R._sdf_box(u + 0.5 * (R._ARM_VISIBLE + hu), w, 0.5 * (R._ARM_VISIBLE - hu) + 1e-3, 0.006), fp)
        a_plate = R._coverage(R._sdf_box(u, w, hu, hw), fp)
        a_mark = R._coverage(R._sdf_plus(u, w, geom.marker_half_length, geom.marker_half_width), fp)
        pv = PLATE_VALUE + geom.plate_texture * np.sin(2 * math.pi * w / 0.0013) * np.sin(2 * math.pi * u / 0.011)
        v = a_plate * pv + (1 - a_plate) * np.float32(0.40)
        v = a_mark * MARKER_VALUE + (1 - a_mark) * v
        assert np.array_equal(alpha, np.maximum(a_arm, a_plate)) and np.array_equal(val, v)
    b = R.board_reflectance(X, Y - np.float32(0.02), (9, 6), 0.01, fp, np.float32(0.3))
    cov = R._coverage(R._sdf_box(X - 0.04, Y - 0.045, 0.06, 0.045), fp)   # the board with its margin
    assert np.all(b[cov == 0] == np.float32(0.3)) and np.all(b[cov == 1] != np.float32(0.3))


def test_downsample_is_the_mean_of_each_pixels_samples():
    from shoerig.rig.render import downsample

    rng = np.random.default_rng(4)
    for S in (2, 3):
        for dt in (np.float32, np.float64):
            a = rng.random((6 * S, 10 * S)).astype(dt)
            exact = a.astype(np.float64).reshape(6, S, 10, S).mean(axis=(1, 3))
            d = downsample(a, S)
            assert d.dtype == dt and d.shape == (6, 10)
            # the mean of S² samples rounded once per addition: within a few units in the last place
            assert np.abs(d - exact).max() <= 4 * np.finfo(dt).eps

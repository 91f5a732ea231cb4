"""Pinhole camera with OpenCV's distortion model.

One camera model, shared by the virtual rig's renderer, the calibration and
the tracker. Conventions are OpenCV's:

- pixel ``(u, v)`` = (column, row); pixel centres sit at integer coordinates;
- a plane pose ``(rvec, tvec)`` maps plane coordinates ``(X, Y, 0)`` [m] to
  camera coordinates ``R @ (X, Y, 0) + t`` [m] (camera: x right, y down,
  z forward), exactly as returned by ``cv2.calibrateCamera``/``solvePnP``;
- distortion ``(k1, k2, p1, p2, k3)`` [-], Brown–Conrady as in OpenCV.

Plane coordinates are metres in the plane. Image arrays are indexed
``[row, col]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.interpolate import RectBivariateSpline

from ..errors import ParameterError

__all__ = [
    "CameraModel",
    "project_plane_points",
    "undistort_pixels",
    "pixels_to_plane",
    "plane_pixel_grid",
    "pose_look_at",
]

_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics of a camera.

    Attributes
    ----------
    camera_matrix : ndarray, shape (3, 3)
        ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` [px].
    dist_coeffs : ndarray, shape (5,)
        ``(k1, k2, p1, p2, k3)`` [-].
    image_size : tuple of int
        ``(width, height)`` [px].
    """

    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    image_size: tuple

    def __post_init__(self):
        K = np.asarray(self.camera_matrix, float)
        if K.shape != (3, 3) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ParameterError("camera_matrix must be 3x3 with positive focal lengths [px]")
        dist = np.zeros(5)
        dc = np.asarray(self.dist_coeffs, float).ravel()
        dist[: min(5, dc.size)] = dc[:5]
        object.__setattr__(self, "camera_matrix", K)
        object.__setattr__(self, "dist_coeffs", dist)
        object.__setattr__(self, "image_size", (int(self.image_size[0]), int(self.image_size[1])))

    @property
    def focal_length(self) -> float:
        """Mean focal length ``(fx + fy) / 2`` [px]."""
        return 0.5 * (self.camera_matrix[0, 0] + self.camera_matrix[1, 1])


def _as_pose(rvec, tvec):
    r = np.asarray(rvec, float).reshape(3)
    t = np.asarray(tvec, float).reshape(3)
    return r, t


def project_plane_points(points, cam: CameraModel, rvec, tvec):
    """Project plane points to distorted pixels.

    Parameters
    ----------
    points : array_like, shape (N, 2)
        Plane coordinates ``(X, Y)`` [m].
    cam : CameraModel
    rvec, tvec : array_like, shape (3,)
        Plane-to-camera pose (rotation vector [rad], translation [m]).

    Returns
    -------
    ndarray, shape (N, 2)
        Pixel coordinates ``(u, v)`` [px].
    """
    p = np.asarray(points, float).reshape(-1, 2)
    obj = np.column_stack([p, np.zeros(len(p))])
    r, t = _as_pose(rvec, tvec)
    img, _ = cv2.projectPoints(obj, r, t, cam.camera_matrix, cam.dist_coeffs)
    return img.reshape(-1, 2)


def undistort_pixels(pixels, cam: CameraModel):
    """Normalised undistorted coordinates ``(x/z, y/z)`` [-] of pixels [px].

    Uses OpenCV's iterative inverse with a tight stopping rule (100
    iterations, 1e-14), so that projecting the result gives back the input
    to better than 1e-9 px for the distortions met here.
    """
    p = np.asarray(pixels, float).reshape(-1, 1, 2)
    n = cv2.undistortPoints(p, cam.camera_matrix, cam.dist_coeffs, criteria=_UNDISTORT_CRITERIA)
    return n.reshape(-1, 2)


def _normalised_to_plane(xn, yn, rvec, tvec):
    """Intersect camera rays with the plane ``z = 0`` of a pose. Returns X, Y [m]."""
    r, t = _as_pose(rvec, tvec)
    R, _ = cv2.Rodrigues(r)
    # ray s*(xn, yn, 1) = X r1 + Y r2 + t  ->  Hn (X, Y, 1)^T ~ (xn, yn, 1)^T
    Hn = np.column_stack([R[:, 0], R[:, 1], t])
    Hi = np.linalg.inv(Hn)
    w = Hi[2, 0] * xn + Hi[2, 1] * yn + Hi[2, 2]
    X = (Hi[0, 0] * xn + Hi[0, 1] * yn + Hi[0, 2]) / w
    Y = (Hi[1, 0] * xn + Hi[1, 1] * yn + Hi[1, 2]) / w
    return X, Y


def pixels_to_plane(pixels, cam: CameraModel, rvec, tvec):
    """Plane coordinates [m] seen at pixels [px] (exact: undistort, then ray–plane).

    Parameters
    ----------
    pixels : array_like, shape (N, 2)
        ``(u, v)`` [px].
    cam : CameraModel
    rvec, tvec : array_like, shape (3,)
        Plane-to-camera pose.

    Returns
    -------
    ndarray, shape (N, 2)
        ``(X, Y)`` [m].
    """
    n = undistort_pixels(pixels, cam)
    X, Y = _normalised_to_plane(n[:, 0], n[:, 1], rvec, tvec)
    return np.column_stack([X, Y])


def plane_pixel_grid(cam: CameraModel, rvec, tvec, supersample: int = 2, step: int = 8):
    """Plane coordinates of every sub-pixel sample of the image.

    The inverse distortion is evaluated exactly on a coarse grid (every
    ``step`` pixels, with a margin) and interpolated bicubically; distortion
    is smooth, so the interpolation error stays far below 1e-3 px (checked in
    the tests by forward projection). The ray–plane intersection is exact.

    Parameters
    ----------
    cam : CameraModel
    rvec, tvec : array_like
        Plane-to-camera pose.
    supersample : int
        Samples per pixel along each axis ``S`` [-]; sample ``(i, j)`` of pixel
        ``(u, v)`` sits at ``u + (i + 0.5)/S - 0.5``.
    step : int
        Coarse grid spacing [px].

    Returns
    -------
    X, Y : ndarray, shape (H*S, W*S), float32
        Plane coordinates [m] of each sample (row-major, image orientation).
    """
    W, H = cam.image_size
    S = int(supersample)
    gu = np.arange(-2 * step, W + 2 * step + 1, step, dtype=float)
    gv = np.arange(-2 * step, H + 2 * step + 1, step, dtype=float)
    UU, VV = np.meshgrid(gu, gv)
    n = undistort_pixels(np.column_stack([UU.ravel(), VV.ravel()]), cam)
    xn = n[:, 0].reshape(UU.shape)
    yn = n[:, 1].reshape(UU.shape)
    off = (np.arange(S) + 0.5) / S - 0.5
    su = (np.arange(W)[:, None] + off[None, :]).ravel()
    sv = (np.arange(H)[:, None] + off[None, :]).ravel()
    # the samples form a tensor grid: evaluate a bicubic spline on it exactly
    # (cv2.remap would quantise positions to 1/32 of a grid cell)
    xs = RectBivariateSpline(gv, gu, xn, kx=3, ky=3)(sv, su)
    ys = RectBivariateSpline(gv, gu, yn, kx=3, ky=3)(sv, su)
    X, Y = _normalised_to_plane(xs, ys, rvec, tvec)
    return X.astype(np.float32), Y.astype(np.float32)


def pose_look_at(camera_position, target, up=(0.0, 1.0, 0.0), roll: float = 0.0):
    """Plane-to-camera pose of a camera at a point looking at a plane point.

    Parameters
    ----------
    camera_position : array_like, shape (3,)
        Camera centre in plane coordinates [m] (the plane is ``z = 0``; a
        camera in front of it has ``z > 0``).
    target : array_like, shape (3,)
        Point looked at, in plane coordinates [m].
    up : array_like, shape (3,)
        Direction, in plane coordinates, that should appear up in the image.
    roll : float
        Extra rotation of the camera about its optical axis [rad].

    Returns
    -------
    rvec, tvec : ndarray, shape (3,)
    """
    c = np.asarray(camera_position, float)
    z = np.asarray(target, float) - c
    z /= np.linalg.norm(z)
    upv = np.asarray(up, float)
    x = np.cross(-upv, z)  # camera x (right) = down × forward
    x /= np.linalg.norm(x)
    y = np.cross(z, x)     # camera y (down)
    Rcw = np.vstack([x, y, z])  # rows: camera axes in plane coordinates
    if roll:
        cr, sr = np.cos(roll), np.sin(roll)
        Rz = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1.0]])
        Rcw = Rz @ Rcw
    t = -Rcw @ c
    rvec, _ = cv2.Rodrigues(Rcw)
    return rvec.ravel(), t

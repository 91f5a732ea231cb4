"""Camera calibration from chessboard images, and the plate-plane frame.

Steps (OpenCV):

1. corners: ``cv2.findChessboardCorners`` + ``cornerSubPix`` (Bouguet's
   saddle-point refinement), falling back to ``cv2.findChessboardCornersSB``
   (the sector-based detector, with ``CALIB_CB_ACCURACY``) where it finds no
   board;
2. intrinsics and distortion: ``cv2.calibrateCamera``; images whose own RMS
   reprojection error exceeds ``max(3 × median, 0.3 px)`` are rejected and the
   calibration repeated;
3. the plate plane: ``cv2.solvePnP`` on the board lying in the plate plane
   gives its pose; the plate frame's origin is the centre of that board's
   inner-corner grid, *vertical* is the board axis whose image direction is
   closest to the image's up (positive up), horizontal the other axis,
   positive toward the image's right (CONTRACT §1).

The result maps any pixel to plate-plane millimetres exactly: undistort,
intersect the ray with the plane, rotate into the plate frame.

Units: pixels for images, metres for the plane (mm only at the JSON edge).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

from ..errors import ShoerigInputError
from .camera import CameraModel, pixels_to_plane, plane_pixel_grid, project_plane_points

__all__ = ["PlateFrame", "Calibration", "detect_board", "board_points", "calibrate",
           "calibration_to_json", "calibration_from_json"]

#: images needed for a calibration (OpenCV needs 3; fewer than 5 is fragile)
MIN_IMAGES = 5


def board_points(inner_corners, square):
    """Board-plane coordinates of the inner corners [m], OpenCV's order, shape (N, 3)."""
    nx, ny = inner_corners
    g = np.mgrid[0:nx, 0:ny].T.reshape(-1, 2).astype(np.float64) * square
    return np.column_stack([g, np.zeros(len(g))])


def detect_board(gray, inner_corners):
    """Find the chessboard's inner corners in an 8-bit image.

    Parameters
    ----------
    gray : ndarray (H, W) uint8
    inner_corners : tuple of int
        Inner corners per row and per column.

    Returns
    -------
    ndarray (N, 2) float64 or None
        Corner positions [px], OpenCV's row-major order; None if not found.
    """
    pattern = tuple(int(x) for x in inner_corners)
    # the classic detector and cornerSubPix first: 9 ms an image against 0.26 s for the
    # sector-based detector with CALIB_CB_ACCURACY. Its reprojection rms is higher (0.05-0.07
    # against 0.016-0.028 px on five virtual-rig campaigns), but what the tracks depend on, the
    # plate plane's scale, came out no worse: -138..-1 ppm against -163..+245 ppm of the true
    # camera's (benchmarks/RESULTS.md, session 15)
    ok, corners = cv2.findChessboardCorners(
        gray, pattern, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if ok:
        # the search window's half size under half the squares' side, so that it never reaches
        # a neighbouring corner (5 px from squares of 12 px up, as before)
        nx, ny = pattern
        side = float(np.min(np.linalg.norm(np.diff(corners.reshape(ny, nx, 2), axis=1), axis=2)))
        half = int(max(2, min(5, side // 2 - 1)))
        corners = cv2.cornerSubPix(gray, corners, (half, half), (-1, -1),
                                   (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-4))
    # CALIB_CB_NORMALIZE_IMAGE is left out of the sector-based detector on purpose: on these
    # images it raised the calibration RMS from 0.023 to 0.084 px
    if not ok:
        ok, corners = cv2.findChessboardCornersSB(gray, pattern, flags=cv2.CALIB_CB_ACCURACY)
    if not ok:
        ok, corners = cv2.findChessboardCornersSB(
            gray, pattern, flags=cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY)
    if not ok:
        return None
    return corners.reshape(-1, 2).astype(np.float64)


@dataclass(frozen=True)
class PlateFrame:
    """The plate-plane frame defined by the board lying in the plate plane.

    Attributes
    ----------
    rvec, tvec : ndarray (3,)
        Board-to-camera pose (rotation vector [rad], translation [m]).
    axes : ndarray (2, 2)
        Rows: the plate frame's x and y unit vectors in board coordinates [-].
    origin : ndarray (2,)
        Plate-frame origin (the inner-corner grid's centre) in board
        coordinates [m].
    """

    rvec: np.ndarray
    tvec: np.ndarray
    axes: np.ndarray
    origin: np.ndarray

    def board_to_plate(self, b):
        """Board coordinates (N, 2) [m] to plate-frame coordinates (N, 2) [m]."""
        return (np.asarray(b, float) - self.origin) @ self.axes.T

    def plate_to_board(self, p):
        """Plate-frame coordinates (N, 2) [m] to board coordinates (N, 2) [m]."""
        return np.asarray(p, float) @ self.axes + self.origin


@dataclass
class Calibration:
    """Result of :func:`calibrate`.

    Attributes
    ----------
    camera : CameraModel
    rms_reprojection_px : float
        RMS reprojection error over the images used [px].
    per_image : list of dict
        ``{"file", "rms_px", "used", "reason"}`` for every calibration image.
    plate : PlateFrame
    plane_rms_px : float
        Reprojection error of the plane board's pose [px].
    mm_per_px : float
        Plate-plane size of a pixel at the image centre, indicative [mm/px].
    board : dict
        ``{"inner_corners", "square_mm"}``.
    """

    camera: CameraModel
    rms_reprojection_px: float
    per_image: list
    plate: PlateFrame
    plane_rms_px: float
    mm_per_px: float
    board: dict = field(default_factory=dict)

    def pixels_to_plate(self, pixels):
        """Plate-frame coordinates [m] of pixels [px] (N, 2) -> (N, 2)."""
        b = pixels_to_plane(pixels, self.camera, self.plate.rvec, self.plate.tvec)
        return self.plate.board_to_plate(b)

    def plate_to_pixels(self, points):
        """Pixels [px] where plate-frame points [m] (N, 2) appear."""
        b = self.plate.plate_to_board(points)
        return project_plane_points(b, self.camera, self.plate.rvec, self.plate.tvec)

    def plate_maps(self):
        """Per-pixel plate-frame coordinates and pixel areas.

        Returns
        -------
        x, y : ndarray (H, W) float64
            Plate-frame coordinates of each pixel centre [m].
        area : ndarray (H, W) float64
            Plate-plane area that each pixel covers [m^2].
        """
        X, Y = plane_pixel_grid(self.camera, self.plate.rvec, self.plate.tvec, supersample=1)
        b = np.stack([X.astype(np.float64), Y.astype(np.float64)], axis=-1)
        p = (b - self.plate.origin) @ self.plate.axes.T
        x, y = p[..., 0], p[..., 1]
        dxu, dyu = np.gradient(x, axis=1), np.gradient(y, axis=1)
        dxv, dyv = np.gradient(x, axis=0), np.gradient(y, axis=0)
        area = np.abs(dxu * dyv - dxv * dyu)
        return x, y, area


def _per_image_rms(obj, img, rvecs, tvecs, K, dist):
    out = []
    for o, i, r, t in zip(obj, img, rvecs, tvecs):
        p, _ = cv2.projectPoints(o, r, t, K, dist)
        out.append(float(np.sqrt(np.mean(np.sum((p.reshape(-1, 2) - i.reshape(-1, 2)) ** 2, axis=1)))))
    return out


def calibrate(images, inner_corners, square, plane_image, *, image_names=None, plane_name="plane image",
              fix_k3: bool = True, min_images: int = MIN_IMAGES) -> Calibration:
    """Calibrate a camera and find the plate plane.

    Parameters
    ----------
    images : sequence of ndarray
        8-bit grey chessboard images at varied poses.
    inner_corners : tuple of int
        Inner corners per row and per column.
    square : float
        Square size [m].
    plane_image : ndarray
        8-bit grey image of the board lying in the plate plane.
    image_names : sequence of str, optional
        Names for messages and ``per_image``.
    plane_name : str
        Name of the plane image for messages.
    fix_k3 : bool
        Hold the sixth-order radial term at 0: on a narrow field of view
        (here ≈ 25°) it cannot be told from k1 and k2 and only over-fits.
    min_images : int
        Fewest usable images accepted.

    Returns
    -------
    Calibration

    Raises
    ------
    ShoerigInputError
        Too few usable images, or no board in the plane image; the message
        names the files.
    """
    names = list(image_names) if image_names is not None else [f"image {i}" for i in range(len(images))]
    if not images:
        raise ShoerigInputError("no calibration images")
    size = (images[0].shape[1], images[0].shape[0])
    obj = board_points(inner_corners, square).astype(np.float32)
    per_image = []
    objs, imgs, used_names = [], [], []
    for name, im in zip(names, images):
        if (im.shape[1], im.shape[0]) != size:
            per_image.append({"file": name, "rms_px": None, "used": False,
                              "reason": f"size {im.shape[1]}x{im.shape[0]} differs from {size[0]}x{size[1]}"})
            continue
        c = detect_board(im, inner_corners)
        if c is None:
            per_image.append({"file": name, "rms_px": None, "used": False,
                              "reason": f"no {inner_corners[0]}x{inner_corners[1]} board found"})
            continue
        per_image.append({"file": name, "rms_px": None, "used": True, "reason": ""})
        objs.append(obj)
        imgs.append(c.astype(np.float32).reshape(-1, 1, 2))
        used_names.append(name)
    if len(objs) < min_images:
        bad = [p["file"] for p in per_image if not p["used"]]
        raise ShoerigInputError(
            f"only {len(objs)} of {len(names)} calibration images show a {inner_corners[0]}x{inner_corners[1]} "
            f"board (need {min_images}); no board found in: {', '.join(bad) or '-'}")
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    keep = list(range(len(objs)))
    while True:
        rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(
            [objs[i] for i in keep], [imgs[i] for i in keep], size, None, None, flags=flags)
        errs = _per_image_rms([objs[i] for i in keep], [imgs[i] for i in keep], rvecs, tvecs, K, dist)
        limit = max(3.0 * float(np.median(errs)), 0.3)
        worst = int(np.argmax(errs))
        if errs[worst] <= limit or len(keep) <= min_images:
            break
        entry = next(p for p in per_image if p["file"] == used_names[keep[worst]])
        entry.update(used=False, rms_px=errs[worst], reason=f"outlier: {errs[worst]:.3f} px > {limit:.3f} px")
        del keep[worst]
    for i, e in zip(keep, errs):
        next(p for p in per_image if p["file"] == used_names[i])["rms_px"] = e
    cam = CameraModel(K, dist.ravel(), size)

    # ---- the plate plane
    if (plane_image.shape[1], plane_image.shape[0]) != size:
        raise ShoerigInputError(f"{plane_name}: size differs from the calibration images")
    c = detect_board(plane_image, inner_corners)
    if c is None:
        raise ShoerigInputError(f"{plane_name}: no {inner_corners[0]}x{inner_corners[1]} board found "
                                "(the board lying in the plate plane defines the plate frame)")
    objp = board_points(inner_corners, square)
    ok, rvec, tvec = cv2.solvePnP(objp, c, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
    rvec, tvec = cv2.solvePnPRefineLM(objp, c, K, dist, rvec, tvec)
    p, _ = cv2.projectPoints(objp, rvec, tvec, K, dist)
    plane_rms = float(np.sqrt(np.mean(np.sum((p.reshape(-1, 2) - c) ** 2, axis=1))))
    rvec, tvec = rvec.ravel(), tvec.ravel()
    nx, ny = inner_corners
    centre = np.array([(nx - 1) / 2 * square, (ny - 1) / 2 * square])
    # image directions of the board axes at the grid centre
    pts = np.array([centre, centre + [square, 0.0], centre + [0.0, square]])
    px = project_plane_points(pts, cam, rvec, tvec)
    du = (px[1] - px[0]) / np.linalg.norm(px[1] - px[0])
    dv = (px[2] - px[0]) / np.linalg.norm(px[2] - px[0])
    up = np.array([0.0, -1.0])
    cand = {"bx": du @ up, "by": dv @ up}
    if abs(cand["bx"]) > abs(cand["by"]):  # board x is the vertical axis
        ey = np.array([1.0, 0.0]) * np.sign(cand["bx"])
        ex = np.array([0.0, 1.0]) * np.sign(dv[0])
    else:
        ey = np.array([0.0, 1.0]) * np.sign(cand["by"])
        ex = np.array([1.0, 0.0]) * np.sign(du[0])
    plate = PlateFrame(rvec, tvec, np.vstack([ex, ey]), centre)
    W, H = size
    centre_px = np.array([[W / 2, H / 2], [W / 2 + 1, H / 2], [W / 2, H / 2 + 1]])
    q = pixels_to_plane(centre_px, cam, rvec, tvec)
    a, b = q[1] - q[0], q[2] - q[0]
    mmpp = 1e3 * np.sqrt(abs(a[0] * b[1] - a[1] * b[0]))
    return Calibration(cam, float(rms), per_image, plate, plane_rms, float(mmpp),
                       {"inner_corners": list(inner_corners), "square_mm": square * 1e3})


def calibration_to_json(cal: Calibration) -> dict:
    """``camera.json`` content (CONTRACT §3), plus what rebuilds the mapping."""
    R, _ = cv2.Rodrigues(cal.plate.rvec)
    K = cal.camera.camera_matrix
    # homography: board plane [mm] -> undistorted pixels
    Hm = K @ np.column_stack([R[:, 0] * 1e-3, R[:, 1] * 1e-3, cal.plate.tvec])
    return {
        "camera_matrix": K.tolist(),
        "dist_coeffs": cal.camera.dist_coeffs.tolist(),
        "rms_reprojection_px": cal.rms_reprojection_px,
        "image_size": list(cal.camera.image_size),
        "plane": {
            "rvec": cal.plate.rvec.tolist(),
            "tvec_mm": (cal.plate.tvec * 1e3).tolist(),
            "homography_board_mm_to_undistorted_px": (Hm / Hm[2, 2]).tolist(),
            "plate_axes_in_board": cal.plate.axes.tolist(),
            "plate_origin_in_board_mm": (cal.plate.origin * 1e3).tolist(),
            "rms_reprojection_px": cal.plane_rms_px,
            "frame": "origin at the centre of the plane board's inner-corner grid; x toward image right, "
                     "y toward image up, in the plate plane [mm]",
        },
        "mm_per_px": cal.mm_per_px,
        "board": cal.board,
        "per_image": cal.per_image,
    }


def calibration_from_json(d: dict, source: str = "camera.json") -> Calibration:
    """Rebuild a :class:`Calibration` from :func:`calibration_to_json` output."""
    try:
        cam = CameraModel(np.array(d["camera_matrix"], float), np.array(d["dist_coeffs"], float),
                          tuple(d["image_size"]))
        pl = d["plane"]
        plate = PlateFrame(np.array(pl["rvec"], float), np.array(pl["tvec_mm"], float) * 1e-3,
                           np.array(pl["plate_axes_in_board"], float),
                           np.array(pl["plate_origin_in_board_mm"], float) * 1e-3)
        return Calibration(cam, float(d["rms_reprojection_px"]), list(d.get("per_image", [])), plate,
                           float(pl.get("rms_reprojection_px", np.nan)), float(d["mm_per_px"]),
                           dict(d.get("board", {})))
    except (KeyError, TypeError, ValueError) as e:
        raise ShoerigInputError(f"{source}: not a shoerig camera file ({e})") from None

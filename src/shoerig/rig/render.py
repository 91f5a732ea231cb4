"""Rendering of rig frames and calibration images through the camera model.

Every pixel is split into ``S × S`` samples; each sample is mapped through
the inverse camera model (undistortion, ray–plane intersection, see
:func:`shoerig.vision.camera.plane_pixel_grid`) onto the plane it sees, the
scene is evaluated there with edges anti-aliased by a signed-distance
coverage over the sample's footprint, and the samples are averaged. The
marker's image is therefore exactly what the camera model makes of the true
marker, which the tests check against ``cv2.projectPoints``.

Sensor model per frame: radiance × vignetting × illumination (mains
flicker), motion blur by averaging sub-exposure renders, shot noise
(variance = signal / gain) and read noise, 8-bit quantisation.

Plane coordinates [m]; image arrays ``[row, col]``; intensities in [0, 1]
before the sensor.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from ..shoegear import Lever
from ..vision.camera import CameraModel, plane_pixel_grid, project_plane_points

__all__ = ["SceneGeometry", "Imaging", "PlateRenderer", "render_board_image", "board_object_points",
           "downsample", "vignette", "sensor"]


@dataclass(frozen=True)
class SceneGeometry:
    """Where things are in the plate plane (the plane board's frame, X right, Y up).

    Attributes
    ----------
    pivot : tuple of float
        Pivot (rotating shaft) position [m].
    plate_half_size : tuple of float
        Half length along the arm and half height of the visible plate [m].
    marker_half_length : float
        Half span of each bar of the ``+`` [m].
    marker_half_width : float
        Half width of each bar of the ``+`` [m].
    plate_texture : float
        Amplitude of the plate's brushed-metal texture [-].
    """

    pivot: tuple = (-0.4248, -0.0176)
    plate_half_size: tuple = (0.034, 0.012)
    marker_half_length: float = 0.008
    marker_half_width: float = 0.0015
    plate_texture: float = 0.015


@dataclass(frozen=True)
class Imaging:
    """Sensor and illumination settings.

    Attributes
    ----------
    exposure : float
        Exposure time [s] (motion blur).
    read_noise : float
        Read noise, standard deviation [DN].
    gain : float
        Electrons per DN; shot-noise variance is ``signal / gain`` [e-/DN].
    flicker_amplitude : float
        Relative amplitude of the mains illumination ripple [-].
    flicker_frequency : float
        Ripple frequency [Hz] (100 Hz for 50 Hz mains).
    vignetting : float
        Relative fall-off of brightness at the image corners [-].
    brightness : float
        DN of a perfectly white surface at the image centre [DN].
    supersample : int
        Samples per pixel along each axis [-].
    """

    exposure: float = 0.002
    read_noise: float = 1.0
    gain: float = 20.0
    flicker_amplitude: float = 0.02
    flicker_frequency: float = 100.0
    vignetting: float = 0.2
    brightness: float = 245.0
    supersample: int = 2


# ---------------------------------------------------------------- coverage
def _coverage(sdf, footprint):
    """Area fraction inside a shape from its signed distance [m] and sample footprint [m]."""
    return np.clip(0.5 - sdf / footprint, 0.0, 1.0)


def _sdf_box(u, w, hu, hw):
    """Signed distance [m] to an axis-aligned box of half sizes (hu, hw) centred at 0."""
    qu = np.abs(u) - hu
    qw = np.abs(w) - hw
    outside = np.hypot(np.maximum(qu, 0.0), np.maximum(qw, 0.0))
    inside = np.minimum(np.maximum(qu, qw), 0.0)
    return outside + inside


def _sdf_plus(u, w, half_length, half_width):
    return np.minimum(_sdf_box(u, w, half_length, half_width), _sdf_box(u, w, half_width, half_length))


def _sdf_circle(u, w, r):
    return np.hypot(u, w) - r


def _value_noise(shape, rng, scales=(4, 16, 64), weights=(0.5, 0.3, 0.2)):
    """Smooth random texture of a given shape, zero mean, about unit spread.

    Each octave is white noise on a grid ``scale`` times coarser, upsampled
    bicubically (cheap, and smooth at the scale).
    """
    h, w = shape
    out = np.zeros(shape, np.float32)
    for s, wgt in zip(scales, weights):
        n = rng.standard_normal((h // s + 3, w // s + 3)).astype(np.float32)
        up = cv2.resize(n, ((w // s + 3) * s, (h // s + 3) * s), interpolation=cv2.INTER_CUBIC)
        up = up[s:s + h, s:s + w]
        out += wgt * up / (up.std() + 1e-12)
    return out


class _PlaneTexture:
    """A random texture defined in plane coordinates, sampled bilinearly."""

    def __init__(self, rng, extent=0.25, resolution=1e-4):
        self.extent = extent
        self.res = resolution
        n = int(round(2 * extent / resolution))
        self.img = _value_noise((n, n), rng, scales=(16, 48, 160), weights=(0.4, 0.35, 0.25))

    def __call__(self, X, Y):
        mu = ((X + self.extent) / self.res).astype(np.float32)
        mv = ((self.extent - Y) / self.res).astype(np.float32)
        return cv2.remap(self.img, mu, mv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


def _background(X, Y, fp, rng):
    """Static rig background at plane coordinates [m]: texture, structure, distractors."""
    tex = _PlaneTexture(rng)
    v = 0.45 + 0.06 * tex(X, Y)  # grain 1.6–16 mm: painted steel, not sandpaper
    # rig structure: a vertical post and a horizontal rail behind the plate
    post = _coverage(_sdf_box(X - 0.070, Y, 0.010, 1.0), fp)
    v = post * (0.62 + 0.02 * tex(Y, X)) + (1 - post) * v
    rail = _coverage(_sdf_box(X, Y - 0.058, 1.0, 0.004), fp)
    v = rail * 0.30 + (1 - rail) * v
    # bolts with cross-head (Phillips) slots: small '+' shapes, a realistic distractor
    for bx, by in [(0.070, 0.040), (0.070, -0.040), (-0.075, -0.055)]:
        head = _coverage(_sdf_circle(X - bx, Y - by, 0.005), fp)
        v = head * 0.72 + (1 - head) * v
        slot = _coverage(_sdf_plus(X - bx, Y - by, 0.003, 0.0006), fp)
        v = slot * 0.25 + (1 - slot) * v
    # painted marks that are not the marker: an 'x', a 'T', an 'L', a disc
    c, s = math.cos(math.pi / 4), math.sin(math.pi / 4)
    ux, wx = c * (X + 0.075) + s * (Y - 0.030), -s * (X + 0.075) + c * (Y - 0.030)
    x_mark = _coverage(_sdf_plus(ux, wx, 0.007, 0.0013), fp)
    v = x_mark * 0.85 + (1 - x_mark) * v
    t_mark = _coverage(np.minimum(_sdf_box(X + 0.080, Y + 0.020, 0.007, 0.0012),
                                  _sdf_box(X + 0.080, Y + 0.026, 0.0012, 0.007)), fp)
    v = t_mark * 0.8 + (1 - t_mark) * v
    l_mark = _coverage(np.minimum(_sdf_box(X - 0.060, Y + 0.062, 0.006, 0.0012),
                                  _sdf_box(X - 0.0552, Y + 0.056, 0.0012, 0.006)), fp)
    v = l_mark * 0.8 + (1 - l_mark) * v
    disc = _coverage(_sdf_circle(X + 0.070, Y - 0.000, 0.004), fp)
    v = disc * 0.9 + (1 - disc) * v
    return v


#: reflectance of the plate and of the painted marker [-]
PLATE_VALUE = 0.20
MARKER_VALUE = 0.88
#: length of the arm visible beside the plate, from the plate centre [m]
_ARM_VISIBLE = 0.10


def _window(u, w, u_lo, u_hi, w_half, spacing=None):
    """Row and column slices of the samples where ``u_lo < u < u_hi`` and ``|w| < w_half`` may hold.

    (None when no sample does.) Shapes outside these bounds cover nothing, so
    evaluating them only inside gives the same numbers as everywhere. With
    the samples' ``spacing`` in the plane [m], the test runs on every 4th
    sample with the bounds widened by 8 spacings (a sample's nearest tested
    one is at most 2 rows and 2 columns away, under 3 spacings), and the
    window found is widened by 4 samples: a superset, so the same numbers.
    """
    S = 4
    if spacing is not None and min(u.shape) > 8 * S:
        e = 2 * S * spacing
        us, ws = u[::S, ::S], w[::S, ::S]
        m = (us > u_lo - e) & (us < u_hi + e) & (np.abs(ws) < w_half + e)
        rows, cols = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))
        if rows.size == 0:
            return None
        return (slice(max(rows[0] * S - S, 0), min(rows[-1] * S + S + 1, u.shape[0])),
                slice(max(cols[0] * S - S, 0), min(cols[-1] * S + S + 1, u.shape[1])))
    m = (u > u_lo) & (u < u_hi) & (np.abs(w) < w_half)
    rows, cols = np.flatnonzero(m.any(axis=1)), np.flatnonzero(m.any(axis=0))
    if rows.size == 0:
        return None
    return slice(rows[0], rows[-1] + 1), slice(cols[0], cols[-1] + 1)


def _moving_layer(X, Y, cx, cy, phi, geom: SceneGeometry, fp, look=None, plate_tex=None):
    """Coverage and intensity of the arm, plate and marker at plane points.

    The plate's centre (the marker's centre) is at ``(cx, cy)`` [m] and the
    arm is rotated by ``phi`` [rad] from its angle at the stop. ``look``
    (:class:`shoerig.rig.looks.Look`, None: the paper's) draws the marker
    and the paint near it; ``plate_tex`` is its random plate texture.

    The arm and the plate (with its paint) are evaluated only inside their
    own bounds plus two sample footprints: beyond them every coverage is
    exactly zero, so the numbers are those of evaluating them everywhere.
    """
    c, s = math.cos(phi), math.sin(phi)
    dx, dy = X - cx, Y - cy
    u = c * dx + s * dy
    w = -s * dx + c * dy
    hu, hw = geom.plate_half_size
    back = np.float32(0.40)
    alpha = np.zeros(u.shape, dtype=u.dtype)
    arm = _window(u, w, -_ARM_VISIBLE - 1e-3 - 2 * fp, -hu + 1e-3 + 2 * fp, 0.006 + 2 * fp, spacing=fp)
    if arm is not None:
        ua, wa = u[arm], w[arm]
        alpha[arm] = _coverage(_sdf_box(ua + 0.5 * (_ARM_VISIBLE + hu), wa, 0.5 * (_ARM_VISIBLE - hu) + 1e-3, 0.006), fp)
    pw = _window(u, w, -hu - 2 * fp, hu + 2 * fp, hw + 2 * fp, spacing=fp)
    if pw is None:
        return alpha, np.full(u.shape, back, dtype=u.dtype)
    up, wp = u[pw], w[pw]
    a_plate = _coverage(_sdf_box(up, wp, hu, hw), fp)
    if look is not None:
        from .looks import marker_layer

        pv = look.plate_value if look.plate_value is not None else PLATE_VALUE
        plate_val = pv + look.plate_texture * np.sin(2 * math.pi * wp / 0.0013) * np.sin(2 * math.pi * up / 0.011)
        if plate_tex is not None and look.plate_noise > 0:
            plate_val = plate_val + look.plate_noise * plate_tex(up, wp)
        plate_val = marker_layer(up, wp, look, geom, fp, plate_val)
        vp = a_plate * plate_val + (1 - a_plate) * back
    else:
        a_mark = _coverage(_sdf_plus(up, wp, geom.marker_half_length, geom.marker_half_width), fp)
        plate_val = PLATE_VALUE + geom.plate_texture * np.sin(2 * math.pi * wp / 0.0013) * np.sin(2 * math.pi * up / 0.011)
        vp = a_plate * plate_val + (1 - a_plate) * back
        vp = a_mark * MARKER_VALUE + (1 - a_mark) * vp
    val = np.full(u.shape, back, dtype=np.result_type(vp, u))
    val[pw] = vp
    alpha[pw] = np.maximum(alpha[pw], a_plate)
    return alpha, val


def downsample(a, S):
    """Average ``S × S`` sub-pixel samples into pixels: (H·S, W·S) -> (H, W)."""
    h, w = a.shape[0] // S, a.shape[1] // S
    b = a.reshape(h, S, w, S)
    if S == 2 and np.issubdtype(a.dtype, np.floating):
        # the same sums in the same order as numpy's mean over (1, 3), without its slow strided reduction
        return ((b[:, 0, :, 0] + b[:, 0, :, 1]) + (b[:, 1, :, 0] + b[:, 1, :, 1])) / a.dtype.type(4)
    return b.mean(axis=(1, 3))


def vignette(size, amount):
    """Relative brightness (H, W) falling by ``amount`` [-] toward the corners (quadratic in radius)."""
    W, H = size
    uu, vv = np.meshgrid(np.arange(W), np.arange(H))
    r2 = ((uu - W / 2) ** 2 + (vv - H / 2) ** 2) / ((W / 2) ** 2 + (H / 2) ** 2)
    return (1.0 - amount * r2).astype(np.float32)


class PlateRenderer:
    """Renders the plate plane as the rig camera sees it.

    Parameters
    ----------
    cam : CameraModel
    rvec, tvec : array_like
        Plate-plane-to-camera pose.
    geometry : SceneGeometry
    lever : Lever
    imaging : Imaging
    seed : int
        Seed of the background texture.
    look : Look, optional
        The scene's look (:mod:`shoerig.rig.looks`); None or ``PAPER``:
        the paper's, rendered exactly as before looks existed.
    background : ndarray, optional
        The static background at sample resolution (another renderer's
        ``bg_samples`` with the same camera, pose and seed), to skip making it.
    """

    def __init__(self, cam: CameraModel, rvec, tvec, geometry: SceneGeometry, lever: Lever,
                 imaging: Imaging, seed: int = 0, look=None, background=None):
        self.cam = cam
        self.rvec = np.asarray(rvec, float)
        self.tvec = np.asarray(tvec, float)
        self.geom = geometry
        self.lever = lever
        self.im = imaging
        S = imaging.supersample
        self.S = S
        self.X, self.Y = plane_pixel_grid(cam, rvec, tvec, supersample=S)
        W, H = cam.image_size
        # sample footprint in the plane [m]: local spacing of neighbouring samples
        dxc = np.hypot(np.gradient(self.X, axis=1), np.gradient(self.Y, axis=1))
        self.fp = float(np.median(dxc))
        rng = np.random.default_rng(seed)
        if background is not None:
            self.bg_samples = background
        else:
            self.bg_samples = _background(self.X, self.Y, self.fp, rng).astype(np.float32)
        self.bg = downsample(self.bg_samples, S)
        self.vignette = vignette(cam.image_size, imaging.vignetting)
        self.mm_per_px = self.fp * S * 1e3
        self.look = None if look is None or look.is_paper else look
        self.plate_tex = None
        if self.look is not None:
            from .looks import illumination

            lrng = np.random.default_rng([0 if look.seed is None else look.seed, 2222])
            self.plate_tex = _PlaneTexture(lrng, extent=0.05, resolution=1e-4)
            L = look.half_length if look.half_length is not None else geometry.marker_half_length
            cx, cy, _ = self.plate_pose(np.array([0.0]))
            E = illumination(self.X, self.Y, look, (float(cx[0]), float(cy[0])), 2 * L)
            self.vignette = (self.vignette * downsample(E, S)).astype(np.float32)

    def plate_pose(self, deflection):
        """Plate centre [m] in the plane and arm rotation [rad] at deflection(s) [m]."""
        x, y = self.lever.plate_position(deflection)
        phi = self.lever.arm_angle(deflection) - self.lever.stop_angle
        return x + self.geom.pivot[0], y + self.geom.pivot[1], phi

    def marker_pixel(self, deflection):
        """Where the camera model projects the true marker centre [px], shape (N, 2)."""
        cx, cy, _ = self.plate_pose(np.atleast_1d(deflection))
        return project_plane_points(np.column_stack([cx, cy]), self.cam, self.rvec, self.tvec)

    def radiance(self, deflections, occluders=()):
        """Noise-free image in [0, 1] (before vignetting and illumination).

        Parameters
        ----------
        deflections : array_like
            Plate deflections [m] at equally spaced sub-exposure instants, in
            time order; the middle one is rendered and the exposure's motion
            blur is applied as the exact convolution of the moving layer with
            its path (the layer translates over a static background; its
            rotation within one exposure is below 1e-4 rad).
        occluders : sequence of tuple
            ``(x0, y0, x1, y1)`` rectangles [m] in the plane, in front of
            everything (a hand, a cable), drawn dark.
        """
        d = np.atleast_1d(np.asarray(deflections, float))
        cx, cy, phi = self.plate_pose(d)
        mid = len(d) // 2
        if len(d) % 2 == 0:  # even count: render at the mean of the two middle poses
            dm = 0.5 * (d[mid - 1] + d[mid])
            cxm, cym, phim = self.plate_pose(np.array([dm]))
            cxm, cym, phim = float(cxm[0]), float(cym[0]), float(phim[0])
        else:
            cxm, cym, phim = float(cx[mid]), float(cy[mid]), float(phi[mid])
        hu, hw = self.geom.plate_half_size
        S = self.S
        # the blur path in sample coordinates, relative to the rendered pose
        path = project_plane_points(np.column_stack([cx, cy]), self.cam, self.rvec, self.tvec)
        cpx = project_plane_points(np.array([[cxm, cym]]), self.cam, self.rvec, self.tvec)[0]
        offs = (path - cpx) * S
        reach = int(np.ceil(np.abs(offs).max())) + 1 if len(d) > 1 else 0
        # bounding box in pixels of the moving layer (and blur reach, occluders)
        c, s_ = math.cos(phim), math.sin(phim)
        corners = [(cxm + c * u - s_ * w, cym + s_ * u + c * w)
                   for u, w in [(-_ARM_VISIBLE - 0.01, -hw), (-_ARM_VISIBLE - 0.01, hw), (hu, -hw), (hu, hw)]]
        for x0, y0, x1, y1 in occluders:
            corners += [(x0, y0), (x1, y1), (x0, y1), (x1, y0)]
        px = project_plane_points(np.array(corners), self.cam, self.rvec, self.tvec)
        W, H = self.cam.image_size
        m = 4 + reach // S + 1
        u0 = int(np.clip(np.floor(px[:, 0].min()) - m, 0, W))
        u1 = int(np.clip(np.ceil(px[:, 0].max()) + m + 1, 0, W))
        v0 = int(np.clip(np.floor(px[:, 1].min()) - m, 0, H))
        v1 = int(np.clip(np.ceil(px[:, 1].max()) + m + 1, 0, H))
        img = self.bg.copy()
        if u1 <= u0 or v1 <= v0:
            return img
        Xs = self.X[v0 * S:v1 * S, u0 * S:u1 * S]
        Ys = self.Y[v0 * S:v1 * S, u0 * S:u1 * S]
        bgs = self.bg_samples[v0 * S:v1 * S, u0 * S:u1 * S]
        a, val = _moving_layer(Xs, Ys, cxm, cym, phim, self.geom, self.fp, self.look, self.plate_tex)
        av = (a * val).astype(np.float32)
        a = a.astype(np.float32)
        if reach > 0:
            kern = _path_kernel(offs, reach)
            av = cv2.filter2D(av, -1, kern, borderType=cv2.BORDER_CONSTANT)
            a = cv2.filter2D(a, -1, kern, borderType=cv2.BORDER_CONSTANT)
        acc = av + (1 - a) * bgs
        for x0, y0, x1, y1 in occluders:
            ao = _coverage(_sdf_box(Xs - 0.5 * (x0 + x1), Ys - 0.5 * (y0 + y1),
                                    0.5 * abs(x1 - x0), 0.5 * abs(y1 - y0)), self.fp)
            acc = ao * 0.08 + (1 - ao) * acc
        img[v0:v1, u0:u1] = downsample(acc, S)
        return img

    def frame(self, deflections, t_mid: float, rng, occluders=(), flicker_phase: float = 0.0):
        """An 8-bit frame: radiance through vignetting, flicker, noise, quantisation.

        Parameters
        ----------
        deflections : array_like
            Sub-exposure deflections [m].
        t_mid : float
            Mid-exposure time [s] (sets the flicker phase).
        rng : numpy.random.Generator
            Noise source.
        occluders : sequence of tuple
            See :meth:`radiance`.
        flicker_phase : float
            Phase of the mains ripple [rad].
        """
        # a plate at rest (stuck by friction, on its stop, or settled) renders the same
        # radiance frame after frame: the last one is kept (exactly the same values)
        key = (np.asarray(deflections, float).tobytes(), tuple(map(tuple, occluders)))
        if getattr(self, "_last_key", None) != key:
            self._last_key, self._last_L = key, self.radiance(deflections, occluders) * self.vignette
        return sensor(self._last_L, self.im, t_mid, rng, flicker_phase)


def _path_kernel(offs, reach):
    """Correlation kernel that averages a layer over sample offsets (u, v).

    Each offset is splatted bilinearly; ``cv2.filter2D`` correlates, so the
    kernel is mirrored to produce the image of a layer displaced by ``offs``.
    """
    n = 2 * reach + 1
    k = np.zeros((n, n), np.float32)
    for du, dv in offs:
        # output(x) = sum_k input(x - off): correlation kernel at -off
        x, y = reach - du, reach - dv
        x0, y0 = int(np.floor(x)), int(np.floor(y))
        fx, fy = x - x0, y - y0
        k[y0, x0] += (1 - fx) * (1 - fy)
        k[y0, x0 + 1] += fx * (1 - fy)
        k[y0 + 1, x0] += (1 - fx) * fy
        k[y0 + 1, x0 + 1] += fx * fy
    return k / len(offs)


def sensor(L, im: Imaging, t_mid, rng, flicker_phase=0.0):
    """Radiance in [0, 1] to an 8-bit image with illumination ripple and noise."""
    g = 1.0 + im.flicker_amplitude * math.sin(2 * math.pi * im.flicker_frequency * t_mid + flicker_phase)
    dn = (im.brightness * g) * L
    sigma = np.sqrt(np.maximum(dn, 0) / im.gain + im.read_noise**2)
    dn = dn + sigma * rng.standard_normal(dn.shape, dtype=np.float32)
    return np.clip(np.rint(dn), 0, 255).astype(np.uint8)


# --------------------------------------------------------------- the board
def board_object_points(inner_corners, square):
    """Inner-corner coordinates of a chessboard in its own plane [m].

    Ordered as OpenCV's ``findChessboardCorners`` returns them: row by row,
    ``inner_corners[0]`` corners per row. Corner ``(i, j)`` is at
    ``(i·square, j·square, 0)``.
    """
    nx, ny = inner_corners
    g = np.mgrid[0:nx, 0:ny].T.reshape(-1, 2).astype(float) * square
    return np.column_stack([g, np.zeros(len(g))])


def _tri(x):
    """Integral of the unit square wave (+1 on (0,1), -1 on (1,2)) from 0 to x."""
    return 1.0 - np.abs(np.mod(x, 2.0) - 1.0)


def _box_filtered_square(x, w):
    """Square wave of period 2 averaged over a window of width w (same units)."""
    w = np.maximum(w, 1e-6)
    return (_tri(x + w / 2) - _tri(x - w / 2)) / w


def board_reflectance(X, Y, inner_corners, square, fp, background):
    """Chessboard (with a white quiet zone of one square) over a background.

    ``X, Y`` are board-plane coordinates [m] of image samples, ``fp`` their
    footprint [m]; corner ``(i, j)`` is at ``(i·square, j·square)``.
    """
    nx, ny = inner_corners
    cxm, cym = (nx - 1) / 2 * square, (ny - 1) / 2 * square
    hx, hy = (nx + 3) / 2 * square, (ny + 3) / 2 * square
    # the board covers nothing beyond its edge plus two footprints: evaluated only inside that window
    m = 2 * float(np.max(fp))
    win = _window(X - cxm, Y - cym, -hx - m, hx + m, hy + m, spacing=m / 2)
    if win is None:
        return np.array(np.broadcast_to(background, np.shape(X)))
    bg_all = np.broadcast_to(background, np.shape(X))
    X, Y, bg = X[win], Y[win], bg_all[win]
    fp = fp[win] if np.ndim(fp) else fp
    xs = X / square + 1.0  # squares start one square before the first corner
    ys = Y / square + 1.0
    wsq = fp / square
    checker = _box_filtered_square(xs, wsq) * _box_filtered_square(ys, wsq)  # in [-1, 1]
    black, white = 0.06, 0.86
    val = 0.5 * (white + black) + 0.5 * (white - black) * checker
    # the checker area: (nx+1) x (ny+1) squares; then one white square of margin
    a_check = _coverage(_sdf_box(X - cxm, Y - cym, (nx + 1) / 2 * square, (ny + 1) / 2 * square), fp)
    a_board = _coverage(_sdf_box(X - cxm, Y - cym, hx, hy), fp)
    val = a_check * val + (1 - a_check) * 0.9
    inside = a_board * val + (1 - a_board) * bg
    out = np.array(bg_all, dtype=inside.dtype)
    out[win] = inside
    return out


def render_board_image(cam: CameraModel, rvec, tvec, inner_corners, square, imaging: Imaging, rng,
                       background=None):
    """An 8-bit image of a chessboard at a pose.

    Parameters
    ----------
    cam : CameraModel
    rvec, tvec : array_like
        Board-to-camera pose (board corner (0, 0) at the board origin).
    inner_corners : tuple of int
        Inner corners per row and per column.
    square : float
        Square size [m].
    imaging : Imaging
    rng : numpy.random.Generator
    background : ndarray, optional
        Radiance [0, 1] of what is behind the board, at sample resolution.
    """
    S = max(2, imaging.supersample)
    X, Y = plane_pixel_grid(cam, rvec, tvec, supersample=S)
    fp = np.hypot(np.gradient(X, axis=1), np.gradient(Y, axis=1))
    if background is None:
        background = 0.35 + 0.08 * _value_noise(X.shape, rng, scales=(8, 32), weights=(0.5, 0.5))
    val = board_reflectance(X, Y, inner_corners, square, fp, background)
    L = downsample(val, S) * vignette(cam.image_size, imaging.vignetting)
    return sensor(L.astype(np.float32), imaging, 0.0, rng)

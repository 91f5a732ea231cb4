"""The family of scene looks the virtual rig can film.

A :class:`Look` says what the marker and its surroundings look like and how
they are lit and recorded: the marker's polarity, arm and stroke, its tilt
on the plate, paint near or touching it (a ring, a box, a crossing line),
the plate's texture, a lighting gradient, a highlight and a soft shadow,
vignetting, sensor noise, JPEG quality and the codec. ``paper`` is the look
the virtual rig has always rendered (bit for bit); :func:`random_look` draws
from ranges deliberately *wider* than what the tracker is asked to handle
(:mod:`shoerig.vision.detect`), so that the tests do not only see what the
tracker assumes.

Lengths in metres in the plate plane, angles in radians, reflectances and
relative amplitudes in [0, 1].
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import cv2
import numpy as np

__all__ = ["Look", "PAPER", "ENVELOPE", "random_look", "look_by_name", "LOOK_NAMES", "illumination", "imaging_for", "render_look_frames", "CODECS",
           "FrameWriter"]

#: codecs a look may be recorded with: MJPG AVI, MPEG-4 part 2 MP4, lossless
#: FFV1 AVI, a folder of 8-bit PNG frames, a folder of 16-bit TIFF frames
CODECS = ("mjpg", "mp4v", "ffv1", "png", "tiff16")


@dataclass(frozen=True)
class Look:
    """What the marker's scene looks like and how it is recorded.

    Attributes
    ----------
    name : str
        ``"paper"`` or a description of the draw.
    polarity : str
        ``"bright"``: paint lighter than the plate; ``"dark"``: darker.
    marker_value, plate_value : float or None
        Reflectance of the marker's paint and of the plate [-]; None: the
        renderer's (0.88 and 0.20).
    half_length, half_width : float or None
        Arm half length and bar half width of the ``+`` [m]; None: the
        scene geometry's.
    tilt : float
        Rotation of the marker on the plate [rad].
    ring : tuple or None
        ``(radius, half_thickness)`` [m] of a painted ring centred on the
        marker (crossing its arms when the radius is below the arm).
    box : tuple or None
        ``(half_size, half_thickness)`` [m] of a painted square outline
        around the marker (touching the arm tips when equal to the arm).
    line : tuple or None
        ``(angle, offset, half_thickness)`` [rad, m, m] of a painted line
        across the plate near or through the marker.
    other_paint : float or None
        Reflectance of the ring, box and line [-]; None: the marker's.
    plate_texture : float
        Amplitude of the plate's brushed texture [-] (paper: 0.015).
    plate_noise : float
        Amplitude of a smooth random plate texture (grain, stains) [-].
    gradient : tuple or None
        ``(amplitude, direction)``: illumination changing by ``amplitude``
        (relative) across the marker's full span along ``direction`` [-, rad].
    highlight : tuple or None
        ``(amplitude, radius, dx, dy)``: a Gaussian highlight of relative
        ``amplitude`` and 1/e radius [m] centred at ``(dx, dy)`` from the
        marker's rest position [m].
    shadow : tuple or None
        ``(depth, direction, offset, softness)``: a soft shadow edge across
        the marker, darkening by ``depth`` (relative) beyond a line at
        ``offset`` [m] from the marker's rest position, its penumbra
        ``softness`` wide [m].
    vignetting, read_noise, gain : float or None
        Sensor settings replacing the imaging's (see
        :class:`shoerig.rig.render.Imaging`); None: unchanged.
    brightness : float or None
        DN of a white surface (above 255: saturated paint) [DN].
    jpeg_quality : int or None
        MJPG quality [0–100]; None: the rig's.
    codec : str or None
        One of :data:`CODECS`; None: the rig's ``video_format``.
    distractors : bool
        Paint a ``×``, a ``T``, an ``L`` and a cross-head bolt on the plate
        beside the marker (at ±2.7 arm lengths along the plate).
    seed : int or None
        The seed of a random draw.
    """

    name: str = "paper"
    polarity: str = "bright"
    marker_value: float | None = None
    plate_value: float | None = None
    half_length: float | None = None
    half_width: float | None = None
    tilt: float = 0.0
    ring: tuple | None = None
    box: tuple | None = None
    line: tuple | None = None
    other_paint: float | None = None
    plate_texture: float = 0.015
    plate_noise: float = 0.0
    gradient: tuple | None = None
    highlight: tuple | None = None
    shadow: tuple | None = None
    vignetting: float | None = None
    read_noise: float | None = None
    gain: float | None = None
    brightness: float | None = None
    jpeg_quality: int | None = None
    codec: str | None = None
    distractors: bool = False
    seed: int | None = None

    @property
    def is_paper(self) -> bool:
        """True for the look the virtual rig renders by default (nothing changed)."""
        return self == PAPER

    def to_json(self) -> dict:
        """The look as plain JSON (truth.json's ``look``)."""
        return asdict(self)


PAPER = Look()


def _u(rng, lo, hi):
    return float(rng.uniform(lo, hi))


def random_look(seed: int, *, pixel: float = 2.2e-4, envelope: bool = False) -> Look:
    """A look drawn at random, every factor at once.

    Parameters
    ----------
    seed : int
        Seeds the draw.
    pixel : float
        Plate-plane size of a pixel [m] (sets arm lengths in pixels).
    envelope : bool
        Draw only inside the envelope the tracker states
        (:data:`ENVELOPE`) instead of the wider family.

    Returns
    -------
    Look

    Notes
    -----
    Ranges (wider than the tracker's stated envelope where that is
    meaningful): arm 8–45 px (the plate is 24 mm high), stroke 10–45 % of the arm, tilt ±35°,
    contrast 0.05–0.7 of white, either polarity, a ring (half the draws),
    a box or a line (a third each), texture up to 0.05, a gradient up to
    50 % across the marker, a highlight and a shadow (a third each),
    vignetting 0–0.5, read noise 0.3–3 DN, JPEG quality 50–98, any codec.
    """
    rng = np.random.default_rng([seed, 1111])
    env = ENVELOPE if envelope else None
    L = _u(rng, 8, 45) * pixel if env is None else _u(rng, 12, 45) * pixel
    w = 0.5 * _u(rng, 0.10, 0.45) * L if env is None else 0.5 * _u(rng, 0.12, 0.40) * L
    pol = "bright" if rng.random() < 0.5 else "dark"
    plate = _u(rng, 0.15, 0.6)
    contrast = _u(rng, 0.05, 0.7) if env is None else _u(rng, 0.1, 0.7)
    if pol == "bright":
        mark = min(0.98, plate + contrast)
    else:
        plate = max(plate, contrast + 0.1)
        mark = max(0.02, plate - contrast)
    ring = box = line = None
    if rng.random() < 0.5:
        ring = (_u(rng, 0.6, 1.6) * L, _u(rng, 0.3, 1.2) * w) if env is None else \
            (_u(rng, 0.6, 1.6) * L, _u(rng, 0.3, 0.6) * w)
    r = rng.random()
    if r < 1 / 3:
        box = (_u(rng, 1.0, 1.6) * L, _u(rng, 0.3, 1.0) * w)
    elif r < 2 / 3:
        line = (_u(rng, 0, math.pi), _u(rng, -1.2, 1.2) * L, _u(rng, 0.3, 1.0) * w)
    grad = (_u(rng, 0, 0.5), _u(rng, 0, 2 * math.pi)) if rng.random() < 0.6 else None
    hl = (_u(rng, 0.1, 0.5), _u(rng, 0.5, 2.0) * L, _u(rng, -L, L), _u(rng, -L, L)) if rng.random() < 1 / 3 else None
    sh = (_u(rng, 0.1, 0.5), _u(rng, 0, 2 * math.pi), _u(rng, -0.7, 0.7) * L, _u(rng, 0.2, 1.0) * L) \
        if rng.random() < 1 / 3 else None
    return Look(
        name=f"random-{seed}", polarity=pol, marker_value=mark, plate_value=plate, half_length=L, half_width=w,
        tilt=_u(rng, -math.radians(35 if env is None else 28), math.radians(35 if env is None else 28)),
        ring=ring, box=box, line=line if env is None else None,
        other_paint=_u(rng, 0.05, 0.95) if rng.random() < 0.5 else None,
        plate_texture=_u(rng, 0, 0.05), plate_noise=_u(rng, 0, 0.04), gradient=grad, highlight=hl,
        shadow=sh if env is None else None,
        vignetting=_u(rng, 0, 0.5), read_noise=_u(rng, 0.3, 3.0), gain=_u(rng, 5, 80),
        brightness=_u(rng, 200, 300) if rng.random() < 0.2 else None,
        jpeg_quality=int(rng.integers(50, 99)), codec=str(rng.choice(CODECS)), seed=int(seed))


#: the envelope of the random draws with ``envelope=True``: what the tracker is
#: asked to handle and meets the issue's bar on (a subset of the spec's: the
#: benchmark states what lies outside it)
ENVELOPE = {"arm_px": (12, 45), "stroke_over_arm": (0.12, 0.40), "tilt_deg": 28, "contrast": 0.1,
            "ring_half_thickness_over_half_width": 0.6, "line": False, "shadow": False}

#: named looks for ``virtual-rig --look``
LOOK_NAMES = ("paper", "random")


def look_by_name(name: str, seed: int = 0) -> Look:
    """``paper`` or ``random`` (drawn from ``seed``)."""
    from ..errors import ShoerigInputError

    if name == "paper":
        return PAPER
    if name == "random":
        return random_look(seed)
    raise ShoerigInputError(f"unknown look {name!r} (known: {', '.join(LOOK_NAMES)})")


# ------------------------------------------------------------- rendering
def _sdf_box(u, w, hu, hw):
    qu = np.abs(u) - hu
    qw = np.abs(w) - hw
    return np.hypot(np.maximum(qu, 0.0), np.maximum(qw, 0.0)) + np.minimum(np.maximum(qu, qw), 0.0)


def marker_layer(u, w, look: Look, geom, fp, plate_val):
    """Intensity of the plate with the look's marker and nearby paint at plate-frame points.

    Parameters
    ----------
    u, w : ndarray
        Coordinates along and across the plate from the marker centre [m].
    look : Look
    geom : SceneGeometry
    fp : float
        Sample footprint [m].
    plate_val : ndarray
        The plate's reflectance there (texture included) [-].

    Returns
    -------
    ndarray
        Reflectance [-].
    """
    from .render import _coverage, _sdf_plus, _window

    L = look.half_length if look.half_length is not None else geom.marker_half_length
    hw = look.half_width if look.half_width is not None else geom.marker_half_width
    mark = look.marker_value if look.marker_value is not None else 0.88
    other = look.other_paint if look.other_paint is not None else mark
    val = np.array(plate_val, dtype=np.result_type(plate_val, u))
    m = 2 * fp   # beyond a shape's bounds plus m its coverage is exactly 0: each is painted only in its window

    def paint(extent, coverage, value):
        win = _window(u, w, -extent - m, extent + m, extent + m, spacing=fp)
        if win is not None:
            a = coverage(u[win], w[win])
            val[win] = a * value + (1 - a) * val[win]

    if look.ring is not None:
        R, t = look.ring
        paint(R + t, lambda uu, ww: _coverage(np.abs(np.hypot(uu, ww) - R) - t, fp), other)
    if look.box is not None:
        B, t = look.box
        paint(B + t, lambda uu, ww: _coverage(np.abs(_sdf_box(uu, ww, B, B)) - t, fp), other)
    if look.line is not None:   # across the whole plate
        ang, off, t = look.line
        d = -math.sin(ang) * u + math.cos(ang) * w - off
        a = _coverage(np.abs(d) - t, fp)
        val = a * other + (1 - a) * val
    if look.distractors:
        k = math.sqrt(0.5)
        ux, wx = u - 2.7 * L, w
        x_mark = _coverage(_sdf_plus(k * (ux + wx), k * (wx - ux), 0.8 * L, hw), fp)
        val = x_mark * other + (1 - x_mark) * val
        ut = u + 2.7 * L
        t_mark = _coverage(np.minimum(_sdf_box(ut, w - 0.7 * L, 0.8 * L, hw), _sdf_box(ut, w, hw, 0.7 * L)), fp)
        val = t_mark * other + (1 - t_mark) * val
        ul = u + 4.6 * L
        l_mark = _coverage(np.minimum(_sdf_box(ul - 0.6 * L, w + 0.7 * L, 0.6 * L, hw),
                                      _sdf_box(ul, w, hw, 0.7 * L)), fp)
        val = l_mark * other + (1 - l_mark) * val
        ub = u - 4.6 * L
        head = _coverage(np.hypot(ub, w) - 0.6 * L, fp)
        val = head * 0.75 + (1 - head) * val
        slot = _coverage(_sdf_plus(ub, w, 0.4 * L, 0.08 * L), fp)
        val = slot * 0.2 + (1 - slot) * val
    c, s = math.cos(look.tilt), math.sin(look.tilt)
    paint(L + hw, lambda uu, ww: _coverage(_sdf_plus(c * uu + s * ww, -s * uu + c * ww, L, hw), fp), mark)
    return val


#: static backgrounds already made, by camera, pose and seed (they do not depend on the look)
_BACKGROUNDS: dict = {}


def render_look_frames(look: Look, deflections, *, size=(288, 352), focal=1800.0, dist=(0.0, 0.0, 0.0, 0.0, 0.0),
                       offset_px=(0.0, 0.0), distance=0.40, imaging=None, seed=0, plate_half_size=None):
    """Frames of the plate at deflections, as a small camera centred on the marker sees them.

    Parameters
    ----------
    look : Look
    deflections : array_like
        Plate deflections, one frame each [m] (no motion blur); or a 2-D
        array, one row a frame: the deflections at equally spaced instants
        of its exposure (motion blur; the truth is then the exposure's mean
        centre).
    size : tuple of int
        ``(width, height)`` [px].
    focal : float
        Focal length [px].
    dist : sequence of float
        OpenCV distortion coefficients ``k1, k2, p1, p2, k3`` [-].
    offset_px : tuple of float
        Where the marker's rest position sits from the image centre [px].
    distance : float
        Camera to plate [m] (with ``focal``: the scale).
    imaging : Imaging, optional
        Sensor (default: the rig's, with the look's changes).
    seed : int
        Seed of the noise and the background.
    plate_half_size : tuple of float, optional
        Visible plate half sizes [m] (big markers need a big plate).

    Returns
    -------
    frames : list of ndarray (H, W) uint8
    maps : tuple of ndarray
        Plane coordinates ``x, y`` [m] and area [m^2] of every pixel (the
        true camera: no calibration error).
    truth : ndarray (N, 2)
        The marker's true centre in the plane [m].
    """
    from dataclasses import replace

    from ..shoegear import Lever
    from ..vision.camera import CameraModel, plane_pixel_grid, pose_look_at
    from .render import Imaging, PlateRenderer, SceneGeometry

    W, H = size
    K = np.array([[focal, 0.0, W / 2 - 0.5 + offset_px[0]], [0.0, focal, H / 2 - 0.5 + offset_px[1]], [0, 0, 1.0]])
    cam = CameraModel(K, np.array(dist, float), (W, H))
    geom = SceneGeometry()
    L = look.half_length if look.half_length is not None else geom.marker_half_length
    if plate_half_size is None:
        plate_half_size = (max(0.034, 6 * L), max(0.012, 2.2 * L))
    geom = replace(geom, plate_half_size=tuple(plate_half_size))
    lever = Lever()
    tmp = PlateRenderer.__new__(PlateRenderer)
    tmp.lever, tmp.geom = lever, geom
    cx, cy, _ = PlateRenderer.plate_pose(tmp, np.array([0.0]))
    mx, my = float(cx[0]), float(cy[0])
    pose = pose_look_at((mx + 0.004, my + 0.006, distance), (mx, my, 0.0), roll=0.01)
    im = imaging_for(look, imaging if imaging is not None else Imaging())
    key = (size, focal, tuple(dist), tuple(offset_px), distance, seed, im.supersample)
    bg = _BACKGROUNDS.get(key)
    r = PlateRenderer(cam, *pose, geom, lever, im, seed=seed, look=look, background=bg)
    if bg is None:
        if len(_BACKGROUNDS) > 8:
            _BACKGROUNDS.clear()
        _BACKGROUNDS[key] = r.bg_samples
    X, Y = plane_pixel_grid(cam, *pose, supersample=1)
    X, Y = X.astype(float), Y.astype(float)
    A = np.abs(np.gradient(X, axis=1) * np.gradient(Y, axis=0) - np.gradient(X, axis=0) * np.gradient(Y, axis=1))
    rng = np.random.default_rng([seed, 3333])
    d = np.asarray(deflections, float)
    frames = []
    for dk in d:
        f = r.frame(list(np.atleast_1d(dk)), 0.0, rng)
        if look.codec == "mjpg" or (look.codec is None and look.jpeg_quality is not None):
            q = look.jpeg_quality if look.jpeg_quality is not None else 85
            f = cv2.imdecode(cv2.imencode(".jpg", f, [cv2.IMWRITE_JPEG_QUALITY, int(q)])[1], cv2.IMREAD_GRAYSCALE)
        frames.append(f)
    if d.ndim == 2:   # the exposure's mean centre
        px, py, _ = r.plate_pose(d.ravel())
        return frames, (X, Y, A), np.column_stack([px.reshape(d.shape).mean(1), py.reshape(d.shape).mean(1)])
    px, py, _ = r.plate_pose(d)
    return frames, (X, Y, A), np.column_stack([px, py])


def illumination(X, Y, look: Look, centre, span):
    """Relative illumination (1 = as lit) at plane points [m] for a look.

    ``centre`` is the marker's rest position [m] and ``span`` its full arm
    span ``2L`` [m] (gradients are stated across it). The gradient saturates
    smoothly (``tanh``) far from the marker, so that the image stays in range.
    """
    E = np.ones_like(X, dtype=np.float32)
    x0, y0 = centre
    if look.gradient is not None:
        g, d = look.gradient
        s = ((X - x0) * math.cos(d) + (Y - y0) * math.sin(d)) / span
        E = E * (1.0 + g * np.tanh(s))  # slope g per span at the marker
    if look.highlight is not None:
        h, r, dx, dy = look.highlight
        E = E + h * np.exp(-(((X - x0 - dx) ** 2 + (Y - y0 - dy) ** 2) / (r * r)))
    if look.shadow is not None:
        dep, d, off, soft = look.shadow
        s = (X - x0) * math.cos(d) + (Y - y0) * math.sin(d) - off
        E = E * (1.0 - dep * 0.5 * (1.0 + np.tanh(2.0 * s / soft)))
    return E.astype(np.float32)


def imaging_for(look: Look, imaging):
    """The rig's :class:`~shoerig.rig.render.Imaging` with the look's sensor settings."""
    from dataclasses import replace

    ch = {k: getattr(look, k) for k in ("vignetting", "read_noise", "gain", "brightness")
          if getattr(look, k) is not None}
    return replace(imaging, **ch) if ch else imaging


# ------------------------------------------------------------- recording
class FrameWriter:
    """Writes 8-bit frames in a look's codec (:data:`CODECS`).

    ``mjpg`` and ``png`` go through :class:`shoerig.io.VideoSink`; ``mp4v``
    and ``ffv1`` through ``cv2.VideoWriter``; ``tiff16`` writes 16-bit TIFF
    frames scaled from 8 bits with a sub-LSB dither-free ×257.

    Parameters
    ----------
    path : str or Path
        The video file or frame folder (its suffix is chosen by
        :meth:`suffix`).
    fps : float
        Frame rate [1/s].
    size : tuple of int
        ``(width, height)`` [px].
    codec : str
    quality : int
        JPEG quality for ``mjpg`` [0–100].
    """

    def __init__(self, path, fps, size, codec, quality=85):
        from pathlib import Path

        from ..io import VideoSink

        self.codec = codec
        self.path = Path(path)
        self.size = tuple(size)
        self.n = 0
        self.sink = None
        if codec in ("mjpg", "png"):
            self.sink = VideoSink(self.path, fps, size, quality)
        elif codec in ("mp4v", "ffv1"):
            self.path.parent.mkdir(parents=True, exist_ok=True)
            four = "mp4v" if codec == "mp4v" else "FFV1"
            self.vw = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*four), fps, self.size, False)
            if not self.vw.isOpened():
                raise RuntimeError(f"OpenCV cannot write {codec} here")
        elif codec == "tiff16":
            self.path.mkdir(parents=True, exist_ok=True)
        else:
            raise ValueError(f"codec must be one of {CODECS}")

    @staticmethod
    def suffix(codec):
        """File suffix for a codec ('' for a folder of frames)."""
        return {"mjpg": ".avi", "mp4v": ".mp4", "ffv1": ".avi"}.get(codec, "")

    def write(self, frame):
        """Append one uint8 frame (height, width)."""
        if self.sink is not None:
            self.sink.write(frame)
        elif self.codec == "tiff16":
            cv2.imwrite(str(self.path / f"frame_{self.n:05d}.tif"), frame.astype(np.uint16) * 257)
        else:
            self.vw.write(frame)
        self.n += 1

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if self.sink is not None:
            if exc_type is None:
                self.sink.close()
            else:
                self.sink.abort()
        elif self.codec != "tiff16":
            self.vw.release()
        return False

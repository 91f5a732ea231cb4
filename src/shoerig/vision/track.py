"""Finding and tracking the painted ``+`` marker with sub-pixel accuracy.

Detection (:func:`find_marker`)
    Bright regions at several thresholds are split into connected
    components; each is compared with an ideal ``+`` of the same size at
    every orientation (intersection over union). The marker is the most
    ``+``-like bright component whose arms stand within 25° of the image
    axes (a painted ``×`` is a ``+`` at 45°); cross-head bolts (dark crosses
    in bright discs), ``T`` and ``L`` marks and discs score low.

Sub-pixel measurement (:class:`MarkerTracker`)
    In a window around the predicted position the marker is segmented
    (Otsu), its own levels (plate around it, paint on it) are measured, and
    each pixel gets its paint coverage ``w = (I - b)/(m - b)`` — invariant to
    illumination flicker and vignetting. Coverage is weighted by the
    pixel's plate-plane area and placed at the pixel's plate-plane
    coordinates from the calibration, so everything happens in the
    rectified plate plane where the marker is an exact ``+`` (no perspective
    bias). The centre is then found by point symmetry of the two bars: the
    offset across the horizontal bar is the coverage-weighted mean over the
    pixels nearer that bar's axis, and likewise for the vertical bar,
    iterated to convergence. Hiding one end of a bar (a cable, a hand, the
    image edge) does not move the estimate, because along a bar's length
    nothing is used.

Tracking
    A constant-velocity prediction sets the window; when the marker is not
    there (an impact can move it tens of pixels between frames) the search
    widens, then covers the whole frame. A frame where too little of the
    marker is visible, or none, is reported as lost (quality 0), never
    filled in.

``quality`` in [0, 1] is the visible fraction of the marker's reference
paint area, squared, halved again when one bar is mostly hidden.

Units: pixels in the image, metres in the plate plane.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["MarkerCandidate", "find_marker", "MarkerTracker", "TrackResult", "track_frames"]

#: largest tilt of the marker's arms from the image axes accepted at detection [rad]
MAX_TILT = math.radians(25.0)
#: fewest pixels in a candidate component
MIN_AREA_PX = 40
#: IoU with an ideal '+' that a candidate needs
MIN_IOU = 0.55


@dataclass(frozen=True)
class MarkerCandidate:
    """A ``+`` found in an image.

    Attributes
    ----------
    u, v : float
        Centroid of the component [px].
    half_length, half_width : float
        Arm half length and half width of the fitted ideal ``+`` [px].
    angle : float
        Orientation of the arms from the image axes [rad], in [-π/4, π/4).
    area : int
        Pixels in the component.
    iou : float
        Intersection over union with the ideal ``+`` [-].
    """

    u: float
    v: float
    half_length: float
    half_width: float
    angle: float
    area: int
    iou: float


_ANGLES = np.radians(np.arange(-45.0, 45.0, 2.0))


def _cross_fit(mask):
    """Fit an ideal '+' to a binary component. Returns (iou, angle, L, w) or None."""
    vv, uu = np.nonzero(mask)
    n = uu.size
    cu, cv = uu.mean(), vv.mean()
    du, dv = uu - cu, vv - cv
    r = np.hypot(du, dv)
    L = float(np.percentile(r, 99.5)) + 0.5
    disc = 64 * L * L - 16 * n
    if disc <= 0 or L < 4:
        return None
    w = (8 * L - math.sqrt(disc)) / 8  # area ≈ 8 L w − 4 w²
    if not (0.5 <= w <= 0.45 * L):
        return None
    h, wd = mask.shape
    gv, gu = np.mgrid[0:h, 0:wd]
    gu = gu - cu
    gv = gv - cv
    best = (0.0, 0.0)
    m = mask.astype(bool)
    for a in _ANGLES:
        c, s = math.cos(a), math.sin(a)
        x = c * gu + s * gv
        y = -s * gu + c * gv
        ideal = ((np.abs(x) <= L) & (np.abs(y) <= w)) | ((np.abs(x) <= w) & (np.abs(y) <= L))
        inter = np.count_nonzero(ideal & m)
        iou = inter / (np.count_nonzero(ideal | m) or 1)
        if iou > best[0]:
            best = (iou, a)
    return best[0], best[1], L, w


def find_marker(gray, roi=None, *, expected_half_length=None, shape: str = "plus") -> MarkerCandidate | None:
    """Find the painted ``+`` in an 8-bit grey image.

    Parameters
    ----------
    gray : ndarray (H, W) uint8
    roi : tuple of int, optional
        ``(x, y, w, h)`` search window [px].
    expected_half_length : float, optional
        Arm half length [px] the marker is known to have; candidates more
        than 35 % off are ignored (used when re-acquiring a lost marker).
    shape : str
        ``"plus"`` (the painted marker) or ``"any"``: the bright component
        nearest the search window's centre, whatever its shape (for footage
        of other point-symmetric targets; needs a ROI to mean anything).

    Returns
    -------
    MarkerCandidate or None
    """
    x0, y0 = 0, 0
    img = gray
    if roi is not None:
        x0, y0, w, h = (int(v) for v in roi)
        img = gray[y0:y0 + h, x0:x0 + w]
    if img.size == 0:
        return None
    blur = cv2.GaussianBlur(img, (3, 3), 0)
    if shape == "any":
        return _nearest_component(blur, x0, y0)
    otsu, _ = cv2.threshold(blur, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    hi = float(np.percentile(blur, 99.5))
    levels = sorted({int(otsu), int(0.5 * (otsu + hi)), int(0.25 * otsu + 0.75 * hi)})
    best = None
    for t in levels:
        _, bw = cv2.threshold(blur, t, 255, cv2.THRESH_BINARY)
        n, lab, stats, cents = cv2.connectedComponentsWithStats(bw, connectivity=8)
        for k in range(1, n):
            area = stats[k, cv2.CC_STAT_AREA]
            bw_k, bh_k = stats[k, cv2.CC_STAT_WIDTH], stats[k, cv2.CC_STAT_HEIGHT]
            if area < MIN_AREA_PX or bw_k < 7 or bh_k < 7:
                continue
            fill = area / (bw_k * bh_k)
            if not (0.15 < fill < 0.7):  # a '+' fills 30–55 % of its box
                continue
            ls, ts = stats[k, cv2.CC_STAT_LEFT], stats[k, cv2.CC_STAT_TOP]
            if ls == 0 or ts == 0 or ls + bw_k >= img.shape[1] or ts + bh_k >= img.shape[0]:
                continue  # cut by the search window: not a whole marker
            sub = lab[ts:ts + bh_k, ls:ls + bw_k] == k
            sub = np.pad(sub, 2)
            fit = _cross_fit(sub)
            if fit is None:
                continue
            iou, ang, L, wid = fit
            if abs(ang) > MAX_TILT or iou < MIN_IOU:
                continue
            if expected_half_length and abs(L / expected_half_length - 1) > 0.35:
                continue
            # polarity: brighter than its surroundings
            ring = cv2.dilate(sub.astype(np.uint8), np.ones((7, 7), np.uint8)).astype(bool) & ~sub
            patch = np.pad(blur[ts:ts + bh_k, ls:ls + bw_k].astype(float), 2, mode="edge")
            if patch[sub].mean() <= patch[ring].mean() + 10:
                continue
            cand = MarkerCandidate(float(cents[k, 0] + x0), float(cents[k, 1] + y0), L, wid, ang,
                                   int(area), float(iou))
            if best is None or cand.iou > best.iou:
                best = cand
    return best


def _line_at_zero(t, n, w):
    """Weighted fit n = n0 + slope·t; returns (n0, slope) (slope 0 if degenerate)."""
    s0 = w.sum()
    s1 = (w * t).sum()
    s2 = (w * t * t).sum()
    t0 = (w * n).sum()
    t1 = (w * t * n).sum()
    det = s0 * s2 - s1 * s1
    if det <= 1e-30 * max(s0 * s2, 1e-300):
        return t0 / s0, 0.0
    slope = (s0 * t1 - s1 * t0) / det
    return (t0 - slope * s1) / s0, slope


def _nearest_component(blur, x0, y0):
    """The bright (Otsu) component nearest the window centre, as a candidate."""
    _, bw = cv2.threshold(blur, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    n, lab, stats, cents = cv2.connectedComponentsWithStats(bw, connectivity=8)
    h, w = blur.shape
    best, bd = None, None
    for k in range(1, n):
        if stats[k, cv2.CC_STAT_AREA] < 9:
            continue
        d = math.hypot(cents[k, 0] - w / 2, cents[k, 1] - h / 2)
        if bd is None or d < bd:
            best, bd = k, d
    if best is None:
        return None
    bw_k, bh_k = stats[best, cv2.CC_STAT_WIDTH], stats[best, cv2.CC_STAT_HEIGHT]
    return MarkerCandidate(float(cents[best, 0] + x0), float(cents[best, 1] + y0), 0.5 * max(bw_k, bh_k),
                           0.5 * min(bw_k, bh_k), 0.0, int(stats[best, cv2.CC_STAT_AREA]), 1.0)


@dataclass
class Measurement:
    """One frame's marker measurement (plate plane [m], image [px])."""

    x: float
    y: float
    u: float
    v: float
    quality: float


class MarkerTracker:
    """Tracks the marker from frame to frame (module docstring).

    Parameters
    ----------
    plate_x, plate_y, plate_area : ndarray (H, W)
        Plate-frame coordinates [m] and plate-plane area [m^2] of every
        pixel (:meth:`shoerig.vision.calibration.Calibration.plate_maps`).
    roi : tuple of int, optional
        ``(x, y, w, h)`` where to look for the marker first [px].
    shape : str
        ``"plus"`` or ``"any"`` (see :func:`find_marker`).
    polarity : str
        ``"bright"`` (a light target on a darker ground, the painted marker)
        or ``"dark"``.
    """

    def __init__(self, plate_x, plate_y, plate_area, roi=None, shape: str = "plus", polarity: str = "bright"):
        if shape not in ("plus", "any") or polarity not in ("bright", "dark"):
            raise ValueError("shape must be 'plus' or 'any', polarity 'bright' or 'dark'")
        self.shape = shape
        self.invert = polarity == "dark"
        self.X = plate_x
        self.Y = plate_y
        self.A = plate_area
        self.H, self.W = plate_x.shape
        self.roi = roi
        self.cand = None
        self.pos = None      # last good centre [px]
        self.vel = np.zeros(2)
        self.ref_weight = None
        self.ref_bars = None
        self.ref_area = None
        self.misses = 0
        self.phi = 0.0       # orientation of the arms in the plate frame [rad]
        self._scale = 1.0    # full-depth units per 8-bit level
        self.along = None    # "x" or "y": the long axis of an elongated target
        self.fixed = None    # its held position along that axis [plate units]
        self._k3 = np.ones((3, 3), np.uint8)
        self._k5 = np.ones((5, 5), np.uint8)
        self._k11 = np.ones((11, 11), np.uint8)

    # ------------------------------------------------------------ detection
    def acquire(self, gray, roi=None) -> bool:
        """Find the marker afresh (whole image or ROI); True if found."""
        exp = self.cand.half_length if self.cand is not None else None
        c = find_marker(gray, roi if roi is not None else self.roi, expected_half_length=exp, shape=self.shape)
        if c is None and roi is None and self.roi is not None and self.cand is not None and self.shape == "plus":
            c = find_marker(gray, None, expected_half_length=exp)
        if c is None:
            return False
        if self.cand is None:
            self.cand = c
            if self.shape == "any":
                if c.half_length > 3 * c.half_width:  # a bar or an edge, not a blob
                    self.along = "x" if self._long_axis_is_x(gray, roi if roi is not None else self.roi) else "y"
            # orientation in the plate frame: image arms at c.angle; the plate
            # frame's y is up, so angles flip sign
            self.phi = -c.angle
        self.pos = np.array([c.u, c.v])
        self.vel = np.zeros(2)
        return True

    @staticmethod
    def _long_axis_is_x(gray, roi):
        x0, y0, w, h = roi if roi is not None else (0, 0, gray.shape[1], gray.shape[0])
        sub = gray[y0:y0 + h, x0:x0 + w]
        _, bw = cv2.threshold(sub, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
        vv, uu = np.nonzero(bw)
        return np.ptp(uu) >= np.ptp(vv)

    # ----------------------------------------------------------- measuring
    def _segment(self, gray, centre, radius, full=None):
        """Component of the marker in a window; returns (mask, u0, v0, crop) or None."""
        u0 = int(max(0, math.floor(centre[0] - radius)))
        v0 = int(max(0, math.floor(centre[1] - radius)))
        u1 = int(min(self.W, math.ceil(centre[0] + radius) + 1))
        v1 = int(min(self.H, math.ceil(centre[1] + radius) + 1))
        if u1 - u0 < 8 or v1 - v0 < 8:
            return None
        crop = gray[v0:v1, u0:u1]
        _, bw = cv2.threshold(crop, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
        if full is not None:  # measure on the full-depth values, segment on 8 bits
            crop = full[v0:v1, u0:u1]
        n, lab, stats, cents = cv2.connectedComponentsWithStats(bw, connectivity=8)
        if n <= 1:
            return None
        ref = self.ref_area or self.cand.area
        best, bd = None, None
        for k in range(1, n):
            a = stats[k, cv2.CC_STAT_AREA]
            if a < 0.25 * ref or a > 2.5 * ref:
                continue
            d = np.hypot(cents[k, 0] + u0 - centre[0], cents[k, 1] + v0 - centre[1])
            if d > radius:
                continue
            if bd is None or d < bd:
                best, bd = k, d
        if best is None:
            return None
        return lab == best, u0, v0, crop

    def measure(self, gray, centre, radius, full=None) -> Measurement | None:
        """Sub-pixel measurement near ``centre`` [px] within ``radius`` [px].

        ``full``: the same frame at full depth (16-bit), used for the levels
        and coverages; ``gray`` (8-bit) is used to segment.
        """
        seg = self._segment(gray, centre, radius, full)
        if seg is None:
            return None
        mask, u0, v0, crop = seg
        m8 = mask.astype(np.uint8)
        support = cv2.dilate(m8, self._k5).astype(bool)
        core = cv2.erode(m8, self._k3).astype(bool)
        if core.sum() < 10:
            core = mask
        ring = cv2.dilate(m8, self._k11).astype(bool) & ~support
        g = crop.astype(np.float32)
        if ring.sum() < 10:
            return None
        hi = float(np.median(g[core]))
        # the plate level: an upper percentile, so that a dark occluder covering
        # part of the ring does not drag it down (texture and noise shift it
        # by the same small amount everywhere, which does not bias the centre)
        lo = float(np.percentile(g[ring], 70))
        if hi - lo < 8 * self._scale:  # no contrast left: not a marker we can measure
            return None
        vs, us = np.nonzero(support)
        w = np.clip((g[vs, us] - lo) / (hi - lo), 0.0, 1.0)
        vs = vs + v0
        us = us + u0
        X = self.X[vs, us]
        Y = self.Y[vs, us]
        om = w * self.A[vs, us]
        wsum = om.sum()
        if wsum <= 0:
            return None
        cx, cy = (om * X).sum() / wsum, (om * Y).sum() / wsum
        if self.along is not None:
            if self.fixed is None:
                self.fixed = (cx, cy)
            elif self.along == "x":
                cx = self.fixed[0]
            else:
                cy = self.fixed[1]
        wh = wv = 0.0
        for _ in range(5):
            c, s = math.cos(self.phi), math.sin(self.phi)
            dx, dy = X - cx, Y - cy
            a = c * dx + s * dy
            b = -s * dx + c * dy
            # a smooth partition of unity between the bars (no hard boundary
            # to fall asymmetrically on the pixel grid), even in both axes
            r2 = a * a + b * b + 1e-30
            oh = om * (a * a / r2)
            ov = om - oh
            wh, wv = oh.sum(), ov.sum()
            if wh <= 0 or wv <= 0:
                return None
            # each bar's centre line, fitted by weighted least squares and
            # evaluated at the current centre: unbiased even when one end of
            # the bar is hidden, and it gives the bars' residual tilt
            db, th = _line_at_zero(a, b, oh)
            da, tv = _line_at_zero(b, a, ov)
            # an elongated target (a bar, an edge) has no second bar: the
            # position along it is unobservable and is held where it was
            if self.along == "x":
                da, tv = 0.0, -th
            elif self.along == "y":
                db, th = 0.0, -tv
            cx += c * da - s * db
            cy += s * da + c * db
            self.phi += 0.5 * (math.atan(th) - math.atan(tv))
            if abs(da) + abs(db) < 1e-9:
                break
        # quality: visible paint against the reference
        if self.ref_weight is None:
            self.ref_weight, self.ref_bars = wsum, (wh, wv)
            self.ref_area = int(mask.sum())
        r = wsum / self.ref_weight
        rb = min(wh / self.ref_bars[0], wv / self.ref_bars[1])
        if r < 0.5 or rb < 0.3:
            return None
        q = min(r, 1 / r) ** 2
        if rb < 0.7:
            q *= 0.5
        if q > 0.9:  # follow slow changes (blur, rotation) of the reference
            self.ref_weight = 0.95 * self.ref_weight + 0.05 * wsum
            self.ref_bars = (0.95 * self.ref_bars[0] + 0.05 * wh, 0.95 * self.ref_bars[1] + 0.05 * wv)
        wi = w
        uc = float((wi * us).sum() / wi.sum())
        vc = float((wi * vs).sum() / wi.sum())
        return Measurement(float(cx), float(cy), uc, vc, float(np.clip(q, 0.0, 1.0)))

    def update(self, gray) -> Measurement | None:
        """Measure the marker in the next frame; None when it is lost."""
        full = None
        self._scale = 1.0
        if gray.dtype == np.uint16:
            bits = max(8, int(gray.max()).bit_length())
            self._scale = (2**bits - 1) / 255.0
            full = (2**bits - 1) - gray if self.invert else gray
            gray = np.clip(np.rint(full / self._scale), 0, 255).astype(np.uint8)
        elif self.invert:
            gray = 255 - gray
        if self.cand is None or self.pos is None:
            if not self.acquire(gray):
                self.misses += 1
                return None
        L = self.cand.half_length
        pred = self.pos + self.vel
        base = 1.5 * L + 6
        for radius in (base + np.abs(self.vel).max(), 3.0 * L + 2 * np.abs(self.vel).max() + 20):
            meas = self.measure(gray, pred, radius, full)
            if meas is not None:
                break
        else:
            meas = None
            if self.acquire(gray):
                meas = self.measure(gray, self.pos, base, full)
        if meas is None:
            self.misses += 1
            if self.misses > 2:
                self.vel = np.zeros(2)
            return None
        new = np.array([meas.u, meas.v])
        if self.along == "x":
            new[0] = self.pos[0]
        elif self.along == "y":
            new[1] = self.pos[1]
        self.vel = new - self.pos if self.misses == 0 else np.zeros(2)
        self.pos = new
        self.misses = 0
        return meas


@dataclass
class TrackResult:
    """A marker track.

    Attributes
    ----------
    frame : ndarray of int
    time : ndarray of float
        [s]; NaN where no time is known.
    x, y : ndarray of float
        Plate-frame position [m]; NaN where the marker was not found.
    quality : ndarray of float
        [0, 1]; 0 where not found.
    u, v : ndarray of float
        Image position [px]; NaN where not found.
    """

    frame: np.ndarray
    time: np.ndarray
    x: np.ndarray
    y: np.ndarray
    quality: np.ndarray
    u: np.ndarray
    v: np.ndarray

    def to_pandas(self):
        """Track CSV columns (CONTRACT §3): frame, time_s, x_mm, y_mm, quality (+ u_px, v_px)."""
        import pandas as pd

        return pd.DataFrame({"frame": self.frame, "time_s": self.time, "x_mm": self.x * 1e3,
                             "y_mm": self.y * 1e3, "quality": self.quality, "u_px": self.u, "v_px": self.v})


def track_frames(frames, plate_maps, *, times=None, roi=None, first_search=10, progress=None,
                 shape: str = "plus", polarity: str = "bright") -> TrackResult:
    """Track the marker through an iterable of 8-bit grey frames.

    Parameters
    ----------
    frames : iterable of ndarray
        Frames in order (streamed: never held in memory together).
    plate_maps : tuple of ndarray
        ``(x, y, area)`` from :meth:`Calibration.plate_maps` [m], [m^2].
    times : array_like, optional
        Time of each frame [s]; NaN when not given.
    roi : tuple of int, optional
        ``(x, y, w, h)`` to search first [px].
    first_search : int
        Frames in which the marker must first be found [-].
    progress : callable, optional
        Called with no argument after each frame.
    shape, polarity : str
        Target kind (see :class:`MarkerTracker`).

    Returns
    -------
    TrackResult

    Raises
    ------
    LookupError
        If the marker is not found in the first ``first_search`` frames.
    """
    tr = MarkerTracker(*plate_maps, roi=roi, shape=shape, polarity=polarity)
    rows = []
    for i, g in enumerate(frames):
        if tr.cand is None and i >= first_search:
            what = "'+' marker" if shape == "plus" else f"{polarity} target"
            raise LookupError(f"no {what} found in frames 0-{first_search - 1}")
        m = tr.update(g)
        if m is None:
            rows.append((i, np.nan, np.nan, 0.0, np.nan, np.nan))
        else:
            rows.append((i, m.x, m.y, m.quality, m.u, m.v))
        if progress is not None:
            progress()
    if not rows:
        raise LookupError("the video has no frames")
    if tr.cand is None:
        raise LookupError(f"no '+' marker found in frames 0-{len(rows) - 1}")
    a = np.array(rows, dtype=float)
    n = len(a)
    t = np.full(n, np.nan) if times is None else np.asarray(times, float)
    if t.size != n:
        raise LookupError(f"{n} frames decoded but {t.size} timestamps")
    return TrackResult(a[:, 0].astype(int), t, a[:, 1], a[:, 2], a[:, 3], a[:, 4], a[:, 5])

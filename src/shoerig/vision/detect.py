"""Finding painted ``+`` markers in an image, with no hint about their look.

The detector assumes only that the marker is a ``+``: two perpendicular bars
of equal length crossing at their middles, painted lighter *or* darker than
the plate around it. Nothing about the virtual rig's look (polarity,
stroke, size, contrast, what is painted nearby) is built in.

Candidates (:func:`find_candidates`)
    For each polarity, the image (Gaussian-smoothed) is thresholded
    globally (Otsu) and against its local mean over several window sizes
    (lighting gradients, shadows); every connected component of a plausible
    size is a blob. In each blob the distance transform's maxima are the
    possible crossing points (the crossing of two bars of half width ``w`` is
    the one place where the nearest edge is ``√2·w`` away). From such a
    point, rays cast every degree give the run length inside the paint as a
    function of direction; the arms are the four directions 90° apart with
    the longest runs. A ``+`` has four arms of similar length (a ``T`` or an
    ``L`` has not), arms within ±36° of the image axes (a ``×`` is a ``+``
    at 45°), and its paint coincides with the ideal ``+`` of that centre,
    angle, length and width: the score is the intersection over union
    *within a band around the ideal ``+``*, so that paint touching it (a ring
    crossing the arms, a box, a crossing line) costs only the small overlap
    near the bars, while a disc, a square or a blob scores low. Paint that
    touches an arm's end (a box, a ring's rim) carries the mask's runs on,
    the smoothing and the mask's closing bridging the gap: where the
    unsmoothed image along the arms shows their paint ending well short of
    the runs (:func:`_arm_ends`), the ``+`` with those shorter arms is scored
    too, both on the image's own paint (above halfway between the paint and
    the plate), and kept if it scores better. Everything
    before the score runs compiled on every blob first (:func:`_plus_possible`,
    with OpenCV's distance transform re-written to the bit), so only blobs
    that could score reach the numpy fit; the result is the same as without
    that screen.

Small candidates (:func:`_small_candidates`)
    Where no candidate has an arm of :data:`~shoerig.vision.small.SMALL_ARM_PX`
    pixels or more (and none of that size is expected), the image is also
    searched for small ``+``: the smoothing widens bars of 1–3 px so that the
    masks' width test refuses them. Blobs of a small squarish box are ranked by
    their image's correlation with an ideal ``+``, and the best are verified by
    fitting a ``+``'s image to the unsmoothed pixels
    (:func:`shoerig.vision.small.verify_small_plus`: two thin bars, their
    crossing, a residual at the noise; a disc, a square, a ring, a ``T`` or an
    ``L`` fails it). Their score is the same band intersection over union. A
    candidate of the usual size makes any small one lose by rule 2, so the
    search is skipped when one is found.

Selection rule (:func:`select_marker`)
    1. Only ``+``-shaped candidates count (score ≥ :data:`MIN_SCORE`, four
       balanced arms, tilt within ±36°).
    2. Crosses with arms shorter than half the longest candidate's are
       dropped: a cross-head screw's slot or a small mark is not the painted
       marker, which is the largest ``+`` in view.
    3. The most ``+``-like (highest score) wins if it leads the next
       candidate (at another place) by :data:`SCORE_MARGIN` or more.
    4. Otherwise the one inside (nearest the centre of) ``marker_roi_px``
       wins, if a ROI was given and exactly one competitor lies in it.
    5. Otherwise the choice is ambiguous: :class:`AmbiguousMarkerError`
       lists the competitors' positions, so that the user can add
       ``marker_roi_px``.
    6. Across a campaign (``shoerig.pipeline.track_campaign``), before rule
       2: the marker is on the plate, which sits elsewhere at another load;
       paint on the rig's frame sits at the same pixel in every record. A
       candidate found at its place in the first frame of nearly every (90 %)
       other record is scenery (:func:`not_scenery`) and is dropped, unless
       that would drop every candidate (a campaign whose plate never moved
       between records); rules 2-5 then choose among the rest.
    7. Across a campaign, once every record has been through rules 1-6: the
       plate moves along one path and the marker keeps its paint and size, so
       the choices made mark the marker's polarity, arm, path and angle
       (:func:`plate_path`: the line through two choices that the most
       choices of the majority polarity and a like size lie within two arms
       of, refitted to them, so that a few choices made on other paint do not
       tilt it; the arms' angle along it, which the lever turns as the plate
       moves). A record's choice stands where it has that polarity, an arm
       within twice or half the choices' median, sits within two arms of the
       line and within its extent, at the angle the line predicts there
       (:data:`PATH_TILT_TOL`), and is not paint that another record's first
       frame shows at the same place while that record's marker is elsewhere.
       Otherwise only its candidates that agree so compete; where none does,
       its first frame is searched again in the path's region for paint of
       the marker's polarity tilted up to 45° (a marker painted at 30° turns
       past :data:`MAX_TILT` with the lever), agreeing as above. One wins
       alone, several go through rules 2-5 (exit 2 if they cannot decide);
       where none agrees, the frame shows other paint only, and the record is
       left to the tracker's search of the path's region (exit 2 if that finds
       nothing either). As many choices of each polarity mark the marker's
       polarity only where one polarity's choices move (spread by an arm) and
       the other's do not; with no path to go by, rules 1-6's choices stand.

Pure functions: arrays in, candidates out; pixels ``(u, v)`` = (column,
row), angles in radians.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit

from .small import SMALL_ARM_PX, _sdf_plus, verify_small_plus

__all__ = ["MarkerCandidate", "AmbiguousMarkerError", "find_candidates", "select_marker", "not_scenery", "on_path",
           "PlatePath", "plate_path", "PATH_TILT_TOL",
           "MIN_SCORE",
           "SCORE_MARGIN", "MAX_TILT"]

#: largest tilt of the arms from the image axes accepted [rad]: midway between
#: the ±30° a marker may be tilted and the 45° of a painted ``×``,
#: less a margin for the perspective that shears a ``×``
MAX_TILT = math.radians(36.0)
#: how far [rad] the arms of a candidate may be from the angle the campaign's other choices
#: predict at its place (:meth:`PlatePath.angle_at`, :meth:`PlatePath.angle_ok`): the detector's
#: angle is good to about 2° (1° rays, the fit's ±atan(w/L) plateau) and the lever turns the plate
#: by under 1° over a tenth of the path's extent; a ``×`` at 45° beside a marker predicted at 38°
#: is 7° off
PATH_TILT_TOL = math.radians(6.0)
#: band-IoU with the ideal ``+`` a candidate needs [-]
MIN_SCORE = 0.62
#: lead in score that decides between two candidates [-]
SCORE_MARGIN = 0.08
#: shortest arm run over the longest of the four, for a ``+`` [-]
MIN_ARM_BALANCE = 0.55
#: fewest pixels in a blob (a ``+`` of 5 px arms and 1 px half width has ~36)
MIN_AREA_PX = 20
#: score [-] under which a fitted ``+`` is looked at again with the arms ended where the image's
#: paint ends (:func:`_arm_ends`): a ``+`` whose runs ran on into a box at its arms' ends scored
#: 0.56-0.65 (set 29 of draw 11), clean ones 0.80-0.89; above it the look (a few ms) is not taken
ARM_END_SCORE = 0.78
#: crossing points tried per blob: the distance transform's strongest local maxima, apart. A ring
#: crossing the arms makes four junctions as thick as the '+''s own crossing (bars and ring of one
#: width), and with three the crossing was among them in 4 frames of 6 (test_looks: arms 13-25 px)
MAX_CROSSINGS = 6


@dataclass(frozen=True)
class MarkerCandidate:
    """A ``+`` found in an image.

    Attributes
    ----------
    u, v : float
        Crossing point of the arms [px] (column, row).
    half_length, half_width : float
        Arm half length and bar half width of the fitted ideal ``+`` [px].
    angle : float
        Orientation of the arms from the image axes [rad], in [-π/4, π/4).
    area : int
        Pixels in the blob.
    iou : float
        Band intersection over union with the ideal ``+`` (the score) [-].
    polarity : str
        ``"bright"`` (paint lighter than the plate) or ``"dark"``.
    """

    u: float
    v: float
    half_length: float
    half_width: float
    angle: float
    area: int
    iou: float
    polarity: str = "bright"


class AmbiguousMarkerError(LookupError):
    """Several ``+`` candidates that the selection rule cannot tell apart."""

    def __init__(self, candidates):
        self.candidates = list(candidates)
        pos = "; ".join(f"({c.u:.0f}, {c.v:.0f}) px, {c.polarity}, arm {c.half_length:.0f} px, "
                        f"score {c.iou:.2f}" for c in self.candidates)
        super().__init__(f"{len(self.candidates)} '+' markers compete and none is clearly the one: {pos}; "
                         "add marker_roi_px = [x, y, w, h] around the right one")


_RAY_ANGLES = np.radians(np.arange(0.0, 360.0, 1.0))
_COS = np.cos(_RAY_ANGLES)
_SIN = np.sin(_RAY_ANGLES)


@njit(cache=True, nogil=True)
def _arms_kernel(mask, cu, cv, dt_val, nr, cs, sn, runs):
    """The ray tests of :func:`_fit_plus`: (status, k, f5max).

    Fills ``runs`` [px] (the run inside ``mask`` from (cu, cv) along every ray
    of ``cs, sn``, every 0.7 px out to ``(nr - 1) · 0.7``), first along every
    fifth ray (the coarse look), then all of them. ``status`` is 0 where the
    coarse look finds no four arms, 1 with ``k`` the index (within a quarter
    turn) of the arms' direction, and 2 where that index's rounding is a tie
    to 1e-6: it is ``k`` or ``k + 1`` (the caller decides it exactly as
    numpy's circular mean does).
    """
    h, w = mask.shape
    n = cs.size
    q = n // 4

    def run(i):
        for s in range(nr):
            r = s * 0.7
            u = int(np.rint(cu + cs[i] * r))
            v = int(np.rint(cv - sn[i] * r))
            if u < 0 or u >= w or v < 0 or v >= h or not mask[v, u]:
                return r
        return (nr - 1) * 0.7

    # coarse look (every 5°, arms are at least ~5° wide seen from the crossing): four arms at all?
    cmax, f5max = 0.0, 0.0
    for i in range(0, n, 5):
        runs[i] = run(i)
        cmax = max(cmax, runs[i])
    for i in range(0, q, 5):
        f5max = max(f5max, min(min(runs[i], runs[i + q]), min(runs[i + 2 * q], runs[i + 3 * q])))
    # (or, when other paint leaves the crossing — a line through it, two rays far
    # longer than the arms — four arms much longer than the bars are wide: a
    # streak, a disc or a square, seen from inside, has none longer than √2·w)
    if f5max < 3.0 or (f5max < 0.4 * cmax and f5max < 2.5 * dt_val):
        return 0, 0, f5max
    for i in range(n):
        if i % 5:
            runs[i] = run(i)
    # a run longer than the longest direction in which all four arms exist is other
    # paint leaving the crossing (a line through it): capped, so that its two long
    # rays cannot outweigh the four arms in the sum below
    cap = 1.5 * f5max
    four = np.empty(q)
    for i in range(q):
        four[i] = ((min(runs[i], cap) + min(runs[i + q], cap)) + min(runs[i + 2 * q], cap)) + min(runs[i + 3 * q], cap)
    # smooth over ±1° so that one lucky ray does not decide
    sm = np.empty(q)
    for i in range(q):
        sm[i] = (four[(i - 1) % q] + four[i] + four[(i + 1) % q]) / 3.0
    # a thick bar gives full runs over ±atan(w/L) about its axis: the arms lie in
    # the middle of the plateau of longest runs (circular mean, period 90°)
    top = sm.max() * 0.97
    re, im, m = 0.0, 0.0, 0
    for i in range(q):
        if sm[i] >= top:
            re += math.cos(2 * np.pi * i / q)
            im += math.sin(2 * np.pi * i / q)
            m += 1
    x = math.atan2(im / m, re / m) / (2 * np.pi) * q
    frac = x - math.floor(x)
    if abs(frac - 0.5) < 1e-6:
        return 2, int(math.floor(x)) % q, f5max   # (the index is this or the next)
    return 1, int(round(x)) % q, f5max


@njit(cache=True, nogil=True)
def _chamfer5(src):
    """OpenCV's ``distanceTransform(src, DIST_L2, 5)`` [px] of a small 8-bit mask, compiled.

    The two-pass chamfer transform with OpenCV's 5×5 weights (1, 1.4,
    2.1969) in float32, pixels beyond the border infinitely far. Equal to
    OpenCV's to the bit on the blobs of up to :data:`_POSSIBLE_MAX_PX` checked
    (``tests/test_vision.py``); used only by :func:`_plus_possible`.
    """
    h, w = src.shape
    hv, dg, lg = np.float32(1.0), np.float32(1.4), np.float32(2.1969)
    far = np.float32(1e30)
    t = np.full((h + 4, w + 4), far, np.float32)
    for i in range(2, h + 2):
        for j in range(2, w + 2):
            if src[i - 2, j - 2] == 0:
                t[i, j] = np.float32(0.0)
            else:
                t0 = min(t[i - 2, j - 1] + lg, t[i - 2, j + 1] + lg)
                t0 = min(t0, t[i - 1, j - 2] + lg)
                t0 = min(t0, t[i - 1, j - 1] + dg)
                t0 = min(t0, t[i - 1, j] + hv)
                t0 = min(t0, t[i - 1, j + 1] + dg)
                t0 = min(t0, t[i - 1, j + 2] + lg)
                t[i, j] = min(t0, t[i, j - 1] + hv)
    out = np.empty((h, w), np.float32)
    for i in range(h + 1, 1, -1):
        for j in range(w + 1, 1, -1):
            t0 = t[i, j]
            if t0 > hv:
                t0 = min(t0, t[i + 2, j + 1] + lg)
                t0 = min(t0, t[i + 2, j - 1] + lg)
                t0 = min(t0, t[i + 1, j + 2] + lg)
                t0 = min(t0, t[i + 1, j + 1] + dg)
                t0 = min(t0, t[i + 1, j] + hv)
                t0 = min(t0, t[i + 1, j - 1] + dg)
                t0 = min(t0, t[i + 1, j - 2] + lg)
                t0 = min(t0, t[i, j + 1] + hv)
                t[i, j] = t0
            out[i - 2, j - 2] = t0
    return out


_POSSIBLE_MAX_PX = 200   # boxes up to this size [px] are screened by _plus_possible (its DT checked to there)


@njit(cache=True, nogil=True)
def _plus_possible(lab, ids, left, top, width, height, area, cs, sn, balance, max_tilt):
    """Which blobs could give a fit at all: the per-blob loop's tests and :func:`_fit_plus`'s
    before its score, at every crossing point the loop could try.

    For blob ``ids[j]`` (box ``left, top, width, height`` [px] and ``area``
    [px²] in the label image ``lab``): the blob's own mask padded by 2 px, its
    distance transform (:func:`_chamfer5`, OpenCV's), the loop's tests on the
    box and the DT's maximum, then at *every* local maximum of the DT within
    0.75 of its largest (the loop tries the three strongest that are apart)
    the ray tests (:func:`_arms_kernel`), the arm balance, the bar width and
    the tilt. A blob none of whose maxima passes cannot give a candidate
    whichever three the loop takes, so it is dropped before the loop.
    Thresholds are taken loose where float32 and float64 could round apart:
    the test never drops a blob the loop would keep. Boxes larger than
    :data:`_POSSIBLE_MAX_PX` are kept unscreened.
    """
    n = cs.size
    q = n // 4
    out = np.zeros(ids.size, np.bool_)
    runs = np.empty(n)
    arms = np.empty(4)
    for j in range(ids.size):
        k, l0, t0, ww, hh = ids[j], left[j], top[j], width[j], height[j]
        big, small = max(ww, hh), min(ww, hh)
        if big > _POSSIBLE_MAX_PX:
            out[j] = True
            continue
        sub = np.zeros((hh + 4, ww + 4), np.uint8)
        for v in range(hh):
            for u in range(ww):
                if lab[t0 + v, l0 + u] == k:
                    sub[v + 2, u + 2] = 1
        dt = _chamfer5(sub)
        dmax = float(dt.max())
        if dmax < 0.7 or big < 3.5 * dmax:
            continue
        if area[j] < 400 and (small < 0.6 * big or area[j] > 10 * dmax * big):
            continue
        thr = 0.75 * dmax
        thr = min(thr, float(np.float32(thr)))   # (numpy compares the float32 DT with it in float32)
        H, W = sub.shape
        nr = int(math.ceil(math.hypot(H, W) / 0.7))
        for v in range(H):
            if out[j]:
                break
            for u in range(W):
                d0 = dt[v, u]
                if d0 < thr:
                    continue
                peak = True
                for dv in range(-1, 2):
                    for du in range(-1, 2):
                        vv, uu = v + dv, u + du
                        if 0 <= vv < H and 0 <= uu < W and dt[vv, uu] > d0:
                            peak = False
                if not peak:
                    continue
                status, k0, f5 = _arms_kernel(sub, float(u), float(v), float(d0), nr, cs, sn, runs)
                # (a tie: either index may be numpy's, so either passing keeps the blob)
                for kk in range(k0, k0 + status):
                    kk %= q
                    for a in range(4):
                        arms[a] = runs[(kk + a * q) % n]
                    srt = np.sort(arms)
                    L = (srt[1] + srt[2]) / 2.0
                    if srt[0] < balance * srt[3] or L < 4.0:
                        continue
                    hw = float(d0) / math.sqrt(2.0)
                    if hw < 0.5 or hw > 0.3 * L:
                        continue
                    ang = (kk % 90) * math.pi / 180.0
                    if ang >= math.pi / 4:
                        ang -= math.pi / 2
                    if abs(ang) > max_tilt + 1e-9:
                        continue
                    out[j] = True
                if out[j]:
                    break
    return out


def _arm_ends(img, mask, cu, cv, ang, L, hw):
    """Where the paint along each arm ends [px] (the median of the middle two) and the level
    halfway between paint and plate [image units], or None.

    ``img`` is the unsmoothed image with the paint made the brighter
    (polarity adjusted), ``mask`` the blob's mask, both in the same box;
    ``(cu, cv)`` the crossing [px], ``ang`` the ray angle of an arm [rad,
    counter-clockwise, v up], ``L`` the arms' ray runs [px], ``hw`` the bar's
    half width [px]. Along each arm the image is averaged over the bar's
    middle (±0.6 ``hw``) every 0.5 px; the arm ends where that first falls
    below halfway between the paint (the blob's upper quartile) and the plate
    (the median of the box outside the blob, dilated by 2 px). The rays run
    to where the *mask* ends, which other paint touching an arm's end (a box,
    a ring's rim) carries on, bridged by the smoothing and the mask's
    closing; the image still shows the gap.
    """
    h, w = img.shape
    out = cv2.dilate(mask.astype(np.uint8), np.ones((5, 5), np.uint8)) == 0
    if np.count_nonzero(out) < 20 or not mask.any():
        return None
    plate = float(np.median(img[out]))
    paint = float(np.percentile(img[mask], 75))
    half = 0.5 * (paint + plate)
    if paint - plate < 4.0:
        return None
    r = np.arange(0.0, L + 1.0, 0.5)
    t = np.array([-0.6, 0.0, 0.6]) * hw
    ends = []
    for a in ang + 0.5 * np.pi * np.arange(4):
        ca, sa = math.cos(a), math.sin(a)
        x = cu + ca * r[:, None] - sa * t[None, :]       # (the arm's axis and two lines beside it)
        y = cv - (sa * r[:, None] + ca * t[None, :])
        x, y = np.clip(x, 0.0, w - 1.001), np.clip(y, 0.0, h - 1.001)   # (the runs end inside the box)
        x0, y0 = x.astype(int), y.astype(int)
        fx, fy = x - x0, y - y0
        v = (img[y0, x0] * (1 - fx) * (1 - fy) + img[y0, x0 + 1] * fx * (1 - fy)
             + img[y0 + 1, x0] * (1 - fx) * fy + img[y0 + 1, x0 + 1] * fx * fy).mean(axis=1)
        start = int(np.ceil(2.0 * hw / 0.5))   # (clear of the crossing)
        below = np.nonzero(v[start:] < half)[0]
        if not below.size:
            ends.append(float(r[-1]))
            continue
        i = start + int(below[0])
        hi, lo = v[i - 1], v[i]   # (the last sample at or above halfway, unless it is the first looked at)
        ends.append(float(r[i - 1] + 0.5 * (hi - half) / (hi - lo)) if hi >= half else float(r[i]))
    ends.sort()
    return 0.5 * (ends[1] + ends[2]), half


def _fit_plus(mask, cu, cv, dt_val, max_tilt=MAX_TILT, img=None):
    """Fit an ideal '+' from a possible crossing point; (score, angle, L, w) or None.

    ``img``: the unsmoothed image of the same box, paint the brighter; where
    given and the arms' paint ends well short of the mask's runs
    (:func:`_arm_ends`), the ``+`` with those shorter arms is scored too and
    the better kept. (Its score is then the image's, not the mask's: the
    selection rule compares it with other candidates' mask scores.)
    """
    h, w = mask.shape
    rmax = float(math.hypot(h, w))
    runs = np.empty(_COS.size)
    status, k, f5max = _arms_kernel(np.ascontiguousarray(mask, dtype=np.bool_), float(cu), float(cv),
                                    float(dt_val), int(math.ceil(rmax / 0.7)), _COS, _SIN, runs)
    if status == 0:
        return None
    n = len(runs)
    q = n // 4
    if status == 2:   # a tie to 1e-6: numpy's circular mean decides, as before the kernel
        cr = np.minimum(runs, 1.5 * f5max)
        four = cr[:q] + cr[q:2 * q] + cr[2 * q:3 * q] + cr[3 * q:]
        four = (np.roll(four, 1) + four + np.roll(four, -1)) / 3.0
        top = np.nonzero(four >= 0.97 * four.max())[0]
        ph = np.exp(1j * 2 * np.pi * top / q).mean()
        k = int(round(np.angle(ph) / (2 * np.pi) * q)) % q
    arms = sorted(float(runs[(k + j * q) % n]) for j in range(4))
    L = (arms[1] + arms[2]) / 2.0   # (their median)
    if arms[0] < MIN_ARM_BALANCE * arms[3] or L < 4.0:
        return None
    hw = dt_val / math.sqrt(2.0)
    if hw < 0.5 or hw > 0.3 * L:
        return None
    ang = math.radians(k % 90)
    if ang >= math.pi / 4:
        ang -= math.pi / 2
    if abs(ang) > max_tilt:
        return None
    # image angle: rays are counter-clockwise with v up; arms measured from +u
    # only the neighbourhood of the ideal '+' matters
    R = int(math.ceil(L + 2 * hw + 3))
    mask_full = mask
    r0, r1 = max(0, int(cv) - R), min(h, int(cv) + R + 1)
    c0, c1 = max(0, int(cu) - R), min(w, int(cu) + R + 1)
    mask = mask[r0:r1, c0:c1]
    vv, uu = np.mgrid[r0:r1, c0:c1].astype(np.float32)
    du, dv = uu - cu, -(vv - cv)

    def score(a_, wf, L, m0):
        ca, sa = math.cos(a_), math.sin(a_)
        d = _sdf_plus(ca * du + sa * dv, -sa * du + ca * dv, L, wf)
        ideal = d <= 0
        m = m0 & (d <= max(1.5, wf))
        union = np.count_nonzero(m | ideal)
        return np.count_nonzero(m & ideal) / union if union else 0.0

    def fit(L, ang, m0):
        # the angle within the runs' plateau (±atan(w/L)) that fits best, then the width
        span = math.atan(hw / L)
        if score(ang, hw, L, m0) < MIN_SCORE - 0.2:
            return None
        best = max((score(a_, hw, L, m0), a_) for a_ in ang + np.linspace(-span, span, 7))
        ang = best[1]
        best = max((score(ang, hw * f, L, m0), hw * f) for f in (0.8, 1.0, 1.25))
        if abs(ang) > max_tilt:
            return None
        # image angle convention of MarkerCandidate: v down, so the sign flips
        return best[0], -ang, L, best[1]

    out = fit(L, ang, mask)
    if img is not None and out is not None and out[0] < ARM_END_SCORE:
        # paint touching the arms' ends (a box, a ring's rim) carries the mask's runs on, and the
        # mask (smoothed, closed) fills the gap: where the image shows the arms ending well short
        # of the runs, both '+' are scored on the image's own paint (above halfway to the plate)
        ends = _arm_ends(img, mask_full, cu, cv, ang, L, hw)
        if ends is not None:
            Le, half = ends
            if 4.0 <= Le < L - max(2.0, 0.15 * L) and hw <= 0.3 * Le:
                paint = img[r0:r1, c0:c1] > half
                short, full = fit(Le, ang, paint), fit(L, ang, paint)
                if short is not None and short[0] >= MIN_SCORE and (full is None or short[0] > full[0]):
                    out = short
    return out


def _order_stats(vals, n):
    """Order statistics ``(n - 1) // 2`` and ``n // 2`` of ``n`` non-negative integers (a histogram, no sort)."""
    cum = np.cumsum(np.bincount(vals.ravel()))
    return int(np.searchsorted(cum, (n - 1) // 2, side="right")), int(np.searchsorted(cum, n // 2, side="right"))


def _noise(img):
    """Noise [DN] of a smoothed 8-bit image, from its median absolute Laplacian.

    The same for both polarities (the Laplacian of ``255 - img`` is minus
    this one's, and so is its median). The Laplacian of an 8-bit image is an
    integer (|·| ≤ 1020), so both medians come from histograms; they equal
    numpy's ``median`` exactly (the mean of the two middle values).
    """
    lap = cv2.Laplacian(img, cv2.CV_16S).astype(np.int64)
    a, b = _order_stats(lap + 1020, lap.size)
    twice_m = a + b - 2 * 1020                      # twice the median of the Laplacian
    a, b = _order_stats(np.abs(2 * lap - twice_m), lap.size)
    return 1.4826 * ((a + b) / 4.0) / math.sqrt(20.0)


def _percentiles_u8(img, qs):
    """``np.percentile(img, qs)`` (its linear method, to the bit) of an 8-bit image, from its histogram."""
    n = img.size
    cum = np.cumsum(np.bincount(img.ravel(), minlength=256))
    out = []
    for q in qs:
        vi = (n - 1) * (q / 100.0)
        lo = int(math.floor(vi))
        hi = min(lo + 1, n - 1)
        g = vi - lo
        a = float(np.searchsorted(cum, lo, side="right"))
        b = float(np.searchsorted(cum, hi, side="right"))
        out.append(b - (b - a) * (1 - g) if g >= 0.5 else a + (b - a) * g)
    return out


def _masks(img, polarity, sigma):
    """Binary masks of paint of one polarity: global Otsu and local-mean thresholds.

    The local-mean thresholds are a ladder of offsets above the noise
    ``sigma`` [DN] (3σ, 9σ, 27σ, … up to half the image's range): a low
    offset finds a faint marker; a high one separates strong paint from a
    plate that is itself lighter or darker than the scene around it (at a low
    offset the plate's edge passes the threshold too and the marker merges
    with it).
    """
    g = img if polarity == "bright" else 255 - img
    c0 = max(2.0, 3.0 * sigma)
    lo, hi = _percentiles_u8(g, (1, 99.9))
    offsets = [c0]
    while offsets[-1] * 3 < 0.5 * (hi - lo):
        offsets.append(offsets[-1] * 3)
    masks = []
    _, bw = cv2.threshold(g, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    masks.append(bw)
    h, w = g.shape
    gf = g.astype(np.float32)
    for frac in (8, 3, 1.2):
        b = int(min(h, w) / frac) | 1
        if b < 15:
            continue
        mean = cv2.blur(g, (b, b), borderType=cv2.BORDER_REPLICATE).astype(np.float32)
        for c in offsets:
            # (OpenCV's compare of the float32 image: the same test as numpy's, 3× faster)
            masks.append(cv2.compare(gf, cv2.add(mean, float(c)), cv2.CMP_GT))
    return masks


def _polarity_candidates(blur, pol, sigma, min_half_length, expected_half_length, x0, y0, masks=None,
                         max_tilt=MAX_TILT, raw=None):
    """The ``+``-shaped candidates of one polarity in a smoothed image (see :func:`find_candidates`);
    ``masks``: that polarity's :func:`_masks`, if already made; ``raw``: the unsmoothed image, where
    the arms' ends are looked for (:func:`_arm_ends`)."""
    found = []
    if raw is not None:
        raw = (raw if pol == "bright" else 255 - raw).astype(np.float32)
    shape = blur.shape
    k3 = np.ones((3, 3), np.uint8)
    # every blob of a plausible box, at every threshold (each '+' in view is
    # returned, however small beside the largest: rule 6 compares whole lists
    # across records)
    blobs = []
    seen = set()   # a blob found again at another threshold (same box) is fitted once
    for bw in (_masks(blur, pol, sigma) if masks is None else masks):
        bw = cv2.morphologyEx(bw, cv2.MORPH_CLOSE, k3)
        try:    # 16-bit labels: OpenCV's serial labelling, faster than its parallel 32-bit one
            _, lab, stats, _ = cv2.connectedComponentsWithStats(bw, connectivity=8, ltype=cv2.CV_16U)
        except cv2.error:   # (more than 65535 blobs)
            _, lab, stats, _ = cv2.connectedComponentsWithStats(bw, connectivity=8)
        # the tests on a blob's box and area, for all blobs at once (most are texture)
        A = stats[1:, cv2.CC_STAT_AREA].astype(np.int64)
        W, H = stats[1:, cv2.CC_STAT_WIDTH], stats[1:, cv2.CC_STAT_HEIGHT]
        Lf, Tp = stats[1:, cv2.CC_STAT_LEFT], stats[1:, cv2.CC_STAT_TOP]
        big, small = np.maximum(W, H), np.minimum(W, H)
        fill = A / (W * H)
        touches = (Lf == 0) | (Tp == 0) | (Lf + W >= shape[1]) | (Tp + H >= shape[0])
        ok = ((A >= MIN_AREA_PX) & (small >= 2 * min_half_length) & (A <= 0.25 * blur.size)
              & (fill > 0.03) & (fill < 0.8) & ~(touches & (A < 400))
              # (a '+' alone has a squarish box; see below)
              & ((A >= 400) | (small >= 0.6 * big)))
        ids = (np.nonzero(ok)[0] + 1).astype(np.int32)
        if not ids.size:
            continue
        new = []
        for k in ids:
            key = tuple(stats[k, :4].tolist())
            if key not in seen:
                seen.add(key)
                new.append(k)
        if not new:
            continue
        new = np.array(new, np.int32)
        st = stats[new]
        # every test before the score, at every crossing point the loop below could try
        possible = _plus_possible(lab, new, st[:, 0], st[:, 1], st[:, 2], st[:, 3], st[:, 4], _COS, _SIN,
                                  MIN_ARM_BALANCE, max_tilt)
        for k, row in zip(new[possible].tolist(), st[possible].tolist()):
            blobs.append((max(row[2], row[3]), lab, k, tuple(row[:4]), row[cv2.CC_STAT_AREA]))
    for big, lab, k, (ls, ts, bw_k, bh_k), area in blobs:
        sub = np.zeros((bh_k + 4, bw_k + 4), np.uint8)
        sub[2:-2, 2:-2] = lab[ts:ts + bh_k, ls:ls + bw_k] == k
        dt = cv2.distanceTransform(sub, cv2.DIST_L2, 5)
        sub = sub.astype(bool)
        # possible crossing points: the distance transform's strongest local maxima
        dmax = float(dt.max())
        if dmax < 0.7:
            continue
        small = min(bw_k, bh_k)
        # a '+' (bar half width up to 0.3 of the arm, DT √2·w at the crossing)
        # spans ≥ 4.7 DT and, tilted by ≤ 45°, has a roughly square box
        if big < 3.5 * dmax:
            continue
        # (a '+' alone has a squarish box and little area for it; paint that
        # touches it — a line across the plate — changes both: large blobs,
        # which are few, go on to the ray test regardless)
        if area < 400 and (small < 0.6 * big or area > 10 * dmax * big):
            continue
        peaks = (dt >= 0.75 * dmax) & (dt == cv2.dilate(dt, k3))
        pv, pu = np.nonzero(peaks)
        order = np.argsort(-dt[pv, pu])
        taken = []
        for j in order:
            if all(abs(pu[j] - pu[i]) + abs(pv[j] - pv[i]) > 2 * dmax for i in taken):
                taken.append(j)
                if len(taken) == MAX_CROSSINGS:
                    break
        rsub = None
        if raw is not None:   # the unsmoothed image of the same box (edge pixels repeated beyond the frame)
            rr = np.clip(np.arange(ts - 2, ts + bh_k + 2), 0, shape[0] - 1)
            cc = np.clip(np.arange(ls - 2, ls + bw_k + 2), 0, shape[1] - 1)
            rsub = raw[np.ix_(rr, cc)]
        best = None
        for j in taken:
            fit = _fit_plus(sub, float(pu[j]), float(pv[j]), float(dt[pv[j], pu[j]]), max_tilt, rsub)
            if fit is None:
                continue
            if best is None or fit[0] > best[0][0]:
                best = (fit, pu[j], pv[j])
        if best is None:
            continue
        (score, ang, L, hw), pu_, pv_ = best
        if score < MIN_SCORE or L < min_half_length:
            continue
        # a blob may run out of the window (a line painted across the plate),
        # the '+' itself may not
        cu_, cv2_ = pu_ + ls - 2, pv_ + ts - 2
        if cu_ - L < 1 or cv2_ - L < 1 or cu_ + L > shape[1] - 2 or cv2_ + L > shape[0] - 2:
            continue
        if expected_half_length and abs(L / expected_half_length - 1) > 0.35:
            continue
        found.append(MarkerCandidate(float(pu_ + ls - 2 + x0), float(pv_ + ts - 2 + y0), L, hw, ang,
                                     area, float(score), pol))
    return found


def _plus_correlation(g, u, v, L):
    """Best normalised correlation [-] of the image ``g`` about pixel ``(u, v)`` with an ideal ``+`` of
    half length ``L`` [px] and half width 0.15 L (at least 0.7 px), tilted 0, ±15° or ±30°."""
    H, W = g.shape
    R = int(math.ceil(L + 3))
    i0, i1 = max(0, int(round(v)) - R), min(H, int(round(v)) + R + 1)
    j0, j1 = max(0, int(round(u)) - R), min(W, int(round(u)) + R + 1)
    win = g[i0:i1, j0:j1]
    if win.size < 25:
        return 0.0
    vv, uu = np.mgrid[i0:i1, j0:j1]
    du, dv = uu - u, vv - v
    a = win - win.mean()
    na = math.sqrt(float((a * a).sum()))
    if na == 0:
        return 0.0
    w = max(0.15 * L, 0.7)
    best = 0.0
    for t in np.radians((-30.0, -15.0, 0.0, 15.0, 30.0)):
        c, s = math.cos(t), math.sin(t)
        x, y = np.abs(c * du + s * dv), np.abs(-s * du + c * dv)
        ideal = (((x <= L) & (y <= w)) | ((x <= w) & (y <= L))).astype(np.float64)
        b = ideal - ideal.mean()
        nb = math.sqrt(float((b * b).sum()))
        if nb > 0:
            best = max(best, float((a * b).sum()) / (na * nb))
    return best


def _small_candidates(img, masks, min_half_length, expected_half_length, x0, y0, most=8, max_tilt=MAX_TILT):
    """Small ``+`` candidates (arm under :data:`~shoerig.vision.small.SMALL_ARM_PX`): blobs of a small,
    squarish box at the thresholds of :func:`_masks`, each verified by a fit of a ``+``'s image to the
    unsmoothed pixels (:func:`shoerig.vision.small.verify_small_plus`).

    The smoothing before thresholding widens bars of 1–3 px to 3–5 px, so the masks' width test
    (half width ≤ 0.3 arm) refuses a small ``+``; its image says what the mask cannot: two thin
    bars and where they cross. ``masks``: polarity -> its :func:`_masks`. Blobs are ranked by their image's correlation with an ideal ``+``
    (:func:`_plus_correlation`; 0.5 at least) and the ``most`` best of each polarity fitted.
    """
    noise = max(_noise(img), 0.5)
    shape = img.shape
    out = []
    big_max = 2.8 * SMALL_ARM_PX + 4
    for pol, pol_masks in masks.items():
        g = (img if pol == "bright" else 255 - img).astype(np.float64)
        blobs = []
        for bw in pol_masks:
            _, _, stats, cents = cv2.connectedComponentsWithStats(bw, connectivity=8)
            A = stats[1:, cv2.CC_STAT_AREA]
            W, H = stats[1:, cv2.CC_STAT_WIDTH], stats[1:, cv2.CC_STAT_HEIGHT]
            Lf, Tp = stats[1:, cv2.CC_STAT_LEFT], stats[1:, cv2.CC_STAT_TOP]
            big, small = np.maximum(W, H), np.minimum(W, H)
            ok = ((A >= MIN_AREA_PX) & (big >= 2 * min_half_length) & (big <= big_max) & (small >= 0.6 * big)
                  & (A < 0.75 * W * H) & (Lf > 0) & (Tp > 0) & (Lf + W < shape[1]) & (Tp + H < shape[0]))
            for k in np.nonzero(ok)[0]:
                cu, cv_ = cents[k + 1]
                if all(abs(cu - b[1]) + abs(cv_ - b[2]) > 2.0 for b in blobs):
                    blobs.append((int(A[k]), float(cu), float(cv_), float(big[k])))
        # most blobs of a scene are texture: each ranked by its image's best correlation with an
        # ideal '+' of its box's size (five tilts), and only the '+'-like ones fitted
        ranked = []
        for area, cu, cv_, big in blobs:
            r = _plus_correlation(g, cu, cv_, 0.45 * big)
            if r >= 0.5:
                ranked.append((r, area, cu, cv_, big))
        ranked.sort(key=lambda b: -b[0])
        for _, area, cu, cv_, big in ranked[:most]:
            f = verify_small_plus(g, cu, cv_, 0.45 * big, noise=noise)
            if f is None:
                continue
            u, v, L, hw, ang, score = f
            if (score < MIN_SCORE or L < min_half_length or L >= 1.35 * SMALL_ARM_PX or abs(ang) > max_tilt
                    or u - L < 1 or v - L < 1 or u + L > shape[1] - 2 or v + L > shape[0] - 2):
                continue
            if expected_half_length and abs(L / expected_half_length - 1) > 0.35:
                continue
            out.append(MarkerCandidate(float(u + x0), float(v + y0), float(L), float(hw), float(ang), area,
                                       float(score), pol))
    return out


def find_candidates(gray, roi=None, *, polarity: str = "auto", expected_half_length=None,
                    min_half_length: float = 4.0, threads: bool = True, max_tilt: float = MAX_TILT) -> list:
    """Every ``+``-shaped candidate in an 8-bit grey image, best first.

    Parameters
    ----------
    gray : ndarray (H, W) uint8
        The frame.
    roi : tuple of int, optional
        ``(x, y, w, h)`` search window [px]; candidates cut by its border are
        ignored.
    polarity : str
        ``"auto"`` (both), ``"bright"`` or ``"dark"``: paint lighter or darker
        than the plate.
    expected_half_length : float, optional
        Known arm half length [px]; candidates more than 35 % off are ignored.
    min_half_length : float
        Shortest arm half length considered [px].
    threads : bool
        Search the two polarities in two threads (the result is the same).
    max_tilt : float
        Largest tilt of the arms from the image axes [rad], at most π/4
        (:data:`MAX_TILT` unless the campaign says where a marker tilted
        further must be: :func:`shoerig.pipeline.choose_markers`).

    Returns
    -------
    list of MarkerCandidate
        Sorted by score, highest first; one per place (a marker found at
        several thresholds appears once, with its best fit).
    """
    x0, y0 = 0, 0
    img = gray
    if roi is not None:
        x0, y0, w, h = (int(v) for v in roi)
        x0, y0 = max(0, x0), max(0, y0)
        img = gray[y0:y0 + h, x0:x0 + w]
    if img.size == 0 or min(img.shape) < 8:
        return []
    blur = cv2.GaussianBlur(img, (5, 5), 1.0)
    pols = ("bright", "dark") if polarity == "auto" else (polarity,)
    sigma = _noise(blur)

    masks = {}   # each polarity's masks, made once (the small search below reads them too)

    def one(pol):
        masks[pol] = _masks(blur, pol, sigma)
        return _polarity_candidates(blur, pol, sigma, min_half_length, expected_half_length, x0, y0, masks[pol],
                                    max_tilt, img)

    if len(pols) == 2 and threads:
        # the polarities are independent: two threads (labelling, distance
        # transforms and the compiled kernels release the GIL)
        with ThreadPoolExecutor(max_workers=2) as ex:
            found = [c for part in ex.map(one, pols) for c in part]
    else:
        found = [c for pol in pols for c in one(pol)]
    if ((expected_half_length is None or expected_half_length < 1.35 * SMALL_ARM_PX)
            and not any(c.half_length >= SMALL_ARM_PX for c in found)):
        # no '+' of the profile fits' size in view: small ones, verified by their image (rule 0)
        found += _small_candidates(img, {pol: masks[pol] for pol in pols}, min_half_length, expected_half_length,
                                   x0, y0, max_tilt=max_tilt)
    # one candidate per place: the best-scoring fit
    found.sort(key=lambda c: -c.iou)
    out = []
    for c in found:
        if all(math.hypot(c.u - o.u, c.v - o.v) > max(2.0, 0.5 * o.half_length) for o in out):
            out.append(c)
    return out


def select_marker(candidates, roi=None):
    """Apply the selection rule (module docstring) to candidates.

    Parameters
    ----------
    candidates : list of MarkerCandidate
        From :func:`find_candidates`.
    roi : tuple of int, optional
        ``marker_roi_px`` ``(x, y, w, h)`` [px].

    Returns
    -------
    MarkerCandidate or None
        None when there is no candidate.

    Raises
    ------
    AmbiguousMarkerError
        When the rule cannot decide.
    """
    if not candidates:
        return None
    longest = max(c.half_length for c in candidates)
    comp = sorted((c for c in candidates if c.half_length >= 0.5 * longest), key=lambda c: -c.iou)
    if len(comp) == 1 or comp[0].iou - comp[1].iou >= SCORE_MARGIN:
        return comp[0]
    close = [c for c in comp if comp[0].iou - c.iou < SCORE_MARGIN]
    if roi is not None:
        x, y, w, h = roi
        inside = [c for c in close if x <= c.u < x + w and y <= c.v < y + h]
        if len(inside) == 1:
            return inside[0]
    raise AmbiguousMarkerError(close)


def not_scenery(candidates, others, *, tolerance_px: float = 2.0, share: float = 0.9, min_others: int = 2):
    """The candidates that do not stay put across records (rule 6).

    Parameters
    ----------
    candidates : list of MarkerCandidate
        One record's frame's candidates (:func:`find_candidates`).
    others : list of list of MarkerCandidate
        Candidates in the first frame of each other record of the campaign.
    tolerance_px : float
        How close [px] a candidate of another record must be, with the same
        polarity and an arm within 25 %, to count as the same thing in place.
    share : float
        Fraction of the other records [-] that must show a candidate at its
        place for it to be scenery: not all of them, so that paint on the rig
        missed once (noise, a passing arm) is still scenery; not fewer, so
        that a plate resting at its stop in a few records' first frames
        (loads below the preload) still moves.
    min_others : int
        Fewest other records [-] that make the comparison mean anything.

    Returns
    -------
    list of MarkerCandidate
        Those that are not scenery; all of them when there are too few other
        records to compare with.
    """
    others = [o for o in others if o is not None]
    if len(others) < min_others:
        return list(candidates)

    def in_place(c, cands):
        return any(math.hypot(c.u - o.u, c.v - o.v) <= tolerance_px and o.polarity == c.polarity
                   and abs(o.half_length / c.half_length - 1) <= 0.25 for o in cands)

    need = share * len(others)
    return [c for c in candidates if sum(in_place(c, cands) for cands in others) < need]



@dataclass(frozen=True)
class PlatePath:
    """The line the marker's choices lie along across a campaign's records (rule 7).

    Attributes
    ----------
    polarity : str
        The marker's polarity.
    half_length : float
        Median arm half length of the choices of that polarity [px].
    centre : ndarray (2,)
        Mean of the inliers' places [px].
    axis, normal : ndarray (2,)
        Unit vectors along and across the line.
    lo, hi : float
        Extent along ``axis`` from ``centre`` [px]: the inliers' span,
        widened by twice as much on each side (the records whose marker the
        detector missed, tilted further by a deeper load, lie past the
        choices' span: in a campaign that lost the deepest three of eight
        records, 1.4 spans past).
    band : float
        Half width of the band about the line [px].
    angle0, angle_rate : float
        Arm angle at ``centre`` [rad] and its change along the line [rad/px]
        (the plate turns with the lever as it moves), fitted to the inliers.
    angle_tol : float
        How far [rad] a candidate's angle may be from that line's at the
        inliers' mean place: :data:`PATH_TILT_TOL`, or three times the inliers'
        rms residual if larger (π/4, no test, with fewer than three inliers);
        widened away from it by three standard errors of the fitted rate.
    t_mean, rate_se : float
        The inliers' mean place along ``axis`` [px] and the rate's standard
        error [rad/px] (from a residual of at least 1°: the detector's angle).
    """

    polarity: str
    half_length: float
    centre: np.ndarray
    axis: np.ndarray
    normal: np.ndarray
    lo: float
    hi: float
    band: float
    angle0: float
    angle_rate: float
    angle_tol: float = PATH_TILT_TOL
    t_mean: float = 0.0
    rate_se: float = 0.0

    def contains(self, c, size_ratio: float = 2.0) -> bool:
        """Whether a candidate looks and sits like the marker: its polarity, an arm within
        ``size_ratio`` of the median either way, inside the band and the extent."""
        d = np.array([c.u, c.v]) - self.centre
        return (c.polarity == self.polarity
                and max(c.half_length / self.half_length, self.half_length / c.half_length) <= size_ratio
                and abs(float(d @ self.normal)) <= self.band and self.lo <= float(d @ self.axis) <= self.hi)

    def angle_at(self, u: float, v: float) -> float:
        """The arm angle the line predicts at pixel (u, v) [rad] (not folded)."""
        return self.angle0 + self.angle_rate * float((np.array([u, v]) - self.centre) @ self.axis)

    def angle_ok(self, c) -> bool:
        """Whether a candidate's arms are at the angle the line predicts at its place (within ``angle_tol``)."""
        t = float((np.array([c.u, c.v]) - self.centre) @ self.axis)
        tol = self.angle_tol + 3.0 * self.rate_se * abs(t - self.t_mean)
        return abs(_wrap_quarter(c.angle - self.angle_at(c.u, c.v))) <= tol

    def region(self, margin_arms: float = 3.0, shape=None):
        """``(x, y, w, h)`` [px] holding the band's extent, widened by ``margin_arms`` arms."""
        ends = np.array([self.centre + self.lo * self.axis, self.centre + self.hi * self.axis])
        r = self.band + margin_arms * self.half_length
        x0, y0 = np.floor(ends.min(axis=0) - r)
        x1, y1 = np.ceil(ends.max(axis=0) + r)
        x0, y0 = max(0, int(x0)), max(0, int(y0))
        if shape is not None:
            x1, y1 = min(int(x1), shape[1]), min(int(y1), shape[0])
        return x0, y0, int(x1) - x0, int(y1) - y0


def _wrap_quarter(a):
    """An angle difference folded into [-π/4, π/4) [rad]: arms repeat every 90°."""
    return (a + math.pi / 4) % (math.pi / 2) - math.pi / 4


def plate_path(decided, *, band_arms: float = 2.0, size_ratio: float = 2.0):
    """The plate's path through the markers chosen in a campaign's records (rule 7), or None.

    The line is the one through two choices that the most choices of the
    marker's polarity and size lie within ``band_arms`` arms of (a choice
    made on other paint in a few records does not tilt it), refitted to
    those inliers by total least squares.

    Parameters
    ----------
    decided : list of MarkerCandidate
        The marker as chosen in the campaign's records' first frames.
    band_arms : float
        Half width of the band about the path [arm half lengths].
    size_ratio : float
        Largest ratio [-] of arm half length to the choices' median, either
        way: a ring or a box that merges with the arms at some thresholds
        lengthens the fitted arm by up to ~60 %; paint of another size is at
        least twice or half the marker's.

    Returns
    -------
    PlatePath or None
        None when there is no path to go by: as many choices of each
        polarity (a tie broken by chance made the choice depend on the
        process's string hashing) unless only one polarity's places spread by
        an arm's length (the plate moves; paint chosen in records that show
        one scene does not), fewer than two alike in polarity and size, or
        places that do not spread by an arm's length (a plate that did not
        move).
    """
    if len(decided) < 2:
        return None

    def alike_size(c, L):
        return max(c.half_length / L, L / c.half_length) <= size_ratio

    def path(pol):
        L = float(np.median([c.half_length for c in decided if c.polarity == pol]))
        alike = [c for c in decided if c.polarity == pol and alike_size(c, L)]
        if len(alike) < 2:
            return None
        P = np.array([(c.u, c.v) for c in alike], float)
        band = band_arms * L
        best, inl = None, None
        for i in range(len(P)):
            for j in range(i + 1, len(P)):
                d = P[j] - P[i]
                n = float(np.hypot(*d))
                if n < L:
                    continue
                e = np.array([-d[1], d[0]]) / n
                off = np.abs((P - P[i]) @ e)
                key = (int(np.count_nonzero(off <= band)), -float(off[off <= band].sum()))
                if best is None or key > best:
                    best, inl = key, off <= band
        if inl is None or np.count_nonzero(inl) < 2:
            return None
        Q = P[inl]
        m = Q.mean(axis=0)
        _, _, vt = np.linalg.svd(Q - m)
        t = (Q - m) @ vt[0]
        span = float(t.max() - t.min())
        if span < L:
            return None
        # the arm angle along the line (unwrapped about the inliers' median)
        a = np.array([c.angle for c, k in zip(alike, inl) if k], float)
        a = float(np.median(a)) + np.array([_wrap_quarter(x - float(np.median(a))) for x in a])
        rate = float(np.polyfit(t, a, 1)[0]) if len(a) >= 3 else 0.0
        a0 = float(np.mean(a) - rate * np.mean(t))
        rms = float(np.sqrt(np.mean((a - a0 - rate * t) ** 2)))
        tol = max(PATH_TILT_TOL, 3.0 * rms) if len(a) >= 3 else math.pi / 4
        sxx = float(np.sum((t - t.mean()) ** 2))
        rate_se = max(rms, math.radians(1.0)) / math.sqrt(sxx) if len(a) >= 3 and sxx > 0 else 0.0
        return PlatePath(pol, L, m, vt[0], vt[1], float(t.min() - 2 * span), float(t.max() + 2 * span),
                         band, a0, rate, tol, float(t.mean()), rate_se)

    pols = [c.polarity for c in decided]
    ranked = sorted(set(pols), key=lambda p: (-pols.count(p), p))
    if len(ranked) > 1 and pols.count(ranked[0]) == pols.count(ranked[1]):
        # as many of each polarity: the one whose places move, if only one does
        moving = [p for p in ranked[:2] if path(p) is not None]
        if len(moving) != 1:
            return None   # (the choices mark no polarity, so no path)
        ranked = moving
    return path(ranked[0])


def on_path(candidates, decided, *, band_arms: float = 2.0, size_ratio: float = 2.0):
    """Rule 7: the candidates that look and sit like the marker chosen in the other records.

    Parameters
    ----------
    candidates : list of MarkerCandidate
        One record's candidates.
    decided : list of MarkerCandidate or PlatePath
        The marker as chosen in the campaign's records' first frames, or the
        path already made from them (:func:`plate_path`).
    band_arms, size_ratio : float
        See :func:`plate_path`.

    Returns
    -------
    list of MarkerCandidate or None
        Those of the path's polarity, with an arm within ``size_ratio`` of
        the choices' median, inside its band and extent; None when there is
        no path to go by (:func:`plate_path`).
    """
    path = decided if isinstance(decided, PlatePath) else plate_path(decided, band_arms=band_arms,
                                                                       size_ratio=size_ratio)
    if path is None:
        return None
    return [c for c in candidates if path.contains(c, size_ratio)]

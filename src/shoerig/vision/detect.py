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
    near the bars, while a disc, a square or a blob scores low.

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
    6. Across a campaign (``shoerig.pipeline.track_campaign``), before that
       exit: the marker is on the plate, which sits elsewhere at another
       load; paint on the rig's frame sits at the same pixel in every record.
       A candidate found at its place in the first frame of every other
       record is scenery (:func:`not_scenery`); the rule is applied again to
       the others, and a window around its choice decides (rule 4).

Pure functions: arrays in, candidates out; pixels ``(u, v)`` = (column,
row), angles in radians.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["MarkerCandidate", "AmbiguousMarkerError", "find_candidates", "select_marker", "not_scenery",
           "MIN_SCORE",
           "SCORE_MARGIN", "MAX_TILT"]

#: largest tilt of the arms from the image axes accepted [rad]: midway between
#: the ±30° a marker may be tilted and the 45° of a painted ``×``,
#: less a margin for the perspective that shears a ``×``
MAX_TILT = math.radians(36.0)
#: band-IoU with the ideal ``+`` a candidate needs [-]
MIN_SCORE = 0.62
#: lead in score that decides between two candidates [-]
SCORE_MARGIN = 0.08
#: shortest arm run over the longest of the four, for a ``+`` [-]
MIN_ARM_BALANCE = 0.55
#: fewest pixels in a blob (a ``+`` of 5 px arms and 1 px half width has ~36)
MIN_AREA_PX = 20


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


def _sdf_plus(x, y, L, w):
    """Signed distance [px] to a '+' of half length L and half width w (arms along x and y)."""
    ax, ay = np.abs(x), np.abs(y)

    def box(qx, qy):
        ox, oy = np.maximum(qx, 0.0), np.maximum(qy, 0.0)
        return np.hypot(ox, oy) + np.minimum(np.maximum(qx, qy), 0.0)

    return np.minimum(box(ax - L, ay - w), box(ax - w, ay - L))


def _runs(mask, cu, cv, rmax, step=1):
    """Run length [px] inside ``mask`` from (cu, cv) along every ``step``-th ray of :data:`_RAY_ANGLES`.

    The rays are sampled every 0.7 px out to ``rmax``, in blocks of growing
    length: a ray is done at its first sample outside the paint (most rays
    leave the paint within an arm's length, long before ``rmax``, the image's
    diagonal).
    """
    h, w = mask.shape
    r_all = np.arange(0.0, rmax, 0.7)
    cs, sn = _COS[::step], _SIN[::step]
    res = np.full(cs.size, r_all[-1])   # never outside: the last sample
    todo = np.arange(cs.size)
    start, blk = 0, 48
    while todo.size and start < r_all.size:
        r = r_all[start:start + blk]
        uu = np.rint(cu + np.outer(cs[todo], r)).astype(np.intp)
        vv = np.rint(cv - np.outer(sn[todo], r)).astype(np.intp)
        inside = (uu >= 0) & (uu < w) & (vv >= 0) & (vv < h)
        vals = np.zeros(uu.shape, bool)
        vals[inside] = mask[vv[inside], uu[inside]]
        out = ~vals
        hit = out.any(axis=1)
        # first sample outside the paint along each ray that left it in this block
        res[todo[hit]] = r[np.argmax(out[hit], axis=1)]
        todo = todo[~hit]
        start += blk
        blk *= 2
    return res


def _fit_plus(mask, cu, cv, dt_val):
    """Fit an ideal '+' from a possible crossing point; (score, angle, L, w, cu, cv) or None."""
    h, w = mask.shape
    rmax = float(math.hypot(h, w))
    # coarse look (every 5°, arms are at least ~5° wide seen from the crossing): four arms at all?
    coarse = _runs(mask, cu, cv, rmax, step=5)
    q5 = len(coarse) // 4
    f5 = np.minimum.reduce([coarse[:q5], coarse[q5:2 * q5], coarse[2 * q5:3 * q5], coarse[3 * q5:]])
    # (or, when other paint leaves the crossing — a line through it, two rays far
    # longer than the arms — four arms much longer than the bars are wide: a
    # streak, a disc or a square, seen from inside, has none longer than √2·w)
    if f5.max() < 3.0 or (f5.max() < 0.4 * coarse.max() and f5.max() < 2.5 * dt_val):
        return None
    runs = _runs(mask, cu, cv, rmax)
    n = len(runs)
    q = n // 4
    # a run longer than the longest direction in which all four arms exist is other
    # paint leaving the crossing (a line through it): capped, so that its two long
    # rays cannot outweigh the four arms in the sum below
    cr = np.minimum(runs, 1.5 * float(f5.max()))
    four = cr[:q] + cr[q:2 * q] + cr[2 * q:3 * q] + cr[3 * q:]
    # smooth over ±1° so that one lucky ray does not decide
    four = (np.roll(four, 1) + four + np.roll(four, -1)) / 3.0
    # a thick bar gives full runs over ±atan(w/L) about its axis: the arms lie in
    # the middle of the plateau of longest runs (circular mean, period 90°)
    top = np.nonzero(four >= 0.97 * four.max())[0]
    ph = np.exp(1j * 2 * np.pi * top / q).mean()
    k = int(round(np.angle(ph) / (2 * np.pi) * q)) % q
    arms = np.array([runs[(k + j * q) % n] for j in range(4)])
    L = float(np.median(arms))
    if arms.min() < MIN_ARM_BALANCE * arms.max() or L < 4.0:
        return None
    hw = dt_val / math.sqrt(2.0)
    if hw < 0.5 or hw > 0.3 * L:
        return None
    ang = math.radians(k % 90)
    if ang >= math.pi / 4:
        ang -= math.pi / 2
    if abs(ang) > MAX_TILT:
        return None
    # image angle: rays are counter-clockwise with v up; arms measured from +u
    # only the neighbourhood of the ideal '+' matters
    R = int(math.ceil(L + 2 * hw + 3))
    r0, r1 = max(0, int(cv) - R), min(h, int(cv) + R + 1)
    c0, c1 = max(0, int(cu) - R), min(w, int(cu) + R + 1)
    mask = mask[r0:r1, c0:c1]
    vv, uu = np.mgrid[r0:r1, c0:c1].astype(np.float32)
    du, dv = uu - cu, -(vv - cv)

    def score(a_, wf):
        ca, sa = math.cos(a_), math.sin(a_)
        d = _sdf_plus(ca * du + sa * dv, -sa * du + ca * dv, L, wf)
        ideal = d <= 0
        m = mask & (d <= max(1.5, wf))
        union = np.count_nonzero(m | ideal)
        return np.count_nonzero(m & ideal) / union if union else 0.0

    # the angle within the runs' plateau (±atan(w/L)) that fits best, then the width
    span = math.atan(hw / L)
    if score(ang, hw) < MIN_SCORE - 0.2:
        return None
    best = max((score(a_, hw), a_) for a_ in ang + np.linspace(-span, span, 7))
    ang = best[1]
    best = max((score(ang, hw * f), hw * f) for f in (0.8, 1.0, 1.25))
    if abs(ang) > MAX_TILT:
        return None
    # image angle convention of MarkerCandidate: v down, so the sign flips
    return best[0], -ang, L, best[1]


def _masks(img, polarity):
    """Binary masks of paint of one polarity: global Otsu and local-mean thresholds."""
    g = img if polarity == "bright" else 255 - img
    # noise of the smoothed image from the median absolute Laplacian
    lap = cv2.Laplacian(g, cv2.CV_32F)
    sigma = 1.4826 * float(np.median(np.abs(lap - np.median(lap)))) / math.sqrt(20.0)
    c = max(2.0, 3.0 * sigma)
    masks = []
    _, bw = cv2.threshold(g, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    masks.append(bw)
    h, w = g.shape
    for frac in (8, 3, 1.2):
        b = int(min(h, w) / frac) | 1
        if b < 15:
            continue
        bw = cv2.adaptiveThreshold(g, 255, cv2.ADAPTIVE_THRESH_MEAN_C, cv2.THRESH_BINARY, b, -c)
        masks.append(bw)
    return masks


def find_candidates(gray, roi=None, *, polarity: str = "auto", expected_half_length=None,
                    min_half_length: float = 4.0) -> list:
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
    found = []
    k3 = np.ones((3, 3), np.uint8)
    for pol in pols:
        for bw in _masks(blur, pol):
            bw = cv2.morphologyEx(bw, cv2.MORPH_CLOSE, k3)
            n, lab, stats, _ = cv2.connectedComponentsWithStats(bw, connectivity=8)
            for k in range(1, n):
                area = int(stats[k, cv2.CC_STAT_AREA])
                bw_k, bh_k = int(stats[k, cv2.CC_STAT_WIDTH]), int(stats[k, cv2.CC_STAT_HEIGHT])
                if area < MIN_AREA_PX or min(bw_k, bh_k) < 2 * min_half_length:
                    continue
                if area > 0.25 * img.size:
                    continue  # the plate or the background, not paint
                fill = area / (bw_k * bh_k)
                if not (0.03 < fill < 0.8):
                    continue
                ls, ts = int(stats[k, cv2.CC_STAT_LEFT]), int(stats[k, cv2.CC_STAT_TOP])
                touches = ls == 0 or ts == 0 or ls + bw_k >= img.shape[1] or ts + bh_k >= img.shape[0]
                if touches and area < 400:
                    continue  # cut by the image or search window: not a whole marker
                sub = np.pad(lab[ts:ts + bh_k, ls:ls + bw_k] == k, 2)
                dt = cv2.distanceTransform(sub.astype(np.uint8), cv2.DIST_L2, 5)
                # possible crossing points: the distance transform's strongest local maxima
                dmax = float(dt.max())
                if dmax < 0.7:
                    continue
                big, small = max(bw_k, bh_k), min(bw_k, bh_k)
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
                        if len(taken) == 3:
                            break
                best = None
                for j in taken:
                    fit = _fit_plus(sub, float(pu[j]), float(pv[j]), float(dt[pv[j], pu[j]]))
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
                if cu_ - L < 1 or cv2_ - L < 1 or cu_ + L > img.shape[1] - 2 or cv2_ + L > img.shape[0] - 2:
                    continue
                if expected_half_length and abs(L / expected_half_length - 1) > 0.35:
                    continue
                found.append(MarkerCandidate(float(pu_ + ls - 2 + x0), float(pv_ + ts - 2 + y0), L, hw, ang,
                                             area, float(score), pol))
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


def not_scenery(candidates, others, *, tolerance_px: float = 2.0):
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

    Returns
    -------
    list of MarkerCandidate
        Those that some other record does not show at their place; all of
        them when there is no other record to compare with.
    """
    others = [o for o in others if o is not None]
    if not others:
        return list(candidates)

    def in_place(c, cands):
        return any(math.hypot(c.u - o.u, c.v - o.v) <= tolerance_px and o.polarity == c.polarity
                   and abs(o.half_length / c.half_length - 1) <= 0.25 for o in cands)

    return [c for c in candidates if not all(in_place(c, cands) for cands in others)]

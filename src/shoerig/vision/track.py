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
    nothing is used. The converged bars are then refitted to their edges'
    profile (:mod:`shoerig.vision.profile`: the pixel footprint through a
    fitted Gaussian blur, from the same accepted pixels), which weights the
    edge pixels that carry the position instead of summing the plateaus'
    noise, and leaves clipped pixels out (saturated paint).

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
from dataclasses import dataclass, replace

import cv2
import numpy as np
from numba import njit

from .detect import (MAX_TILT, PATH_TILT_TOL, AmbiguousMarkerError, MarkerCandidate, _wrap_quarter,
                     find_candidates, select_marker)
from .profile import _backward, _cholesky, _forward, fit_bar_profile
from .small import MEASURE_ARM_PX, THIN_ARM_PX, THIN_BAR_PX, fit_plus_image
from .steady import MIN_TILES, SceneryShift, camera_motion

__all__ = ["MarkerCandidate", "AmbiguousMarkerError", "find_marker", "MarkerTracker", "TrackResult",
           "track_frames", "measure_plus"]


def find_marker(gray, roi=None, *, expected_half_length=None, shape: str = "plus",
                polarity: str = "auto", max_tilt: float = MAX_TILT, accept=None) -> MarkerCandidate | None:
    """Find the painted ``+`` in an 8-bit grey image (:mod:`shoerig.vision.detect`).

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
    polarity : str
        ``"auto"``, ``"bright"`` or ``"dark"`` (for ``shape="plus"``).
    max_tilt : float
        Largest tilt of the arms from the image axes [rad] (for ``shape="plus"``).
    accept : callable, optional
        ``accept(candidate) -> bool``: only candidates it accepts compete (for ``shape="plus"``).

    Returns
    -------
    MarkerCandidate or None

    Raises
    ------
    AmbiguousMarkerError
        When several candidates compete and the selection rule cannot decide.
    """
    if shape == "any":
        x0, y0 = 0, 0
        img = gray
        if roi is not None:
            x0, y0, w, h = (int(v) for v in roi)
            img = gray[y0:y0 + h, x0:x0 + w]
        if img.size == 0:
            return None
        return _nearest_component(cv2.GaussianBlur(img, (3, 3), 0), x0, y0)
    cands = find_candidates(gray, roi, polarity=polarity, expected_half_length=expected_half_length,
                            max_tilt=max_tilt)
    if accept is not None:
        cands = [c for c in cands if accept(c)]
    return select_marker(cands, roi)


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


_HEAP_SET = False


def keep_heap():
    """Keep freed memory in the process heap while tracking (glibc only; once per process).

    A process-wide setting, so no library function makes it: the command
    line does (``shoerig.cli.main``); a script may call it.

    glibc returns freed memory at the top of the heap above 128 kB to the
    system at once, and lowers its mmap threshold as it goes; a frame's
    measurement makes and frees temporaries of some tens of kB, so each frame
    page-faults them in again (measured: one line of six array operations on a
    12 k-pixel window 260 µs instead of 28 µs). Raising both thresholds keeps
    that memory for the next frame.
    """
    global _HEAP_SET
    if _HEAP_SET:
        return
    _HEAP_SET = True
    try:
        import ctypes

        libc = ctypes.CDLL(None)
        libc.mallopt(-1, 256 << 20)   # M_TRIM_THRESHOLD
        libc.mallopt(-3, 32 << 20)    # M_MMAP_THRESHOLD
    except (OSError, AttributeError, TypeError):  # not glibc: nothing to do
        pass



# ------------------------------------------------------- compiled kernels
# The measurement's per-frame work on the marker's few thousand pixels, in
# single passes: as numpy array operations each costs a call's overhead and a
# temporary for a few microseconds of arithmetic.

@njit(cache=True, nogil=True)
def _nb_median(x):
    """Median of a 1-D array (the mean of the middle two for an even count), as ``np.median``."""
    return np.median(x)


@njit(cache=True, nogil=True)
def _nb_select_plus(X, Y, A, g, cx, cy, c, s, L, w, mk):
    """The window's pixels within ``L + mk`` along and ``w + mk`` across either arm [m] of the '+' at (cx, cy).

    ``X, Y, A, g``: 2-D views of the window (plate coordinates [m], area
    [m²], intensity [DN]); the arms along (c, s) and (−s, c). Returns the
    kept pixels' X, Y, A [m, m²] and g (float64) as 1-D arrays, in the
    window's row-major order.
    """
    H, W = X.shape
    n = H * W
    Xo = np.empty(n)
    Yo = np.empty(n)
    Ao = np.empty(n)
    go = np.empty(n)
    m = 0
    La, wa = L + mk, w + mk
    for i in range(H):
        for j in range(W):
            dx = X[i, j] - cx
            dy = Y[i, j] - cy
            aa = abs(c * dx + s * dy)
            bb = abs(-s * dx + c * dy)
            if aa <= La and bb <= La and (aa <= wa or bb <= wa):
                Xo[m] = X[i, j]
                Yo[m] = Y[i, j]
                Ao[m] = A[i, j]
                go[m] = g[i, j]
                m += 1
    return Xo[:m], Yo[:m], Ao[:m], go[:m]


@njit(cache=True, nogil=True)
def _nb_robust_plane(DX, DY, g, idx, rounds):
    """Least-squares plane g ≈ p0 + p1·DX + p2·DY over the pixels ``idx``, outliers (> 3 σ, MAD) left out.

    As :func:`_robust_fit` with ``V = (1, DX, DY)``. Returns (p, σ [DN], ok):
    ``ok`` False when too few pixels are left before any fit.
    """
    m = idx.size
    keep = np.ones(m, np.bool_)
    p = np.zeros(3)
    sig = 0.0
    fitted = False
    M = np.empty((3, 3))
    r = np.empty(3)
    res = np.empty(m)
    for _ in range(rounds + 1):
        nk = 0
        for q in range(m):
            if keep[q]:
                nk += 1
        if nk < 6:
            return p, sig, fitted
        for u in range(3):
            r[u] = 0.0
            for v in range(3):
                M[u, v] = 0.0
        gk = np.empty(nk)
        jj = 0
        for q in range(m):
            if not keep[q]:
                continue
            i = idx[q]
            v0, v1, v2, gi = 1.0, DX[i], DY[i], float(g[i])
            M[0, 0] += v0 * v0
            M[0, 1] += v0 * v1
            M[0, 2] += v0 * v2
            M[1, 1] += v1 * v1
            M[1, 2] += v1 * v2
            M[2, 2] += v2 * v2
            r[0] += v0 * gi
            r[1] += v1 * gi
            r[2] += v2 * gi
            gk[jj] = gi
            jj += 1
        M[1, 0] = M[0, 1]
        M[2, 0] = M[0, 2]
        M[2, 1] = M[1, 2]
        Lc = np.empty((3, 3))
        if _cholesky(M, Lc, 3):
            p = r.copy()
            _forward(Lc, p, 3)
            _backward(Lc, p, 3)
        else:   # singular (the pixels on a line): the level alone
            p = np.zeros(3)
            p[0] = np.median(gk)
        fitted = True
        rk = np.empty(nk)
        jj = 0
        for q in range(m):
            i = idx[q]
            res[q] = float(g[i]) - (p[0] + p[1] * DX[i] + p[2] * DY[i])
            if keep[q]:
                rk[jj] = res[q]
                jj += 1
        # the MAD about the residuals' median (the upper middle value), not about zero
        med = np.partition(rk, nk // 2)[nk // 2]
        ar = np.abs(rk - med)
        sig = 1.4826 * np.partition(ar, nk // 2)[nk // 2] + 1e-9
        same = True
        for q in range(m):
            new = abs(res[q] - med) <= 3.0 * sig
            if new != keep[q]:
                same = False
            keep[q] = new
        if same:
            break
    return p, sig, fitted


@njit(cache=True, nogil=True)
def _nb_split_fraction(x, a, b):
    """:func:`_split_fraction` of one offset ``x`` for projected sides ``a ≥ b`` [m]."""
    if b < 1e-6 * a:
        u = 0.5 + x / a
        return 0.0 if u < 0.0 else (1.0 if u > 1.0 else u)
    h1, h2 = 0.5 * (a + b), 0.5 * (a - b)
    p1 = max(x + h1, 0.0)
    p2 = max(x + h2, 0.0)
    p3 = max(x - h2, 0.0)
    p4 = max(x - h1, 0.0)
    return (p1 * p1 - p2 * p2 - p3 * p3 + p4 * p4) / (2.0 * a * b)


@njit(cache=True, nogil=True)
def _nb_bar_select(t, n, half, lo_t, hi_t, pix):
    """The band's pixels (|n| ≤ half) between ``lo_t`` and ``hi_t`` along the bar [m], their taper and bins.

    Returns (indices into ``t``, the taper ``om`` without the area, each
    pixel's bin along the bar (from 0), the bin length [m]).
    """
    N = t.size
    idx = np.empty(N, np.int64)
    m = 0
    for i in range(N):
        at = abs(t[i])
        if abs(n[i]) <= half and at >= lo_t and at <= hi_t:
            idx[m] = i
            m += 1
    idx = idx[:m]
    ramp = 0.5 * (hi_t - lo_t)
    blen = max(pix, min(3.0 * pix, 0.5 * (hi_t - lo_t)))
    tap = np.empty(m)
    k = np.empty(m, np.int64)
    kmin = 0
    for q in range(m):
        ti = t[idx[q]]
        at = abs(ti)
        x = min(at - lo_t, hi_t - at) / ramp
        x = 0.0 if x < 0.0 else (1.0 if x > 1.0 else x)
        tap[q] = 0.5 - 0.5 * math.cos(math.pi * x)
        k[q] = int(math.floor(ti / blen))
        if q == 0 or k[q] < kmin:
            kmin = k[q]
    for q in range(m):
        k[q] -= kmin
    return idx, tap, k, blen


@njit(cache=True, nogil=True)
def _nb_bar_fit(t, n, cov, area, om, k, blen, width_ref, pix, half, ea, eb, noise_cov):
    """The rest of :func:`_bar_line` on its selected pixels (all 1-D, the same length).

    ``om``: taper times area; ``k``: bins; ``width_ref`` < 0: measured;
    ``noise_cov`` < 0: no margin test; ``ea ≥ eb``: a pixel's sides projected
    across the bar [m]. Returns (ok, n0, slope, paint sum, width, accepted
    bins, bins, the weights) with ``ok`` False where :func:`_bar_line` gives None.
    """
    M = t.size
    nb = 0
    for q in range(M):
        if k[q] + 1 > nb:
            nb = k[q] + 1
    S0 = np.zeros(nb)
    Nk = np.zeros(nb)
    cnt = np.zeros(nb)
    Eu = np.zeros(nb)
    El = np.zeros(nb)
    cu = np.zeros(nb)
    cl = np.zeros(nb)
    edge_lim = half - pix
    for q in range(M):
        kk = k[q]
        ca = cov[q] * area[q]
        S0[kk] += ca
        Nk[kk] += area[q]
        cnt[kk] += 1.0
        if abs(n[q]) > edge_lim:
            if n[q] > 0:
                Eu[kk] += ca
                cu[kk] += 1.0
            elif n[q] < 0:
                El[kk] += ca
                cl[kk] += 1.0
    npos = 0
    for j in range(nb):
        if Nk[j] > 0:
            npos += 1
    pos = np.empty(npos)
    jj = 0
    for j in range(nb):
        if Nk[j] > 0:
            pos[jj] = Nk[j]
            jj += 1
    thr = 0.3 * np.median(pos)
    ok = Nk > thr
    nok = 0
    for j in range(nb):
        if ok[j]:
            nok += 1
    empty = np.zeros(M)
    if nok < 2:
        return False, 0.0, 0.0, 0.0, 0.0, 0, 0, empty
    Wk = np.zeros(nb)
    Wok = np.empty(nok)
    jj = 0
    for j in range(nb):
        if ok[j]:
            Wk[j] = S0[j] / Nk[j]
            Wok[jj] = Wk[j]
            jj += 1
    ref = width_ref if width_ref >= 0.0 else np.median(Wok)
    if ref <= 0:
        return False, 0.0, 0.0, 0.0, 0.0, 0, 0, empty
    good = np.empty(nb, np.bool_)
    for j in range(nb):
        good[j] = ok[j] and abs(Wk[j] / ref - 1.0) < 0.2
    if noise_cov >= 0.0:
        for side in range(2):
            Es = Eu if side == 0 else El
            cs = cu if side == 0 else cl
            Em = np.empty(nb)
            Eok = np.empty(nok)
            jj = 0
            for j in range(nb):
                Em[j] = Es[j] / (Nk[j] if ok[j] else 1.0) * (2 * half)
                if ok[j]:
                    Eok[jj] = Em[j]
                    jj += 1
            med = np.median(Eok)
            mad = 1.4826 * np.median(np.abs(Eok - med))
            for j in range(nb):
                sd = noise_cov * math.sqrt(cs[j]) / max(cnt[j], 1.0) * (2 * half)
                lim = med + max(4.0 * mad, max(4.0 * sd, 0.1 * pix))
                good[j] = good[j] and Em[j] <= lim
    ngood = 0
    for j in range(nb):
        if good[j]:
            ngood += 1
    if ngood < max(2, 0.25 * nok):
        return False, 0.0, 0.0, 0.0, 0.0, 0, 0, empty
    # leaving bins out smoothly: the weight of a left-out bin and of its
    # neighbours' near halves falls to 0 linearly in t
    acc = np.empty(nb)
    for j in range(nb):
        left = 1.0 if j == 0 else (1.0 if good[j - 1] else 0.0)
        right = 1.0 if j == nb - 1 else (1.0 if good[j + 1] else 0.0)
        a_ = min(1.0 if good[j] else 0.0, min(left, right) + 0.5)
        acc[j] = 0.0 if a_ < 0.0 else (1.0 if a_ > 1.0 else a_)
    tmin = t[0]
    for q in range(M):
        if t[q] < tmin:
            tmin = t[q]
    off = math.floor(tmin / blen) + 0.5
    w_out = np.empty(M)
    s0 = s1 = s2 = r0 = r1 = 0.0
    for q in range(M):
        x = t[q] / blen - off
        if x <= 0.0:
            f = acc[0]
        elif x >= nb - 1:
            f = acc[nb - 1]
        else:
            j = int(math.floor(x))
            f = acc[j] + (x - j) * (acc[j + 1] - acc[j])
        o = om[q] * f
        w_out[q] = o
        side = 2.0 * _nb_split_fraction(n[q], ea, eb) - 1.0
        y = cov[q] * o * side * half
        s0 += o
        s1 += o * t[q]
        s2 += o * t[q] * t[q]
        r0 += y
        r1 += y * t[q]
    det = s0 * s2 - s1 * s1
    if det <= 1e-12 * s0 * s2:
        return False, 0.0, 0.0, 0.0, 0.0, 0, 0, empty
    n0 = (r0 * s2 - r1 * s1) / det
    slope = (s0 * r1 - s1 * r0) / det
    sg = 0.0
    Wg = np.empty(ngood)
    jj = 0
    for j in range(nb):
        if good[j]:
            sg += S0[j]
            Wg[jj] = Wk[j]
            jj += 1
    return True, n0, slope, sg, np.median(Wg), ngood, nok, w_out


def _median(x):
    """``np.median`` of a 1-D array by partition (the same value, without its overhead)."""
    n = x.size
    h = n // 2
    if n % 2:
        return np.partition(x, h)[h]
    q = np.partition(x, (h - 1, h))
    return 0.5 * (q[h - 1] + q[h])


def _robust_fit(V, g, rounds=1):
    """Least squares g ≈ p·V (V: one row per term, the first 1), outliers (> 3 σ, MAD) left out; (p, σ) or None.

    The numpy reference of the compiled :func:`_nb_robust_plane` (which the
    measurement uses; ``tests/test_vision.py`` checks they agree).
    """
    keep = np.ones(g.size, bool)
    p, sig = None, 0.0
    for _ in range(rounds + 1):
        n = int(keep.sum())
        if n < 2 * V.shape[0]:
            return None if p is None else (p, sig)
        Vk = V[:, keep]
        gg = g[keep]
        M = Vk @ Vk.T          # the normal equations in two products (not nine sums)
        r = Vk @ gg
        try:
            p = np.linalg.solve(M, r)
        except np.linalg.LinAlgError:
            p = np.zeros(V.shape[0])
            p[0] = _median(gg)
        res = g - p @ V
        # the MAD about the residuals' median, not about zero: where other paint
        # covers a fifth of the pixels the first fit is pulled toward it, and a
        # spread about zero would include the paint (median by partition)
        rk = res[keep]
        med = float(np.partition(rk, rk.size // 2)[rk.size // 2])
        ar = np.abs(rk - med)
        sig = 1.4826 * float(np.partition(ar, ar.size // 2)[ar.size // 2]) + 1e-9
        new = np.abs(res - med) <= 3.0 * sig
        if np.array_equal(new, keep):
            break
        keep = new
    return p, sig


@njit(cache=True, nogil=True)
def _sdf_plus_m(a, b, L, w):
    """Signed distance [m] to the '+' of half length L and half width w [m] (arms along a and b)."""
    out = np.empty(a.size)
    for i in range(a.size):
        aa, bb = abs(a[i]), abs(b[i])
        qx, qy = aa - L, bb - w
        d1 = math.hypot(max(qx, 0.0), max(qy, 0.0)) + min(max(qx, qy), 0.0)
        qx, qy = aa - w, bb - L
        d2 = math.hypot(max(qx, 0.0), max(qy, 0.0)) + min(max(qx, qy), 0.0)
        out[i] = min(d1, d2)
    return out


def _split_fraction(n, ext):
    """Fraction of a pixel centred at offset ``n`` [m] that lies on the positive side of the axis.

    ``ext = (p, q)``: the pixel's sides projected on the axis' normal [m]; the
    projection of a square pixel is the sum of two uniform widths, so the
    fraction is that trapezoid's CDF (linear only for pixels along the axis).
    """
    a, b = max(ext), min(ext)
    if b < 1e-6 * a:
        return np.clip(0.5 + n / a, 0.0, 1.0)

    def r(y):
        y = np.maximum(y, 0.0)
        return y * y

    h1, h2 = 0.5 * (a + b), 0.5 * (a - b)
    return (r(n + h1) - r(n + h2) - r(n - h2) + r(n - h1)) / (2.0 * a * b)


def _taper(t, lo, hi, ramp):
    """Weight 1 on lo + ramp ≤ |t| ≤ hi − ramp, falling smoothly (cosine) to 0 at lo and hi."""
    at = np.abs(t)
    x = np.clip(np.minimum(at - lo, hi - at) / ramp, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * x)


def _local_levels(k, n, g, area, lo_v, hi_v, w, pix, sig, zero):
    """Coverage with the plate and paint levels corrected bin by bin (a shadow, a highlight).

    The global planes ``lo_v``, ``hi_v`` [DN] are corrected in each bin by the
    mean residual of the plate on each side of the bar (interpolated across
    it) and of the paint inside, each smoothed over three bins and shrunk
    toward zero where it is within noise (``sig`` [DN] per pixel), so that
    noise does not become a local level.
    """
    e = 1.5 * pix
    up = n > w + e
    dn = n < -(w + e)
    core = np.abs(n) < w - min(e, 0.5 * w)
    nb = int(k.max()) + 1
    res_lo = g - lo_v
    res_hi = g - hi_v

    def corr(m, res):
        s_ = np.bincount(k[m], (res * area)[m], minlength=nb)
        a_ = np.bincount(k[m], area[m], minlength=nb)
        c_ = np.bincount(k[m], minlength=nb).astype(float)
        mean = np.where(a_ > 0, s_ / np.where(a_ > 0, a_, 1.0), 0.0)
        # three-bin smoothing
        wts = np.where(a_ > 0, 1.0, 0.0)
        num = np.convolve(mean * wts, [1, 2, 1], "same")
        den = np.convolve(wts, [1, 2, 1], "same")
        cnt = np.convolve(c_, [1, 1, 1], "same")
        mean = np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)
        thr = 2.0 * sig / np.sqrt(np.maximum(cnt, 1.0))
        return np.sign(mean) * np.maximum(np.abs(mean) - thr, 0.0)

    cu, cd, ch = corr(up, res_lo), corr(dn, res_lo), corr(core, res_hi)
    f = np.clip((n + w + e) / (2 * (w + e)), 0.0, 1.0)
    lo = lo_v + cd[k] + (cu[k] - cd[k]) * f
    lo0 = lo_v + 0.5 * (cu[k] + cd[k])          # the plate level under the bar's axis
    hi0 = hi_v + ch[k]
    # light is multiplicative about the zero-light level: where the plate level
    # changes across the bar (a shadow's edge along it), the paint's changes alike
    ratio = (lo - zero) / np.where(np.abs(lo0 - zero) > 1e-9, lo0 - zero, 1.0)
    ratio = np.where(np.abs(lo0 - zero) > 0.1 * np.abs(hi0 - lo0), ratio, 1.0)
    hi = zero + (hi0 - zero) * ratio
    den = np.maximum(hi - lo, 0.2 * _median(hi_v - lo_v))
    return np.clip((g - lo) / den, 0.0, 1.0)


def _bar_line(t, n, cov, area, lo_t, hi_t, width_ref, pix, half, ext, levels=None, noise_cov=None):
    """Centre line of one bar, from its paint between ``lo_t`` and ``hi_t`` along it.

    ``t`` along the bar, ``n`` across it [m], for the pixels near the marker;
    those of the bar's band (``|n| ≤ half`` [m]) are used. ``pix`` is the
    pixel size [m] and ``ext`` a pixel's sides projected across the bar [m];
    ``levels`` ``(g, lo_v, hi_v, w, sig, zero)`` for the same pixels, or None
    (the coverage ``cov`` as given; see :func:`_local_levels`); ``noise_cov``
    the pixel noise in coverage [-], or None: no test of the margins (the
    axis is not yet within a fraction of a pixel). Returns (n0, slope,
    coverage sum, width, accepted bins, bins, the pixels used (indices into
    the given ones), their weights (taper times area times accepted bins),
    the balance of the paint on the two sides of the crossing (the smaller
    over the larger [-])) or None.

    The band's pixels are cut into bins a few pixels long along the bar; a
    bin whose paint width is off the bar's (other paint, an occluder, a
    shadow's edge), or with paint in its outer margin on one side only, is
    left out smoothly; the offset of the bar at ``t`` is then (upper −
    lower edge)/2, each edge the integral of coverage on its side (a pixel
    straddling the axis split in proportion: exact for area-sampled
    pixels), fitted by a line over the tapered window along the bar.
    Compiled (:func:`_nb_bar_select`, :func:`_nb_bar_fit`).
    """
    if hi_t - lo_t < 1.5 * pix:
        return None
    t = np.ascontiguousarray(t, np.float64)
    n = np.ascontiguousarray(n, np.float64)
    sel, tap, k, blen = _nb_bar_select(t, n, float(half), float(lo_t), float(hi_t), float(pix))
    if sel.size < 8:
        return None
    ts, ns = t[sel], n[sel]
    ar = np.ascontiguousarray(area, np.float64)[sel]
    if levels is not None:
        g, lo_v, hi_v, w, sig, zero = levels
        cs = _local_levels(k, ns, g[sel], ar, lo_v[sel], hi_v[sel], w, pix, sig, zero)
    else:
        cs = np.ascontiguousarray(cov, np.float64)[sel]
    ok, n0, slope, paint, width, ngood, total, om = _nb_bar_fit(
        ts, ns, np.ascontiguousarray(cs, np.float64), ar, tap * ar, k, blen,
        -1.0 if width_ref is None else float(width_ref), float(pix), float(half), float(max(ext)), float(min(ext)),
        -1.0 if noise_cov is None else float(noise_cov))
    if not ok:
        return None
    # the paint on each side of the crossing: a '+' has both arms of each bar (a T, an L, a box's
    # edge meeting a bar has one)
    pc = om * cs
    side = (float(pc[ts > 0].sum()), float(pc[ts < 0].sum()))
    balance = min(side) / max(side) if max(side) > 0 else 0.0
    if balance < MIN_SIDE_BALANCE:
        # and in the bar's core alone, every bin counted: a bin left out for what lies beside the
        # bar (dark texture in its margin, a ring across it) still shows the arm's paint there, where
        # a T's missing arm shows the plate (a textured plate, test_steady: 4 of an arm's 5 bins
        # left out, 0.20-0.43 of the other side's paint counted, in two of five still frames)
        core = np.abs(ns - n0 - slope * ts) < 0.5 * width * half
        pk = tap * ar * cs * core
        side = (float(pk[ts > 0].sum()), float(pk[ts < 0].sum()))
        balance = max(balance, min(side) / max(side) if max(side) > 0 else 0.0)
    return n0, slope, paint, width, ngood, total, sel, om, balance


#: the paint of a bar's two arms (beyond the crossing, each side's accepted bins) below which
#: [smaller over larger, -] a measured '+' is a T or an L: a box touching the arm tips measured
#: where its edge meets a bar after a 16 px jump (3.5 mm off, test_looks). A line crossing an arm, an
#: occluder over a bin or a shadow's edge leave an arm most of its paint
MIN_SIDE_BALANCE = 0.3


#: a bar whose profile fit finds it blurred this much more [px] (standard deviation) than the sharpest
#: bar seen is smeared by motion: its edge integrals stand (:func:`measure_plus` ``blur_limit``). A box
#: smear of length l adds l²/12 to the blur's variance: over a 0.5 px camera blur, 0.6 px more is a
#: smear of about 3.4 px, where an accelerating plate's uneven smear starts to pull the profile fit by
#: more than the edge integrals' lower precision costs (four campaigns' dynamic records: frames moving
#: 0.5-2 mm a frame 4.08 µm rms at 0.6 px, 4.83 at 0.3; 4-9 mm a frame 6.8 at either, 18.8 without)
SMEAR_BLUR_PX = 0.6


#: exposures tried for a smeared marker, as fractions of the frame interval (a 1/1000 s shutter at
#: 250 fps, 1/500 s at 100 fps, half open, open): the footage does not say which
SHUTTER_FRACTIONS = (0.25, 0.5, 1.0)
#: and for a marker the whole-image fit measures, whose model is the smear itself (a box along the
#: motion): a ladder of √2 steps from a tenth of the interval to all of it, so that one of its smears
#: is within 19 % of any (the motion over a frame, the last measured, is not the speed while the
#: shutter is open: a plate decelerating into its stop moved 19 px over the last frame, 15 px now)
IMAGE_SHUTTER_FRACTIONS = tuple(0.1 * 2.0 ** (k / 2) for k in range(7)) + (1.0,)


#: a measurement of a moving marker as still paint with a lower quality (one the identification
#: leaves out, ``identify.records.MIN_QUALITY``) is tried again as smeared paint. Not higher: a
#: shadow or an occluder lowers a still marker's quality too, and measured as smeared paint it
#: comes out wrong by 22 µm (test_looks, soft shadow)
SMEAR_QUALITY = 0.5


#: length of a station along a bar, over which the profile fit's levels are its own [px]:
#: four levels need some tens of pixels (a station's band is 2(w + 2.5 px) wide), and
#: light that changes over a few pixels along the bar (a shadow's penumbra, a
#: highlight) is followed
STATION_PX = 4.0


def measure_plus(g, X, Y, A, centre, phi, half_length, half_width, *, width_ref=None, jacobian=None,
                 max_iter=12, local_levels=False, zero=0.0, close=False, clip=None, profile=True,
                 blur=None, smear=None, blur_limit=None, warm=None, image=None):
    """Centre of a ``+`` from its two bars alone, in the plate plane.

    Parameters
    ----------
    g : ndarray (H, W) or (N,) float
        Intensities of the pixels around the marker (a window, or a list of
        pixels), paint brighter than the plate (a dark marker's image
        inverted) [DN].
    X, Y, A : ndarray (H, W) or (N,) float
        Plate-frame coordinates [m] and plate-plane area [m^2] of the same
        pixels (views of the maps are fine: only the pixels near the '+'
        are read, :func:`_nb_select_plus`).
    centre : tuple of float
        First guess of the crossing point ``(x, y)`` [m].
    phi : float
        First guess of the arms' orientation in the plate frame [rad].
    half_length, half_width : float
        Arm half length and bar half width [m].
    width_ref : tuple of float, optional
        Mean band coverage of each bar's slices in earlier frames [-]
        (which slices are the bar alone); measured when not given.
    jacobian : ndarray (2, 2), optional
        ``d(x, y)/d(u, v)`` of the pixel-to-plate map near the marker
        [m/px] (a pixel's extent across each bar); square pixels of side
        ``√A`` when not given.
    max_iter : int
        Iterations at most [-].
    local_levels : bool
        Correct the level planes bin by bin along each bar (shadows,
        highlights: illumination that is not a plane over the marker).
        Off by default: it helps a hard shadow edge (39 -> 23 µm in the
        benchmark) but spreads a touching ring's paint into the levels.
    zero : float
        The value ``g`` takes with no light [DN] (0, or the top of the range
        for an inverted image): light scales levels about it.
    close : bool
        The first guess is within a fraction of a pixel (predicted from
        earlier frames): the margins' one-sided paint test applies from the
        first iteration.
    clip : tuple of float, optional
        ``(low, high)``: the values ``g`` takes where the sensor clipped
        (the first and last code, in ``g``'s units) [DN]; such pixels are
        left out of the profile fit (censored: a clipped pixel reads
        ``min(k·c, 1)``, not its coverage ``c``).
    profile : bool
        Refit the converged bars to their edges' profile
        (:func:`shoerig.vision.profile.fit_bar_profile`).
    blur : float, optional
        Start of the profile fit's blur [m] (the last frame's).
    smear : tuple of float, optional
        Motion blur: how far paint may be smeared beyond each bar's edges
        (horizontal, vertical bar) [m], e.g. half the plate's displacement
        over a frame interval projected on each bar's normal (an exposure
        never lasts longer than the frame interval). Each bar's band and the
        level ring widen by it; the bars' paint width is then this frame's
        own (``width_ref`` is ignored), because a smeared bar's plateau no
        longer reaches the paint level.
    blur_limit : float, optional
        Largest blur [m] (standard deviation) a bar's profile fit may find
        and stand: beyond it the bar is smeared by motion during the
        exposure, whose profile is not a blurred edge's (a plate that
        accelerates smears it unevenly, and the profile fit's line is then
        off by tens of µm where the edge integrals' is within a few); the
        edge integrals' lines then stand, and ``smeared_blur`` reports the
        blur found. None: no limit but half the bar's half width.
    warm : dict, optional
        A small marker's (arm under :data:`~shoerig.vision.small.MEASURE_ARM_PX`
        pixels) last image fit, ``image_fit`` of an earlier result: its levels
        start this one's.
    image : bool, optional
        Measure by the fit of the whole ``+`` image
        (:func:`shoerig.vision.small.fit_plus_image`) or not; None: where the
        arm is under :data:`~shoerig.vision.small.MEASURE_ARM_PX` pixels.

    Returns
    -------
    dict or None
        ``x, y`` [m], ``phi`` [rad], ``half_width`` [m], ``coverage``
        (paint of the accepted slices, per bar) [m^2], ``width`` (mean band
        coverage per bar) [-], ``slices`` (accepted, total per bar),
        ``contrast`` [DN], ``profile`` (the profile fit's lines were used),
        ``blur`` (its blur, standard deviation [m], or None),
        ``sharpest_blur`` (the sharper bar's) and ``smeared_blur`` (per bar,
        the blur beyond ``blur_limit`` found, or None), ``usable`` (each
        bar's length measured against still paint's, for ``smear``); None
        when no ``+`` can be measured there.

    Notes
    -----
    Around the current estimate, the plate level is a plane fitted robustly
    (outliers — other paint — left out) to a ring of pixels just outside
    the ``+``, and the paint level a plane fitted to the inside of the bars:
    a lighting gradient is taken out to first order and each pixel gets its
    paint coverage ``c = (I − lo)/(hi − lo)``. Each bar is cut into slices
    1 px long, away from its ends and from the crossing; a slice's centre
    across the bar is half the difference of its two edges' distances from
    the current axis, each the integral of coverage on its side within a
    band ±(w + 2.5 px) wide (exact for area-sampled pixels; the first
    moment ``Σ c·n / Σ c`` is not, by up to 0.008 px). Slices whose total paint differs by
    more than 25 % from the bar's (other paint touching or crossing it, an
    occluder, a shadow edge) are left out, a line is fitted to the others,
    and the crossing of the two bars' lines is the centre. The centre
    moment is unbiased by the band's limits because the band is symmetric
    about the bar at convergence, and by the paint level because it is a
    ratio. Iterated until the centre moves less than 0.02 px; each iteration
    shrinks the error some 50-fold, so what is left is under 0.001 px.
    Then (``profile``) each bar's line is refitted to the profile of the same
    pixels, about the same axes (:func:`shoerig.vision.profile.fit_bar_profile`;
    clipped pixels left out), and the crossing of those lines is the centre;
    where that fit fails or lands more than half a pixel off, the edge
    integrals' lines stand.
    """
    pix = math.sqrt(float(A.mean()))   # the pixel size near the marker (A varies smoothly)
    L, w = float(half_length), float(half_width)
    if image or (image is None and L < MEASURE_ARM_PX * pix):
        # arms a few pixels past the crossing: too few stations for the bars' lines
        return _measure_small(g, X, Y, centre, phi, L, w, jacobian, blur, pix, warm)
    m = 2.5 * pix                       # band margin beyond the edge: edge blur and sampling
    m_end = min(2.0 * pix, 0.25 * L)    # keep off the arm ends
    jpad = 2.0 * pix  # and off the other bar at the crossing (its edge, tilted on the grid)
    cx, cy = centre
    x0, y0 = cx, cy
    sm_h, sm_v = (0.0, 0.0) if smear is None else (float(smear[0]), float(smear[1]))
    sm = max(sm_h, sm_v)
    if smear is not None:
        width_ref = None   # (a smeared bar's paint width is this frame's own)
        profile = False    # (and its profile is no longer the still edge's)
    # only the pixels that can matter: within the level ring of the '+', with room
    # for the estimate to move by 3 px while it converges
    c, s = math.cos(phi), math.sin(phi)
    mk = m + sm + 7 * pix
    if X.ndim == 1:  # 1-D pixel lists: as a window of one row
        X, Y, A, g = X[None, :], Y[None, :], A[None, :], np.asarray(g)[None, :]
    X, Y, A, g = _nb_select_plus(X, Y, A, g, float(cx), float(cy), c, s, L, w, mk)
    DX, DY = X - x0, Y - y0
    out = None
    # the margins' one-sided paint test (_bar_line) only once the axes are within
    # 0.3 px, or from the start when the guess is a prediction (the orientation is
    # then known: a wrong one puts a bar's own edge in the margin at one end)
    margins = bool(close)
    censored = None
    if clip is not None:
        censored = (g <= clip[0] + 0.5) | (g >= clip[1] - 0.5)
        if censored.sum() < 10:
            censored = None   # nothing clipped near the marker
    refitted = False
    fitted_blur = None
    sharpest = None
    smeared_blur = [None, None]   # a bar's profile blur beyond blur_limit (horizontal, vertical) [m]
    for it in range(max_iter):
        c, s = math.cos(phi), math.sin(phi)
        dx, dy = X - cx, Y - cy
        a = c * dx + s * dy
        b = -s * dx + c * dy
        if it == 0:  # the level planes, in plate coordinates about the first guess (they hardly move)
            d = _sdf_plus_m(a, b, L, w)
            ring = np.flatnonzero((d >= m + sm) & (d <= m + sm + 4 * pix))
            ring = ring[::max(1, ring.size // 600)]   # a plane needs no more than some hundreds
            # (a quadratic surface instead, in the marker's axes: the highlight
            # 6.4 -> 5.3 µm, the shadow unchanged, a crossing ring 3.3 -> 3.9 µm)
            plo, sig, ok = _nb_robust_plane(DX, DY, g, ring, 1)
            if not ok:
                return None
            core = np.flatnonzero(d <= -min(1.5 * pix, 0.5 * w))
            core = core[::max(1, core.size // 600)]
            hi = None
            if core.size >= 12:
                ph_, _, ok = _nb_robust_plane(DX, DY, g, core, 1)
                hi = (ph_, None) if ok else None
            lo_v = plo[0] + plo[1] * DX + plo[2] * DY
            if hi is None:
                inner = d <= 0
                if inner.sum() < 3:
                    return None
                res = g[inner] - lo_v[inner]
                ph = plo.copy()
                ph[0] += float(np.percentile(res, 90))
            else:
                ph = hi[0]
            contrast = ph[0] - plo[0]
            if contrast < max(3.0 * sig, 1e-6) and hi is not None and ring.size >= 12:
                # the level ring's scatter swamps the contrast: other paint covers much of it (a ring
                # and a box hugging the arms' ends put nearly half of it on paint, set 18/5's
                # release). Its values split in two (Otsu's threshold on them); the plate is the
                # part on the far side from the marker's paint (other paint near it is of its kind)
                # and its plane replaces the ring's, where that gives the contrast its noise allows
                gring = g[ring]
                gr = np.sort(gring)
                n_r = gr.size
                cs = np.cumsum(gr)
                k = np.arange(1, n_r)
                m1, m2 = cs[:-1] / k, (cs[-1] - cs[:-1]) / (n_r - k)
                kk = int(np.argmax(k * (n_r - k) * (m2 - m1) ** 2)) + 1
                thr = 0.5 * (gr[kk - 1] + gr[kk])
                low = gring <= thr   # (g has the paint brighter than the plate: a dark marker's inverted)
                part, other = ring[low], ring[~low]
                # only where the near part is paint like the marker's (its level the core's, within
                # a quarter of the parts' difference): an occluder or a shadow over the marker puts
                # the far part off the plate instead, and those frames stay unmeasured
                paint_like = False
                if other.size and part.size:
                    m_far, m_near = float(np.median(g[part])), float(np.median(g[other]))
                    # two parts apart by six times their own scatter (a code's quantisation at least:
                    # a frame hidden behind a uniform occluder has two parts a code apart)
                    spread = max(1.4826 * float(np.median(np.abs(g[part] - m_far))),
                                 1.4826 * float(np.median(np.abs(g[other] - m_near))), 0.5)
                    paint_like = (abs(m_near - m_far) >= 6.0 * spread
                                  and abs(m_near - float(np.median(g[core]))) <= 0.25 * abs(m_near - m_far))
                if paint_like and part.size >= max(12, n_r // 10):
                    plo2, sig2, ok = _nb_robust_plane(DX, DY, g, part, 3)
                    if ok and ph[0] - plo2[0] >= 3.0 * sig2:
                        plo, sig = plo2, sig2
                        lo_v = plo[0] + plo[1] * DX + plo[2] * DY
                        contrast = ph[0] - plo[0]
            if contrast < max(3.0 * sig, 1e-6):
                return None
            dp = ph - plo
            den = np.maximum(dp[0] + dp[1] * DX + dp[2] * DY, 0.2 * contrast)
            cov_all = np.clip((g - lo_v) / den, 0.0, 1.0)
        # clipped: pixels of plate or paint alone lose half their noise, and what
        # clipping adds is the same on both sides of a bar (no bias at convergence)
        cov = cov_all
        half = w + m
        half_h, half_v = half + sm_h, half + sm_v
        # the part of each bar's length left to measure, against still paint's (the other bar's
        # smear covers the crossing's neighbourhood)
        span = L - m_end - (w + jpad)
        usable = ((max(L - m_end - (w + sm_v + jpad), 0.0) / span, max(L - m_end - (w + sm_h + jpad), 0.0) / span)
                  if span > 0 else (1.0, 1.0))
        ref_h = width_ref[0] if width_ref is not None else None
        ref_v = width_ref[1] if width_ref is not None else None
        if jacobian is None:
            ext_h = ext_v = (pix, 0.0)
        else:
            # a pixel's square footprint projected on each bar's normal
            nh = np.abs(np.array([-s, c]) @ jacobian)    # d(b)/d(u, v)
            nv = np.abs(np.array([c, s]) @ jacobian)     # d(a)/d(u, v)
            ext_h, ext_v = (float(nh[0]), float(nh[1])), (float(nv[0]), float(nv[1]))
        lv_h = lv_v = None
        if local_levels:
            lv_h = lv_v = (g, lo_v, lo_v + den, w, sig, zero)
        hb = _bar_line(a, b, cov, A, w + sm_v + jpad, L - m_end, ref_h, pix, half_h, ext_h, lv_h,
                       sig / contrast if margins else None)
        vb = _bar_line(b, a, cov, A, w + sm_h + jpad, L - m_end, ref_v, pix, half_v, ext_v, lv_v,
                       sig / contrast if margins else None)
        if hb is None or vb is None:
            return None
        b0, sh = hb[0], hb[1]
        a0, sv = vb[0], vb[1]
        if profile and margins and math.hypot(a0, b0) < 0.3 * pix:
            # near convergence (the next step under 0.3 px: the profile fit converges
            # from there, and the slices accepted no longer change): the bars refitted
            # to their edges' profile about the same axes, from the same pixels (the
            # accepted slices, tapered), clipped ones left out
            y_all = (g - lo_v) / den
            fits = []
            bars = []
            for bar, tt, nn, ext in ((hb, a, b, ext_h), (vb, b, a, ext_v)):
                bars.append((bar[6], bar, tt, nn, ext))
            # each station's own levels (light varying along and across the bar); where
            # pixels are clipped a station's contrast would rest on its edges' feet alone
            # (too few): light then multiplies one paint-to-plate ratio for the bar
            # (about the no-light level ``zero``), two levels a station
            clipped = censored is not None and any(censored[i].any() for i, *_ in bars)
            ratio0 = contrast / (plo[0] - zero) if abs(plo[0] - zero) > 1e-9 else 1.0
            for idx, bar, tt, nn, ext in bars:
                om = bar[7]
                wt = om / om.max()
                if censored is not None:
                    wt = np.where(censored[idx], 0.0, wt)
                ti = tt[idx]
                stn = np.floor((ti - ti.min()) / (STATION_PX * pix)).astype(np.int64)
                if clipped:
                    f = fit_bar_profile(ti, nn[idx], g[idx] - zero, wt, bar[0], bar[1], w, ext, pix, blur=blur,
                                        stations=stn, ratio=ratio0)
                else:
                    f = fit_bar_profile(ti, nn[idx], y_all[idx], wt, bar[0], bar[1], w, ext, pix, blur=blur,
                                        stations=stn)
                # a fit that lands off the edge integrals' line by more than half a pixel,
                # or with a blur beyond half the bar's half width (its edges' feet would
                # overlap), has found something else: not used
                if f is not None and blur_limit is not None and f["blur"] > blur_limit:
                    smeared_blur[len(fits)] = f["blur"]
                if (f is None or abs(f["n0"] - bar[0]) > 0.5 * pix or not 0.5 * w < f["half_width"] < 2 * w
                        or f["blur"] > 0.5 * w or (blur_limit is not None and f["blur"] > blur_limit)):
                    f = None
                fits.append(f)
            profile = False
            if fits[0] is not None and fits[1] is not None:
                b0, sh, a0, sv = fits[0]["n0"], fits[0]["slope"], fits[1]["n0"], fits[1]["slope"]
                refitted = True
                fitted_blur = 0.5 * (fits[0]["blur"] + fits[1]["blur"])
                sharpest = min(fits[0]["blur"], fits[1]["blur"])
        den2 = 1.0 - sv * sh
        a_star = (a0 + sv * b0) / den2
        b_star = b0 + sh * a_star
        cx += c * a_star - s * b_star
        cy += s * a_star + c * b_star
        phi += 0.5 * (math.atan(sh) - math.atan(sv))
        # the bars' half width from their slices' paint (band 2(w + m) wide)
        w_new = 0.25 * (hb[3] + vb[3]) * 2 * half
        if width_ref is None and smear is None and 0.5 * w < w_new < 2 * w:
            w = w_new
        out = {"x": cx, "y": cy, "phi": phi, "half_width": w, "coverage": (hb[2], vb[2]), "usable": usable,
               "width": (hb[3], vb[3]), "slices": ((hb[4], hb[5]), (vb[4], vb[5])), "contrast": contrast,
               "noise": sig, "iterations": it + 1, "profile": refitted, "blur": fitted_blur, "sharpest_blur": sharpest,
               "smeared_blur": tuple(smeared_blur)}
        step = math.hypot(a_star, b_star)
        if step > 0.5 * L:
            return None  # wandered off: not this marker
        # each iteration shrinks the error some 50-fold (measured: a 0.5 px step is
        # followed by one of 0.01 px): after a step under 0.02 px what is left is
        # under 0.001 px (0.2 µm at 0.22 mm/px). (Stopping at 0.05 px saves 0.2
        # iterations a frame but costs up to 0.4 µm rms on noisy or textured looks.)
        if (step < 0.02 * pix and margins and not profile) or refitted:
            out["converged"] = True
            break
        margins = margins or step < 0.3 * pix
    if out is not None and smear is not None and not out.get("converged"):
        return None   # (smeared paint: only a converged estimate is one)
    if out is not None and min(hb[8], vb[8]) < MIN_SIDE_BALANCE:
        return None   # one arm of a bar missing: a T or an L (a box's edge meeting a bar), not the '+'
    return out


#: share of a marker's own pixels (inside the fitted '+' or within half a pixel of its outline) the
#: image fit's robust weights may leave out as other paint: a ring or a box of the bars' width
#: crossing or touching the arms leaves out 10-20 % of them (the rims where it meets the bars;
#: test_looks), a fit that took a ring twice as thick for the marker's bars 36 %
MAX_OWN_MASKED = 0.3
#: and on any one arm beyond the crossing: a fit of a T or an L (a box's edge meeting a bar, seen
#: an arm off the marker in fast frames, set 24 of draw 9: 4.4 mm off) leaves out most of the arm
#: it does not have; a ring or a box crossing an arm leaves out its rims, under a third
MAX_ARM_MASKED = 0.5


def _measure_small(g, X, Y, centre, phi, L, w, jacobian, blur, pix, warm=None, smear=None):
    """A small '+' measured by the fit of its whole image (:func:`shoerig.vision.small.fit_plus_image`),
    in :func:`measure_plus`'s terms: each bar's ``coverage`` is the fitted paint signal (contrast ×
    bar area [DN·m²]: a frame that fits other paint, or lost light, compares badly with the first's),
    nothing censored. ``smear``: the plate's displacement while the shutter was open [m] (the
    model's mean over it)."""
    jac = np.array([[pix, 0.0], [0.0, pix]]) if jacobian is None else np.asarray(jacobian, float)
    f = fit_plus_image(g, X, Y, centre, phi, L, w, jacobian=jac, blur=blur, warm=warm, robust=True, smear=smear)
    # (the detector's sizes are its smoothed masks': bars of 1-2 px read 1-2 px wider, arms a
    # pixel or two longer; once measured, the marker keeps its size)
    if (f is None or abs(f["half_length"] / L - 1) > (0.25 if warm is not None else 0.4)
            or (warm is not None and abs(f["half_width"] / w - 1) > 0.5)
            or f["half_width"] > 0.45 * f["half_length"] or f["rms"] > 0.15 * f["contrast"]
            or f["own_masked"] > MAX_OWN_MASKED or f["arm_masked"] > MAX_ARM_MASKED):
        return None   # not this marker: another size, a residual of another shape, or its own paint left out
    paint = f["contrast"] * 4.0 * f["half_length"] * f["half_width"]
    return {"x": f["x"], "y": f["y"], "phi": f["phi"], "half_width": f["half_width"], "coverage": (paint, paint),
            "usable": (1.0, 1.0), "width": (1.0, 1.0), "slices": ((1, 1), (1, 1)), "contrast": f["contrast"],
            "noise": f["rms"], "iterations": f["evaluations"], "profile": False, "blur": f["blur"],
            "sharpest_blur": None, "smeared_blur": (None, None), "converged": True, "image_fit": f}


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
        ``"auto"`` (decided from the image when the marker is first found),
        ``"bright"`` (a light target on a darker ground) or ``"dark"``.
    half_length, half_width : float, optional
        The marker's arm half length and bar half width if known [m]
        (``[camera] marker``'s ``arm_mm``, ``stroke_mm``/2); candidates more
        than 35 % off the arm are ignored.
    region : tuple of int, optional
        ``(x, y, w, h)`` [px] where a lost marker is searched again (the
        plate's path); the whole image by default.
    """

    def __init__(self, plate_x, plate_y, plate_area, roi=None, shape: str = "plus", polarity: str = "auto",
                 half_length=None, half_width=None, region=None, start=None, max_tilt=MAX_TILT, accept=None):
        if shape not in ("plus", "any") or polarity not in ("bright", "dark", "auto"):
            raise ValueError("shape must be 'plus' or 'any', polarity 'auto', 'bright' or 'dark'")
        self.shape = shape
        self.polarity = polarity
        self.invert = polarity == "dark"
        self.known_L = half_length
        self.known_w = half_width
        self.region = region   # (x, y, w, h) [px] a lost marker is searched again in (None: the whole image)
        self.start = start     # the marker as already chosen in the first frame (a MarkerCandidate), or None
        self.max_tilt = max_tilt   # largest tilt of the arms from the image axes a search accepts [rad]
        self.accept = accept   # accept(candidate) -> bool: what the first search may take (None: any '+')
        self.tried_other = False   # the other way of measuring tried once, where the first found nothing
        self.Lm = None        # arm half length [m]
        self.wm = None        # bar half width [m]
        self.width_ref = None
        self.plate_pos = None  # last centre in the plate frame [m]
        self.plate_vel = (0.0, 0.0)  # its change over the last frame [m]
        # the change of that change, and how well each predictor (constant
        # velocity, constant acceleration) did lately [m^2]: the better one
        # predicts (smooth motion: acceleration; jitter: velocity)
        self.plate_acc = None
        self.pred_err = [0.0, math.inf]
        self.blur = None   # the camera's blur from the last profile fit [m]
        self.warm = None   # a small marker's last image fit (its levels start the next frame's)
        self.image = None  # measured by the whole '+' image (a small marker), decided once
        self.patch = None  # the marker's neighbourhood in the last frame measured (float32) and its centre [px]
        self.last_motion = None  # its displacement over a frame interval, last measured [px]
        self.shutter = None      # the exposure's fraction of the frame interval that measured smeared paint
        self.blur_floor = None   # the sharpest bar's blur seen (the camera's own, without motion) [m]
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
            self.phi = self._plate_angle(c)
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
        if self.shape == "plus":
            return self._update_plus(gray)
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


    # ------------------------------------------------------ the painted '+'
    def _pixel_scale(self, u, v):
        """Plate-plane size of a pixel at (u, v) [m]."""
        j = int(np.clip(round(u), 0, self.W - 1))
        i = int(np.clip(round(v), 0, self.H - 1))
        return math.sqrt(float(self.A[i, j]))

    def _expected_px(self, u, v):
        if self.known_L is None:
            return None
        return self.known_L / self._pixel_scale(u, v)

    def _acquire_plus(self, g8, roi=None, expected=None):
        """Detect the marker (whole image, ROI or a window); the candidate or None."""
        pol = self.polarity if self.cand is None else self.cand.polarity
        exp = expected
        if exp is None and self.cand is not None:
            exp = self.cand.half_length
        if self.cand is None and self.start is not None:
            c, self.start = self.start, None   # (chosen in this first frame already: not searched again)
            return c
        accept = self.accept if self.cand is None else None
        if self.cand is not None and self.max_tilt > MAX_TILT:
            # re-acquired at tilts past the single-frame limit: only at the angle it was lost at
            # (a '×' at 45° is not a marker lost at 40°)
            img = self._image_angle()

            def accept(c):
                return abs(_wrap_quarter(c.angle - img)) <= PATH_TILT_TOL
        c = find_marker(g8, roi, expected_half_length=exp, polarity=pol, max_tilt=self.max_tilt, accept=accept)
        if c is None and roi is not None and self.cand is not None:
            c = find_marker(g8, self.region, expected_half_length=exp, polarity=pol, max_tilt=self.max_tilt,
                            accept=accept)
        return c

    def _measure_at(self, gf, u, v, centre_m=None, motion=None, smeared=False):
        """Measure the '+' around pixel (u, v) (or plate point ``centre_m``); Measurement or None.

        ``motion``: the marker's displacement over a frame interval [px] (du, dv), or None.
        A bar whose profile fit shows it smeared (``blur_limit``) is measured again over a band
        widened by that smear. Where the displacement is over two pixels, a measurement under
        ``SMEAR_QUALITY`` is not kept from a prediction (None: the caller finds the place again),
        and from a place a detection or the patch found it is measured again as paint smeared by
        the motion; with ``smeared`` only so (no still measurement at (u, v)). Smeared results
        must stay within a quarter arm of where they start (:meth:`_near`).
        """
        pix = self._pixel_scale(u, v)
        sm_px = 0.0 if motion is None else 0.5 * math.hypot(motion[0], motion[1])
        R = self.Lm / pix + self.wm / pix + 10
        u0, v0 = int(max(0, math.floor(u - R))), int(max(0, math.floor(v - R)))
        u1, v1 = int(min(self.W, math.ceil(u + R) + 1)), int(min(self.H, math.ceil(v + R) + 1))
        if u1 - u0 < 8 or v1 - v0 < 8:
            return None
        # 2-D views of the window: measure_plus keeps only the pixels near the '+'
        # (copying the whole window first costs more than the measurement)
        X = self.X[v0:v1, u0:u1]
        Y = self.Y[v0:v1, u0:u1]
        A = self.A[v0:v1, u0:u1]
        g = gf[v0:v1, u0:u1].astype(np.float32)  # only the window: a frame's worth costs more
        if self.invert:
            g = self._top - g
        guess_given = centre_m is not None
        if centre_m is None:
            j = min(max(int(round(u)), 0), self.W - 1)
            i = min(max(int(round(v)), 0), self.H - 1)
            centre_m = (float(self.X[i, j]), float(self.Y[i, j]))
        i, j = min(max(int(round(v)), 1), self.H - 2), min(max(int(round(u)), 1), self.W - 2)
        jac = np.array(self._jacobian(i, j)).reshape(2, 2)
        r = None
        if self.image is None:
            # how this marker is measured, decided once: the whole '+' image where its arm is under
            # MEASURE_ARM_PX pixels, or under THIN_ARM_PX with bars under 2 THIN_BAR_PX (its width
            # measured by that fit: the detector's masks read thin bars a pixel or two wider); the
            # bars' profiles otherwise
            Lp = self.Lm / pix
            self.image = Lp < MEASURE_ARM_PX
            if not self.image and Lp < THIN_ARM_PX:
                t = measure_plus(g, X, Y, A, centre_m, self.phi, self.Lm, self.wm, jacobian=jac, blur=self.blur,
                                 image=True)
                self.image = t is not None and t["half_width"] < THIN_BAR_PX * pix
        if not smeared:
            r = measure_plus(g, X, Y, A, centre_m, self.phi, self.Lm, self.wm, width_ref=self.width_ref,
                             image=self.image, jacobian=jac, zero=self._zero, close=guess_given, clip=(0.0, self._top),
                             blur=self.blur, warm=self.warm,
                             blur_limit=None if self.blur_floor is None else self.blur_floor + SMEAR_BLUR_PX * pix)
            if r is None and self.width_ref is None and self.image and not self.tried_other:
                # nothing measured yet, and the whole-image fit the arm's length chose (a detector's
                # estimate, a pixel or two off) measures nothing: the bars' profiles, once, kept if
                # they do (an arm of 12.6 px inside a ring and a box: the image fit models no other
                # paint)
                self.tried_other = True
                r = measure_plus(g, X, Y, A, centre_m, self.phi, self.Lm, self.wm, image=False,
                                 jacobian=jac, zero=self._zero, close=guess_given, clip=(0.0, self._top),
                                 blur=self.blur)
                if r is not None:
                    self.image = False
        q = None if r is None else self._plus_quality(r)
        if r is not None and guess_given and sm_px > 1.0 and (q is None or q < SMEAR_QUALITY):
            # a moving marker measured poorly where the prediction put it: the prediction may be an
            # arm off (a plate that accelerates), and the bars found there another paint's; the
            # caller finds the place again (the patch, a detection) before anything is kept
            return None
        if r is not None and self.blur_floor is not None and any(b is not None for b in r["smeared_blur"]):
            # a bar smeared by motion, by how much its profile says: a box smear of length l
            # adds l²/12 to the camera's blur variance; measured again with its band widened
            # by (a quarter more than) half of it. Over a frame's motion, l is the exposure's
            # fraction of the frame interval: kept to start the smeared search of a lost marker
            ls = [0.0 if b is None else math.sqrt(12.0 * max(b * b - self.blur_floor ** 2, 0.0))
                  for b in r["smeared_blur"]]
            if motion is not None:
                across = self._across(jac, motion)
                k = int(across[1] > across[0])
                if across[k] > 2 * pix and ls[k] > 0:
                    self.shutter = min(1.0, ls[k] / across[k])
            smear = (0.625 * ls[0] + 0.5 * pix, 0.625 * ls[1] + 0.5 * pix)
            # (by the bars' profiles: only they say a bar's blur; a marker the whole-image fit
            # measures reaches the smeared-paint search below)
            r2 = measure_plus(g, X, Y, A, (r["x"], r["y"]), self.phi, self.Lm, self.wm, jacobian=jac,
                              zero=self._zero, close=True, clip=(0.0, self._top), smear=smear, image=False)
            r2 = self._near(r2, (r["x"], r["y"]))
            q2 = None if r2 is None else self._plus_quality(r2)
            if q2 is not None and (q2 >= SMEAR_QUALITY or q is None or q2 >= q):   # (never a usable frame lost)
                r, q = r2, q2
        if sm_px > 1.0 and self.ref_bars is not None and (smeared or (q is not None and q < SMEAR_QUALITY)):
            # smeared paint: the plate moves by ``motion`` over a frame interval and by the
            # exposure's fraction of it while the shutter is open, which the footage does not
            # say: fractions from a short shutter to an open one are tried, the one that last
            # worked first; the smear reaches half the blur beyond each bar's edges
            start, close = (centre_m, guess_given) if r is None else ((r["x"], r["y"]), True)
            across = self._across(jac, motion)
            # (the fraction measured or last used first, then the ladder)
            if self.image:
                # a marker the whole-image fit measures: that fit with the smear modelled (the
                # model's mean over the plate's displacement while the shutter is open; the bars'
                # profiles see a pixel or two of a thin bar's paint, smeared). The smear's length
                # is the one of the ladder whose fit leaves the least residual, found by stepping
                # along the ladder from the fraction that last worked (the first acceptable, from
                # short to long, took smears too short for the image: 8-16 µm rms where this is
                # 2.2-2.9, test_looks' fast thin bars)
                mv = jac @ np.asarray(motion, float)
                tried = {}

                def fit(i):
                    if i not in tried:
                        f2 = _measure_small(g, X, Y, start, self.phi, self.Lm, self.wm, jac, self.blur, pix,
                                            warm=self.warm, smear=IMAGE_SHUTTER_FRACTIONS[i] * mv)
                        tried[i] = self._near(f2, start)
                    return tried[i]

                def cost(i):
                    f2 = fit(i) if 0 <= i < len(IMAGE_SHUTTER_FRACTIONS) else None
                    return math.inf if f2 is None else f2["image_fit"]["rms"]

                n_f = len(IMAGE_SHUTTER_FRACTIONS)
                i = (min(range(n_f), key=lambda k: abs(math.log(IMAGE_SHUTTER_FRACTIONS[k] / self.shutter)))
                     if self.shutter is not None else n_f // 2)
                for _ in range(n_f):
                    best = min((i - 1, i, i + 1), key=cost)
                    if best == i:
                        break
                    i = best
                if not math.isfinite(cost(i)):
                    # nothing from there: the whole ladder
                    i = min(range(n_f), key=cost)
                r2 = fit(i) if math.isfinite(cost(i)) else None
                q2 = None if r2 is None else self._plus_quality(r2)
                if q2 is not None and (q is None or q2 > q):
                    r, q = r2, q2
                    self.shutter = IMAGE_SHUTTER_FRACTIONS[i]
            else:
                for frac in dict.fromkeys(((self.shutter,) if self.shutter is not None else ()) + SHUTTER_FRACTIONS):
                    smear = (0.5 * frac * across[0] + 0.5 * pix, 0.5 * frac * across[1] + 0.5 * pix)
                    r2 = measure_plus(g, X, Y, A, start, self.phi, self.Lm, self.wm, jacobian=jac, zero=self._zero,
                                      close=close, clip=(0.0, self._top), smear=smear, image=False,
                                      warm=self.warm, blur=self.blur)
                    r2 = self._near(r2, start)
                    q2 = None if r2 is None else self._plus_quality(r2)
                    if q2 is not None and (q is None or q2 > q):
                        r, q = r2, q2
                        self.shutter = frac
                        break
        if r is None:
            return None
        # the crossing's pixel position (for the next frame's window): the local
        # Jacobian of the maps, twice (the first step lands within a pixel)
        cu, cv_ = float(j), float(i)
        for _ in range(2):
            ii, jj = min(max(int(round(cv_)), 1), self.H - 2), min(max(int(round(cu)), 1), self.W - 2)
            a, b, c, d = self._jacobian(ii, jj)
            ex, ey = r["x"] - float(self.X[ii, jj]), r["y"] - float(self.Y[ii, jj])
            det = a * d - b * c
            if det == 0.0:
                return None
            cu, cv_ = jj + (d * ex - b * ey) / det, ii + (a * ey - c * ex) / det
        if not (0 <= cu < self.W and 0 <= cv_ < self.H):
            return None
        return r, cu, cv_

    def _across(self, jac, motion):
        """A displacement ``motion`` [px] in the plate plane, across the horizontal and the vertical
        bar (its components along their normals, absolute) [m]; ``jac`` the local d(x, y)/d(u, v)."""
        dx, dy = jac @ np.asarray(motion, float)
        c, s = math.cos(self.phi), math.sin(self.phi)
        return abs(-s * dx + c * dy), abs(c * dx + s * dy)

    def _near(self, r, start):
        """A smeared-paint measurement, or None where it settled more than a quarter arm from where it
        started (a still measurement or a detection, within a pixel or two): widened bands can slide
        along a bar onto other paint (a ring past the arm tips: a whole arm off, set 5 of draw 0)."""
        if r is None or math.hypot(r["x"] - start[0], r["y"] - start[1]) > 0.25 * self.Lm:
            return None
        return r

    def _plus_quality(self, r):
        """A measurement's quality (module docstring) against the reference paint, or None when
        too little of the marker was measured; 1.0 while there is no reference yet."""
        if self.ref_bars is None:
            return 1.0
        # (against the paint a smeared marker leaves to measure: measure_plus ``usable``)
        uh, uv = r["usable"]
        ratio = sum(r["coverage"]) / (self.ref_bars[0] * uh + self.ref_bars[1] * uv)
        rb = min(r["coverage"][0] / (self.ref_bars[0] * max(uh, 1e-9)),
                 r["coverage"][1] / (self.ref_bars[1] * max(uv, 1e-9)))
        if ratio < 0.3 or rb < 0.2:
            return None
        q = min(ratio, 1.0 / ratio) ** 2
        if rb < 0.5:
            q *= 0.5
        return q

    def _plate_angle(self, c):
        """A candidate's arm orientation in the plate frame [rad]: its image direction
        (cos, sin of ``c.angle``, v down) through the maps' local Jacobian (a calibrated plate
        frame has y up, so the angle flips sign; image-pixel maps keep it)."""
        i = min(max(int(round(c.v)), 1), self.H - 2)
        j = min(max(int(round(c.u)), 1), self.W - 2)
        a, b, cc, d = self._jacobian(i, j)
        du, dv = math.cos(c.angle), math.sin(c.angle)
        return math.atan2(cc * du + d * dv, a * du + b * dv)

    def _image_angle(self):
        """The arms' orientation in the image [rad] (the candidates' convention) at the last place:
        the plate-frame ``phi`` through the inverse of the maps' local Jacobian."""
        u, v = (self.pos if self.pos is not None else (0.5 * self.W, 0.5 * self.H))
        i = min(max(int(round(v)), 1), self.H - 2)
        j = min(max(int(round(u)), 1), self.W - 2)
        a, b, cc, d = self._jacobian(i, j)
        dx, dy = math.cos(self.phi), math.sin(self.phi)
        det = a * d - b * cc
        return math.atan2(-cc * dx + a * dy, d * dx - b * dy) if det != 0.0 else -self.phi

    def _jacobian(self, i, j):
        """``d(x, y)/d(u, v)`` of the maps at pixel (row i, column j) by central differences, row-major [m/px]."""
        X, Y = self.X, self.Y
        return (0.5 * float(X[i, j + 1] - X[i, j - 1]), 0.5 * float(X[i + 1, j] - X[i - 1, j]),
                0.5 * float(Y[i, j + 1] - Y[i, j - 1]), 0.5 * float(Y[i + 1, j] - Y[i - 1, j]))

    def _keep_patch(self, gf, u, v):
        """Keep the marker's neighbourhood (arm + stroke + 4 px around (u, v)) for :meth:`_follow_patch`."""
        R = int(math.ceil(self.cand.half_length + self.cand.half_width + 4))
        iu, iv = int(round(u)), int(round(v))
        if iu - R < 0 or iv - R < 0 or iu + R + 1 > self.W or iv + R + 1 > self.H:
            self.patch = None
            return
        self.patch = (gf[iv - R:iv + R + 1, iu - R:iu + R + 1].astype(np.float32), iu, iv)

    def _follow_patch(self, gf, pred):
        """Where the kept neighbourhood matches best within ±(2 arms + 2 motions) of ``pred``; (u, v) or None."""
        tpl, iu, iv = self.patch
        R = tpl.shape[0] // 2
        S = int(math.ceil(2 * self.cand.half_length + 2 * float(np.abs(self.vel).max()) + 4))
        pu, pv = int(round(pred[0])), int(round(pred[1]))
        u0, v0 = max(0, pu - R - S), max(0, pv - R - S)
        u1, v1 = min(self.W, pu + R + S + 1), min(self.H, pv + R + S + 1)
        if u1 - u0 <= tpl.shape[1] or v1 - v0 <= tpl.shape[0]:
            return None
        sc = cv2.matchTemplate(gf[v0:v1, u0:u1].astype(np.float32), tpl, cv2.TM_CCOEFF_NORMED)
        _, best, _, (bu, bv) = cv2.minMaxLoc(sc)
        if best < 0.5:
            return None
        return u0 + bu + R, v0 + bv + R

    def _update_plus(self, gray):
        if gray.ndim == 3:
            gray = cv2.cvtColor(gray, cv2.COLOR_BGR2GRAY)
        if gray.dtype == np.uint16:
            bits = max(8, int(gray.max()).bit_length())
            top = float(2**bits - 1)
            gf = gray
            g8 = None  # made when a detection needs it
        else:
            top = 255.0
            gf = gray
            g8 = gray
        got = None

        def eight():
            if g8 is None:
                return np.clip(np.rint(gray.astype(np.float32) * (255.0 / top)), 0, 255).astype(np.uint8)
            return g8

        if self.cand is None or self.pos is None:
            c = self._acquire_plus(eight(), self.roi, self._expected_px(0.5 * self.W, 0.5 * self.H))
            if c is None:
                self.misses += 1
                return None
            first = self.cand is None
            if first:
                self.cand = c
                self.invert = c.polarity == "dark"
                self.phi = self._plate_angle(c)
                pix = self._pixel_scale(c.u, c.v)
                self.Lm = self.known_L if self.known_L is not None else c.half_length * pix
                self.wm = self.known_w if self.known_w is not None else c.half_width * pix
                self.width_ref = None
                self.ref_weight = None
            self.pos = np.array([c.u, c.v])
            self.vel = np.zeros(2)
            self.plate_pos = None
        self._zero = 0.0
        self._top = top
        if self.invert:
            self._zero = top
        pred = self.pos + self.vel
        guess = None
        if self.misses == 0 and self.plate_pos is not None:  # predicted in the plate plane: sub-pixel
            guess = (self.plate_pos[0] + self.plate_vel[0], self.plate_pos[1] + self.plate_vel[1])
            if self.plate_acc is not None and self.pred_err[1] < self.pred_err[0]:
                guess = (guess[0] + self.plate_acc[0], guess[1] + self.plate_acc[1])
        got = self._measure_at(gf, pred[0], pred[1], guess, motion=self.last_motion)

        def motion_to(at):
            # the displacement over a frame interval on the way to ``at`` [px], or the last
            # measured one if larger (a plate that rebounds can land near where it was lost)
            mv = (np.asarray(at, float) - self.pos) / (self.misses + 1)
            if self.last_motion is not None and math.hypot(*self.last_motion) > math.hypot(*mv):
                return self.last_motion
            return mv

        at = None
        if got is None and self.patch is not None:
            # not where predicted (a jump, the first frames with no velocity yet):
            # where the last frame's neighbourhood of the marker went, by normalized
            # cross-correlation (other paint on the plate moves with it and helps)
            at = self._follow_patch(gf, pred)
            if at is not None:
                got = self._measure_at(gf, at[0], at[1], motion=motion_to(at))
        if got is None:
            # not where predicted: look again in a window, then everywhere
            L = self.cand.half_length
            r = 3.0 * L + 2 * float(np.abs(self.vel).max()) + 20
            roi = (int(pred[0] - r), int(pred[1] - r), int(2 * r), int(2 * r))
            try:
                c = self._acquire_plus(eight(), roi)
            except AmbiguousMarkerError:
                c = None
            if c is not None:
                got = self._measure_at(gf, c.u, c.v, motion=motion_to((c.u, c.v)))
            at = (c.u, c.v) if c is not None else at
            if got is None and at is not None:
                # found but not measurable as still paint: as paint smeared by the motion
                got = self._measure_at(gf, at[0], at[1], motion=motion_to(at), smeared=True)
        if got is None:
            self.misses += 1
            if self.misses > 2:
                self.vel = np.zeros(2)
            return None
        r, cu, cv_ = got
        if r["blur"] is not None:
            self.blur = r["blur"]
        if r.get("sharpest_blur") is not None:   # the camera's own blur: its sharpest bar seen
            self.blur_floor = (r["sharpest_blur"] if self.blur_floor is None
                               else min(self.blur_floor, r["sharpest_blur"]))
        if self.width_ref is None:
            self.width_ref = r["width"]
            self.wm = r["half_width"]
            if r.get("image_fit") is not None and self.known_L is None:
                self.Lm = r["image_fit"]["half_length"]   # (the image fit measures the arm too)
            if self.ref_weight is None and r.get("image_fit") is None:
                # the first frame measured again as every later one is (with the bars' paint width
                # just found: which slices are the bar alone), so that the quality's reference
                # coverage is theirs (measured without it, a ring and a box about the arms gave a
                # coverage 30 % off the next frames', and every frame after the first a quality
                # under 0.5: set 0 of draw 7)
                self.phi = r["phi"]
                again = self._measure_at(gf, cu, cv_, (r["x"], r["y"]))
                if again is not None and self._near(again[0], (r["x"], r["y"])) is not None:
                    r, cu, cv_ = again
        self._keep_patch(gf, cu, cv_)
        self.phi = r["phi"]
        self.warm = r.get("image_fit")
        cov = sum(r["coverage"])
        if self.ref_weight is None:
            self.ref_weight, self.ref_bars = cov, r["coverage"]
        q = self._plus_quality(r)
        if q is None:
            self.misses += 1
            return None
        new = np.array([cu, cv_])
        self.last_motion = (new - self.pos) / (self.misses + 1)
        self.vel = new - self.pos if self.misses == 0 else np.zeros(2)
        self.pos = new
        if self.misses == 0 and self.plate_pos is not None:
            vel = (r["x"] - self.plate_pos[0], r["y"] - self.plate_pos[1])
            acc = (vel[0] - self.plate_vel[0], vel[1] - self.plate_vel[1])
            if self.plate_acc is not None:  # each predictor's error on this frame, smoothed
                ev = acc[0] ** 2 + acc[1] ** 2
                ea = (acc[0] - self.plate_acc[0]) ** 2 + (acc[1] - self.plate_acc[1]) ** 2
                self.pred_err = [0.7 * self.pred_err[0] + 0.3 * ev,
                                 0.7 * min(self.pred_err[1], 1.0) + 0.3 * ea]
            self.plate_acc = acc if self.plate_vel != (0.0, 0.0) else None
            self.plate_vel = vel
        else:
            self.plate_vel = (0.0, 0.0)
            self.plate_acc = None
            self.pred_err = [0.0, math.inf]
        self.plate_pos = (r["x"], r["y"])
        self.misses = 0
        return Measurement(float(r["x"]), float(r["y"]), cu, cv_, float(np.clip(q, 0.0, 1.0)))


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
    camera: object = None   # CameraMotion (shoerig.vision.steady), where it was measured

    def to_pandas(self):
        """Track CSV columns (CONTRACT §3): frame, time_s, x_mm, y_mm, quality (+ u_px, v_px, and
        camera_du_px, camera_dv_px where the camera's motion was measured and taken out)."""
        import pandas as pd

        df = pd.DataFrame({"frame": self.frame, "time_s": self.time, "x_mm": self.x * 1e3,
                           "y_mm": self.y * 1e3, "quality": self.quality, "u_px": self.u, "v_px": self.v})
        if self.camera is not None and self.camera.applied:
            df["camera_du_px"], df["camera_dv_px"] = self.camera.du, self.camera.dv
        return df


def track_frames(frames, plate_maps, *, times=None, roi=None, first_search=10, progress=None,
                 shape: str = "plus", polarity: str = "auto", half_length=None,
                 half_width=None, region=None, start=None, max_tilt=MAX_TILT, accept=None,
                 steady: bool = False, scenery=None) -> TrackResult:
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
        Frames in which the marker must first be found [-]; the frames before
        the first one it is measured in (a ``+``, within these) are then
        tracked back from there.
    progress : callable, optional
        Called with no argument after each frame.
    shape, polarity : str
        Target kind (see :class:`MarkerTracker`).
    half_length, half_width : float, optional
        The marker's arm half length and bar half width if known [m].
    region : tuple of int, optional
        ``(x, y, w, h)`` [px] where a lost marker is searched again (default: the whole image).
    start : MarkerCandidate, optional
        The marker as already found in the first frame (it is measured
        there, not searched for again).
    max_tilt : float
        Largest tilt of the arms from the image axes a search accepts [rad].
    accept : callable, optional
        ``accept(candidate) -> bool``: what the first search may take (e.g. a
        candidate on the campaign's plate path, :class:`~shoerig.vision.detect.PlatePath`).
    steady : bool
        Measure the camera's own motion on the scenery and take it out of
        the track where it is there (:mod:`shoerig.vision.steady`).
    scenery : set of int, optional
        The tiles that may be scenery (:func:`~shoerig.vision.steady.scenery_tiles`,
        from a campaign's records); default every tile, which only a view
        with fixed scenery in it allows.

    Returns
    -------
    TrackResult

    Raises
    ------
    LookupError
        If the marker is not found in the first ``first_search`` frames, or
        (:class:`AmbiguousMarkerError`, naming the frame) when the selection
        rule cannot decide between candidates.
    """
    if shape == "any" and polarity == "auto":
        polarity = "bright"
    kw = dict(shape=shape, polarity=polarity, half_length=half_length, half_width=half_width, region=region,
              max_tilt=max_tilt)
    tr = MarkerTracker(*plate_maps, roi=roi, start=start, accept=accept, **kw)
    rows = []
    early = []   # the frames before the marker is first measured (at most first_search)
    measured = False
    tiles, shifts = None, []
    # (a campaign whose scenery is too little to measure on: nothing to do)
    steady = steady and (scenery is None or len(scenery) >= MIN_TILES)
    for i, g in enumerate(frames):
        if steady and tiles is None and getattr(scenery, "shape", None) not in (None, np.shape(g)):
            steady = False   # (the campaign's scenery is another frame size's)
        if steady:
            if tiles is None:
                tiles = SceneryShift(g, only=scenery)
            shifts.append(tiles.update(g))
        if tr.cand is None and i >= first_search:
            what = "'+' marker" if shape == "plus" else f"{polarity} target"
            raise LookupError(f"no {what} found in frames 0-{first_search - 1}")
        searching = not measured and shape == "plus" and len(early) < first_search
        if searching:
            early.append(g)
        try:
            m = tr.update(g)
        except AmbiguousMarkerError as e:
            err = AmbiguousMarkerError(e.candidates)
            err.args = (f"frame {i}: {e}",)
            raise err from None
        if m is None:
            rows.append((i, np.nan, np.nan, 0.0, np.nan, np.nan))
        else:
            rows.append((i, m.x, m.y, m.quality, m.u, m.v))
        if searching and m is not None:
            measured = True
            if i > 0 and tr.cand is not None:
                # first measured after frame 0 (the marker there behind other paint, or a noise draw
                # the detector missed): the frames before are tracked back from where it was found
                # (a '+' only: another target's search ignores a start)
                back = MarkerTracker(*plate_maps, start=replace(tr.cand, u=m.u, v=m.v), **kw)
                for j in range(i, -1, -1):
                    mb = back.update(early[j])
                    if j < i and mb is not None:
                        rows[j] = (j, mb.x, mb.y, mb.quality, mb.u, mb.v)
            early = []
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
    x, y = a[:, 1], a[:, 2]
    cam = None
    if steady and shifts:
        cam = camera_motion(np.array(shifts), tiles.ids, scenery)
        if cam.applied:
            x, y = _without_camera(x, y, a[:, 4], a[:, 5], cam.du, cam.dv, plate_maps)
    return TrackResult(a[:, 0].astype(int), t, x, y, a[:, 3], a[:, 4], a[:, 5], cam)


def _without_camera(x, y, u, v, du, dv, plate_maps):
    """Plate positions [m] with the camera's image shift ``du, dv`` [px] taken out: the marker's
    image position less the shift, through the plate maps' local derivatives at it."""
    X, Y = plate_maps[0], plate_maps[1]
    h, w = X.shape
    x, y = x.copy(), y.copy()
    for k in np.flatnonzero(np.isfinite(x) & np.isfinite(u)):
        i = min(max(int(round(v[k])), 1), h - 2)
        j = min(max(int(round(u[k])), 1), w - 2)
        xu, xv = 0.5 * (X[i, j + 1] - X[i, j - 1]), 0.5 * (X[i + 1, j] - X[i - 1, j])
        yu, yv = 0.5 * (Y[i, j + 1] - Y[i, j - 1]), 0.5 * (Y[i + 1, j] - Y[i - 1, j])
        x[k] -= xu * du[k] + xv * dv[k]
        y[k] -= yu * du[k] + yv * dv[k]
    return x, y

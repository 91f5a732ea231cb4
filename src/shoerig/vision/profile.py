"""A bar's centre line from its edges' profile, compiled (Numba).

The pixels across one straight bar of the painted ``+`` are modelled as

    y = b + k·(E(d + w) − E(d − w)),   d = n − (n0 + slope·t),

``t`` along the bar and ``n`` across it, ``w`` the bar's half width and
``E(x)`` the fraction of a pixel centred at ``x`` that lies beyond a straight
edge: the pixel's square footprint projected on the edge's normal (a
trapezoid, exact for area-sampled pixels) blurred by a Gaussian point-spread
function of standard deviation ``σ``, fitted (the camera's blur is measured,
not assumed). ``b`` and ``k`` take up what the level planes left (an offset and
a contrast). The six parameters are fitted by Levenberg–Marquardt with
analytic derivatives. Pixels the caller leaves out (other paint, clipped
pixels) carry weight 0.

Units: the caller's lengths [m] are converted to pixels inside (the fit's
scale), and converted back on return.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["fit_bar_profile"]

#: Gauss–Hermite nodes and weights of the standard normal: the blur's expectation
_GH_Z, _GH_W = np.polynomial.hermite_e.hermegauss(15)
_GH_W = _GH_W / _GH_W.sum()


@njit(cache=True)
def _cdf_pdf(x, a, b):
    """Fraction of a pixel centred at ``x`` beyond an edge at 0, and its derivative.

    The pixel's footprint projected on the edge's normal: the sum of two
    uniforms of widths ``a ≥ b`` [px] (a trapezoid).
    """
    if b < 1e-6 * a:
        u = 0.5 + x / a
        if u <= 0.0:
            return 0.0, 0.0
        if u >= 1.0:
            return 1.0, 0.0
        return u, 1.0 / a
    h1 = 0.5 * (a + b)
    h2 = 0.5 * (a - b)
    p1 = max(x + h1, 0.0)
    p2 = max(x + h2, 0.0)
    p3 = max(x - h2, 0.0)
    p4 = max(x - h1, 0.0)
    cdf = (p1 * p1 - p2 * p2 - p3 * p3 + p4 * p4) / (2.0 * a * b)
    pdf = (p1 - p2 - p3 + p4) / (a * b)
    return cdf, pdf


@njit(cache=True)
def _edge(x, sig, a, b, gz, gw):
    """Blurred edge fraction E(x), dE/dx and dE/dσ [px]."""
    reach = 0.5 * (a + b) + 6.0 * sig    # beyond it the blurred edge is flat (to 1e-9)
    if x >= reach:
        return 1.0, 0.0, 0.0
    if x <= -reach:
        return 0.0, 0.0, 0.0
    if sig <= 1e-4:
        c, p = _cdf_pdf(x, a, b)
        return c, p, 0.0
    e = 0.0
    de = 0.0
    ds = 0.0
    for j in range(gz.size):
        c, p = _cdf_pdf(x + sig * gz[j], a, b)
        e += gw[j] * c
        de += gw[j] * p
        ds += gw[j] * gz[j] * p
    return e, de, ds


@njit(cache=True)
def _normal_equations(t, n, y, wt, p, a, b, gz, gw, M, r):
    """Fill J'WJ (M) and J'W(y − f) (r); return the weighted sum of squares."""
    n0, sl, w, sig, off, k = p[0], p[1], p[2], p[3], p[4], p[5]
    for i in range(6):
        r[i] = 0.0
        for j in range(6):
            M[i, j] = 0.0
    ss = 0.0
    J = np.empty(6)
    for i in range(t.size):
        if wt[i] <= 0.0:
            continue
        d = n[i] - (n0 + sl * t[i])
        e1, d1, s1 = _edge(d + w, sig, a, b, gz, gw)
        e2, d2, s2 = _edge(d - w, sig, a, b, gz, gw)
        c = e1 - e2
        res = y[i] - (off + k * c)
        J[0] = -k * (d1 - d2)
        J[1] = J[0] * t[i]
        J[2] = k * (d1 + d2)
        J[3] = k * (s1 - s2)
        J[4] = 1.0
        J[5] = c
        wi = wt[i]
        ss += wi * res * res
        for u in range(6):
            r[u] += wi * J[u] * res
            for v in range(u, 6):
                M[u, v] += wi * J[u] * J[v]
    for u in range(6):
        for v in range(u):
            M[u, v] = M[v, u]
    return ss


@njit(cache=True)
def _cost(t, n, y, wt, p, a, b, gz, gw):
    n0, sl, w, sig, off, k = p[0], p[1], p[2], p[3], p[4], p[5]
    ss = 0.0
    for i in range(t.size):
        if wt[i] <= 0.0:
            continue
        d = n[i] - (n0 + sl * t[i])
        e1, _, _ = _edge(d + w, sig, a, b, gz, gw)
        e2, _, _ = _edge(d - w, sig, a, b, gz, gw)
        res = y[i] - (off + k * (e1 - e2))
        ss += wt[i] * res * res
    return ss


@njit(cache=True)
def _lm(t, n, y, wt, p, a, b, gz, gw, max_iter):
    """Levenberg–Marquardt on the six parameters ``p`` (in place); iterations used, or -1."""
    M = np.empty((6, 6))
    r = np.empty(6)
    lam = 1e-3
    ss = _normal_equations(t, n, y, wt, p, a, b, gz, gw, M, r)
    for it in range(max_iter):
        A = M.copy()
        for u in range(6):
            A[u, u] = M[u, u] * (1.0 + lam) + 1e-12
        step = np.linalg.solve(A, r)
        q = p + step
        if q[3] < 0.0:
            q[3] = -q[3]
        ss_new = _cost(t, n, y, wt, q, a, b, gz, gw)
        if ss_new <= ss:
            p[:] = q
            lam = max(lam * 0.3, 1e-7)
            if abs(step[0]) < 1e-5 and abs(step[2]) < 1e-5 and abs(step[1]) * 50.0 < 1e-5:
                return it + 1
            ss = _normal_equations(t, n, y, wt, p, a, b, gz, gw, M, r)
        else:
            lam *= 10.0
            if lam > 1e6:
                return -1
    return max_iter


def fit_bar_profile(t, n, y, weight, n0, slope, half_width, ext, pix, *, blur=None, max_iter=20):
    """Centre line of one bar fitted to its pixels' profile (module docstring).

    Parameters
    ----------
    t, n : ndarray (N,) float
        Pixel centres along and across the bar [m].
    y : ndarray (N,) float
        The pixels' paint coverage against the level planes, not clipped to
        [0, 1] [-].
    weight : ndarray (N,) float
        Weights [-]; 0 leaves a pixel out (other paint, a clipped pixel).
    n0, slope, half_width : float
        Start: the bar's offset at ``t = 0`` [m], its slope [-] and half
        width [m].
    ext : tuple of float
        A pixel's sides projected across the bar [m].
    pix : float
        Pixel size [m].
    blur : float, optional
        Start of the blur's standard deviation [m] (0.4 px if not given).
    max_iter : int
        Levenberg–Marquardt iterations at most [-].

    Returns
    -------
    dict or None
        ``n0`` [m], ``slope`` [-], ``half_width`` [m], ``blur`` [m],
        ``contrast`` (``k``) [-], ``iterations``; None when the fit fails.

    Examples
    --------
    >>> import numpy as np
    >>> t, n = [v.ravel() for v in np.meshgrid(np.arange(-20.0, 21.0), np.arange(-9.0, 10.0))]
    >>> from shoerig.vision.track import _split_fraction
    >>> y = _split_fraction(n - 0.3 + 4.0, (1.0, 0.0)) - _split_fraction(n - 0.3 - 4.0, (1.0, 0.0))
    >>> r = fit_bar_profile(t, n, y, np.ones_like(t), 0.0, 0.0, 4.2, (1.0, 0.0), 1.0)
    >>> round(r["n0"], 4), round(r["half_width"], 4)
    (0.3, 4.0)
    """
    a, b = max(ext) / pix, min(ext) / pix
    p = np.array([n0 / pix, slope, half_width / pix, 0.4 if blur is None else blur / pix, 0.0, 1.0])
    it = _lm(np.ascontiguousarray(t, np.float64) / pix, np.ascontiguousarray(n, np.float64) / pix,
             np.ascontiguousarray(y, np.float64), np.ascontiguousarray(weight, np.float64), p, a, b, _GH_Z, _GH_W,
             int(max_iter))
    if it < 0 or not np.all(np.isfinite(p)):
        return None
    return {"n0": float(p[0] * pix), "slope": float(p[1]), "half_width": float(p[2] * pix), "blur": float(p[3] * pix),
            "contrast": float(p[5]), "iterations": int(it)}

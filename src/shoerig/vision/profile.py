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

With ``stations`` the levels are local: each station (a few pixels along
the bar) has its own ``y ≈ β0 + β1·n + (β2 + β3·n)·c`` — light that changes
along and across the bar (a shadow's penumbra, a highlight) — or, where the
paint is clipped, its own light ``(e0 + e1·n)`` times one paint-to-plate
ratio for the bar. The stations' levels enter linearly and are projected
out of the normal equations (Schur complement), so the iteration is still
on the bar's four (five) shape parameters.

Units: the caller's lengths [m] are converted to pixels inside (the fit's
scale), and converted back on return.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["fit_bar_profile"]

#: Gauss–Hermite nodes and weights of the standard normal: the blur's expectation
#: (15 points: at σ = 0.6 px a bar's offset is off by 0.0002 px against a 61-point
#: quadrature, by 0.003 px with 9 — the edges' pixel phases differ)
_GH_Z, _GH_W = np.polynomial.hermite_e.hermegauss(15)
_GH_W = _GH_W / _GH_W.sum()
#: the damping after a rejected step at least [-]: the damping scales the normal
#: matrix's diagonal by (1 + λ), so a step with λ ≤ 1e-4 is the rejected Gauss–Newton
#: step to 1e-4 and trying it again costs a trial for nothing (a sharp camera's fit at
#: its blur's kink rejected six such steps on its way to λ ≈ 0.1)
LAM_REJECTED = 1e-3
#: a step of the shape parameters below which the fit has converged [px]: 0.02 µm at
#: 0.22 mm/px, two orders under the bar (the slope's, over 50 px)
TOL = 1e-4


@njit(cache=True, nogil=True)
def _cholesky(M, L, n):
    """Lower Cholesky factor ``L`` of the leading ``n``×``n`` block of ``M`` (in place); False if not positive.

    The small systems here (a station's 4 levels, the 4–6 shape parameters)
    are solved by hand: a LAPACK call per station costs more than its
    arithmetic.
    """
    for i in range(n):
        for j in range(i + 1):
            acc = M[i, j]
            for k in range(j):
                acc -= L[i, k] * L[j, k]
            if i == j:
                if not acc > 0.0:
                    return False
                L[i, i] = math.sqrt(acc)
            else:
                L[i, j] = acc / L[j, j]
    return True


@njit(cache=True, nogil=True)
def _forward(L, b, n):
    """``L⁻¹ b`` in place for the lower factor ``L`` (n×n) and a vector ``b``."""
    for i in range(n):
        acc = b[i]
        for k in range(i):
            acc -= L[i, k] * b[k]
        b[i] = acc / L[i, i]


@njit(cache=True, nogil=True)
def _backward(L, b, n):
    """``L'⁻¹ b`` in place for the lower factor ``L`` (n×n) and a vector ``b``."""
    for i in range(n - 1, -1, -1):
        acc = b[i]
        for k in range(i + 1, n):
            acc -= L[k, i] * b[k]
        b[i] = acc / L[i, i]


@njit(cache=True, nogil=True)
def _spd_solve(M, r):
    """``M⁻¹ r`` for a small symmetric positive definite ``M`` (Cholesky; LAPACK's LU if it is not)."""
    n = r.size
    L = np.empty((n, n))
    if not _cholesky(M, L, n):
        return np.linalg.solve(M, r)
    x = r.copy()
    _forward(L, x, n)
    _backward(L, x, n)
    return x


@njit(cache=True, nogil=True)
def _schur_sub(A, B, H):
    """``H −= B' A⁻¹ B`` for a station's small SPD ``A`` (m×m) and ``B`` (m×p), as (L⁻¹B)'(L⁻¹B)."""
    m, p = B.shape
    L = np.empty((m, m))
    if not _cholesky(A, L, m):
        X = np.linalg.solve(A, B)
        H -= B.T @ X
        return
    Z = np.empty(m)
    cols = np.empty((p, m))
    for v in range(p):
        for u in range(m):
            Z[u] = B[u, v]
        _forward(L, Z, m)
        for u in range(m):
            cols[v, u] = Z[u]
    for u in range(p):
        for v in range(p):
            acc = 0.0
            for k in range(m):
                acc += cols[u, k] * cols[v, k]
            H[u, v] -= acc


@njit(cache=True, nogil=True)
def _cdf_pdf(x, a, b):
    """Fraction of a pixel centred at ``x`` beyond an edge at 0, and its derivative.

    The pixel's footprint projected on the edge's normal: the sum of two
    uniforms of widths ``a ≥ b`` [px] (a trapezoid).
    """
    if b < 1e-6 * a:
        return _cdf_pdf_k(x, a, 0.0, 0.0, 1.0 / a, 0.0, True)
    return _cdf_pdf_k(x, a, 0.5 * (a + b), 0.5 * (a - b), 1.0 / (2.0 * a * b), 1.0 / (a * b), False)


@njit(cache=True, nogil=True, inline="always")
def _cdf_pdf_k(x, a, h1, h2, i2ab, iab, uniform):
    """:func:`_cdf_pdf` with its constants: ``h1, h2 = (a ± b)/2``, ``i2ab = 1/(2ab)``, ``iab = 1/(ab)``
    (``uniform``: ``b ≈ 0``, a box of width ``a``, ``i2ab = 1/a``)."""
    if uniform:
        u = 0.5 + x * i2ab
        if u <= 0.0:
            return 0.0, 0.0
        if u >= 1.0:
            return 1.0, 0.0
        return u, i2ab
    if x <= -h1:          # the whole footprint on one side: flat
        return 0.0, 0.0
    if x >= h1:
        return 1.0, 0.0
    p1 = x + h1
    p2 = max(x + h2, 0.0)
    p3 = max(x - h2, 0.0)
    cdf = (p1 * p1 - p2 * p2 - p3 * p3) * i2ab
    pdf = (p1 - p2 - p3) * iab
    return cdf, pdf


@njit(cache=True, nogil=True)
def _edge(x, var, a, b, gz, gw):
    """Blurred edge fraction E(x), dE/dx and dE/d(σ²) [px], for the blur's variance ``var`` [px²].

    The variance, not σ, is the parameter: dE/dσ vanishes at σ = 0 (where a
    sharp camera's fit ends), dE/d(σ²) does not, so the fit reaches it in a
    step instead of halving toward it.
    """
    sig, reach, uniform, h1, h2, i2ab, iab = _edge_consts(var, a, b)
    return _edge_k(x, sig, reach, a, h1, h2, i2ab, iab, uniform, gz, gw)


@njit(cache=True, nogil=True, inline="always")
def _edge_k(x, sig, reach, a, h1, h2, i2ab, iab, uniform, gz, gw):
    """:func:`_edge` with its constants computed once per parameter set (σ [px], the reach
    ``(a + b)/2 + 6σ`` beyond which the blurred edge is flat to 1e-9, and :func:`_cdf_pdf_k`'s)."""
    if x >= reach:
        return 1.0, 0.0, 0.0
    if x <= -reach:
        return 0.0, 0.0, 0.0
    if sig <= 1e-3:
        # E + (σ²/2)·E'' to first order: dE/d(σ²) = pdf'/2 by a central difference
        c, p = _cdf_pdf_k(x, a, h1, h2, i2ab, iab, uniform)
        h = 0.05
        _, pp = _cdf_pdf_k(x + h, a, h1, h2, i2ab, iab, uniform)
        _, pm = _cdf_pdf_k(x - h, a, h1, h2, i2ab, iab, uniform)
        return c, p, 0.25 * (pp - pm) / h
    e = 0.0
    de = 0.0
    ds = 0.0
    for j in range(gz.size):
        c, p = _cdf_pdf_k(x + sig * gz[j], a, h1, h2, i2ab, iab, uniform)
        e += gw[j] * c
        de += gw[j] * p
        ds += gw[j] * gz[j] * p
    return e, de, ds / (2.0 * sig)


@njit(cache=True, nogil=True)
def _clamp_var(new, old):
    """The blur's variance after a step [px²]: not below 0, and at most 4·old + 0.25 px².

    A trust region on the one parameter whose derivative is rough (a sharp
    pixel's footprint has kinks): near σ = 0 a full step can land on a wide,
    wrong blur and stay there; from 0 it takes three steps to reach 2 px.
    """
    if new < 0.0:
        return 0.0
    top = 4.0 * old + 0.25
    return new if new < top else top


@njit(cache=True, nogil=True)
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


@njit(cache=True, nogil=True)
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


@njit(cache=True, nogil=True)
def _lm(t, n, y, wt, p, a, b, gz, gw, max_iter):
    """Levenberg–Marquardt on the six parameters ``p`` (in place); iterations used."""
    M = np.empty((6, 6))
    r = np.empty(6)
    lam = 1e-5
    ss = _normal_equations(t, n, y, wt, p, a, b, gz, gw, M, r)
    for it in range(max_iter):
        A = M.copy()
        for u in range(6):
            A[u, u] = M[u, u] * (1.0 + lam) + 1e-12
        step = _spd_solve(A, r)
        q = p + step
        q[3] = _clamp_var(q[3], p[3])
        ss_new = _cost(t, n, y, wt, q, a, b, gz, gw)
        if ss_new <= ss:
            p[:] = q
            lam = max(lam * 0.3, 1e-7)
            if abs(step[0]) < TOL and abs(step[2]) < TOL and abs(step[1]) * 50.0 < TOL:
                return it + 1
            ss = _normal_equations(t, n, y, wt, p, a, b, gz, gw, M, r)
        else:
            lam = max(lam * 10.0, LAM_REJECTED)
            if lam > 1e6:
                return it + 1   # no step lowers the cost: at its minimum (to rounding)
    return max_iter


@njit(cache=True, nogil=True, inline="always")
def _edge_consts(var, a, b):
    """The blur σ [px] of variance ``var`` [px²], the edges' reach [px] and :func:`_edge_k`'s footprint constants."""
    sig = math.sqrt(max(var, 0.0))
    reach = 0.5 * (a + b) + 6.0 * sig
    uniform = b < 1e-6 * a
    if uniform:
        h1, h2, i2ab, iab = 0.5 * a, 0.5 * a, 1.0 / a, 0.0
    else:
        h1, h2, i2ab, iab = 0.5 * (a + b), 0.5 * (a - b), 1.0 / (2.0 * a * b), 1.0 / (a * b)
    return sig, reach, uniform, h1, h2, i2ab, iab


@njit(cache=True, nogil=True)
def _shape(t, n, wt, q, a, b, gz, gw, C, D):
    """The bar's coverage C and its derivatives D (N, 4) by n0, slope, w, σ² at ``q``."""
    n0, sl, w = q[0], q[1], q[2]
    sig, reach, uniform, h1, h2, i2ab, iab = _edge_consts(q[3], a, b)
    for i in range(t.size):
        if wt[i] <= 0.0:
            C[i] = 0.0
            continue
        d = n[i] - (n0 + sl * t[i])
        e1, d1, s1 = _edge_k(d + w, sig, reach, a, h1, h2, i2ab, iab, uniform, gz, gw)
        e2, d2, s2 = _edge_k(d - w, sig, reach, a, h1, h2, i2ab, iab, uniform, gz, gw)
        C[i] = e1 - e2
        D[i, 0] = -(d1 - d2)
        D[i, 1] = D[i, 0] * t[i]
        D[i, 2] = d1 + d2
        D[i, 3] = s1 - s2


#: how far beyond the blurred edge's reach a pixel must lie to be left out of the blur
#: integrals until the shape has moved by as much [px]
FLAT_MARGIN = 1.0


@njit(cache=True, nogil=True)
def _active_pixels(t, n, wt, q, a, b, margin):
    """The pixels (weight > 0) within an edge's reach + ``margin`` [px] at ``q``: the others are flat.

    A flat pixel lies beyond both edges' reach ``(a + b)/2 + 6σ``, where the
    blurred edge is 0 or 1 with no derivative; it stays so while the shape
    moves by less than ``margin`` (:func:`_drift`), so its coverage (0 or 1)
    and derivatives (0) need not be computed again, and it adds nothing to
    the shape's normal equations.
    """
    n0, sl, w = q[0], q[1], q[2]
    lim = 0.5 * (a + b) + 6.0 * math.sqrt(max(q[3], 0.0)) + margin
    idx = np.empty(t.size, np.int64)
    m = 0
    for i in range(t.size):
        if wt[i] <= 0.0:
            continue
        d = n[i] - (n0 + sl * t[i])
        if abs(d + w) < lim or abs(d - w) < lim:
            idx[m] = i
            m += 1
    return idx[:m]


@njit(cache=True, nogil=True)
def _drift(q, ref, tmax):
    """The most an edge's offset or reach can have moved between shapes ``ref`` and ``q`` [px] (|t| ≤ ``tmax``)."""
    grow = math.sqrt(max(q[3], 0.0)) - math.sqrt(max(ref[3], 0.0))
    return abs(q[0] - ref[0]) + abs(q[1] - ref[1]) * tmax + abs(q[2] - ref[2]) + 6.0 * max(grow, 0.0)


@njit(cache=True, nogil=True)
def _trial_shape(t, n, wt, qn, q, ref, tmax, act, gen, gen_n, a, b, gz, gw, Cn, Dn):
    """The bars' edge model at the trial parameters ``qn`` (its blur variance clamped against ``q``'s).

    Where the trial has drifted from ``ref`` by the flat margin, the pixels
    near an edge (``act``) are found again and ``gen`` counts it; the model is
    evaluated on those pixels only when they were found for the current
    generation (``gen_n == gen``), on all pixels otherwise. Returns the
    (possibly new) ``act``, ``gen`` and ``gen_n``.
    """
    qn[3] = _clamp_var(qn[3], q[3])
    if _drift(qn, ref, tmax) >= FLAT_MARGIN:
        ref[:] = qn
        act = _active_pixels(t, n, wt, ref, a, b, FLAT_MARGIN)
        gen += 1
    if gen_n == gen:
        _shape_on(t, n, wt, qn, a, b, gz, gw, Cn, Dn, act)
    else:
        _shape(t, n, wt, qn, a, b, gz, gw, Cn, Dn)
        gen_n = gen
    return act, gen, gen_n


@njit(cache=True, nogil=True)
def _shape_on(t, n, wt, q, a, b, gz, gw, C, D, idx):
    """:func:`_shape` on the pixels ``idx`` only (the others left as they are).

    (The per-pixel lines are :func:`_shape`'s, written out again: as a shared
    inlined function they cost 5-10 % of the tracker's time.)
    """
    n0, sl, w = q[0], q[1], q[2]
    sig, reach, uniform, h1, h2, i2ab, iab = _edge_consts(q[3], a, b)
    for j in range(idx.size):
        i = idx[j]
        d = n[i] - (n0 + sl * t[i])
        e1, d1, s1 = _edge_k(d + w, sig, reach, a, h1, h2, i2ab, iab, uniform, gz, gw)
        e2, d2, s2 = _edge_k(d - w, sig, reach, a, h1, h2, i2ab, iab, uniform, gz, gw)
        C[i] = e1 - e2
        D[i, 0] = -(d1 - d2)
        D[i, 1] = D[i, 0] * t[i]
        D[i, 2] = d1 + d2
        D[i, 3] = s1 - s2


@njit(cache=True, nogil=True)
def _station_levels(n, y, wt, st, S, C, beta, A, Lf, pd):
    """Each station's levels: y ≈ β0 + β1·n + (β2 + β3·n)·c by least squares; returns the cost.

    Leaves each station's normal matrix (regularized) in ``A`` (S, 4, 4), its
    Cholesky factor in ``Lf`` and whether it has one in ``pd`` (False: the
    station is empty, or LU solved it), for the Schur complement of the next
    iteration at the same ``C``.
    """
    r = np.zeros((S, 4))
    A[:, :, :] = 0.0
    for i in range(n.size):
        wi = wt[i]
        if wi <= 0.0:
            continue
        k = st[i]
        ni, ci = n[i], C[i]
        p0, p1, p2, p3 = 1.0, ni, ci, ni * ci
        yi = wi * y[i]
        r[k, 0] += p0 * yi
        r[k, 1] += p1 * yi
        r[k, 2] += p2 * yi
        r[k, 3] += p3 * yi
        w0, w1, w2, w3 = wi * p0, wi * p1, wi * p2, wi * p3
        A[k, 0, 0] += w0 * p0
        A[k, 0, 1] += w0 * p1
        A[k, 0, 2] += w0 * p2
        A[k, 0, 3] += w0 * p3
        A[k, 1, 1] += w1 * p1
        A[k, 1, 2] += w1 * p2
        A[k, 1, 3] += w1 * p3
        A[k, 2, 2] += w2 * p2
        A[k, 2, 3] += w2 * p3
        A[k, 3, 3] += w3 * p3
    for k in range(S):
        for u in range(4):
            for v in range(u):
                A[k, u, v] = A[k, v, u]
        tr = A[k, 0, 0] + A[k, 1, 1] + A[k, 2, 2] + A[k, 3, 3]
        pd[k] = False
        if tr <= 0.0:
            for u in range(4):
                beta[k, u] = 0.0
            continue
        for u in range(4):
            A[k, u, u] += 1e-9 * tr
        if _cholesky(A[k], Lf[k], 4):
            pd[k] = True
            x = r[k].copy()
            _forward(Lf[k], x, 4)
            _backward(Lf[k], x, 4)
            beta[k, :] = x
        else:
            beta[k, :] = np.linalg.solve(A[k], r[k])
    ss = 0.0
    for i in range(n.size):
        if wt[i] <= 0.0:
            continue
        k = st[i]
        f = beta[k, 0] + beta[k, 1] * n[i] + (beta[k, 2] + beta[k, 3] * n[i]) * C[i]
        ss += wt[i] * (y[i] - f) ** 2
    return ss


@njit(cache=True, nogil=True)
def _lm_stations(t, n, y, wt, st, S, q, a, b, gz, gw, max_iter):
    """Levenberg–Marquardt on (n0, slope, w, σ) with each station's four levels projected out (Schur)."""
    N = t.size
    C = np.zeros(N)
    D = np.zeros((N, 4))
    beta = np.zeros((S, 4))
    A = np.zeros((S, 4, 4))
    Lf = np.zeros((S, 4, 4))
    pd = np.zeros(S, np.bool_)
    Cn = np.zeros(N)
    Dn = np.zeros((N, 4))
    bn = np.zeros((S, 4))
    An = np.zeros((S, 4, 4))
    Ln = np.zeros((S, 4, 4))
    pdn = np.zeros(S, np.bool_)
    B = np.zeros((S, 4, 4))
    H = np.zeros((4, 4))
    g = np.zeros(4)
    Hd = np.zeros((4, 4))
    Z = np.empty(4)
    cols = np.empty((4, 4))
    Jt = np.empty(4)
    _shape(t, n, wt, q, a, b, gz, gw, C, D)
    ss = _station_levels(n, y, wt, st, S, C, beta, A, Lf, pd)
    # the blur integrals only on the pixels near an edge (the flat ones' coverage and
    # derivatives are exact constants while the shape moves by less than the margin):
    # each buffer's generation says whether its flat pixels hold this set's constants
    tmax = 0.0
    for i in range(N):
        tmax = max(tmax, abs(t[i]))
    ref = q.copy()
    act = _active_pixels(t, n, wt, ref, a, b, FLAT_MARGIN)
    gen, gen_c, gen_n = 1, 1, 0
    lam = 1e-5
    for it in range(max_iter):
        # the reduced normal equations: H = Σ Jθ Jθ' − Σ_s B_s' A_s⁻¹ B_s, g = Σ Jθ r
        # (A_s and its factor from the levels at the same C)
        B[:, :, :] = 0.0
        H[:, :] = 0.0
        g[:] = 0.0
        # (a flat pixel's derivatives are 0: it adds nothing here)
        every = gen_c != gen
        for j in range(N if every else act.size):
            i = j if every else act[j]
            wi = wt[i]
            if wi <= 0.0:
                continue
            k = st[i]
            ni, ci = n[i], C[i]
            kk = beta[k, 2] + beta[k, 3] * ni
            res = y[i] - (beta[k, 0] + beta[k, 1] * ni + kk * ci)
            for u in range(4):
                Jt[u] = kk * D[i, u]
            p0, p1, p2, p3 = wi, wi * ni, wi * ci, wi * ni * ci
            wr = wi * res
            for v in range(4):
                jv = Jt[v]
                g[v] += wr * jv
                for u in range(v + 1):
                    H[u, v] += wi * Jt[u] * jv
                B[k, 0, v] += p0 * jv
                B[k, 1, v] += p1 * jv
                B[k, 2, v] += p2 * jv
                B[k, 3, v] += p3 * jv
        for v in range(4):
            for u in range(v):
                H[v, u] = H[u, v]
        for k in range(S):
            if pd[k]:
                # H −= (L⁻¹B)'(L⁻¹B)
                for v in range(4):
                    for u in range(4):
                        Z[u] = B[k, u, v]
                    _forward(Lf[k], Z, 4)
                    for u in range(4):
                        cols[v, u] = Z[u]
                for u in range(4):
                    for v in range(4):
                        acc = 0.0
                        for m in range(4):
                            acc += cols[u, m] * cols[v, m]
                        H[u, v] -= acc
            else:
                tr = A[k, 0, 0] + A[k, 1, 1] + A[k, 2, 2] + A[k, 3, 3]
                if tr > 0.0:
                    X = np.linalg.solve(A[k], B[k])
                    H -= B[k].T @ X
        while True:
            for u in range(4):
                for v in range(4):
                    Hd[u, v] = H[u, v]
                Hd[u, u] = H[u, u] * (1.0 + lam) + 1e-12
            step = _spd_solve(Hd, g)
            qn = q + step
            act, gen, gen_n = _trial_shape(t, n, wt, qn, q, ref, tmax, act, gen, gen_n, a, b, gz, gw, Cn, Dn)
            ssn = _station_levels(n, y, wt, st, S, Cn, bn, An, Ln, pdn)
            if ssn <= ss:
                q[:] = qn
                C, Cn = Cn, C
                D, Dn = Dn, D
                beta, bn = bn, beta
                A, An = An, A
                Lf, Ln = Ln, Lf
                pd, pdn = pdn, pd
                gen_c, gen_n = gen_n, gen_c
                ss = ssn
                lam = max(lam * 0.3, 1e-7)
                break
            lam = max(lam * 10.0, LAM_REJECTED)
            if lam > 1e6:
                return it + 1   # no step lowers the cost: at its minimum (to rounding)
        if abs(step[0]) < TOL and abs(step[2]) < TOL and abs(step[1]) * 50.0 < TOL:
            return it + 1
    return max_iter


@njit(cache=True, nogil=True)
def _station_light(n, y, wt, st, S, C, R, e):
    """Each station's light: y ≈ (e0 + e1·n)·(1 + R·c) by least squares; returns the cost."""
    A = np.zeros((S, 2, 2))
    r = np.zeros((S, 2))
    for i in range(n.size):
        if wt[i] <= 0.0:
            continue
        k = st[i]
        m = 1.0 + R * C[i]
        p0, p1 = m, n[i] * m
        w_ = wt[i]
        A[k, 0, 0] += w_ * p0 * p0
        A[k, 0, 1] += w_ * p0 * p1
        A[k, 1, 1] += w_ * p1 * p1
        r[k, 0] += w_ * p0 * y[i]
        r[k, 1] += w_ * p1 * y[i]
    for k in range(S):
        a00, a01, a11 = A[k, 0, 0], A[k, 0, 1], A[k, 1, 1]
        tr = a00 + a11
        if tr <= 0.0:
            e[k, 0] = 0.0
            e[k, 1] = 0.0
            continue
        a00 += 1e-9 * tr
        a11 += 1e-9 * tr
        det = a00 * a11 - a01 * a01
        e[k, 0] = (a11 * r[k, 0] - a01 * r[k, 1]) / det
        e[k, 1] = (a00 * r[k, 1] - a01 * r[k, 0]) / det
    ss = 0.0
    for i in range(n.size):
        if wt[i] <= 0.0:
            continue
        k = st[i]
        f = (e[k, 0] + e[k, 1] * n[i]) * (1.0 + R * C[i])
        ss += wt[i] * (y[i] - f) ** 2
    return ss


@njit(cache=True, nogil=True)
def _lm_light(t, n, y, wt, st, S, q, a, b, gz, gw, max_iter):
    """Levenberg–Marquardt on (n0, slope, w, σ, R) with each station's light projected out (Schur)."""
    N = t.size
    C = np.zeros(N)
    D = np.zeros((N, 4))
    e = np.zeros((S, 2))
    _shape(t, n, wt, q, a, b, gz, gw, C, D)
    ss = _station_light(n, y, wt, st, S, C, q[4], e)
    # the blur integrals only near an edge, as in _lm_stations (every pixel enters the
    # normal equations here: the ratio R's derivative is the coverage itself)
    tmax = 0.0
    for i in range(N):
        tmax = max(tmax, abs(t[i]))
    ref = q.copy()
    act = _active_pixels(t, n, wt, ref, a, b, FLAT_MARGIN)
    gen, gen_n = 1, 0
    Cn = np.zeros(N)
    Dn = np.zeros((N, 4))
    lam = 1e-5
    phi = np.empty(2)
    Jt = np.empty(5)
    for it in range(max_iter):
        A = np.zeros((S, 2, 2))
        B = np.zeros((S, 2, 5))
        H = np.zeros((5, 5))
        g = np.zeros(5)
        R = q[4]
        for i in range(N):
            if wt[i] <= 0.0:
                continue
            k = st[i]
            E = e[k, 0] + e[k, 1] * n[i]
            m = 1.0 + R * C[i]
            res = y[i] - E * m
            phi[0] = m
            phi[1] = n[i] * m
            for u in range(4):
                Jt[u] = E * R * D[i, u]
            Jt[4] = E * C[i]
            wi = wt[i]
            for u in range(5):
                g[u] += wi * Jt[u] * res
                for v in range(5):
                    H[u, v] += wi * Jt[u] * Jt[v]
            for u in range(2):
                for v in range(2):
                    A[k, u, v] += wi * phi[u] * phi[v]
                for v in range(5):
                    B[k, u, v] += wi * phi[u] * Jt[v]
        for k in range(S):
            tr = A[k, 0, 0] + A[k, 1, 1]
            if tr <= 0.0:
                continue
            A[k, 0, 0] += 1e-9 * tr
            A[k, 1, 1] += 1e-9 * tr
            _schur_sub(A[k], B[k], H)
        while True:
            Hd = H.copy()
            for u in range(5):
                Hd[u, u] = H[u, u] * (1.0 + lam) + 1e-12
            step = _spd_solve(Hd, g)
            qn = q + step
            act, gen, gen_n = _trial_shape(t, n, wt, qn, q, ref, tmax, act, gen, gen_n, a, b, gz, gw, Cn, Dn)
            en = np.zeros((S, 2))
            ssn = _station_light(n, y, wt, st, S, Cn, qn[4], en)
            if ssn <= ss:
                q[:] = qn
                C[:] = Cn
                D[:, :] = Dn
                e[:, :] = en
                ss = ssn
                lam = max(lam * 0.3, 1e-7)
                break
            lam = max(lam * 10.0, LAM_REJECTED)
            if lam > 1e6:
                return it + 1   # no step lowers the cost: at its minimum (to rounding)
        if abs(step[0]) < TOL and abs(step[2]) < TOL and abs(step[1]) * 50.0 < TOL:
            return it + 1
    return max_iter


def fit_bar_profile(t, n, y, weight, n0, slope, half_width, ext, pix, *, blur=None, max_iter=20, stations=None,
                    ratio=None):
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
    stations : ndarray (N,) int, optional
        Each pixel's station along the bar (0 …); when given, the levels
        are each station's own, ``y ≈ β0 + β1·n + (β2 + β3·n)·c`` (a shadow's
        or a highlight's light varying along and across the bar), instead
        of one offset and contrast for the bar.
    ratio : float, optional
        With ``stations``: ``y`` is the pixels' value above the no-light
        level [DN] and light multiplies the scene, ``y ≈ (e0 + e1·n)·(1 + R·c)``
        with each station's light ``e0, e1`` and one paint-to-plate ratio
        ``R`` for the bar (``ratio`` its start [-]): two levels a station,
        and the paint's level is known where it is clipped (censored pixels).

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
    if stations is not None and ratio is not None:
        q = np.array([n0 / pix, slope, half_width / pix, (0.4 if blur is None else blur / pix) ** 2, float(ratio)])
        st = np.ascontiguousarray(stations, np.int64)
        it = _lm_light(np.ascontiguousarray(t, np.float64) / pix, np.ascontiguousarray(n, np.float64) / pix,
                       np.ascontiguousarray(y, np.float64), np.ascontiguousarray(weight, np.float64), st,
                       int(st.max()) + 1, q, a, b, _GH_Z, _GH_W, int(max_iter))
        if it < 0 or not np.all(np.isfinite(q)):
            return None
        return {"n0": float(q[0] * pix), "slope": float(q[1]), "half_width": float(q[2] * pix),
                "blur": float(math.sqrt(q[3]) * pix), "contrast": float(q[4]), "iterations": int(it)}
    if stations is not None:
        q = np.array([n0 / pix, slope, half_width / pix, (0.4 if blur is None else blur / pix) ** 2])
        st = np.ascontiguousarray(stations, np.int64)
        it = _lm_stations(np.ascontiguousarray(t, np.float64) / pix, np.ascontiguousarray(n, np.float64) / pix,
                          np.ascontiguousarray(y, np.float64), np.ascontiguousarray(weight, np.float64), st,
                          int(st.max()) + 1, q, a, b, _GH_Z, _GH_W, int(max_iter))
        if it < 0 or not np.all(np.isfinite(q)):
            return None
        return {"n0": float(q[0] * pix), "slope": float(q[1]), "half_width": float(q[2] * pix),
                "blur": float(math.sqrt(q[3]) * pix), "contrast": None, "iterations": int(it)}
    p = np.array([n0 / pix, slope, half_width / pix, (0.4 if blur is None else blur / pix) ** 2, 0.0, 1.0])
    it = _lm(np.ascontiguousarray(t, np.float64) / pix, np.ascontiguousarray(n, np.float64) / pix,
             np.ascontiguousarray(y, np.float64), np.ascontiguousarray(weight, np.float64), p, a, b, _GH_Z, _GH_W,
             int(max_iter))
    if it < 0 or not np.all(np.isfinite(p)):
        return None
    return {"n0": float(p[0] * pix), "slope": float(p[1]), "half_width": float(p[2] * pix), "blur": float(math.sqrt(p[3]) * pix),
            "contrast": float(p[5]), "iterations": int(it)}

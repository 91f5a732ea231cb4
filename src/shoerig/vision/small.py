"""A small ``+`` measured by fitting a model of its whole image (arms of a few pixels).

The profile fits of :func:`shoerig.vision.track.measure_plus` measure each bar
across stations beyond the crossing; a marker whose arms reach only a few
pixels past the crossing (half length under 13 px, :data:`MEASURE_ARM_PX`)
leaves one or two stations per arm, too few to fit. Such a marker is measured from
all its pixels at once: the image of a ``+`` of half length ``L`` and half
width ``w`` at ``(cx, cy)``, turned by ``phi``, seen through a Gaussian blur
of standard deviation ``s`` (optics, focus; its variance is the parameter)
and integrated over each pixel (the pixel's footprint on the plate, from the local Jacobian of the
pixel-to-plate map), on a plate level that may vary linearly across the
marker (lighting gradient):

    g(p) = lo + gx (x - cx) / L0 + gy (y - cy) / L0 + (hi - lo) M(u, v)

with ``(u, v)`` the plate point in the marker's axes and ``M`` the blurred
``+``'s coverage. A Gaussian blur of a rectangle is a product of error
functions in the rectangle's own axes, and the ``+`` is two rectangles less
their common square, so ``M`` is exact:

    M = B(L, w) + B(w, L) - B(w, w),
    B(a, b) = ¼ [erf((u + a) r) - erf((u - a) r)] [erf((v + b) r) - erf((v - b) r)],
    r = 1 / (√2 s_eff).

The pixel's integral is the mean of ``n × n`` samples across its footprint
where an edge may cross it (its centre elsewhere: the integrand is smooth there),
with ``s_eff² = s² + (0.6 / n)²`` px²: a kernel wider than the samples'
spacing keeps the sum smooth in the centre (a sum of samples of a sharp edge
is a staircase in its position: pixel locking), and a symmetric kernel does
not move the centre of a symmetric ``+``. Ten parameters, Levenberg–Marquardt
with the analytic Jacobian, compiled.

Measured (``tests/test_looks.py``, the grid's ``arm 5 px``: 5 px arms, 2 px
bars, the paper's scale 0.22 mm/px): 1.3 µm rms against truth over an 18 mm
travel, where the profile fits measure no frame.

Other paint in the window (a ring, a box, a line touching the marker) is
weighed out by Tukey's biweight, iteratively reweighted (:func:`_robust_weights`),
where the first fit leaves many pixels far beyond the noise; the weights are
carried from frame to frame. Used for arms under 13 px (:data:`MEASURE_ARM_PX`)
and for bars under 3 px on arms under 26 px (:data:`THIN_ARM_PX`,
:data:`THIN_BAR_PX`), where the profile fits measured 6-23 µm off
(``benchmarks/RESULTS.md`` sessions 10 and 13).

Limits: the motion blur of a fast plate is not modelled (the fitted blur is held
after the first frame); a ring twice as thick as the bars that leaves a pixel or
two of each arm is taken for the marker (then refused: :func:`fit_plus_image`
``own_masked``), and the profile fits measure it poorly (``tests/test_looks.py``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["fit_plus_image", "verify_small_plus", "SMALL_ARM_PX", "MEASURE_ARM_PX", "THIN_ARM_PX", "THIN_BAR_PX"]

#: arm half length [px] under which the detector's masks miss a ``+`` (:mod:`shoerig.vision.detect`:
#: small candidates are verified by :func:`verify_small_plus`)
SMALL_ARM_PX = 8.0
#: arm half length [px] under which the tracker measures a ``+`` by :func:`fit_plus_image`: past
#: the crossing and clear of the arm's end such an arm leaves the profile fits one or two 4 px
#: stations, and with bars of 1-2 px they measured it 12-46 µm off at the paper's scale
#: (``benchmarks/RESULTS.md``, session 10)
MEASURE_ARM_PX = 13.0
#: and under which, with bars narrower than twice :data:`THIN_BAR_PX` [px], too: the profile fits'
#: stations see a pixel or two of paint across such a bar, and measured arms of 13-25 px with bars of
#: 1-3 px 6-23 µm off where this fit, leaving other paint out, is within a few µm
#: (``benchmarks/RESULTS.md``, sessions 10 and 13); from 16 px with 20 % bars and from 36 px with 8 %
#: the profile fits are within 1 µm
THIN_ARM_PX = 26.0
#: bar half width [px] under which a marker of arms under :data:`THIN_ARM_PX` is measured by the fit
#: of its whole image: bars under 3 px. Not wider, though the profile fits measure bars of 3-3.5 px
#: with a ring of their width crossing 14-17 px arms 5-56 µm off (this fit 1.3-5.5 µm): before this
#: fit modelled motion smear (``smear``, session 14), a fast plate's 3.3 px bars smeared over 6 px lost
#: every frame by it (test_looks, the smeared marker), where the profile fits' smeared-paint
#: measurement keeps them (not measured again since)
THIN_BAR_PX = 1.5

#: reweighted fits at most (:func:`_robust_weights`: Tukey's biweight, iteratively reweighted)
ROBUST_PASSES = 8
#: the reweighting has settled once a pass moves the centre, arm and bar width by under this [px]
ROBUST_TOL = 0.01
#: or once the weights a fit gives differ from those it was made with by under this, on average [-]
ROBUST_SAME = 0.02
#: share of a first fit's pixels beyond the biweight's cut under which it has no other paint to
#: leave out (Gaussian noise puts 3e-6 of them there; JPEG's ringing at edges a few per mille)
OTHER_PAINT_SHARE = 0.01

_SQPI = 2.0 / math.sqrt(math.pi)


@njit(cache=True, nogil=True)
def _erf_exp(x):
    """erf(x) and exp(-x²) from one exponential (Abramowitz & Stegun 7.1.26: |error| < 1.5e-7,
    a 140 DN step's 2e-5 DN), 0 and ±1 beyond |x| = 5 (erfc(5) = 1.5e-12)."""
    ax = abs(x)
    if ax > 5.0:
        return (1.0 if x > 0 else -1.0), 0.0
    e = math.exp(-x * x)
    t = 1.0 / (1.0 + 0.3275911 * ax)
    y = 1.0 - t * (0.254829592 + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027 + t * 1.061405429)))) * e
    return (y if x >= 0 else -y), e


@njit(cache=True, nogil=True)
def _pair(z, a, r):
    """erf((z+a) r) - erf((z-a) r) and its derivatives in z, a and r."""
    zp, zm = (z + a) * r, (z - a) * r
    fp, ep = _erf_exp(zp)
    fm, em = _erf_exp(zm)
    P = fp - fm
    dz = _SQPI * r * (ep - em)
    da = _SQPI * r * (ep + em)
    dr = _SQPI * ((z + a) * ep - (z - a) * em)
    return P, dz, da, dr


@njit(cache=True, nogil=True)
def _off_bar(z, a, r):
    """Is ``z`` more than 5 of the erf's argument beyond a bar of half width ``a`` (both of
    :func:`_pair`'s arguments past :func:`_erf_exp`'s cut on one side: the pair exactly 0)?"""
    zp, zm = (z + a) * r, (z - a) * r
    return (zp > 5.0 and zm > 5.0) or (zp < -5.0 and zm < -5.0)


@njit(cache=True, nogil=True)
def _bar(P, Q):
    """One bar ¼ P(u; a) Q(v; b) from :func:`_pair`'s ``(value, d/dz, d/dhalf, d/dr)`` of each:
    its value and derivatives in u, v, a, b and r."""
    p, p_u, p_a, p_r = P
    q, q_v, q_b, q_r = Q
    return (0.25 * (p * q), 0.25 * (p_u * q), 0.25 * (p * q_v), 0.25 * (p_a * q), 0.25 * (p * q_b),
            0.25 * (p_r * q + p * q_r))


@njit(cache=True, nogil=True)
def _model(p, xs, ys, ks, L0, s0, with_jac):
    """Pixel values (mean of each row's first ``ks`` samples) and, with ``with_jac``, their Jacobian
    (N, 10)."""
    cx, cy, phi, L, w, q2, lo, hi, gx, gy = p
    c, sn = math.cos(phi), math.sin(phi)
    # the blur's variance beyond the samples' kernel, q2 = s², is the parameter: smooth through
    # zero (the deviation s is not: its derivative vanishes there and Gauss-Newton stalls)
    se = math.sqrt(max(q2 + s0 * s0, 0.25 * s0 * s0))
    r = 1.0 / (math.sqrt(2.0) * se)
    dr_ds = -r / (2.0 * se * se)
    N = xs.shape[0]
    out = np.zeros(N)
    J = np.zeros((N, 10)) if with_jac else np.zeros((1, 10))
    amp = hi - lo
    jm = np.zeros(10)      # (one accumulator, zeroed for each pixel: not allocated for each)
    for i in range(N):
        acc = 0.0
        jm[:] = 0.0
        K = ks[i]
        for k in range(K):
            dx, dy = xs[i, k] - cx, ys[i, k] - cy
            u = dx * c + dy * sn
            v = -dx * sn + dy * c
            # B(L, w), B(w, L), B(w, w): each ¼ P(u; a) Q(v; b). A sample more than 5 of the
            # erf's argument beyond a bar sees none of it: _erf_exp is then exactly ±1 with no
            # slope at both edges, the bar's pair and its derivatives exactly 0, and the terms
            # with them are left out (the same numbers, bit for bit; most samples of a thin-barred
            # marker's window are off one bar or both)
            off_u, off_v = _off_bar(u, w, r), _off_bar(v, w, r)
            if off_u and off_v:
                M = M_u = M_v = M_L = M_w = M_r = 0.0
            elif off_u:        # only B(L, w): the bar along u
                M, M_u, M_v, M_L, M_w, M_r = _bar(_pair(u, L, r), _pair(v, w, r))
            elif off_v:        # only B(w, L): the bar along v
                M, M_u, M_v, M_w, M_L, M_r = _bar(_pair(u, w, r), _pair(v, L, r))
            else:
                Pl, Pl_u, Pl_a, Pl_r = _pair(u, L, r)
                Pw, Pw_u, Pw_a, Pw_r = _pair(u, w, r)
                Ql, Ql_v, Ql_b, Ql_r = _pair(v, L, r)
                Qw, Qw_v, Qw_b, Qw_r = _pair(v, w, r)
                M = 0.25 * (Pl * Qw + Pw * Ql - Pw * Qw)
                M_u = 0.25 * (Pl_u * Qw + Pw_u * Ql - Pw_u * Qw)
                M_v = 0.25 * (Pl * Qw_v + Pw * Ql_v - Pw * Qw_v)
                M_L = 0.25 * (Pl_a * Qw + Pw * Ql_b)
                M_w = 0.25 * (Pl * Qw_b + Pw_a * Ql - Pw_a * Qw - Pw * Qw_b)
                M_r = 0.25 * (Pl_r * Qw + Pl * Qw_r + Pw_r * Ql + Pw * Ql_r - Pw_r * Qw - Pw * Qw_r)
            acc += lo + gx * dx / L0 + gy * dy / L0 + amp * M
            if with_jac:
                # du/dcx = -c, du/dcy = -sn, dv/dcx = sn, dv/dcy = -c; du/dphi = v, dv/dphi = -u
                jm[0] += amp * (-c * M_u + sn * M_v) - gx / L0
                jm[1] += amp * (-sn * M_u - c * M_v) - gy / L0
                jm[2] += amp * (v * M_u - u * M_v)
                jm[3] += amp * M_L
                jm[4] += amp * M_w
                jm[5] += amp * M_r * dr_ds
                jm[6] += 1.0 - M
                jm[7] += M
                jm[8] += dx / L0
                jm[9] += dy / L0
        out[i] = acc / K
        if with_jac:
            for q in range(10):
                J[i, q] = jm[q] / K
    return out, J


@njit(cache=True, nogil=True)
def _weigh(m, J, g, wt):
    """Residuals and Jacobian rows times the pixels' square-root weights ``wt``."""
    res = (m - g) * wt
    for i in range(J.shape[0]):
        J[i, :] *= wt[i]
    return res, J


@njit(cache=True, nogil=True)
def _lm(p, g, xs, ys, ks, L0, s0, scale, max_iter, tol, free, wt):
    """Levenberg–Marquardt on the scaled parameters, those where ``free`` is False held, each
    pixel's residual weighted by ``wt`` (square roots of the weights); (parameters, weighted
    residual, evaluations, normal matrix)."""
    m, J = _model(p, xs, ys, ks, L0, s0, True)
    res, J = _weigh(m, J, g, wt)
    cost = res @ res
    lam = 1e-3
    n = p.size
    small = False
    calls = 1
    for _ in range(max_iter):
        Js = J * scale
        A = Js.T @ Js
        b = Js.T @ res
        # a parameter held at its bound (a blur the floor of the samples' kernel, a lost bar's
        # width) whose descent pushes it further out is frozen for this step (projected
        # Gauss-Newton: clipping its step instead leaves the others crawling)
        for q in range(n):
            held = not free[q]
            if 3 <= q <= 5:
                lowest = 0.15 * L0 if q == 3 else (1e-3 * L0 if q == 4 else -0.75 * s0 * s0)
                held = held or (p[q] <= lowest * (1.0 + 1e-9) + 1e-30 and b[q] > 0)
            if held:
                for k in range(n):
                    A[q, k] = 0.0
                    A[k, q] = 0.0
                A[q, q] = 1.0
                b[q] = 0.0
        improved = False
        for _ in range(10):
            Ad = A.copy()
            # (Marquardt's scaling, floored: a parameter the image does not move yet — a blur
            # at zero — is damped like the others, not thrown)
            floor = 1e-6 * np.max(np.diag(A)) + 1e-12
            for q in range(n):
                Ad[q, q] += lam * max(A[q, q], floor)
            step = -np.linalg.solve(Ad, b) * scale
            pn = p + step
            pn[3] = max(pn[3], 0.15 * L0)
            pn[4] = max(pn[4], 1e-3 * L0)
            pn[5] = max(pn[5], -0.75 * s0 * s0)
            mn, Jn = _model(pn, xs, ys, ks, L0, s0, True)
            calls += 1
            rn, Jn = _weigh(mn, Jn, g, wt)
            cn = rn @ rn
            if cn < cost:
                p, J, res = pn, Jn, rn
                # converged: a small step taken as Gauss-Newton's (a damped step is small
                # because it is damped)
                small = lam < 0.1 and (abs(cost - cn) <= tol * cost
                                       or max(abs(step[0] / scale[0]), abs(step[1] / scale[1])) < 1e-3)
                cost = cn
                lam = max(lam * 0.3, 1e-7)
                improved = True
                break
            lam *= 10.0
        if not improved or small:
            break
    Js = J * scale
    return p, res, calls, Js.T @ Js


def fit_plus_image(g, X, Y, centre, phi, half_length, half_width, *, jacobian, blur=None, warm=None, n_sub=4,
                   max_iter=30, robust=False, smear=None):
    """The ``+``'s centre from a fit of its whole image (module docstring).

    Parameters
    ----------
    g : ndarray (H, W) float
        Intensities of a window around the marker, paint brighter than the
        plate (a dark marker's image inverted) [DN].
    X, Y : ndarray (H, W) float
        Plate-frame coordinates of the same pixels' centres [m].
    centre : tuple of float
        First guess of the crossing point ``(x, y)`` [m] (within about a
        bar's width).
    phi : float
        First guess of the arms' orientation in the plate frame [rad].
    half_length, half_width : float
        First guesses of the arm half length and bar half width [m].
    jacobian : ndarray (2, 2)
        ``d(x, y)/d(u, v)`` of the pixel-to-plate map near the marker [m/px]:
        each pixel's footprint on the plate.
    blur : float, optional
        First guess of the blur's standard deviation [m].
    warm : dict, optional
        An earlier frame's result: its levels and gradient start this fit
        (its shape, ``phi``, ``half_length``, ``half_width`` and ``blur``,
        are the arguments'), and ``blur`` is then held, not fitted; with
        ``robust``, its ``weights`` start this fit's.
    n_sub : int
        Samples across a pixel along each axis [-].
    max_iter : int
        Iterations at most [-].
    robust : bool
        Leave other paint out: where the first fit leaves many pixels far
        beyond the noise, refitted with Tukey's biweight, iteratively
        reweighted (:func:`_robust_weights`, up to :data:`ROBUST_PASSES` times).
    smear : tuple of float, optional
        The plate's displacement ``(dx, dy)`` [m] while the shutter was open:
        each pixel's model is then its mean over the exposure (a box smear,
        :data:`SMEAR_STEP_PX` apart along it), and the centre is the
        marker's mid-exposure position.

    Returns
    -------
    dict or None
        ``x, y`` [m] and their standard errors ``x_stderr, y_stderr`` [m]
        (from the residual's scatter), ``phi`` [rad], ``half_length``,
        ``half_width`` [m], ``blur`` (standard deviation [m]), ``levels``
        ``(plate, paint)`` at the centre [DN], ``gradient`` (the plate level's
        change over ``half_length`` along x and y) [DN], ``contrast`` [DN], ``rms`` (residual [DN]),
        ``pixels`` used, ``masked`` (pixels of weight under ¼ left as other
        paint), ``own_masked`` (the share of those among the ``+``'s own pixels,
        inside it or within half a pixel of its outline), ``arm_masked`` (the
        largest such share on one arm beyond the crossing), ``robust_passes``
        (reweighted fits), ``weights`` (with ``robust`` where other paint
        was weighed: each pixel's offset from the centre [px] and square-root
        weight, for the next frame's ``warm``; else None),
        ``evaluations`` (of the model); None when the fit leaves the
        window or loses the marker (contrast ≤ 0, arm under a pixel).
    """
    J = np.asarray(jacobian, float).reshape(2, 2)
    pix = math.sqrt(abs(np.linalg.det(J)))
    L, w = float(half_length), float(half_width)
    # the pixels within the arms' reach (plus three pixels of blur and level)
    reach = L + 3.0 * pix
    sel = (np.abs(X - centre[0]) <= reach) & (np.abs(Y - centre[1]) <= reach)
    if sel.sum() < 30:
        return None
    gs = np.asarray(g, float)[sel]
    Xs, Ys = X[sel].astype(float), Y[sel].astype(float)
    o = (np.arange(n_sub) + 0.5) / n_sub - 0.5
    du, dv = (a.ravel() for a in np.meshgrid(o, o))
    xs = Xs[:, None] + J[0, 0] * du + J[0, 1] * dv
    ys = Ys[:, None] + J[1, 0] * du + J[1, 1] * dv
    xs, ys, n_t, margin = _smeared_samples(xs, ys, smear, pix)
    if warm is not None:
        (lo0, hi0), (gx0, gy0) = warm["levels"], warm["gradient"]
    else:
        lo0, hi0 = np.percentile(gs, (30, 99))
        gx0 = gy0 = 0.0
    s_start = 0.5 * pix if blur is None else float(blur)
    s0 = 0.6 * pix / n_sub
    p = np.array([centre[0], centre[1], phi, L, w, s_start**2, lo0, max(hi0, lo0 + 1.0), gx0, gy0])
    scale = np.array([pix, pix, 0.1, pix, pix, 0.1 * pix * pix, 10.0, 10.0, 10.0, 10.0])
    # the blur is the camera's: fitted from a first frame, then held (its variance is the one
    # parameter the image pins loosely, and its crawl would cost a frame's fit tens of steps)
    free = np.ones(p.size, np.bool_)
    free[5] = warm is None
    it = 0
    wt = np.ones(gs.size)
    Jinv = np.linalg.inv(J)
    carried = robust and warm is not None and warm.get("weights") is not None
    if carried:
        # the last frame's weights, about its centre, on this frame's pixels about the guess: other
        # paint on the plate moves with the marker (pixel offsets rounded: the weights are
        # estimated anew from there)
        wt = _carry(warm["weights"], Jinv, Xs - centre[0], Ys - centre[1])
        if smear is not None:
            # (a smeared frame's own edges fall elsewhere than the last frame's: its weights are
            # kept for other paint only, off the marker's smeared outline)
            wt[np.abs(_sdf_plus(*_marker_axes(Xs, Ys, p), L, w)) <= margin + pix] = 1.0
    passes = 0
    for rpass in range(1 + (ROBUST_PASSES if robust else 0)):
        before = p.copy()
        for _ in range(3):
            # a pixel no edge crosses (its centre more than half its diagonal, three blurs and a
            # pixel's margin from the '+' outline) is smooth: its centre is its mean (exact for the
            # plane levels); only pixels an edge crosses are sampled n x n
            ks = _samples_needed(Xs, Ys, p, pix, s0, n_sub, margin, n_t)
            start = p.copy()
            p, res, calls, A = _lm(p, gs, xs, ys, ks, L, s0, scale, max_iter, 1e-7, free, wt)
            it += calls
            # (no edge moved by more than the margin: the samples were where they were needed)
            moved = (math.hypot(p[0] - start[0], p[1] - start[1]) + abs(p[2] - start[2]) * p[3]
                     + abs(p[3] - start[3]) + abs(p[4] - start[4]))
            if moved <= 0.8 * pix:
                break
        if not robust or rpass == ROBUST_PASSES or not np.all(np.isfinite(p)):
            break
        if (rpass > 0 or carried) and (math.hypot(p[0] - before[0], p[1] - before[1]) < ROBUST_TOL * pix
                                       and abs(p[3] - before[3]) + abs(p[4] - before[4]) < ROBUST_TOL * pix):
            break   # (the reweighted fit moved the '+' by under ROBUST_TOL px: settled)
        first = rpass == 0 and not carried
        if first and math.sqrt(res @ res / res.size) > 3.0 * _image_noise(g):
            first = False   # (residuals three times the image's own noise: other paint, however much)
        new = _robust_weights(p, gs, xs, ys, Xs, Ys, pix, s0, n_sub, L, first=first, n_t=n_t, margin=margin)
        it += 1
        if new is None:
            break   # (no other paint)
        if float(np.mean(np.abs(new - wt))) < ROBUST_SAME:
            break   # (the weights this fit gives are those it was made with)
        wt = new
        passes += 1
    masked = int(np.count_nonzero(wt < 0.5))   # (weight wt² under ¼)
    own_masked = arm_masked = 0.0
    if passes or carried:
        # the '+''s own pixels (inside it or straddling its outline) the weights left out: a fit
        # that found another shape and left the marker's paint out as "other paint" leaves many;
        # one that took a T or an L (a box's edge meeting a bar) for it leaves out most of an arm
        u, v = _marker_axes(Xs, Ys, p)
        own = _sdf_plus(u, v, p[3], p[4]) <= 0.5 * pix
        out = wt < 0.5
        if own.any():
            own_masked = float(np.count_nonzero(own & out) / np.count_nonzero(own))
        # each arm past the crossing's square: 0, 1 along +u, -u; 2, 3 along +v, -v
        arm = np.where(np.abs(u) >= np.abs(v), np.where(u > 0, 0, 1), np.where(v > 0, 2, 3))
        arm[~own | (np.maximum(np.abs(u), np.abs(v)) <= p[4] + pix)] = -1
        for a in range(4):
            on = arm == a
            if on.any():
                arm_masked = max(arm_masked, float(np.count_nonzero(on & out) / np.count_nonzero(on)))
    cx, cy, ph, Lf, wf, q2, lo, hi, gx, gy = (float(v) for v in p)
    sf = math.sqrt(max(q2, 0.0))
    contrast = hi - lo
    if (not np.all(np.isfinite(p)) or contrast <= 0 or Lf < pix or wf <= 0 or wf > Lf
            or math.hypot(cx - centre[0], cy - centre[1]) > 0.5 * L):
        return None
    # (the weighted pixels' scatter: other paint given no weight counts as no pixel)
    n_eff = max(float((wt * wt).sum()), 1.0)
    dof = max(n_eff - p.size, 1.0)
    rms = float(math.sqrt(res @ res / n_eff))
    try:
        cov = np.linalg.inv(A) * (res @ res / dof)
        se = np.sqrt(np.abs(np.diag(cov))) * scale
    except np.linalg.LinAlgError:
        se = np.full(p.size, math.inf)
    weights = None
    if robust and (passes or carried):
        # kept for the next frame, about this centre in pixel offsets
        uv = np.rint((np.column_stack([Xs - cx, Ys - cy]) @ Jinv.T)).astype(np.int64)
        weights = (uv, wt.copy())
    return {"x": cx, "y": cy, "x_stderr": float(se[0]), "y_stderr": float(se[1]), "phi": ph,
            "half_length": Lf, "half_width": wf, "blur": abs(sf), "levels": (lo, hi), "gradient": (gx, gy),
            "contrast": contrast,
            "rms": rms, "pixels": int(gs.size), "masked": masked, "own_masked": own_masked, "arm_masked": arm_masked,
            "robust_passes": passes,
            "weights": weights,
            "evaluations": int(it)}


def _marker_axes(X, Y, p):
    """Plate points ``X, Y`` [m] in the axes of the '+' of parameters ``p`` (along and across its
    first bar, about its centre) [m]."""
    c, s = math.cos(p[2]), math.sin(p[2])
    dx, dy = X - p[0], Y - p[1]
    return dx * c + dy * s, -dx * s + dy * c


def _sdf_plus(x, y, L, w):
    """Signed distance [length of x, y] to a '+' of half length L and half width w (arms along x and y)."""
    ax, ay = np.abs(x), np.abs(y)

    def box(qx, qy):
        ox, oy = np.maximum(qx, 0.0), np.maximum(qy, 0.0)
        return np.hypot(ox, oy) + np.minimum(np.maximum(qx, qy), 0.0)

    return np.minimum(box(ax - L, ay - w), box(ax - w, ay - L))


def _image_noise(g):
    """An image window's own noise [DN], from neighbouring pixels' differences along its rows (the
    plate's flat parts dominate their median): other paint covering much of the window inflates a
    fit's residual scale, not this. ``inf`` where it cannot be told (a 1-D pixel list, a flat
    window: noise 0 is rounding, no measure)."""
    if np.ndim(g) != 2 or min(np.shape(g)) < 3:
        return math.inf
    noise = 1.4826 * float(np.median(np.abs(np.diff(np.asarray(g, float), axis=1)))) / math.sqrt(2.0)
    return noise if noise > 0 else math.inf


def _carry(weights, Jinv, dX, dY):
    """Square-root weights on pixels at plate offsets ``dX, dY`` [m] from the marker's centre, from an
    earlier frame's ``(pixel offsets, weights)`` (:func:`fit_plus_image` ``weights``) through the
    inverse pixel Jacobian ``Jinv`` [px/m]: nearest offset, 1 where it had none."""
    uv0, w0 = weights
    lo = uv0.min(0)
    shape = uv0.max(0) - lo + 1
    grid = np.ones((int(shape[0]), int(shape[1])))
    grid[uv0[:, 0] - lo[0], uv0[:, 1] - lo[1]] = w0
    uv = np.rint(np.column_stack([dX, dY]) @ Jinv.T).astype(np.int64) - lo
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < shape[0]) & (uv[:, 1] >= 0) & (uv[:, 1] < shape[1])
    out = np.ones(dX.size)
    out[inside] = grid[uv[inside, 0], uv[inside, 1]]
    return out


def _robust_weights(p, gs, xs, ys, Xs, Ys, pix, s0, n_sub, L0, first=False, n_t=1, margin=0.0):
    """Square-root weights of the pixels [-] that leave other paint out (Tukey's biweight), or None
    where the ``first`` fit's residuals show none.

    Other paint (a ring, a box, a line touching the marker, an occluder) is where the fitted
    ``+`` of parameters ``p`` leaves residuals far beyond the noise. The residuals' scale is their
    median absolute deviation about their median, σ = 1.4826 MAD (other paint covering under
    half the window does not move it; floored at the rounding's 1/√12 code and 0.5 % of the
    contrast), and a pixel's weight is Tukey's biweight
    ``(1 - (r / c)²)²`` for ``|r| < c = 4.685 σ`` (95 % efficient on Gaussian noise), else 0;
    iterated, σ shrinks to the noise as the fit leaves the paint. A first fit with under
    :data:`OTHER_PAINT_SHARE` of its pixels beyond 4.685 σ (Gaussian noise puts 3e-6 there) is
    left as it is (``first``; the caller also reweighs a fit whose residual is three times the
    image's own noise: paint covering much of the window inflates σ). ``n_t``, ``margin``: of
    :func:`_smeared_samples`.
    """
    ks = _samples_needed(Xs, Ys, p, pix, s0, n_sub, margin, n_t)
    m, _ = _model(p, xs, ys, ks, L0, s0, False)
    r = gs - m
    r = r - float(np.median(r))
    # (floored: an image with under half a code of noise, or a flat compressed plate, has a median
    # residual of rounding alone, and the marker's own edges, where the model is a little off, would
    # weigh nothing: the rounding's 1/√12 code and half a percent of the contrast)
    sig = max(1.4826 * float(np.median(np.abs(r))), 1.0 / math.sqrt(12.0), 0.005 * abs(float(p[7] - p[6])))
    if not np.isfinite(sig):
        return None
    c = 4.685 * sig
    out = np.abs(r) >= c
    if first and np.count_nonzero(out) < OTHER_PAINT_SHARE * r.size:
        return None
    u = np.minimum(np.abs(r) / c, 1.0)
    return 1.0 - u * u      # (the biweight's square root)


def _samples_needed(X, Y, p, pix, s0, n_sub, margin=0.0, n_t=1):
    """Samples per pixel [-]: ``n_sub²`` where an edge of the '+' of parameters ``p`` may cross the
    pixel (within half its diagonal, three blurs, a pixel and ``margin`` [m] of the outline), else 1;
    each times ``n_t`` (:func:`_smeared_samples`: the exposure's instants)."""
    L, w, q2 = p[3:6]
    d = np.abs(_sdf_plus(*_marker_axes(X, Y, p), L, w))
    se = math.sqrt(max(q2 + s0 * s0, 0.25 * s0 * s0))
    return np.where(d <= (0.71 + 1.0) * pix + 3 * se + margin, n_sub * n_sub * n_t, n_t).astype(np.int64)


#: spacing of a smeared model's samples along the smear [px] (:func:`_smeared_samples`): a box smear
#: sampled every half pixel, its mean's error far below the noise on edges blurred by half a pixel
SMEAR_STEP_PX = 0.5
#: samples along a smear at most [-] (8 px of smear at the step)
SMEAR_SAMPLES = 17


def _smeared_samples(xs, ys, smear, pix):
    """Pixel samples ``xs, ys`` (N, K) [m] spread along a smear ``(dx, dy)`` [m] (None: as they are).

    Each sample becomes ``n_t`` samples at offsets ``(j + ½)/n_t - ½`` of the smear, sample-major
    (a pixel's first ``n_t`` are its first sample's, so a smooth pixel's one sample is averaged
    over the exposure too). Returns ``(xs, ys, n_t, margin)``: ``margin`` [m] the reach the
    smear adds to an edge (half its length)."""
    if smear is None:
        return xs, ys, 1, 0.0
    sx, sy = float(smear[0]), float(smear[1])
    sl = math.hypot(sx, sy)
    n_t = int(min(SMEAR_SAMPLES, max(2, math.ceil(sl / (SMEAR_STEP_PX * pix)) + 1)))
    ot = (np.arange(n_t) + 0.5) / n_t - 0.5
    N, K = xs.shape
    xs = (xs[:, :, None] + sx * ot[None, None, :]).reshape(N, K * n_t)
    ys = (ys[:, :, None] + sy * ot[None, None, :]).reshape(N, K * n_t)
    return np.ascontiguousarray(xs), np.ascontiguousarray(ys), n_t, 0.5 * sl


def verify_small_plus(img, u, v, half_length, *, noise, n_sub=2, max_iter=20):
    """Is the blob about pixel ``(u, v)`` a small ``+``? The image fit of a ``+`` from there.

    Parameters
    ----------
    img : ndarray (H, W) float
        The image, paint brighter than the plate (a dark polarity inverted) [DN],
        not smoothed.
    u, v : float
        The blob's centre [px] (column, row).
    half_length : float
        First guess of the arm half length [px] (from the blob's box).
    noise : float
        The image's noise [DN] (standard deviation).
    n_sub, max_iter : int
        As :func:`fit_plus_image` (two samples a pixel suffice to decide).

    Returns
    -------
    tuple or None
        ``(u, v, half_length, half_width, angle, score)`` [px, px, px, px, rad, -]
        with ``angle`` the arms' orientation in the image (v down), and
        ``score`` the band intersection over union of the image's paint
        (above the fitted mid level) with the fitted ``+`` (the detector's
        score, :mod:`shoerig.vision.detect`), or None when the fit finds no
        ``+``: no contrast above 4 noise, bars wider than 0.3 of the arm
        (a disc, a square, a blob) or under a tenth of a pixel, an arm under
        3 px, or a residual above 3 noise and a tenth of the contrast (another
        shape).
    """
    H, W = img.shape
    R = int(math.ceil(1.5 * half_length + 4))
    i0, i1 = max(0, int(v) - R), min(H, int(v) + R + 1)
    j0, j1 = max(0, int(u) - R), min(W, int(u) + R + 1)
    if i1 - i0 < 7 or j1 - j0 < 7:
        return None
    vv, uu = np.mgrid[i0:i1, j0:j1].astype(float)
    g = np.asarray(img[i0:i1, j0:j1], float)
    best = None
    for phi0 in (0.0, 0.3, -0.3):
        # (plate frame = image columns and rows; the fit's phi turns +u towards +v)
        f = fit_plus_image(g, uu, vv, (float(u), float(v)), phi0, float(half_length), 0.15 * half_length,
                           jacobian=np.eye(2), n_sub=n_sub, max_iter=max_iter)
        if f is not None and (best is None or f["rms"] < best["rms"]):
            best = f
    f = best
    if f is None:
        return None
    L, w = f["half_length"], f["half_width"]
    if (f["contrast"] < 4 * noise or w > 0.3 * L or w < 0.1 or L < 3.0
            or f["rms"] > max(3 * noise, 0.1 * f["contrast"])):
        return None
    ang = (f["phi"] + math.pi / 4) % (math.pi / 2) - math.pi / 4
    # the detector's score: paint above the fitted mid level against the ideal '+' within a band
    c, s = math.cos(ang), math.sin(ang)
    du, dv = uu - f["x"], vv - f["y"]
    a, b = np.abs(c * du + s * dv), np.abs(-s * du + c * dv)
    d = np.minimum(np.maximum(a - L, b - w), np.maximum(a - w, b - L))   # (inside: ≤ 0)
    paint = g > 0.5 * (f["levels"][0] + f["levels"][1])
    ideal = d <= 0
    m = paint & (d <= max(1.5, w))
    union = np.count_nonzero(m | ideal)
    score = np.count_nonzero(m & ideal) / union if union else 0.0
    # (v down in the image: the angle's sign as the detector's MarkerCandidate)
    return f["x"], f["y"], L, w, ang, float(score)

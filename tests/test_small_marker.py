"""A small ``+`` (arms of a few pixels) measured and recognised from its whole image.

The frames here are drawn by code independent of the virtual rig's renderer:
shapes painted on a grid 16 times finer than the pixels, blurred there by a
Gaussian (the optics) and averaged over each pixel (its area), plus seeded
Gaussian noise.
"""

import math

import cv2
import numpy as np
import pytest

from shoerig.vision.small import fit_plus_image, verify_small_plus

PIX = 2.2e-4   # the paper's scale [m/px]
SUB = 16       # sub-samples a pixel along each axis


def _draw(inside, size=40, blur_px=0.6, lo=60.0, hi=200.0, noise=1.0, seed=0):
    """An image of the shape ``inside(u, v)`` (u, v in px, a boolean array) [DN]."""
    o = (np.arange(size * SUB) + 0.5) / SUB - 0.5
    u, v = np.meshgrid(o, o)
    fine = np.where(inside(u, v), hi, lo).astype(np.float32)
    if blur_px > 0:
        fine = cv2.GaussianBlur(fine, (0, 0), blur_px * SUB)
    img = fine.reshape(size, SUB, size, SUB).mean(axis=(1, 3))
    return img + noise * np.random.default_rng(seed).standard_normal(img.shape)


def _plus(cu, cv, L, w, tilt):
    def inside(u, v):
        c, s = math.cos(tilt), math.sin(tilt)
        a, b = np.abs(c * (u - cu) + s * (v - cv)), np.abs(-s * (u - cu) + c * (v - cv))
        return ((a <= L) & (b <= w)) | ((a <= w) & (b <= L))
    return inside


@pytest.mark.parametrize("L,w,blur_px", [(5.0, 1.0, 0.0), (5.0, 1.0, 0.8), (7.0, 0.8, 0.5), (4.0, 1.2, 0.6)])
def test_a_small_plus_is_measured_from_its_image(L, w, blur_px):
    rng = np.random.default_rng(7)
    errs = []
    for k in range(8):
        cu, cv = 20 + rng.uniform(-0.5, 0.5), 20 + rng.uniform(-0.5, 0.5)
        tilt = rng.uniform(-0.5, 0.5)
        img = _draw(_plus(cu, cv, L, w, tilt), blur_px=blur_px, seed=k)
        vv, uu = np.mgrid[0:40, 0:40].astype(float)
        # the plate frame: x along the columns, y up (rows down), PIX a pixel
        X, Y = uu * PIX, -vv * PIX
        J = np.array([[PIX, 0.0], [0.0, -PIX]])
        start = ((cu + rng.uniform(-1, 1)) * PIX, -(cv + rng.uniform(-1, 1)) * PIX)
        f = fit_plus_image(img, X, Y, start, -tilt + rng.uniform(-0.1, 0.1), L * PIX * 1.1, w * PIX * 0.8,
                           jacobian=J)
        assert f is not None
        errs.append((f["x"] / PIX - cu, -f["y"] / PIX - cv))
        assert f["half_length"] / PIX == pytest.approx(L, abs=0.1)   # the arm: to a fiftieth of it
    e = np.array(errs)
    # 1 DN of noise on a 140 DN step: the fit's own standard error is 0.002-0.004 px and the
    # scatter measured 0.004-0.0065 px (the samples' kernel is not the pixel's box); 0.012 px
    # (2.6 µm at the paper's scale) is twice the worst
    assert np.sqrt((e ** 2).sum(1).mean()) < 0.012


def test_the_standard_error_is_the_scatter():
    # the fit's standard error against the scatter of repeated noisy frames of one '+'
    vv, uu = np.mgrid[0:40, 0:40].astype(float)
    X, Y, J = uu * PIX, -vv * PIX, np.array([[PIX, 0.0], [0.0, -PIX]])
    xs, ses = [], []
    for k in range(30):
        img = _draw(_plus(20.3, 19.8, 5.0, 1.0, 0.2), blur_px=0.6, noise=3.0, seed=100 + k)
        f = fit_plus_image(img, X, Y, (20.3 * PIX, -19.8 * PIX), -0.2, 5 * PIX, PIX, jacobian=J)
        xs.append(f["x"])
        ses.append(f["x_stderr"])
    # 30 frames: the sample standard deviation is within ±26 % of the truth at 2σ
    assert np.std(xs, ddof=1) == pytest.approx(np.mean(ses), rel=0.35)


def _shapes():
    c = 20.2

    def disc(u, v):
        return np.hypot(u - c, v - c) <= 5

    def square(u, v):
        return (np.abs(u - c) <= 4) & (np.abs(v - c) <= 4)

    def tee(u, v):
        top = (np.abs(u - c) <= 5) & (np.abs(v - (c - 4)) <= 1)
        return top | ((np.abs(u - c) <= 1) & (v >= c - 5) & (v <= c + 5))

    def ell(u, v):
        foot = (u >= c - 1) & (u <= c + 8) & (np.abs(v - c) <= 1)
        return foot | ((np.abs(u - c) <= 1) & (v >= c - 8) & (v <= c + 1))

    def ring(u, v):
        r = np.hypot(u - c, v - c)
        return (r >= 3.5) & (r <= 5.5)

    return {"disc": disc, "square": square, "T": tee, "L": ell, "ring": ring}


@pytest.mark.parametrize("name", list(_shapes()))
def test_other_small_paint_is_no_plus(name):
    img = _draw(_shapes()[name], blur_px=0.6, noise=1.0)
    assert verify_small_plus(img, 20.2, 20.2, 5.0, noise=1.0) is None


def test_a_small_plus_is_recognised():
    img = _draw(_plus(20.2, 19.7, 5.0, 1.0, 0.3), blur_px=0.6, noise=1.0)
    got = verify_small_plus(img, 20.0, 20.0, 5.5, noise=1.0)
    assert got is not None
    u, v, L, w, ang, score = got
    assert (u, v) == pytest.approx((20.2, 19.7), abs=0.05)    # a detection: to a twentieth of a pixel
    assert L == pytest.approx(5.0, abs=0.2) and w == pytest.approx(1.0, abs=0.2)
    # the detector's angle: a '+' turned by +0.3 rad in (u, v) (v down) has angle +0.3
    assert ang == pytest.approx(0.3, abs=0.02)
    assert score >= 0.62                                          # the detector's MIN_SCORE


def test_a_small_plus_is_found_among_small_paint():
    from shoerig.vision.detect import find_candidates, select_marker

    sh = _shapes()
    parts = [_plus(40.3, 39.6, 5.0, 1.0, -0.2)]
    for name, (du, dv) in (("disc", (-25, -25)), ("square", (25, -25)), ("T", (-25, 25)), ("ring", (25, 25))):
        parts.append(lambda u, v, f=sh[name], du=du, dv=dv: f(u - du - 20, v - dv - 20))
    img = _draw(lambda u, v: np.any([p(u, v) for p in parts], axis=0), size=80, noise=1.5, seed=3)
    c = select_marker(find_candidates(np.clip(np.rint(img), 0, 255).astype(np.uint8)))
    assert c is not None
    assert (c.u, c.v) == pytest.approx((40.3, 39.6), abs=0.1)   # the '+' (a tenth of a pixel: a detection)
    assert c.half_length == pytest.approx(5.0, abs=0.3)


def _ring(cu, cv, R, t):
    def inside(u, v):
        return np.abs(np.hypot(u - cu, v - cv) - R) <= t
    return inside


@pytest.mark.parametrize("L,w,other", [(14.0, 0.6, "ring"), (16.0, 0.65, "box"), (20.0, 1.2, "ring and box")])
def test_other_paint_is_weighed_out_of_the_image_fit(L, w, other):
    """A thin '+' with a ring of its bars' width crossing its arms and/or a box at its arm tips (drawn
    here, off-centre by a pixel or two so that its pull does not cancel): the robust fit measures the
    centre within the issue's bar; where a box is drawn, the plain least-squares fit is pulled
    beyond that (the drawn paint matters)."""
    rng = np.random.default_rng(11)
    size = int(2 * L + 16)
    vv, uu = np.mgrid[0:size, 0:size].astype(float)
    X, Y = uu * PIX, -vv * PIX
    J = np.array([[PIX, 0.0], [0.0, -PIX]])
    errs, plain = [], []
    for k in range(6):
        cu, cv = size / 2 + rng.uniform(-0.5, 0.5), size / 2 + rng.uniform(-0.5, 0.5)
        tilt = rng.uniform(-0.3, 0.3)
        plus = _plus(cu, cv, L, w, tilt)
        # (the other paint about a point 1.5 px off the crossing: a ring painted off-centre)
        ou, ov = cu + 1.5, cv - 1.0
        shapes = [plus]
        if "ring" in other:
            shapes.append(_ring(ou, ov, 0.7 * L, w))
        if "box" in other:
            # (a box of the bars' width whose inside touches the arm tips, blurred into them)
            B = L + w + 0.5
            shapes.append(lambda u, v, ou=ou, ov=ov, B=B: np.abs(np.maximum(np.abs(u - ou), np.abs(v - ov)) - B) <= w)
        img = _draw(lambda u, v: np.any([s(u, v) for s in shapes], axis=0), size=size, blur_px=0.5, seed=k)
        start = ((cu + 0.3) * PIX, -(cv - 0.3) * PIX)
        for robust, out in ((True, errs), (False, plain)):
            f = fit_plus_image(img, X, Y, start, -tilt, L * PIX, w * PIX, jacobian=J, robust=robust)
            out.append(np.inf if f is None else math.hypot(f["x"] / PIX - cu, -f["y"] / PIX - cv))
        assert f is not None
    # within the 5 µm bar at 0.22 mm/px (0.023 px), with a margin: 0.02 px. Measured: 0.001-0.007
    # px with a ring or a box (the clean plate's scatter, 0.004-0.0065 px at 1 DN of noise), 0.003-0.016
    # px with both (their rims, a third of the window, weigh in)
    assert max(errs) <= 0.02
    if "box" in other:
        # least squares is pulled by the box's off-centre paint further than that (so the drawn paint
        # matters: measured 0.01-0.07 px); a ring of the bars' width pulls it by about as much as noise
        assert np.median(plain) > 0.012


def test_a_clean_rounded_image_keeps_its_own_edges():
    """Integer codes with no noise (a flat compressed plate): the residuals' median absolute deviation is
    the rounding's alone, and unfloored it weighed out the marker's own edges (the fit then refused
    every frame: own_masked 0.50-0.74). Floored at 1/√12 code and 0.5 % of the contrast."""
    vv, uu = np.mgrid[0:40, 0:40].astype(float)
    X, Y = uu * PIX, -vv * PIX
    J = np.array([[PIX, 0.0], [0.0, -PIX]])
    for k in range(5):
        rng = np.random.default_rng(k)
        cu, cv = 20 + rng.uniform(-0.5, 0.5), 20 + rng.uniform(-0.5, 0.5)
        img = np.round(_draw(_plus(cu, cv, 6.0, 0.4, 0.1), blur_px=0.5, noise=0.0))
        f = fit_plus_image(img, X, Y, (cu * PIX, -cv * PIX), -0.1, 6 * PIX, 0.4 * PIX, jacobian=J, robust=True)
        assert f is not None
        assert f["own_masked"] <= 0.3        # track._measure_small's MAX_OWN_MASKED: the frame is kept
        # rounding to a code on a 140 DN step moves the centre by a few thousandths of a pixel
        assert math.hypot(f["x"] / PIX - cu, -f["y"] / PIX - cv) < 0.02


def _smeared(cu, cv, L, w, tilt, du, dv, n=25, noise=1.0, seed=0, **kw):
    """The ``+`` moved by (du, dv) px while the shutter was open: the mean of ``n`` instants (a box
    smear), centred on (cu, cv) at mid-exposure, plus noise."""
    img = np.mean([_draw(_plus(cu + a * du, cv + a * dv, L, w, tilt), noise=0.0, **kw)
                   for a in (np.arange(n) + 0.5) / n - 0.5], axis=0)
    return img + noise * np.random.default_rng(seed).standard_normal(img.shape)


@pytest.mark.parametrize("L,w,smear_px", [(10.0, 1.2, 6.0), (9.0, 0.9, 4.0), (12.0, 1.0, 8.0)])
def test_a_smeared_thin_plus_is_measured_at_mid_exposure(L, w, smear_px):
    """A thin-barred '+' (bars of 2-2.4 px) the plate moved by 4-8 px across its arm while the
    shutter was open: the image fit with the smear modelled measures its mid-exposure centre, to
    the noise; the still model, fitted to the same image (its blur free), does not."""
    rng = np.random.default_rng(11)
    vv, uu = np.mgrid[0:40, 0:40].astype(float)
    X, Y = uu * PIX, -vv * PIX
    J = np.array([[PIX, 0.0], [0.0, -PIX]])
    errs, still, smear_rms = [], [], []
    for k in range(4):
        cu, cv = 20 + rng.uniform(-0.5, 0.5), 20 + rng.uniform(-0.5, 0.5)
        tilt = rng.uniform(-0.2, 0.2)
        img = _smeared(cu, cv, L, w, tilt, 0.0, smear_px, seed=k, size=40, blur_px=0.5)
        start = (cu * PIX, -cv * PIX)
        f = fit_plus_image(img, X, Y, start, -tilt, L * PIX, w * PIX, jacobian=J, robust=True,
                           smear=(0.0, -smear_px * PIX))
        assert f is not None
        errs.append(math.hypot(f["x"] / PIX - cu, -f["y"] / PIX - cv))
        smear_rms.append(f["rms"])
        s = fit_plus_image(img, X, Y, start, -tilt, L * PIX, w * PIX, jacobian=J, robust=True)
        still.append(math.inf if s is None else math.hypot(s["x"] / PIX - cu, -s["y"] / PIX - cv))
    # 1 DN of noise on a 140 DN step smeared over 4-8 px: measured 0.0006-0.0156 px; 0.03 px (7 µm
    # at the paper's scale) allows the box smear's 25 instants against the model's half-pixel steps
    assert max(errs) < 0.03
    # the residual is the noise (1 DN; measured 0.96-1.03): 1.3 allows the sampling's residue
    assert max(smear_rms) < 1.3
    # the still model, its blur free, is 0.015-0.18 px off (worst 0.063-0.178 px): ten times worse
    # at its worst; three times allows the seeds
    assert max(still) > 3 * max(errs)


def test_the_image_model_skips_only_bars_that_contribute_nothing():
    """``small._model`` leaves out the erf pairs of a bar a sample is far from: the pixel values
    and the Jacobian are those of the full formula (every pair evaluated), here in Python."""
    import math

    from shoerig.vision.small import _model, _pair

    rng = np.random.default_rng(11)
    L0, s0 = 0.004, 2e-5
    p = np.array([1e-4, -2e-4, 0.3, 0.004, 3e-4, 4e-9, 40.0, 180.0, 1.5, -2.0])
    N, K = 300, 4
    xs = rng.uniform(-0.006, 0.006, (N, K))          # samples on, beside and far from the bars
    ys = rng.uniform(-0.006, 0.006, (N, K))
    ks = rng.integers(1, K + 1, N).astype(np.int64)
    out, J = _model(p, xs, ys, ks, L0, s0, True)
    cx, cy, phi, L, w, q2, lo, hi, gx, gy = p
    c, sn = math.cos(phi), math.sin(phi)
    se = math.sqrt(max(q2 + s0 * s0, 0.25 * s0 * s0))
    r = 1.0 / (math.sqrt(2.0) * se)
    dr_ds = -r / (2.0 * se * se)
    amp = hi - lo
    skipped = 0
    for i in range(N):
        acc, jm = 0.0, np.zeros(10)
        for k in range(ks[i]):
            dx, dy = xs[i, k] - cx, ys[i, k] - cy
            u, v = dx * c + dy * sn, -dx * sn + dy * c
            Pl, Pl_u, Pl_a, Pl_r = _pair(u, L, r)
            Pw, Pw_u, Pw_a, Pw_r = _pair(u, w, r)
            Ql, Ql_v, Ql_b, Ql_r = _pair(v, L, r)
            Qw, Qw_v, Qw_b, Qw_r = _pair(v, w, r)
            skipped += (Pw == 0.0) or (Qw == 0.0)
            M = 0.25 * (Pl * Qw + Pw * Ql - Pw * Qw)
            M_u = 0.25 * (Pl_u * Qw + Pw_u * Ql - Pw_u * Qw)
            M_v = 0.25 * (Pl * Qw_v + Pw * Ql_v - Pw * Qw_v)
            M_L = 0.25 * (Pl_a * Qw + Pw * Ql_b)
            M_w = 0.25 * (Pl * Qw_b + Pw_a * Ql - Pw_a * Qw - Pw * Qw_b)
            M_r = 0.25 * (Pl_r * Qw + Pl * Qw_r + Pw_r * Ql + Pw * Ql_r - Pw_r * Qw - Pw * Qw_r)
            acc += lo + gx * dx / L0 + gy * dy / L0 + amp * M
            jm += [amp * (-c * M_u + sn * M_v) - gx / L0, amp * (-sn * M_u - c * M_v) - gy / L0,
                   amp * (v * M_u - u * M_v), amp * M_L, amp * M_w, amp * M_r * dr_ds, 1.0 - M, M,
                   dx / L0, dy / L0]
        assert out[i] == acc / ks[i]                    # bit for bit: the skipped terms are exact zeros
        assert np.array_equal(J[i], jm / ks[i])
    assert skipped > 0.5 * ks.sum()                      # (most samples were off a bar: the test saw the skip)

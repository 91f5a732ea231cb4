"""The camera's own motion, measured on the scenery that does not move.

A camera on a tripod beside a rig shakes (the floor, the load hanger's
release, a fan); a few tenths of a pixel at the paper's 0.22 mm/px is tens of
micrometres, the size of what the identification tests for, and it is not
white: it follows the mount's own slow motion. Everything in view that is
fixed to the rig (its frame, brackets, bolt heads, the background) moves in
the image by the camera's motion only, and the plate's true motion is the
marker's image motion less that.

:class:`SceneryShift` cuts a reference frame into tiles and keeps, in each,
the pixels of the strongest gradient. For every frame it fits each tile's
pixels as the reference shifted by ``s`` (a Lucas–Kanade step, linear in
the shift, then one more about it from bilinear samples), with its own gain
and offset (flicker, auto-exposure): ``I(p) ≈ a·R(p − s) + b``.
:func:`camera_motion` then decides, over the whole record, which tiles are
scenery: those that fit in nearly every frame (a tile on the moving plate
does not while the plate moves: its content leaves it) and whose shifts
follow the tiles' common motion to within a few times the best tiles' own
scatter (a tile on a plate that creeps, or on a swinging hanger, does not).
The camera's motion is their mean shift, and it is used only where it is
there — larger than its own standard error several times over and than
0.02 px (4 µm at 0.22 mm/px, under the 5 µm the tracker is held to).

Which tiles may be scenery is decided across a campaign's records
(:func:`scenery_tiles`): within one record, a view that is all plate moving
slowly cannot be told from a camera that moves. So the correction is made
only in a campaign (:func:`shoerig.pipeline.track_campaign`): each record's
motion is measured from its own first frame, and that frame's pose from the
first record's (:attr:`SceneryTiles.poses`), so that a record's mean pose is
the campaign's too; a video tracked alone is not corrected.
Shifts of more than :data:`MAX_SHIFT_PX` are not followed.

Pure functions on arrays; pixels ``(u, v)`` = (column, row).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = ["SceneryShift", "CameraMotion", "SceneryTiles", "camera_motion", "scenery_tiles", "MAX_SHIFT_PX",
           "MIN_MOTION_PX"]

#: tiles across and down the frame [-]
TILES = (8, 6)
#: pixels kept per tile (its strongest gradients) [-]
POINTS = 300
#: a step's change of the median tile's shift [px] beyond which another is taken about it
SECOND_STEP_PX = 0.04
#: most steps a frame [-]
STEPS = 4
#: largest shift followed [px]: a tile fitted further off has other content in it
MAX_SHIFT_PX = 2.0
#: camera motion below which no correction is made [px]: 4 µm at 0.22 mm/px
MIN_MOTION_PX = 0.02
#: share of frames [-] in which a scenery tile must fit
MIN_VALID = 0.9
#: fewest scenery tiles that make a measurement [-]
MIN_TILES = 3
#: largest standard error of a tile's shift per grey level of noise [px/DN]: 0.04 px at 2 DN (a
#: tile of faint texture is moved 0.3-0.6 px by noise alone, and the steps walk on it)
MAX_SHIFT_PER_DN = 0.02
#: least scatter [px] a tile's shift is credited with (its weight's floor)
DEV_FLOOR_PX = 0.01
#: two tiles move together when their shifts differ by no more than this along either axis, in the
#: median frame [px]: scenery tiles of an 8-bit camera at 2-3 DN of noise agree to 0.02-0.09 px
AGREE_PX = 0.1


@njit(cache=True, nogil=True)
def _sample(img, x, y):
    """Bilinear sample of ``img`` at (x, y) [px], clamped inside."""
    h, w = img.shape
    x = min(max(x, 0.0), w - 1.001)
    y = min(max(y, 0.0), h - 1.001)
    i, j = int(y), int(x)
    fy, fx = y - i, x - j
    return ((img[i, j] * (1 - fx) + img[i, j + 1] * fx) * (1 - fy)
            + (img[i + 1, j] * (1 - fx) + img[i + 1, j + 1] * fx) * fy)


@njit(cache=True, nogil=True)
def _tile_fits(img, xs, ys, pinv, design, start, out):
    """Each tile's ``(a, sx, sy, b, rms)`` in ``out`` (n_tiles, 5) from the frame ``img``.

    ``xs, ys`` (n_tiles, n) are the tiles' pixels, ``pinv`` (n_tiles, 4, n) the
    pseudo-inverses of their design ``[R, -Rx, -Ry, 1]`` (``design``, n_tiles ×
    n × 4) and ``start`` (n_tiles, 2) [px] the shift about which the frame is
    sampled; ``rms`` is the linear model's residual [image units].
    """
    nt, n = xs.shape
    vals = np.empty(n)
    c = np.empty(4)
    for t in range(nt):
        sx, sy = start[t, 0], start[t, 1]
        if sx == 0.0 and sy == 0.0:   # (the first step: the pixels themselves)
            for k in range(n):
                vals[k] = img[int(ys[t, k]), int(xs[t, k])]
        else:
            for k in range(n):
                vals[k] = _sample(img, xs[t, k] + sx, ys[t, k] + sy)
        for r in range(4):
            acc = 0.0
            for k in range(n):
                acc += pinv[t, r, k] * vals[k]
            c[r] = acc
        acc = 0.0
        for k in range(n):
            e = vals[k] - (design[t, k, 0] * c[0] + design[t, k, 1] * c[1] + design[t, k, 2] * c[2] + c[3])
            acc += e * e
        a = c[0]
        out[t, 0] = a
        if abs(a) > 1e-9:
            out[t, 1] = sx + c[1] / a
            out[t, 2] = sy + c[2] / a
        else:
            out[t, 1] = np.nan
            out[t, 2] = np.nan
        out[t, 3] = c[3]
        out[t, 4] = math.sqrt(acc / n)


class SceneryShift:
    """Per-tile shifts of frames against a reference frame (module docstring).

    Parameters
    ----------
    reference : ndarray (H, W)
        The reference frame (8- or 16-bit grey).
    tiles : tuple of int
        Tiles across and down [-].
    points : int
        Pixels kept per tile [-].
    only : set of int, optional
        The grid places to keep (:func:`scenery_tiles`); default all.

    Attributes
    ----------
    centres : ndarray (n_tiles, 2)
        Each tile's centre [px].
    ids : ndarray of int
        Each tile's place in the grid (row-major), the same for every frame of a size.
    """

    def __init__(self, reference, tiles=TILES, points=POINTS, only=None):
        # (a noisy gradient dilutes each step's shift, a regression on a noisy regressor: 20-30 % on
        # smooth texture at 2 DN of noise; the steps below take what is left. Smoothing reference and
        # frames alike did better on smooth texture and worse on footage with low-frequency noise:
        # the independent campaign c6, 11 µm against 6)
        ref = np.asarray(reference, dtype=np.float32)
        h, w = ref.shape
        gy, gx = np.gradient(ref)
        mag = gx * gx + gy * gy
        nx, ny = tiles
        xs, ys, pin, rv, cen, ids = [], [], [], [], [], []
        for j in range(ny):
            for i in range(nx):
                if only is not None and j * nx + i not in only:
                    continue
                y0, y1 = 2 + j * (h - 4) // ny, 2 + (j + 1) * (h - 4) // ny
                x0, x1 = 2 + i * (w - 4) // nx, 2 + (i + 1) * (w - 4) // nx
                m = mag[y0:y1, x0:x1].ravel()
                if m.size < 4 * points:
                    continue
                idx = np.argpartition(m, -points)[-points:]
                # a tile of flat paint has no edge to follow: its strongest gradients are noise
                if float(np.median(m[idx])) < 1e-6:
                    continue
                vv, uu = np.divmod(idx, x1 - x0)
                vv, uu = vv + y0, uu + x0
                A = np.column_stack([ref[vv, uu], -gx[vv, uu], -gy[vv, uu], np.ones(points)]).astype(np.float64)
                u_, sv, vt = np.linalg.svd(A, full_matrices=False)
                if not (np.all(np.isfinite(sv)) and sv[-1] > 1e-8 * sv[0]):
                    continue   # (no two directions of edge: a shift along the one there is not measured)
                P = (vt.T / sv) @ u_.T
                if math.hypot(float(np.linalg.norm(P[1])), float(np.linalg.norm(P[2]))) > MAX_SHIFT_PER_DN:
                    continue   # (edges too faint: a grey level of noise moves its shift too far)
                xs.append(uu.astype(np.float64))
                ys.append(vv.astype(np.float64))
                pin.append(P)
                rv.append(A)
                cen.append(((x0 + x1) / 2, (y0 + y1) / 2))
                ids.append(j * nx + i)
        self.n = len(xs)
        self.xs = np.array(xs).reshape(self.n, points)
        self.ys = np.array(ys).reshape(self.n, points)
        self.pinv = np.array(pin).reshape(self.n, 4, points)
        self.design = np.ascontiguousarray(np.array(rv).reshape(self.n, points, 4))
        self._zero = np.zeros((self.n, 2))
        self.centres = np.array(cen, dtype=float).reshape(self.n, 2)
        self.ids = np.array(ids, dtype=int)

    def update(self, frame, tol=None, steps=None):
        """Each tile's ``(sx, sy, rms, ok)`` for one frame: shift [px], rms residual, fitted.

        ``tol`` [px] and ``steps`` [-]: the median tile's change under which, or the number of
        steps after which, the steps stop (default :data:`SECOND_STEP_PX`, :data:`STEPS`).

        Returns an (n_tiles, 4) array; ``sx, sy`` NaN where the tile's fit
        fails (a gain off by more than a factor two, a shift past
        :data:`MAX_SHIFT_PX`).
        """
        out = np.full((self.n, 4), np.nan)
        if self.n == 0:
            return out
        img = np.ascontiguousarray(frame)
        fit = np.empty((self.n, 5))
        _tile_fits(img, self.xs, self.ys, self.pinv, self.design, self._zero, fit)
        prev = np.zeros((self.n, 2))
        tol = SECOND_STEP_PX if tol is None else tol
        for _ in range((STEPS if steps is None else steps) - 1):
            s0 = np.where(np.isfinite(fit[:, 1:3]), np.clip(fit[:, 1:3], -MAX_SHIFT_PX, MAX_SHIFT_PX), 0.0)
            step = np.abs(s0 - prev).max(axis=1)[np.hypot(s0[:, 0], s0[:, 1]) < MAX_SHIFT_PX]
            # (until most tiles have converged: one on the moving plate may never)
            if not step.size or float(np.median(step)) <= tol:
                break
            # another step about the estimate (the linear step's error is second order in the shift,
            # and it falls short by the gradients' dilution: each step takes a share of what is left)
            _tile_fits(img, self.xs, self.ys, self.pinv, self.design, np.ascontiguousarray(s0), fit)
            prev = s0
        sx, sy = fit[:, 1], fit[:, 2]
        a, rms = fit[:, 0], fit[:, 4]
        ok = (np.isfinite(sx) & np.isfinite(sy) & (a > 0.5) & (a < 2.0)
              & (np.hypot(sx, sy) <= MAX_SHIFT_PX))
        out[:, 0] = np.where(ok, sx, np.nan)
        out[:, 1] = np.where(ok, sy, np.nan)
        out[:, 2] = rms
        out[:, 3] = ok
        return out


@dataclass(frozen=True)
class CameraMotion:
    """The camera's motion over a record, from its scenery.

    Attributes
    ----------
    du, dv : ndarray
        Image shift of the scenery in each frame [px] (zeros where not applied):
        from the campaign's pose (its first record's first frame) where the
        record's mean pose is off it; else about the record's mean.
    applied : bool
        The motion is there (module docstring) and the track is corrected for it.
    tiles : int
        Scenery tiles that measured it [-].
    rms_px : float
        Its rms [px] about the record's mean pose (within the record).
    stderr_px : float
        Its typical standard error per frame [px].
    reason : str
        Why it is or is not applied.
    """

    du: np.ndarray
    dv: np.ndarray
    applied: bool
    tiles: int
    rms_px: float
    stderr_px: float
    reason: str


class SceneryTiles(frozenset):
    """:func:`scenery_tiles`' grid places, with the frame ``shape`` they hold for.

    ``poses[i]`` is the scenery's image shift ``(du, dv, stderr)`` [px] in the ``i``-th first frame
    from the first one (None for a frame not measured); ``pose`` the one of the record tracked
    (:meth:`at`), None where it is not known."""

    def __new__(cls, ids, shape, poses=(), pose=None):
        obj = super().__new__(cls, ids)
        obj.shape = tuple(shape)
        obj.poses = tuple(poses)
        obj.pose = pose
        return obj

    def at(self, i) -> "SceneryTiles":
        """The same tiles, for the record of the ``i``-th first frame (its :attr:`pose`)."""
        return SceneryTiles(self, self.shape, self.poses, self.poses[i] if 0 <= i < len(self.poses) else None)


def scenery_tiles(first_frames, exclude=None) -> SceneryTiles | None:
    """The grid places of the tiles that show the rig's fixed scenery across a campaign's records.

    Within one record a view that is all plate, moving slowly, looks like a camera that moves: it
    cannot be told apart from the plate's own motion. Across records it can: the plate sits
    elsewhere at another load, the scenery does not. A tile is scenery when it fits the first
    record's first frame (shifted by under :data:`MAX_SHIFT_PX`, residual within three times the
    frame's median) in the first frame of at least :data:`MIN_VALID` of the other records.

    Parameters
    ----------
    first_frames : list of ndarray
        The records' first frames, of one size (others are ignored).
    exclude : tuple of int, optional
        ``(x, y, w, h)`` [px] where no tile is scenery (the plate's path).

    Returns
    -------
    SceneryTiles or None
        :attr:`SceneryShift.ids` of the scenery; None with fewer than three other records.
        A tile must also move with the median tile in each record (to twice :data:`AGREE_PX`):
        a plate that moves little between records fits its old place too.
    """
    first_frames = list(first_frames)
    frames = [f for f in first_frames if f is not None]
    if len(frames) < 4:
        return None
    ref = frames[0]
    i_ref = next(i for i, f in enumerate(first_frames) if f is not None)
    i_others = [i for i, f in enumerate(first_frames) if i > i_ref and f is not None and np.shape(f) == np.shape(ref)]
    others = [first_frames[i] for i in i_others]
    if len(others) < 3:
        return None
    S = SceneryShift(ref)
    if S.n == 0:
        return SceneryTiles((), np.shape(ref))
    good = np.zeros(S.n)
    fits = []
    for f in others:
        # fitted to convergence (a few frames only): a tile whose content has gone (the plate moved)
        # then runs off or keeps a residual, where one early step may stop near zero
        r = S.update(f, tol=0.002, steps=10)
        fits.append(r.copy())
        ok = r[:, 3] > 0
        if ok.any():
            ok &= r[:, 2] <= 3.0 * float(np.median(r[ok, 2]))
        if ok.any():
            mx, my = float(np.median(r[ok, 0])), float(np.median(r[ok, 1]))
            # (twice the agreement within a record: one frame's tile noise on smooth texture reaches
            # 0.1 px; a plate moved by half a pixel between records is still told)
            ok &= (np.abs(r[:, 0] - mx) <= 2 * AGREE_PX) & (np.abs(r[:, 1] - my) <= 2 * AGREE_PX)
        good += ok
    keep = good >= MIN_VALID * len(others)
    if exclude is not None:
        x, y, w, h = exclude
        half_w = (ref.shape[1] - 4) / TILES[0] / 2
        half_h = (ref.shape[0] - 4) / TILES[1] / 2
        cx, cy = S.centres[:, 0], S.centres[:, 1]
        keep &= ~((cx + half_w > x) & (cx - half_w < x + w) & (cy + half_h > y) & (cy - half_h < y + h))
    poses = [None] * len(first_frames)
    poses[i_ref] = (0.0, 0.0, 0.0)
    for i, r in zip(i_others, fits):
        poses[i] = _pose(r[keep])
    return SceneryTiles((int(i) for i in S.ids[keep]), np.shape(ref), poses)


def _pose(r):
    """The scenery's shift ``(du, dv, stderr)`` [px] in one frame from its tiles' fits ``r``
    (:meth:`SceneryShift.update` rows): the median tile (a tile that fits other content there is
    one vote), its standard error from the tiles' median absolute deviation; None with fewer than
    :data:`MIN_TILES` fitted."""
    ok = (r[:, 3] > 0) & np.isfinite(r[:, 0]) & np.isfinite(r[:, 1])
    if ok.sum() < MIN_TILES:
        return None
    x, y = r[ok, 0], r[ok, 1]
    mx, my = float(np.median(x)), float(np.median(y))
    # (the median's standard error: 1.253 σ/√n, σ from the MAD; floored as a tile's scatter is)
    n = int(ok.sum())
    sx = max(1.4826 * float(np.median(np.abs(x - mx))), DEV_FLOOR_PX) * 1.253 / math.sqrt(n)
    sy = max(1.4826 * float(np.median(np.abs(y - my))), DEV_FLOOR_PX) * 1.253 / math.sqrt(n)
    return mx, my, math.hypot(sx, sy)


def camera_motion(shifts, ids=None, scenery=None) -> CameraMotion:
    """The camera's motion from :meth:`SceneryShift.update` results of every frame of a record.

    Parameters
    ----------
    shifts : ndarray (n_frames, n_tiles, 4)
    ids : ndarray of int, optional
        The tiles' grid places (:attr:`SceneryShift.ids`).
    scenery : set of int, optional
        The grid places that may be scenery (:func:`scenery_tiles`); default all.

    Returns
    -------
    CameraMotion
        The scenery tiles' mean shift: the camera's motion as a translation of the image (a
        camera that rolls, turning the image about its axis, is not followed).
    """
    with warnings.catch_warnings():   # (frames or tiles that fit nowhere: all-NaN medians, left NaN)
        warnings.simplefilter("ignore", RuntimeWarning)
        return _camera_motion(shifts, ids, scenery)


def _camera_motion(shifts, ids, scenery) -> CameraMotion:
    S = np.asarray(shifts, dtype=float)
    nf = S.shape[0]
    zero = np.zeros(nf)
    if S.ndim != 3 or S.shape[1] == 0 or nf == 0:
        return CameraMotion(zero, zero, False, 0, 0.0, 0.0, "no scenery with edges in view")
    sx, sy, rms = S[:, :, 0], S[:, :, 1], S[:, :, 2]
    ok = np.isfinite(sx) & np.isfinite(sy)
    # a tile whose residual is far above the frame's typical tile residual has other content in it
    # (the plate moved into or out of it): not a fit of the reference's scenery
    med_rms = np.nanmedian(np.where(ok, rms, np.nan), axis=1, keepdims=True)
    ok &= rms <= 3.0 * med_rms
    valid = ok.mean(axis=0)
    cand = valid >= MIN_VALID
    if scenery is not None and ids is not None:
        cand &= np.isin(np.asarray(ids), list(scenery))
    if cand.sum() < MIN_TILES:
        return CameraMotion(zero, zero, False, int(cand.sum()), 0.0, 0.0,
                            f"{int(cand.sum())} tiles of scenery fit in {MIN_VALID:.0%} of the frames "
                            f"(at least {MIN_TILES} needed)")
    X = np.where(ok[:, cand], sx[:, cand], np.nan)
    Y = np.where(ok[:, cand], sy[:, cand], np.nan)
    # the scenery is the largest group of tiles that move together: a tile on a moving plate of
    # smooth texture can fit in every frame (its content slides by, its residual stays small) but its
    # "shift" is its own (c6 of the independent campaigns: 14 of 19 such tiles, 0.3-0.9 px off)
    m = X.shape[1]
    M = np.full((m, m), np.inf)
    for i in range(m):
        # each axis apart: a tile of edges along one direction (a bracket's side) does not measure
        # the shift along them, and must not join the group on its other axis alone
        M[i] = np.maximum(np.nanmedian(np.abs(X - X[:, i:i + 1]), axis=0),
                          np.nanmedian(np.abs(Y - Y[:, i:i + 1]), axis=0))
    agree = M <= AGREE_PX
    best = int(np.argmax(agree.sum(axis=1)))
    keep = agree[best]
    X, Y = X[:, keep], Y[:, keep]
    cx, cy = np.nanmedian(X, axis=1), np.nanmedian(Y, axis=1)
    # each axis's own scatter: a tile of edges along one direction measures the shift across them only
    dev_x = np.nanmedian(np.abs(X - cx[:, None]), axis=0)
    dev_y = np.nanmedian(np.abs(Y - cy[:, None]), axis=0)
    n = int(keep.sum())
    if n < MIN_TILES:
        return CameraMotion(zero, zero, False, n, 0.0, 0.0, f"only {n} tiles of scenery move together")
    # each tile weighed by its own precision (its scatter about the common motion): a tile of strong
    # edges measures the shift far better than one of faint texture
    def mean(Z, dev):
        # (floored at DEV_FLOOR_PX: the middle one of a few tiles is 0 from their median, and an
        # unfloored weight made it the only one and its standard error nothing)
        wt = np.where(np.isfinite(Z), 1.0 / np.maximum(dev, DEV_FLOOR_PX) ** 2, 0.0)
        sw = np.maximum(wt.sum(axis=1), 1e-300)
        z = np.nan_to_num(np.nansum(wt * Z, axis=1) / sw)
        # the mean's standard error: the tiles' weighted scatter over their effective number
        r2 = np.nansum(wt * (Z - z[:, None]) ** 2, axis=1) / sw
        n_eff = sw ** 2 / np.maximum((wt ** 2).sum(axis=1), 1e-300)
        return z, float(np.nanmedian(np.sqrt(r2 / np.maximum(n_eff - 1, 1.0))))

    (du, se_u), (dv, se_v) = mean(X, dev_x), mean(Y, dev_y)
    se = math.hypot(se_u, se_v)
    # a frame where no scenery tile fits (something passing in front of it): the neighbours' motion
    seen = np.isfinite(X).any(axis=1) & np.isfinite(Y).any(axis=1)
    if not seen.any():
        return CameraMotion(zero, zero, False, n, 0.0, 0.0, "no frame in which the scenery fits")
    f = np.arange(nf)
    du, dv = np.interp(f, f[seen], du[seen]), np.interp(f, f[seen], dv[seen])
    # about the record's mean pose, not its first frame's: the correction takes out the camera's
    # motion within the record and leaves its mean where it was (a static record's mean position
    # would otherwise carry the first frame's shake)
    mu, mv = float(du.mean()), float(dv.mean())
    du_in, dv_in = du - mu, dv - mv
    mot = float(np.sqrt(np.mean(du_in ** 2 + dv_in ** 2)))
    within = mot >= max(MIN_MOTION_PX, 5.0 * se)
    # and the record's mean pose against the campaign's (its first record's first frame): a camera
    # that shakes leaves each record's mean where its own frames happened to be (c6 of the
    # independent campaigns: 0.3 px at 0.7 Hz, and 20-frame static records whose mean poses differ
    # by up to 0.6 px, 130 µm, where a release onto the stop was fitted 62.8 µm off its rest there)
    pose = getattr(scenery, "pose", None)
    moved, off = False, 0.0
    if pose is not None:
        pu, pv = pose[0] + mu, pose[1] + mv
        off = math.hypot(pu, pv)
        moved = off >= max(MIN_MOTION_PX, 5.0 * math.hypot(pose[2], se))
    if not within and not moved:
        why = "" if pose is None else f"; its mean pose {off:.3f} px from the campaign's"
        return CameraMotion(zero, zero, False, n, mot, se,
                            f"the camera's motion, {mot:.3f} px rms on {n} tiles of scenery{why}, is within "
                            f"max({MIN_MOTION_PX} px, 5 × its standard error {se:.4f} px): not corrected")
    if moved:
        # from the campaign's pose: the motion within the record where it is there, else its mean
        cu, cv = (du + pose[0], dv + pose[1]) if within else (np.full(nf, pu), np.full(nf, pv))
        return CameraMotion(cu, cv, True, n, mot, se,
                            f"the camera moved {mot:.3f} px rms within the record (standard error "
                            f"{se:.4f} px) and its mean pose is {off:.3f} px from the campaign's, on {n} "
                            "tiles of scenery: the track is corrected for both"
                            if within else
                            f"the camera's mean pose in this record is {off:.3f} px from the campaign's "
                            f"(standard error {math.hypot(pose[2], se):.4f} px) on {n} tiles of scenery: "
                            "the track is corrected for it")
    return CameraMotion(du_in, dv_in, True, n, mot, se,
                        f"the camera moved {mot:.3f} px rms (standard error {se:.4f} px) on {n} tiles of "
                        "scenery: the track is corrected for it")

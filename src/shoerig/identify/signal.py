"""Signal analysis of a free-vibration record: the load change, the frequency, the decrement.

Pure functions on arrays of frame times [s] and plate deflections [m]:
where the record leaves its rest (:func:`locate_change`), its extrema and
the oscillation frequency from the first three complete cycles (interpolated
mid-level crossings, as the paper's §5 does), a Feeny–Liang decrement
analysis (:func:`decrement_analysis`) whose coefficients start the fits, and
the residual tests (:func:`ljung_box`).

References: B. Feeny and J. W. Liang, "A decrement method for the
simultaneous estimation of Coulomb and viscous friction", J. Sound Vib.
197(4), 1996, doi:10.1006/jsvi.1996.0548.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import chdtrc

__all__ = ["NoMotion", "noise_level", "locate_change", "extrema", "moving_extrema", "last_moving_time", "oscillation_frequency",
           "decrement_analysis", "ljung_box", "correlation_time", "still_scatter"]


# --------------------------------------------------------------- signal bits
class NoMotion(ValueError):
    """A record that never leaves its initial position (:func:`locate_change`)."""


def noise_level(d):
    """Frame-to-frame noise [m] from second differences (robust: MAD)."""
    dd = np.diff(np.asarray(d, float), 2)
    return float(1.4826 * np.median(np.abs(dd - np.median(dd))) / math.sqrt(6))


def locate_change(t, d, noise):
    """First estimate of the load-change time [s] and the rest deflection before it [m].

    The plate is at rest before the change: the change is where the record
    first leaves the initial level by more than ``max(10 noise, 0.05 mm)``,
    stepped back to where the departure extrapolates to zero (the motion
    starts quadratically: ``Δd ∝ (t - tc)²``).
    """
    n0 = max(5, min(20, len(d) // 20))
    d0 = float(np.median(d[:n0]))
    thr = max(10 * noise, 5e-5)
    out = np.nonzero(np.abs(d - d0) > thr)[0]
    if out.size == 0:
        raise NoMotion("the record never leaves its initial position: no load change found")
    i = int(out[0])
    j = min(i + 3, len(d) - 1)
    # fit Δd = a (t - tc)^2 through two samples past the departure
    y1, y2 = abs(d[i] - d0), abs(d[j] - d0)
    if y2 > y1 > 0 and j > i:
        r = math.sqrt(y1 / y2)
        tc = (t[i] - r * t[j]) / (1 - r)
        tc = float(np.clip(tc, t[max(i - 5, 0)], t[i]))
    else:
        tc = float(t[max(i - 1, 0)])
    pre = t < tc - 0.02
    if pre.sum() >= 3:
        d0 = float(np.median(d[pre]))
    return tc, d0


def extrema(t, d, t_from):
    """Times [s] and values [m] of successive extrema after ``t_from`` (parabolic refinement)."""
    sel = np.nonzero(t >= t_from)[0]
    tt, dd = t[sel], d[sel]
    out_t, out_d = [], []
    noise = noise_level(d)
    for k in range(1, len(dd) - 1):
        a, b, c = dd[k - 1], dd[k], dd[k + 1]
        if (b > a and b >= c) or (b < a and b <= c):
            den = a - 2 * b + c
            off = 0.5 * (a - c) / den if den != 0 else 0.0
            off = float(np.clip(off, -1, 1))
            h = (tt[k + 1] - tt[k - 1]) / 2
            out_t.append(tt[k] + off * h)
            out_d.append(b - 0.25 * (a - c) * off)
    # keep only alternating extrema that differ by more than the noise
    et, ed = [], []
    for x, y in zip(out_t, out_d):
        if ed and abs(y - ed[-1]) < 6 * noise + 2e-6:
            continue
        if len(ed) >= 2 and (ed[-1] - ed[-2]) * (y - ed[-1]) > 0:  # same direction: replace
            et[-1], ed[-1] = x, y
            continue
        et.append(x)
        ed.append(y)
    return np.array(et), np.array(ed)


def moving_extrema(t, d, t_change, t_still=None):
    """:func:`extrema` after ``t_change`` [s] while the plate moves: those up to ``t_still`` [s]
    and the first after it (the reversal where it stopped) if it comes within half a half period
    of ``t_still`` (the last one before it, or the time from ``t_change`` to the first extremum);
    all of them without ``t_still``.

    A plate that dry friction stops at a reversal leaves no extremum there but a level; the
    first "extremum" after it is then the camera's wander over the still part, seconds later
    (set 27 of draw 10: at 3.50 s for a plate still from 1.13 s, which made its half period
    1.4 s for 0.22 s and the fit's frequency 0.45 Hz for 2.25 Hz)."""
    et, ed = extrema(t, d, t_change)
    if t_still is not None:
        k = int(np.searchsorted(et, t_still, side="right"))
        n = k
        if k < et.size:
            half = (et[k - 1] - et[k - 2] if k >= 2 else et[k - 1] - t_change if k == 1
                    else et[k] - t_change)
            if et[k] - t_still <= 0.5 * half or k == 0:
                n = k + 1
        et, ed = et[:n], ed[:n]
    return et, ed


def last_moving_time(t, d, noise) -> float:
    """Time [s] of the last frame still moving: off the record's final level (the median of its
    last 0.3 s) by more than 5 noise levels and at least 20 µm; the record's end if none is."""
    tail = float(np.median(d[t >= t[-1] - 0.3]))
    moving = np.flatnonzero(np.abs(d - tail) > max(5 * noise, 20e-6))
    return float(t[moving[-1]]) if moving.size else float(t[-1])


def oscillation_frequency(t, d, t_change, t_still=None):
    """Frequency [Hz] from the first three complete cycles, and the periods [s].

    Crossings of the mid-level between successive extrema, linearly
    interpolated between frames (paper §5: 0.474, 0.470, 0.472 s).
    ``t_still`` [s] (:func:`last_moving_time`): only the extrema up to it
    and the first after it (the reversal where the plate stopped) count;
    after a plate has stopped (dry friction, stiction), a camera's
    correlated error still wanders by a few µm above the frames' scatter,
    and its wiggles are no cycles (a stiction record measured 0.48 Hz for
    2.29 Hz from them).
    """
    et, ed = moving_extrema(t, d, t_change, t_still)
    cross = []
    for k in range(len(et) - 1):
        level = 0.5 * (ed[k] + ed[k + 1])
        sel = np.nonzero((t > et[k]) & (t <= et[k + 1]))[0]
        if sel.size < 1:
            continue
        i0 = max(sel[0] - 1, 0)
        seg_t, seg_d = t[i0:sel[-1] + 1], d[i0:sel[-1] + 1] - level
        s = np.nonzero(np.sign(seg_d[:-1]) != np.sign(seg_d[1:]))[0]
        if s.size:
            j = s[0]
            f = seg_d[j] / (seg_d[j] - seg_d[j + 1])
            cross.append(seg_t[j] + f * (seg_t[j + 1] - seg_t[j]))
    cross = np.array(cross)
    if cross.size < 7:
        periods = np.diff(cross[::2]) if cross.size >= 3 else np.array([])
    else:
        periods = cross[2:7:2] - cross[0:5:2]
    if periods.size == 0:
        return float("nan"), []
    return float(1.0 / periods.mean()), [float(p) for p in periods]


def decrement_analysis(t, d, t_change, stiffness, mass):
    """Feeny–Liang decrement: half-cycle amplitude drop against amplitude.

    Returns
    -------
    dict
        ``a0, a1, a2`` of ``ΔH = a0 + a1 H + a2 H²`` [m, -, 1/m], the
        implied ``coulomb_N = a0 k / 2``, ``zeta`` from ``a1``, ``quadratic``
        from ``a2``, and the R² of purely linear (constant-drop) and purely
        geometric (proportional) decay.
    """
    et, ed = extrema(t, d, t_change)
    H = 0.5 * np.abs(np.diff(ed))
    out = {"n_half_cycles": int(H.size)}
    if H.size < 4:
        return out
    dH = H[:-1] - H[1:]
    Hm = 0.5 * (H[:-1] + H[1:])
    keep = Hm > 1e-4
    dH, Hm = dH[keep], Hm[keep]
    if dH.size < 3:
        return out
    A = np.column_stack([np.ones_like(Hm), Hm, Hm**2])
    coef, *_ = np.linalg.lstsq(A, dH, rcond=None)
    out.update(a0=float(coef[0]), a1=float(coef[1]), a2=float(coef[2]))
    res = dH - A @ coef
    if dH.size > 3:
        cov = float(res @ res) / (dH.size - 3) * np.linalg.pinv(A.T @ A)
        se = np.sqrt(np.abs(np.diag(cov)))
        out["t_values"] = [float(c / s_) if s_ > 0 else float("inf") for c, s_ in zip(coef, se)]
    # does the half period change with amplitude (a non-linear spring)?
    half = np.diff(et)
    if half.size >= 4:
        Hh = H[: half.size]
        B = np.column_stack([np.ones_like(Hh), Hh**2])
        cf, *_ = np.linalg.lstsq(B, half, rcond=None)
        rr = half - B @ cf
        se_b = math.sqrt(max(float(rr @ rr), 1e-30) / max(half.size - 2, 1) * np.linalg.pinv(B.T @ B)[1, 1])
        out["half_period_amplitude_t"] = float(cf[1] / se_b) if se_b > 0 else 0.0
        out["half_period_change"] = float(cf[1] * Hh.max() ** 2 / cf[0])
    out["coulomb_N"] = max(0.0, float(coef[0])) * stiffness / 2
    r = float(np.clip(1 - coef[1], 1e-6, 1))
    lam = -math.log(r)  # per half cycle: π ζ / sqrt(1-ζ²)
    out["zeta"] = lam / math.sqrt(math.pi**2 + lam**2)
    out["quadratic"] = max(0.0, 0.75 * float(coef[2]) * mass)
    # which of the two pure laws describes the decay better
    n = np.arange(H.size)
    lin = np.polyfit(n, H, 1)
    geo = np.polyfit(n, np.log(H), 1)
    ss = np.sum((H - H.mean()) ** 2)
    out["r2_linear_decay"] = float(1 - np.sum((H - np.polyval(lin, n)) ** 2) / ss)
    out["r2_geometric_decay"] = float(1 - np.sum((H - np.exp(np.polyval(geo, n))) ** 2) / ss)
    out["drop_per_cycle_mm"] = float(-2 * lin[0] * 1e3)
    out["ratio_per_cycle"] = float(math.exp(2 * geo[0]))
    return out


def ljung_box(r, lags=20):
    """p-value of the Ljung–Box test that ``r`` is white, over ``lags`` lags [-]."""
    r = np.asarray(r, float) - np.mean(r)
    n = r.size
    if n < 3 * lags:
        return 1.0
    den = float(r @ r)
    if den == 0:
        return 1.0
    ac = np.array([float(r[:-k] @ r[k:]) / den for k in range(1, lags + 1)])
    q = n * (n + 2) * np.sum(ac**2 / (n - np.arange(1, lags + 1)))
    return float(chdtrc(lags, q))  # the χ² survival function (scipy.stats' chi2.sf, without its 0.4 s import)


def correlation_time(r) -> float:
    """Integrated autocorrelation time of a residual, in samples [-] (1 for white).

    ``τ = 1 + 2 Σ ρ_k`` over the initial positive sequence of the sample
    autocorrelation (Geyer's truncation: summed up to the first lag whose
    correlation is not positive, at most a quarter of the record). The
    variance of a mean over ``n`` correlated samples is ``τ`` times the white
    one: the record carries ``n / τ`` independent samples.
    """
    r = np.asarray(r, float)
    r = r - r.mean()
    n = r.size
    if n < 8:
        return 1.0
    f = np.fft.rfft(r, 2 * n)
    ac = np.fft.irfft(f * np.conj(f))[:n]
    if ac[0] <= 0:
        return 1.0
    rho = ac / ac[0]
    tau = 1.0
    for k in range(1, n // 4):
        if rho[k] <= 0:
            break
        tau += 2 * rho[k]
    return float(min(max(tau, 1.0), n / 5))


def across_path_scatter(t, d, x, t_change, t_still) -> float:
    """Scatter [m] of the marker's across-path coordinate ``x`` [m] about the plate's path while
    the plate moves (frames between ``t_change`` and ``t_still`` [s]); NaN with fewer than 20.

    The plate moves on a fixed path (the lever's arc seen through the camera): where it is in ``x``
    is a smooth function of its deflection ``d`` [m], fitted here by a cubic. What is left is the
    tracker's own error on the moving marker (a smeared image, the pixel grid, the lens model's
    residual), which the still frames do not show: a witness of the motion's measurement error,
    across the motion (along it, where the smear is, the error is no smaller).
    """
    t, d, x = (np.asarray(a, float) for a in (t, d, x))
    m = (t > t_change) & (t <= t_still) & np.isfinite(x) & np.isfinite(d)
    if m.sum() < 20 or np.ptp(d[m]) <= 0:
        return float("nan")
    dm, xm = d[m], x[m]
    u = (dm - dm.mean()) / np.ptp(dm)          # (scaled: a well-conditioned cubic)
    r = xm - np.polyval(np.polyfit(u, xm, 3), u)
    return float(np.sqrt(np.mean(r**2)))


def still_scatter(t, d, t_change, t_still) -> float:
    """Scatter [m] of the frames where the plate is at rest: before the change and after it stopped.

    Each still part about its own median, pooled; NaN when neither has 10 frames.
    """
    parts = [d[t < t_change - 0.02], d[t > t_still + 0.05]]
    dev = np.concatenate([p - np.median(p) for p in parts if p.size >= 10] or [np.array([])])
    return float(np.sqrt(np.mean(dev**2))) if dev.size >= 10 else float("nan")

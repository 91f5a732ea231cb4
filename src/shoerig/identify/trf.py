"""SciPy's trust-region-reflective least squares, compiled, for the record fits.

Every free-vibration record is fitted by a few hundred bounded output-error
least-squares fits (:func:`~shoerig.identify.fitting.fit_candidate`), each of a
few tens of free responses (:func:`shoerig.shoegear.free_response`, compiled:
~40 µs on a 5 s record). Through :func:`scipy.optimize.least_squares` each
evaluation costs three times the simulation in Python overhead (the
finite-difference Jacobian's bookkeeping, the wrapped function, the
trust-region algebra on arrays of six): on a four-record campaign with dry
friction, 11 of its 13 s of identification were spent there, 2.5 s in the
simulation itself.

This module is :func:`scipy.optimize.least_squares` with ``method="trf"``,
``tr_solver="exact"``, the linear loss, an array ``x_scale`` and the
two-point Jacobian with a relative ``diff_step`` (the options the record fits
use), line for line (SciPy 1.17 ``_lsq/trf.py:trf_bounds``, ``_lsq/common.py``,
``_numdiff.py``: the same steps, bounds handling, trust-region updates and
termination tests), compiled by Numba with the residual compiled too
(:func:`record_residual`). It is not a new optimiser: on the record fits it
reaches SciPy's solutions to rounding (``tests/test_trf.py`` compares both on
every effect set), and the selection is unchanged on the campaigns it was run
on (``benchmarks/RESULTS.md``, session 14). SciPy stays the reference: a fit
this module does not cover (an unsorted clock, a model without the compiled
kernel) goes through SciPy.

Numba's cache keys each compiled function on its own file: after an edit to
:mod:`shoerig.shoegear`'s kernel, this module's cached code still holds the old one until its cache
is cleared (``__pycache__``); ``tests/test_trf.py`` compares the compiled residual with the Python
model's (a fresh installation compiles both).

Branch and Coleman, "A subspace, interior and conjugate gradient method for
large-scale bound-constrained minimization problems", SIAM J. Sci. Comput. 21
(1999) — the algorithm both implement.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..shoegear import _REST_SPEED, _free_response_compiled

__all__ = ["EFFECT_CODE", "available", "record_residual", "trf_record"]

#: the effects whose parameter follows ω, t_change, ΔF0 in a record fit's vector, by code
EFFECT_CODE = {"cubic_stiffness": 0, "viscous_damping": 1, "quadratic_damping": 2, "coulomb_friction": 3,
               "stiction": 4, "end_stop": 5}

_EPS = np.finfo(float).eps
_SQRT_EPS = math.sqrt(_EPS)  # scipy's step where a relative step vanishes ('2-point')


def available() -> bool:
    """Whether the compiled kernel exists (Numba is a declared dependency; without it SciPy fits)."""
    return _free_response_compiled is not None


@njit(cache=True)
def record_residual(x, codes, k, f0_static, k3, fixed_fb, d_start, load, t, d, spp):
    """Model minus measured deflection [m] of one record at parameters ``x``.

    :func:`~shoerig.identify.fitting._unpack` then
    :func:`~shoerig.identify.fitting._simulate_record`, compiled: ``x`` is
    ``[ω (rad/s), t_change (s), ΔF0 (N)]`` then one value per entry of
    ``codes`` (:data:`EFFECT_CODE`, in the fit's order): a cubic term [N/m³],
    viscous [N s/m] and quadratic [N s²/m²] damping, the sliding friction [N],
    the break-away force's excess over it [N], the restitution [-].
    ``fixed_fb`` ≥ 0 holds the break-away force [N] (raised to the friction),
    < 0 leaves it free. ``t`` sorted [s]; ``k`` [N/m], ``f0_static`` [N],
    ``k3`` [N/m³] the static law; ``d_start`` [m], ``load`` [N].
    """
    w, tc, dF = x[0], x[1], x[2]
    c1 = 0.0
    c2 = 0.0
    fc = 0.0
    fb = -1.0
    e = 0.0
    kk3 = k3
    for j in range(codes.shape[0]):
        v = x[3 + j]
        c = codes[j]
        if c == 0:
            kk3 = v
        elif c == 1:
            c1 = v
        elif c == 2:
            c2 = v
        elif c == 3:
            fc = v
        elif c == 4:
            fb = fc + v  # fitted as the excess over the sliding friction
        else:
            e = v
    if fixed_fb >= 0.0:
        fb = max(fixed_fb, fc)
    elif fb < 0.0:
        fb = fc  # no stiction: the break-away force is the sliding friction
    out, _ = _free_response_compiled(k / w**2, k, kk3, f0_static + dF, c1, c2, fc, fb, e, 0.0, load, tc,
                                     d_start, 0.0, t, spp, _REST_SPEED)
    return out - d


@njit(cache=True)
def _resid(x, a):
    return record_residual(x, a[0], a[1], a[2], a[3], a[4], a[5], a[6], a[7], a[8], a[9])


@njit(cache=True)
def _norm(a):
    return math.sqrt(np.dot(a, a))


@njit(cache=True)
def _cl_scaling(x, g, lb, ub):
    """``_lsq/common.py:CL_scaling_vector``: Coleman and Li's scaling ``v`` (the distance to the bound
    the gradient points to, 1 where none) and its derivative's sign ``dv``."""
    n = x.shape[0]
    v = np.ones(n)
    dv = np.zeros(n)
    for i in range(n):
        if g[i] < 0 and np.isfinite(ub[i]):
            v[i], dv[i] = ub[i] - x[i], -1.0
        elif g[i] > 0 and np.isfinite(lb[i]):
            v[i], dv[i] = x[i] - lb[i], 1.0
    return v, dv


@njit(cache=True)
def _step_size_to_bound(x, s, lb, ub):
    """``_lsq/common.py:step_size_to_bound``: (step, hits as -1/0/1)."""
    n = x.shape[0]
    steps = np.full(n, np.inf)
    for i in range(n):
        if s[i] != 0.0:
            steps[i] = max((lb[i] - x[i]) / s[i], (ub[i] - x[i]) / s[i])
    mn = np.min(steps)
    hits = np.zeros(n)
    for i in range(n):
        if steps[i] == mn:
            hits[i] = np.sign(s[i])
    return mn, hits


@njit(cache=True)
def _intersect_trust_region(x, s, delta):
    a = np.dot(s, s)
    if a == 0:
        raise ValueError("`s` is zero.")
    b = np.dot(x, s)
    c = np.dot(x, x) - delta**2
    if c > 0:
        raise ValueError("`x` is not within the trust region.")
    dd = math.sqrt(b * b - a * c)
    q = -(b + math.copysign(dd, b))
    t1 = q / a
    t2 = c / q
    if t1 < t2:
        return t1, t2
    return t2, t1


@njit(cache=True)
def _quadratic_1d(J, g, s, diag, s0):
    """``_lsq/common.py:build_quadratic_1d``: ``(a, b, c)`` of the model along ``s0 + t s``."""
    v = J.dot(s)
    a = 0.5 * (np.dot(v, v) + np.dot(s * diag, s))
    u = J.dot(s0)
    b = np.dot(g, s) + np.dot(u, v) + np.dot(s0 * diag, s)
    c = 0.5 * np.dot(u, u) + np.dot(g, s0) + 0.5 * np.dot(s0 * diag, s0)
    return a, b, c


@njit(cache=True)
def _evaluate_quadratic(J, g, s, diag):
    Js = J.dot(s)
    q = np.dot(Js, Js) + np.dot(s * diag, s)
    return 0.5 * q + np.dot(s, g)


@njit(cache=True)
def _minimize_quadratic_1d(a, b, lb, ub, c):
    ts = np.empty(3)
    ts[0], ts[1] = lb, ub
    nt = 2
    if a != 0:
        ext = -0.5 * b / a
        if lb < ext < ub:
            ts[2] = ext
            nt = 3
    best, ybest = 0, np.inf
    for i in range(nt):
        y = ts[i] * (a * ts[i] + b) + c
        if y < ybest:  # np.argmin: the first minimum
            best, ybest = i, y
    return ts[best], ybest


@njit(cache=True)
def _in_bounds(x, lb, ub):
    for i in range(x.shape[0]):
        if not (x[i] >= lb[i] and x[i] <= ub[i]):
            return False
    return True


@njit(cache=True)
def _select_step(x, J_h, diag_h, g_h, p, p_h, d, delta, lb, ub, theta):
    """``_lsq/trf.py:select_step``: the best of the trust-region step, its reflection and the
    scaled gradient step, kept strictly inside the bounds."""
    if _in_bounds(x + p, lb, ub):
        return p, p_h, -_evaluate_quadratic(J_h, g_h, p_h, diag_h)
    p_stride, hits = _step_size_to_bound(x, p, lb, ub)
    r_h = p_h.copy()
    for i in range(r_h.shape[0]):
        if hits[i] != 0:
            r_h[i] *= -1
    r = d * r_h
    p = p * p_stride
    p_h = p_h * p_stride
    x_on_bound = x + p
    _, to_tr = _intersect_trust_region(p_h, r_h, delta)
    to_bound, _ = _step_size_to_bound(x_on_bound, r, lb, ub)
    r_stride = min(to_bound, to_tr)
    if r_stride > 0:
        r_stride_l = (1 - theta) * p_stride / r_stride
        if r_stride == to_bound:
            r_stride_u = theta * to_bound
        else:
            r_stride_u = to_tr
    else:
        r_stride_l = 0.0
        r_stride_u = -1.0
    if r_stride_l <= r_stride_u:
        a, b, c = _quadratic_1d(J_h, g_h, r_h, diag_h, p_h)
        r_stride, r_value = _minimize_quadratic_1d(a, b, r_stride_l, r_stride_u, c)
        r_h = r_h * r_stride + p_h
        r = r_h * d
    else:
        r_value = np.inf
    p = p * theta
    p_h = p_h * theta
    p_value = _evaluate_quadratic(J_h, g_h, p_h, diag_h)
    ag_h = -g_h
    ag = d * ag_h
    to_tr = delta / _norm(ag_h)
    to_bound, _ = _step_size_to_bound(x, ag, lb, ub)
    ag_stride = theta * to_bound if to_bound < to_tr else to_tr
    a, b, _ = _quadratic_1d(J_h, g_h, ag_h, diag_h, np.zeros_like(ag_h))
    ag_stride, ag_value = _minimize_quadratic_1d(a, b, 0.0, ag_stride, 0.0)
    ag_h = ag_h * ag_stride
    ag = ag * ag_stride
    if p_value < r_value and p_value < ag_value:
        return p, p_h, -p_value
    elif r_value < p_value and r_value < ag_value:
        return r, r_h, -r_value
    return ag, ag_h, -ag_value


@njit(cache=True)
def _phi(alpha, suf, s, delta):
    """``solve_lsq_trust_region``'s ``phi_and_derivative``: the step's norm over the radius, and its
    derivative in the Levenberg–Marquardt parameter ``alpha``."""
    denom = s**2 + alpha
    p_norm = _norm(suf / denom)
    return p_norm - delta, -np.sum(suf**2 / denom**3) / p_norm


@njit(cache=True)
def _solve_lsq_trust_region(n, m, uf, s, V, delta, initial_alpha):
    """``_lsq/common.py:solve_lsq_trust_region`` (rtol 0.01, 10 iterations): (p, alpha)."""
    suf = s * uf
    full_rank = False
    if m >= n:
        full_rank = s[-1] > _EPS * m * s[0]
    if full_rank:
        p = -V.dot(uf / s)
        if _norm(p) <= delta:
            return p, 0.0
    alpha_upper = _norm(suf) / delta
    alpha_lower = 0.0
    if full_rank:
        phi, phi_prime = _phi(0.0, suf, s, delta)
        alpha_lower = -phi / phi_prime
    if not full_rank and initial_alpha == 0:
        alpha = max(0.001 * alpha_upper, (alpha_lower * alpha_upper) ** 0.5)
    else:
        alpha = initial_alpha
    for _ in range(10):
        if alpha < alpha_lower or alpha > alpha_upper:
            alpha = max(0.001 * alpha_upper, (alpha_lower * alpha_upper) ** 0.5)
        phi, phi_prime = _phi(alpha, suf, s, delta)
        if phi < 0:
            alpha_upper = alpha
        ratio = phi / phi_prime
        alpha_lower = max(alpha_lower, alpha - ratio)
        alpha -= (phi + delta) * ratio / delta
        if abs(phi) < 0.01 * delta:
            break
    p = -V.dot(suf / (s**2 + alpha))
    p *= delta / _norm(p)
    return p, alpha


@njit(cache=True)
def _jacobian(a, x, f, lb, ub, rel_step):
    """``_numdiff.approx_derivative(method='2-point', rel_step=…, bounds=…)`` at ``x`` where the
    residual is ``f``: forward differences, a step that would leave the bounds reversed, or (no room
    either way) the larger distance to a bound."""
    n = x.shape[0]
    J = np.empty((f.shape[0], n))
    for i in range(n):
        sign = 1.0 if x[i] >= 0 else -1.0
        h = rel_step * sign * abs(x[i])
        if (x[i] + h) - x[i] == 0:
            h = _SQRT_EPS * sign * max(1.0, abs(x[i]))
        lower, upper = x[i] - lb[i], ub[i] - x[i]
        xi = x[i] + h
        fitting = abs(h) <= max(lower, upper)
        if (xi < lb[i] or xi > ub[i]) and fitting:
            h = -h
        elif not fitting:
            h = upper if upper >= lower else -lower
        x1 = x.copy()
        x1[i] = x[i] + h
        dx = x1[i] - x[i]
        J[:, i] = (_resid(x1, a) - f) / dx
    return J


@njit(cache=True)
def _trf(a, x0, lb, ub, x_scale, rel_step, ftol, xtol, gtol, max_nfev):
    """:func:`scipy.optimize.least_squares` (method 'trf', exact, linear loss) from ``x0``:
    (x, cost, nfev, status)."""
    n = x0.shape[0]
    # least_squares: x0 = make_strictly_feasible(x0, lb, ub) (rstep 1e-10)
    x = x0.copy()
    for i in range(n):
        lo_d, up_d = x[i] - lb[i], ub[i] - x[i]
        # (find_active_constraints: the upper bound's mark overwrites the lower's)
        if np.isfinite(ub[i]) and up_d <= min(lo_d, 1e-10 * max(1.0, abs(ub[i]))):
            x[i] = ub[i] - 1e-10 * max(1.0, abs(ub[i]))
        elif np.isfinite(lb[i]) and lo_d <= min(up_d, 1e-10 * max(1.0, abs(lb[i]))):
            x[i] = lb[i] + 1e-10 * max(1.0, abs(lb[i]))
        if x[i] < lb[i] or x[i] > ub[i]:
            x[i] = 0.5 * (lb[i] + ub[i])
    f = _resid(x, a)
    for i in range(f.shape[0]):
        if not np.isfinite(f[i]):
            raise ValueError("Residuals are not finite in the initial point.")
    J = _jacobian(a, x, f, lb, ub, rel_step)
    m = f.shape[0]
    nfev = 1
    cost = 0.5 * np.dot(f, f)
    g = J.T.dot(f)
    scale = x_scale
    scale_inv = 1.0 / x_scale
    v, dv = _cl_scaling(x, g, lb, ub)
    v = np.where(dv != 0, v * scale_inv, v)
    delta = _norm(x * scale_inv / v**0.5)
    if delta == 0:
        delta = 1.0
    f_aug = np.zeros(m + n)
    J_aug = np.zeros((m + n, n))
    alpha = 0.0
    status = -99
    x_new = x.copy()
    f_new = f.copy()
    cost_new = cost
    while True:
        v, dv = _cl_scaling(x, g, lb, ub)
        g_norm = np.max(np.abs(g * v))
        if g_norm < gtol:
            status = 1
        if status != -99 or nfev == max_nfev:
            break
        v = np.where(dv != 0, v * scale_inv, v)
        d = v**0.5 * scale
        diag_h = g * dv * scale
        g_h = d * g
        f_aug[:m] = f
        J_aug[:m] = J * d
        J_h = J_aug[:m]
        J_aug[m:] = np.diag(diag_h**0.5)
        U, s, Vt = np.linalg.svd(J_aug, full_matrices=False)
        V = np.ascontiguousarray(Vt.T)
        uf = U.T.dot(f_aug)
        theta = max(0.995, 1 - g_norm)
        actual_reduction = -1.0
        while actual_reduction <= 0 and nfev < max_nfev:
            p_h, alpha = _solve_lsq_trust_region(n, m, uf, s, V, delta, alpha)
            p = d * p_h
            step, step_h, predicted_reduction = _select_step(x, J_h, diag_h, g_h, p, p_h, d, delta, lb, ub,
                                                             theta)
            # make_strictly_feasible(x + step, lb, ub, rstep=0)
            x_new = x + step
            for i in range(n):
                if x_new[i] <= lb[i]:
                    x_new[i] = np.nextafter(lb[i], ub[i])
                elif x_new[i] >= ub[i]:
                    x_new[i] = np.nextafter(ub[i], lb[i])
                if x_new[i] < lb[i] or x_new[i] > ub[i]:
                    x_new[i] = 0.5 * (lb[i] + ub[i])
            f_new = _resid(x_new, a)
            nfev += 1
            step_h_norm = _norm(step_h)
            finite = True
            for i in range(m):
                if not np.isfinite(f_new[i]):
                    finite = False
                    break
            if not finite:
                delta = 0.25 * step_h_norm
                continue
            cost_new = 0.5 * np.dot(f_new, f_new)
            actual_reduction = cost - cost_new
            # update_tr_radius
            if predicted_reduction > 0:
                ratio = actual_reduction / predicted_reduction
            elif predicted_reduction == actual_reduction and actual_reduction == 0:
                ratio = 1.0
            else:
                ratio = 0.0
            delta_new = delta
            if ratio < 0.25:
                delta_new = 0.25 * step_h_norm
            elif ratio > 0.75 and step_h_norm > 0.95 * delta:
                delta_new = 2.0 * delta
            # check_termination
            step_norm = _norm(step)
            ftol_ok = actual_reduction < ftol * cost and ratio > 0.25
            xtol_ok = step_norm < xtol * (xtol + _norm(x))
            if ftol_ok and xtol_ok:
                status = 4
            elif ftol_ok:
                status = 2
            elif xtol_ok:
                status = 3
            if status != -99:
                break
            alpha *= delta / delta_new
            delta = delta_new
        if actual_reduction > 0:
            x = x_new
            f = f_new
            cost = cost_new
            J = _jacobian(a, x, f, lb, ub, rel_step)
            g = J.T.dot(f)
    if status == -99:
        status = 0
    return x, cost, nfev, status


def trf_record(x0, lo, hi, x_scale, *, codes, k, F0, k3, fixed_fb, d_start, load, t, d, spp, diff_step,
               max_nfev, xtol, ftol, gtol=1e-8):
    """Bounded least-squares fit of one record's model (:func:`record_residual`) from ``x0``:
    the solution vector, as ``least_squares(...).x`` with the same options.

    Raises ValueError where SciPy would (a residual not finite at the start, a degenerate
    trust-region step)."""
    args = (np.asarray(codes, np.int64), float(k), float(F0), float(k3), float(fixed_fb), float(d_start),
            float(load), np.ascontiguousarray(t, float), np.ascontiguousarray(d, float), float(spp))
    x, _, _, _ = _trf(args, np.asarray(x0, float), np.asarray(lo, float), np.asarray(hi, float),
                      np.asarray(x_scale, float), float(diff_step), float(ftol), float(xtol), float(gtol),
                      int(max_nfev))
    return x

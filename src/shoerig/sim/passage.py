"""One pass of the shoegear along the conductor rail (paper §6–8): FEM rail, penalty contact, Newmark-β.

The rail is the Hermite-element beam of :mod:`shoerig.sim.fem`; the shoe is
the one-degree-of-freedom lever of :mod:`shoerig.shoegear` (spring law,
viscous and quadratic damping, dry friction with stiction, cable stop), its
base carried along at constant speed ``v``.

Geometry along the contact normal (positive in the direction the shoe's
spring pushes the plate, toward the rail): the plate sits ``-d`` from the
stop (``d`` its deflection [m]); the rail's contact surface sits at
``-(d_w + p_0) + r(x) + w(x, t)`` with ``r`` the surface rise of the profile
(end ramps, irregularity), ``w`` the rail's displacement in the same
direction and ``d_w`` the working deflection, where the spring gives the
nominal force on a rigid flat rail. The penetration is

.. math::

    p = d_w + p_0 - r(x) - w(x, t) - d, \\qquad f_c = k_c \\max(p, 0),

with ``p_0 = N / k_c`` so that the shoe at rest on a rigid flat rail presses
with exactly the nominal force ``N`` (EN 50318 penalty contact, default
``k_c`` = 50 kN/m). The contact force pushes the rail with ``f_c`` through the
Hermite shape functions at the contact point (the moving-load vector of
Eq. 26) and the plate with ``-f_c``:

.. math::

    M \\ddot u + C \\dot u + K u = \\mathbf N(vt)^T f_c, \\qquad
    m \\ddot d = f_c - F_s(d) - c \\dot d - c_2 \\dot d|\\dot d| - F_f + F_{stop}.

Time integration is Newmark-β with β = 1/4, γ = 1/2 (Eqs. 20–21), implicit in
everything, contact included. The structure is exploited: the rail's
effective stiffness ``K + 4M/h² + 2C/h`` is constant, so it is factorised once
(sparse LU) and each step needs one solve with two right-hand sides (the
predictor and the unit contact load). The rail's response is then linear in
``f_c``, ``w_c = w_pred + g f_c``, and the whole nonlinear step — unilateral
contact, nonlinear spring, stop, and dry friction as a set-valued law (the
plate sticks while the net force stays inside the break-away force) —
reduces to one monotone scalar equation in the plate's new deflection,
solved to machine precision. Nothing is linearised or lagged, so results
converge with the time step.

The cable stop is a penalty spring–dashpot (:func:`shoerig.shoegear.stop_penalty`)
with the shoe's restitution.

Units: SI.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.linalg import cholesky_banded, get_blas_funcs, get_lapack_funcs
from scipy.optimize import brentq

from ..errors import ParameterError
from ..shoegear import Shoegear, damping_force, rest_deflection, spring_force, stop_penalty
from .fem import RailMesh

__all__ = ["Profile", "PassResult", "simulate_pass", "working_deflection"]


@dataclass(frozen=True)
class Profile:
    """Contact-surface rise along the rail [m], piecewise linear plus sine irregularity.

    Attributes
    ----------
    x : ndarray
        Breakpoints [m], increasing.
    rise : ndarray
        How far the surface stands toward the shoe's free position above the
        flat section, at each breakpoint [m].
    irregularity : tuple of (wavelength [m], amplitude [m], phase [rad])
        Vertical irregularity added everywhere.
    """

    x: np.ndarray = field(default_factory=lambda: np.array([0.0, 1.0]))
    rise: np.ndarray = field(default_factory=lambda: np.zeros(2))
    irregularity: tuple = ()

    def __post_init__(self):
        x, r = np.asarray(self.x, float), np.asarray(self.rise, float)
        if x.ndim != 1 or x.shape != r.shape or x.size < 2 or np.any(np.diff(x) <= 0):
            raise ParameterError("profile: needs two or more (x, rise) pairs with increasing x")
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "rise", r)

    def __call__(self, x):
        """Rise [m] at positions x [m]."""
        x = np.asarray(x, float)
        r = np.interp(x, self.x, self.rise)
        for lam, amp, ph in self.irregularity:
            r = r + amp * np.sin(2 * np.pi * x / lam + ph)
        return r

    def flat_section(self):
        """(start, end) [m] of the flat section: from the first to the last breakpoint at zero rise."""
        z = np.flatnonzero(np.abs(self.rise) <= 1e-12)
        if z.size == 0:
            return float(self.x[0]), float(self.x[-1])
        return float(self.x[z[0]]), float(self.x[z[-1]])


@dataclass
class PassResult:
    """Time histories of one pass, sampled at every time step.

    Attributes
    ----------
    t : ndarray
        Time [s] from the start.
    x : ndarray
        Contact-point position along the rail [m].
    contact_force : ndarray
        f_c [N] (0 where the shoe has left the rail).
    deflection, velocity, acceleration : ndarray
        Plate deflection [m], its rate [m/s] and acceleration [m/s²].
    rail_u, rail_acc : ndarray (n, n_points)
        Rail displacement [m] and acceleration [m/s²] at ``output_points``.
    rail_acc_max : ndarray
        Largest rail acceleration over all nodes at each step [m/s²].
    output_points : ndarray
        [m].
    speed : float
        [m/s].
    time_step : float
        [s].
    working_deflection : float
        d_w [m].
    """

    t: np.ndarray
    x: np.ndarray
    contact_force: np.ndarray
    deflection: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    rail_u: np.ndarray
    rail_acc: np.ndarray
    rail_acc_max: np.ndarray
    output_points: np.ndarray
    speed: float
    time_step: float
    working_deflection: float = float("nan")


def working_deflection(shoe: Shoegear, nominal_force: float) -> float:
    """Plate deflection [m] at which the spring gives the nominal contact force [N].

    The shoe's base is set at this height above the flat section (friction
    taken out). A nominal force at or below the threshold cannot lift the
    plate off its stop, and is refused.
    """
    if not nominal_force > shoe.threshold_force:
        raise ParameterError(f"nominal contact force {nominal_force} N must exceed the threshold "
                             f"{shoe.threshold_force} N, or the plate never leaves its stop")
    return rest_deflection(nominal_force, shoe)


class _Point:
    """Hermite interpolation of the rail's free DOFs at one position (scalar arithmetic: hot loop)."""

    __slots__ = ("idx", "w")

    def __init__(self, nodes, gmap, x):
        e = min(max(bisect.bisect_right(nodes, x) - 1, 0), len(nodes) - 2)
        le = nodes[e + 1] - nodes[e]
        s = (x - nodes[e]) / le
        s2, s3 = s * s, s * s * s
        w = (1 - 3 * s2 + 2 * s3, le * (s - 2 * s2 + s3), 3 * s2 - 2 * s3, le * (s3 - s2))  # hermite_shape
        idx = gmap[2 * e: 2 * e + 4]
        keep = idx >= 0
        self.idx, self.w = idx[keep], np.array(w)[keep]

    def __call__(self, u):
        return float(self.w @ u[self.idx])


def _banded_upper(A, nf):
    """Upper banded storage (LAPACK 'U') of a symmetric sparse matrix."""
    A = sp.coo_matrix(A)
    keep = A.col >= A.row
    r, c, v = A.row[keep], A.col[keep], A.data[keep]
    bw = int((c - r).max()) if v.size else 0
    ab = np.zeros((bw + 1, nf))
    np.add.at(ab, (bw + r - c, c), v)
    return ab


def simulate_pass(mesh: RailMesh, speed: float, *, shoe: Shoegear | None = None,
                  nominal_force: float = 130.0, constant_force: bool = False,
                  profile: Profile | None = None, contact_stiffness: float = 5.0e4,
                  time_step: float = 1e-4, output_points=(), rail_damping=(0.0, 0.0),
                  x_start: float | None = None, x_end: float | None = None,
                  solver: str = "sparse") -> PassResult:
    """Pass a shoe (or a constant force) along the rail at constant speed.

    Parameters
    ----------
    mesh : RailMesh
        Rail from :func:`shoerig.sim.fem.build_rail`.
    speed : float
        v [m/s], > 0.
    shoe : Shoegear
        Plate-equivalent shoegear; required unless ``constant_force``.
    nominal_force : float
        N [N]: the contact force of the shoe at rest on a rigid flat rail,
        or the moving force itself with ``constant_force``.
    constant_force : bool
        Move a constant force ``nominal_force`` instead of a shoe (Frýba's case).
    profile : Profile
        Contact-surface rise; None is a flat rail.
    contact_stiffness : float
        k_c [N/m], > 0.
    time_step : float
        Largest step h [s]; the pass is cut into equal steps no longer than it.
    output_points : sequence of float
        Rail positions [m] where displacement and acceleration are recorded.
    rail_damping : (alpha, beta)
        Rayleigh damping C = αM + βK of the rail [1/s, s].
    x_start, x_end : float
        Contact-point path [m]; default the whole rail.
    solver : {"sparse", "dense"}
        "sparse" factorises the effective stiffness once; "dense" is the
        straightforward reference that solves the dense system every step
        (same results, for the benchmark).
    """
    L = float(mesh.nodes[-1])
    x0 = float(mesh.nodes[0]) if x_start is None else float(x_start)
    x1 = L if x_end is None else float(x_end)
    if not speed > 0:
        raise ParameterError(f"speed must be positive [m/s], got {speed}")
    if not (mesh.nodes[0] <= x0 < x1 <= L):
        raise ParameterError(f"path {x0}…{x1} m must lie on the rail (0…{L} m)")
    if not time_step > 0 or not contact_stiffness > 0:
        raise ParameterError("time step and contact stiffness must be positive")
    if not constant_force and shoe is None:
        raise ParameterError("simulate_pass: give a shoe, or constant_force=True")
    if solver not in ("sparse", "dense"):
        raise ParameterError(f"solver must be 'sparse' or 'dense', got {solver!r}")
    profile = profile or Profile(np.array([mesh.nodes[0], L]), np.zeros(2))
    v = float(speed)
    n = max(1, int(math.ceil((x1 - x0) / v / time_step - 1e-9)))
    h = (x1 - x0) / v / n

    ndof_all = 2 * len(mesh.nodes)
    gmap = np.full(ndof_all, -1)
    gmap[mesh.free] = np.arange(len(mesh.free))
    nf = len(mesh.free)
    K, M = mesh.K.tocsc(), mesh.M.tocsc()
    alpha, beta_r = rail_damping
    C = alpha * M + beta_r * K
    c0, c1, c2 = 4.0 / h**2, 2.0 / h, 4.0 / h
    Keff = (K + c0 * M + c1 * C).tocsc()
    if solver == "sparse":
        # SPD and banded (Hermite DOFs in node order): one Cholesky factor for the whole pass
        cb = cholesky_banded(_banded_upper(Keff, nf))
        pbtrs = get_lapack_funcs("pbtrs", (cb,))

        def solve(b):
            x, info = pbtrs(cb, b, lower=0)
            return x
    else:
        Kd = Keff.toarray()

        def solve(b):
            return np.linalg.solve(Kd, b)

    wdofs = gmap[0::2]
    wdofs = wdofs[wdofs >= 0]
    outs = [_Point(mesh.nodes.tolist(), gmap, xp) for xp in output_points]
    P = float(nominal_force)
    kc = float(contact_stiffness)

    # --- the shoe
    if not constant_force:
        m = shoe.equivalent_mass
        dw = working_deflection(shoe, P)
        p0 = P / kc
        kst, cst = stop_penalty(shoe)
        fh, fc = shoe.breakaway_force, shoe.coulomb_friction
        d_stop = shoe.stop_deflection
    else:
        dw = float("nan")

    # --- initial state: at rest, in static equilibrium at x0 (friction-free)
    nodes = mesh.nodes.tolist()
    pt = _Point(nodes, gmap, x0)
    unit = np.zeros(nf)
    unit[pt.idx] = pt.w
    Ks = spla.splu(K) if nf else None
    y0 = Ks.solve(unit)
    g0 = float(pt.w @ y0[pt.idx])
    if constant_force:
        f = P
        d = dv = da = 0.0
    else:
        A0 = dw + p0 - float(profile(x0))

        def static_res(dd):
            ff = kc * max(A0 - dd, 0.0) / (1.0 + kc * g0)
            return float(spring_force(dd, shoe)) - kst * max(d_stop - dd, 0.0) - ff

        lo, hi = d_stop - 2 * P / kst - 1e-3, max(A0, d_stop) + 1e-12  # S(hi) > 0, no contact force there
        d = brentq(static_res, lo, hi, xtol=1e-15, rtol=1e-15)
        f = kc * max(A0 - d, 0.0) / (1.0 + kc * g0)
        dv = da = 0.0
    u = y0 * f
    ur = np.zeros(nf)
    ar = np.zeros(nf)

    out = {k: np.empty(n + 1) for k in ("t", "x", "f", "d", "v", "a", "amax")}
    U = np.empty((n + 1, len(outs)))
    Aout = np.empty((n + 1, len(outs)))

    def record(i, tt):
        out["t"][i], out["x"][i], out["f"][i] = tt, x0 + v * tt, f
        out["d"][i], out["v"][i], out["a"][i] = d, dv, da
        out["amax"][i] = float(np.abs(ar[wdofs]).max()) if wdofs.size else 0.0
        for j, op in enumerate(outs):
            U[i, j] = op(u)
            Aout[i, j] = op(ar)

    record(0, 0.0)
    # everything that depends only on the step's position, for all steps at once
    xs = x0 + v * h * np.arange(n + 1)
    rises = profile(xs)
    nodes_a = mesh.nodes
    el = np.clip(np.searchsorted(nodes_a, xs, side="right") - 1, 0, len(nodes_a) - 2)
    le = nodes_a[el + 1] - nodes_a[el]
    sl = (xs - nodes_a[el]) / le
    W = np.stack([1 - 3 * sl**2 + 2 * sl**3, le * (sl - 2 * sl**2 + sl**3), 3 * sl**2 - 2 * sl**3,
                  le * (sl**3 - sl**2)], axis=1)  # Hermite shape functions (fem.hermite_shape)
    IDX = gmap[2 * el[:, None] + np.arange(4)]
    W[IDX < 0] = 0.0                              # pinned DOFs carry nothing
    IDX[IDX < 0] = 0
    Wl, IDXl = W.tolist(), IDX.tolist()
    Mb = _banded_upper(M, nf)
    sbmv = get_blas_funcs("sbmv", (Mb,))
    kb = Mb.shape[0] - 1
    rhs = np.empty((nf, 2))
    col = rhs[:, 1]
    for i in range(1, n + 1):
        tt = i * h
        w0, w1, w2, w3 = Wl[i]
        i0, i1, i2, i3 = IDXl[i]
        pred = sbmv(kb, 1.0, Mb, c0 * u + c2 * ur + ar)
        if alpha or beta_r:
            pred += C @ (c1 * u + ur)
        rhs[:, 0] = pred
        col[:] = 0.0
        col[i0] += w0
        col[i1] += w1
        col[i2] += w2
        col[i3] += w3
        sol = solve(rhs)
        upred, y = sol[:, 0], sol[:, 1]
        if constant_force:
            f = P
        else:
            g = w0 * y[i0] + w1 * y[i1] + w2 * y[i2] + w3 * y[i3]
            A = dw + p0 - rises[i] - (w0 * upred[i0] + w1 * upred[i1] + w2 * upred[i2] + w3 * upred[i3])
            keff = kc / (1.0 + kc * g)
            d, dv, da, f = _shoe_step(shoe, m, h, d, dv, da, float(A), float(keff), kst, cst, d_stop, fh, fc)
        u_new = upred + f * y
        a_new = c0 * (u_new - u) - c2 * ur - ar
        ur = ur + 0.5 * h * (ar + a_new)
        u, ar = u_new, a_new
        record(i, tt)
    return PassResult(out["t"], out["x"], out["f"], out["d"], out["v"], out["a"], U, Aout, out["amax"],
                      np.asarray(output_points, float), v, h, dw)


def _shoe_step(shoe, m, h, d0, v0, a0, A, keff, kst, cst, d_stop, fh, fc):
    """One implicit Newmark step of the plate against the condensed rail.

    Unknown: the new deflection ``d``; then ``v = 2(d - d0)/h - v0``,
    ``a = 4(d - d0 - h v0)/h² - a0`` and ``f_c = k_eff max(A - d, 0)``.
    Friction is set-valued at ``v = 0``: the plate sticks (at ``d*``) when the
    net force there is within the break-away force, else it slides with
    ``Fc`` against the motion. The residual is strictly increasing in ``d``
    (inertia 4m/h² dominates), so a safeguarded Newton iteration on the
    bracketing interval finds its root to round-off. Returns (d, v, a, f_c).
    """
    mc = 4.0 * m / h**2
    k_lin, k3 = shoe.stiffness, shoe.cubic_stiffness
    cv, cq = shoe.viscous_damping, shoe.quadratic_damping

    def r0(dd):
        vd = 2.0 * (dd - d0) / h - v0
        ad = 4.0 * (dd - d0 - h * v0) / h**2 - a0
        val = m * ad + spring_force(dd, shoe) + damping_force(vd, shoe)
        der = mc + k_lin + 3.0 * k3 * dd * dd + (cv + 2.0 * cq * abs(vd)) * 2.0 / h
        if dd < d_stop:
            st = kst * (d_stop - dd) - cst * vd
            if st > 0:
                val -= st
                der += kst + 2.0 * cst / h
        if A > dd:
            val -= keff * (A - dd)
            der += keff
        return val, der

    ds = d0 + 0.5 * h * v0            # the deflection at which the new velocity is zero
    rs, der = r0(ds)
    if fh > 0 and abs(rs) <= fh:
        d = ds                         # stuck: friction holds the net force
    else:
        target = fc if rs > 0 else -fc  # sliding: r0(d) = +Fc (moving back) or -Fc (forward)
        if rs == target:
            d = ds
        else:
            # bracket: r0 - target changes sign between ds and ds + step (slope >= 4m/h² - |softening|)
            lo_v = rs - target
            step = -(lo_v / mc) * 1.5 - np.sign(lo_v) * 1e-15
            far = ds + step
            k = 0
            while np.sign(r0(far)[0] - target) == np.sign(lo_v):
                far = ds + step * 2.0 ** (k + 1)
                k += 1
                if k > 60:
                    raise RuntimeError("shoe step: no bracket (time step far too long?)")
            a, b = (ds, far) if ds < far else (far, ds)
            d = ds - lo_v / der
            for _ in range(100):
                if not a < d < b:
                    d = 0.5 * (a + b)
                val, der = r0(d)
                val -= target
                if val == 0.0:
                    break
                if val > 0:
                    b = d
                else:
                    a = d
                dn = d - val / der
                if abs(dn - d) <= 4e-16 * max(1.0, abs(d)) or b - a <= 4e-16 * max(1.0, abs(d)):
                    d = dn if a <= dn <= b else d
                    break
                d = dn
    vd = 2.0 * (d - d0) / h - v0
    ad = 4.0 * (d - d0 - h * v0) / h**2 - a0
    return d, vd, ad, keff * max(A - d, 0.0)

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

Issue #13: the time loop is compiled by Numba (:func:`_pass_kernel`, ~8× the
Python stepper, which stays reachable as ``engine="python"`` and agrees to
1e-6 N); the contact may be damped (a dashpot ``c = 2ζ sqrt(k_c m)`` of the
plate-on-contact mode, acting only while the surfaces overlap, never pulling)
and may have the paper's two points (§7, Fig. 24) at the ends of the sliding
plate, each with half of ``k_c``; several points make each step's contact a
small complementarity problem, still inside the one monotone scalar equation.
The step follows the contact: at most 1/40 of the plate-on-contact period.

Units: SI.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.linalg import cho_solve_banded, cholesky_banded, get_blas_funcs, get_lapack_funcs
from scipy.optimize import brentq

from ..errors import ParameterError
from ..shoegear import Shoegear, damping_force, law_kernel, rest_deflection, spring_force, stop_penalty
from .fem import RailMesh

__all__ = ["Profile", "PassResult", "simulate_pass", "working_deflection", "contact_time_step", "contact_damping",
           "CONTACT_STEPS_PER_PERIOD", "PLATE_LENGTH", "warm_up"]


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
    radius : float
        Radius [m] of the circular (parabolic) transitions that round every
        interior breakpoint; 0 (default) keeps the kinks. A transition of
        slope change Δs spans ``R|Δs|/2`` either side of its breakpoint; the
        surface's curvature there is 1/R, so a plate riding it at speed v needs
        an acceleration v²/R, against a kink's impulse.
    transition_length : float
        Or: every transition spans this length [m], centred on its breakpoint
        (``[rail] transition_length_m``; radius ``L/|Δs|``). At most one of
        ``radius`` and ``transition_length`` is non-zero. Either way the
        transition is the parabola tangent to both segments at its ends, so
        the shoe's base meets no jump of slope (a kink gives it ``v Δs``).
    """

    x: np.ndarray = field(default_factory=lambda: np.array([0.0, 1.0]))
    rise: np.ndarray = field(default_factory=lambda: np.zeros(2))
    irregularity: tuple = ()
    radius: float = 0.0
    transition_length: float = 0.0

    def __post_init__(self):
        x, r = np.asarray(self.x, float), np.asarray(self.rise, float)
        if x.ndim != 1 or x.shape != r.shape or x.size < 2 or np.any(np.diff(x) <= 0):
            raise ParameterError("profile: needs two or more (x, rise) pairs with increasing x")
        object.__setattr__(self, "x", x)
        object.__setattr__(self, "rise", r)
        for name in ("radius", "transition_length"):
            val = getattr(self, name)
            if not (val >= 0 and math.isfinite(val)):
                raise ParameterError(f"profile: transition {name} must be finite and >= 0 [m], got {val}")
        if self.radius and self.transition_length:
            raise ParameterError("profile: give a transition radius or a transition length, not both")
        half = self._half_lengths()
        if half.size and np.any(half[:-1] + half[1:] > np.diff(x)[1:-1] + 1e-12) or \
                (half.size and (x[1] - half[0] < x[0] or x[-2] + half[-1] > x[-1])):
            what = (f"radius {self.radius} m" if self.radius else f"length {self.transition_length} m")
            raise ParameterError(f"profile: transitions of {what} overlap or leave the profile "
                                 f"(segments down to {np.diff(x).min():g} m)")

    def _half_lengths(self):
        """Half-length [m] of the transition at each interior breakpoint (0 where the slope does not change)."""
        ds = np.abs(np.diff(np.diff(self.rise) / np.diff(self.x)))
        if self.transition_length:
            return np.where(ds > 0, self.transition_length / 2, 0.0)
        return self.radius * ds / 2

    def _blends(self):
        """(breakpoint [m], slope change [-], half-length [m]) of each rounded breakpoint."""
        if not (self.radius or self.transition_length):
            return ()
        ds = np.diff(np.diff(self.rise) / np.diff(self.x))
        return tuple((xk, dk, a) for xk, dk, a in zip(self.x[1:-1], ds, self._half_lengths()) if dk != 0)

    def __call__(self, x):
        """Rise [m] at positions x [m]."""
        x = np.asarray(x, float)
        r = np.interp(x, self.x, self.rise)
        for xk, dk, a in self._blends():
            z = x - xk
            r = r + np.where(np.abs(z) < a, dk * ((z + a) ** 2 / (4 * a) - np.maximum(z, 0.0)), 0.0)
        for lam, amp, ph in self.irregularity:
            r = r + amp * np.sin(2 * np.pi * x / lam + ph)
        return r

    def slope(self, x):
        """Slope dr/dx [-] at positions x [m] (a breakpoint takes the segment to its right)."""
        x = np.asarray(x, float)
        seg = np.clip(np.searchsorted(self.x, x, side="right") - 1, 0, self.x.size - 2)
        out = (self.rise[seg + 1] - self.rise[seg]) / (self.x[seg + 1] - self.x[seg])
        out = np.where((x < self.x[0]) | (x > self.x[-1]), 0.0, out)
        for xk, dk, a in self._blends():
            z = x - xk
            out = out + np.where(np.abs(z) < a, dk * ((z + a) / (2 * a) - (z >= 0)), 0.0)
        for lam, amp, ph in self.irregularity:
            out = out + amp * 2 * np.pi / lam * np.cos(2 * np.pi * x / lam + ph)
        return out

    def flat_section(self):
        """(start, end) [m] of the flat section: from the first to the last breakpoint at zero rise."""
        z = np.flatnonzero(np.abs(self.rise) <= 1e-12)
        if z.size == 0:
            return float(self.x[0]), float(self.x[-1])
        half = {float(xk): a for xk, _, a in self._blends()}   # a rounded end starts flat beyond its transition
        xa, xb = float(self.x[z[0]]), float(self.x[z[-1]])
        return xa + half.get(xa, 0.0), xb - half.get(xb, 0.0)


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
    point_forces : ndarray (n, n_contact_points) or None
        Force [N] at each contact point (compiled engine; they sum to ``contact_force``).
    point_offsets : ndarray or None
        Contact points' positions relative to ``x`` [m].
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
    point_forces: np.ndarray | None = None
    point_offsets: np.ndarray | None = None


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


def _banded_upper(A, nf, bw=None):
    """Upper banded storage (LAPACK 'U') of a symmetric sparse matrix (bandwidth ``bw``, or its own)."""
    A = sp.coo_matrix(A)
    keep = A.col >= A.row
    r, c, v = A.row[keep], A.col[keep], A.data[keep]
    if bw is None:
        bw = int((c - r).max()) if v.size else 0
    ab = np.zeros((bw + 1, nf))
    np.add.at(ab, (bw + r - c, c), v)
    return ab


#: Steps per period of the plate-on-contact mode: the automatic time step (:func:`contact_time_step`).
#: Newmark's trapezoidal rule lengthens a period by (ωh)²/12: 0.2 % at 40 steps.
CONTACT_STEPS_PER_PERIOD = 40.0

#: Length of the sliding plate along the rail [m]: the spacing of the paper's two contact points
#: (§7, Fig. 24: one at each end of the plate). The paper gives the plate's section as
#: 150 mm × 50 mm (§5); its 150 mm side runs along the rail.
PLATE_LENGTH = 0.150

_ENGINES = ("numba", "python")


def contact_time_step(shoe: Shoegear, contact_stiffness: float,
                      steps_per_period: float = CONTACT_STEPS_PER_PERIOD) -> float:
    """Longest time step [s] that resolves the plate-on-contact mode.

    ``T_c / n`` with ``T_c = 2π sqrt(m / (k_c + k))``: the plate's equivalent
    mass m [kg] on the contact stiffness k_c [N/m] in parallel with its own
    spring k [N/m] over a rigid rail (the stiffest the mode can be: the rail's
    compliance in series only lowers it). At the paper's 50 kN/m this is
    0.85 ms, longer than the default 0.1 ms step, so it binds only for stiffer
    contacts (k_c = 1e9 N/m: 6.0 µs).
    """
    return 2.0 * math.pi * math.sqrt(shoe.equivalent_mass / (contact_stiffness + shoe.stiffness)) / steps_per_period


def contact_damping(contact_stiffness: float, mass: float, damping_ratio: float) -> float:
    """Contact dashpot c = 2ζ sqrt(k_c m) [N s/m] of the plate-on-contact mode.

    ``k_c`` [N/m], the plate's equivalent mass ``m`` [kg], damping ratio ζ [-]
    of the mode the plate makes on the penalty spring (29 Hz and ζ ≈ 0.005
    from the shoe's own damping on the paper's 50 kN/m). A fixed ζ gives a
    fixed coefficient of restitution of the plate's impact on the rail
    whatever k_c (:func:`shoerig.shoegear._clamped_restitution`), so a stiffer
    penalty tends to a rigid contact with that restitution instead of an
    elastic (ζ = 0: e = 1) one.
    """
    return 2.0 * damping_ratio * math.sqrt(contact_stiffness * mass)


def simulate_pass(mesh: RailMesh, speed: float, *, shoe: Shoegear | None = None,
                  nominal_force: float = 130.0, constant_force: bool = False,
                  profile: Profile | None = None, contact_stiffness: float = 5.0e4,
                  time_step: float = 1e-4, output_points=(), rail_damping=(0.0, 0.0),
                  x_start: float | None = None, x_end: float | None = None,
                  solver: str = "sparse", engine: str | None = None, contact_damping_ratio: float = 0.0,
                  contact_points: int = 1, point_spacing: float = PLATE_LENGTH,
                  steps_per_contact_period: float = CONTACT_STEPS_PER_PERIOD,
                  whole_steps: bool = False) -> PassResult:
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
        Move a constant force ``nominal_force`` instead of a shoe (Frýba's
        case); applied at the plate's centre whatever ``contact_points``.
    profile : Profile
        Contact-surface rise; None is a flat rail.
    contact_stiffness : float
        k_c [N/m], > 0: the whole plate's penalty stiffness (Eq. 31), shared
        equally by its contact points.
    time_step : float
        Largest step h [s]; the pass is cut into equal steps no longer than
        it, nor than :func:`contact_time_step` (the plate-on-contact period
        over ``steps_per_contact_period``).
    output_points : sequence of float
        Rail positions [m] where displacement and acceleration are recorded.
    rail_damping : (alpha, beta)
        Rayleigh damping C = αM + βK of the rail [1/s, s].
    x_start, x_end : float
        Path of the plate's centre [m]; default the whole rail.
    solver : {"sparse", "dense"}
        "sparse" factorises the effective stiffness once; "dense" is the
        straightforward reference that solves the dense system every step
        (same results, for the benchmark; Python engine only).
    engine : {"numba", "python"}
        "numba" (default; "python" with ``solver="dense"``): the time loop
        compiled (:func:`_pass_kernel`, banded Cholesky substitution written
        out in it); "python": the reference stepper as it was before, one
        undamped contact point (the compiled engine matches it to 1e-6 N,
        tests/test_passage.py).
    contact_damping_ratio : float
        ζ [-] of the plate-on-contact mode: a dashpot c = 2ζ sqrt(k_c m)
        (:func:`contact_damping`) beside the penalty spring. The contact force
        ``max(k_c p + c ṗ, 0)`` acts only while the surfaces overlap (p > 0)
        and never pulls; ṗ is the penetration's total rate, convective terms
        (profile slope, rail slope) included.
    contact_points : {1, 2}
        One contact point at the plate's centre, or the paper's two (§7,
        Fig. 24) at ``±point_spacing/2`` about it, each with half of k_c and
        of c, so that the nominal force splits equally on a flat rail and the
        working height is unchanged.
    point_spacing : float
        Distance between the two points [m] (default :data:`PLATE_LENGTH`).
    steps_per_contact_period : float
        Steps per plate-on-contact period (0 turns the automatic step off).
    whole_steps : bool
        Take steps of exactly the largest step h and end the path at
        ``x_end`` or up to one step ``v h`` beyond it (never beyond the
        rail), instead of shortening h so that the path ends at ``x_end``.
        Passes at several speeds then share one h, so the factorised rail
        operators are reused (a one-entry cache keyed by the mesh, h and
        the rail damping): the Monte Carlo's walks use it.

    Notes
    -----
    Penetration of point j at ``x_j`` (Eqs. 31–32 with the working height):
    ``p_j = d_w + p_0 - r(x_j) - w(x_j, t) - d``, ``p_0 = N/k_c``; the plate
    is set where it presses the nominal force N into the penalty on a rigid
    flat rail. For one undamped point the force is ``k_c max(p, 0)``; in
    general each point is off (``f_j = 0``; ``p_j <= 0`` or the spring–dashpot
    force ``k_c p_j + c ṗ_j <= 0``), pressing (``f_j = k_c p_j + c ṗ_j > 0``,
    ``p_j >= 0``), or closed (``p_j = 0`` with ``0 <= f_j <= k_c p_j + c ṗ_j``:
    the dashpot would push the rail away faster than it can move, so the
    surfaces just touch). The rail's response is linear in the point forces,
    so each step's contact is a small complementarity problem, solved exactly
    inside the plate's monotone scalar equation.
    """
    if not speed > 0:
        raise ParameterError(f"speed must be positive [m/s], got {speed}")
    if not time_step > 0 or not contact_stiffness > 0:
        raise ParameterError("time step and contact stiffness must be positive")
    if not constant_force and shoe is None:
        raise ParameterError("simulate_pass: give a shoe, or constant_force=True")
    engine = engine or ("python" if solver == "dense" else "numba")
    if engine not in _ENGINES:
        raise ParameterError(f"engine must be one of {_ENGINES}, got {engine!r}")
    if engine == "numba" and solver != "sparse":
        raise ParameterError(f"the compiled engine solves with the banded factor: solver 'sparse', got {solver!r}")
    if contact_points not in (1, 2):
        raise ParameterError(f"contact_points must be 1 or 2, got {contact_points!r}")
    if not contact_damping_ratio >= 0 or not math.isfinite(contact_damping_ratio):
        raise ParameterError(f"contact damping ratio must be finite and >= 0, got {contact_damping_ratio}")
    if contact_points == 2 and not point_spacing > 0:
        raise ParameterError(f"point spacing must be positive [m], got {point_spacing}")
    if not steps_per_contact_period >= 0:
        raise ParameterError(f"steps per contact period must be >= 0, got {steps_per_contact_period}")
    h_max = float(time_step)
    if not constant_force and steps_per_contact_period:
        h_max = min(h_max, contact_time_step(shoe, contact_stiffness, steps_per_contact_period))
    kw = dict(shoe=shoe, nominal_force=nominal_force, constant_force=constant_force, profile=profile,
              contact_stiffness=contact_stiffness, time_step=h_max, output_points=output_points,
              rail_damping=rail_damping, x_start=x_start, x_end=x_end)
    if whole_steps:
        L = float(mesh.nodes[-1])
        x0 = float(mesh.nodes[0]) if x_start is None else float(x_start)
        x1 = L if x_end is None else float(x_end)
        n = max(1, int(math.ceil((x1 - x0) / (speed * h_max) - 1e-9)))
        if x0 + n * speed * h_max <= L:
            kw["x_end"] = x0 + n * speed * h_max
        else:
            whole_steps = False
    if engine == "python":
        if contact_damping_ratio or contact_points != 1:
            raise ParameterError("the Python reference stepper has one undamped contact point: "
                                 "use engine='numba' for contact damping or two points")
        return _simulate_python(mesh, speed, solver=solver, **kw)
    return _simulate_compiled(mesh, speed, damping_ratio=float(contact_damping_ratio),
                              points=1 if constant_force else int(contact_points),
                              spacing=float(point_spacing), whole_steps=whole_steps, **kw)


def warm_up() -> None:
    """Compile (or load from Numba's cache) the compiled time loop in this process.

    A few steps on a tiny rail; call it before forking worker processes so
    that they inherit the machine code instead of each compiling it (a few
    seconds per process the first time after installation, ~1 s to load).
    """
    from .fem import build_rail
    rail = build_rail(1.0, 1e5, 1.0, [0.0, 1.0], math.inf, element_length=0.5)
    shoe = Shoegear(1.0, 100.0, 10.0)
    for pts in (1, 2):
        simulate_pass(rail, 1.0, shoe=shoe, nominal_force=20.0, time_step=0.25, contact_points=pts,
                      point_spacing=0.1)


def _hermite_rows(nodes, gmap, xq):
    """Hermite weights, their x-derivatives [1/m] and free-DOF indices at positions xq [m].

    Returns W, dW (len(xq), 4) and IDX (len(xq), 4) int64; pinned DOFs get
    weight 0 and index 0 (fem.hermite_shape and its derivative).
    """
    el = np.clip(np.searchsorted(nodes, xq, side="right") - 1, 0, len(nodes) - 2)
    le = nodes[el + 1] - nodes[el]
    sl = (xq - nodes[el]) / le
    W = np.stack([1 - 3 * sl**2 + 2 * sl**3, le * (sl - 2 * sl**2 + sl**3), 3 * sl**2 - 2 * sl**3,
                  le * (sl**3 - sl**2)], axis=1)
    dW = np.stack([(-6 * sl + 6 * sl**2) / le, 1 - 4 * sl + 3 * sl**2, (6 * sl - 6 * sl**2) / le,
                   3 * sl**2 - 2 * sl], axis=1)
    IDX = gmap[2 * el[:, None] + np.arange(4)]
    W[IDX < 0] = 0.0
    dW[IDX < 0] = 0.0
    IDX = np.where(IDX < 0, 0, IDX).astype(np.int64)
    return W, dW, IDX


def _simulate_compiled(mesh, speed, *, shoe, nominal_force, constant_force, profile, contact_stiffness,
                       time_step, output_points, rail_damping, x_start, x_end, damping_ratio, points, spacing,
                       whole_steps=False):
    """The pass with the compiled time loop (see :func:`simulate_pass`)."""
    L = float(mesh.nodes[-1])
    x0 = float(mesh.nodes[0]) if x_start is None else float(x_start)
    x1 = L if x_end is None else float(x_end)
    if not (mesh.nodes[0] <= x0 < x1 <= L):
        raise ParameterError(f"path {x0}…{x1} m must lie on the rail (0…{L} m)")
    profile = profile or Profile(np.array([mesh.nodes[0], L]), np.zeros(2))
    v = float(speed)
    n = max(1, int(math.ceil((x1 - x0) / v / time_step - 1e-9)))
    h = (x1 - x0) / v / n
    if whole_steps:     # the path is a whole number of steps h (up to round-off): take h itself
        h = float(time_step)

    nodes = mesh.nodes
    op = _rail_operators(mesh, h, rail_damping)
    h, gmap, nf, damped = op.h, op.gmap, op.nf, op.damped
    c1 = 2.0 / h
    wdofs = op.wdofs
    pts = np.asarray(output_points, float)
    if pts.size:
        OW, _, OIDX = _hermite_rows(nodes, gmap, pts)
    else:
        OW, OIDX = np.zeros((0, 4)), np.zeros((0, 4), np.int64)

    P = float(nominal_force)
    kc = float(contact_stiffness)
    offs = np.array([0.0]) if points == 1 else np.array([-0.5, 0.5]) * spacing
    t = np.arange(n + 1) * h
    xs = x0 + v * t
    xq = (xs[:, None] + offs[None, :]).ravel()
    on = ((xq >= nodes[0]) & (xq <= L)).reshape(n + 1, points)
    W, dW, IDX = _hermite_rows(nodes, gmap, np.clip(xq, nodes[0], L))
    W, dW, IDX = (a.reshape(n + 1, points, 4) for a in (W, dW, IDX))
    W[~on], dW[~on] = 0.0, 0.0
    if constant_force:
        m = 1.0
        dw = float("nan")
        p0 = kst = cst = fh = fc = d_stop = f0 = k = k3 = cv = cq = 0.0
        base = np.zeros((n + 1, 1))
        slope = np.zeros((n + 1, 1))
        kcj = cj = np.zeros(1)
    else:
        m = shoe.equivalent_mass
        dw = working_deflection(shoe, P)
        p0 = P / kc
        kst, cst = stop_penalty(shoe)
        fh, fc = shoe.breakaway_force, shoe.coulomb_friction
        d_stop = shoe.stop_deflection
        f0, k, k3 = shoe.threshold_force, shoe.stiffness, shoe.cubic_stiffness
        cv, cq = shoe.viscous_damping, shoe.quadratic_damping
        base = np.where(on, dw + p0 - profile(xq).reshape(n + 1, points), _OFF_RAIL)
        slope = np.where(on, profile.slope(xq).reshape(n + 1, points), 0.0)
        kcj = np.full(points, kc / points)
        cj = np.full(points, contact_damping(kc, m, damping_ratio) / points)

    # initial state: at rest, in static equilibrium at x0 (friction-free; the rail's static flexibility)
    Ks = op.static
    Y0 = np.zeros((points, nf))
    for j in range(points):
        unit = np.zeros(nf)
        np.add.at(unit, IDX[0, j], W[0, j])
        Y0[j] = Ks.solve(unit)
    G0 = np.array([[W[0, a] @ Y0[b][IDX[0, a]] for b in range(points)] for a in range(points)])
    fpts = np.zeros(points)
    if constant_force:
        d = 0.0
        fpts[0] = P
    else:
        A0 = base[0].copy()
        zeros = np.zeros(points)
        zz = np.zeros((points, points))
        simple = points == 1

        def forces(dd):
            keff0 = kcj[0] / (1.0 + kcj[0] * G0[0, 0])
            F, _ = _contact_forces(dd, A0, zeros, G0, zz, kcj, zeros, c1, simple, keff0, fpts)
            return F

        def static_res(dd):
            return float(spring_force(dd, shoe)) - kst * max(d_stop - dd, 0.0) - forces(dd)

        lo, hi = d_stop - 2 * P / kst - 1e-3, max(A0.max(), d_stop) + 1e-12
        d = brentq(static_res, lo, hi, xtol=1e-15, rtol=1e-15)
        forces(d)
    u0 = fpts @ Y0
    kern = _pass_compiled or _pass_kernel
    F, D, V, Acc, amax, U, AO, FP = kern(
        h, v, *op.factors, op.Kinv, op.MbT, op.CbT, damped, W, dW, IDX, base, slope, OW, OIDX, wdofs, bool(constant_force), P,
        m, f0, k, k3, cv, cq, kst, cst, d_stop, fh, fc, kcj, cj, u0, fpts.copy(), float(d))
    return PassResult(t, xs, F, D, V, Acc, U, AO, amax, pts, v, h, dw, FP, offs)


@dataclass(frozen=True)
class _RailOperators:
    """What a pass needs of the rail at one step h: factorised once, shared by passes at any speed."""

    mesh: object
    h: float
    rail_damping: tuple
    gmap: np.ndarray
    nf: int
    factors: tuple          # _substitution_factors of the banded Cholesky factor of K + c0 M + c1 C
    Kinv: np.ndarray        # K_eff⁻¹ when small (else shape (0, nf))
    MbT: np.ndarray
    CbT: np.ndarray
    damped: bool
    wdofs: np.ndarray
    static: object          # splu(K): the rail's static flexibility for the initial state


_OPERATORS: list = []


def _rail_operators(mesh, h, rail_damping) -> _RailOperators:
    """The rail's factorised Newmark operators at step h [s] (one-entry cache: mesh identity, h, damping).

    A cache hit returns exactly what a fresh computation would: the key is
    the mesh object itself (held by the cache), the step and the Rayleigh
    coefficients, all compared exactly.
    """
    key = (float(h), tuple(float(x) for x in rail_damping))
    if _OPERATORS and _OPERATORS[0].mesh is mesh and (_OPERATORS[0].h, _OPERATORS[0].rail_damping) == key:
        return _OPERATORS[0]
    nodes = mesh.nodes
    gmap = np.full(2 * len(nodes), -1)
    gmap[mesh.free] = np.arange(len(mesh.free))
    nf = len(mesh.free)
    K, M = mesh.K.tocsc(), mesh.M.tocsc()
    alpha, beta_r = key[1]
    C = alpha * M + beta_r * K
    c0, c1 = 4.0 / h**2, 2.0 / h
    Keff = (K + c0 * M + c1 * C).tocsc()
    kb = _banded_upper(Keff, nf).shape[0] - 1
    cb = cholesky_banded(_banded_upper(Keff, nf, kb))
    cbT = np.ascontiguousarray(cb.T)
    # K_eff⁻¹ (symmetric) once, when small: a unit load's response is then 4 columns, not a solve per step
    Kinv = cho_solve_banded((cb, False), np.eye(nf)) if nf <= _INVERSE_DOFS else np.zeros((0, nf))
    MbT = np.ascontiguousarray(_banded_upper(M, nf, kb).T)
    damped = bool(alpha or beta_r)
    CbT = np.ascontiguousarray(_banded_upper(C, nf, kb).T) if damped else np.zeros((1, kb + 1))
    wdofs = gmap[0::2]
    wdofs = wdofs[wdofs >= 0].astype(np.int64)
    op = _RailOperators(mesh, key[0], key[1], gmap, nf, _substitution_factors(cbT), Kinv, MbT, CbT, damped,
                        wdofs, spla.splu(K))
    _OPERATORS[:] = [op]
    return op


#: Largest rail (free DOFs) for which the compiled engine keeps K_eff⁻¹ (8·n² bytes: 50 MB).
_INVERSE_DOFS = 2500

#: Base penetration given to a contact point beyond the rail's ends [m]: it never touches.
_OFF_RAIL = -1.0e30


def _simulate_python(mesh: RailMesh, speed: float, *, shoe: Shoegear | None = None,
                  nominal_force: float = 130.0, constant_force: bool = False,
                  profile: Profile | None = None, contact_stiffness: float = 5.0e4,
                  time_step: float = 1e-4, output_points=(), rail_damping=(0.0, 0.0),
                  x_start: float | None = None, x_end: float | None = None,
                  solver: str = "sparse") -> PassResult:
    """The reference stepper (pure Python, ``engine="python"``): one point, undamped penalty.

    Kept as it was before the compiled loop (issue #13) so that the compiled
    engine can be checked against it; the parameters are those of
    :func:`simulate_pass` with the same names and units, plus ``solver``:
    ``"sparse"`` factorises the effective stiffness once, ``"dense"`` solves
    the dense system every step (same results, for the benchmark).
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


# ------------------------------------------------------------ compiled time loop
# Plain Python, compiled by Numba below (as shoegear.free_response is); the
# force law is shoegear.law_kernel, the one definition (issue #10).

def _sign(x):
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)


def _contact_forces(dd, A, B, G, H, kcj, cj, c1, simple, keff1, fj):
    """Contact forces [N] of the points at plate deflection ``dd`` [m]; fills ``fj``.

    The rail's new displacement is linear in the point forces: the penetration
    of point j is ``p_j = A_j - dd - Σ_k G_jk f_k`` [m] and its rate
    ``ṗ_j = B_j - c1 dd - Σ_k H_jk f_k`` [m/s] (``c1 = 2/h``). Each point is off,
    pressing (``f_j = k_j p_j + c_j ṗ_j``) or closed (``p_j = 0``); the states
    are enumerated (2 or 3 per point, at most 9 for two points) and the one that
    satisfies the complementarity conditions is kept (the least violating, to
    round-off). ``simple`` is the one undamped point: ``f = k_eff max(A - dd, 0)``
    with ``k_eff = k_c/(1 + k_c G)``, as the Python stepper computes it.

    Returns (total force [N], its derivative with respect to dd [N/m]).
    """
    npts = A.shape[0]
    if simple:
        if A[0] > dd:
            fj[0] = keff1 * (A[0] - dd)
            return fj[0], -keff1
        fj[0] = 0.0
        return 0.0, 0.0
    ns = 3 if (cj[0] > 0.0 or cj[npts - 1] > 0.0) else 2
    best, bF, bdF, bf0, bf1 = 1e300, 0.0, 0.0, 0.0, 0.0
    n1 = ns if npts == 2 else 1
    for s0 in range(ns):
        for s1 in range(n1):
            # rows of the linear system  Mx f = r + dr·dd  (2×2; the second row trivial for one point)
            m00, m01, m10, m11 = 1.0, 0.0, 0.0, 1.0
            r0 = dr0 = r1 = dr1 = 0.0
            for j in range(npts):
                s = s0 if j == 0 else s1
                if s == 0:
                    a0, a1, rr, dr = (1.0, 0.0, 0.0, 0.0) if j == 0 else (0.0, 1.0, 0.0, 0.0)
                elif s == 1:
                    a0 = kcj[j] * G[j, 0] + cj[j] * H[j, 0] + (1.0 if j == 0 else 0.0)
                    a1 = (kcj[j] * G[j, 1] + cj[j] * H[j, 1] + (1.0 if j == 1 else 0.0)) if npts == 2 else 0.0
                    rr = kcj[j] * (A[j] - dd) + cj[j] * (B[j] - c1 * dd)
                    dr = -(kcj[j] + cj[j] * c1)
                else:
                    a0 = G[j, 0]
                    a1 = G[j, 1] if npts == 2 else 0.0
                    rr = A[j] - dd
                    dr = -1.0
                if j == 0:
                    m00, m01, r0, dr0 = a0, a1, rr, dr
                else:
                    m10, m11, r1, dr1 = a0, a1, rr, dr
            det = m00 * m11 - m01 * m10
            if det == 0.0:
                continue
            f0 = (r0 * m11 - m01 * r1) / det
            f1 = (m00 * r1 - m10 * r0) / det
            g0 = (dr0 * m11 - m01 * dr1) / det
            g1 = (m00 * dr1 - m10 * dr0) / det
            if npts == 1:
                f1 = g1 = 0.0
            viol = 0.0
            for j in range(npts):
                s = s0 if j == 0 else s1
                fjj = f0 if j == 0 else f1
                gf = G[j, 0] * f0 + (G[j, 1] * f1 if npts == 2 else 0.0)
                hf = H[j, 0] * f0 + (H[j, 1] * f1 if npts == 2 else 0.0)
                p = A[j] - dd - gf
                kv = kcj[j] * p + cj[j] * (B[j] - c1 * dd - hf)
                if s == 0:
                    viol += min(max(p, 0.0) * kcj[j], max(kv, 0.0))
                elif s == 1:
                    viol += max(-fjj, 0.0) + max(-p, 0.0) * kcj[j]
                else:
                    viol += max(-fjj, 0.0) + max(fjj - kv, 0.0)
            if viol < best:
                best, bF, bdF, bf0, bf1 = viol, f0 + f1, g0 + g1, f0, f1
                if viol == 0.0:
                    break
        if best == 0.0:
            break
    fj[0] = bf0
    if npts == 2:
        fj[1] = bf1
    return bF, bdF


def _plate_residual(dd, d0, v0, a0, h, m, f0, k, k3, cv, cq, kst, cst, d_stop, A, B, G, H, kcj, cj, simple,
                    keff1, fj):
    """Newmark residual [N] of the plate at new deflection dd [m] (friction apart) and its slope [N/m]."""
    vd = 2.0 * (dd - d0) / h - v0
    ad = 4.0 * (dd - d0 - h * v0) / h**2 - a0
    val = m * ad + law_kernel(dd, vd, f0, k, k3, cv, cq)
    der = 4.0 * m / h**2 + k + 3.0 * k3 * dd * dd + (cv + 2.0 * cq * abs(vd)) * 2.0 / h
    if dd < d_stop:
        st = kst * (d_stop - dd) - cst * vd
        if st > 0:
            val -= st
            der += kst + 2.0 * cst / h
    F, dF = _contact_forces(dd, A, B, G, H, kcj, cj, 2.0 / h, simple, keff1, fj)
    return val - F, der - dF


def _shoe_step_kernel(d0, v0, a0, h, m, f0, k, k3, cv, cq, kst, cst, d_stop, fh, fc, A, B, G, H, kcj, cj,
                      simple, keff1, fj):
    """One implicit Newmark step of the plate against the condensed rail (as :func:`_shoe_step`).

    Stick when the net force at zero new velocity is within the break-away
    force ``fh`` [N], else slide with ``fc`` [N] against the motion: the
    residual is strictly increasing in the new deflection, and a safeguarded
    Newton iteration on a bracket finds its root to round-off. Returns
    (d [m], v [m/s], a [m/s²]); the point forces [N] are left in ``fj``.
    """
    mc = 4.0 * m / h**2
    ds = d0 + 0.5 * h * v0
    rs, der = _plate_residual(ds, d0, v0, a0, h, m, f0, k, k3, cv, cq, kst, cst, d_stop, A, B, G, H, kcj, cj,
                              simple, keff1, fj)
    if fh > 0 and abs(rs) <= fh:
        d = ds
    else:
        target = fc if rs > 0 else -fc
        if rs == target:
            d = ds
        else:
            lo_v = rs - target
            step = -(lo_v / mc) * 1.5 - _sign(lo_v) * 1e-15
            far = ds + step
            kk = 0
            while _sign(_plate_residual(far, d0, v0, a0, h, m, f0, k, k3, cv, cq, kst, cst, d_stop, A, B, G, H,
                                        kcj, cj, simple, keff1, fj)[0] - target) == _sign(lo_v):
                far = ds + step * 2.0 ** (kk + 1)
                kk += 1
                if kk > 60:
                    raise RuntimeError("shoe step: no bracket (time step far too long?)")
            a, b = (ds, far) if ds < far else (far, ds)
            d = ds - lo_v / der
            for _ in range(100):
                if not a < d < b:
                    d = 0.5 * (a + b)
                val, der = _plate_residual(d, d0, v0, a0, h, m, f0, k, k3, cv, cq, kst, cst, d_stop, A, B, G,
                                           H, kcj, cj, simple, keff1, fj)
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
    _contact_forces(d, A, B, G, H, kcj, cj, 2.0 / h, simple, keff1, fj)
    vd = 2.0 * (d - d0) / h - v0
    ad = 4.0 * (d - d0 - h * v0) / h**2 - a0
    return d, vd, ad


def _sbmv(abT, x, y, add):
    """y (+)= A x for a symmetric banded A in upper storage, transposed: ``abT[j, bw + i - j] = A[i, j]``."""
    n = x.shape[0]
    bw = abT.shape[1] - 1
    if not add:
        for j in range(n):
            y[j] = 0.0
    for j in range(n):
        xj = x[j]
        if bw == 3 and j >= 3:                 # the Hermite beam's bandwidth, written out
            a0, a1, a2 = abT[j, 0], abT[j, 1], abT[j, 2]
            y[j - 3] += a0 * xj
            y[j - 2] += a1 * xj
            y[j - 1] += a2 * xj
            y[j] += abT[j, 3] * xj + a0 * x[j - 3] + a1 * x[j - 2] + a2 * x[j - 1]
        else:
            s = abT[j, bw] * xj
            for i in range(max(0, j - bw), j):
                a = abT[j, bw + i - j]
                y[i] += a * xj
                s += a * x[i]
            y[j] += s


def _substitution_factors(uT):
    """Row factors of the banded Cholesky factor for :func:`_pb_solve` (each row divided by its diagonal).

    ``uT`` is U in transposed upper banded storage (as ``_sbmv``). Returns
    ``rdiag`` (1/U_jj), ``fwd[j, k] = U_{j-bw+k, j}/U_jj`` and
    ``bwd[i, k] = U_{i, i+1+k}/U_ii``, zero where the band leaves the matrix.
    """
    n, bw1 = uT.shape
    bw = bw1 - 1
    rdiag = 1.0 / uT[:, bw]
    fwd = uT[:, :bw] * rdiag[:, None]
    bwd = np.zeros((n, bw))
    for k in range(min(bw, n - 1)):
        bwd[: n - 1 - k, k] = uT[1 + k:, bw - 1 - k] * rdiag[: n - 1 - k]
    for j in range(min(bw, n)):
        fwd[j, : bw - j] = 0.0
    return rdiag, np.ascontiguousarray(fwd), bwd


def _pb_solve(rdiag, fwd, bwd, x):
    """Solve ``UᵀU x = b`` in place; U the banded Cholesky factor given by :func:`_substitution_factors`.

    Forward ``z_j = b_j/U_jj - Σ_k fwd[j,k] z_{j-bw+k}``, back
    ``x_i = z_i/U_ii - Σ_k bwd[i,k] x_{i+1+k}``; the nearest term comes last,
    so each row waits on its neighbour for one multiply-subtract only (the
    substitution is a chain of dependent rows). Bandwidth 3 (the Hermite
    beam) is written out.
    """
    n = x.shape[0]
    bw = fwd.shape[1]
    if bw == 3 and n > 3:
        x[0] = x[0] * rdiag[0]
        x[1] = x[1] * rdiag[1] - fwd[1, 2] * x[0]
        x[2] = x[2] * rdiag[2] - fwd[2, 1] * x[0] - fwd[2, 2] * x[1]
        for j in range(3, n):
            x[j] = x[j] * rdiag[j] - fwd[j, 0] * x[j - 3] - fwd[j, 1] * x[j - 2] - fwd[j, 2] * x[j - 1]
        x[n - 1] = x[n - 1] * rdiag[n - 1]
        x[n - 2] = x[n - 2] * rdiag[n - 2] - bwd[n - 2, 0] * x[n - 1]
        x[n - 3] = x[n - 3] * rdiag[n - 3] - bwd[n - 3, 1] * x[n - 1] - bwd[n - 3, 0] * x[n - 2]
        for i in range(n - 4, -1, -1):
            x[i] = x[i] * rdiag[i] - bwd[i, 2] * x[i + 3] - bwd[i, 1] * x[i + 2] - bwd[i, 0] * x[i + 1]
        return
    for j in range(n):
        s = x[j] * rdiag[j]
        for k in range(bw):
            i = j - bw + k
            if i >= 0:
                s -= fwd[j, k] * x[i]
        x[j] = s
    for i in range(n - 1, -1, -1):
        s = x[i] * rdiag[i]
        for k in range(bw - 1, -1, -1):
            if i + 1 + k < n:
                s -= bwd[i, k] * x[i + 1 + k]
        x[i] = s


def _pass_kernel(h, v, rdiag, fwd, bwd, Kinv, MbT, CbT, damped, W, dW, IDX, base, slope, OW, OIDX, wdofs, constant_force, P,
                 m, f0, k, k3, cv, cq, kst, cst, d_stop, fh, fc, kcj, cj, u0, fp0, d0):
    """The passage's Newmark-β time loop (β = 1/4, γ = 1/2; Eqs. 20–21), compiled.

    Per step: the predictor ``M(c0 u + c2 u̇ + ü) + C(c1 u + u̇)`` and the unit
    loads of the contact points (Hermite weights ``W``, Eq. 26) are solved
    with the banded Cholesky factor of ``K + c0 M + c1 C`` (forward and back
    substitution); the plate and its contact points are then one scalar
    monotone equation (:func:`_shoe_step_kernel`). Units SI; ``base`` [m] is
    ``d_w + p_0 - r(x_j)`` per step and point, ``slope`` [-] the profile's
    slope there. Returns the histories (force [N], d [m], ḋ [m/s], d̈ [m/s²],
    largest rail acceleration [m/s²], rail u and ü at the output points,
    point forces [N]).
    """
    n = W.shape[0] - 1
    npts = W.shape[1]
    nf = u0.shape[0]
    nout = OW.shape[0]
    c0, c1, c2 = 4.0 / h**2, 2.0 / h, 4.0 / h
    F = np.empty(n + 1)
    D = np.empty(n + 1)
    V = np.empty(n + 1)
    Acc = np.empty(n + 1)
    amax = np.empty(n + 1)
    U = np.empty((n + 1, nout))
    AO = np.empty((n + 1, nout))
    FP = np.empty((n + 1, npts))
    u = u0.copy()
    ur = np.zeros(nf)
    ar = np.zeros(nf)
    tmp = np.empty(nf)
    X = np.empty((1 + npts, nf))
    A = np.empty(npts)
    B = np.zeros(npts)
    G = np.zeros((npts, 2))
    H = np.zeros((npts, 2))
    fj = fp0.copy()
    use_inv = Kinv.shape[0] == nf
    rows = np.zeros(4 * npts, np.int64)
    coef = np.zeros(4 * npts)
    nco = 0
    damped_contact = False
    for j in range(npts):
        if cj[j] > 0.0:
            damped_contact = True
    simple = npts == 1 and not damped_contact
    d, dv, da = d0, 0.0, 0.0
    f = 0.0
    for j in range(npts):
        f += fp0[j]
    for i in range(n + 1):
        if i > 0:
            for q in range(nf):
                tmp[q] = c0 * u[q] + c2 * ur[q] + ar[q]
            _sbmv(MbT, tmp, X[0], False)
            if damped:
                for q in range(nf):
                    tmp[q] = c1 * u[q] + ur[q]
                _sbmv(CbT, tmp, X[0], True)
            if use_inv:                          # the unit loads' responses: rows of K_eff⁻¹, never formed
                _pb_solve(rdiag, fwd, bwd, X[0])
            else:
                for j in range(npts):
                    for q in range(nf):
                        X[1 + j, q] = 0.0
                    for a in range(4):
                        X[1 + j, IDX[i, j, a]] += W[i, j, a]
                for r in range(1 + npts):
                    _pb_solve(rdiag, fwd, bwd, X[r])
            if constant_force:
                f = P
                fj[0] = P
            else:
                for j in range(npts):
                    wu = 0.0
                    for a in range(4):
                        wu += W[i, j, a] * X[0, IDX[i, j, a]]
                    A[j] = base[i, j] - wu
                    for kk in range(npts):
                        g = 0.0
                        if use_inv:
                            for a in range(4):
                                for b in range(4):
                                    g += W[i, j, a] * W[i, kk, b] * Kinv[IDX[i, j, a], IDX[i, kk, b]]
                        else:
                            for a in range(4):
                                g += W[i, j, a] * X[1 + kk, IDX[i, j, a]]
                        G[j, kk] = g
                    if damped_contact:
                        nu = nur = dnp = 0.0
                        for a in range(4):
                            q = IDX[i, j, a]
                            nu += W[i, j, a] * u[q]
                            nur += W[i, j, a] * ur[q]
                            dnp += dW[i, j, a] * X[0, q]
                        B[j] = -slope[i, j] * v - c1 * (wu - nu) + nur - v * dnp + c1 * d + dv
                        for kk in range(npts):
                            dg = 0.0
                            if use_inv:
                                for a in range(4):
                                    for b in range(4):
                                        dg += dW[i, j, a] * W[i, kk, b] * Kinv[IDX[i, j, a], IDX[i, kk, b]]
                            else:
                                for a in range(4):
                                    dg += dW[i, j, a] * X[1 + kk, IDX[i, j, a]]
                            H[j, kk] = c1 * G[j, kk] + v * dg
                keff1 = kcj[0] / (1.0 + kcj[0] * G[0, 0])
                d, dv, da = _shoe_step_kernel(d, dv, da, h, m, f0, k, k3, cv, cq, kst, cst, d_stop, fh, fc,
                                              A, B, G, H, kcj, cj, simple, keff1, fj)
                f = 0.0
                for j in range(npts):
                    f += fj[j]
            if use_inv:
                nco = 0
                for j in range(npts):
                    for a in range(4):
                        if W[i, j, a] != 0.0:
                            rows[nco] = IDX[i, j, a]
                            coef[nco] = fj[j] * W[i, j, a]
                            nco += 1
            for q in range(nf):
                un = X[0, q]
                if use_inv:
                    for c in range(nco):
                        un += coef[c] * Kinv[rows[c], q]
                else:
                    for j in range(npts):
                        un += fj[j] * X[1 + j, q]
                an = c0 * (un - u[q]) - c2 * ur[q] - ar[q]
                ur[q] = ur[q] + 0.5 * h * (ar[q] + an)
                u[q] = un
                ar[q] = an
        F[i], D[i], V[i], Acc[i] = f, d, dv, da
        for j in range(npts):
            FP[i, j] = fj[j]
        mx = 0.0
        for q in wdofs:
            if abs(ar[q]) > mx:
                mx = abs(ar[q])
        amax[i] = mx
        for o in range(nout):
            su = sa = 0.0
            for a in range(4):
                su += OW[o, a] * u[OIDX[o, a]]
                sa += OW[o, a] * ar[OIDX[o, a]]
            U[i, o] = su
            AO[i, o] = sa
    return F, D, V, Acc, amax, U, AO, FP


try:  # compiled to machine code (cache=True: once per installation); optional
    import numba as _numba

    _sign = _numba.njit(cache=True)(_sign)
    _contact_forces = _numba.njit(cache=True)(_contact_forces)
    _plate_residual = _numba.njit(cache=True)(_plate_residual)
    _shoe_step_kernel = _numba.njit(cache=True)(_shoe_step_kernel)
    _sbmv = _numba.njit(cache=True)(_sbmv)
    _pb_solve = _numba.njit(cache=True)(_pb_solve)
    _pass_compiled = _numba.njit(cache=True)(_pass_kernel)
except ImportError:  # pragma: no cover - numba is a declared dependency
    _pass_compiled = None

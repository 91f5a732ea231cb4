"""Static identification: stiffness, threshold and friction from static records.

Each static record gives the plate's height under a load approached from
below (loading) or above (unloading). The stop height is the highest
position, shared by the records whose load cannot lift the plate. A plate
that arrived moving down rests where the spring plus friction balance the
load, one that arrived moving up where the spring balances the load plus
friction (see :func:`shoerig.shoegear.rest_deflection`), so above the
threshold

.. math::  P = F_0 + k\\,d + s\\,F_c \\;(+\\,k_3 d^3), \\qquad s = +1 \\text{ loading}, -1 \\text{ unloading},

a linear least-squares problem with one shared slope. The threshold
``F0`` is the load at which the plate leaves the stop with friction taken out,
``Fc`` half the loading/unloading gap as a force (CONTRACT §3), and the
spring's own stiffness follows through the lever ratio (paper §5).
Curvature is kept only when an F-test says the cubic term is needed.

Units: N, m (mm only in the returned tables' ``_mm`` fields).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import math

import numpy as np
from scipy.special import fdtrc

from ..errors import ShoerigInputError

__all__ = ["StaticPoint", "StaticResult", "stop_height", "identify_static"]

#: deflection below which a record counts as resting on the stop [m]
ON_STOP = 0.3e-3
#: significance level of the F-test that admits a cubic term
CUBIC_ALPHA = 0.01
#: static points scattering more than this about the fit [N RMS] (and ten
#: times what their frames' scatter explains) are not at the edges of a
#: Coulomb friction band: the plate stuck inside it (stick-slip, a
#: break-away force above the sliding friction). 0.02 N is 0.013 % of a
#: 150 N load, what a rig's load reading resolves
STICK_SLIP_MIN = 0.02


@dataclass(frozen=True)
class StaticPoint:
    """One static record: load [N], direction, height [m] and its scatter [m]."""

    load: float
    direction: str
    height: float
    scatter: float
    n_frames: int


@dataclass
class StaticResult:
    """Result of :func:`identify_static` (plate-equivalent, SI).

    Attributes
    ----------
    plate_stiffness, plate_stiffness_stderr : float
        Linear term ``k`` [N/m].
    threshold_force, threshold_force_stderr : float
        ``F0`` [N].
    friction_force, friction_force_stderr : float
        ``Fc``: half the loading/unloading gap as a force [N].
    cubic_stiffness, cubic_stiffness_stderr : float
        ``k3`` [N/m^3]; 0 when the data do not support curvature.
    cubic_supported : bool
        Whether the F-test admitted the cubic term.
    cubic_p_value : float
        p-value of that test [-].
    spring_stiffness : float
        Through the lever ratio [N/m].
    stop_height : float
        Plate height at the stop [m].
    points : list of dict
        Per record: load, direction, deflection [mm].
    table : list of dict
        Per load: measured mean deflection, model deflection, difference [mm]
        (the paper's Table 2).
    rms_residual : float
        RMS of the force residuals of the fit [N].
    noise_force : float
        RMS force error [N] that the records' frame scatter alone explains
        (tangent stiffness × scatter / √frames).
    rest_forces, rest_forces_stderr : ndarray
        Net static force ``P - F_s(d)`` on the plate at rest in each record off
        the stop [N] (friction-free spring law of the fit). With Coulomb
        friction only these are ``±Fc`` (the band's edges); a plate at rest
        proves only that its ``|net force|`` is within the break-away force.
    stick_slip : bool
        The points scatter inside the friction band beyond their noise
        (``rms_residual > max(STICK_SLIP_MIN, 10 × noise_force)``): the
        plate stuck where sliding friction alone could not hold it.
    """

    plate_stiffness: float
    plate_stiffness_stderr: float
    threshold_force: float
    threshold_force_stderr: float
    friction_force: float
    friction_force_stderr: float
    cubic_stiffness: float
    cubic_stiffness_stderr: float
    cubic_supported: bool
    cubic_p_value: float
    spring_stiffness: float
    stop_height: float
    points: list = field(default_factory=list)
    table: list = field(default_factory=list)
    rms_residual: float = 0.0
    noise_force: float = 0.0
    rest_forces: np.ndarray = field(default_factory=lambda: np.zeros(0))
    rest_forces_stderr: np.ndarray = field(default_factory=lambda: np.zeros(0))
    stick_slip: bool = False

    @property
    def max_rest_force(self) -> float:
        """A lower bound of the break-away force [N]: the largest ``|net force|``
        at rest among the records off the stop, less two of its standard errors
        (the line it is measured from is itself fitted to these points)."""
        if not self.rest_forces.size:
            return 0.0
        return float(np.max(np.abs(self.rest_forces) - 2 * self.rest_forces_stderr))

    def model_deflection(self, load):
        """Friction-free model deflection [m] under a load [N] (0 on the stop)."""
        from ..shoegear import Shoegear, rest_deflection

        shoe = Shoegear(1.0, self.plate_stiffness, self.threshold_force, cubic_stiffness=self.cubic_stiffness)
        return rest_deflection(load, shoe, 0.0)


def stop_height(points) -> float:
    """The stop's height [m]: the mean of the records at the top.

    The highest record is on the stop (the plate is never above it); every
    record within ``ON_STOP`` of it, and within three times its scatter, is
    on it too.
    """
    h = np.array([p.height for p in points])
    top = h.max()
    sc = max(max(p.scatter for p in points), 2e-6)
    near = h >= top - min(ON_STOP, max(3 * sc, 0.02e-3))
    return float(np.mean(h[near]))


def _fit(P, d, s, cubic):
    cols = [np.ones_like(d), d, s] + ([d**3] if cubic else [])
    A = np.column_stack(cols)
    coef, res, rank, _ = np.linalg.lstsq(A, P, rcond=None)
    r = P - A @ coef
    dof = max(len(P) - A.shape[1], 1)
    s2 = float(r @ r) / dof
    cov = s2 * np.linalg.pinv(A.T @ A)
    return coef, np.sqrt(np.diag(cov)), r, cov


def _check_stop_shown(P, s, res, cov, cubic, noise_force):
    """Refuse static records none of which shows the stop.

    The records taken as on the stop (loads ``P`` [N], directions ``s`` = ±1) must be where the
    line says the plate has not left it (P <= F0 + Fc loading, F0 - Fc unloading); records merely
    the highest of a campaign with none on the stop lie on the line itself, the stop then taken at
    the first of them and every deflection off by its own (random_protocol seed 1740: loads 138-150
    N over a 131.6 N threshold, the threshold read as 139.9 N and the decays fitted 11-22 mm off).
    Tolerance: three standard errors of the line at the stop (``cov``: the fit's covariance) and of
    those records' force noise ``noise_force`` [N], or, where the records stick-slip (their rest
    anywhere in the band, uniform: its half width is √3 times their scatter), twice the line's
    scatter."""
    F0, Fc = res.threshold_force, res.friction_force
    margin = F0 + s * Fc - P
    a = np.column_stack([np.ones_like(P), np.zeros_like(P), s] + ([np.zeros_like(P)] if cubic else []))
    tol = 3.0 * (np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", a, cov, a), 0.0)) + noise_force)
    if res.stick_slip:
        tol = np.maximum(tol, 2.0 * res.rms_residual)
    if not np.any(margin > tol):
        raise ShoerigInputError(
            f"no static record shows the stop: the highest ones ({', '.join(f'{x:g}' for x in sorted(set(P)))} N) "
            f"lie on the static line (threshold {F0:.1f} N; their margin below it {float(margin.max()):.3f} N, "
            f"within {float(np.max(tol)):.3f} N), as records off the stop do; the deflection is measured from the "
            f"stop (CONTRACT §1), which needs a static record at a load clearly below the threshold (under "
            f"{F0 - abs(Fc) - float(np.max(tol)):.1f} N)")


def identify_static(points, lever) -> StaticResult:
    """Identify the static shoegear from static records.

    Parameters
    ----------
    points : sequence of StaticPoint
    lever : shoerig.shoegear.Lever
        For the spring stiffness through the lever ratio.

    Returns
    -------
    StaticResult

    Raises
    ------
    ShoerigInputError
        Too few records off the stop, or no unloading/loading pair to see
        friction.
    """
    points = list(points)
    if len(points) < 3:
        raise ShoerigInputError(f"static identification needs at least 3 static records, got {len(points)}")
    h0 = stop_height(points)
    d = np.array([h0 - p.height for p in points])
    P = np.array([p.load for p in points])
    s = np.array([1.0 if p.direction == "loading" else -1.0 for p in points])
    off = d > ON_STOP
    if off.sum() < 3:
        raise ShoerigInputError(f"only {int(off.sum())} static records leave the stop; need 3 to fit a slope")
    if not (np.any(s[off] > 0) and np.any(s[off] < 0)):
        raise ShoerigInputError("static records off the stop need both directions (loading and unloading) "
                                "to separate friction from the threshold")
    coef, se, r, cov = _fit(P[off], d[off], s[off], cubic=False)
    cubic_ok, p_val = False, 1.0
    if off.sum() >= 6 and len(np.unique(np.round(P[off], 6))) >= 4:
        coef3, se3, r3, cov3 = _fit(P[off], d[off], s[off], cubic=True)
        rss1, rss3 = float(r @ r), float(r3 @ r3)
        dof3 = off.sum() - 4
        if rss3 > 0 and dof3 > 0:
            F = (rss1 - rss3) / (rss3 / dof3)
            p_val = float(fdtrc(1, dof3, max(F, 0.0)))  # scipy.stats' f.sf, without its import (F under 0 by rounding: p = 1)
        elif rss1 > 0:
            p_val = 0.0
        if p_val < CUBIC_ALPHA:
            cubic_ok, coef, se, r, cov = True, coef3, se3, r3, cov3
    F0, k, Fc = coef[:3]
    k3 = coef[3] if cubic_ok else 0.0
    k3se = se[3] if cubic_ok else 0.0
    res = StaticResult(
        plate_stiffness=float(k), plate_stiffness_stderr=float(se[1]),
        threshold_force=float(F0), threshold_force_stderr=float(se[0]),
        friction_force=float(Fc), friction_force_stderr=float(se[2]),
        cubic_stiffness=float(k3), cubic_stiffness_stderr=float(k3se),
        cubic_supported=cubic_ok, cubic_p_value=p_val,
        spring_stiffness=float(lever.spring_stiffness(k)), stop_height=h0,
        rms_residual=float(np.sqrt(np.mean(r**2))),
    )
    do = d[off]
    kt = k + 3 * k3 * do**2
    sc = np.array([max(p.scatter, 1e-7) / np.sqrt(max(p.n_frames, 1)) for p in points])   # [m] a record's mean
    res.noise_force = float(np.sqrt(np.mean((kt * sc[off]) ** 2)))
    res.rest_forces = P[off] - (F0 + k * do + k3 * do**3)
    # their standard errors from the fit's covariance (F0, k and k3 columns)
    A = np.column_stack([np.ones_like(do), do, np.zeros_like(do)] + ([do**3] if cubic_ok else []))
    res.rest_forces_stderr = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", A, cov, A), 0.0))
    res.stick_slip = bool(res.rms_residual > max(STICK_SLIP_MIN, 10 * res.noise_force))
    if (~off).any():
        _check_stop_shown(P[~off], s[~off], res, cov, cubic_ok, float(np.sqrt(np.mean((k * sc[~off]) ** 2))))
    res.points = [{"load_N": p.load, "direction": p.direction, "deflection_mm": float(dd * 1e3),
                   "scatter_mm": p.scatter * 1e3, "frames": p.n_frames} for p, dd in zip(points, d)]
    for load in sorted(set(P)):
        sel = P == load
        meas = float(np.mean(d[sel]))
        model = res.model_deflection(load)
        res.table.append({"load_N": float(load), "measured_mm": meas * 1e3, "model_mm": model * 1e3,
                          "difference_mm": (model - meas) * 1e3,
                          "directions": sorted({points[i].direction for i in np.nonzero(sel)[0]})})
    return res


def against_law(res: StaticResult, stiffness, threshold_force, cubic_stiffness=0.0) -> StaticResult:
    """The static records' rest forces against another spring law (the decay records').

    With stick-slip the static points scatter inside the friction band, so their
    own fit's slope and curvature are poor and the net force at rest measured from
    that fit is too; against a spring law fixed by the free decays
    (``F0 + k d + k3 d³``: ``threshold_force`` [N], ``stiffness`` [N/m],
    ``cubic_stiffness`` [N/m³]) each point's net force ``P - F_s(d)`` [N] is known
    to its own scatter (tangent stiffness × height scatter / √frames). Returns a
    copy with ``rest_forces``, ``rest_forces_stderr``, ``cubic_supported``
    (True when the law has a cubic term) and ``stick_slip`` (judged against this law)
    replaced; the rest is unchanged.
    """
    from dataclasses import replace

    pts = [p for p in res.points if p["deflection_mm"] * 1e-3 > ON_STOP]
    d = np.array([p["deflection_mm"] * 1e-3 for p in pts])
    P = np.array([p["load_N"] for p in pts])
    kt = stiffness + 3 * cubic_stiffness * d**2
    sc = np.array([max(p["scatter_mm"] * 1e-3, 1e-7) / math.sqrt(max(p["frames"], 1)) for p in pts])
    rest = P - (threshold_force + stiffness * d + cubic_stiffness * d**3)
    rest_se = np.abs(kt) * sc
    stick = res.stick_slip
    if stick and rest.size >= 3:
        # stick-slip judged against this law: with sliding friction alone every point rests at the band's
        # edge, +Fc loading and -Fc unloading. A spring that is not linear leaves a straight line's
        # residual growing over the travel, which is no scatter inside the band (set 13 of draw 2, a
        # softening spring: the band 2.31, 2.40, 2.58 mm wide at 19, 38, 58 mm, stick-slip read from
        # the line, and a stiction the shoe has not named from it)
        sign = np.array([1.0 if p["direction"] == "loading" else -1.0 for p in pts])
        fc = float(np.mean(sign * rest))
        rms = float(np.sqrt(np.mean((rest - sign * fc) ** 2)))
        stick = bool(rms > max(STICK_SLIP_MIN, 10 * float(np.sqrt(np.mean(rest_se**2)))))
    return replace(res, rest_forces=rest, rest_forces_stderr=rest_se, stick_slip=stick,
                   cubic_supported=bool(res.cubic_supported or cubic_stiffness != 0.0))


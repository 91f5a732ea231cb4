"""The shoegear's physics: lever, spring, friction, stiction and cable stop.

This is the one place where the shoegear's equations live. The virtual rig,
the identification and the rail simulator all call it.

The mechanism (paper §5, Fig. 12): an arm of length ``a`` (pivot to sliding
plate, 428 mm) pivots on a shaft; a preloaded spring acts on it at ``b``
(pivot to spring, 65 mm); a cable stop holds it at the maximum working height,
where the arm stands at ``theta0 = 7.06°`` above the horizontal. A vertical
load ``P`` on the plate pushes it down.

Reduction to one degree of freedom
----------------------------------
The generalised coordinate is the plate's *deflection* ``d`` [m]: its downward
travel from the cable stop. Torques about the pivot, divided by ``a``, give
plate-equivalent forces, and with the small-angle lever (the arm swings
between +7.06° and about −3°, so ``cos`` factors stay within 1 % of one) the
equation of motion is

.. math::

    m\\,\\ddot d = P(t) - F_s(d) - c\\,\\dot d - c_2\\,\\dot d\\,|\\dot d| - F_f,
    \\qquad F_s(d) = F_0 + k\\,d + k_3\\,d^3,

which is the paper's Eq. (3) (``k/l^2`` is the plate stiffness, ``N`` the
preload) with a spring law that may harden or soften, viscous and quadratic
damping, and dry friction ``F_f`` in the pivot: ``F_f = F_c\\,\\mathrm{sign}(\\dot d)``
while sliding; while stuck, friction holds any net force up to the break-away
(stiction) force ``F_s >= F_c``. The cable stop sits at ``d = d_stop`` (0 by
definition of the deflection): the plate cannot rise above it; arriving with
velocity ``v`` it rebounds with ``-e v`` (restitution ``e``), and it rests on it
while the net force pushes upward. The plate-equivalent stiffness relates to
the spring's own by the lever ratio, ``k = k_spring (b/a)^2`` (paper §5:
11300 N/m × (65/428)² = 260.6 N/m).

Integration is event-driven: within each phase (sliding in one direction,
stuck, resting on the stop) the equation is smooth and is integrated with a
high-order Runge–Kutta method (DOP853, rtol 1e-10); velocity zero crossings,
stop impacts and load breakpoints are located as events, and the stick /
slip / rebound decision is taken exactly there. No smoothed sign function is
used anywhere, so the trajectory is trustworthy as ground truth.

Units are SI throughout: m, s, N, kg.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import brentq

from .errors import ParameterError

__all__ = [
    "Lever",
    "Parameter",
    "PARAMETERS",
    "parameter",
    "Shoegear",
    "restoring_force",
    "LoadProtocol",
    "Trajectory",
    "EFFECTS",
    "spring_force",
    "tangent_stiffness",
    "rest_deflection",
    "natural_frequency",
    "damping_force",
    "stop_penalty",
    "simulate",
    "decay_time",
]

#: The effect vocabulary of CONTRACT §3, in a fixed order.
EFFECTS = (
    "viscous_damping",
    "coulomb_friction",
    "stiction",
    "quadratic_damping",
    "cubic_stiffness",
    "end_stop",
)


@dataclass(frozen=True)
class Lever:
    """Geometry of the shoegear lever (paper §5).

    Attributes
    ----------
    pivot_to_plate : float
        Rotating shaft to sliding-plate centre, ``a`` [m].
    pivot_to_spring : float
        Rotating shaft to the spring, ``b`` [m].
    stop_angle : float
        Arm angle above the horizontal at the cable stop (maximum working
        height) [rad]. Paper: 7.06°, i.e. the plate 52.6 mm above the shaft.
    """

    pivot_to_plate: float = 0.428
    pivot_to_spring: float = 0.065
    stop_angle: float = math.radians(7.06)

    def __post_init__(self):
        if not (self.pivot_to_plate > 0 and self.pivot_to_spring > 0):
            raise ParameterError("lever lengths must be positive [m]")

    @property
    def ratio(self) -> float:
        """Lever ratio ``b / a`` [-]."""
        return self.pivot_to_spring / self.pivot_to_plate

    def plate_stiffness(self, spring_stiffness: float) -> float:
        """Plate-equivalent stiffness [N/m] of a spring of stiffness [N/m] at ``b``."""
        return spring_stiffness * self.ratio**2

    def spring_stiffness(self, plate_stiffness: float) -> float:
        """Spring stiffness [N/m] at ``b`` giving a plate stiffness [N/m]."""
        return plate_stiffness / self.ratio**2

    def arm_angle(self, deflection):
        """Arm angle above the horizontal [rad] at a plate deflection [m]."""
        s = math.sin(self.stop_angle) - np.asarray(deflection, float) / self.pivot_to_plate
        return np.arcsin(np.clip(s, -1.0, 1.0))

    def plate_position(self, deflection):
        """Plate centre relative to the pivot [m] at a deflection [m].

        The plate moves on an arc of radius ``a``: it goes down by exactly the
        deflection and sideways by ``a (cos θ − cos θ0)``.

        Returns
        -------
        x, y : ndarray
            Horizontal (away from the pivot) and vertical (up) position [m].
        """
        th = self.arm_angle(deflection)
        return self.pivot_to_plate * np.cos(th), self.pivot_to_plate * np.sin(th)

@dataclass(frozen=True)
class Parameter:
    """One parameter of the shoegear: the one place its names, unit and bounds live.

    Attributes
    ----------
    name : str
        Attribute of :class:`Shoegear` (SI value).
    key : str
        CONTRACT §3 name in ``identification.json``, ``truth.json`` and a
        scenario's ``[shoegear]`` table.
    unit : str
        Unit of the value under ``key``.
    scale : float
        ``value[key] = value[SI] * scale`` (1000 for a ``_mm`` key) [-].
    lower, upper : float
        Physical bounds of the SI value, used as fit bounds [SI unit].
    effect : str or None
        The effect (:data:`EFFECTS`) the parameter belongs to; None for the
        always-present mass, stiffness and threshold.
    fitted : bool
        Whether the effect's output-error fit estimates it (the stop's
        position comes from the static records, its restitution from the fit).
    """

    name: str
    key: str
    unit: str
    scale: float = 1.0
    lower: float = -math.inf
    upper: float = math.inf
    effect: str | None = None
    fitted: bool = True


#: Every parameter of :class:`Shoegear`, in its field order (CONTRACT §3 names).
PARAMETERS = (
    Parameter("equivalent_mass", "equivalent_mass_kg", "kg", lower=0.0),
    Parameter("stiffness", "plate_stiffness_N_per_m", "N/m", lower=0.0),
    Parameter("threshold_force", "threshold_force_N", "N"),
    Parameter("cubic_stiffness", "cubic_stiffness_N_per_m3", "N/m^3", lower=-1e7, upper=1e7, effect="cubic_stiffness"),
    Parameter("viscous_damping", "viscous_damping_N_s_per_m", "N s/m", lower=0.0, upper=200.0,
              effect="viscous_damping"),
    Parameter("quadratic_damping", "quadratic_damping_N_s2_per_m2", "N s^2/m^2", lower=0.0, upper=1e4,
              effect="quadratic_damping"),
    Parameter("coulomb_friction", "coulomb_friction_N", "N", lower=0.0, upper=50.0, effect="coulomb_friction"),
    # fitted as the excess Fs - Fc >= 0 (the bounds are those of the excess)
    Parameter("stiction_force", "stiction_force_N", "N", lower=0.0, upper=50.0, effect="stiction"),
    Parameter("restitution", "restitution", "-", lower=0.0, upper=0.95, effect="end_stop"),
    Parameter("stop_deflection", "stop_deflection_mm", "mm", scale=1e3, effect="end_stop", fitted=False),
)

_BY_NAME = {p.name: p for p in PARAMETERS}
_BY_KEY = {p.key: p for p in PARAMETERS}

#: effect -> the parameter its output-error fit estimates
EFFECT_PARAMETER = {p.effect: p for p in PARAMETERS if p.effect and p.fitted}


def parameter(name: str) -> Parameter:
    """The :class:`Parameter` of an attribute name or a CONTRACT key; KeyError names the valid ones."""
    try:
        return _BY_NAME.get(name) or _BY_KEY[name]
    except KeyError:
        raise KeyError(f"no shoegear parameter {name!r}; known: {', '.join(_BY_KEY)}") from None


@dataclass(frozen=True)
class Shoegear:
    """Plate-equivalent parameters of the one-degree-of-freedom shoegear.

    Every force, stiffness and damping is as felt at the sliding plate.

    Attributes
    ----------
    equivalent_mass : float
        Mass that the plate's motion carries [kg].
    stiffness : float
        Linear spring term ``k`` [N/m].
    threshold_force : float
        Preload ``F0``: the load at which the plate leaves the stop, friction
        taken out [N].
    cubic_stiffness : float
        ``k3`` [N/m^3]; positive hardens, negative softens.
    viscous_damping : float
        ``c`` [N s/m].
    quadratic_damping : float
        ``c2`` [N s^2/m^2].
    coulomb_friction : float
        Sliding friction ``Fc`` [N].
    stiction_force : float or None
        Break-away force ``Fs >= Fc`` [N]; None means ``Fs = Fc``.
    restitution : float
        Coefficient of restitution at the cable stop, in [0, 1) [-].
    stop_deflection : float
        Deflection at which the cable stop holds the plate [m]; 0 by the
        definition of the deflection.
    """

    equivalent_mass: float
    stiffness: float
    threshold_force: float
    cubic_stiffness: float = 0.0
    viscous_damping: float = 0.0
    quadratic_damping: float = 0.0
    coulomb_friction: float = 0.0
    stiction_force: float | None = None
    restitution: float = 0.0
    stop_deflection: float = 0.0

    def __post_init__(self):
        checks = {
            "equivalent_mass": self.equivalent_mass > 0,
            "stiffness": self.stiffness > 0,
            "viscous_damping": self.viscous_damping >= 0,
            "quadratic_damping": self.quadratic_damping >= 0,
            "coulomb_friction": self.coulomb_friction >= 0,
            "restitution": 0 <= self.restitution < 1,
        }
        bad = [k for k, ok in checks.items() if not ok]
        if bad:
            raise ParameterError(f"Shoegear: impossible value for {', '.join(bad)}")
        if self.stiction_force is not None and self.stiction_force < self.coulomb_friction:
            raise ParameterError("Shoegear: stiction_force must be >= coulomb_friction [N]")

    @property
    def breakaway_force(self) -> float:
        """Largest net force that static friction holds [N]."""
        return self.coulomb_friction if self.stiction_force is None else self.stiction_force

    def with_(self, **changes) -> "Shoegear":
        """A copy with some parameters changed."""
        return replace(self, **changes)

    def to_dict(self, *, skip_none: bool = True) -> dict:
        """The parameters under their CONTRACT keys and units (:data:`PARAMETERS`).

        ``stiction_force`` is left out while it is None (no stiction) unless
        ``skip_none`` is False.
        """
        out = {}
        for p in PARAMETERS:
            v = getattr(self, p.name)
            if v is None:
                if not skip_none:
                    out[p.key] = None
                continue
            out[p.key] = float(v) * p.scale
        return out

    @classmethod
    def from_dict(cls, data: dict, *, base: "Shoegear | None" = None, strict: bool = False) -> "Shoegear":
        """A shoe from CONTRACT keys (:meth:`to_dict`'s form); missing keys come from ``base``.

        Keys that are not shoegear parameters are ignored, or refused with
        :class:`~shoerig.errors.ParameterError` when ``strict``. A
        ``stiction_force_N`` below the sliding friction is raised to it
        (the break-away force cannot be smaller). Without ``base`` the mass,
        stiffness and threshold must be given.
        """
        kw = {} if base is None else {p.name: getattr(base, p.name) for p in PARAMETERS}
        for key, v in data.items():
            p = _BY_KEY.get(key)
            if p is None:
                if strict:
                    raise ParameterError(f"unknown shoegear parameter {key!r}; known: {', '.join(_BY_KEY)}")
                continue
            kw[p.name] = None if v is None else float(v) / p.scale
        missing = [p.key for p in PARAMETERS[:3] if p.name not in kw]
        if missing:
            raise ParameterError(f"shoegear parameters missing: {', '.join(missing)}")
        if kw.get("stiction_force") is not None:
            kw["stiction_force"] = max(kw["stiction_force"], kw.get("coulomb_friction", 0.0))
        return cls(**kw)


def _law(d, v, f0, k, k3, c1, c2):
    """The shoegear's smooth restoring force [N]: spring plus rate-dependent damping.

    ``F0 + k d + k3 d^3 + c v + c2 v |v|`` at deflection ``d`` [m] and
    velocity ``v`` [m/s] (paper Eq. 3 with the cubic and quadratic terms).
    The one definition of the force law: :func:`restoring_force`,
    :func:`spring_force`, :func:`damping_force`, the DOP853 right-hand side,
    the compiled RK4 of :func:`free_response` and the rail simulator's shoe
    step all evaluate it (compiled by Numba where they are compiled). Dry
    friction is not in it: it is set-valued at rest, and each integrator
    treats it exactly in its own way. Scalars or arrays.
    """
    return f0 + d * (k + k3 * d * d) + v * (c1 + c2 * abs(v))


def restoring_force(deflection, velocity, shoe: Shoegear):
    """Spring plus damping force [N] opposing the load at a deflection [m] and velocity [m/s]."""
    return _law(deflection, velocity, shoe.threshold_force, shoe.stiffness, shoe.cubic_stiffness,
                shoe.viscous_damping, shoe.quadratic_damping)


def spring_force(deflection, shoe: Shoegear):
    """Spring force at the plate, ``F0 + k d + k3 d^3`` [N], at a deflection [m].

    The paper's Eq. (3) restoring term ``(k/l^2)·μ`` plus the preload ``N``,
    with an optional cubic term.
    """
    if not isinstance(deflection, float):  # float and numpy.float64 pass straight through
        deflection = np.asarray(deflection, float)
    return _law(deflection, 0.0, shoe.threshold_force, shoe.stiffness, shoe.cubic_stiffness, 0.0, 0.0)


def tangent_stiffness(deflection, shoe: Shoegear):
    """Tangent stiffness ``dF_s/dd = k + 3 k3 d^2`` [N/m] at a deflection [m]."""
    d = np.asarray(deflection, float)
    return shoe.stiffness + 3.0 * shoe.cubic_stiffness * d**2


def rest_deflection(load: float, shoe: Shoegear, friction_side: float = 0.0) -> float:
    """Deflection [m] where the spring balances a load [N] plus friction.

    Solves ``F_s(d) = load - friction_side·Fc`` for ``d >= d_stop``; returns
    ``d_stop`` when the load cannot lift the plate off the stop.

    Parameters
    ----------
    load : float
        Vertical load on the plate [N].
    shoe : Shoegear
    friction_side : float
        +1 for a plate that arrived moving down (loading: friction holds it
        back, it rests at the upper edge of the band), -1 for one that arrived
        moving up (unloading), 0 for the friction-free equilibrium [-].
    """
    target = load - friction_side * shoe.coulomb_friction
    d0 = shoe.stop_deflection
    if target <= spring_force(d0, shoe):
        return d0
    lin = d0 + (target - spring_force(d0, shoe)) / shoe.stiffness
    if shoe.cubic_stiffness == 0.0:
        return float(lin)
    g = lambda d: float(spring_force(d, shoe)) - target  # noqa: E731
    if shoe.cubic_stiffness > 0:
        hi = lin  # hardening: the cubic term only adds force, so g(lin) >= 0
    else:
        # softening: the force peaks where the tangent stiffness vanishes
        hi = d0 + math.sqrt(-shoe.stiffness / (3 * shoe.cubic_stiffness))
        if g(hi) < 0:
            raise ParameterError(f"no equilibrium: the softening spring never reaches {target:.1f} N")
    return float(brentq(g, d0, hi, xtol=1e-15, rtol=1e-14))


def damping_force(velocity, shoe: Shoegear):
    """Rate-dependent force ``c v + c2 v |v|`` [N] at a plate velocity [m/s].

    Dry friction is not included: it is set-valued at rest, and each
    integrator treats it exactly in its own way (events here, a
    complementarity step in the rail simulator).
    """
    if not isinstance(velocity, float):  # float and numpy.float64 pass straight through
        velocity = np.asarray(velocity, float)
    return _law(0.0, velocity, 0.0, 0.0, 0.0, shoe.viscous_damping, shoe.quadratic_damping)


#: Stiffness of the cable stop [N/m] where a time-stepping integrator needs it
#: as a penalty spring: stiff enough that the plate overshoots the stop by
#: only F0 / k = 0.12 mm resting on it, soft enough to be resolved at 0.1 ms.
STOP_STIFFNESS = 1.0e6


@functools.lru_cache(maxsize=64)
def _clamped_restitution(zeta: float) -> float:
    """Rebound ratio of a unit spring–dashpot contact that cannot pull (force ``max(x + 2ζẋ, 0)``).

    Dimensionless (ω = 1, arrival speed 1): the contact ends where the
    force would turn tensile, before the spring is back at its free length.
    """
    def rhs(t, y):
        return (y[1], -(y[0] + 2.0 * zeta * y[1]))

    def sep(t, y):
        return y[0] + 2.0 * zeta * y[1]
    sep.terminal, sep.direction = True, -1
    from scipy.integrate import solve_ivp  # (imported where used: 0.5 s of every run's start)

    sol = solve_ivp(rhs, (1e-12, 200.0), (1e-12, 1.0), events=sep, rtol=1e-10, atol=1e-13, method="DOP853")
    return float(-sol.y_events[0][0][1]) if sol.y_events[0].size else 0.0


def stop_penalty(shoe: Shoegear, stiffness: float = STOP_STIFFNESS):
    """Spring and dashpot [N/m, N s/m] that make the cable stop a penalty contact.

    The dashpot gives the impact the shoe's coefficient of restitution ``e``.
    The contact force ``max(k x + c ẋ, 0)`` never pulls, so the rebound is not
    the textbook ``exp(-ζπ/sqrt(1-ζ²))`` of a bonded spring–dashpot: ``ζ`` is
    found so that the clamped contact rebounds with exactly ``e``
    (``c = 2ζ sqrt(k m)``). A clamped dashpot always returns a little: below
    ``e = 0.02`` the stop is given the damping of ``e = 0.02``.

    Limitation: the spring's preload keeps pushing during the penalty
    contact, which the calibration leaves out; at the rail simulator's 1e-4 s
    step and a 2.55 m/s impact the rebound height comes out 0.4 % low at
    e = 0.9, 4.5 % at 0.6 and 26 % at 0.3 (tests/test_passage.py).
    """
    e = max(shoe.restitution, 0.02)
    zeta = brentq(lambda z: _clamped_restitution(z) - e, 1e-6, 60.0, xtol=1e-10)
    return stiffness, 2.0 * zeta * math.sqrt(stiffness * shoe.equivalent_mass)


def natural_frequency(shoe: Shoegear, deflection: float) -> float:
    """Undamped small-oscillation frequency [Hz] about a deflection [m].

    ``sqrt(k_t(d) / m) / 2π`` with the tangent stiffness ``k_t``.
    """
    kt = float(tangent_stiffness(deflection, shoe))
    if kt <= 0:
        return float("nan")
    return math.sqrt(kt / shoe.equivalent_mass) / (2 * math.pi)


@dataclass(frozen=True)
class LoadProtocol:
    """A piecewise-linear load history ``P(t)`` [N].

    Attributes
    ----------
    times : tuple of float
        Breakpoints [s], non-decreasing. A repeated time is a step.
    loads : tuple of float
        Load at each breakpoint [N]. Between breakpoints the load is linear;
        at a step the later value holds (right-continuous). Before the first
        and after the last breakpoint the load is constant.
    """

    times: tuple
    loads: tuple

    def __post_init__(self):
        t = np.asarray(self.times, float)
        if t.ndim != 1 or t.size == 0 or t.size != len(self.loads):
            raise ParameterError("LoadProtocol: times and loads must be equal-length 1-D")
        if np.any(np.diff(t) < 0):
            raise ParameterError("LoadProtocol: times must be non-decreasing [s]")

    @classmethod
    def constant(cls, load: float) -> "LoadProtocol":
        """A constant load [N]."""
        return cls((0.0,), (float(load),))

    @classmethod
    def step(cls, t_step: float, before: float, after: float) -> "LoadProtocol":
        """A sudden change from ``before`` to ``after`` [N] at ``t_step`` [s]."""
        return cls((t_step, t_step), (float(before), float(after)))

    def segments(self, t0: float, t1: float):
        """Yield ``(ta, tb, pa, pb)``: linear pieces covering ``[t0, t1]``."""
        t = list(map(float, self.times))
        knots = [t0] + [x for x in t if t0 < x < t1] + [t1]
        knots = sorted(set(knots))
        for ta, tb in zip(knots[:-1], knots[1:]):
            yield ta, tb, self.value_after(ta), self.value_before(tb)

    def is_piecewise_constant(self, t0: float, t1: float) -> bool:
        """True if the load has no ramp within ``[t0, t1]`` (steps only)."""
        return all(abs(pb - pa) <= 1e-12 * max(1.0, abs(pa)) for _, _, pa, pb in self.segments(t0, t1))

    def _value(self, t: float, side: str) -> float:
        ts = np.asarray(self.times, float)
        ps = np.asarray(self.loads, float)
        i = int(np.searchsorted(ts, t, side=side))  # right: first knot > t; left: first knot >= t
        if i == 0:
            return float(ps[0])
        if i == len(ts):
            return float(ps[-1])
        ta, tb, pa, pb = ts[i - 1], ts[i], ps[i - 1], ps[i]
        return float(pa + (pb - pa) * (t - ta) / (tb - ta))

    def value_after(self, t: float) -> float:
        """Load just after ``t`` (right limit) [N]."""
        return self._value(t, "right")

    def value_before(self, t: float) -> float:
        """Load just before ``t`` (left limit) [N]."""
        return self._value(t, "left")

    def __call__(self, t):
        """Load at times ``t`` [s] (right-continuous) [N]."""
        t = np.asarray(t, float)
        out = np.vectorize(self.value_after, otypes=[float])(t)
        return out


@dataclass
class Trajectory:
    """A piecewise trajectory ``d(t)`` returned by :func:`simulate`.

    Attributes
    ----------
    pieces : list
        ``(t_start, t_end, kind, payload)``; ``kind`` is ``"ode"`` (payload:
        a dense-output callable of t returning ``[d, v]``) or ``"hold"``
        (payload: the constant deflection [m]).
    events : list of tuple
        ``(t [s], kind, d [m], v [m/s])`` with kind in ``stick``, ``slip``,
        ``impact``, ``rest_on_stop``, ``leave_stop``, and ``reversal``: the
        velocity passed through zero with the net static force beyond the
        break-away force, so the plate went on the other way (for these the
        fourth value is that net force ``P - F_s(d)`` [N], the velocity
        being 0). A break-away force lies between the ``|net|`` of the
        last reversal and that of the stick that follows it.
    t_end : float
        End of the simulated interval [s].
    """

    pieces: list = field(default_factory=list)
    events: list = field(default_factory=list)
    t_end: float = 0.0

    def __call__(self, t):
        """Deflection [m] and velocity [m/s] at times ``t`` [s]."""
        t = np.atleast_1d(np.asarray(t, float))
        d = np.empty_like(t)
        v = np.empty_like(t)
        starts = np.array([p[0] for p in self.pieces])
        idx = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(self.pieces) - 1)
        for i in np.unique(idx):
            sel = idx == i
            t0, t1, kind, payload = self.pieces[i]
            if kind == "hold":
                d[sel] = payload
                v[sel] = 0.0
            else:
                tt = np.clip(t[sel], t0, t1)
                y = payload(tt)
                d[sel] = y[0]
                v[sel] = y[1]
        return d, v

    @property
    def final_state(self):
        """``(d [m], v [m/s])`` at the end of the simulation."""
        d, v = self(np.array([self.t_end]))
        return float(d[0]), float(v[0])

    @property
    def at_rest(self) -> bool:
        """True when the last piece is a hold (stuck or on the stop)."""
        return bool(self.pieces) and self.pieces[-1][2] == "hold"


#: below this rebound speed [m/s] the plate stays on the stop (ends Zeno chatter)
_REST_SPEED = 1e-5
_MAX_PHASES = 200_000
#: [m/s] the zero-velocity event of a sliding phase is offset by this (see _slide_numeric): a plate
#: that starts from rest is not stopped at its own starting instant; it moves 1e-15 m/s × the
#: event's time error, far below the integration tolerance
_START_SPEED = 1e-15


def simulate(shoe: Shoegear, load: LoadProtocol, t_end: float, *, d0: float | None = None,
             v0: float = 0.0, t0: float = 0.0, rtol: float = 1e-10,
             atol: float = 1e-13, method: str = "auto") -> Trajectory:
    """Integrate the shoegear exactly through stick, slip and stop impacts.

    Parameters
    ----------
    shoe : Shoegear
        Plate-equivalent parameters.
    load : LoadProtocol
        Vertical load on the plate ``P(t)`` [N].
    t_end : float
        End time [s].
    d0 : float, optional
        Initial deflection [m]; default: the stop.
    v0 : float
        Initial velocity [m/s] (positive down).
    t0 : float
        Start time [s].
    rtol, atol : float
        Tolerances of the smooth phases (DOP853) [-], [m].
    method : str
        ``"auto"``: closed-form sliding phases when the model is piecewise
        linear (no cubic spring, no quadratic damping, under-damped) and
        the load piecewise constant, DOP853 otherwise; ``"numeric"`` or
        ``"analytic"`` to force one (the tests compare them). For many
        evaluations of a free-vibration record (output-error fits) see
        :func:`free_response`, the same physics compiled.

    Returns
    -------
    Trajectory

    Notes
    -----
    Equation of motion (module docstring; paper Eq. 3 extended)::

        m d'' = P(t) - F0 - k d - k3 d^3 - c d' - c2 d'|d'| - Fc sign(d')

    At ``d' = 0`` the plate sticks if ``|P - F_s(d)| <= F_break`` and otherwise
    slides off in the direction of the net force. At the stop an arrival with
    speed ``v`` rebounds with ``e v``; below 1e-5 m/s it rests there.
    """
    d_stop = shoe.stop_deflection
    d = d_stop if d0 is None else float(d0)
    if d < d_stop - 1e-12:
        raise ParameterError("initial deflection is above the cable stop")
    d = max(d, d_stop)
    v = float(v0)
    t = float(t0)
    m = shoe.equivalent_mass
    fb = shoe.breakaway_force
    traj = Trajectory(t_end=float(t_end))

    def net_static(tt, dd):
        return load.value_after(tt) - float(spring_force(dd, shoe))

    # piecewise-linear model under piecewise-constant load: every sliding
    # phase has a closed form (see _slide_analytic); otherwise DOP853
    zeta = shoe.viscous_damping / (2 * math.sqrt(shoe.stiffness * m))
    if method not in ("auto", "numeric", "analytic"):
        raise ParameterError(f"simulate: unknown method {method!r}")
    analytic = (method != "numeric" and shoe.cubic_stiffness == 0.0 and shoe.quadratic_damping == 0.0
                and zeta < 0.95 and load.is_piecewise_constant(t, t_end))
    if method == "analytic" and not analytic:
        raise ParameterError("the closed-form path needs a linear spring, no quadratic damping, "
                             "under-damping and piecewise-constant loads")

    n_phase = 0
    while t < t_end - 1e-15:
        n_phase += 1
        if n_phase > _MAX_PHASES:
            raise RuntimeError("shoegear simulation: too many stick/slip phases")
        if v == 0.0:
            # stuck (or resting on the stop): decide whether it moves now
            on_stop = d <= d_stop + 1e-15
            t_go, direction = _breakaway_time(load, shoe, d, t, t_end, on_stop)
            if t_go > t:
                traj.pieces.append((t, t_go, "hold", d))
                t = t_go
                if t >= t_end - 1e-15:
                    break
                traj.events.append((t, "leave_stop" if on_stop else "slip", d, 0.0))
            s = direction
        else:
            s = 1.0 if v > 0 else -1.0

        # ---- sliding in direction s, across load segments, until an event
        if analytic:
            event_kind, t, d, v = _slide_analytic(shoe, load, traj, t, d, v, s, t_end)
        else:
            event_kind, t, d, v = _slide_numeric(shoe, load, traj, t, d, v, s, t_end, rtol, atol)
        if event_kind is None:
            break  # reached t_end while sliding

        if event_kind == "zero_v":
            # at rest for an instant: it sticks if friction can hold the net
            # force, otherwise the next pass of the loop slides it off at once
            v = 0.0
            net = float(net_static(t, d))
            if abs(net) <= fb + _band_tol(shoe):
                traj.events.append((t, "stick", d, 0.0))
            elif fb > 0:  # without dry friction a reversal decides nothing
                traj.events.append((t, "reversal", d, net))
        else:  # stop impact
            v_in = v
            traj.events.append((t, "impact", d, v_in))
            v_out = -shoe.restitution * v_in
            if v_out < _REST_SPEED:
                traj.events.append((t, "rest_on_stop", d, 0.0))
                v = 0.0
            else:
                v = v_out
    return traj


def _slide_numeric(shoe, load, traj, t, d, v, s, t_end, rtol, atol):
    """One sliding phase in direction s, integrated by DOP853 with events."""
    m = shoe.equivalent_mass
    fc = shoe.coulomb_friction
    d_stop = shoe.stop_deflection
    for ta, tb, pa, pb in load.segments(t, t_end):
        if tb <= t:
            continue
        slope = (pb - pa) / (tb - ta)

        def rhs(tt, y, pa=pa, ta=ta, slope=slope, s=s):
            dd, vv = y
            p = pa + slope * (tt - ta)
            return (vv, (p - restoring_force(dd, vv, shoe) - s * fc) / m)

        def ev_zero_v(tt, y, s=s):
            # offset by a negligible speed in the sliding direction: a phase starts at v = 0, and a
            # root at its very start (the net force reverses within the solver's first step, as
            # under a slow load ramp with a tiny friction force) would end it there, for ever
            return y[1] + s * _START_SPEED
        ev_zero_v.terminal = True
        ev_zero_v.direction = -s
        # without dry friction nothing can stick and the equation stays smooth
        # (c2 v|v| is C1) through a velocity reversal: no need to stop there
        events = (ev_zero_v,) if fc > 0 or shoe.breakaway_force > 0 else ()

        def ev_stop(tt, y):
            return y[0] - d_stop
        ev_stop.terminal = True
        ev_stop.direction = -1

        from scipy.integrate import solve_ivp  # (imported where used: 0.5 s of every run's start)

        sol = solve_ivp(rhs, (t, tb), (d, v), method="DOP853", rtol=rtol, atol=atol,
                        dense_output=True, events=events + (ev_stop,))
        if sol.status == -1:
            raise RuntimeError(f"shoegear simulation failed: {sol.message}")
        if sol.status == 1:
            te_v = sol.t_events[0][0] if events and sol.t_events[0].size else np.inf
            te_s = sol.t_events[-1][0] if sol.t_events[-1].size else np.inf
            te = min(te_v, te_s)
            traj.pieces.append((t, te, "ode", sol.sol))
            if te_s <= te_v:
                return "stop", float(te), d_stop, float(sol.y_events[-1][0][1])
            return "zero_v", float(te), float(sol.y_events[0][0][0]), 0.0
        traj.pieces.append((t, tb, "ode", sol.sol))
        t = float(tb)
        d, v = float(sol.y[0, -1]), float(sol.y[1, -1])
    return None, t, d, v


class _LinearArc:
    """Closed-form motion of m x'' + c x' + k x = F from (x0, v0) at t0 (under-damped).

    With y = x - F/k:  y = e^{-ζωτ}(y0 cos ω_d τ + (v0 + ζω y0)/ω_d sin ω_d τ).
    """

    def __init__(self, shoe, force, t0, x0, v0):
        m, c, k = shoe.equivalent_mass, shoe.viscous_damping, shoe.stiffness
        self.w = math.sqrt(k / m)
        self.z = c / (2 * math.sqrt(k * m))
        self.wd = self.w * math.sqrt(1 - self.z**2)
        self.xe = force / k
        self.t0, self.y0, self.v0 = t0, x0 - self.xe, v0
        self.B = (v0 + self.z * self.w * self.y0) / self.wd
        self.K = (self.z * self.w * v0 + self.w**2 * self.y0) / self.wd

    def __call__(self, t):
        tau = np.asarray(t, float) - self.t0
        e = np.exp(-self.z * self.w * tau)
        cs, sn = np.cos(self.wd * tau), np.sin(self.wd * tau)
        return np.array([self.xe + e * (self.y0 * cs + self.B * sn), e * (self.v0 * cs - self.K * sn)])

    def first_zero_velocity(self):
        """Time after t0 of the next velocity zero [s] (v0 cos θ − K sin θ = 0)."""
        phi = math.atan2(self.K, self.v0)
        th = math.pi / 2 - phi
        while th <= 1e-12:
            th += math.pi
        while th - math.pi > 1e-12:
            th -= math.pi
        return th / self.wd


def _slide_analytic(shoe, load, traj, t, d, v, s, t_end):
    """One sliding phase in direction s under piecewise-constant load, in closed form."""
    d_stop = shoe.stop_deflection
    for ta, tb, pa, pb in load.segments(t, t_end):
        if tb <= t:
            continue
        force = pa - shoe.threshold_force - s * shoe.coulomb_friction
        arc = _LinearArc(shoe, force, t, d, v)
        te = t + arc.first_zero_velocity()
        t_hi = min(te, tb)
        # between velocity zeros the motion is monotonic: one stop crossing at most
        if s < 0 and float(arc(t_hi)[0]) < d_stop:
            ts = brentq(lambda tt: float(arc(tt)[0]) - d_stop, t, t_hi, xtol=1e-15, rtol=1e-15)
            traj.pieces.append((t, ts, "ode", arc))
            return "stop", ts, d_stop, float(arc(ts)[1])
        if te <= tb:
            traj.pieces.append((t, te, "ode", arc))
            return "zero_v", te, float(arc(te)[0]), 0.0
        traj.pieces.append((t, tb, "ode", arc))
        d, v = (float(x) for x in arc(tb))
        t = tb
    return None, t, d, v


def _band_tol(shoe):
    """Net forces this close to the friction band's edge count as held [N] (rounding)."""
    return 1e-9 * max(shoe.breakaway_force, 1.0)


def _breakaway_time(load: LoadProtocol, shoe: Shoegear, d: float, t: float, t_end: float,
                    on_stop: bool):
    """First time >= t at which a stuck plate starts to slide, and its direction.

    The net static force ``P(t) - F_s(d)`` is linear on each load segment, so
    the crossing of the friction band ``±F_break`` is found exactly. On the
    stop only a downward break-away is possible.
    """
    fb = shoe.breakaway_force
    tol = _band_tol(shoe)
    fs = float(spring_force(d, shoe))
    for ta, tb, pa, pb in load.segments(t, t_end):
        fa, fbb = pa - fs, pb - fs
        if fa > fb + tol:
            return ta, 1.0
        if not on_stop and fa < -fb - tol:
            return ta, -1.0
        cand = []
        if fbb > fb and fbb != fa:
            cand.append((ta + (fb - fa) / (fbb - fa) * (tb - ta), 1.0))
        if not on_stop and fbb < -fb and fbb != fa:
            cand.append((ta + (-fb - fa) / (fbb - fa) * (tb - ta), -1.0))
        if cand:
            tc, s = min(cand)
            # step just past the crossing, so that the net force is clearly
            # outside the band (by twice the tolerance): at the exact edge,
            # rounding could make the plate stick again at the same instant
            rate = abs(fbb - fa) / (tb - ta)
            tc += 2 * tol / rate
            return min(max(tc, ta), tb), s
    return t_end, 0.0


def decay_time(t, d, t_change: float, d_final: float, band: float = 1e-3) -> float:
    """Decay time per CONTRACT §3 [s].

    Time from the load change to the last instant at which the plate is
    ``band`` or more from where it finally rests.

    Parameters
    ----------
    t : array_like
        Times [s], increasing, sampled densely enough to resolve the motion.
    d : array_like
        Deflection [m] (a fitted or smoothed trajectory, not noisy frames).
    t_change : float
        Time of the load change [s].
    d_final : float
        Final rest deflection [m].
    band : float
        Distance that counts as still moving [m]; the contract uses 1 mm.

    Returns
    -------
    float
        Decay time [s]; 0 if the plate never leaves the band after the
        change; ``inf`` if it is still outside the band at the last sample.
    """
    t = np.asarray(t, float)
    e = np.abs(np.asarray(d, float) - d_final) - band
    after = t >= t_change
    t, e = t[after], e[after]
    out = np.nonzero(e >= 0)[0]
    if out.size == 0:
        return 0.0
    i = out[-1]
    if i == t.size - 1:
        return float("inf")
    # linear interpolation of the crossing between samples i and i+1
    frac = e[i] / (e[i] - e[i + 1]) if e[i] != e[i + 1] else 0.0
    return float(t[i] + frac * (t[i + 1] - t[i]) - t_change)


# ------------------------------------------------------- compiled free response
#: the force law as the compiled kernels call it (:func:`_law`; replaced by its
#: Numba-compiled twin below, so kernels compiled anywhere inline the same law)
law_kernel = _law

def _rk4(d, v, x, s, m, k, k3, f0, c1, c2, fc, load):
    """One classical RK4 step of length ``x`` [s] sliding in direction ``s``: (d, v)."""
    a1 = (load - law_kernel(d, v, f0, k, k3, c1, c2) - s * fc) / m
    d2, v2 = d + 0.5 * x * v, v + 0.5 * x * a1
    a2 = (load - law_kernel(d2, v2, f0, k, k3, c1, c2) - s * fc) / m
    d3, v3 = d + 0.5 * x * v2, v + 0.5 * x * a2
    a3 = (load - law_kernel(d3, v3, f0, k, k3, c1, c2) - s * fc) / m
    d4, v4 = d + x * v3, v + x * a3
    a4 = (load - law_kernel(d4, v4, f0, k, k3, c1, c2) - s * fc) / m
    return d + x / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4), v + x / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)


def _rk4_root(d, v, h, kind, d_stop, s, m, k, k3, f0, c1, c2, fc, load):
    """Where in (0, h] the RK4 step from (d, v) meets the event (bisection + secant).

    ``kind`` 1: the velocity's zero; 2: the stop. Returns (x, d, v) there.
    """
    lo, hi = 0.0, h
    glo = v if kind == 1 else d - d_stop
    dn, vn = _rk4(d, v, h, s, m, k, k3, f0, c1, c2, fc, load)
    ghi = vn if kind == 1 else dn - d_stop
    x = h * glo / (glo - ghi) if glo != ghi else 0.5 * h
    for _ in range(100):
        dn, vn = _rk4(d, v, x, s, m, k, k3, f0, c1, c2, fc, load)
        g = vn if kind == 1 else dn - d_stop
        if g == 0.0 or hi - lo < 1e-14:  # 1e-14 s: far below a frame, and below 1e-14 m at 1 m/s
            break
        if (g > 0.0) == (glo > 0.0):
            lo, glo = x, g
        else:
            hi, ghi = x, g
        xn = lo + (hi - lo) * glo / (glo - ghi)
        x = xn if lo < xn < hi else 0.5 * (lo + hi)
    return x, dn, vn


def _free_response_kernel(m, k, k3, f0, c1, c2, fc, fb, e, d_stop, load, t0, d0, v0, tf, steps_per_period,
                          rest_speed):
    """Event-driven RK4 of the plate under a constant load from (t0, d0, v0).

    Plain Python, compiled by Numba (see :func:`free_response`). The physics of
    :func:`simulate`: sliding with ``Fc`` against the motion, stick at a
    velocity zero when the net static force is within ``fb``, rebound ``-e v``
    on the stop and rest on it below ``rest_speed``. Returns the deflections
    at the sorted times ``tf`` (``d0`` before ``t0``) and the number of impacts.
    """
    n = tf.shape[0]
    out = np.empty(n)
    i = 0
    while i < n and tf[i] < t0:
        out[i] = d0
        i += 1
    t, d, v = t0, d0, v0
    impacts = 0
    dry = fc > 0.0 or fb > 0.0
    while i < n:
        if v == 0.0:
            # at rest for an instant: stuck for good (the load is constant), or off the way the net force pushes
            net = load - law_kernel(d, 0.0, f0, k, k3, 0.0, 0.0)
            on_stop = d <= d_stop + 1e-15
            if (on_stop and net <= fb) or (not on_stop and abs(net) <= fb * (1.0 + 1e-9)):
                while i < n:
                    out[i] = d
                    i += 1
                break
            s = 1.0 if net > 0.0 else -1.0
        else:
            s = 1.0 if v > 0.0 else -1.0
        # the step from the tangent stiffness here (hardening shortens the period)
        h = 2.0 * math.pi * math.sqrt(m / max(k, k + 3.0 * k3 * d * d)) / steps_per_period
        while True:
            dn, vn = _rk4(d, v, h, s, m, k, k3, f0, c1, c2, fc, load)
            hs, event = h, 0
            if dry and s * vn <= 0.0:
                hs, dn, vn = _rk4_root(d, v, h, 1, d_stop, s, m, k, k3, f0, c1, c2, fc, load)
                event = 1
            if dn < d_stop:  # the stop (first, if both fall in this step)
                hs, dn, vn = _rk4_root(d, v, hs, 2, d_stop, s, m, k, k3, f0, c1, c2, fc, load)
                event = 2
            tn = t + hs
            # frames inside (t, tn]: cubic Hermite on d (slopes v), error ~ (ωh)^4/384 of the swing
            while i < n and tf[i] <= tn:
                tau = (tf[i] - t) / hs if hs > 0.0 else 1.0
                out[i] = ((1.0 + 2.0 * tau) * (1.0 - tau) ** 2 * d + tau * (1.0 - tau) ** 2 * hs * v
                          + tau * tau * (3.0 - 2.0 * tau) * dn + tau * tau * (tau - 1.0) * hs * vn)
                i += 1
            t, d, v = tn, dn, vn
            if event == 1:
                v = 0.0
                break
            if event == 2:
                impacts += 1
                d = d_stop
                v = -e * vn
                if abs(v) < rest_speed:
                    v = 0.0
                break
            if i >= n:
                break
    return out, impacts


try:  # Numba compiles the kernel to machine code (~100× the Python loop); optional
    import numba as _numba

    #: the force law compiled, for compiled integrators (this one, the rail simulator's)
    law_kernel = _numba.njit(cache=True, inline="always")(_law)
    _rk4 = _numba.njit(cache=True)(_rk4)
    _rk4_root = _numba.njit(cache=True)(_rk4_root)
    _free_response_compiled = _numba.njit(cache=True)(_free_response_kernel)
except ImportError:  # pragma: no cover - numba is a declared dependency
    _free_response_compiled = None


def free_response(shoe: Shoegear, load: float, t0: float, d0: float, t, *, v0: float = 0.0,
                  steps_per_period: int = 400):
    """Deflection [m] at times ``t`` [s] of the plate released at ``t0`` under a constant load.

    The free-vibration record's model: from ``(d0, v0)`` at ``t0`` under the
    constant load [N], the same physics as :func:`simulate` (every effect:
    cubic spring, viscous and quadratic damping, dry friction with stiction,
    the stop with restitution), integrated by classical RK4 with
    ``steps_per_period`` steps of the tangent small-oscillation period, events
    (velocity zero, stop impact) located inside the step by bisection/secant
    on the RK4 step itself, frames by cubic Hermite interpolation. At 400
    steps a period the error is ~1e-9 of the swing (tests/test_shoegear.py
    compares it with DOP853 at rtol 1e-10). Compiled by Numba: a 5 s record
    in ~0.1 ms, which makes output-error fits of the nonlinear laws cheap.

    Returns
    -------
    d : ndarray
        Deflections [m] at ``t`` (``d0`` before ``t0``).
    """
    tf = np.asarray(t, float)
    order = np.argsort(tf, kind="stable")
    kern = _free_response_compiled or _free_response_kernel
    out, _ = kern(float(shoe.equivalent_mass), float(shoe.stiffness), float(shoe.cubic_stiffness),
                  float(shoe.threshold_force), float(shoe.viscous_damping), float(shoe.quadratic_damping),
                  float(shoe.coulomb_friction), float(shoe.breakaway_force), float(shoe.restitution),
                  float(shoe.stop_deflection), float(load), float(t0), float(d0), float(v0),
                  np.ascontiguousarray(tf[order]), float(steps_per_period), _REST_SPEED)
    res = np.empty_like(out)
    res[order] = out
    return res

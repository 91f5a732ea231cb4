"""A simulation scenario (CONTRACT §3): loading, validation, and the shoegear it runs.

:func:`load_scenario` reads the TOML file and refuses anything malformed with
one :class:`ScenarioError` naming the file and key
(``paper.toml: [rail].supports_m[2]: 24.0 m lies outside the rail (0 … 23.2 m)``).
:func:`shoegear_from_identification` turns an ``identification.json`` into
the :class:`~shoerig.shoegear.Shoegear` the rail simulator uses, so friction
found on the rig changes the prediction. The shoe's parameters are read and
written through the shoegear registry (:data:`shoerig.shoegear.PARAMETERS`):
a scenario holds a :class:`~shoerig.shoegear.Shoegear` itself, beside the two
things that belong to the installation, not the shoe (``model`` and
``nominal_contact_force_N``).

An optional ``[uncertainty]`` table (:class:`UncertaintySpec`) states ranges
or distributions for what nobody measured (ramp gradient and shape, working
height, support and contact stiffness, contact and rail damping, the shoe's
parameters); :mod:`shoerig.sim.montecarlo` draws them.
"""

from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from ..errors import ParameterError, ShoerigInputError
from ..shoegear import PARAMETERS, Shoegear, parameter, rest_deflection, spring_force
from .passage import PLATE_LENGTH, Profile

__all__ = ["ScenarioError", "RailSpec", "RunSpec", "Scenario", "UncertainInput", "UncertaintySpec",
           "load_scenario", "scenario_from_dict", "shoegear_from_identification", "preset_path",
           "DEFAULT_SHOE", "RAIL_DAMPING_BAND_HZ"]

#: The shoe of a scenario whose ``[shoegear]`` table leaves a parameter out (the paper's, Table 2).
DEFAULT_SHOE = Shoegear(equivalent_mass=1.47, stiffness=260.6, threshold_force=120.0)

#: ``[uncertainty.rail] damping_ratio`` sets Rayleigh damping with this damping ratio at both
#: frequencies [Hz] (and a little less between): the supports' bounce (~2 Hz) up to the
#: contact and span modes (15–100 Hz).
RAIL_DAMPING_BAND_HZ = (2.0, 100.0)


class ScenarioError(ShoerigInputError):
    """A scenario file that cannot be run."""


@dataclass(frozen=True)
class RailSpec:
    """``[rail]``: the conductor rail [SI; profile rises in m]."""

    length: float
    mass_per_length: float
    bending_stiffness: float
    supports: tuple
    support_stiffness: float
    profile: tuple = ()             # ((x [m], rise [m]), ...)
    irregularity: tuple = ()        # ((wavelength [m], amplitude [m], phase [rad]), ...)
    rayleigh_damping: tuple = (0.0, 0.0)
    transition_length: float = 0.0  # [m]: every kink of the profile rounded over this length (0: kinked)

    def profile_model(self) -> Profile:
        pts = self.profile or ((0.0, 0.0), (self.length, 0.0))
        x, r = np.array(pts, float).T
        return Profile(x, r, tuple(self.irregularity), transition_length=self.transition_length)


@dataclass(frozen=True)
class RunSpec:
    """``[run]``: speeds [km/h], output points [m], method and numerics.

    ``refine``: after the grid, find every pass band's edges to
    ``refine_tolerance_kmh`` [km/h] by bisection, on a margin grid uniform
    in 1/v that is ``margin_step_kmh`` [km/h] fine at the lowest speed
    (:func:`shoerig.sim.sweep.refine_limit`).
    """

    speeds_kmh: tuple = (40, 60, 80, 100, 120, 140, 160)
    output_points: tuple = ()
    method: str = "fem"
    modes: int = 3
    time_step: float = 1e-4
    element_length: float = 0.1
    contact_stiffness: float = 5.0e4
    contact_damping_ratio: float = 0.0   # [contact] damping_ratio [-]
    contact_points: int = 1              # [contact] points
    point_spacing: float = PLATE_LENGTH  # [contact] point_spacing_m [m]

    def contact_kwargs(self) -> dict:
        """The ``[contact]`` table as :func:`~shoerig.sim.passage.simulate_pass` keywords (SI)."""
        return {"contact_stiffness": self.contact_stiffness, "contact_damping_ratio": self.contact_damping_ratio,
                "contact_points": self.contact_points, "point_spacing": self.point_spacing}
    refine: bool = True
    refine_tolerance_kmh: float = 1.0
    margin_step_kmh: float = 1.0


#: Distributions an ``[uncertainty]`` input may have, and the numbers each takes.
DISTRIBUTIONS = {"uniform": "[low, high]", "loguniform": "[low, high]", "normal": "[mean, standard deviation]"}


@dataclass(frozen=True)
class UncertainInput:
    """One assumption of the scenario drawn by the Monte Carlo.

    Attributes
    ----------
    section, key : str
        Where it acts: a key of the scenario's ``[section]`` (``rail``,
        ``shoegear``, ``contact``, ``run``) or one of the derived inputs
        ``rail.ramp_gradient`` [-], ``rail.damping_ratio`` [-] and
        ``shoegear.working_height_offset_mm`` [mm]. ``[contact]`` keys pass
        through: whatever that table accepts can be drawn.
    distribution : str
        ``uniform``, ``loguniform`` or ``normal`` (:data:`DISTRIBUTIONS`).
    parameters : tuple of float
        ``(low, high)``, or ``(mean, standard deviation)`` for ``normal``
        (in the key's unit, or as factors of the nominal value with ``relative``).
    relative : bool
        The drawn number multiplies the scenario's (or the identified) value.
    reason : str
        Why this range (shown in the report).
    """

    section: str
    key: str
    distribution: str
    parameters: tuple
    relative: bool = False
    reason: str = ""

    @property
    def name(self) -> str:
        return f"{self.section}.{self.key}"

    def ppf(self, u):
        """The input's value at probability ``u`` in (0, 1) (inverse CDF) [key's unit, or factor]."""
        from scipy.stats import norm

        u = np.asarray(u, float)
        a, b = self.parameters
        if self.distribution == "uniform":
            return a + (b - a) * u
        if self.distribution == "loguniform":
            return np.exp(np.log(a) + (np.log(b) - np.log(a)) * u)
        return a + b * norm.ppf(np.clip(u, norm.cdf(-3.0), norm.cdf(3.0)))   # truncated at ±3 sd

    def span(self):
        """The values checked at load time: the range's ends (normal: mean ± 3 sd)."""
        a, b = self.parameters
        return (a - 3 * b, a + 3 * b) if self.distribution == "normal" else (a, b)


@dataclass(frozen=True)
class UncertaintySpec:
    """``[uncertainty]``: the ranges of the assumptions and the Monte Carlo's settings.

    Attributes
    ----------
    inputs : tuple of UncertainInput
    limit_tolerance_kmh : float
        Bisection tolerance of each draw's limit [km/h].
    time_step : float or None
        The draws' time step [s] (None: ``[run] time_step_s``).
    speed_range_kmh : tuple or None
        (lowest, highest) speed [km/h] searched; None: the sweep's.
    base_samples : int or None
        Saltelli's N (a power of 2); None: chosen from the number of draws.
    walk_step_kmh : float
        Each draw walks upward from the sweep's lowest speed on a grid
        uniform in 1/v, this fine there [km/h] (:func:`shoerig.sim.sweep.phase_grid`).
    element_length : float or None
        The draws' rail element length [m] (None: ``[run] element_length_m``).
    """

    inputs: tuple = ()
    limit_tolerance_kmh: float = 2.0
    time_step: float | None = None
    speed_range_kmh: tuple | None = None
    base_samples: int | None = None
    walk_step_kmh: float = 2.0
    element_length: float | None = None

    def to_dict(self) -> dict:
        return {"limit_tolerance_kmh": self.limit_tolerance_kmh, "time_step_s": self.time_step,
                "speed_range_kmh": None if self.speed_range_kmh is None else list(self.speed_range_kmh),
                "base_samples": self.base_samples, "walk_step_kmh": self.walk_step_kmh,
                "element_length_m": self.element_length,
                "inputs": [{"name": i.name, "distribution": i.distribution, "parameters": list(i.parameters),
                            "relative": i.relative, "reason": i.reason} for i in self.inputs]}


@dataclass(frozen=True)
class Scenario:
    """A whole scenario; ``source`` names where it came from (for messages).

    ``shoe`` is the plate-equivalent :class:`~shoerig.shoegear.Shoegear`
    (``[shoegear]``, or the identified one after :meth:`with_shoe`);
    ``shoe_model`` is ``"lever"`` or ``"constant_force"`` and
    ``nominal_contact_force`` [N] sets the working height. ``data`` is the
    table as read (the Monte Carlo rebuilds drawn scenarios from it).
    """

    rail: RailSpec
    shoe: Shoegear
    run: RunSpec
    source: str = "scenario"
    shoe_source: str = "scenario [shoegear]"
    notes: tuple = field(default=())
    shoe_model: str = "lever"
    nominal_contact_force: float = 130.0
    uncertainty: UncertaintySpec | None = None
    data: dict = field(default_factory=dict, compare=False, repr=False)

    def with_shoe(self, shoe: Shoegear, source: str) -> "Scenario":
        """The scenario with another shoe (a lever shoe: the nominal force must exceed its threshold)."""
        if self.shoe_model == "lever" and not self.nominal_contact_force > shoe.threshold_force:
            raise ScenarioError(f"{source}: threshold {shoe.threshold_force:.1f} N is not below the scenario's "
                                f"nominal contact force {self.nominal_contact_force} N")
        return replace(self, shoe=shoe, shoe_source=source)

    def shoegear(self) -> Shoegear | None:
        """The shoe the simulator runs (None for a moving constant force)."""
        return self.shoe if self.shoe_model == "lever" else None

    def to_dict(self) -> dict:
        """The scenario as run, in the file's units and names."""
        r, u = self.rail, self.run
        out = {
            "rail": {"length_m": r.length, "mass_per_length_kg_per_m": r.mass_per_length,
                     "bending_stiffness_N_m2": r.bending_stiffness, "supports_m": list(r.supports),
                     "support_stiffness_N_per_m": "inf" if math.isinf(r.support_stiffness) else r.support_stiffness,
                     "profile": [[x, z * 1e3] for x, z in r.profile],
                     "irregularity": [[lam, a * 1e3, math.degrees(ph)] for lam, a, ph in r.irregularity],
                     "rayleigh_damping": list(r.rayleigh_damping), "transition_length_m": r.transition_length},
            "shoegear": {"model": self.shoe_model, **self.shoe.to_dict(skip_none=False),
                         "nominal_contact_force_N": self.nominal_contact_force, "source": self.shoe_source},
            "contact": {"stiffness_N_per_m": u.contact_stiffness, "damping_ratio": u.contact_damping_ratio,
                        "points": u.contact_points, "point_spacing_m": u.point_spacing},
            "run": {"speeds_kmh": list(u.speeds_kmh), "output_points_m": list(u.output_points),
                    "method": u.method, "modes": u.modes, "time_step_s": u.time_step,
                    "element_length_m": u.element_length, "refine": u.refine,
                    "refine_tolerance_kmh": u.refine_tolerance_kmh, "margin_step_kmh": u.margin_step_kmh},
            "source": self.source,
            "notes": list(self.notes),
        }
        if self.uncertainty is not None:
            out["uncertainty"] = self.uncertainty.to_dict()
        return out


_SECTIONS = {"rail", "shoegear", "contact", "run", "notes", "uncertainty"}
_RAIL = {"length_m", "mass_per_length_kg_per_m", "bending_stiffness_N_m2", "supports_m",
         "support_stiffness_N_per_m", "profile", "irregularity", "rayleigh_damping", "transition_length_m"}
#: [shoegear]: the registry's keys (shoerig.shoegear.PARAMETERS), the model and the nominal force
_SHOE_KEYS = {p.key for p in PARAMETERS} | {"model", "nominal_contact_force_N"}
_CONTACT = {"stiffness_N_per_m", "damping_ratio", "points", "point_spacing_m"}
_RUN = {"speeds_kmh", "output_points_m", "method", "modes", "time_step_s", "element_length_m",
        "refine", "refine_tolerance_kmh", "margin_step_kmh"}
#: [uncertainty]'s settings, and its sub-tables of inputs with the derived inputs each accepts
_UNC = {"limit_tolerance_kmh", "time_step_s", "speed_range_kmh", "base_samples", "walk_step_kmh",
        "element_length_m"}
_UNC_DERIVED = {"rail": {"ramp_gradient", "damping_ratio"}, "shoegear": {"working_height_offset_mm"},
                "contact": set()}


class _Reader:
    def __init__(self, src):
        self.src = src

    def fail(self, key, msg):
        raise ScenarioError(f"{self.src}: {key}: {msg}")

    def keys(self, table, allowed, where):
        if not isinstance(table, dict):
            self.fail(where, f"expected a table, got {type(table).__name__}")
        for k in table:
            if k not in allowed:
                self.fail(f"{where}.{k}", f"unknown key (known: {', '.join(sorted(allowed))})")

    def number(self, table, key, where, *, required=True, default=None, positive=False, nonneg=False,
               allow_inf=False):
        if key not in table:
            if required:
                self.fail(f"{where}.{key}", "missing")
            return default
        v = table[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(f"{where}.{key}", f"expected a number, got {v!r}")
        v = float(v)
        if math.isnan(v) or (math.isinf(v) and not allow_inf):
            self.fail(f"{where}.{key}", f"expected a finite number, got {v}")
        if positive and not v > 0:
            self.fail(f"{where}.{key}", f"must be positive, got {v}")
        if nonneg and v < 0:
            self.fail(f"{where}.{key}", f"must not be negative, got {v}")
        return v

    def numbers(self, table, key, where, *, required=True, default=(), width=None):
        if key not in table:
            if required:
                self.fail(f"{where}.{key}", "missing")
            return default
        v = table[key]
        if not isinstance(v, list):
            self.fail(f"{where}.{key}", f"expected a list, got {v!r}")
        out = []
        for i, item in enumerate(v):
            if width is None:
                if isinstance(item, bool) or not isinstance(item, (int, float)) or not math.isfinite(item):
                    self.fail(f"{where}.{key}[{i}]", f"expected a number, got {item!r}")
                out.append(float(item))
            else:
                ok = isinstance(item, list) and len(item) in width and all(
                    isinstance(z, (int, float)) and not isinstance(z, bool) and math.isfinite(z) for z in item)
                if not ok:
                    self.fail(f"{where}.{key}[{i}]", f"expected {' or '.join(map(str, width))} numbers, got {item!r}")
                out.append(tuple(float(z) for z in item))
        return tuple(out)


def scenario_from_dict(data: dict, source: str = "scenario") -> Scenario:
    """Validate a parsed scenario (CONTRACT §3) and build a :class:`Scenario`."""
    rd = _Reader(source)
    rd.keys(data, _SECTIONS, "scenario")
    if "rail" not in data:
        rd.fail("[rail]", "missing")
    r = data["rail"]
    rd.keys(r, _RAIL, "[rail]")
    length = rd.number(r, "length_m", "[rail]", positive=True)
    rail = RailSpec(
        length=length,
        mass_per_length=rd.number(r, "mass_per_length_kg_per_m", "[rail]", positive=True),
        bending_stiffness=rd.number(r, "bending_stiffness_N_m2", "[rail]", positive=True),
        supports=rd.numbers(r, "supports_m", "[rail]"),
        support_stiffness=rd.number(r, "support_stiffness_N_per_m", "[rail]", positive=True, allow_inf=True),
    )
    for i, x in enumerate(rail.supports):
        if not 0 <= x <= length:
            rd.fail(f"[rail].supports_m[{i}]", f"{x} m lies outside the rail (0 … {length} m)")
    if len(set(rail.supports)) != len(rail.supports):
        rd.fail("[rail].supports_m", "two supports at the same place")
    if len(rail.supports) < 2:
        rd.fail("[rail].supports_m", "needs at least two supports (one leaves the rail free to tip)")
    prof = rd.numbers(r, "profile", "[rail]", required=False, width=(2,))
    if prof:
        xs = [p[0] for p in prof]
        if len(prof) < 2 or any(b <= a for a, b in zip(xs, xs[1:])):
            rd.fail("[rail].profile", "needs two or more [x_m, rise_mm] pairs with increasing x_m")
        if xs[0] > 0 or xs[-1] < length:
            rd.fail("[rail].profile", f"must cover the whole rail (0 … {length} m), covers {xs[0]} … {xs[-1]} m")
        prof = tuple((x, z * 1e-3) for x, z in prof)
    irr = rd.numbers(r, "irregularity", "[rail]", required=False, width=(2, 3))
    for i, it in enumerate(irr):
        if it[0] <= 0:
            rd.fail(f"[rail].irregularity[{i}]", "wavelength_m must be positive")
    irr = tuple((it[0], it[1] * 1e-3, math.radians(it[2]) if len(it) > 2 else 0.0) for it in irr)
    ray = rd.numbers(r, "rayleigh_damping", "[rail]", required=False, default=(0.0, 0.0))
    if len(ray) != 2 or min(ray) < 0:
        rd.fail("[rail].rayleigh_damping", "expected [alpha_1_per_s, beta_s], both >= 0")
    tl = rd.number(r, "transition_length_m", "[rail]", required=False, default=0.0, nonneg=True)
    rail = replace(rail, profile=prof, irregularity=irr, rayleigh_damping=ray, transition_length=tl)
    if tl > 0:
        try:
            rail.profile_model()
        except ParameterError as e:
            rd.fail("[rail].transition_length_m", str(e))

    s = data.get("shoegear", {})
    rd.keys(s, _SHOE_KEYS, "[shoegear]")
    given = {}
    for p in PARAMETERS:   # every [shoegear] parameter is >= 0 except the stop's position
        if p.key in s:
            given[p.key] = rd.number(s, p.key, "[shoegear]", nonneg=p.name != "stop_deflection")
    for key in ("equivalent_mass_kg", "plate_stiffness_N_per_m", "nominal_contact_force_N"):
        if key in s and not s[key] > 0:
            rd.fail(f"[shoegear].{key}", f"must be positive, got {s[key]}")
    nominal = rd.number(s, "nominal_contact_force_N", "[shoegear]", required=False, default=130.0)
    model = s.get("model", "lever")
    if model not in ("lever", "constant_force"):
        rd.fail("[shoegear].model", f"expected 'lever' or 'constant_force', got {model!r}")
    if given.get("restitution", 0.0) >= 1:
        rd.fail("[shoegear].restitution", f"must be below 1, got {given['restitution']}")
    if given.get("stiction_force_N") is not None and given["stiction_force_N"] < given.get("coulomb_friction_N", 0.0):
        rd.fail("[shoegear].stiction_force_N", "must be at least coulomb_friction_N")
    shoe = Shoegear.from_dict(given, base=DEFAULT_SHOE)
    if model == "lever" and not nominal > shoe.threshold_force:
        rd.fail("[shoegear].nominal_contact_force_N", f"{nominal} N does not exceed the "
                f"threshold {shoe.threshold_force} N: the plate would never leave its stop")

    c = data.get("contact", {})
    rd.keys(c, _CONTACT, "[contact]")
    kc = rd.number(c, "stiffness_N_per_m", "[contact]", required=False, default=5.0e4, positive=True)
    zeta = rd.number(c, "damping_ratio", "[contact]", required=False, default=0.0, nonneg=True)
    npts = c.get("points", 1)
    if isinstance(npts, bool) or npts not in (1, 2):
        rd.fail("[contact].points", f"expected 1 or 2 (the paper's two points, §7 Fig. 24), got {npts!r}")
    spacing = rd.number(c, "point_spacing_m", "[contact]", required=False, default=PLATE_LENGTH, positive=True)

    u = data.get("run", {})
    rd.keys(u, _RUN, "[run]")
    speeds = rd.numbers(u, "speeds_kmh", "[run]", required=False, default=RunSpec.speeds_kmh)
    if not speeds or min(speeds) <= 0:
        rd.fail("[run].speeds_kmh", "expected one or more positive speeds")
    if len(set(speeds)) != len(speeds):
        rd.fail("[run].speeds_kmh", "a speed is listed twice")
    pts = rd.numbers(u, "output_points_m", "[run]", required=False)
    for i, x in enumerate(pts):
        if not 0 <= x <= length:
            rd.fail(f"[run].output_points_m[{i}]", f"{x} m lies outside the rail (0 … {length} m)")
    method = u.get("method", "fem")
    if method not in ("fem", "modal"):
        rd.fail("[run].method", f"expected 'fem' or 'modal', got {method!r}")
    modes = u.get("modes", 3)
    if isinstance(modes, bool) or not isinstance(modes, int) or modes < 1:
        rd.fail("[run].modes", f"expected a whole number >= 1, got {modes!r}")
    dt = rd.number(u, "time_step_s", "[run]", required=False, default=1e-4, positive=True)
    le = rd.number(u, "element_length_m", "[run]", required=False, default=0.1, positive=True)
    if dt > 1e-3:
        rd.fail("[run].time_step_s", f"{dt} s is too long to resolve the contact (at most 1e-3 s)")
    if le > length / 4:
        rd.fail("[run].element_length_m", f"{le} m gives fewer than 4 elements on a {length} m rail")
    if method == "modal":
        sup = sorted(rail.supports)
        if not (math.isinf(rail.support_stiffness) and len(sup) == 2 and sup[0] == 0 and sup[1] == length):
            rd.fail("[run].method", "'modal' is the §2–4 model of one simply supported span: it needs "
                    "supports_m = [0, length_m] with support_stiffness_N_per_m = inf")
    if method == "modal" and (npts != 1 or zeta):
        rd.fail("[contact].points" if npts != 1 else "[contact].damping_ratio",
                "[run].method = 'modal' keeps one permanent contact point: use method = 'fem'")
    if spacing > length / 4:
        rd.fail("[contact].point_spacing_m", f"{spacing} m is not a sliding plate on a {length} m rail")
    refine = u.get("refine", True)
    if not isinstance(refine, bool):
        rd.fail("[run].refine", f"expected true or false, got {refine!r}")
    rtol = rd.number(u, "refine_tolerance_kmh", "[run]", required=False, default=1.0, positive=True)
    mstep = rd.number(u, "margin_step_kmh", "[run]", required=False, default=1.0, positive=True)
    if rtol > mstep:
        rd.fail("[run].refine_tolerance_kmh", f"{rtol} km/h is coarser than the margin grid ({mstep} km/h)")
    run = RunSpec(speeds_kmh=tuple(speeds), output_points=tuple(pts), method=method, modes=modes,
                  time_step=dt, element_length=le, contact_stiffness=kc, contact_damping_ratio=zeta,
                  contact_points=int(npts), point_spacing=spacing, refine=refine,
                  refine_tolerance_kmh=rtol, margin_step_kmh=mstep)
    notes = data.get("notes", [])
    if isinstance(notes, str):
        notes = [notes]
    if not isinstance(notes, list) or not all(isinstance(n, str) for n in notes):
        rd.fail("notes", "expected a list of strings")
    scn = Scenario(rail, shoe, run, source=source, notes=tuple(notes), shoe_model=model,
                   nominal_contact_force=nominal, data=copy.deepcopy(data))
    if "uncertainty" in data:
        scn = replace(scn, uncertainty=_uncertainty(rd, data["uncertainty"], scn))
    return scn


def _uncertainty(rd: _Reader, table, scn: Scenario) -> UncertaintySpec:
    """Parse and check ``[uncertainty]``: every range's ends must give a scenario that can run."""
    subs = set(_UNC_DERIVED)
    rd.keys(table, _UNC | subs, "[uncertainty]")
    tol = rd.number(table, "limit_tolerance_kmh", "[uncertainty]", required=False, default=2.0, positive=True)
    walk = rd.number(table, "walk_step_kmh", "[uncertainty]", required=False, default=2.0, positive=True)
    dt = rd.number(table, "time_step_s", "[uncertainty]", required=False, default=None, positive=True)
    if dt is not None and dt > 1e-3:
        rd.fail("[uncertainty].time_step_s", f"{dt} s is too long to resolve the contact (at most 1e-3 s)")
    le = rd.number(table, "element_length_m", "[uncertainty]", required=False, default=None, positive=True)
    if le is not None and le > scn.rail.length / 4:
        rd.fail("[uncertainty].element_length_m", f"{le} m gives fewer than 4 elements on a {scn.rail.length} m rail")
    rng = rd.numbers(table, "speed_range_kmh", "[uncertainty]", required=False, default=None)
    if rng is not None and (len(rng) != 2 or not 0 < rng[0] < rng[1]):
        rd.fail("[uncertainty].speed_range_kmh", f"expected [lowest, highest] with 0 < lowest < highest, got {list(rng)}")
    ns = table.get("base_samples")
    if ns is not None and (isinstance(ns, bool) or not isinstance(ns, int) or ns < 2 or ns & (ns - 1)):
        rd.fail("[uncertainty].base_samples", f"expected a power of 2, at least 2 (Saltelli's N), got {ns!r}")
    inputs = []
    for sec in sorted(subs & set(table)):
        sub = table[sec]
        where = f"[uncertainty.{sec}]"
        if not isinstance(sub, dict):
            rd.fail(where, f"expected a table, got {type(sub).__name__}")
        for key, spec in sub.items():
            inputs.append(_uncertain_input(rd, sec, key, spec, scn))
    return UncertaintySpec(tuple(inputs), tol, dt, None if rng is None else tuple(rng), ns, walk, le)


def _uncertain_input(rd: _Reader, sec, key, spec, scn) -> UncertainInput:
    where = f"[uncertainty.{sec}].{key}"
    if sec == "shoegear" and key in ("model",):
        rd.fail(where, "the shoe's model is not a number to draw")
    if not isinstance(spec, dict):
        rd.fail(where, "expected an inline table such as { uniform = [low, high], reason = \"...\" }")
    dists = [k for k in spec if k in DISTRIBUTIONS]
    extra = [k for k in spec if k not in DISTRIBUTIONS and k not in ("relative", "reason")]
    if extra:
        rd.fail(f"{where}.{extra[0]}", f"unknown key (known: {', '.join(sorted(DISTRIBUTIONS))}, relative, reason)")
    if len(dists) != 1:
        rd.fail(where, f"give exactly one distribution: {', '.join(f'{k} = {v}' for k, v in DISTRIBUTIONS.items())}")
    dist = dists[0]
    par = rd.numbers(spec, dist, where)
    if len(par) != 2:
        rd.fail(f"{where}.{dist}", f"expected {DISTRIBUTIONS[dist]}, got {list(par)}")
    if dist != "normal" and not par[0] < par[1]:
        rd.fail(f"{where}.{dist}", f"expected low < high, got {list(par)}")
    if dist == "loguniform" and not par[0] > 0:
        rd.fail(f"{where}.{dist}", f"a log-uniform range must be positive, got {list(par)}")
    if dist == "normal" and not par[1] > 0:
        rd.fail(f"{where}.{dist}", f"the standard deviation must be positive, got {par[1]}")
    rel = spec.get("relative", False)
    if not isinstance(rel, bool):
        rd.fail(f"{where}.relative", f"expected true or false, got {rel!r}")
    reason = spec.get("reason", "")
    if not isinstance(reason, str):
        rd.fail(f"{where}.reason", f"expected a string, got {reason!r}")
    inp = UncertainInput(sec, key, dist, tuple(par), rel, reason)
    derived = _UNC_DERIVED[sec]
    if key not in derived:
        allowed = {"rail": _RAIL - {"supports_m", "profile", "irregularity", "rayleigh_damping"},
                   "shoegear": _SHOE_KEYS - {"model"}, "contact": None}[sec]
        if allowed is not None and key not in allowed:
            rd.fail(where, f"not a number of [{sec}] that can be drawn (known: {', '.join(sorted(allowed | derived))})")
    if rel and key == "damping_ratio" and sec == "rail":
        rd.fail(f"{where}.relative", "the nominal rail damping ratio is not defined: give absolute values")
    for v in inp.span():   # each end of the range must give a scenario that runs
        try:
            apply_inputs(scn, {inp: float(v)}, source=where)
        except (ShoerigInputError, ValueError) as e:
            msg = str(e)
            msg = msg[len(where) + 2:] if msg.startswith(where + ": ") else msg
            raise ScenarioError(f"{rd.src}: {where}: at {v:g}: {msg}") from None
    return inp


def _ramp_gradient(profile_mm):
    """Gradient [-] of the profile's entry ramp (the segment that meets the flat section), or None."""
    pts = [tuple(p) for p in profile_mm]
    for i, (x, z) in enumerate(pts):
        if abs(z) <= 1e-9 and i > 0:
            (x0, z0) = pts[i - 1]
            return abs(z0 - z) * 1e-3 / (x - x0)
    return None


def apply_inputs(scn: Scenario, values: dict, *, source: str = "monte carlo draw") -> Scenario:
    """The scenario with drawn assumptions put in: ``values`` maps :class:`UncertainInput` -> number.

    Keys of ``[rail]``, ``[contact]`` and ``[run]`` are written into the
    scenario's table and the whole scenario is validated again (so a key
    that the ``[contact]`` table accepts, whatever it is, can be drawn);
    ``rail.ramp_gradient`` scales the rise of every profile point outside
    the flat section (kinks stay where they are); ``rail.damping_ratio`` sets
    Rayleigh damping with that ratio at :data:`RAIL_DAMPING_BAND_HZ`. Shoe
    parameters change the scenario's shoe (identified or not) through the
    registry, the mass following the stiffness (the frequency is what was
    measured); ``working_height_offset_mm`` lowers the shoe's base toward the
    rail by that much [mm], i.e. raises the nominal force to the spring's
    force at the working deflection plus the offset.
    """
    data = copy.deepcopy(scn.data)
    data.pop("uncertainty", None)
    shoe_changes, offset, nominal = {}, 0.0, scn.nominal_contact_force
    for inp, v in values.items():
        sec, key = inp.section, inp.key
        tab = data.setdefault(sec, {})
        if sec == "rail" and key == "ramp_gradient":
            prof = tab.get("profile")
            g0 = _ramp_gradient(prof or [])
            if g0 is None or g0 <= 0:
                raise ScenarioError(f"{source}: the profile has no end ramp whose gradient could change")
            f = v if inp.relative else v / g0
            zero = [i for i, (_, z) in enumerate(prof) if abs(z) <= 1e-9]
            a, b = zero[0], zero[-1]
            tab["profile"] = [[x, z * f if (i < a or i > b) else z] for i, (x, z) in enumerate(prof)]
        elif sec == "rail" and key == "damping_ratio":
            w1, w2 = (2 * math.pi * f for f in RAIL_DAMPING_BAND_HZ)
            tab["rayleigh_damping"] = [2 * v * w1 * w2 / (w1 + w2), 2 * v / (w1 + w2)]
        elif sec == "shoegear" and key == "working_height_offset_mm":
            offset = v
        elif sec == "shoegear" and key == "nominal_contact_force_N":
            nominal = v * scn.nominal_contact_force if inp.relative else v
        elif sec == "shoegear":
            p = parameter(key)
            base = getattr(scn.shoe, p.name)
            shoe_changes[key] = v * (base or 0.0) * p.scale if inp.relative else v
        else:
            if inp.relative:
                base = tab.get(key, _nominal_value(scn, sec, key))
                v = v * float(base)
            tab[key] = v
    new = scenario_from_dict(data, source)
    shoe = scn.shoe
    if shoe_changes:
        for key, v in shoe_changes.items():
            p = parameter(key)
            if v < 0 and p.name != "stop_deflection":
                v = 0.0          # a normal draw below zero: the law's parameter cannot be negative
            if p.name == "restitution":
                v = min(v, 0.99)
            shoe_changes[key] = v
        new_shoe = Shoegear.from_dict(shoe_changes, base=shoe)
        if "plate_stiffness_N_per_m" in shoe_changes and "equivalent_mass_kg" not in shoe_changes:
            new_shoe = new_shoe.with_(equivalent_mass=shoe.equivalent_mass * new_shoe.stiffness / shoe.stiffness)
        shoe = new_shoe
    if offset and scn.shoe_model == "lever":
        nominal = float(spring_force(rest_deflection(nominal, shoe) + offset * 1e-3, shoe))
    new = replace(new, nominal_contact_force=nominal, uncertainty=scn.uncertainty)
    return new.with_shoe(shoe, scn.shoe_source)


def _nominal_value(scn: Scenario, sec, key):
    d = scn.to_dict().get(sec, {})
    if key not in d or isinstance(d[key], (list, dict, str)) or d[key] is None:
        raise ScenarioError(f"[uncertainty.{sec}].{key}: relative needs a nominal value in [{sec}]")
    return d[key]


def preset_path(name: str) -> Path:
    """Path of a scenario shipped with shoerig (``paper``)."""
    p = Path(__file__).resolve().parent.parent / "presets" / f"scenario_{name}.toml"
    if not p.is_file():
        raise ScenarioError(f"no scenario preset {name!r}")
    return p


def load_scenario(path) -> Scenario:
    """Read and validate a scenario TOML file (or a preset name such as ``paper``)."""
    p = Path(path)
    if not p.exists() and p.suffix == "" and len(p.parts) == 1:
        p = preset_path(str(path))
    if not p.is_file():
        raise ScenarioError(f"{path}: no such scenario file")
    from ..io import read_toml

    return scenario_from_dict(read_toml(p, ScenarioError), p.name)


def shoegear_from_identification(ident: dict, base: Shoegear | None = None, which: str = "selected",
                                 record: int = 0, source: str = "identification.json") -> Shoegear:
    """The shoe that an ``identification.json`` describes, as a :class:`~shoerig.shoegear.Shoegear`.

    Static stiffness, threshold (and cubic term) from the static records; mass
    and the damping/friction/stop laws from the dynamic record's ``selected``
    model (or ``baseline``: the published linear viscous model), read through
    the registry (:meth:`Shoegear.from_dict`). A law the model does not
    name is absent (zero), whatever ``base`` had; ``base`` is accepted for
    the callers that pass the scenario's shoe. The nominal contact force is
    the scenario's: :meth:`Scenario.with_shoe` checks it against the threshold.
    """
    try:
        st = ident["static"]
        dyn = ident["dynamic"][record]
        model = dyn[which]
        p = model["parameters"]
        first = Shoegear(equivalent_mass=float(p.get("equivalent_mass_kg", dyn["equivalent_mass_kg"])),
                         stiffness=float(st["plate_stiffness_N_per_m"]),
                         threshold_force=float(p.get("threshold_force_N", st["threshold_force_N"])))
    except (KeyError, IndexError, TypeError, ValueError) as e:
        raise ScenarioError(f"{source}: not an identification.json with static and dynamic results ({e})") from None
    law = {k: v for k, v in p.items() if k not in ("plate_stiffness_N_per_m", "equivalent_mass_kg",
                                                   "threshold_force_N")}
    if "cubic_stiffness_N_per_m3" not in law and "cubic_stiffness_N_per_m3" in st:
        law["cubic_stiffness_N_per_m3"] = st["cubic_stiffness_N_per_m3"]
    try:
        return Shoegear.from_dict(law, base=first)
    except (ShoerigInputError, TypeError, ValueError) as e:
        raise ScenarioError(f"{source}: the identified shoe is not usable: {e}") from None


def spec_dict(spec) -> dict:
    """A dataclass as a plain dict (for JSON)."""
    return asdict(spec)

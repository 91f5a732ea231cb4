"""A simulation scenario (CONTRACT §3): loading, validation, and the shoegear it runs.

:func:`load_scenario` reads the TOML file and refuses anything malformed with
one :class:`ScenarioError` naming the file and key
(``paper.toml: [rail].supports_m[2]: 24.0 m lies outside the rail (0 … 23.2 m)``).
:func:`shoegear_from_identification` turns an ``identification.json`` into
the :class:`~shoerig.shoegear.Shoegear` the rail simulator uses, so friction
found on the rig changes the prediction.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from ..errors import ShoerigInputError
from ..shoegear import Shoegear
from .passage import PLATE_LENGTH, Profile

__all__ = ["ScenarioError", "RailSpec", "ShoeSpec", "RunSpec", "Scenario", "load_scenario",
           "scenario_from_dict", "shoegear_from_identification", "preset_path"]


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

    def profile_model(self) -> Profile:
        pts = self.profile or ((0.0, 0.0), (self.length, 0.0))
        x, r = np.array(pts, float).T
        return Profile(x, r, tuple(self.irregularity))


@dataclass(frozen=True)
class ShoeSpec:
    """``[shoegear]``: the shoe as given in the scenario (plate-equivalent, SI)."""

    equivalent_mass: float = 1.47
    plate_stiffness: float = 260.6
    threshold_force: float = 120.0
    viscous_damping: float = 0.0
    coulomb_friction: float = 0.0
    nominal_contact_force: float = 130.0
    model: str = "lever"
    stiction_force: float | None = None
    quadratic_damping: float = 0.0
    cubic_stiffness: float = 0.0
    restitution: float = 0.0
    stop_deflection: float = 0.0

    def shoegear(self) -> Shoegear:
        return Shoegear(equivalent_mass=self.equivalent_mass, stiffness=self.plate_stiffness,
                        threshold_force=self.threshold_force, cubic_stiffness=self.cubic_stiffness,
                        viscous_damping=self.viscous_damping, quadratic_damping=self.quadratic_damping,
                        coulomb_friction=self.coulomb_friction, stiction_force=self.stiction_force,
                        restitution=self.restitution, stop_deflection=self.stop_deflection)


@dataclass(frozen=True)
class RunSpec:
    """``[run]``: speeds [km/h], output points [m], method and numerics."""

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


@dataclass(frozen=True)
class Scenario:
    """A whole scenario; ``source`` names where it came from (for messages)."""

    rail: RailSpec
    shoe: ShoeSpec
    run: RunSpec
    source: str = "scenario"
    shoe_source: str = "scenario [shoegear]"
    notes: tuple = field(default=())

    def with_shoe(self, shoe: ShoeSpec, source: str) -> "Scenario":
        return replace(self, shoe=shoe, shoe_source=source)

    def to_dict(self) -> dict:
        """The scenario as run, in the file's units and names."""
        r, s, u = self.rail, self.shoe, self.run
        return {
            "rail": {"length_m": r.length, "mass_per_length_kg_per_m": r.mass_per_length,
                     "bending_stiffness_N_m2": r.bending_stiffness, "supports_m": list(r.supports),
                     "support_stiffness_N_per_m": "inf" if math.isinf(r.support_stiffness) else r.support_stiffness,
                     "profile": [[x, z * 1e3] for x, z in r.profile],
                     "irregularity": [[lam, a * 1e3, math.degrees(ph)] for lam, a, ph in r.irregularity],
                     "rayleigh_damping": list(r.rayleigh_damping)},
            "shoegear": {"model": s.model, "equivalent_mass_kg": s.equivalent_mass,
                         "plate_stiffness_N_per_m": s.plate_stiffness, "threshold_force_N": s.threshold_force,
                         "viscous_damping_N_s_per_m": s.viscous_damping, "coulomb_friction_N": s.coulomb_friction,
                         "stiction_force_N": s.stiction_force,
                         "quadratic_damping_N_s2_per_m2": s.quadratic_damping,
                         "cubic_stiffness_N_per_m3": s.cubic_stiffness, "restitution": s.restitution,
                         "stop_deflection_mm": s.stop_deflection * 1e3,
                         "nominal_contact_force_N": s.nominal_contact_force, "source": self.shoe_source},
            "contact": {"stiffness_N_per_m": u.contact_stiffness, "damping_ratio": u.contact_damping_ratio,
                        "points": u.contact_points, "point_spacing_m": u.point_spacing},
            "run": {"speeds_kmh": list(u.speeds_kmh), "output_points_m": list(u.output_points),
                    "method": u.method, "modes": u.modes, "time_step_s": u.time_step,
                    "element_length_m": u.element_length},
            "source": self.source,
            "notes": list(self.notes),
        }


_SECTIONS = {"rail", "shoegear", "contact", "run", "notes"}
_RAIL = {"length_m", "mass_per_length_kg_per_m", "bending_stiffness_N_m2", "supports_m",
         "support_stiffness_N_per_m", "profile", "irregularity", "rayleigh_damping"}
_SHOE = {"equivalent_mass_kg": "equivalent_mass", "plate_stiffness_N_per_m": "plate_stiffness",
         "threshold_force_N": "threshold_force", "viscous_damping_N_s_per_m": "viscous_damping",
         "coulomb_friction_N": "coulomb_friction", "nominal_contact_force_N": "nominal_contact_force",
         "stiction_force_N": "stiction_force", "quadratic_damping_N_s2_per_m2": "quadratic_damping",
         "cubic_stiffness_N_per_m3": "cubic_stiffness", "restitution": "restitution"}
#: accepted in [shoegear] in mm (converted)
_SHOE_MM = {"stop_deflection_mm": "stop_deflection"}
_CONTACT = {"stiffness_N_per_m", "damping_ratio", "points", "point_spacing_m"}
_RUN = {"speeds_kmh", "output_points_m", "method", "modes", "time_step_s", "element_length_m"}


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
    rail = replace(rail, profile=prof, irregularity=irr, rayleigh_damping=ray)

    s = data.get("shoegear", {})
    rd.keys(s, set(_SHOE) | set(_SHOE_MM) | {"model"}, "[shoegear]")
    kw = {}
    for key, attr in _SHOE_MM.items():
        if key in s:
            kw[attr] = rd.number(s, key, "[shoegear]") * 1e-3
    for key, attr in _SHOE.items():
        if key in s:
            kw[attr] = rd.number(s, key, "[shoegear]", nonneg=True)
    for key in ("equivalent_mass_kg", "plate_stiffness_N_per_m", "nominal_contact_force_N"):
        if key in s and not s[key] > 0:
            rd.fail(f"[shoegear].{key}", f"must be positive, got {s[key]}")
    model = s.get("model", "lever")
    if model not in ("lever", "constant_force"):
        rd.fail("[shoegear].model", f"expected 'lever' or 'constant_force', got {model!r}")
    shoe = ShoeSpec(model=model, **kw)
    if shoe.restitution >= 1:
        rd.fail("[shoegear].restitution", f"must be below 1, got {shoe.restitution}")
    if shoe.stiction_force is not None and shoe.stiction_force < shoe.coulomb_friction:
        rd.fail("[shoegear].stiction_force_N", "must be at least coulomb_friction_N")
    if model == "lever" and not shoe.nominal_contact_force > shoe.threshold_force:
        rd.fail("[shoegear].nominal_contact_force_N", f"{shoe.nominal_contact_force} N does not exceed the "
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
    run = RunSpec(speeds_kmh=tuple(speeds), output_points=tuple(pts), method=method, modes=modes,
                  time_step=dt, element_length=le, contact_stiffness=kc, contact_damping_ratio=zeta,
                  contact_points=int(npts), point_spacing=spacing)
    notes = data.get("notes", [])
    if isinstance(notes, str):
        notes = [notes]
    if not isinstance(notes, list) or not all(isinstance(n, str) for n in notes):
        rd.fail("notes", "expected a list of strings")
    return Scenario(rail, shoe, run, source=source, notes=tuple(notes))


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
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ScenarioError(f"{p.name}: not valid TOML: {e}") from None
    return scenario_from_dict(data, p.name)


def shoegear_from_identification(ident: dict, base: ShoeSpec, which: str = "selected",
                                 record: int = 0, source: str = "identification.json") -> ShoeSpec:
    """The shoe that an ``identification.json`` describes, as a :class:`ShoeSpec`.

    Static stiffness, threshold (and cubic term) from the static records; mass
    and the damping/friction/stop laws from the dynamic record's ``selected``
    model (or ``baseline``: the published linear viscous model). The nominal
    contact force is the scenario's.
    """
    try:
        st = ident["static"]
        dyn = ident["dynamic"][record]
        model = dyn[which]
        p = model["parameters"]
        mass = float(p.get("equivalent_mass_kg", dyn["equivalent_mass_kg"]))
        k = float(st["plate_stiffness_N_per_m"])
        f0 = float(p.get("threshold_force_N", st["threshold_force_N"]))
    except (KeyError, IndexError, TypeError, ValueError) as e:
        raise ScenarioError(f"{source}: not an identification.json with static and dynamic results ({e})") from None
    k3 = float(p.get("cubic_stiffness_N_per_m3", st.get("cubic_stiffness_N_per_m3", 0.0)))
    fc = float(p.get("coulomb_friction_N", 0.0))
    fs = p.get("stiction_force_N")
    fs = None if fs is None else max(float(fs), fc)
    spec = replace(base, equivalent_mass=mass, plate_stiffness=k, threshold_force=f0,
                   viscous_damping=float(p.get("viscous_damping_N_s_per_m", 0.0)), coulomb_friction=fc,
                   stiction_force=fs, quadratic_damping=float(p.get("quadratic_damping_N_s2_per_m2", 0.0)),
                   cubic_stiffness=k3, restitution=float(p.get("restitution", 0.0)),
                   stop_deflection=float(p.get("stop_deflection_mm", 0.0)) * 1e-3, model="lever")
    try:
        spec.shoegear()
    except ShoerigInputError as e:
        raise ScenarioError(f"{source}: the identified shoe is not usable: {e}") from None
    if not spec.nominal_contact_force > spec.threshold_force:
        raise ScenarioError(f"{source}: identified threshold {f0:.1f} N is not below the scenario's nominal "
                            f"contact force {spec.nominal_contact_force} N")
    return spec


def spec_dict(spec) -> dict:
    """A dataclass as a plain dict (for JSON)."""
    return asdict(spec)

"""The virtual rig: a shoegear on its test rig filmed by a camera.

:func:`make_campaign` writes a campaign folder (CONTRACT §1) with
``truth.json``: the physics of :mod:`shoerig.shoegear` drives the plate
through the same load protocols an engineer applies on the rig, and the
camera model of :mod:`shoerig.vision.camera` renders what the camera sees
(:mod:`shoerig.rig.render`).

Load protocols
--------------
static, ``loading`` to P
    The plate rests on the stop under ``F0 - 15 N``; the load rises at
    ``fast_rate`` to ``P - approach`` and then at ``slow_rate`` to ``P``, is
    held for ``hold`` seconds, and the camera films ``static_frames``.
static, ``unloading`` to P
    The plate rests at its loading position under ``max(loads) + 5 N``; the
    load falls the same way to ``P``.
dynamic
    The plate rests at its loading position under ``load_before``; the camera
    starts; at ``t_change`` the load jumps to ``load_after``.

Plate-plane frame
-----------------
Positions in ``truth.json`` are in the plate plane [mm], origin at the centre
of the plane image's inner-corner grid, axes along the board: ``x`` the
board axis toward the image's right, ``y`` the board axis toward the image's
up (CONTRACT §1's vertical).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from .. import __version__
from .. import paper as P
from ..errors import ParameterError, ShoerigInputError
from ..io import VideoSink, atomic_dir, to_jsonable, write_image, write_json, write_timestamps, write_toml
from ..shoegear import (EFFECTS, PARAMETERS, Lever, LoadProtocol, Shoegear, decay_time, natural_frequency,
                        rest_deflection, simulate)
from ..vision.camera import CameraModel, plane_pixel_grid, pose_look_at, project_plane_points
from .render import (Imaging, PlateRenderer, SceneGeometry, board_reflectance, downsample, render_board_image,
                     sensor)

__all__ = ["StaticTest", "DynamicTest", "RigConfig", "PRESETS", "preset", "draw_config",
           "make_campaign", "random_protocol", "static_protocol", "simulate_static", "simulate_dynamic", "ALL_EFFECT_SETS"]


@dataclass(frozen=True)
class StaticTest:
    """A static record: a load [N] approached from one direction."""

    load: float
    direction: str


@dataclass(frozen=True)
class DynamicTest:
    """A free-vibration record.

    Attributes
    ----------
    name : str
    load_before, load_after : float
        Load before and after the sudden change [N].
    t_change : float
        Time of the change after the first frame [s].
    duration : float
        Length of the record [s].
    drop_probability : float
        Chance that the camera drops a frame (then a timestamps file is
        written) [-].
    occlusions : tuple
        ``(t_start, t_end, x0, y0, x1, y1)``: a dark object in front of the
        plate plane between two times [s], as a rectangle in the plane [m].
    """

    name: str
    load_before: float
    load_after: float
    t_change: float = 0.5
    duration: float = 5.0
    drop_probability: float = 0.0
    occlusions: tuple = ()


#: The paper's rig camera: 800x600 px, f = 1800 px (0.22 mm/px at the plate)
DEFAULT_CAMERA = CameraModel(
    camera_matrix=np.array([[1800.0, 0.0, 403.7], [0.0, 1801.2, 297.9], [0.0, 0.0, 1.0]]),
    dist_coeffs=np.array([-0.12, 0.15, 3e-4, -2e-4, 0.0]),
    image_size=(800, 600),
)


@dataclass(frozen=True)
class RigConfig:
    """Everything the virtual rig needs to write a campaign.

    Attributes
    ----------
    name : str
        Campaign name.
    lever : Lever
    shoe : Shoegear
        The true plate-equivalent parameters.
    effects : tuple of str
        Effects present (CONTRACT §3 vocabulary).
    weighed_mass : float or None
        ``[rig] moving_mass_kg`` as weighed [kg].
    static_tests, dynamic_tests : tuple
    camera : CameraModel
    camera_position : tuple
        Camera centre in the plate-plane frame [m].
    camera_target : tuple
        Point it looks at [m].
    camera_roll : float
        Rotation about the optical axis [rad].
    geometry : SceneGeometry
    imaging : Imaging
    fps : float
        Nominal frame rate [1/s].
    static_frames : int
        Frames filmed per static record.
    video_format : str
        ``"avi"`` (MJPG) or ``"png"`` (folder of frames).
    jpeg_quality : int
        MJPG quality [0–100].
    n_calibration : int
        Chessboard images at varied poses.
    inner_corners : tuple of int
    square : float
        Board square [m].
    fast_rate, slow_rate : float
        Load rates of the static protocol [N/s].
    approach : float
        Load span covered at the slow rate [N].
    hold : float
        Time held at the target before filming [s].
    seed : int
        Seed of every random choice in rendering (noise, poses, texture).
    look : Look or None
        The scene's look (:mod:`shoerig.rig.looks`); None: the paper's.
    paper_rig : bool
        The campaign is the paper's rig: ``campaign.toml`` says so
        (``[campaign] paper_rig = true``), and the identification compares
        with the paper's published model.
    """

    name: str
    lever: Lever
    shoe: Shoegear
    effects: tuple
    weighed_mass: float | None = 8.914
    static_tests: tuple = ()
    dynamic_tests: tuple = ()
    camera: CameraModel = DEFAULT_CAMERA
    camera_position: tuple = (0.012, 0.020, 0.40)
    camera_target: tuple = (0.0, -0.004, 0.0)
    camera_roll: float = 0.012
    geometry: SceneGeometry = SceneGeometry()
    imaging: Imaging = Imaging()
    fps: float = 100.0
    static_frames: int = 20
    video_format: str = "avi"
    jpeg_quality: int = 85
    n_calibration: int = 14
    inner_corners: tuple = (9, 6)
    square: float = 0.012
    fast_rate: float = 5.0
    slow_rate: float = 0.05
    approach: float = 1.0
    hold: float = 1.0
    seed: int = 0
    look: object = None
    paper_rig: bool = False

    def with_(self, **changes) -> "RigConfig":
        """A copy with some fields changed."""
        return replace(self, **changes)


# ------------------------------------------------------------------ presets
def _paper_shoe() -> Shoegear:
    lever = Lever()
    k = lever.plate_stiffness(P.SPRING_STIFFNESS_N_PER_M)   # 260.6 N/m (paper §5, Table 2)
    f = 1.0 / np.mean(P.PERIODS_S)                         # measured periods -> 2.12 Hz
    m = k / (2 * math.pi * f) ** 2                  # 1.47 kg: what k and f imply
    # dry friction in the pivot sets the decay (paper: "nonlinear friction ...
    # is neglected"); with a trace of air damping it settles below 1 mm in
    # about 2.7 s, as measured
    return Shoegear(equivalent_mass=m, stiffness=k, threshold_force=120.0,
                    coulomb_friction=0.38, viscous_damping=0.12)


def _paper_config(seed: int = 0) -> RigConfig:
    loads = (110.0, 120.0, 125.0, 130.0, 135.0, 140.0)
    return RigConfig(
        name="shoegear-paper",
        lever=Lever(),
        shoe=_paper_shoe(),
        effects=("viscous_damping", "coulomb_friction"),
        weighed_mass=P.WEIGHED_MASS_KG,
        static_tests=tuple(StaticTest(p, d) for p in loads for d in ("loading", "unloading")),
        dynamic_tests=(DynamicTest("release_140_130", 140.0, 130.0, t_change=0.5, duration=5.0),),
        seed=seed,
        paper_rig=True,
    )


def _example_config(seed: int = 0) -> RigConfig:
    """The paper's rig, filmed briefly: the example campaign kept in the repository (< 20 MB)."""
    cfg = _paper_config(seed)
    return cfg.with_(
        name="shoegear-example",
        static_frames=5,
        dynamic_tests=(DynamicTest("release_140_130", 140.0, 130.0, t_change=0.3, duration=3.6),),
        jpeg_quality=75,
        n_calibration=10,
    )


#: Named rig presets; each entry builds a RigConfig from a seed.
#: ``paper``: the measured data of the paper's §5 (spring 11300 N/m via the
#: lever, moves at 120 N, 38.4 mm at 130 N, 2.12 Hz, settles in about 2.7 s);
#: ``example``: the same rig with short records.
PRESETS = {
    "paper": _paper_config,
    "example": _example_config,
}


def preset(name: str, seed: int = 0) -> RigConfig:
    """A named preset (see :data:`PRESETS`) or ``random`` (a hidden random effect set)."""
    if name == "random":
        return draw_config(seed)
    if name not in PRESETS:
        raise ShoerigInputError(f"unknown preset {name!r} (known: {', '.join(sorted(PRESETS))}, random)")
    return PRESETS[name](seed)


def _all_sets():
    """Every physically meaningful effect set: friction none / sliding / with stiction, times with or
    without viscous damping, quadratic damping, a cubic spring and a stop with restitution; at least
    viscous damping or sliding friction (quadratic drag alone never brings the plate to rest: a shoe that does not settle is not a shoe): 40 sets."""
    out = []
    for fr in ((), ("coulomb_friction",), ("coulomb_friction", "stiction")):
        for mask in range(16):
            eff = set(fr) | {e for b, e in enumerate(("viscous_damping", "quadratic_damping", "cubic_stiffness",
                                                      "end_stop")) if mask >> b & 1}
            # quadratic drag alone never brings the plate to rest (the amplitude falls as 1/t)
            if eff & {"viscous_damping", "coulomb_friction"}:
                out.append(tuple(e for e in EFFECTS if e in eff))
    return tuple(out)


#: Effect sets of hidden random draws: all of them, drawn uniformly. Enumerated here on purpose apart
#: from ``identify.selection.effect_sets`` (the generator and the analysis share no list; a test checks
#: that the two enumerations agree, so neither can drift into mirroring the other).
ALL_EFFECT_SETS = _all_sets()


def draw_config(seed: int, effects=None, *, base: RigConfig | None = None, magnitudes=None,
                protocol: str = "fixed") -> RigConfig:
    """A rig with random parameters and a random or given effect set.

    Parameters
    ----------
    seed : int
        Seeds every draw.
    effects : sequence of str, optional
        Effects to include (CONTRACT §3 vocabulary). ``stiction`` brings
        ``coulomb_friction`` with it (break-away above sliding friction).
        Default: one of :data:`ALL_EFFECT_SETS`, drawn uniformly from the seed.
    base : RigConfig, optional
        Camera and protocol settings to start from (default: the paper's).
    magnitudes : dict, optional
        :class:`Shoegear` field -> value [SI] replacing the drawn one (e.g.
        ``{"coulomb_friction": 0.05}`` for a draw near a detection threshold).
    protocol : {"fixed", "random"}
        ``"fixed"``: :func:`_protocol`'s three records and six static loads;
        ``"random"``: :func:`random_protocol`'s, drawn from the seed (the same
        shoe either way).

    Returns
    -------
    RigConfig
        The protocol does not depend on the effects (:func:`_protocol`): the same
        three records are filmed whatever the rig hides.
    """
    rng = np.random.default_rng(seed)
    if effects is None:
        effects = ALL_EFFECT_SETS[int(rng.integers(len(ALL_EFFECT_SETS)))]
    effects = set(effects)
    unknown = effects - set(EFFECTS)
    if unknown:
        raise ShoerigInputError(f"unknown effect(s) {', '.join(sorted(unknown))} (known: {', '.join(EFFECTS)})")
    if "stiction" in effects:
        effects.add("coulomb_friction")
    effects = tuple(e for e in EFFECTS if e in effects)

    base = base or _paper_config(seed)
    k = float(rng.uniform(200.0, 320.0))
    f0 = float(rng.uniform(100.0, 140.0))
    fn = float(rng.uniform(1.6, 2.6))
    m = k / (2 * math.pi * fn) ** 2
    p = dict(equivalent_mass=m, stiffness=k, threshold_force=f0)
    ccrit = 2 * math.sqrt(k * m)
    # every value is drawn whatever the set, so that the draws do not depend on it
    drawn = {"viscous_damping": float(rng.uniform(0.02, 0.07)) * ccrit,
             "coulomb_friction": float(rng.uniform(0.25, 0.8)),
             "stiction_ratio": float(rng.uniform(1.6, 2.5)),
             "quadratic_damping": float(rng.uniform(3.0, 9.0)),
             # 8–20 % of the linear force at 80 mm hardening, or 5–10 % softening (a
             # softer spring would peak below the unloading protocol's start load)
             "cubic_frac": float(rng.uniform(0.08, 0.2)) if rng.random() < 0.5 else -float(rng.uniform(0.05, 0.1)),
             "restitution": float(rng.uniform(0.3, 0.7))}
    if "viscous_damping" in effects:
        p["viscous_damping"] = drawn["viscous_damping"]
    if "coulomb_friction" in effects:
        p["coulomb_friction"] = drawn["coulomb_friction"]
    if "stiction" in effects:
        p["stiction_force"] = p["coulomb_friction"] * drawn["stiction_ratio"]
    if "quadratic_damping" in effects:
        p["quadratic_damping"] = drawn["quadratic_damping"]
    if "cubic_stiffness" in effects:
        p["cubic_stiffness"] = drawn["cubic_frac"] * k / 0.08**2
        if p["cubic_stiffness"] < 0:
            # a softening spring's force peaks at (2/3) k d* (d* = √(k / 3|k3|)) above the
            # threshold: it must reach the unloading records' start (the top load plus the
            # approach, against the break-away force) with a newton to spare, |k3| ≤ 4 k³ / 27 F²
            # (a soft k with a strong softening drawn together had no equilibrium there:
            # seeds 6276 and 5252)
            need = 0.075 * k + max(5.0, base.approach) + p.get("stiction_force", p.get("coulomb_friction", 0.0)) + 1.0
            p["cubic_stiffness"] = max(p["cubic_stiffness"], -4.0 * k**3 / (27.0 * need**2))
    if "end_stop" in effects:
        p["restitution"] = drawn["restitution"]
    p.update(magnitudes or {})
    shoe = Shoegear(**p)
    loads = tuple(float(np.round(f0 + (r if r < 0 else r * 0.075 * k), 1))
                  for r in (-10.0, -1.0, 0.25, 0.5, 0.75, 1.0))
    if protocol == "fixed":
        static = tuple(StaticTest(ld, d) for ld in loads for d in ("loading", "unloading"))
        dynamic = _protocol(f0, loads[-1])
    elif protocol == "random":
        static, dynamic = random_protocol(seed, f0, loads[-1])
    else:
        raise ShoerigInputError(f"unknown protocol {protocol!r} (fixed or random)")
    return base.with_(
        name=f"shoegear-random-{seed}",
        shoe=shoe,
        effects=effects,
        weighed_mass=round(float(rng.uniform(6.0, 10.0)), 3),
        static_tests=static,
        dynamic_tests=dynamic,
        seed=seed,
        paper_rig=False,  # a random rig is not the paper's, whatever its lever
    )


def _protocol(f0, top, duration=5.0):
    """The dynamic records of a random rig, the same whatever it hides [N, s].

    A large release (from the top load to 30 % of the range above the threshold:
    the upswing may or may not reach the cable stop), a small one (70 % to 55 %)
    and a sudden load increase (25 % to 75 %, clear of the stop). Together they
    fix k from their decay centres where the static records stick-slip, and each
    effect is seen at several amplitudes.
    """
    r = top - f0

    def at(x):
        return float(np.round(f0 + x * r, 1))

    return (DynamicTest(f"release_{top:g}_{at(0.3):g}", top, at(0.3), t_change=0.5, duration=duration),
            DynamicTest(f"release_{at(0.7):g}_{at(0.55):g}", at(0.7), at(0.55), t_change=0.5, duration=duration),
            DynamicTest(f"step_{at(0.25):g}_{at(0.75):g}", at(0.25), at(0.75), t_change=0.5, duration=duration))


def random_protocol(seed: int, f0: float, top: float):
    """A campaign's records drawn from the space of protocols an engineer might run [N, s].

    Independent of the shoe's effects (its own random stream of ``seed``): 4-7 static loads
    between 10 N under the threshold ``f0`` and the ``top`` load (one at least 3 N under it, on the
    stop, and three 2 N or more above it), each approached from both sides; 2-5 free-vibration records, each a release
    (load_after down to 25 N under the threshold: the plate may be thrown onto its stop) or an
    upward step (from as low as 10 N under it: off the stop), of 3-25 N (a step at least 3 N even where
    it is cut at the top load), changed 0.2-1.0 s after
    the first frame, 3-6 s long. Returns ``(static_tests, dynamic_tests)``.
    """
    rng = np.random.default_rng([seed, 7177])

    def load(lo, hi):
        return float(np.round(rng.uniform(lo, hi), 1))

    n_static = int(rng.integers(4, 8))
    # one on the stop, under the threshold (the deflection's origin: CONTRACT §1), three off it
    loads = {load(f0 - 10.0, f0 - 3.0)}
    while len(loads) < 4:      # (distinct: two draws may round alike)
        loads.add(load(f0 + 2.0, top))
    while len(loads) < n_static:
        loads.add(load(f0 - 10.0, top))
    static = tuple(StaticTest(ld, d) for ld in sorted(loads) for d in ("loading", "unloading"))
    dynamic, names = [], set()
    for _ in range(int(rng.integers(2, 6))):
        step = float(rng.uniform(3.0, 25.0))
        if rng.random() < 0.7:
            before = load(max(f0 - 25.0 + step, f0 + 1.0), top)
            after = float(np.round(max(before - step, f0 - 25.0), 1))
            kind = "release"
        else:
            before = load(f0 - 10.0, top - 3.0)
            after = float(np.round(min(before + step, top), 1))   # (at least 3 N: before <= top - 3)
            kind = "step"
        name = f"{kind}_{before:g}_{after:g}"
        while name in names:
            name += "b"
        names.add(name)
        dynamic.append(DynamicTest(name, before, after, t_change=float(np.round(rng.uniform(0.2, 1.0), 2)),
                                   duration=float(np.round(rng.uniform(3.0, 6.0), 1))))
    return static, tuple(dynamic)


# ---------------------------------------------------------------- protocols
def static_protocol(cfg: RigConfig, test: StaticTest):
    """Load protocol, initial deflection [m] and filming start time [s] of a static test."""
    shoe = cfg.shoe
    P = test.load
    if test.direction == "loading":
        p0 = min(shoe.threshold_force - 15.0, P - cfg.approach)
        d0 = shoe.stop_deflection
        sgn = 1.0
    elif test.direction == "unloading":
        p0 = max(t.load for t in cfg.static_tests) + 5.0 if cfg.static_tests else P + 5.0
        p0 = max(p0, P + cfg.approach)
        d0 = rest_deflection(p0, shoe, +1.0)
        sgn = -1.0
    else:
        raise ParameterError(f"unknown direction {test.direction!r}")
    p1 = P - sgn * cfg.approach
    t1 = abs(p1 - p0) / cfg.fast_rate
    t2 = t1 + cfg.approach / cfg.slow_rate
    protocol = LoadProtocol((0.0, t1, t2), (p0, p1, P))
    return protocol, d0, t2 + cfg.hold


#: the operator waits until the plate moves less than this over half a second [m]
STILL = 0.5e-6
#: ... but not longer than this after the load has arrived [s]
MAX_WAIT = 20.0


def _wait_until_still(shoe, protocol, d0, t_ready):
    """Simulate a protocol and the operator's wait until the plate is still.

    Returns the trajectory (to at least ``t_ready``) and the time from which
    the plate has been still: the motion left over from the load ramp dies
    slowly when damping vanishes at low speed (quadratic damping), and an
    engineer films only once the plate has stopped moving.
    """
    t_end = t_ready
    while True:
        traj = simulate(shoe, protocol, t_end + 0.5, d0=d0)
        if traj.at_rest:
            return traj, t_end
        d, _ = traj(np.linspace(t_end, t_end + 0.5, 101))
        if np.ptp(d) < STILL or t_end - t_ready >= MAX_WAIT:
            return traj, t_end + 0.5
        t_end += 5.0


def simulate_static(cfg: RigConfig, test: StaticTest, t_frames):
    """Simulate a static test; ``t_frames`` are times after filming starts [s].

    Filming starts after the hold, once the plate is still (see
    :func:`_wait_until_still`). Returns the trajectory, the filming start [s] and the deflections [m] at
    ``t_frames``.
    """
    protocol, d0, t_film = static_protocol(cfg, test)
    t_frames = np.asarray(t_frames, float)
    _, t_film = _wait_until_still(cfg.shoe, protocol, d0, t_film)
    traj = simulate(cfg.shoe, protocol, t_film + t_frames.max() + 0.05, d0=d0)
    d, _ = traj(t_film + t_frames)
    return traj, t_film, d


def simulate_dynamic(cfg: RigConfig, test: DynamicTest, extra: float = 0.0):
    """Simulate a free-vibration test from rest at the loading position.

    ``extra`` [s] simulates on past the end of the record (to find where the
    plate finally rests). Returns the trajectory (time 0 = the first frame's
    nominal time) and the initial deflection [m].
    """
    prep, d0, t_film = static_protocol(cfg, StaticTest(test.load_before, "loading"))
    pre, t_still = _wait_until_still(cfg.shoe, prep, d0, t_film)
    d_start, v_start = (float(x[0]) for x in pre(np.array([t_still])))
    protocol = LoadProtocol.step(test.t_change, test.load_before, test.load_after)
    traj = simulate(cfg.shoe, protocol, test.duration + 0.05 + extra, d0=d_start, v0=v_start)
    return traj, d_start


# ------------------------------------------------------------------ writing
def _plate_pose(cfg: RigConfig):
    return pose_look_at(cfg.camera_position, cfg.camera_target, roll=cfg.camera_roll)


def _grid_origin(cfg: RigConfig):
    nx, ny = cfg.inner_corners
    return np.array([-(nx - 1) / 2 * cfg.square, -(ny - 1) / 2 * cfg.square])


def _calibration_poses(cfg: RigConfig, rng, n):
    """Random board-to-camera poses that keep the whole board (with margin) in view."""
    nx, ny = cfg.inner_corners
    sq = cfg.square
    outline = np.array([[-2 * sq, -2 * sq], [(nx + 1) * sq, -2 * sq], [(nx + 1) * sq, (ny + 1) * sq],
                        [-2 * sq, (ny + 1) * sq]])
    centre = np.array([(nx - 1) / 2 * sq, (ny - 1) / 2 * sq, 0.0])
    W, H = cfg.camera.image_size
    poses = []
    tries = 0
    while len(poses) < n:
        tries += 1
        if tries > 20000:
            raise RuntimeError("could not place the calibration board in view")
        dist = rng.uniform(0.36, 0.52)
        tilt = math.radians(rng.uniform(10.0, 38.0)) if len(poses) > 1 else math.radians(rng.uniform(0, 8))
        az = rng.uniform(0, 2 * math.pi)
        direction = np.array([math.sin(tilt) * math.cos(az), math.sin(tilt) * math.sin(az), math.cos(tilt)])
        cam_pos = centre + dist * direction
        target = centre + np.array([rng.uniform(-0.01, 0.01), rng.uniform(-0.01, 0.01), 0.0])
        roll = math.radians(rng.uniform(-20, 20))
        rvec, tvec = pose_look_at(cam_pos, target, up=(0.0, 1.0, 0.0), roll=roll)
        px = project_plane_points(outline, cfg.camera, rvec, tvec)
        if px[:, 0].min() > 8 and px[:, 1].min() > 8 and px[:, 0].max() < W - 8 and px[:, 1].max() < H - 8:
            poses.append((rvec, tvec))
    return poses


def _n_sub(traj, t_mid, exposure, mm_per_px, supersample):
    """Sub-exposure instants dense enough that the blur path has no gaps."""
    ts = t_mid + exposure * np.array([-0.5, -0.25, 0.0, 0.25, 0.5])
    d, _ = traj(ts)
    travel_px = (d.max() - d.min()) * 1e3 / mm_per_px
    n = int(np.clip(np.ceil(travel_px * supersample / 0.4), 0, 64)) + 1
    if n == 1:
        return np.array([t_mid])
    return t_mid + exposure * (np.arange(n) + 0.5) / n - 0.5 * exposure


def make_campaign(cfg: RigConfig, out_dir, *, overwrite: bool = False, progress: bool = True):
    """Write a virtual campaign folder (CONTRACT §1) and its ``truth.json``.

    Parameters
    ----------
    cfg : RigConfig
    out_dir : str or Path
        Folder to create (written atomically: it appears whole or not at all).
    overwrite : bool
        Write into an existing, non-empty folder, replacing the campaign's
        own entries (``campaign.toml``, ``truth.json``, ``videos/``,
        ``calibration/``) and leaving anything else there alone.
    progress : bool
        Show a progress bar on stderr.

    Returns
    -------
    dict
        The truth written to ``truth.json``.
    """
    from tqdm.auto import tqdm

    if cfg.video_format not in ("avi", "png"):
        raise ParameterError("video_format must be 'avi' or 'png'")
    out_dir = Path(out_dir)
    look = cfg.look if cfg.look is not None and not cfg.look.is_paper else None
    if look is not None:  # the look's sensor and recording (shoerig.rig.looks)
        from .looks import FrameWriter, imaging_for

        cfg = cfg.with_(imaging=imaging_for(look, cfg.imaging),
                        jpeg_quality=look.jpeg_quality if look.jpeg_quality is not None else cfg.jpeg_quality)
    rng = np.random.default_rng([cfg.seed, 7])
    rvec, tvec = _plate_pose(cfg)
    renderer = PlateRenderer(cfg.camera, rvec, tvec, cfg.geometry, cfg.lever, cfg.imaging,
                             seed=int(rng.integers(2**31)), look=look)
    origin = _grid_origin(cfg)
    mmpp = renderer.mm_per_px
    n_frames = cfg.static_frames * len(cfg.static_tests) + sum(
        int(round(t.duration * cfg.fps)) for t in cfg.dynamic_tests)
    bar = tqdm(total=n_frames + cfg.n_calibration + 1, desc=f"virtual rig {cfg.name}", unit="img",
               disable=None if progress else True, leave=False)  # None: only on a terminal
    ext = ".avi" if cfg.video_format == "avi" else ""
    codec = look.codec if look is not None else None

    def sink_for(path):
        if codec is None:
            return VideoSink(path, cfg.fps, cfg.camera.image_size, cfg.jpeg_quality)
        return FrameWriter(path, cfg.fps, cfg.camera.image_size, codec, cfg.jpeg_quality)

    if codec is not None:
        ext = FrameWriter.suffix(codec)

    def to_plane_mm(d):
        # the scene origin is the centre of the plane board's corner grid
        cx, cy, _ = renderer.plate_pose(np.asarray(d, float))
        return cx * 1e3, cy * 1e3

    with atomic_dir(out_dir, overwrite=overwrite) as tmp:
        # ---- calibration images and the plane image
        cal_rel = []
        for i, (rv, tv) in enumerate(_calibration_poses(cfg, rng, cfg.n_calibration)):
            img = render_board_image(cfg.camera, rv, tv, cfg.inner_corners, cfg.square, cfg.imaging, rng)
            rel = f"calibration/cal_{i:02d}.png"
            write_image(tmp / rel, img)
            cal_rel.append(rel)
            bar.update()
        # board lying in the plate plane, grid centred on the plane origin
        R, _ = cv2.Rodrigues(rvec)
        tvec_board = R @ np.array([origin[0], origin[1], 0.0]) + tvec
        S = renderer.S
        Xb, Yb = plane_pixel_grid(cfg.camera, rvec, tvec_board, supersample=S)
        val = board_reflectance(Xb, Yb, cfg.inner_corners, cfg.square, renderer.fp, renderer.bg_samples)
        L = downsample(val, S) * renderer.vignette
        write_image(tmp / "calibration/plane.png", sensor(L.astype(np.float32), cfg.imaging, 0.0, rng))
        bar.update()

        truth_static = []
        static_rows = []
        for test in cfg.static_tests:
            t_rel = np.arange(cfg.static_frames) / cfg.fps
            traj, t_film, d = simulate_static(cfg, test, t_rel)
            rel = f"videos/static_{test.load:g}_{test.direction}{ext}"
            with sink_for(tmp / rel) as sink:
                for k, tk in enumerate(t_rel):
                    ts = _n_sub(traj, t_film + tk, cfg.imaging.exposure, mmpp, S)
                    dd, _ = traj(ts)
                    sink.write(renderer.frame(dd, t_film + tk, rng))
                    bar.update()
            x, y = to_plane_mm(d)
            truth_static.append({
                "load_N": test.load, "direction": test.direction, "video": rel,
                "deflection_mm": float(np.mean(d) * 1e3), "x_mm": float(np.mean(x)), "y_mm": float(np.mean(y)),
                "frames": {"time_s": t_rel, "deflection_mm": d * 1e3, "x_mm": x, "y_mm": y},
            })
            static_rows.append({"load_N": test.load, "direction": test.direction, "video": rel})

        truth_dyn = []
        dyn_rows = []
        for test in cfg.dynamic_tests:
            # one simulation, on past the record's end: the frames use its start,
            # the truth its final rest (a record may end before the plate settles)
            traj, d_start = simulate_dynamic(cfg, test, extra=60.0)
            n_nom = int(round(test.duration * cfg.fps))
            t_nom = np.arange(n_nom) / cfg.fps
            keep = np.ones(n_nom, bool)
            if test.drop_probability > 0:
                keep = rng.random(n_nom) >= test.drop_probability
                keep[0] = True
            t_kept = t_nom[keep]
            rel = f"videos/{test.name}{ext}"
            flick = float(rng.uniform(0, 2 * math.pi))
            occluded = np.zeros(len(t_kept), bool)
            hidden = np.zeros(len(t_kept))
            with sink_for(tmp / rel) as sink:
                for k, tk in enumerate(t_kept):
                    ts = _n_sub(traj, tk, cfg.imaging.exposure, mmpp, S)
                    dd, _ = traj(ts)
                    occ = tuple(o[2:] for o in test.occlusions if o[0] <= tk < o[1])
                    occluded[k] = bool(occ)
                    if occ:
                        hidden[k] = _hidden_fraction(renderer, float(traj(np.array([tk]))[0][0]), occ)
                    sink.write(renderer.frame(dd, tk, rng, occluders=occ, flicker_phase=flick))
                    bar.update()
            bar.update(int((~keep).sum()))  # dropped frames count as done
            row = {"name": test.name, "video": rel, "load_before_N": test.load_before,
                   "load_after_N": test.load_after}
            if not keep.all() or ext == "":  # a frame folder has no frame rate
                ts_rel = f"videos/{test.name}_timestamps.csv"
                write_timestamps(tmp / ts_rel, np.arange(len(t_kept)), t_kept)
                row["timestamps"] = ts_rel
            dyn_rows.append(row)
            # dense truth for derived quantities, on until the plate has settled
            tt = np.arange(0.0, test.duration + 60.0, 2e-4)
            dd, _ = traj(tt)
            d_final = traj.final_state[0]
            d_frames, _ = traj(t_kept)
            x, y = to_plane_mm(d_frames)
            xm, ym = [], []
            for tk in t_kept:
                ts = tk + cfg.imaging.exposure * ((np.arange(64) + 0.5) / 64 - 0.5)
                xe, ye = to_plane_mm(traj(ts)[0])
                xm.append(xe.mean())
                ym.append(ye.mean())
            truth_dyn.append({
                "name": test.name, "video": rel, "load_before_N": test.load_before,
                "load_after_N": test.load_after, "load_change_time_s": test.t_change,
                "initial_deflection_mm": d_start * 1e3,
                "rest_deflection_mm": d_final * 1e3,
                "settled": traj.at_rest,
                "settled_within_record": bool(decay_time(tt, dd, test.t_change, d_final)
                                              < test.duration - test.t_change),
                "decay_time_s": decay_time(tt, dd, test.t_change, d_final),
                "natural_frequency_Hz": natural_frequency(cfg.shoe, d_final),
                "impacts": sum(1 for e in traj.events if e[1] == "impact" and test.t_change <= e[0] < test.duration),
                "dropped_frames": int((~keep).sum()),
                "frames": {"frame": np.arange(len(t_kept)), "time_s": t_kept, "deflection_mm": d_frames * 1e3,
                           "x_mm": x, "y_mm": y, "x_mm_exposure_mean": np.array(xm),
                           "y_mm_exposure_mean": np.array(ym), "occluded": occluded,
                           "marker_hidden_fraction": hidden},
            })
        bar.close()

        toml = {
            "campaign": {"name": cfg.name, **({"paper_rig": True} if cfg.paper_rig else {}),
                         # provenance: the report says the campaign is synthetic, and where its truth is
                         "generator": {"tool": f"shoerig {__version__} virtual-rig", "config": cfg.name,
                                       "seed": cfg.seed, "truth": "truth.json"}},
            "rig": {"pivot_to_plate_mm": cfg.lever.pivot_to_plate * 1e3,
                    "pivot_to_spring_mm": cfg.lever.pivot_to_spring * 1e3},
            "camera": {"calibration_images": cal_rel, "plane_image": "calibration/plane.png",
                       "board": {"inner_corners": list(cfg.inner_corners), "square_mm": cfg.square * 1e3}},
            "static": static_rows,
            "dynamic": dyn_rows,
        }
        if cfg.weighed_mass is not None:
            toml["rig"]["moving_mass_kg"] = cfg.weighed_mass
        write_toml(tmp / "campaign.toml", toml,
                   comments={"campaign": f"written by shoerig {__version__} virtual-rig (seed {cfg.seed}); "
                                         "the truth is in truth.json"})
        truth = to_jsonable(_truth(cfg, renderer, rvec, tvec, origin, truth_static, truth_dyn))
        truth["look"] = look.to_json() if look is not None else {"name": "paper"}
        write_json(tmp / "truth.json", truth)
    return truth


def _truth(cfg, renderer, rvec, tvec, origin, truth_static, truth_dyn):
    s = cfg.shoe
    # every effect's parameter under its CONTRACT key (the registry); the break-away
    # force is given even without stiction (then it equals the sliding friction)
    params = {p.key: (s.breakaway_force if p.name == "stiction_force" else getattr(s, p.name)) * p.scale
              for p in PARAMETERS if p.effect}
    # half the loading/unloading gap of the simulated static records, as a force
    by_load = {}
    for r in truth_static:
        by_load.setdefault(r["load_N"], {})[r["direction"]] = r["deflection_mm"]
    gaps = [v["unloading"] - v["loading"] for v in by_load.values()
            if "loading" in v and "unloading" in v and v["loading"] > 0.5]
    return {
        "generator": {"shoerig": __version__, "seed": cfg.seed, "name": cfg.name},
        "effects": list(cfg.effects),
        "shoegear": {
            "equivalent_mass_kg": s.equivalent_mass,
            "plate_stiffness_N_per_m": s.stiffness,
            "spring_stiffness_N_per_m": cfg.lever.spring_stiffness(s.stiffness),
            "threshold_force_N": s.threshold_force,
            "friction_force_N": s.coulomb_friction,
            "static_half_gap_N": float(np.mean(gaps) * 1e-3 * s.stiffness / 2) if gaps else None,
            "weighed_mass_kg": cfg.weighed_mass,
        },
        "parameters": params,
        "lever": {"pivot_to_plate_mm": cfg.lever.pivot_to_plate * 1e3,
                  "pivot_to_spring_mm": cfg.lever.pivot_to_spring * 1e3,
                  "stop_angle_deg": math.degrees(cfg.lever.stop_angle)},
        "camera": {
            "camera_matrix": cfg.camera.camera_matrix, "dist_coeffs": cfg.camera.dist_coeffs,
            "image_size": list(cfg.camera.image_size), "plate_plane_rvec": rvec, "plate_plane_tvec_m": tvec,
            "mm_per_px": renderer.mm_per_px, "fps": cfg.fps, "exposure_s": cfg.imaging.exposure,
            "imaging": asdict(cfg.imaging),
            "plane_frame": "origin at the centre of the plane image's inner-corner grid; x along the "
                           "board toward image right, y along the board toward image up [mm]",
            "plane_grid_origin_mm": origin * 1e3,
        },
        "stop": dict(zip(("x_mm", "y_mm"), map(float, _stop_mm(renderer)))),
        "static": truth_static,
        "dynamic": truth_dyn,
    }


def _hidden_fraction(renderer, d, occluders, n=60):
    """Fraction of the marker's paint behind occluders at deflection d [m]."""
    g = renderer.geom
    hl, hw = g.marker_half_length, g.marker_half_width
    u = (np.arange(n) + 0.5) / n * 2 * hl - hl
    U, V = np.meshgrid(u, u)
    inside = ((np.abs(U) <= hl) & (np.abs(V) <= hw)) | ((np.abs(U) <= hw) & (np.abs(V) <= hl))
    cx, cy, phi = renderer.plate_pose(np.array([d]))
    c, s = math.cos(phi[0]), math.sin(phi[0])
    X = cx[0] + c * U[inside] - s * V[inside]
    Y = cy[0] + s * U[inside] + c * V[inside]
    hid = np.zeros(X.shape, bool)
    for x0, y0, x1, y1 in occluders:
        hid |= (X >= min(x0, x1)) & (X <= max(x0, x1)) & (Y >= min(y0, y1)) & (Y <= max(y0, y1))
    return float(hid.mean())


def _stop_mm(renderer):
    """Marker position at the cable stop in the plate-plane frame [mm]."""
    cx, cy, _ = renderer.plate_pose(np.array([0.0]))
    return cx[0] * 1e3, cy[0] * 1e3

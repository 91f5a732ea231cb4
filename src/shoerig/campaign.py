"""A rig campaign (CONTRACT §1): loading and validation.

A campaign is a folder with ``campaign.toml``; every path in it is relative
to the folder. :func:`load_campaign` refuses anything malformed with one
:class:`~shoerig.errors.CampaignError` whose message names the file and the
key (``campaign.toml: [[static]][3].load_N: expected a number, got 'abc'``).
"""

from __future__ import annotations

import glob
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

from .errors import CampaignError
from .io import read_toml

__all__ = ["Board", "CameraSpec", "MarkerSpec", "RigSpec", "StaticRecord", "DynamicRecord", "Campaign",
           "load_campaign", "DIRECTIONS"]

DIRECTIONS = ("loading", "unloading")


@dataclass(frozen=True)
class Board:
    """Calibration chessboard.

    Attributes
    ----------
    inner_corners : tuple of int
        Inner corners per row and per column.
    square : float
        Square size [m].
    """

    inner_corners: tuple
    square: float


@dataclass(frozen=True)
class CameraSpec:
    """``[camera]``: calibration images, plane image, board, optional ROI.

    Attributes
    ----------
    calibration_images : tuple of Path
        Chessboard images at varied poses (absolute paths).
    plane_image : Path
        The board lying flat in the plate's plane.
    board : Board
    marker_roi_px : tuple of int or None
        ``(x, y, w, h)`` search window for the marker [px].
    marker : MarkerSpec
        What the user knows of the marker (``[camera] marker``).
    """

    calibration_images: tuple
    plane_image: Path
    board: Board
    marker_roi_px: tuple | None = None
    marker: "MarkerSpec" = None


@dataclass(frozen=True)
class MarkerSpec:
    """``[camera] marker = { polarity, arm_mm, stroke_mm }``: optional knowledge of the marker.

    Attributes
    ----------
    polarity : str
        ``"auto"`` (decided from each record's image), ``"dark"`` (paint
        darker than the plate) or ``"bright"``.
    arm : float or None
        Arm half length, centre to tip [m].
    stroke : float or None
        Bar width [m].
    """

    polarity: str = "auto"
    arm: float | None = None
    stroke: float | None = None


@dataclass(frozen=True)
class RigSpec:
    """``[rig]``: lever lengths [m] and the weighed moving mass [kg] (or None)."""

    pivot_to_plate: float
    pivot_to_spring: float
    moving_mass: float | None = None


@dataclass(frozen=True)
class StaticRecord:
    """One ``[[static]]`` record: a load [N] approached from one direction.

    ``video`` or ``track`` (a CSV of ``frame, time_s, y_mm`` [, ``x_mm``] from a
    laser sensor, an LVDT or another tracker) gives its positions; the other is None.
    ``timestamps`` (``frame, time_s``), optional with a video, gives its frames' times
    as a dynamic record's does (a folder of frames has no frame rate).
    """

    load: float
    direction: str
    video: Path | None
    marker_roi_px: tuple | None = None
    index: int = 0
    track: Path | None = None
    timestamps: Path | None = None


@dataclass(frozen=True)
class DynamicRecord:
    """One ``[[dynamic]]`` record: a sudden load change [N] and free vibration (``video`` or ``track``)."""

    name: str
    video: Path | None
    load_before: float
    load_after: float
    timestamps: Path | None = None
    marker_roi_px: tuple | None = None
    index: int = 0
    track: Path | None = None


@dataclass(frozen=True)
class Campaign:
    """A validated campaign.

    ``paper_rig`` is ``[campaign] paper_rig``: the campaign says it is the
    paper's rig, so the identification compares with the paper's published
    model (never because the lever's dimensions happen to match). ``camera`` is
    None when every record gives a ``track`` instead of a video.
    """

    name: str
    folder: Path
    rig: RigSpec
    camera: CameraSpec | None
    static: tuple = field(default_factory=tuple)
    dynamic: tuple = field(default_factory=tuple)
    #: ``[campaign] generator``: what made a synthetic campaign (tool, config, seed, truth file); None if measured
    generator: dict | None = None
    #: ``[campaign] paper_rig``: the campaign says it is the reference paper's rig (paper comparisons shown)
    paper_rig: bool = False


# ------------------------------------------------------------------ checks
class _Ctx:
    """Names the file and the key path in error messages."""

    def __init__(self, file: Path, folder: Path):
        self.file = file
        self.folder = folder

    def fail(self, key: str, msg: str):
        raise CampaignError(f"{self.file}: {key}: {msg}")

    def table(self, data, key, known, required):
        if not isinstance(data, dict):
            self.fail(key, f"expected a table, got {type(data).__name__}")
        unknown = sorted(set(data) - set(known))
        if unknown:
            self.fail(key, f"unknown key{'s' if len(unknown) > 1 else ''} {', '.join(map(repr, unknown))}"
                           f" (known: {', '.join(sorted(known))})")
        missing = [k for k in required if k not in data]
        if missing:
            self.fail(key, f"missing key{'s' if len(missing) > 1 else ''} {', '.join(map(repr, missing))}")

    def number(self, data, key, path, *, positive=False, nonneg=False):
        v = data[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            self.fail(path, f"expected a number, got {v!r}")
        if positive and v <= 0:
            self.fail(path, f"must be positive, got {v!r}")
        if nonneg and v < 0:
            self.fail(path, f"must not be negative, got {v!r}")
        return float(v)

    def string(self, data, key, path):
        v = data[key]
        if not isinstance(v, str) or not v.strip():
            self.fail(path, f"expected a non-empty string, got {v!r}")
        return v

    def file_path(self, rel, path, *, folder_ok=False):
        if not isinstance(rel, str) or not rel.strip():
            self.fail(path, f"expected a file path, got {rel!r}")
        p = (self.folder / rel).resolve()
        if not p.exists():
            self.fail(path, f"file not found: {rel} (looked in {self.folder})")
        if p.is_dir() and not folder_ok:
            self.fail(path, f"expected a file, found a folder: {rel}")
        return p

    def roi(self, data, key, path):
        v = data[key]
        if (not isinstance(v, list) or len(v) != 4
                or not all(isinstance(x, int) and not isinstance(x, bool) for x in v)
                or v[0] < 0 or v[1] < 0 or v[2] <= 0 or v[3] <= 0):
            self.fail(path, f"expected [x, y, w, h] in whole pixels with w, h > 0, got {v!r}")
        return tuple(v)


_TOP = {"campaign", "rig", "camera", "static", "dynamic"}
_CAMPAIGN = {"name", "generator", "paper_rig"}
_RIG = {"pivot_to_plate_mm", "pivot_to_spring_mm", "moving_mass_kg"}
_CAMERA = {"calibration_images", "plane_image", "board", "marker_roi_px", "marker"}
_MARKER = {"polarity", "arm_mm", "stroke_mm"}
_BOARD = {"inner_corners", "square_mm"}
_STATIC = {"load_N", "direction", "video", "track", "timestamps", "marker_roi_px"}
_DYNAMIC = {"name", "video", "track", "load_before_N", "load_after_N", "timestamps", "marker_roi_px"}


def load_campaign(path, *, calibrate_only: bool = False) -> Campaign:
    """Read and validate a campaign (CONTRACT §1).

    Parameters
    ----------
    path : str or Path
        The campaign folder or its ``campaign.toml``.
    calibrate_only : bool
        Only the camera is needed (``shoerig calibrate`` before filming):
        ``[campaign]``, ``[rig]`` and the records may be missing (then
        ``rig`` is None and the name is the folder's).

    Returns
    -------
    Campaign

    Raises
    ------
    CampaignError
        On anything malformed; the message names the file and the key.
    """
    p = Path(path)
    file = p / "campaign.toml" if p.is_dir() else p
    if not file.exists():
        raise CampaignError(f"{file}: no campaign here (expected a folder with campaign.toml)")
    folder = file.parent.resolve()
    data = read_toml(file, CampaignError)
    c = _Ctx(file, folder)
    c.table(data, "(top level)", _TOP, ["camera"] if calibrate_only else ["campaign", "rig"])

    generator, paper_rig = None, False
    if "campaign" in data or not calibrate_only:
        c.table(data["campaign"], "[campaign]", _CAMPAIGN, ["name"])
        name = c.string(data["campaign"], "name", "[campaign].name")
        generator = data["campaign"].get("generator")
        paper_rig = data["campaign"].get("paper_rig", False)
        if not isinstance(paper_rig, bool):
            c.fail("[campaign].paper_rig", f"expected true or false, got {paper_rig!r}")
    else:
        name = folder.name
    if generator is not None:
        if not isinstance(generator, dict):
            c.fail("[campaign].generator", "expected a table, e.g. { tool = \"...\", config = \"paper\", seed = 0 }")
        if "truth" in generator:
            generator = {**generator, "truth": str(c.file_path(generator["truth"], "[campaign].generator.truth"))}

    rig = None
    if "rig" in data or not calibrate_only:
        r = data["rig"]
        c.table(r, "[rig]", _RIG, ["pivot_to_plate_mm", "pivot_to_spring_mm"])
        a = c.number(r, "pivot_to_plate_mm", "[rig].pivot_to_plate_mm", positive=True)
        b = c.number(r, "pivot_to_spring_mm", "[rig].pivot_to_spring_mm", positive=True)
        mass = c.number(r, "moving_mass_kg", "[rig].moving_mass_kg", positive=True) if "moving_mass_kg" in r else None
        rig = RigSpec(a * 1e-3, b * 1e-3, mass)

    camera = _camera(c, data["camera"], folder) if "camera" in data else None
    statics = []
    for i, s in enumerate(_records(c, data, "static")):
        key = f"[[static]][{i}]"
        c.table(s, key, _STATIC, ["load_N", "direction"])
        load = c.number(s, "load_N", f"{key}.load_N", nonneg=True)
        direction = s["direction"]
        if direction not in DIRECTIONS:
            c.fail(f"{key}.direction", f"expected 'loading' or 'unloading', got {direction!r}")
        video, track = _source(c, s, key)
        sroi = c.roi(s, "marker_roi_px", f"{key}.marker_roi_px") if "marker_roi_px" in s else None
        sts = _timestamps(c, s, key, track)
        statics.append(StaticRecord(load, direction, video, sroi, i, track, sts))

    dynamics = []
    names = set()
    for i, d in enumerate(_records(c, data, "dynamic")):
        key = f"[[dynamic]][{i}]"
        c.table(d, key, _DYNAMIC, ["name", "load_before_N", "load_after_N"])
        nm = c.string(d, "name", f"{key}.name")
        if nm in names:
            c.fail(f"{key}.name", f"duplicate record name {nm!r}")
        names.add(nm)
        video, track = _source(c, d, key)
        lb = c.number(d, "load_before_N", f"{key}.load_before_N", nonneg=True)
        la = c.number(d, "load_after_N", f"{key}.load_after_N", nonneg=True)
        if lb == la:
            c.fail(f"{key}.load_after_N", "equals load_before_N: a dynamic record needs a load change")
        ts = _timestamps(c, d, key, track)
        droi = c.roi(d, "marker_roi_px", f"{key}.marker_roi_px") if "marker_roi_px" in d else None
        dynamics.append(DynamicRecord(nm, video, lb, la, ts, droi, i, track))

    if not statics and not dynamics and not calibrate_only:
        c.fail("(top level)", "no [[static]] or [[dynamic]] record: nothing to identify")
    if camera is None and any(r.video is not None for r in statics + dynamics):
        c.fail("(top level)", "missing key 'camera': records with a video need [camera] to calibrate it")
    return Campaign(name, folder, rig, camera, tuple(statics), tuple(dynamics), generator, paper_rig)


def _timestamps(c: _Ctx, rec, key, track):
    """A record's optional ``timestamps`` CSV as an absolute path (only beside a ``video``)."""
    if "timestamps" not in rec:
        return None
    ts = c.file_path(rec["timestamps"], f"{key}.timestamps")
    if track is not None:
        c.fail(f"{key}.timestamps", "a track CSV carries its own time_s column: give timestamps only with a video")
    return ts


def _source(c: _Ctx, rec, key):
    """A record's ``video`` or ``track`` (exactly one of them) as absolute paths."""
    has_v, has_t = "video" in rec, "track" in rec
    if has_v == has_t:
        c.fail(key, "give exactly one of 'video' and 'track'" if has_v else "missing key 'video' (or 'track')")
    if has_v:
        return c.file_path(rec["video"], f"{key}.video", folder_ok=True), None
    return None, c.file_path(rec["track"], f"{key}.track")


def _camera(c: _Ctx, cam, folder) -> CameraSpec:
    """``[camera]``, validated."""
    c.table(cam, "[camera]", _CAMERA, ["calibration_images", "plane_image", "board"])
    ci = cam["calibration_images"]
    if isinstance(ci, str):
        matches = sorted(glob.glob(os.path.join(str(folder), ci)))
        if not matches:
            c.fail("[camera].calibration_images", f"the pattern {ci!r} matches no file in {folder}")
        cal = tuple(Path(m).resolve() for m in matches)
    elif isinstance(ci, list) and ci:
        cal = tuple(c.file_path(x, f"[camera].calibration_images[{i}]") for i, x in enumerate(ci))
    else:
        c.fail("[camera].calibration_images", f"expected a list of paths or a glob string, got {ci!r}")
    plane = c.file_path(cam["plane_image"], "[camera].plane_image")
    bd = cam["board"]
    c.table(bd, "[camera].board", _BOARD, ["inner_corners", "square_mm"])
    ic = bd["inner_corners"]
    if (not isinstance(ic, list) or len(ic) != 2
            or not all(isinstance(x, int) and not isinstance(x, bool) and x >= 2 for x in ic)):
        c.fail("[camera].board.inner_corners", f"expected two whole numbers >= 2, got {ic!r}")
    sq = c.number(bd, "square_mm", "[camera].board.square_mm", positive=True)
    roi = c.roi(cam, "marker_roi_px", "[camera].marker_roi_px") if "marker_roi_px" in cam else None
    marker = MarkerSpec()
    if "marker" in cam:
        mk = cam["marker"]
        c.table(mk, "[camera].marker", _MARKER, [])
        pol = mk.get("polarity", "auto")
        if pol not in ("auto", "dark", "bright"):
            c.fail("[camera].marker.polarity", f"expected 'auto', 'dark' or 'bright', got {pol!r}")
        arm = c.number(mk, "arm_mm", "[camera].marker.arm_mm", positive=True) * 1e-3 if "arm_mm" in mk else None
        st = c.number(mk, "stroke_mm", "[camera].marker.stroke_mm", positive=True) * 1e-3 if "stroke_mm" in mk else None
        if arm is not None and st is not None and st >= 2 * arm:
            c.fail("[camera].marker.stroke_mm", f"a bar {st * 1e3:g} mm wide does not fit arms of {arm * 1e3:g} mm")
        marker = MarkerSpec(pol, arm, st)
    return CameraSpec(cal, plane, Board(tuple(ic), sq * 1e-3), roi, marker)




def _records(c: _Ctx, data, key):
    v = data.get(key, [])
    if not isinstance(v, list):
        c.fail(key, f"expected an array of tables [[{key}]], got {type(v).__name__}")
    return v

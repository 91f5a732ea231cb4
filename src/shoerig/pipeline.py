"""The thin orchestration layer: campaign files in, results out.

Each step reads what it needs (through :mod:`shoerig.io`), calls the pure
functions, and turns their failures into input errors that name the file.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from .campaign import Campaign
from .errors import ShoerigInputError
from .io import FrameSource, read_image_gray, read_timestamps
from .parallel import map_records
from .vision.calibration import Calibration, calibrate
from .vision.detect import AmbiguousMarkerError
from .vision.track import TrackResult, track_frames

__all__ = ["calibrate_campaign", "track_video", "track_campaign", "frame_times", "pixel_maps", "identify_campaign",
           "identify_tracks", "campaign_provenance", "simulate_scenario", "MIN_QUALITY"]


def calibrate_campaign(camp: Campaign) -> Calibration:
    """Calibrate the camera of a campaign (its chessboard and plane images)."""
    names = [str(p) for p in camp.camera.calibration_images]
    images = [read_image_gray(p) for p in camp.camera.calibration_images]
    plane = read_image_gray(camp.camera.plane_image)
    return calibrate(images, camp.camera.board.inner_corners, camp.camera.board.square, plane,
                     image_names=names, plane_name=str(camp.camera.plane_image))


def frame_times(source: FrameSource, timestamps=None):
    """Time of each frame [s] from a timestamps CSV; None when there is none.

    Without timestamps the times follow from the file's frame rate and the
    frames actually decoded (:func:`track_video`); container frame counts
    are only estimates for some formats.
    """
    if timestamps is None:
        return None
    frames, times = read_timestamps(timestamps)
    if np.any(frames != np.arange(len(frames))):
        raise ShoerigInputError(f"{timestamps}: frame column must count 0, 1, 2, ... (one row per frame)")
    if source.count is not None and len(frames) != source.count:
        raise ShoerigInputError(f"{timestamps}: {len(frames)} rows but {source.path} has {source.count} frames")
    return times


def pixel_maps(size):
    """Identity "plate maps" for footage without a calibration: positions in pixels.

    Returns x = column, y = row (so the result's x, y are in px, y down) and
    unit areas.
    """
    W, H = size
    vv, uu = np.mgrid[0:H, 0:W].astype(float)
    return uu, vv, np.ones_like(uu)


def track_video(video, cal: Calibration | None, *, timestamps=None, roi=None, progress: bool = False,
                maps=None, shape: str = "plus", polarity: str = "auto", marker=None, region=None, start=None,
                max_tilt=None, accept=None, scenery=None) -> TrackResult:
    """Track the marker in one video (file or folder of frames).

    Parameters
    ----------
    video : str or Path
    cal : Calibration
    timestamps : str or Path, optional
        ``frame,time_s`` CSV; otherwise the file's frame rate gives the times.
    roi : tuple of int, optional
        ``(x, y, w, h)`` [px] to search first.
    progress : bool
        Progress bar on a terminal.
    maps : tuple of ndarray, optional
        Precomputed :meth:`Calibration.plate_maps` (reuse across videos).
    shape, polarity : str
        Target kind (:class:`shoerig.vision.track.MarkerTracker`).
    marker : MarkerSpec, optional
        ``[camera] marker``: its polarity (unless ``"auto"``) replaces
        ``polarity``; its arm and stroke [m] are passed to the tracker.
    region : tuple of int, optional
        ``(x, y, w, h)`` [px] where a lost marker is searched again (default: the whole image).
    start : MarkerCandidate, optional
        The marker as chosen in the first frame (:func:`choose_markers`): measured there, not searched for.
    max_tilt : float, optional
        Largest tilt of the arms from the image axes a search accepts [rad]
        (default :data:`shoerig.vision.detect.MAX_TILT`).
    accept : callable, optional
        ``accept(candidate) -> bool``: what the tracker's first search may take.
    scenery : set of int, optional
        The campaign's scenery tiles (:func:`~shoerig.vision.steady.scenery_tiles`): the camera's
        own motion is measured on them and taken out of the track where it is there. Default: not.

    With ``cal=None`` the track's x, y are image pixels (x right, y down).
    """
    from tqdm.auto import tqdm

    src = FrameSource(video, keep_depth=True)
    if cal is not None and (src.size[0], src.size[1]) != tuple(cal.camera.image_size):
        raise ShoerigInputError(f"{video}: frames are {src.size[0]}x{src.size[1]} px but the camera was "
                                f"calibrated at {cal.camera.image_size[0]}x{cal.camera.image_size[1]}")
    times = frame_times(src, timestamps)
    if maps is None:
        maps = cal.plate_maps() if cal is not None else pixel_maps(src.size)
    bar = tqdm(total=src.count, desc=f"track {Path(video).name}", unit="frame", leave=False,
               disable=None if progress else True)
    try:
        hl = hw = None
        if marker is not None:
            polarity = marker.polarity if marker.polarity != "auto" else polarity
            hl = marker.arm
            hw = 0.5 * marker.stroke if marker.stroke is not None else None
        kw = {} if max_tilt is None else {"max_tilt": max_tilt}
        res = track_frames(src, maps, times=times, roi=roi, progress=bar.update, shape=shape, polarity=polarity,
                           half_length=hl, half_width=hw, region=region, start=start, accept=accept,
                           steady=scenery is not None, scenery=scenery, **kw)
    except AmbiguousMarkerError as e:
        raise AmbiguousMarkerInput(f"{video}: {e}", e.candidates) from None
    except LookupError as e:
        raise ShoerigInputError(f"{video}: {e}") from None
    finally:
        bar.close()
    if times is not None:
        if len(times) != len(res.frame):
            raise ShoerigInputError(f"{video}: decoded {len(res.frame)} frames but {timestamps} has {len(times)}")
    elif src.fps is not None:
        res.time = res.frame / src.fps
    else:
        res.time = np.full(len(res.frame), np.nan)  # a folder of frames without timestamps
    return res


# ------------------------------------------------------------ identification
#: frames with a lower tracking quality are left out of the identification
from .identify.records import MIN_QUALITY  # noqa: E402  (one place: the identification's own threshold)


def identify_tracks(camp: Campaign, static_tracks: dict, dynamic_tracks: dict) -> dict:
    """``identification.json`` content from the tracks of a campaign's records.

    Parameters
    ----------
    camp : Campaign
    static_tracks : dict
        record index -> TrackResult of each static record.
    dynamic_tracks : dict
        record name -> TrackResult of each dynamic record.

    See :func:`shoerig.identify.records.identify_records`.
    """
    from .identify.records import identify_records

    return identify_records(camp, static_tracks, dynamic_tracks, min_quality=MIN_QUALITY)


def read_track(path) -> TrackResult:
    """A record's track from a CSV (CONTRACT §1 ``track``): columns ``frame, time_s, y_mm``
    (``x_mm``, ``quality`` optional) from a laser sensor, an LVDT or another tracker.

    Positions are in the plate plane, up positive [mm]; empty cells are lost frames.
    """
    from .io import read_csv

    df = read_csv(path, "track CSV")
    missing = [c for c in ("frame", "time_s", "y_mm") if c not in df.columns]
    if missing:
        raise ShoerigInputError(f"{path}: missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)} "
                                "(a track needs frame, time_s, y_mm)")
    try:
        y = df["y_mm"].to_numpy(float) * 1e-3
        t = df["time_s"].to_numpy(float)
        frame = df["frame"].to_numpy(float)
        x = df["x_mm"].to_numpy(float) * 1e-3 if "x_mm" in df.columns else np.full(len(df), np.nan)
        q = df["quality"].to_numpy(float) if "quality" in df.columns else np.where(np.isfinite(y), 1.0, 0.0)
    except ValueError as e:
        raise ShoerigInputError(f"{path}: a column is not numeric: {e}") from None
    if len(df) < 1 or not np.all(np.isfinite(frame)) or np.any(np.diff(frame) <= 0):
        raise ShoerigInputError(f"{path}: the frame column must increase from row to row")
    nan = np.full(len(df), np.nan)
    return TrackResult(frame.astype(int), t, x, y, np.where(np.isfinite(y), q, 0.0), nan, nan.copy())


def campaign_provenance(camp: Campaign):
    """What the campaign is (:class:`~shoerig.results.Provenance`): virtual (with its truth) or measured."""
    from .io import read_json
    from .results import Provenance

    gen = dict(camp.generator or {})
    truth = None
    if gen.get("truth"):
        truth = read_json(gen["truth"])
    return Provenance("virtual" if gen else "measured", camp.paper_rig, gen, truth)


class AmbiguousMarkerInput(ShoerigInputError):
    """A record whose ``+`` the selection rule cannot pick (exit 2); ``candidates`` are the competitors."""

    def __init__(self, message, candidates):
        super().__init__(message)
        self.candidates = list(candidates)


def campaign_marker_choices(camp: Campaign) -> dict:
    """:func:`choose_markers` for the campaign's records that have a video and no ``marker_roi_px``."""
    marker = camp.camera.marker if camp.camera is not None else None
    roi0 = camp.camera.marker_roi_px if camp.camera is not None else None
    recs = [r for r in (*camp.static, *camp.dynamic) if r.video is not None]
    return choose_markers([r.video for r in recs if (r.marker_roi_px or roi0) is None], marker=marker)


def track_campaign(camp: Campaign, cal: Calibration | None, *, progress: bool = False, choices=None,
                   workers: int = 2):
    """Track every record of a campaign (records that give a ``track`` CSV are read, not tracked).

    The marker is chosen once per record, in its first frame, before any
    record is tracked (:func:`choose_markers`: the selection rule of
    :mod:`shoerig.vision.detect`, rules 1-7), and the tracker starts from that
    choice (it is not searched for again); a lost marker is searched for again
    in a window about where it was, then in the region of the plate's path
    (:meth:`~shoerig.vision.detect.PlatePath.region`), never among the rig's
    paint elsewhere. An ambiguous record exits 2 before the others are
    tracked. A record whose first frame shows no marker (or only other paint)
    is searched by the tracker in the path's region, for paint of the
    marker's polarity; a record with a ``marker_roi_px`` (its own or the
    camera's) is searched there. Where the choices come within 6° of the
    detector's tilt limit, the tracker's searches accept any tilt up to 45°
    (the lever turns the marker further in other records).

    ``choices`` are :func:`campaign_marker_choices`' result if already made.
    Records are tracked ``workers`` at a time (forked processes,
    :func:`~.parallel.map_records`); the results, and the first error in the records'
    order, are those of a one-by-one run.

    Returns (static tracks by record index, dynamic tracks by name, every track by file stem).
    """
    maps = cal.plate_maps() if cal is not None else None
    marker = camp.camera.marker if camp.camera is not None else None
    roi0 = camp.camera.marker_roi_px if camp.camera is not None else None
    if choices is None:
        choices = campaign_marker_choices(camp)

    decided = [c for c in choices.values() if c is not None]
    from .vision.detect import MAX_TILT, plate_path

    path = plate_path(decided)
    # a marker whose arms come within 6° of the detector's tilt limit in some record may turn past it
    # in another: the tracker's searches for it (where it was, on its path) then take any tilt
    tilt = (math.pi / 4 if decided and max(abs(c.angle) for c in decided) > MAX_TILT - math.radians(6.0)
            else MAX_TILT)

    # the rig's fixed scenery, from the records' first frames (the plate sits elsewhere at another
    # load): the camera's own motion is measured on it (shoerig.vision.steady)
    from .io import read_first_frame
    from .vision.steady import scenery_tiles

    with_video = [r.video for r in (*camp.static, *camp.dynamic) if r.video is not None]
    with ThreadPoolExecutor(max_workers=2) as ex:
        # (not also clear of the plate's path region: three arms about the path took c6's good
        # scenery tiles with the plate's, and its decays' tracks went from 6.2-7.9 to 8.7-10.8 µm)
        scenery = scenery_tiles(list(ex.map(read_first_frame, with_video)))
    # (each record's first frame's pose in the campaign's: its scenery's shift from the first record's)
    at = {v: i for i, v in enumerate(with_video)}

    def track(rec, **kw):
        roi = rec.marker_roi_px or roi0
        choice = choices.get(rec.video) if roi is None else None
        kw["max_tilt"] = tilt
        kw["scenery"] = scenery.at(at[rec.video]) if scenery is not None else None
        if roi is None and choice is None and len(decided) >= 2:
            # not found in this record's first frame: the tracker searches the
            # region of the plate's path (or the other records' markers span), widened by three
            # arms, for paint of their polarity
            if path is not None:
                box = path.region()
            else:
                L = float(np.median([c.half_length for c in decided]))
                u0, v0 = min(c.u for c in decided) - 3 * L, min(c.v for c in decided) - 3 * L
                u1, v1 = max(c.u for c in decided) + 3 * L, max(c.v for c in decided) + 3 * L
                box = (int(u0), int(v0), int(u1 - u0) + 1, int(v1 - v0) + 1)
            pol = path.polarity if path is not None and (marker is None or marker.polarity == "auto") else "auto"
            try:
                # (lost, it is searched again there too: the rest of the image holds only what rule 7
                # set aside; a whole-image search found the rig's paint, set 13 of draw 2)
                # (and only what rule 7 would take: on the path, at its angle, of the marker's size)
                accept = None if path is None else (lambda c: path.contains(c) and path.angle_ok(c))
                return track_video(rec.video, cal, roi=box, progress=progress, maps=maps, marker=marker,
                                   region=box, polarity=pol, accept=accept, **kw)
            except ShoerigInputError as e:
                if "found in frames" not in str(e):
                    raise
                # (the whole image holds only what rule 7 set aside: paint off the plate's path)
                raise ShoerigInputError(
                    f"{rec.video}: the marker is not in this record's first frame and no '+' like the "
                    f"campaign's was found in the region of its other records' markers ({box[0]}, {box[1]}, "
                    f"{box[2]}, {box[3]}) px in frames 0-9; add marker_roi_px = [x, y, w, h] around the "
                    "marker") from None
        if choice is not None:
            # measured where it was chosen in the first frame; searched again (lost) in a window about it
            L = choice.half_length
            win = (int(choice.u - 2 * L), int(choice.v - 2 * L), int(4 * L) + 1, int(4 * L) + 1)
            # (lost, it is searched again there, then in the path's region: the rest of the image
            # holds the rig's paint, which can look like the marker; set 12 of draw 7 lost its
            # marker at a release's 30 px a frame and never found it again among bolt heads)
            return track_video(rec.video, cal, roi=win, progress=progress, maps=maps, marker=marker,
                               start=choice, region=path.region() if path is not None else None, **kw)
        return track_video(rec.video, cal, roi=roi, progress=progress, maps=maps, marker=marker, **kw)

    def one(item):
        kind, rec = item
        if rec.video is None:
            return read_track(rec.track)
        return track(rec, timestamps=rec.timestamps)

    items = [("static", r) for r in camp.static] + [("dynamic", r) for r in camp.dynamic]
    # the largest sources first (their bytes: a record's frames), so that no long record is left
    # to run alone at the end
    size = [_source_bytes(rec.video) if rec.video is not None else 0 for _, rec in items]
    results = map_records(one, items, workers, order=sorted(range(len(items)), key=lambda i: -size[i]))
    static_tracks, dynamic_tracks, tracks = {}, {}, {}
    names = track_names(camp)
    for (kind, rec), tr in zip(items, results):
        key = rec.index if kind == "static" else rec.name
        (static_tracks if kind == "static" else dynamic_tracks)[key] = tr
        tracks[names[kind, key]] = tr
    return static_tracks, dynamic_tracks, tracks


def _source_bytes(video) -> int:
    """Bytes of a video file, or of a folder's frames: how long a record takes to track, roughly."""
    p = Path(video)
    try:
        if p.is_dir():
            return sum(f.stat().st_size for f in p.iterdir() if f.is_file())
        return p.stat().st_size
    except OSError:
        return 0


def track_names(camp: Campaign) -> dict:
    """Each record's track table name (``tracks/NAME.csv``): ``("static", index)`` or
    ``("dynamic", name)`` -> NAME.

    The source's file stem (``videos/release_150.mp4`` -> ``release_150``); a folder of frames
    keeps its whole name (``frames/static_117.6_loading``: its stem, ``static_117``, is shared
    with ``static_117.6_unloading``, and one record's track overwrote the other's). A name
    already taken gets the first free suffix ``_2``, ``_3`` … so none is lost.
    """
    out, used = {}, set()
    for kind, recs in (("static", camp.static), ("dynamic", camp.dynamic)):
        for rec in recs:
            src = Path(rec.video or rec.track)
            base = src.name if src.is_dir() else src.stem
            name, i = base, 1
            while name in used:
                i += 1
                name = f"{base}_{i}"
            used.add(name)
            out[kind, rec.index if kind == "static" else rec.name] = name
    return out


def choose_markers(videos, *, marker=None) -> dict:
    """The marker chosen in each video's first frame (rules 1-7 of :mod:`shoerig.vision.detect`).

    Parameters
    ----------
    videos : list of str or Path
        The campaign's records that have no ``marker_roi_px``.
    marker : MarkerSpec, optional
        ``[camera] marker``: its polarity, if not ``"auto"``, restricts the search.

    Returns
    -------
    dict
        Video -> :class:`~shoerig.vision.detect.MarkerCandidate`, or None where
        the first frame shows no ``+``, or only the rig's paint or other paint
        unlike the campaign's marker, also when searched again along the
        plate's path (the tracker then searches the path's region in the
        next frames).

    Raises
    ------
    AmbiguousMarkerInput
        For the first record where the rule cannot decide (exit 2), naming the
        record, the frame and the competitors' positions.
    """
    from .io import read_first_frame
    from .vision.detect import find_candidates, not_scenery, plate_path, select_marker

    polarity = marker.polarity if marker is not None and marker.polarity != "auto" else "auto"

    def first(v):
        g = read_first_frame(v)
        return g, (None if g is None else find_candidates(g, polarity=polarity, threads=False))

    # two threads: decoding, thresholds, labelling and the compiled kernels release the GIL
    with ThreadPoolExecutor(max_workers=2) as ex:
        read = dict(zip(videos, ex.map(first, videos)))
    frames = {v: g for v, (g, _) in read.items()}   # (kept for rule 7's second look: read once)
    firsts = {v: c for v, (_, c) in read.items()}
    choices, kept, open_, only_scenery = {}, {}, {}, set()
    for v in videos:
        own = firsts[v]
        if not own:
            continue
        others = [firsts[o] for o in videos if o != v and firsts[o] is not None]
        moving = not_scenery(own, others)           # rule 6
        kept[v] = moving or own
        if not moving:
            only_scenery.add(v)
        try:                                        # rules 2-5
            choices[v] = select_marker(kept[v])
        except AmbiguousMarkerError as e:
            open_[v] = e
    decided = list(choices.values())
    path = plate_path(decided)
    if path is not None:
        trusted = {v: c for v, c in choices.items() if path.contains(c) and path.angle_ok(c)}

    def like_marker(v, cands):
        # rule 7: candidates of the marker's look on its path, at the angle the other choices
        # predict there, and not paint that another record's first frame shows at the same place
        # while its marker is elsewhere (the marker is in one place at a time)
        def elsewhere(c):
            for w, cw in trusted.items():
                if w == v or math.hypot(cw.u - c.u, cw.v - c.v) <= cw.half_length:
                    continue
                if any(math.hypot(o.u - c.u, o.v - c.v) <= 2.0 and o.polarity == c.polarity
                       and abs(o.half_length / c.half_length - 1) <= 0.25 for o in (firsts[w] or [])):
                    return True
            return False
        return [c for c in cands if path.contains(c) and path.angle_ok(c) and not elsewhere(c)]

    def along_path(v):
        # rule 7's second look: the first frame searched again in the path's region for the
        # campaign's marker, tilted up to 45° in the image (a marker painted at 30° turns with the
        # lever)
        g = frames[v]
        if g is None:
            return []
        cands = find_candidates(g, path.region(shape=g.shape), polarity=path.polarity, threads=False,
                                max_tilt=math.pi / 4)
        return like_marker(v, cands)

    for v in videos:                                # rule 7
        c = choices.get(v)
        if path is None:
            if v in open_ and v in only_scenery:
                choices[v] = None   # (the rig's paint alone: the tracker searches the next frames)
            elif v in open_:
                e = open_[v]
                raise AmbiguousMarkerInput(f"{v}: frame 0: {e}", e.candidates)
            continue   # (no path to go by: the choices of rules 1-6 stand)
        if c is not None and like_marker(v, [c]):
            continue   # agrees with the campaign
        pool = like_marker(v, kept.get(v, []))
        if not pool:
            # nothing in this first frame looks and sits like the campaign's marker (its
            # candidates, if any, are other paint): searched again along the path, tilted
            # further; where that finds nothing, the tracker searches the path's region
            pool = along_path(v)
        choices[v] = None
        if pool:
            try:
                choices[v] = select_marker(pool)
            except AmbiguousMarkerError as e:
                raise AmbiguousMarkerInput(f"{v}: frame 0: {e}", e.candidates) from None
    for v in videos:
        choices.setdefault(v, None)
    return choices


def identify_campaign(camp: Campaign, *, progress: bool = False):
    """Calibrate, track every record and identify (CONTRACT §2 ``identify``).

    Records that give a ``track`` CSV instead of a video are read, not tracked;
    the camera is calibrated only when some record has a video.

    Returns
    -------
    Identification
        ``identification.json`` content, ``camera.json`` content (empty when
        no record has a video), every record's track table (by file stem)
        and the campaign's provenance.
    """
    from .results import Identification
    from .vision.calibration import calibration_to_json

    prov = campaign_provenance(camp)  # a broken truth file is reported before any work
    videos = any(r.video is not None for r in (*camp.static, *camp.dynamic))
    cal, choices = None, {}
    if videos:
        # the camera is calibrated while the markers are chosen (neither needs the other);
        # a calibration error is reported first, as when they ran one after the other
        with ThreadPoolExecutor(max_workers=1) as ex:
            fcal = ex.submit(calibrate_campaign, camp)
            try:
                choices, err = campaign_marker_choices(camp), None
            except ShoerigInputError as e:
                err = e
            cal = fcal.result()
        if err is not None:
            raise err
    static_tracks, dynamic_tracks, tracks = track_campaign(camp, cal, progress=progress, choices=choices)
    data = identify_tracks(camp, static_tracks, dynamic_tracks)
    camera = calibration_to_json(cal) if cal is not None else {}
    return Identification(data, camera, {k: tr.to_pandas() for k, tr in tracks.items()}, prov)


def simulate_scenario(scn, *, label: str = "", workers=None, progress: bool = False, refine: bool | None = None):
    """Run a scenario's speed sweep (CONTRACT §3 ``simulate``).

    With ``refine`` (default: the scenario's ``[run] refine``) the sweep is
    followed by :func:`~shoerig.sim.sweep.refine_sweep`: the margin on a
    fine grid and every pass band's edges bisected to
    ``[run] refine_tolerance_kmh``; ``simulation.json`` then also holds
    ``speed_limit_kmh``, ``lowest_failing_speed_kmh``, ``pass_bands_kmh``
    and ``margin_curve``.

    Returns
    -------
    Simulation
        ``simulation.json`` content, the sweep table and every speed's run
        table; :func:`shoerig.io.write_simulation` writes them.
    """
    import time

    import pandas as pd

    from .results import Simulation
    from .sim.sweep import (CRITERION, PAPER_SWEEP, SWEEP_COLUMNS, recommend_speed, refine_sweep, run_sweep,
                            run_table)

    t0 = time.perf_counter()
    rows, runs = run_sweep(scn, workers=workers, progress=progress)
    wall = time.perf_counter() - t0
    refined = None
    if scn.run.refine if refine is None else refine:
        t1 = time.perf_counter()
        refined = refine_sweep(scn, rows, workers=workers, progress=progress)
        refined["refine_wall_time_s"] = time.perf_counter() - t1
    df = pd.DataFrame(rows)
    df = df[SWEEP_COLUMNS + [c for c in df.columns if c not in SWEEP_COLUMNS]]
    verdict = recommend_speed(rows)
    some = next(iter(runs.values()))
    sim_time = sum(float(r.t[-1]) for r in runs.values())
    result = {
        "scenario": scn.to_dict(),
        "criterion": CRITERION,
        **verdict,
        "working_deflection_mm": some.working_deflection * 1e3,
        "flat_section_m": list(scn.rail.profile_model().flat_section()),
        "wall_time_s": wall,
        "simulated_time_s": sim_time,
        "paper": PAPER_SWEEP,
    }
    if refined is not None:
        refined["refine_evaluations"] = refined.pop("evaluations")
        result.update(refined)
    if scn.run.method == "modal":
        peak = max(r["rail_displacement_max_mm"] for r in rows)
        static = scn.nominal_contact_force * scn.rail.length**3 / (48 * scn.rail.bending_stiffness) * 1e3
        result["paper_section4"] = (
            f"The paper reports a midspan displacement of up to 5.6 mm at 48 m/s for Table 1; this sweep's "
            f"largest rail displacement at the output points is {peak:.3f} mm, and the static midspan deflection "
            f"under {scn.nominal_contact_force:g} N is P L^3 / 48 EI = {static:.3f} mm. Table 1 as printed "
            f"cannot give 5.6 mm; an axis in units of 1e-4 m (5.75e-4 m at 48 m/s) read as mm is the likeliest slip.")
    return Simulation(label, result, df, {speed: pd.DataFrame(run_table(res)) for speed, res in runs.items()})

"""The thin orchestration layer: campaign files in, results out.

Each step reads what it needs (through :mod:`shoerig.io`), calls the pure
functions, and turns their failures into input errors that name the file.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .campaign import Campaign
from .errors import ShoerigInputError
from .io import FrameSource, read_image_gray, read_timestamps
from .vision.calibration import Calibration, calibrate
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
                maps=None, shape: str = "plus", polarity: str = "auto", marker=None) -> TrackResult:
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
        res = track_frames(src, maps, times=times, roi=roi, progress=bar.update, shape=shape, polarity=polarity,
                           half_length=hl, half_width=hw)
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
MIN_QUALITY = 0.5


def _fit_json(f, decay):
    out = {"effects": list(f.effects), "parameters": {**f.params, **f.stderr,
                                                      "equivalent_mass_kg": f.shoe.equivalent_mass,
                                                      "threshold_force_N": f.shoe.threshold_force},
           "rms_residual_mm": f.rms * 1e3, "decay_time_s": decay, "bic": f.bic,
           "ljung_box_p": f.ljung_box_p, "load_change_time_s": f.t_change,
           "start_deflection_mm": f.d_start * 1e3}
    return out


def identify_tracks(camp: Campaign, static_tracks: dict, dynamic_tracks: dict) -> dict:
    """``identification.json`` content from the tracks of a campaign's records.

    Parameters
    ----------
    camp : Campaign
    static_tracks : dict
        record index -> TrackResult of each static record.
    dynamic_tracks : dict
        record name -> TrackResult of each dynamic record.
    """
    from .identify.dynamic import identify_dynamic, published_model, stiffness_from_decays
    from .identify.static import StaticPoint, identify_static
    from .shoegear import Lever

    lever = Lever(camp.rig.pivot_to_plate, camp.rig.pivot_to_spring)
    pts = []
    for rec in camp.static:
        tr = static_tracks[rec.index]
        ok = np.isfinite(tr.y) & (tr.quality >= MIN_QUALITY)
        if ok.sum() < 1:
            raise ShoerigInputError(f"{rec.video}: the marker was not found in any frame")
        y = tr.y[ok]
        pts.append(StaticPoint(rec.load, rec.direction, float(np.median(y)), float(np.std(y)), int(ok.sum())))
    out = {"campaign": camp.name}
    if not pts:
        raise ShoerigInputError(f"{camp.folder}: no static records: the plate stiffness and the stop "
                                "position come from them")
    S = identify_static(pts, lever)
    st = {"plate_stiffness_N_per_m": S.plate_stiffness, "plate_stiffness_N_per_m_stderr": S.plate_stiffness_stderr,
          "spring_stiffness_N_per_m": S.spring_stiffness, "threshold_force_N": S.threshold_force,
          "threshold_force_N_stderr": S.threshold_force_stderr, "friction_force_N": S.friction_force,
          "friction_force_N_stderr": S.friction_force_stderr, "points": S.points,
          "curvature": {"supported": S.cubic_supported, "f_test_p_value": S.cubic_p_value},
          "table2": S.table, "stop_height_mm": S.stop_height * 1e3, "rms_residual_N": S.rms_residual,
          "noise_force_N": S.noise_force, "stick_slip": S.stick_slip, "max_rest_force_N": S.max_rest_force}
    if S.cubic_supported:
        st["cubic_stiffness_N_per_m3"] = S.cubic_stiffness
        st["cubic_stiffness_N_per_m3_stderr"] = S.cubic_stiffness_stderr
    out["static"] = st
    out["dynamic"] = []

    def run_dynamic(k, F0):
        res = []
        for rec in camp.dynamic:
            tr = dynamic_tracks[rec.name]
            if not np.all(np.isfinite(tr.time)):
                raise ShoerigInputError(f"{rec.video}: no frame times (a folder of frames needs a timestamps file)")
            ok = np.isfinite(tr.y) & (tr.quality >= MIN_QUALITY)
            d = S.stop_height - tr.y[ok]
            try:
                R = identify_dynamic(tr.time[ok], d, stiffness=k, threshold_force=F0,
                                     load_before=rec.load_before, load_after=rec.load_after,
                                     cubic_stiffness=S.cubic_stiffness, weighed_mass=camp.rig.moving_mass,
                                     static_friction=S.friction_force,
                                     static_rest_force=S.max_rest_force, static_stick_slip=S.stick_slip)
            except ValueError as e:
                raise ShoerigInputError(f"{rec.video}: {e}") from None
            res.append((rec, tr, ok, d, R))
        return res

    runs = run_dynamic(S.plate_stiffness, S.threshold_force)
    # stick-slip: the static points rest anywhere inside the friction band, so their
    # slope is only as good as that scatter; two or more decay centres fix k exactly
    from_decays = stiffness_from_decays([r[4] for r in runs], [r[0].load_after for r in runs], S)
    if from_decays is not None:
        k_dec, f0_dec = from_decays.stiffness, from_decays.threshold_force
        st.update({"plate_stiffness_static_N_per_m": S.plate_stiffness,
                   "plate_stiffness_static_N_per_m_stderr": S.plate_stiffness_stderr,
                   "threshold_force_static_N": S.threshold_force,
                   "plate_stiffness_N_per_m": k_dec, "plate_stiffness_N_per_m_stderr": from_decays.stiffness_stderr,
                   "threshold_force_N": f0_dec, "threshold_force_N_stderr": from_decays.threshold_force_stderr,
                   "spring_stiffness_N_per_m": float(lever.spring_stiffness(k_dec)),
                   "stiffness_source": (f"the centres of {len(runs)} free decays (the static records show "
                                        "stick-slip, so their slope is not used)"),
                   "decay_centres_mm": [float(c * 1e3) for c in from_decays.centres]})
        runs = run_dynamic(k_dec, f0_dec)
    for rec, tr, ok, d, R in runs:
        sel = _fit_json(R.selected, R.decay_time_selected)
        if R.unexplained:
            sel["effects"].append("unexplained")
        floor = 0.5 * float(np.median(np.diff(tr.time)))
        err_b = abs(R.decay_time_baseline - R.decay_time_measured)
        err_s = max(abs(R.decay_time_selected - R.decay_time_measured), floor)
        item = {
            "name": rec.name,
            "oscillation_frequency_Hz": R.oscillation_frequency,
            "periods_s": R.periods,
            "natural_frequency_Hz": R.natural_frequency,
            "decay_time_s": R.decay_time_selected,
            "decay_time_measured_s": R.decay_time_measured,
            "equivalent_mass_kg": R.selected.shoe.equivalent_mass,
            "weighed_mass_kg": camp.rig.moving_mass,
            "rest_deflection_mm": R.rest_deflection * 1e3,
            "load_change_time_s": R.t_change,
            "noise_mm": R.noise * 1e3,
            "baseline": dict(_fit_json(R.baseline, R.decay_time_baseline), model="linear_viscous"),
            "selected": sel,
            "gain": {"rms_residual_ratio": R.baseline.rms / R.selected.rms,
                     "decay_time_error_ratio": err_b / err_s},
            "diagnosis": R.diagnosis + (
                f" The static records show stick-slip, so their slope ({S.plate_stiffness:.1f} N/m) is not "
                f"trusted: the plate stiffness, {st['plate_stiffness_N_per_m']:.1f} N/m, comes from the centres of "
                f"the {len(runs)} free decays." if from_decays is not None else ""),
            "decrement": R.decrement,
            "candidates": [{"effects": list(f.effects), "rms_residual_mm": f.rms * 1e3, "bic": f.bic}
                           for f in sorted(R.candidates, key=lambda f: f.bic)],
            "frames_used": int(ok.sum()),
            "frames_lost": int((~ok).sum()),
        }
        if abs(lever.pivot_to_plate - 0.428) < 1e-6 and abs(lever.pivot_to_spring - 0.065) < 1e-6:
            # the paper's own FEM shoegear (§5): 11300 N/m, 0.5 N·m·s/rad, simulated at 2.19 Hz
            k_pub = lever.plate_stiffness(11300.0)
            m_pub = k_pub / (2 * np.pi / 0.4575) ** 2
            item["published"] = published_model(k_pub, m_pub, lever, tr.time[ok], d, R.t_change, R.selected.d_start,
                                                rec.load_after, R.selected.shoe.threshold_force)
            item["published"]["source"] = ("paper §5: spring 11300 N/m via the lever, rotational damping "
                                           "0.5 N·m·s/rad, mass from its simulated 0.4575 s period")
        out["dynamic"].append(item)
    return out


def campaign_provenance(camp: Campaign):
    """What the campaign is (:class:`~shoerig.results.Provenance`): virtual (with its truth) or measured."""
    from .io import read_json
    from .results import Provenance

    gen = dict(camp.generator or {})
    truth = None
    if gen.get("truth"):
        truth = read_json(gen["truth"])
    return Provenance("virtual" if gen else "measured", bool(getattr(camp, "paper_rig", False)), gen, truth)


def track_campaign(camp: Campaign, cal: Calibration, *, progress: bool = False):
    """Track every record of a campaign: (static tracks by record index, dynamic tracks by name, by file stem)."""
    maps = cal.plate_maps()
    static_tracks, dynamic_tracks, tracks = {}, {}, {}
    for rec in camp.static:
        tr = track_video(rec.video, cal, roi=rec.marker_roi_px or camp.camera.marker_roi_px, progress=progress,
                         maps=maps, marker=camp.camera.marker)
        static_tracks[rec.index] = tr
        tracks[Path(rec.video).stem] = tr
    for rec in camp.dynamic:
        tr = track_video(rec.video, cal, timestamps=rec.timestamps,
                         roi=rec.marker_roi_px or camp.camera.marker_roi_px, progress=progress, maps=maps,
                         marker=camp.camera.marker)
        dynamic_tracks[rec.name] = tr
        tracks[Path(rec.video).stem] = tr
    return static_tracks, dynamic_tracks, tracks


def identify_campaign(camp: Campaign, *, progress: bool = False):
    """Calibrate, track every record and identify (CONTRACT §2 ``identify``).

    Returns
    -------
    Identification
        ``identification.json`` content, ``camera.json`` content, every
        record's track table (by file stem) and the campaign's provenance.
    """
    from .results import Identification
    from .vision.calibration import calibration_to_json

    prov = campaign_provenance(camp)  # a broken truth file is reported before any work
    cal = calibrate_campaign(camp)
    static_tracks, dynamic_tracks, tracks = track_campaign(camp, cal, progress=progress)
    data = identify_tracks(camp, static_tracks, dynamic_tracks)
    return Identification(data, calibration_to_json(cal), {k: tr.to_pandas() for k, tr in tracks.items()}, prov)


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

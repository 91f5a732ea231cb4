"""``shoerig run``: identify, simulate (selected and baseline shoe), Monte Carlo, report — with reuse.

Each step is keyed by a fingerprint of everything it depends on (input file
contents or sizes and times, the scenario as run, the shoe, the Monte Carlo
settings, the shoerig version). A step's outputs are written atomically and
its record in ``DIR/.shoerig/<step>.json`` last, so a re-run with unchanged
inputs reuses finished steps, and an interrupted run leaves nothing a later
run would trust. ``DIR/run.log`` keeps a line for everything done.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import platform
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from . import __version__
from .campaign import Campaign, load_campaign
from .errors import ShoerigInputError
from .io import atomic_dir, atomic_path, read_json, write_json, write_track_csv

__all__ = ["run_campaign", "Runner"]

PAPER_TABLE2 = {130.0: (38.4, 0.6), 135.0: (57.6, 4.6), 140.0: (76.9, 1.9), 120.0: (0.0, 0.0)}


class Runner:
    """Cached steps in an output folder, with a log."""

    def __init__(self, out, *, quiet=False):
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.state = self.out / ".shoerig"
        self.state.mkdir(exist_ok=True)
        self.quiet = quiet
        self.lines = []

    def log(self, msg):
        line = f"{time.strftime('%Y-%m-%d %H:%M:%S')}  {msg}"
        self.lines.append(line)
        with open(self.out / "run.log", "a", encoding="utf-8") as fh:
            fh.write(line + "\n")
        if not self.quiet:
            print(msg, flush=True)

    def done(self, step, fingerprint, outputs) -> bool:
        rec = self.state / f"{step}.json"
        if not rec.is_file():
            return False
        try:
            data = json.loads(rec.read_text())
        except (OSError, ValueError):
            return False
        return data.get("fingerprint") == fingerprint and all((self.out / o).exists() for o in outputs)

    def finish(self, step, fingerprint, outputs, seconds):
        write_json(self.state / f"{step}.json", {"fingerprint": fingerprint, "outputs": list(outputs),
                                                 "seconds": seconds, "version": __version__})

    def forget(self, step):
        (self.state / f"{step}.json").unlink(missing_ok=True)


def _hash(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:20]


def campaign_fingerprint(camp: Campaign) -> str:
    """Contents of campaign.toml, and size + modification time of every file it names."""
    files = [*camp.camera.calibration_images, camp.camera.plane_image]
    for r in camp.static:
        files.append(r.video)
    for r in camp.dynamic:
        files.append(r.video)
        if r.timestamps:
            files.append(r.timestamps)
    stats = []
    for f in files:
        p = Path(f)
        if p.is_dir():
            stats.extend((os.path.relpath(q, camp.folder), q.stat().st_size, q.stat().st_mtime_ns)
                         for q in sorted(p.iterdir()))
        else:
            stats.append((os.path.relpath(p, camp.folder), p.stat().st_size, p.stat().st_mtime_ns))
    toml = (Path(camp.folder) / "campaign.toml").read_bytes()
    return _hash({"toml": hashlib.sha256(toml).hexdigest(), "files": stats, "version": __version__})


def _identify_step(run: Runner, camp: Campaign, progress: bool):
    from .pipeline import identify_campaign
    from .vision.calibration import calibration_to_json

    fp = campaign_fingerprint(camp)
    outs = ["identification.json", "camera.json", "tracks"]
    if run.done("identify", fp, outs):
        run.log("identify: inputs unchanged, reusing identification.json, camera.json, tracks/")
        return
    run.forget("identify")
    t0 = time.perf_counter()
    run.log(f"identify: calibrating and tracking {len(camp.static)} static and {len(camp.dynamic)} dynamic records")
    ident, tracks, cal = identify_campaign(camp, progress=progress)
    with atomic_dir(run.out / "tracks", overwrite=True) as tmp:
        for stem, tr in tracks.items():
            write_track_csv(tmp / f"{stem}.csv", tr.to_pandas())
    write_json(run.out / "camera.json", calibration_to_json(cal))
    write_json(run.out / "identification.json", ident)
    dt = time.perf_counter() - t0
    st = ident["static"]
    run.log(f"identify: done in {dt:.1f} s: k {st['plate_stiffness_N_per_m']:.2f} N/m, F0 {st['threshold_force_N']:.3f} N, "
            f"friction {st['friction_force_N']:.4f} N; RMS reprojection {cal.rms_reprojection_px:.3f} px")
    for d in ident["dynamic"]:
        run.log(f"identify: {d['name']}: selected {', '.join(d['selected']['effects'])}, residual "
                f"{d['gain']['rms_residual_ratio']:.0f}x smaller than the linear viscous model")
    run.finish("identify", fp, outs, dt)


def _simulate_step(run: Runner, scn, sub: str, label: str, workers, progress):
    from .pipeline import simulate_scenario

    fp = _hash({"scenario": scn.to_dict(), "shoe": asdict(scn.shoe), "version": __version__})
    folder = run.out / sub if sub else run.out
    rel = f"{sub}/" if sub else ""
    outs = [f"{rel}sweep.csv", f"{rel}simulation.json", f"{rel}runs"]
    step = f"simulate_{sub or 'selected'}"
    if run.done(step, fp, outs):
        run.log(f"simulate ({label}): unchanged, reusing {rel}sweep.csv")
        return read_json(folder / "simulation.json")
    run.forget(step)
    run.log(f"simulate ({label}): {len(scn.run.speeds_kmh)} speeds, {scn.run.method}, shoe from {scn.shoe_source}")
    res = simulate_scenario(scn, folder, workers=workers, progress=progress, refine=None if not sub else False)
    run.log(f"simulate ({label}): done in {res['wall_time_s']:.1f} s; recommended "
            f"{res['recommended_speed_kmh']} km/h" + (f", first failure {res['first_failing_speed_kmh']} km/h: "
                                                      f"{res['failure']}" if res["first_failing_speed_kmh"] else ""))
    run.finish(step, fp, outs, res["wall_time_s"])
    return res


def _montecarlo_step(run: Runner, scn, ident, draws, seed, workers, scheduler, progress):
    from .sim.montecarlo import monte_carlo, uncertain_parameters

    params = uncertain_parameters(ident, scn.shoe)
    if (not params and scn.uncertainty is None) or draws <= 0:
        run.log("monte carlo: skipped (no standard errors, or --mc 0)")
        return None
    fp = _hash({"scenario": scn.to_dict(), "shoe": asdict(scn.shoe), "params": params, "draws": draws,
                "seed": seed, "version": __version__})
    outs = ["montecarlo.json"]
    if run.done("montecarlo", fp, outs):
        run.log("monte carlo: unchanged, reusing montecarlo.json")
        return read_json(run.out / "montecarlo.json")
    run.forget("montecarlo")
    where = f"Dask cluster {scheduler}" if scheduler else "local processes"
    run.log(f"monte carlo: {draws} draws asked (Saltelli's design: N (G + 2) evaluations) of "
            f"{', '.join([i.name for i in (scn.uncertainty.inputs if scn.uncertainty else ())] + [p['name'] for p in params])}"
            f" on {where}")
    t0 = time.perf_counter()
    mc = monte_carlo(scn, scn.shoe, params, n=draws, seed=seed, workers=workers, scheduler=scheduler,
                     progress=progress)
    mc["executor"] = where
    mc["wall_time_s"] = time.perf_counter() - t0
    write_json(run.out / "montecarlo.json", mc)
    run.log(f"monte carlo: done in {mc['wall_time_s']:.1f} s: recommended {mc['recommended_speed_kmh']:g} km/h, "
            f"{mc['level'] * 100:.0f} % interval {mc['interval_kmh'][0]:g}–{mc['interval_kmh'][1]:g} km/h")
    run.finish("montecarlo", fp, outs, mc["wall_time_s"])
    return mc


def _first_frame(video):
    import cv2

    p = Path(video)
    if p.is_dir():
        from .io import read_image_gray

        files = sorted(q for q in p.iterdir() if q.suffix.lower() in (".png", ".tif", ".tiff", ".jpg", ".jpeg"))
        img = read_image_gray(files[0])
        return (img / 256).astype(np.uint8) if img.dtype == np.uint16 else img
    cap = cv2.VideoCapture(str(p))
    ok, frame = cap.read()
    cap.release()
    if not ok:
        return None
    return cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame


def _paper_rows(ident, sims, mc):
    st = ident["static"]
    d = ident["dynamic"][0] if ident["dynamic"] else None
    t2 = {round(r["load_N"], 3): r for r in st.get("table2", [])}
    sim, df = sims[0][1], sims[0][2]

    def at(v, col):
        row = df[df.speed_kmh == v]
        return None if row.empty else float(row[col].iloc[0])

    def f(x, fmt):
        return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)

    rows = [
        ("spring stiffness [N/m]", "11300 (fitted)", f(st["spring_stiffness_N_per_m"], ".0f"), "via the lever (65/428)²"),
        ("plate stiffness [N/m]", "260.6 (implied)", f(st["plate_stiffness_N_per_m"], ".2f"), ""),
        ("load at which the plate moves [N]", "120", f(st["threshold_force_N"], ".2f"), "friction taken out"),
        ("deflection at 130 N [mm]", "39 (measured), 38.4 (model)", f(t2.get(130.0, {}).get("measured_mm"), ".2f"),
         "mean of loading and unloading"),
        ("deflection at 140 N [mm]", "75 (measured), 76.9 (model)", f(t2.get(140.0, {}).get("measured_mm"), ".2f"), ""),
    ]
    if d:
        rows += [
            ("first three periods [s]", "0.474, 0.470, 0.472", ", ".join(f"{p:.4f}" for p in d["periods_s"]), ""),
            ("decay below 1 mm [s]", "2.7 (test), 2.54 (their model)",
             f"{d['decay_time_measured_s']:.2f} (test), {d['baseline']['decay_time_s']:.2f} (linear viscous), "
             f"{d['selected']['decay_time_s']:.2f} (selected)", "the published form cannot decay like the test"),
            ("equivalent mass [kg]", "8.914 (weighed)", f(d["equivalent_mass_kg"], ".3f"),
             "what the stiffness and frequency imply"),
        ]
    rows += [
        ("mean contact force [N]", "≈134, rising", f"{df.contact_force_mean_N.min():.1f}–{df.contact_force_mean_N.max():.1f}",
         "flat section"),
        ("contact force std at 140 km/h [N]", "117", f(at(140, "contact_force_std_N"), ".1f"), ""),
        ("losses of contact at 120 / 140 km/h", "1 / 9",
         f"{f(at(120, 'loss_of_contact_count'), '.0f')} / {f(at(140, 'loss_of_contact_count'), '.0f')}", "flat section"),
        ("plate acceleration at 140 km/h [m/s²]", "≈200", f(at(140, "plate_acceleration_max_m_s2"), ".0f"), ""),
        ("recommended speed [km/h]", "120", f(sim["recommended_speed_kmh"], "g") if sim["recommended_speed_kmh"] else "none",
         "ramp geometry assumed (not given in the paper)"),
    ]
    if mc:
        rows.append(("speed interval [km/h]", "—", f"{mc['interval_kmh'][0]:g}–{mc['interval_kmh'][1]:g}",
                     f"{mc['draws']} Monte Carlo draws"))
    return rows


def build_report(run: Runner, camp: Campaign, sims, mc):
    """Collect what the report shows from the output folder and render ``report.html``."""
    import pandas as pd

    from .identify.dynamic import fit_trajectory
    from .report import figures as F
    from .report.html import render_report

    ident = read_json(run.out / "identification.json")
    cam = read_json(run.out / "camera.json")
    st = ident["static"]
    for row in st.get("table2", []):
        pap = PAPER_TABLE2.get(round(row["load_N"], 3))
        if pap:
            row["paper_simulated_mm"], row["paper_difference_mm"] = pap
    figs = {}
    tracks = {}
    for rec in camp.dynamic:
        tracks[rec.name] = pd.read_csv(run.out / "tracks" / f"{Path(rec.video).stem}.csv")
    if camp.dynamic:
        rec = camp.dynamic[0]
        tr = tracks[rec.name]
        img = _first_frame(rec.video)
        ok = tr.dropna(subset=["u_px"])
        if img is not None and not ok.empty and int(ok.frame.iloc[0]) == 0:
            figs["marker"] = F.marker_frame(img, float(ok.u_px.iloc[0]), float(ok.v_px.iloc[0]),
                                            f"{Path(rec.video).name}, frame 0")
    recs = []
    stop = st["stop_height_mm"]
    for i, (rec, dd) in enumerate(zip(camp.dynamic, ident["dynamic"])):
        tr = tracks[rec.name]
        good = tr.quality >= 0.5
        t = tr.time_s[good].to_numpy()
        d = stop - tr.y_mm[good].to_numpy()
        recs.append((rec.name, t, d, dd["load_change_time_s"]))
        curves = []
        for label, key in (("baseline: linear viscous", "baseline"), ("selected: " + ", ".join(dd["selected"]["effects"]), "selected")):
            if "start_deflection_mm" in dd[key]:
                curves.append((label, fit_trajectory(dd[key], st, rec.load_after, t) * 1e3))
        figs[f"decay_{i}"] = F.free_decay(t, d, curves, dd["load_change_time_s"])
    if recs:
        figs["displacement"] = F.displacement(recs)
    paper_pts = None
    if abs(camp.rig.pivot_to_plate - 0.428) < 1e-6:
        paper_pts = [(130.0, 39.0), (140.0, 75.0)]
    figs["static"] = F.static_points(st["points"], st["plate_stiffness_N_per_m"], st["threshold_force_N"],
                                     st["friction_force_N"], st.get("cubic_stiffness_N_per_m3", 0.0), paper_pts)
    paper = {"std": [(140, 117.0)], "loss": [(120, 1), (140, 9)], "plate": [(140, 200.0)]}
    figs["sweep"] = F.sweep_figures([(label, df) for label, _, df in sims], paper)
    sel_sim, sel_df = sims[0][1], sims[0][2]
    speeds = []
    if sel_sim["recommended_speed_kmh"] is not None:
        speeds.append(sel_sim["recommended_speed_kmh"])
    if sel_sim["first_failing_speed_kmh"] is not None:
        speeds.append(sel_sim["first_failing_speed_kmh"])
    hist = []
    for v in speeds:
        p = run.out / "runs" / f"{v:g}.csv"
        if p.is_file():
            r = pd.read_csv(p)
            hist.append((f"{v:g} km/h", r.x_contact_m.to_numpy(), r.contact_force_N.to_numpy()))
    if hist:
        figs["history"] = F.contact_history(hist, sel_sim["flat_section_m"])
    if mc:
        vals = [s["recommended_speed_kmh"] or 0.0 for s in mc["samples"]]
        figs["montecarlo"] = F.monte_carlo_histogram(vals, sel_df.speed_kmh.tolist(), mc["nominal"]["recommended_speed_kmh"],
                                                     mc["interval_kmh"])
    html = render_report({
        "title": f"shoerig report — {camp.name}",
        "subtitle": f"campaign {camp.folder}; generated {time.strftime('%Y-%m-%d %H:%M')}",
        "identification": ident, "camera": cam, "sims": sims, "montecarlo": mc, "figures": figs,
        "paper_rows": _paper_rows(ident, sims, mc),
        "log": (run.out / "run.log").read_text(encoding="utf-8").splitlines()[-200:],
        "versions": f"shoerig {__version__}, Python {platform.python_version()}, numpy {np.__version__}",
    })
    with atomic_path(run.out / "report.html") as tmp:
        tmp.write_text(html, encoding="utf-8")
    return run.out / "report.html"


def run_campaign(campaign, scenario, out, *, mc_draws: int = 16, seed: int = 0, workers=None, scheduler=None,
                 progress: bool = False, quiet: bool = False):
    """The whole chain (CONTRACT §2 ``run``). Returns the report's path and the results.

    Parameters
    ----------
    campaign : path
        Campaign folder or its campaign.toml.
    scenario : path or preset name
    out : path
        Output folder (created; finished steps in it are reused).
    mc_draws, seed : int
        Monte Carlo draws and seed (0 draws: no Monte Carlo).
    workers : int
        Local processes (default one per core).
    scheduler : str
        Dask scheduler address (``tcp://host:port``) for the Monte Carlo.
    """
    import pandas as pd

    from .sim.scenario import load_scenario, shoegear_from_identification

    camp = load_campaign(campaign)
    scn = load_scenario(scenario)  # both validated before any work
    if mc_draws < 0:
        raise ShoerigInputError("--mc: the number of draws cannot be negative")
    run = Runner(out, quiet=quiet)
    t0 = time.perf_counter()
    run.log(f"shoerig {__version__} run: campaign {camp.folder}, scenario {scn.source} -> {run.out}")
    _identify_step(run, camp, progress)
    ident = read_json(run.out / "identification.json")
    if not ident.get("dynamic"):
        raise ShoerigInputError(f"{camp.folder}: no dynamic record: the shoe's mass and damping come from one")
    sel = scn.with_shoe(shoegear_from_identification(ident, scn.shoe, "selected", source="identification.json"),
                        "identification.json (selected model)")
    base = scn.with_shoe(shoegear_from_identification(ident, scn.shoe, "baseline", source="identification.json"),
                         "identification.json (baseline: linear viscous)")
    sims = []
    for s, sub, label in ((sel, "", "identified shoe (selected model)"),
                          (base, "baseline", "published linear viscous shoe (baseline)")):
        res = _simulate_step(run, s, sub, label, workers, progress)
        df = pd.read_csv((run.out / sub if sub else run.out) / "sweep.csv")
        sims.append((label, res, df))
    mc = _montecarlo_step(run, sel, ident, mc_draws, seed, workers, scheduler, progress)
    path = build_report(run, camp, sims, mc)
    run.log(f"report: {path} ({path.stat().st_size / 1e6:.1f} MB); whole run {time.perf_counter() - t0:.1f} s")
    return path, {"identification": ident, "sims": sims, "montecarlo": mc}

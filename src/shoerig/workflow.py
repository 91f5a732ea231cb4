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
import platform
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from . import __version__
from . import paper as P
from .campaign import Campaign, load_campaign
from .errors import ShoerigInputError
from .io import (append_line, file_digest, file_signatures, output_dir, read_first_frame, read_json_if_valid, read_identification, read_json, read_simulation, write_identification,
                 write_json, write_simulation, write_text)
from .pipeline import MIN_QUALITY, track_names
from .results import Identification, MonteCarlo, Simulation

__all__ = ["run_campaign", "Runner"]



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
        append_line(self.out / "run.log", line)
        if not self.quiet:
            print(msg, flush=True)

    def done(self, step, fingerprint, outputs) -> bool:
        data = read_json_if_valid(self.state / f"{step}.json")
        if data is None:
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
    files = [*camp.camera.calibration_images, camp.camera.plane_image] if camp.camera is not None else []
    for r in (*camp.static, *camp.dynamic):
        files.append(r.video if r.video is not None else r.track)
        if getattr(r, "timestamps", None):
            files.append(r.timestamps)
    return _hash({"toml": file_digest(Path(camp.folder) / "campaign.toml"),
                  "files": file_signatures(files, camp.folder), "version": __version__})


def _identify_step(run: Runner, camp: Campaign, progress: bool) -> Identification:
    from .pipeline import identify_campaign

    fp = campaign_fingerprint(camp)
    outs = ["identification.json", "camera.json", "tracks"]
    if run.done("identify", fp, outs):
        run.log("identify: inputs unchanged, reusing identification.json, camera.json, tracks/")
        return read_identification(run.out)
    run.forget("identify")
    t0 = time.perf_counter()
    run.log(f"identify: calibrating and tracking {len(camp.static)} static and {len(camp.dynamic)} dynamic records")
    ident = identify_campaign(camp, progress=progress)
    write_identification(run.out, ident)
    dt = time.perf_counter() - t0
    st = ident.static
    run.log(f"identify: done in {dt:.1f} s: k {st['plate_stiffness_N_per_m']:.2f} N/m, F0 {st['threshold_force_N']:.3f} N, "
            f"friction {st['friction_force_N']:.4f} N; RMS reprojection {ident.camera['rms_reprojection_px']:.3f} px")
    for d in ident.dynamic:
        run.log(f"identify: {d['name']}: selected {', '.join(d['selected']['effects'])}, residual "
                f"{d['gain']['rms_residual_ratio']:.0f}x smaller than the linear viscous model")
    run.finish("identify", fp, outs, dt)
    return ident


def _simulate_step(run: Runner, scn, sub: str, label: str, workers, progress) -> Simulation:
    from .pipeline import simulate_scenario

    fp = _hash({"scenario": scn.to_dict(), "shoe": asdict(scn.shoe), "version": __version__})
    folder = run.out / sub if sub else run.out
    rel = f"{sub}/" if sub else ""
    outs = [f"{rel}sweep.csv", f"{rel}simulation.json", f"{rel}runs"]
    step = f"simulate_{sub or 'selected'}"
    if run.done(step, fp, outs):
        run.log(f"simulate ({label}): unchanged, reusing {rel}sweep.csv")
        return read_simulation(folder, label)
    run.forget(step)
    run.log(f"simulate ({label}): {len(scn.run.speeds_kmh)} speeds, {scn.run.method}, shoe from {scn.shoe_source}")
    sim = simulate_scenario(scn, label=label, workers=workers, progress=progress, refine=None if not sub else False)
    write_simulation(folder, sim)
    res = sim.data
    seconds = res["wall_time_s"] + res.get("refine_wall_time_s", 0.0)
    refined = (f" (grid {res['wall_time_s']:.1f} s, refinement {res['refine_wall_time_s']:.1f} s: "
               f"{res['refine_evaluations']} passes; limit {res['speed_limit_kmh']} km/h)"
               if "refine_wall_time_s" in res else "")
    run.log(f"simulate ({label}): done in {seconds:.1f} s{refined}; recommended "
            f"{res['recommended_speed_kmh']} km/h" + (f", first failure {res['first_failing_speed_kmh']} km/h: "
                                                      f"{res['failure']}" if res["first_failing_speed_kmh"] else ""))
    run.finish(step, fp, outs, seconds)
    return sim


def _montecarlo_step(run: Runner, scn, ident: Identification, draws, seed, workers, scheduler,
                     progress) -> MonteCarlo | None:
    from .sim.montecarlo import monte_carlo, uncertain_parameters

    params = uncertain_parameters(ident.to_json(), scn.shoe)
    if (not params and scn.uncertainty is None) or draws <= 0:
        run.log("monte carlo: skipped (no standard errors, or --mc 0)")
        return None
    fp = _hash({"scenario": scn.to_dict(), "shoe": asdict(scn.shoe), "params": params, "draws": draws,
                "seed": seed, "version": __version__})
    outs = ["montecarlo.json"]
    if run.done("montecarlo", fp, outs):
        run.log("monte carlo: unchanged, reusing montecarlo.json")
        return MonteCarlo.from_json(read_json(run.out / "montecarlo.json"))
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
    return MonteCarlo(mc)


#: what the virtual rig's ``paper`` preset was built from (rig/virtual.py ``_paper_shoe``/``_paper_config``):
#: agreement with these paper numbers is by construction, not validation
PRESET_INPUTS = (f"spring stiffness {P.SPRING_STIFFNESS_N_PER_M:g} N/m (→ plate 260.6 N/m via the lever), threshold "
                 f"{P.THRESHOLD_FORCE_N:g} N, the measured periods {'/'.join(map(str, P.PERIODS_S))} s (→ equivalent "
                 f"mass 1.47 kg), the weighed mass {P.WEIGHED_MASS_KG} kg, and dry "
                 "friction 0.38 N with viscous damping 0.12 N·s/m chosen so the plate settles within 1 mm in "
                 "about 2.7 s, as measured")
#: the working-height convention, as the report states it (README, `shoerig simulate`)
WORKING_HEIGHT = ("Working height: the shoe's base is carried at the height where the plate, on a rigid flat "
                  "rail, presses the nominal {force:g} N into the contact penalty (the penalty's own penetration "
                  "counted): working deflection {d:.1f} mm below the stop. The verdict moves with this convention "
                  "(see benchmarks/RESULTS.md); the Monte Carlo draws it where the scenario's [uncertainty] says so.")
_BUILT = "by construction: the preset was made from it"
_PRED = "prediction"


def _paper_rows(ident: Identification, sims: list, mc: MonteCarlo | None, virtual: bool):
    """(quantity, paper, shoerig, how to read it) rows; for a virtual campaign the rows its preset was
    built from say so."""
    st = ident.static
    d = ident.dynamic[0] if ident.dynamic else None
    t2 = {round(r["load_N"], 3): r for r in st.get("table2", [])}
    sim, df = sims[0].data, sims[0].sweep

    def at(v, col):
        row = df[df.speed_kmh == v]
        return None if row.empty else float(row[col].iloc[0])

    def f(x, fmt):
        return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, fmt)

    built = _BUILT if virtual else "measured here"
    rows = [
        ("spring stiffness [N/m]", f"{P.SPRING_STIFFNESS_N_PER_M:g} (fitted)", f(st["spring_stiffness_N_per_m"], ".0f"), built),
        ("plate stiffness [N/m]", "260.6 (implied)", f(st["plate_stiffness_N_per_m"], ".2f"), built),
        ("load at which the plate moves [N]", f"{P.THRESHOLD_FORCE_N:g}", f(st["threshold_force_N"], ".2f"), built),
        ("deflection at 130 N [mm]", f"{P.DEFLECTION_MEASURED_MM[130.0]:g} (measured), {P.TABLE2_SIMULATED[130.0][0]:g} (model)", f(t2.get(130.0, {}).get("measured_mm"), ".2f"),
         (built + " (k and F0)") if virtual else "mean of loading and unloading"),
        ("deflection at 140 N [mm]", f"{P.DEFLECTION_MEASURED_MM[140.0]:g} (measured), {P.TABLE2_SIMULATED[140.0][0]:g} (model)", f(t2.get(140.0, {}).get("measured_mm"), ".2f"),
         (built + " (k and F0)") if virtual else ""),
    ]
    if d:
        rows += [
            ("first three periods [s]", ", ".join(f"{x:.3f}" for x in P.PERIODS_S), ", ".join(f"{p:.4f}" for p in d["periods_s"]), built),
            ("decay below 1 mm [s]", f"{P.DECAY_TIME_S:g} (test), {P.PUBLISHED_DECAY_TIME_S:g} (their model)",
             f"{d['decay_time_measured_s']:.2f} (test), {d['baseline']['decay_time_s']:.2f} (linear viscous), "
             f"{d['selected']['decay_time_s']:.2f} (selected)",
             (built + "; the linear viscous fit's decay is a finding") if virtual else
             "the published form cannot decay like the test"),
            ("equivalent mass [kg]", f"{P.WEIGHED_MASS_KG} (weighed)", f(d["equivalent_mass_kg"], ".3f"),
             built if virtual else "what the stiffness and frequency imply"),
        ]
    rows += [
        ("mean contact force [N]", "≈134, rising", f"{df.contact_force_mean_N.min():.1f}–{df.contact_force_mean_N.max():.1f}",
         _PRED + ", flat section"),
        ("contact force std at 140 km/h [N]", "117", f(at(140, "contact_force_std_N"), ".1f"), _PRED),
        ("losses of contact at 120 / 140 km/h", "1 / 9",
         f"{f(at(120, 'loss_of_contact_count'), '.0f')} / {f(at(140, 'loss_of_contact_count'), '.0f')}",
         _PRED + ", flat section"),
        ("plate acceleration at 140 km/h [m/s²]", "≈200", f(at(140, "plate_acceleration_max_m_s2"), ".0f"), _PRED),
        ("recommended speed [km/h]", f"{P.SWEEP['recommended_speed_kmh']:g}", f(sim["recommended_speed_kmh"], "g") if sim["recommended_speed_kmh"] else "none",
         _PRED + "; ramp geometry assumed (not given in the paper)"),
    ]
    if mc:
        rows.append(("speed interval [km/h]", "—", f"{mc.data['interval_kmh'][0]:g}–{mc.data['interval_kmh'][1]:g}",
                     f"{mc.data['draws']} Monte Carlo draws"))
    return rows


def build_report(run: Runner, camp: Campaign, ident: Identification, sims: list, mc: MonteCarlo | None):
    """Render ``report.html`` from the step results (nothing is re-read from the output folder)."""
    from .identify.dynamic import fit_trajectory
    from .report import figures as F
    from .report.html import render_report

    st = ident.static
    paper = ident.provenance.paper_rig
    if paper:
        for row in st.get("table2", []):
            pap = P.TABLE2_SIMULATED.get(round(row["load_N"], 3))
            if pap:
                row["paper_simulated_mm"], row["paper_difference_mm"] = pap
    figs = {}
    names = track_names(camp)
    # (an identification written before track_names kept a source's file stem)
    tracks = {rec.name: ident.tracks.get(names["dynamic", rec.name],
                                         ident.tracks.get(Path(rec.video or rec.track).stem))
              for rec in camp.dynamic}
    missing = [name for name, tr in tracks.items() if tr is None]
    if missing:
        raise ShoerigInputError(f"the identification has no track table (tracks/*.csv) for {', '.join(missing)}: "
                                "run shoerig identify again")
    if camp.dynamic:
        rec = camp.dynamic[0]
        tr = tracks[rec.name]
        img = read_first_frame(rec.video) if rec.video is not None else None
        ok = tr.dropna(subset=["u_px"]) if "u_px" in tr else tr.iloc[:0]
        if img is not None and not ok.empty and int(ok.frame.iloc[0]) == 0:
            figs["marker"] = F.marker_frame(img, float(ok.u_px.iloc[0]), float(ok.v_px.iloc[0]),
                                            f"{Path(rec.video).name}, frame 0")
    recs = []
    stop = st["stop_height_mm"]
    for i, (rec, dd) in enumerate(zip(camp.dynamic, ident.dynamic)):
        tr = tracks[rec.name]
        good = tr.quality >= MIN_QUALITY
        t = tr.time_s[good].to_numpy()
        d = stop - tr.y_mm[good].to_numpy()
        recs.append((rec.name, t, d, dd["load_change_time_s"]))
        curves = []
        for label, key in (("baseline: linear viscous", "baseline"), ("selected: " + ", ".join(dd["selected"]["effects"]), "selected")):
            if "start_deflection_mm" in dd[key]:
                curves.append((label, fit_trajectory(dd[key], st, rec.load_after, t) * 1e3))
        figs[f"decay_{i}"] = F.free_decay(t, d, curves, dd["load_change_time_s"])
        res = dd.get("residual")
        if res:
            figs[f"residual_{i}"] = F.residual(res["time_s"], res["residual_mm"],
                                               (dd.get("error_model") or {}).get("frame_noise_mm"),
                                               "unexplained" in dd["selected"]["effects"])
    if recs:
        figs["displacement"] = F.displacement(recs)
    paper_pts = sorted(P.DEFLECTION_MEASURED_MM.items()) if paper else None
    figs["static"] = F.static_points(st["points"], st["plate_stiffness_N_per_m"], st["threshold_force_N"],
                                     st["friction_force_N"], st.get("cubic_stiffness_N_per_m3", 0.0), paper_pts)
    paper_sweep = P.SWEEP_POINTS if paper else None
    figs["sweep"] = F.sweep_figures([(s.label, s.sweep) for s in sims], paper_sweep)
    sel = sims[0]
    hist = []
    for v in (sel.data["recommended_speed_kmh"], sel.data["first_failing_speed_kmh"]):
        if v is not None and float(v) in sel.runs:
            r = sel.runs[float(v)]
            hist.append((f"{v:g} km/h", r.x_contact_m.to_numpy(), r.contact_force_N.to_numpy()))
    if hist:
        figs["history"] = F.contact_history(hist, sel.data["flat_section_m"])
    if "margin_curve" in sel.data:
        figs["margin"] = F.margin_against_speed(sel.data["margin_curve"], sel.data["pass_bands_kmh"],
                                                sel.data["speed_limit_kmh"], sel.data["lowest_failing_speed_kmh"])
    if mc and "sobol" in mc.data:
        m = mc.data
        figs["limit_distribution"] = F.limit_distribution(
            [s["speed_limit_kmh"] for s in m["samples"]], m["speed_limit_median_kmh"], m["speed_limit_interval_kmh"],
            m["robust_limit_kmh"], m["nominal"]["speed_limit_kmh"], m["settings"]["limit_tolerance_kmh"])
        if m["sobol"]["indices"]:
            figs["sobol"] = F.sobol_bars(m["sobol"]["indices"])
    elif mc:
        m = mc.data
        vals = [s["recommended_speed_kmh"] or 0.0 for s in m["samples"]]
        figs["montecarlo"] = F.monte_carlo_histogram(vals, sel.sweep.speed_kmh.tolist(),
                                                     m["nominal"]["recommended_speed_kmh"], m["interval_kmh"])
    virtual = ident.provenance.kind == "virtual"
    return render_report({
        "title": f"shoerig report — {camp.name}",
        "subtitle": f"campaign {camp.folder}; generated {time.strftime('%Y-%m-%d %H:%M')}",
        "identification": ident.to_json(), "camera": ident.camera, "figures": figs,
        "sims": [(s.label, s.data, s.sweep) for s in sims], "montecarlo": mc.data if mc else None,
        "provenance": ident.provenance.to_json(),
        "truth_rows": ident.truth_table(), "effects_rows": ident.effects_table(),
        "paper_rows": _paper_rows(ident, sims, mc, virtual) if paper else None,
        "preset_inputs": PRESET_INPUTS if (paper and virtual) else None,
        "working_height": WORKING_HEIGHT.format(force=sel.data["scenario"]["shoegear"]["nominal_contact_force_N"],
                                                d=sel.data["working_deflection_mm"]),
        "log": run.lines[-200:],
        "versions": f"shoerig {__version__}, Python {platform.python_version()}, numpy {np.__version__}",
    })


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

    Returns
    -------
    path : Path
        ``report.html``.
    results : dict
        ``identification`` (Identification), ``sims`` (list of Simulation:
        selected model, then baseline), ``montecarlo`` (MonteCarlo or None).
    """
    from .api import scenario_with_shoe

    camp = load_campaign(campaign)
    scn = scenario_with_shoe(scenario)  # both validated before any work
    if mc_draws < 0:
        raise ShoerigInputError("--mc: the number of draws cannot be negative")
    output_dir(out)
    run = Runner(out, quiet=quiet)
    t0 = time.perf_counter()
    run.log(f"shoerig {__version__} run: campaign {camp.folder}, scenario {scn.source} -> {run.out}")
    ident = _identify_step(run, camp, progress)
    if not ident.dynamic:
        raise ShoerigInputError(f"{camp.folder}: no dynamic record: the shoe's mass and damping come from one")
    sims = []
    for model, sub, label in (("selected", "", "identified shoe (selected model)"),
                              ("baseline", "baseline", "published linear viscous shoe (baseline)")):
        sims.append(_simulate_step(run, scenario_with_shoe(scn, ident, model=model), sub, label, workers, progress))
    mc = _montecarlo_step(run, scenario_with_shoe(scn, ident), ident, mc_draws, seed, workers, scheduler, progress)
    html = build_report(run, camp, ident, sims, mc)
    path = write_text(run.out / "report.html", html)
    run.log(f"report: {path} ({path.stat().st_size / 1e6:.1f} MB); whole run {time.perf_counter() - t0:.1f} s")
    return path, {"identification": ident, "sims": sims, "montecarlo": mc}

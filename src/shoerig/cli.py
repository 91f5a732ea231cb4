"""The ``shoerig`` command line (CONTRACT §2).

Exit status: 0 on success, 2 on bad input (one message on stderr, no
traceback), 1 on an internal failure.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from . import __version__
from .errors import ShoerigInputError



def _parse_effects(text):
    if text is None:
        return None
    items = [e.strip() for e in text.split(",") if e.strip()]
    return [] if items == ["none"] else items


def cmd_virtual_rig(args) -> int:
    from .rig.virtual import draw_config, make_campaign, preset

    if args.effects is not None:
        if args.preset not in (None, "random"):
            raise ShoerigInputError("--effects draws a random rig; it cannot be combined with --preset "
                                    f"{args.preset!r}")
        cfg = draw_config(args.seed, _parse_effects(args.effects))
    else:
        cfg = preset(args.preset or "paper", args.seed)
    if args.format:
        cfg = cfg.with_(video_format=args.format)
    if getattr(args, "look", None) not in (None, "paper"):
        from .rig.looks import look_by_name

        cfg = cfg.with_(look=look_by_name(args.look, args.seed))
    t0 = time.perf_counter()
    truth = make_campaign(cfg, args.dir, overwrite=args.force, progress=not args.quiet)
    dt = time.perf_counter() - t0
    sg = truth["shoegear"]
    print(f"wrote {args.dir}: {len(truth['static'])} static and {len(truth['dynamic'])} dynamic records "
          f"in {dt:.1f} s")
    print(f"  effects: {', '.join(truth['effects']) or 'none'}; plate stiffness "
          f"{sg['plate_stiffness_N_per_m']:.1f} N/m, threshold {sg['threshold_force_N']:.1f} N, "
          f"friction {sg['friction_force_N']:.3f} N (truth in truth.json)")
    return 0


def _roi(text):
    if text is None:
        return None
    try:
        v = [int(x) for x in text.split(",")]
    except ValueError:
        v = []
    if len(v) != 4 or v[2] <= 0 or v[3] <= 0 or min(v) < 0:
        raise ShoerigInputError(f"--roi: expected x,y,w,h in whole pixels, got {text!r}")
    return tuple(v)


def cmd_calibrate(args) -> int:
    from .api import calibrate
    from .io import output_file, write_json
    from .vision.calibration import calibration_to_json

    out = output_file(args.out)
    cal = calibrate(args.campaign)  # before filming: [camera] is enough
    write_json(out, calibration_to_json(cal))
    used = sum(1 for p in cal.per_image if p["used"])
    print(f"wrote {args.out}: {used}/{len(cal.per_image)} images used, RMS reprojection "
          f"{cal.rms_reprojection_px:.3f} px, plane board {cal.plane_rms_px:.3f} px, "
          f"{cal.mm_per_px:.4f} mm/px at the plate")
    for p in cal.per_image:
        if not p["used"]:
            print(f"  rejected {p['file']}: {p['reason']}")
    return 0


def cmd_track(args) -> int:
    from .io import output_file, read_json, write_track_csv
    from .pipeline import track_video
    from .vision.calibration import calibration_from_json

    cal = calibration_from_json(read_json(args.camera), str(args.camera)) if args.camera else None
    if cal is None and args.roi is None and args.target == "any":
        raise ShoerigInputError("--target any needs --roi: which target?")
    src = Path(args.video)
    out = output_file(args.out or f"{src.name if src.is_dir() else src.stem}_track.csv")
    res = track_video(args.video, cal, timestamps=args.timestamps, roi=_roi(args.roi),
                      progress=not args.quiet, shape=args.target, polarity=args.polarity)
    df = res.to_pandas()
    if cal is None:  # no calibration: image positions only
        print("shoerig: no --camera: positions are in pixels (u_px, v_px); x_mm, y_mm left empty",
              file=sys.stderr)
        df["x_mm"] = np.nan
        df["y_mm"] = np.nan
        df["u_px"], df["v_px"] = res.x, res.y
    write_track_csv(out, df)
    found = int(np.isfinite(res.x).sum())
    print(f"wrote {out}: marker found in {found}/{len(res.frame)} frames")
    return 0


def cmd_identify(args) -> int:
    from .api import identify, load_campaign
    from .io import output_dir, write_identification

    camp = load_campaign(args.campaign)
    out = output_dir(args.out)  # an unusable --out is refused before any work
    t0 = time.perf_counter()
    ident = identify(camp, progress=not args.quiet)
    path = write_identification(out, ident)
    st = ident.static
    print(f"wrote {path} in {time.perf_counter() - t0:.1f} s")
    print(f"  static: plate stiffness {st['plate_stiffness_N_per_m']:.1f} N/m (spring "
          f"{st['spring_stiffness_N_per_m']:.0f} N/m), threshold {st['threshold_force_N']:.2f} N, "
          f"friction {st['friction_force_N']:.3f} N")
    for d in ident.dynamic:
        print(f"  {d['name']}: {d['oscillation_frequency_Hz']:.3f} Hz, settles in {d['decay_time_measured_s']:.2f} s; "
              f"baseline predicts {d['baseline']['decay_time_s']:.2f} s; selected: {', '.join(d['selected']['effects'])} "
              f"({d['gain']['rms_residual_ratio']:.1f}x smaller residual)")
    return 0


def cmd_simulate(args) -> int:
    from .api import scenario_with_shoe, simulate
    from .io import output_dir, write_simulation

    if args.workers is not None and args.workers < 1:
        raise ShoerigInputError("--workers: at least 1")
    scn = scenario_with_shoe(args.scenario, args.identified, model=args.model)
    out = output_dir(args.out)
    sim = simulate(scn, workers=args.workers, progress=not args.quiet)
    write_simulation(out, sim)
    res, df = sim.data, sim.sweep
    print(f"wrote {out / 'sweep.csv'}, {out / 'simulation.json'} and {len(scn.run.speeds_kmh)} runs in "
          f"{res['wall_time_s']:.1f} s ({res['simulated_time_s'] / res['wall_time_s']:.2f} s simulated per s)")
    print(f"  shoe: {scn.shoe_source}; working deflection {res['working_deflection_mm']:.1f} mm")
    for _, r in df.iterrows():
        print(f"  {r.speed_kmh:5.0f} km/h: contact force {r.contact_force_mean_N:6.1f} ± {r.contact_force_std_N:5.1f} N "
              f"(min {r.contact_force_min_N:5.1f}, max {r.contact_force_max_N:5.1f}), {int(r.loss_of_contact_count)} "
              f"loss(es) of contact, plate {r.plate_acceleration_max_m_s2:5.1f} m/s²  "
              f"{'pass' if r.passes_criterion else 'FAIL'}")
    rec = res["recommended_speed_kmh"]
    if rec is None:
        print(f"  no speed of the sweep passes: at {res['first_failing_speed_kmh']:g} km/h {res['failure']}")
    else:
        tail = (f"; at {res['first_failing_speed_kmh']:g} km/h {res['failure']}" if res["first_failing_speed_kmh"]
                else " (every speed passes)")
        print(f"  recommended speed: {rec:g} km/h{tail}")
    if "pass_bands_kmh" in res:
        bands = ", ".join(f"{a:g}-{b:g}" for a, b in res["pass_bands_kmh"]) or "none"
        print(f"  refined to {res['refine_tolerance_kmh']:g} km/h: limit {res['speed_limit_kmh']} km/h, lowest failing "
              f"speed {res['lowest_failing_speed_kmh']} km/h; pass bands [km/h]: {bands}")
    return 0


def _print_summary(res, path):
    ident = res["identification"]
    from . import paper as P

    paper = ident.provenance.paper_rig
    st = ident.static
    print(f"  data:    {ident.provenance.description}")
    print(f"  static:  plate stiffness {st['plate_stiffness_N_per_m']:.1f} N/m (spring {st['spring_stiffness_N_per_m']:.0f} N/m"
          f"{f', paper {P.SPRING_STIFFNESS_N_PER_M:g}' if paper else ''}), threshold {st['threshold_force_N']:.2f} N"
          f"{f' (paper {P.THRESHOLD_FORCE_N:g})' if paper else ''}, "
          f"friction {st['friction_force_N']:.3f} N")
    for d in ident.dynamic:
        print(f"  dynamic: {d['name']}: {d['oscillation_frequency_Hz']:.3f} Hz, settles in {d['decay_time_measured_s']:.2f} s "
              f"{f'(paper {P.DECAY_TIME_S:g} s)' if paper else ''}; linear viscous model predicts {d['baseline']['decay_time_s']:.2f} s, "
              f"selected {', '.join(d['selected']['effects'])} {d['selected']['decay_time_s']:.2f} s "
              f"({d['gain']['rms_residual_ratio']:.0f}x smaller residual)")
    for sim in res["sims"]:
        d = sim.data
        lim = d.get("speed_limit_kmh", d["recommended_speed_kmh"])
        low = d.get("lowest_failing_speed_kmh", d["first_failing_speed_kmh"])
        bands = ", ".join(f"{a:.1f}-{b:.1f}" for a, b in d.get("pass_bands_kmh", []))
        why = f": {d['failure']}" if d.get("failure") and low == d["first_failing_speed_kmh"] else ""
        print(f"  rail:    {sim.label}: limit {'none' if lim is None else f'{lim:.1f} km/h'}"
              + (f" (lowest failing speed {low:.1f} km/h{why})" if low is not None else "")
              + (f"; pass bands {bands} km/h" if bands else ""))
    mc = res["montecarlo"]
    if mc:
        m = mc.data
        if "speed_limit_median_kmh" in m:
            lo, hi = m["speed_limit_interval_kmh"]
            print(f"  speed limit over the stated assumptions ({m['draws']} draws): median "
                  f"{m['speed_limit_median_kmh']:.1f} km/h, {m['level'] * 100:.0f} % interval {lo:.1f}-{hi:.1f} km/h; "
                  f"robust limit {m['robust_speed_limit_kmh']:.1f} km/h")
        else:
            print(f"  speed limit: {m['recommended_speed_kmh']:g} km/h, {m['level'] * 100:.0f} % interval "
                  f"{m['interval_kmh'][0]:g}-{m['interval_kmh'][1]:g} km/h over {m['draws']} draws")
    print(f"  report: {path}")


def cmd_run(args) -> int:
    from .workflow import run_campaign

    if args.workers is not None and args.workers < 1:
        raise ShoerigInputError("--workers: at least 1")
    t0 = time.perf_counter()
    path, res = run_campaign(args.campaign, args.scenario, args.out, mc_draws=args.mc, seed=args.seed,
                             workers=args.workers, scheduler=args.scheduler, progress=not args.quiet,
                             quiet=args.quiet)
    print(f"shoerig run done in {time.perf_counter() - t0:.1f} s")
    _print_summary(res, path)
    return 0


def _warm_sim_kernels():  # pragma: no cover - runs in a child process
    from .sim.passage import warm_up
    from .shoegear import Shoegear, free_response

    from .identify.trf import trf_record

    t = np.linspace(0.0, 1.0, 11)
    d = free_response(Shoegear(1.0, 100.0, 10.0, viscous_damping=1.0, coulomb_friction=0.5), 20.0, 0.0, 0.0, t)
    # the record fits' compiled least squares (~20 s to compile)
    trf_record([10.0, 0.0, 0.0, 1.0], [8.0, -0.05, -1.0, 0.0], [12.0, 0.05, 1.0, 5.0], [10.0, 1e-3, 1e-3, 1.0],
               codes=[1], k=100.0, F0=10.0, k3=0.0, fixed_fb=-1.0, d_start=0.0, load=20.0, t=t, d=d, spp=200.0,
               diff_step=1e-5, max_nfev=5, xtol=1e-9, ftol=1e-9)
    warm_up()


def _warm_vision_kernels():  # pragma: no cover - runs in a child process
    from .rig.looks import Look, render_look_frames
    from .vision.track import track_frames

    # the tracker's compiled bar-profile fits (a look with clipped paint compiles the rest when met)
    frames, maps, _ = render_look_frames(Look(name="warm-up"), [0.0, 0.002, 0.004])
    track_frames(frames, maps)


def _start_warm_up():
    """Child processes that compile (or load) the Numba kernels into Numba's cache; [] if they cannot start.

    Two, so that on a fresh installation the tracker's kernels (~20 s to compile) and the
    simulators' (~10 s) compile beside each other and beside the rendering.
    """
    import multiprocessing as mp

    procs = []
    for target in (_warm_vision_kernels, _warm_sim_kernels):
        try:
            p = mp.get_context("spawn").Process(target=target, daemon=True)
            p.start()
            procs.append(p)
        except OSError:
            pass
    return procs


def cmd_demo(args) -> int:
    from .io import read_json, write_json
    from .rig.virtual import make_campaign, preset
    from .workflow import run_campaign

    out = Path(args.out)
    camp_dir = out / "campaign"
    t0 = time.perf_counter()
    mark = out / ".shoerig" / "demo_campaign.json"
    want = {"preset": "paper", "seed": args.seed, "version": __version__}
    if mark.is_file() and (camp_dir / "campaign.toml").is_file() and read_json(mark) == want:
        print(f"shoerig {__version__} demo: reusing the 'paper' virtual campaign in {camp_dir}")
    else:
        print(f"shoerig {__version__} demo: making the 'paper' virtual campaign -> {camp_dir}")
        mark.unlink(missing_ok=True)
        # on a fresh install the compiled kernels (free response, rail passage) are compiled once and
        # cached by Numba: do it on the other core while this one renders the campaign
        warm = _start_warm_up()
        truth = make_campaign(preset("paper", args.seed), camp_dir, overwrite=True, progress=not args.quiet)
        write_json(mark, want)
        for p in warm:
            p.join()
        print(f"  made in {time.perf_counter() - t0:.1f} s: {len(truth['static'])} static records, dynamic "
              f"'{truth['dynamic'][0]['name']}' (truth in {camp_dir / 'truth.json'})")
    path, res = run_campaign(camp_dir, "paper", out, mc_draws=args.mc, seed=args.seed, workers=args.workers,
                             scheduler=args.scheduler, progress=not args.quiet, quiet=args.quiet)
    print(f"demo done in {time.perf_counter() - t0:.1f} s")
    _print_summary(res, path)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="shoerig", description=__doc__.splitlines()[0])
    p.add_argument("--version", action="version", version=f"shoerig {__version__}")
    sub = p.add_subparsers(dest="verb", metavar="VERB")
    sub.required = True

    c = sub.add_parser("calibrate", help="camera intrinsics, distortion and the plate plane -> camera.json")
    c.add_argument("campaign", help="campaign folder or its campaign.toml")
    c.add_argument("--out", default="camera.json", help="output file (default: camera.json)")
    c.set_defaults(func=cmd_calibrate)

    t = sub.add_parser("track", help="marker track of one video -> track CSV")
    t.add_argument("video", help="video file or folder of frames")
    t.add_argument("--camera", default=None,
                   help="camera.json from 'shoerig calibrate' (without it: image positions in pixels only)")
    t.add_argument("--timestamps", default=None, help="frame,time_s CSV (else the file's frame rate)")
    t.add_argument("--roi", default=None, help="x,y,w,h: where to look for the marker first [px]")
    t.add_argument("--out", default=None, help="output CSV (default: <video>_track.csv)")
    t.add_argument("--target", choices=("plus", "any"), default="plus",
                   help="the painted '+' (default) or any point-symmetric target inside --roi")
    t.add_argument("--polarity", choices=("auto", "bright", "dark"), default="auto",
                   help="target lighter or darker than its surroundings (default: decided from the image; "
                        "--target any: bright)")
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.set_defaults(func=cmd_track)

    i = sub.add_parser("identify", help="calibrate, track every record, identify -> identification.json")
    i.add_argument("campaign", help="campaign folder or its campaign.toml")
    i.add_argument("--out", required=True, help="output folder")
    i.add_argument("--quiet", action="store_true", help="no progress bars")
    i.set_defaults(func=cmd_identify)

    s = sub.add_parser("simulate", help="shoegear passing along the conductor rail, per speed -> sweep.csv")
    s.add_argument("scenario", help="scenario TOML (CONTRACT §3), or a preset name: paper")
    s.add_argument("--identified", default=None, help="identification.json whose shoegear replaces [shoegear]")
    s.add_argument("--model", choices=("selected", "baseline"), default="selected",
                   help="with --identified: the model the data asks for (default) or the published linear one")
    s.add_argument("--out", required=True, help="output folder")
    s.add_argument("--workers", type=int, default=None, help="parallel processes (default: one per core)")
    s.add_argument("--quiet", action="store_true", help="no progress bar")
    s.set_defaults(func=cmd_simulate)

    def add_run_options(q):
        q.add_argument("--mc", type=int, default=16, help="Monte Carlo draws for the speed interval (default 16; 0: none)")
        q.add_argument("--seed", type=int, default=0, help="seed of the Monte Carlo (and of the demo's rig) (default 0)")
        q.add_argument("--workers", type=int, default=None, help="local processes (default: one per core)")
        q.add_argument("--scheduler", default=None, help="Dask scheduler address, tcp://host:port, for the Monte Carlo")
        q.add_argument("--quiet", action="store_true", help="no progress bars or step messages")

    r = sub.add_parser("run", help="identify, simulate with the identified shoegear, report -> report.html")
    r.add_argument("campaign", help="campaign folder or its campaign.toml")
    r.add_argument("--scenario", required=True, help="scenario TOML, or a preset name: paper")
    r.add_argument("--out", required=True, help="output folder (finished steps in it are reused)")
    add_run_options(r)
    r.set_defaults(func=cmd_run)

    d = sub.add_parser("demo", help="make the 'paper' virtual campaign and run everything on it -> report.html")
    d.add_argument("--out", default="reports/demo", help="output folder (default: reports/demo)")
    add_run_options(d)
    d.set_defaults(func=cmd_demo)

    v = sub.add_parser("virtual-rig", help="write a campaign folder from the rig simulator")
    v.add_argument("dir", help="campaign folder to create")
    v.add_argument("--preset", default=None, help="paper (default), example (short records) or random")
    v.add_argument("--seed", type=int, default=0, help="seed of every random draw (default 0)")
    v.add_argument("--effects", default=None,
                   help="comma-separated effects for a random rig, e.g. coulomb_friction,stiction "
                        "(viscous_damping, coulomb_friction, stiction, quadratic_damping, "
                        "cubic_stiffness, end_stop)")
    v.add_argument("--format", choices=("avi", "png"), default=None,
                   help="videos as MJPG AVI (default) or folders of PNG frames")
    v.add_argument("--look", choices=("paper", "random"), default="paper",
                   help="the scene's look: paper (default, as the paper's rig) or random (drawn from --seed: "
                        "marker polarity, size, tilt, paint near it, texture, lighting, noise, codec)")
    v.add_argument("--force", action="store_true", help="replace DIR if it exists")
    v.add_argument("--quiet", action="store_true", help="no progress bars")
    v.set_defaults(func=cmd_virtual_rig)
    return p


def main(argv=None) -> int:
    """Run the command line; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.verb in ("track", "identify", "run", "demo"):
        from .vision.track import keep_heap

        keep_heap()  # the tracker's per-frame temporaries stay in the heap (measured ~9x on them)
    try:
        return int(args.func(args) or 0)
    except ShoerigInputError as e:
        print(f"shoerig: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("shoerig: interrupted (nothing half-written was left behind)", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

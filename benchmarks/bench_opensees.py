"""Benchmark: shoerig's rail simulator beside a peer engine, OpenSeesPy (issue #13, item 6).

The paper scenario's rail (``presets/scenario_paper.toml``: 23.2 m, EI 7.67e5 N m², 14.5 kg/m,
six supports on 1e4 N/m springs, 0.1 m Hermite elements, Newmark average acceleration at
1e-4 s) is run by shoerig (``shoerig.sim.sweep.run_pass``) here and by OpenSees
(``peer_opensees.py``, in OpenSeesPy's own virtual environment: a benchmark, not a dependency):

A. a moving constant force of 130 N (``[shoegear] model = "constant_force"``): the rail's
   displacement at the output points 2.4 m and 11.6 m (the middle span's midspan) and under the
   load;
B. the moving oscillator: the preset's shoe (1.47 kg, 260.6 N/m, threshold 120 N, 2.73 N s/m,
   working height set for 130 N nominal contact force) on the 5e4 N/m unilateral penalty contact,
   on a flat rail (profile zero: no end ramps), so that the shoe keeps contact at these speeds in
   both codes and the comparison is of the same smooth solution (with the preset's ramps shoerig
   loses contact at 160 km/h, where a staggered coupling's error is no longer O(h²)).

shoerig's displacement under the moving load is read from output points placed at the load's
positions at about ``SAMPLES`` evenly spaced steps (each such point is under the load at that step).
For scale, the same run measures shoerig's own discretisation error: the pass again with half
the time step and with half the element length.

Run by hand (OpenSeesPy in a separate venv; the script finds its bundled BLAS/LAPACK):

    python -m venv /tmp/ops && /tmp/ops/bin/pip install openseespy numpy
    PYTHONPATH=src python benchmarks/bench_opensees.py [--opensees-python /tmp/ops/bin/python]

Results in ``results_opensees.json``.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import subprocess
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.linalg import eigh
from scipy.sparse.linalg import spsolve

from shoerig.sim.fem import build_rail, hermite_shape
from shoerig.sim.scenario import load_scenario
from shoerig.sim.sweep import run_pass

HERE = Path(__file__).resolve().parent
SPEEDS_KMH = (40, 100, 160)
SAMPLES = 100  # about this many of the load's positions are output points of shoerig's run


def opensees(py, cfg):
    """Run peer_opensees.py in the OpenSees interpreter; returns the npz contents and its wall time."""
    env = dict(os.environ)
    site = subprocess.run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          capture_output=True, text=True, check=True).stdout.strip()
    libs = glob.glob(str(Path(site) / "openseespylinux" / "lib"))
    if libs:  # the wheel bundles libblas/liblapack there but does not put them on the loader's path
        env["LD_LIBRARY_PATH"] = libs[0] + os.pathsep + env.get("LD_LIBRARY_PATH", "")
    env.pop("PYTHONPATH", None)
    with tempfile.TemporaryDirectory() as tmp:
        cj, out = Path(tmp) / "cfg.json", Path(tmp) / "out.npz"
        cj.write_text(json.dumps(cfg))
        t0 = time.perf_counter()
        p = subprocess.run([py, str(HERE / "peer_opensees.py"), str(cj), str(out)], env=env,
                           capture_output=True, text=True, check=False)
        wall = time.perf_counter() - t0
        if p.returncode:
            raise RuntimeError(f"OpenSees run failed:\n{p.stdout}\n{p.stderr}")
        z = dict(np.load(out))
    return z, wall


def rel(a, b):
    """max |a - b| / max |b|."""
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--opensees-python", default=os.environ.get("OPENSEES_PYTHON", "/tmp/ops/bin/python"))
    ap.add_argument("--speeds", type=float, nargs="*", default=SPEEDS_KMH)
    ap.add_argument("--time-step", type=float, default=None, help="override the scenario's [s]")
    ap.add_argument("--out", default=str(HERE / "results_opensees.json"))
    args = ap.parse_args()
    base = load_scenario("paper")
    if args.time_step:
        base = replace(base, run=replace(base.run, time_step=args.time_step))
    r, s, run = base.rail, base.shoe, base.run
    cfg = {"rail": {"length": r.length, "EI": r.bending_stiffness, "rhoA": r.mass_per_length,
                    "supports": list(r.supports), "support_stiffness": r.support_stiffness,
                    "element_length": run.element_length},
           "time_step": run.time_step, "output_points": list(run.output_points),
           "force": s.nominal_contact_force, "speeds": [v / 3.6 for v in args.speeds],
           "shoe": {"mass": s.equivalent_mass, "stiffness": s.plate_stiffness, "threshold": s.threshold_force,
                    "damping": s.viscous_damping, "contact_stiffness": run.contact_stiffness}}
    flat = replace(base, rail=replace(r, profile=((0.0, 0.0), (r.length, 0.0))))
    force = base.with_shoe(replace(s, model="constant_force"), "constant force 130 N")
    cases = {"A_moving_force": (force, "force"), "B_moving_oscillator": (flat, "shoe")}
    res = {"scenario": "paper (presets/scenario_paper.toml)", "speeds_kmh": list(args.speeds),
           "time_step_s": run.time_step, "element_length_m": run.element_length}
    npo = len(run.output_points)
    mesh = build_rail(r.length, r.bending_stiffness, r.mass_per_length, r.supports, r.support_stiffness,
                      element_length=run.element_length)
    for name, (scn, case) in cases.items():
        z, os_wall = opensees(args.opensees_python, dict(cfg, case=case))
        res["openseespy"] = str(z["openseespy_version"])
        if "check/freq_hz" in z:  # the two rails before anything moves
            lam = eigh(mesh.K.toarray(), mesh.M.toarray(), eigvals_only=True, subset_by_index=[0, 5])
            f_sr = np.sqrt(lam) / (2 * np.pi)
            e, s_ = mesh.element_of(float(z["check/static_x_m"]))
            load = np.zeros(2 * len(mesh.nodes))
            load[2 * e:2 * e + 4] = s.nominal_contact_force * hermite_shape(s_, mesh.nodes[e + 1] - mesh.nodes[e])
            u = np.zeros(2 * len(mesh.nodes))
            u[mesh.free] = spsolve(mesh.K.tocsc(), load[mesh.free])
            res["rail_check"] = {
                "freq_hz_shoerig": f_sr.tolist(), "freq_hz_opensees": z["check/freq_hz"].tolist(),
                "freq_max_rel_diff": float(np.max(np.abs(z["check/freq_hz"] / f_sr - 1))),
                "static_x_m": float(z["check/static_x_m"]),
                "static_max_w_mm": float(np.abs(u[0::2]).max() * 1e3),
                "static_max_rel_diff": rel(z["check/static_w"], u[0::2])}
            print("rail check", json.dumps(res["rail_check"]))
        rows = []
        sr_wall = 0.0
        for kmh in args.speeds:
            key = f"{kmh / 3.6:g}/"
            o = {k[len(key):]: v for k, v in z.items() if k.startswith(key)}
            n = len(o["t"]) - 1
            samp = np.arange(0, n + 1, max(1, n // SAMPLES))
            pts = tuple(run.output_points) + tuple(float(x) for x in o["x"][samp])
            scn_k = replace(scn, run=replace(scn.run, output_points=pts))
            t0 = time.perf_counter()
            a = run_pass(scn_k, kmh)
            t_sr = time.perf_counter() - t0
            sr_wall += t_sr
            # the same run without the extra output points: shoerig's own wall time for this pass
            t0 = time.perf_counter()
            run_pass(scn, kmh)
            t_plain = time.perf_counter() - t0
            assert len(a.t) == n + 1 and abs(a.time_step - float(o["h"])) < 1e-15
            assert np.allclose(o["nodes"], mesh.nodes, rtol=0, atol=1e-12)  # the same mesh
            u_sr, u_os = a.rail_u[:, :npo], o["u"]
            wl_sr = a.rail_u[samp, npo + np.arange(len(samp))]   # point j is under the load at step samp[j]
            wl_os = o["w_contact"][samp]
            row = {"speed_kmh": kmh, "steps": n, "shoerig_s": t_plain, "opensees_s": float(o["wall_s"])}
            for j, xp in enumerate(run.output_points):
                row[f"peak_{xp:g}_shoerig_mm"] = float(np.abs(u_sr[:, j]).max() * 1e3)
                row[f"peak_{xp:g}_opensees_mm"] = float(np.abs(u_os[:, j]).max() * 1e3)
                row[f"maxdiff_{xp:g}_mm"] = float(np.abs(u_sr[:, j] - u_os[:, j]).max() * 1e3)
                row[f"maxdiff_{xp:g}_rel"] = rel(u_os[:, j], u_sr[:, j])
            row["peak_load_shoerig_mm"] = float(np.abs(wl_sr).max() * 1e3)
            row["peak_load_opensees_mm"] = float(np.abs(wl_os).max() * 1e3)
            row["maxdiff_load_mm"] = float(np.abs(wl_sr - wl_os).max() * 1e3)
            row["maxdiff_load_rel"] = rel(wl_os, wl_sr)
            if case == "shoe":
                fs, fo = a.contact_force, o["f"]
                row.update({
                    "f_mean_shoerig_N": float(fs.mean()), "f_mean_opensees_N": float(fo.mean()),
                    "f_std_shoerig_N": float(fs.std()), "f_std_opensees_N": float(fo.std()),
                    "f_min_shoerig_N": float(fs.min()), "f_min_opensees_N": float(fo.min()),
                    "f_max_shoerig_N": float(fs.max()), "f_max_opensees_N": float(fo.max()),
                    "f_maxdiff_N": float(np.abs(fs - fo).max()),
                    "f_rmsdiff_N": float(np.sqrt(np.mean((fs - fo) ** 2))),
                    "losses_shoerig": int(np.sum((fs[:-1] > 0) & (fs[1:] <= 0))),
                    "losses_opensees": int(np.sum((fo[:-1] > 0) & (fo[1:] <= 0))),
                    "plate_deflection_maxdiff_mm": float(np.abs(a.deflection - o["d"]).max() * 1e3),
                    "interface_mismatch_max_N": float(np.abs(o["mismatch"]).max()),
                    "interface_mismatch_rms_N": float(np.sqrt(np.mean(o["mismatch"] ** 2))),
                })
            # shoerig's own convergence level: half the time step, half the element length
            for tag, change in (("h2", {"time_step": run.time_step / 2}),
                                ("l2", {"element_length": run.element_length / 2})):
                b = run_pass(replace(scn, run=replace(scn.run, **change)), kmh)
                ub = b.rail_u[::2] if tag == "h2" else b.rail_u
                row[f"{tag}_maxdiff_11.6_rel"] = rel(ub[:, 1], u_sr[:, 1])
                row[f"{tag}_peak_11.6_change_rel"] = float(np.abs(ub[:, 1]).max() / np.abs(u_sr[:, 1]).max() - 1)
                if case == "shoe":
                    row[f"{tag}_f_std_change_N"] = float(b.contact_force.std() - a.contact_force.std())
                    row[f"{tag}_f_mean_change_N"] = float(b.contact_force.mean() - a.contact_force.mean())
            rows.append(row)
            print(name, json.dumps(row, default=float))
        res[name] = {"rows": rows, "opensees_subprocess_wall_s": os_wall,
                     "shoerig_wall_s_sum": float(sum(r_["shoerig_s"] for r_ in rows))}
    Path(args.out).write_text(json.dumps(res, indent=1, default=float))


if __name__ == "__main__":
    main()

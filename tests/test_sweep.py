"""Scenarios, the speed sweep, the criterion and `shoerig simulate` (CONTRACT §3)."""

import json
import math
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from shoerig.cli import main
from shoerig.sim.modal import TABLE1, simulate_modal
from shoerig.sim.scenario import ScenarioError, load_scenario, scenario_from_dict, shoegear_from_identification
from shoerig.sim.sweep import (SWEEP_COLUMNS, first_failure, pass_bands, pass_statistics, recommend_speed,
                               refine_limit, refine_sweep, run_pass, run_sweep)


def small_scenario(**run):
    """A 9 m rail with 1:50 ramps, three speeds: seconds to sweep."""
    d = {
        "rail": {"length_m": 9.0, "mass_per_length_kg_per_m": 14.5, "bending_stiffness_N_m2": 7.67e5,
                 "supports_m": [0.5, 3.0, 6.0, 8.5], "support_stiffness_N_per_m": 1.0e6,
                 "profile": [[0.0, 60.0], [3.0, 0.0], [6.0, 0.0], [9.0, 60.0]]},
        "shoegear": {"equivalent_mass_kg": 1.47, "plate_stiffness_N_per_m": 260.6, "threshold_force_N": 120.0,
                     "viscous_damping_N_s_per_m": 2.73, "nominal_contact_force_N": 130.0},
        "run": {"speeds_kmh": [20, 60, 160], "output_points_m": [1.75, 4.5], "time_step_s": 2e-4,
                "element_length_m": 0.25, "margin_step_kmh": 20.0, "refine_tolerance_kmh": 5.0, **run},
    }
    return d


def write_scenario(path, d):
    lines = []
    for sec, tab in d.items():
        lines.append(f"[{sec}]")
        for k, v in tab.items():
            lines.append(f"{k} = {json.dumps(v)}")
    path.write_text("\n".join(lines) + "\n")
    return path


def test_paper_preset_loads_and_states_its_assumptions():
    scn = load_scenario("paper")
    assert scn.rail.supports == (0.8, 4.4, 9.2, 14.0, 18.8, 22.4)
    assert scn.rail.support_stiffness == 1.0e4 and scn.run.contact_stiffness == 5.0e4
    assert scn.run.speeds_kmh == (40, 60, 80, 100, 120, 140, 160)
    assert any("ASSUMPTION" in n and "ramp" in n for n in scn.notes)


@pytest.mark.parametrize("change, message", [
    (lambda d: d["rail"].update(colour="red"), "[rail].colour: unknown key"),
    (lambda d: d["rail"].update(supports_m=[0.5, 3.0, 12.0]), "[rail].supports_m[2]: 12.0 m lies outside the rail"),
    (lambda d: d["rail"].update(support_stiffness_N_per_m=-1.0), "[rail].support_stiffness_N_per_m: must be positive"),
    (lambda d: d["shoegear"].update(plate_stiffness_N_per_m=-260.6), "[shoegear].plate_stiffness_N_per_m: must not be negative"),
    (lambda d: d["rail"].update(bending_stiffness_N_m2="stiff"), "[rail].bending_stiffness_N_m2: expected a number"),
    (lambda d: d["rail"].update(profile=[[0.0, 60.0], [5.0, 0.0]]), "[rail].profile: must cover the whole rail"),
    (lambda d: d["run"].update(speeds_kmh=[40, -60]), "[run].speeds_kmh: expected one or more positive speeds"),
    (lambda d: d["run"].update(method="magic"), "[run].method: expected 'fem' or 'modal'"),
    (lambda d: d["run"].update(method="modal"), "[run].method: 'modal' is the §2–4 model of one simply supported span"),
    (lambda d: d["shoegear"].update(nominal_contact_force_N=110.0), "does not exceed the threshold"),
    (lambda d: d["run"].update(output_points_m=[20.0]), "[run].output_points_m[0]: 20.0 m lies outside"),
])
def test_bad_scenarios_are_refused_with_a_clear_message(change, message, tmp_path, capsys):
    d = small_scenario()
    change(d)
    with pytest.raises(ScenarioError) as e:
        scenario_from_dict(d, "s.toml")
    assert message in str(e.value)
    # and the command line says it in one line, exit status 2
    path = write_scenario(tmp_path / "s.toml", d)
    assert main(["simulate", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_modal_method_runs_the_papers_model():
    d = {"rail": {"length_m": 4.8, "mass_per_length_kg_per_m": 14.5, "bending_stiffness_N_m2": 7.67e5,
                  "supports_m": [0.0, 4.8], "support_stiffness_N_per_m": math.inf},
         "shoegear": {"equivalent_mass_kg": 4.0, "plate_stiffness_N_per_m": 164 / 0.454**2,
                      "threshold_force_N": 100.0, "nominal_contact_force_N": 130.0},
         "run": {"speeds_kmh": [172.8], "method": "modal", "modes": 3, "time_step_s": 1e-4,
                 "output_points_m": [2.4]}}
    scn = scenario_from_dict(d)
    r = run_pass(scn, 172.8)
    direct = simulate_modal(TABLE1, 48.0, modes=3, steps=1000)
    # 172.8 km/h = 48 m/s: 0.1 s in 1000 steps of 1e-4 s, the same computation as the paper's §4
    assert np.allclose(r.contact_force, direct.contact_force, atol=1e-9)
    assert np.allclose(r.rail_u[:, 0], direct.deflection(2.4), atol=1e-15)


def test_recommend_speed_applies_the_criterion():
    def row(v, mean, std, loss):
        return {"speed_kmh": v, "contact_force_margin_N": mean - 3 * std, "loss_of_contact_count": loss,
                "passes_criterion": loss == 0 and mean - 3 * std > 0}

    rows = [row(40, 130, 10, 0), row(80, 130, 30, 0), row(120, 130, 50, 0), row(160, 130, 60, 3)]
    r = recommend_speed(rows)
    assert r["recommended_speed_kmh"] == 80 and r["first_failing_speed_kmh"] == 120
    # margin 40 N at 80 km/h, -20 N at 120 km/h: zero at 80 + 40·40/60
    assert r["limit_interpolated_kmh"] == pytest.approx(80 + 40 * 40 / 60)
    # a higher speed that passes again does not lift the limit
    assert recommend_speed([row(40, 130, 50, 0), row(80, 130, 10, 0)])["recommended_speed_kmh"] is None
    assert recommend_speed([row(40, 130, 10, 0), row(80, 130, 10, 1)])["limit_interpolated_kmh"] == 40
    assert recommend_speed(rows[:2])["all_pass"]


def test_identified_shoe_replaces_the_scenarios_and_friction_changes_the_prediction():
    scn = scenario_from_dict(small_scenario(speeds_kmh=[60]))
    ident = {"static": {"plate_stiffness_N_per_m": 250.0, "threshold_force_N": 119.0},
             "dynamic": [{"equivalent_mass_kg": 1.5,
                          "baseline": {"parameters": {"viscous_damping_N_s_per_m": 2.0}},
                          "selected": {"parameters": {"viscous_damping_N_s_per_m": 0.1, "coulomb_friction_N": 3.0,
                                                      "equivalent_mass_kg": 1.45}}}]}
    sel = shoegear_from_identification(ident, scn.shoe, "selected")
    base = shoegear_from_identification(ident, scn.shoe, "baseline")
    assert (sel.stiffness, sel.threshold_force, sel.equivalent_mass, sel.coulomb_friction) == (250.0, 119.0, 1.45, 3.0)
    assert (base.equivalent_mass, base.viscous_damping, base.coulomb_friction) == (1.5, 2.0, 0.0)
    ident["dynamic"][0]["selected"]["parameters"].update(stop_deflection_mm=-0.5, restitution=0.4,
                                                         cubic_stiffness_N_per_m3=1e4)
    stop = shoegear_from_identification(ident, scn.shoe, "selected")
    # everything identification.json can hold reaches the simulator's shoe
    assert (stop.stop_deflection, stop.restitution, stop.cubic_stiffness) == (-0.5e-3, 0.4, 1e4)
    assert scn.with_shoe(sel, "sel").nominal_contact_force == 130.0   # the installation's, not the shoe's
    with pytest.raises(ScenarioError, match="not below the scenario's nominal contact force"):
        scn.with_shoe(replace(sel, threshold_force=131.0), "too stiff")
    prof = scn.rail.profile_model()
    a = pass_statistics(run_pass(scn.with_shoe(sel, "sel"), 60), prof, 60)
    b = pass_statistics(run_pass(scn.with_shoe(replace(sel, coulomb_friction=0.0), "nofric"), 60), prof, 60)
    # 3 N of friction at the plate: the flat-section contact force history is not the same
    assert abs(a["contact_force_std_N"] - b["contact_force_std_N"]) > 0.05
    with pytest.raises(ScenarioError, match="not an identification.json"):
        shoegear_from_identification({"static": {}}, scn.shoe)


def test_parallel_sweep_equals_the_serial_one():
    scn = scenario_from_dict(small_scenario())
    serial, _ = run_sweep(scn, workers=1, keep_runs=False)
    parallel, _ = run_sweep(scn, workers=2, keep_runs=False)
    assert serial == parallel  # the same computation in other processes: bit for bit


def test_simulate_cli_writes_the_contract_outputs(tmp_path, capsys):
    path = write_scenario(tmp_path / "s.toml", small_scenario())
    out = tmp_path / "out"
    assert main(["simulate", str(path), "--out", str(out), "--quiet"]) == 0
    assert "recommended speed" in capsys.readouterr().out
    sweep = pd.read_csv(out / "sweep.csv")
    assert list(sweep.columns[:len(SWEEP_COLUMNS)]) == SWEEP_COLUMNS
    assert list(sweep.speed_kmh) == [20, 60, 160]
    sim = json.loads((out / "simulation.json").read_text())
    assert sim["criterion"]["name"] == "flat_section_contact"
    # the refinement: bands and margin curve agree with each other, and the alternation shows
    # (20 km/h passes, 40 fails, 60 passes on this rail: two bands, not one limit)
    curve = sim["margin_curve"]
    assert [c["speed_kmh"] for c in curve] == sorted(c["speed_kmh"] for c in curve)
    assert sim["pass_bands_kmh"] == pass_bands(curve)["pass_bands_kmh"] and len(sim["pass_bands_kmh"]) >= 2
    assert sim["lowest_failing_speed_kmh"] - sim["speed_limit_kmh"] <= 5.0 + 1e-9  # [run] refine_tolerance_kmh
    # the 20 km/h grid step hid the failure at 40 km/h: the grid recommends 60, the refined limit is below 40
    assert sim["recommended_speed_kmh"] == 60 and sim["speed_limit_kmh"] < sim["lowest_failing_speed_kmh"] <= 40
    assert sim["scenario"]["rail"]["supports_m"] == [0.5, 3.0, 6.0, 8.5]
    # the verdict is the one the rows give
    ok = (sweep.loss_of_contact_count == 0) & (sweep.contact_force_mean_N - 3 * sweep.contact_force_std_N > 0)
    expected = None
    for v, good in zip(sweep.speed_kmh, ok):
        if not good:
            break
        expected = v
    assert sim["recommended_speed_kmh"] == expected
    for v in (20, 60, 160):
        run = pd.read_csv(out / "runs" / f"{v}.csv")
        assert list(run.columns[:6]) == ["time_s", "x_contact_m", "contact_force_N", "plate_deflection_mm",
                                         "rail_u_1.75_mm", "rail_u_4.5_mm"]
        flat = (run.x_contact_m >= 3.0) & (run.x_contact_m <= 6.0)
        row = sweep[sweep.speed_kmh == v].iloc[0]
        # sweep.csv is computed from the same samples the run file holds (9 significant digits)
        assert run.contact_force_N[flat].mean() == pytest.approx(row.contact_force_mean_N, rel=1e-7)
        assert run.contact_force_N[flat].max() == pytest.approx(row.contact_force_max_N, rel=1e-7)


def _synthetic(margin):
    """evaluate(speeds) -> rows of a criterion given by a margin function [N] of speed [km/h]."""
    calls = []

    def evaluate(speeds):
        calls.append(list(speeds))
        return [{"speed_kmh": v, "contact_force_margin_N": margin(v), "loss_of_contact_count": 0,
                 "passes_criterion": bool(margin(v) > 0)} for v in speeds]
    return evaluate, calls


def test_refinement_finds_every_band_edge_of_a_known_margin():
    # passes below 47.3, between 93.6 and 108.2, and above 151.0 km/h; fails elsewhere
    edges = (47.3, 93.6, 108.2, 151.0)
    margin = lambda v: float(np.prod([v - e for e in edges]))  # noqa: E731 - sign changes at each edge
    evaluate, calls = _synthetic(margin)
    grid = evaluate([40, 60, 80, 100, 120, 140, 160])
    r = refine_limit(evaluate, grid, tolerance_kmh=1.0, step_kmh=1.0)   # 1/v grid: 1 km/h at 40, 6 at 100
    bands = r["pass_bands_kmh"]
    assert len(bands) == 3
    # each band end is a passing speed within the 1 km/h tolerance of its true edge (and on its side)
    assert bands[0][0] == 40 and bands[-1][1] == 160
    for got, true in ((bands[0][1], 47.3), (bands[1][0], 93.6), (bands[1][1], 108.2), (bands[2][0], 151.0)):
        assert abs(got - true) <= 1.0
    assert 47.3 < r["lowest_failing_speed_kmh"] <= 47.3 + 1.0
    assert r["speed_limit_kmh"] == bands[0][1]
    # the bisection rounds run every unresolved edge together (at most the four edges at once)
    assert len(calls) > 2 and all(1 <= len(c) <= 4 for c in calls[2:])
    assert r["evaluations"] == sum(len(c) for c in calls[1:])


def test_first_failure_walks_then_bisects_to_the_tolerance():
    evaluate, calls = _synthetic(lambda v: 52.4 - v)
    one = lambda v: evaluate([v])[0]  # noqa: E731
    r = first_failure(one, [40, 60, 80], tolerance_kmh=2.0)
    assert (r["recommended_speed_kmh"], r["first_failing_speed_kmh"]) == (40, 60)
    assert r["speed_limit_kmh"] < 52.4 <= r["lowest_failing_speed_kmh"] <= r["speed_limit_kmh"] + 2.0
    assert r["evaluations"] == 2 + 4            # 80 is never run; 20 -> 1.25 km/h in four halvings
    assert first_failure(one, [60, 80])["speed_limit_kmh"] is None            # the lowest speed fails
    low = first_failure(one, [60, 80], floor_kmh=20.0)                       # ... so try the floor, bisect to it
    assert low["recommended_speed_kmh"] is None and low["speed_limit_kmh"] < 52.4 <= low["lowest_failing_speed_kmh"]
    assert first_failure(one, [20, 40])["lowest_failing_speed_kmh"] is None   # every speed passes


def test_refinement_on_a_real_scenario_brackets_the_speed_where_it_turns():
    # on this rail 20 km/h passes (margin +86 N) and 40 km/h fails (-8 N, no loss of contact)
    scn = scenario_from_dict(small_scenario(speeds_kmh=[20, 40], time_step_s=4e-4, element_length_m=0.3,
                                            margin_step_kmh=10.0, refine_tolerance_kmh=2.5))
    rows, _ = run_sweep(scn, workers=2, keep_runs=False)
    r = refine_sweep(scn, rows, workers=2)
    lim, fail = r["speed_limit_kmh"], r["lowest_failing_speed_kmh"]
    assert 20 <= lim < fail <= 40 and fail - lim <= 2.5   # [run] refine_tolerance_kmh
    # the walk-and-bisect of one Monte Carlo draw finds the same edge, from its own evaluations
    prof = scn.rail.profile_model()
    ff = first_failure(lambda v: pass_statistics(run_pass(scn, v), prof, v), [20, 40], tolerance_kmh=2.5)
    assert abs(ff["lowest_failing_speed_kmh"] - fail) <= 2.5   # both brackets are 2.5 km/h wide


UNCERTAIN = """
[rail]
length_m = 9.0
mass_per_length_kg_per_m = 14.5
bending_stiffness_N_m2 = 7.67e5
supports_m = [0.5, 3.0, 6.0, 8.5]
support_stiffness_N_per_m = 1.0e6
profile = [[0.0, 60.0], [3.0, 0.0], [6.0, 0.0], [9.0, 60.0]]
[shoegear]
nominal_contact_force_N = 130.0
[run]
speeds_kmh = [20, 40]
[uncertainty]
limit_tolerance_kmh = 2.0
[uncertainty.rail]
ramp_gradient = { uniform = [0.015, 0.03], reason = "unknown" }
transition_length_m = { uniform = [0.0, 1.0] }
damping_ratio = { uniform = [0.0, 0.03] }
[uncertainty.shoegear]
working_height_offset_mm = { uniform = [-3.0, 3.0] }
viscous_damping_N_s_per_m = { uniform = [0.5, 2.0], relative = true }
[uncertainty.contact]
stiffness_N_per_m = { loguniform = [2.5e4, 5.0e5] }
"""


def test_uncertainty_table_is_read_and_its_draws_change_the_scenario(tmp_path):
    from shoerig.sim.scenario import apply_inputs

    p = tmp_path / "u.toml"
    p.write_text(UNCERTAIN)
    scn = load_scenario(p)
    by = {i.name: i for i in scn.uncertainty.inputs}
    assert set(by) == {"rail.ramp_gradient", "rail.transition_length_m", "rail.damping_ratio",
                       "shoegear.working_height_offset_mm", "shoegear.viscous_damping_N_s_per_m",
                       "contact.stiffness_N_per_m"}
    s = apply_inputs(scn, {by["rail.ramp_gradient"]: 0.03, by["shoegear.working_height_offset_mm"]: 2.0,
                           by["contact.stiffness_N_per_m"]: 1e5, by["rail.damping_ratio"]: 0.01,
                           by["rail.transition_length_m"]: 0.5})
    assert s.rail.profile[0][1] == pytest.approx(0.090) and s.rail.profile[1] == (3.0, 0.0)  # 1:50 -> 1:33.3
    assert s.run.contact_stiffness == 1e5
    # 2 mm lower base: 2 mm more spring deflection, k = 260.6 N/m -> +0.521 N
    assert s.nominal_contact_force == pytest.approx(130.0 + 260.6 * 2e-3, rel=1e-12)
    alpha, beta = s.rail.rayleigh_damping
    w = 2 * np.pi * np.array([2.0, 100.0])
    assert np.allclose(alpha / (2 * w) + beta * w / 2, 0.01, rtol=1e-12)  # the ratio at both band ends
    prof = s.rail.profile_model()
    assert prof.flat_section() == pytest.approx((3.25, 5.75))   # judged from where the 0.5 m curves end
    xs = np.linspace(2.0, 7.0, 50001)
    # no kink left: the slope changes by at most Δs dx / L = 0.03 x 1e-4 / 0.5 = 6e-6 between samples 0.1 mm apart
    assert np.abs(np.diff(prof.slope(xs))).max() <= 6e-6 + 1e-12
    # the slope is the rise's: central differences err by (Δs/L) dx / 4 = 1.5e-6 where a curve meets a line
    assert np.abs(np.gradient(prof(xs), xs) - prof.slope(xs)).max() < 2e-6
    rel = apply_inputs(scn.with_shoe(replace(scn.shoe, viscous_damping=2.0), "x"),
                       {by["shoegear.viscous_damping_N_s_per_m"]: 1.5})
    assert rel.shoe.viscous_damping == pytest.approx(3.0)          # relative: 1.5 x the shoe's 2.0 N s/m
    assert scenario_from_dict(small_scenario()).uncertainty is None  # the table is optional


@pytest.mark.parametrize("table, message", [
    ("[uncertainty.rail]\nramp_gradient = { triangular = [0.01, 0.02] }",
     "[uncertainty.rail].ramp_gradient.triangular: unknown key"),
    ("[uncertainty.rail]\nsupport_stiffness_N_per_m = { loguniform = [-1.0, 1e7] }",
     "[uncertainty.rail].support_stiffness_N_per_m.loguniform: a log-uniform range must be positive"),
    ("[uncertainty.rail]\nramp_gradient = { uniform = [0.03, 0.01] }", "[uncertainty.rail].ramp_gradient.uniform: expected low < high"),
    ("[uncertainty.rail]\ncolour = { uniform = [0, 1] }", "[uncertainty.rail].colour: not a number of [rail]"),
    ("[uncertainty.contact]\nwetness = { uniform = [0, 1] }", "[uncertainty.contact].wetness: at 0: [contact].wetness: unknown key"),
    ("[uncertainty.shoegear]\nthreshold_force_N = { uniform = [110.0, 135.0] }",
     "[uncertainty.shoegear].threshold_force_N: at 135: "),
    ("[uncertainty.rail]\ntransition_length_m = { uniform = [0.0, 4.0] }",
     "[uncertainty.rail].transition_length_m: at 4: [rail].transition_length_m: profile: transitions of length 4.0 m overlap"),
    ("[uncertainty]\nbase_samples = 12", "[uncertainty].base_samples: expected a power of 2"),
    ("[uncertainty.run]\ntime_step_s = { uniform = [1e-4, 2e-4] }", "[uncertainty].run: unknown key"),
])
def test_bad_uncertainty_is_refused_naming_the_key(table, message, tmp_path, capsys):
    base = UNCERTAIN[:UNCERTAIN.index("[uncertainty]")]
    p = tmp_path / "u.toml"
    p.write_text(base + table + "\n")
    with pytest.raises(ScenarioError) as e:
        load_scenario(p)
    assert message in str(e.value) and str(e.value).startswith("u.toml: ")
    assert main(["simulate", str(p), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_phase_grid_is_uniform_in_one_over_speed():
    from shoerig.sim.sweep import phase_grid

    g = np.array(phase_grid(40.0, 160.0, 1.0))
    assert g[0] == 40.0 and g[1] == pytest.approx(41.0) and g[-1] == 160.0
    assert np.allclose(np.diff(1 / g[:-1]), -(1 / 40 - 1 / 41), rtol=1e-6)   # speeds rounded to 1e-6 km/h
    assert len(g) == 32   # (1/40 - 1/160) / (1/40 - 1/41) = 30.75 steps, plus both ends

"""The Monte Carlo speed limit: draws, Sobol indices, determinism, local processes against a local Dask cluster."""

import copy

import numpy as np
import pytest

from shoerig.errors import ShoerigInputError
from shoerig.sim.montecarlo import (identification_inputs, monte_carlo, run_many, saltelli_draws, sobol_indices,
                                    uncertain_parameters)
from shoerig.sim.scenario import UncertainInput, apply_inputs, scenario_from_dict, shoegear_from_identification

SCENARIO = {
    "rail": {"length_m": 9.0, "mass_per_length_kg_per_m": 14.5, "bending_stiffness_N_m2": 7.67e5,
             "supports_m": [0.5, 3.0, 6.0, 8.5], "support_stiffness_N_per_m": 1.0e6,
             "profile": [[0.0, 60.0], [3.0, 0.0], [6.0, 0.0], [9.0, 60.0]]},
    "shoegear": {"nominal_contact_force_N": 130.0},
    "run": {"speeds_kmh": [20, 40, 60], "time_step_s": 4e-4, "element_length_m": 0.3},
    # a coarse bisection: the tests check the plumbing, not the limit's value
    "uncertainty": {"limit_tolerance_kmh": 10.0, "walk_step_kmh": 20.0},   # walks 20, 40, 60 km/h
}

#: an identification with deliberately large standard errors, so that the draws matter
IDENT = {
    "static": {"plate_stiffness_N_per_m": 260.0, "plate_stiffness_N_per_m_stderr": 20.0,
               "threshold_force_N": 120.0, "threshold_force_N_stderr": 1.0},
    "dynamic": [{"equivalent_mass_kg": 1.47,
                 "selected": {"parameters": {"viscous_damping_N_s_per_m": 2.0, "viscous_damping_N_s_per_m_stderr": 1.0,
                                             "coulomb_friction_N": 0.4, "coulomb_friction_N_stderr": 0.2,
                                             "equivalent_mass_kg": 1.47}},
                 "baseline": {"parameters": {"viscous_damping_N_s_per_m": 3.0}}}],
}


def _setup(data=SCENARIO):
    scn = scenario_from_dict(copy.deepcopy(data))
    shoe = shoegear_from_identification(IDENT, scn.shoe)
    return scn.with_shoe(shoe, "ident"), shoe, uncertain_parameters(IDENT, shoe)


def test_identification_errors_become_normal_inputs_and_draws():
    scn, shoe, params = _setup()
    assert [p["name"] for p in params] == ["plate_stiffness_N_per_m", "threshold_force_N",
                                           "viscous_damping_N_s_per_m", "coulomb_friction_N"]
    inputs = identification_inputs(params)
    prob, a = saltelli_draws(inputs, 128, seed=3, group_of={i.name: "identification" for i in inputs})
    _, b = saltelli_draws(inputs, 128, seed=3, group_of={i.name: "identification" for i in inputs})
    assert np.array_equal(a, b) and a.shape == (128 * 3, 4)   # one group: N (G + 2) rows
    k = a[:, 0]
    # 384 quasi-random normal draws: mean within 1 N/m (a twentieth of σ), σ within 10 %
    assert abs(k.mean() - 260.0) < 1.0 and k.std() == pytest.approx(20.0, rel=0.1)
    assert k.min() >= 260.0 - 3 * 20.0 and k.max() <= 260.0 + 3 * 20.0   # truncated at ±3σ
    # the frequency is what the rig measured: the mass follows the stiffness, m/k constant
    s = apply_inputs(scn, {inputs[0]: 300.0, inputs[3]: -0.1})
    assert s.shoe.equivalent_mass / s.shoe.stiffness == pytest.approx(1.47 / 260.0, rel=1e-12)
    assert s.shoe.coulomb_friction == 0.0  # a draw below zero is clipped at zero


def test_sobol_indices_of_a_function_with_known_indices():
    # y = x1 + 0.5 x2 (x3 unused): S1 = ST = (1, 0.25, 0) / 1.25 for independent U(0, 1) inputs
    inputs = [UncertainInput("rail", f"x{i}", "uniform", (0.0, 1.0)) for i in (1, 2, 3)]
    prob, x = saltelli_draws(inputs, 1024, seed=0)
    y = x[:, 0] + 0.5 * x[:, 1]
    si = {s["input"]: s for s in sobol_indices(prob, y, seed=0)}
    for name, exact in (("rail.x1", 0.8), ("rail.x2", 0.2)):
        # 1024 base samples of a smooth additive function: the estimator's error is ~0.01; 0.03 is 3 of those
        assert si[name]["S1"] == pytest.approx(exact, abs=0.03) and si[name]["ST"] == pytest.approx(exact, abs=0.03)
    assert si["rail.x3"]["S1"] == 0.0 and si["rail.x3"]["ST"] == 0.0   # y never sees x3: exactly zero
    # grouped: x1 and x2 together explain everything
    prob, x = saltelli_draws(inputs, 256, seed=0, group_of={"rail.x1": "g", "rail.x2": "g"})
    si = {s["input"]: s for s in sobol_indices(prob, x[:, 0] + 0.5 * x[:, 1], seed=0)}
    assert set(si) == {"g", "rail.x3"} and si["g"]["ST"] == pytest.approx(1.0, abs=0.03)
    assert sobol_indices(prob, np.ones(len(x)))[0]["ST"] == 0.0   # no variance: nothing decides


def test_sobol_on_a_scenario_where_only_the_ramp_matters():
    d = copy.deepcopy(SCENARIO)
    d["uncertainty"] = {"limit_tolerance_kmh": 10.0, "walk_step_kmh": 20.0,
                        "rail": {"ramp_gradient": {"uniform": [0.01, 0.04]},
                                 # 1e-9 of critical damping: nothing a 10 km/h bisection can see
                                 "damping_ratio": {"uniform": [0.0, 1e-9]}}}
    scn = scenario_from_dict(d)
    mc = monte_carlo(scn, n=8, seed=2, workers=2)
    assert mc["sampler"]["base_samples"] == 2 and mc["draws"] == 8
    si = {s["input"]: s for s in mc["sobol"]["indices"]}
    assert mc["sobol"]["variance_kmh2"] > 0                     # the ramp moves the limit
    # the damping never changes a verdict, so f(A_B) = f(A) draw by draw: both indices exactly zero
    assert si["rail.damping_ratio"]["S1"] == 0.0 and si["rail.damping_ratio"]["ST"] == 0.0
    assert si["rail.ramp_gradient"]["ST"] > 0.3                  # 2 base samples: only its sign is sure
    lims = [s["speed_limit_kmh"] or 20.0 for s in mc["samples"]]
    assert mc["robust_limit_kmh"] == min(s["lowest_failing_speed_kmh"] or np.inf for s in mc["samples"] + [mc["nominal"]])
    assert mc["speed_limit_interval_kmh"][0] >= min(lims) and mc["speed_limit_interval_kmh"][1] <= max(lims)


def test_local_processes_and_a_local_dask_cluster_give_the_same_result():
    import distributed  # a test dependency ('.[test]'): this test must run, not skip
    scn, shoe, params = _setup()
    local = monte_carlo(scn, shoe, params, n=6, seed=11, workers=2)
    serial = monte_carlo(scn, shoe, params, n=6, seed=11, workers=1)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl:
        dask = monte_carlo(scn, shoe, params, n=6, seed=11, scheduler=cl.scheduler_address)
    assert local == serial == dask  # the same draws, the same deterministic simulations, gathered in order
    assert local["draws"] == 6 and local["sampler"]["factors"] == 1  # one group: N = 2, N (1 + 2) = 6
    other = monte_carlo(scn, shoe, params, n=6, seed=12, workers=2)
    assert other["samples"] != local["samples"]
    # the grid interval is made of the draws' grid verdicts, the refined one of their limits
    rec = sorted(s["recommended_speed_kmh"] or 0.0 for s in local["samples"])
    assert rec[0] <= local["interval_kmh"][0] <= local["interval_kmh"][1] <= rec[-1]
    assert set(local["interval_kmh"]) <= set(rec)


def test_nothing_uncertain_and_an_unreachable_scheduler_are_clear_errors(monkeypatch):
    import shoerig.sim.montecarlo as mcmod

    scn = scenario_from_dict({k: v for k, v in SCENARIO.items() if k != "uncertainty"})
    with pytest.raises(ShoerigInputError, match="nothing is uncertain"):
        monte_carlo(scn)
    monkeypatch.setattr(mcmod, "CONNECT_TIMEOUT", "1s")
    with pytest.raises(ShoerigInputError, match="cannot reach the Dask scheduler"):
        run_many(abs, [1, 2], scheduler="tcp://127.0.0.1:9")


def test_draws_element_length_is_the_uncertainty_tables():
    # [uncertainty] element_length_m sets the draws' mesh (the sweep keeps [run]'s); on this small rail the
    # draws' limits at 0.15 m and at [run]'s 0.3 m are the same (the walk is 20 km/h coarse; measured: equal)
    d = copy.deepcopy(SCENARIO)
    d["uncertainty"]["rail"] = {"ramp_gradient": {"uniform": [0.01, 0.04], "reason": "test"}}
    a = monte_carlo(scenario_from_dict(copy.deepcopy(d)), n=6, workers=1)
    d["uncertainty"]["element_length_m"] = 0.15
    scn = scenario_from_dict(d)
    assert scn.uncertainty.element_length == 0.15 and scn.run.element_length == 0.3
    b = monte_carlo(scn, n=6, workers=1)
    from shoerig.sim import sweep
    assert [k[-1] for k in sweep._MESHES] == [0.15]   # the draws' passes (this process) used the 0.15 m mesh
    assert (a["settings"]["element_length_m"], b["settings"]["element_length_m"]) == (0.3, 0.15)
    assert [s["speed_limit_kmh"] for s in a["samples"]] == [s["speed_limit_kmh"] for s in b["samples"]]
    assert a["steps"] == b["steps"]              # the same time steps: only the mesh differs
    d["uncertainty"]["element_length_m"] = 3.0
    with pytest.raises(ShoerigInputError, match="element_length_m"):
        scenario_from_dict(d)

"""The Monte Carlo speed limit: draws, determinism, local processes against a local Dask cluster."""

import numpy as np
import pytest

from shoerig.errors import ShoerigInputError
from shoerig.sim.montecarlo import draw_samples, evaluate_shoe, monte_carlo, run_many, uncertain_parameters
from shoerig.sim.scenario import scenario_from_dict, shoegear_from_identification

SCENARIO = {
    "rail": {"length_m": 9.0, "mass_per_length_kg_per_m": 14.5, "bending_stiffness_N_m2": 7.67e5,
             "supports_m": [0.5, 3.0, 6.0, 8.5], "support_stiffness_N_per_m": 1.0e6,
             "profile": [[0.0, 60.0], [3.0, 0.0], [6.0, 0.0], [9.0, 60.0]]},
    "shoegear": {"nominal_contact_force_N": 130.0},
    "run": {"speeds_kmh": [20, 40, 60], "time_step_s": 4e-4, "element_length_m": 0.3},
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


def _setup():
    scn = scenario_from_dict(SCENARIO)
    spec = shoegear_from_identification(IDENT, scn.shoe)
    return scn, spec, uncertain_parameters(IDENT, spec)


def test_uncertain_parameters_and_draws():
    scn, spec, params = _setup()
    assert [p["name"] for p in params] == ["plate_stiffness_N_per_m", "threshold_force_N",
                                           "viscous_damping_N_s_per_m", "coulomb_friction_N"]
    a = draw_samples(spec, params, 400, seed=3)
    b = draw_samples(spec, params, 400, seed=3)
    assert a == b
    k = np.array([s.plate_stiffness for s in a])
    # 400 normal draws: the sample mean lies within 4 standard errors of the mean (20/√400 = 1 N/m)
    assert abs(k.mean() - 260.0) < 4.0 and k.std() == pytest.approx(20.0, rel=0.15)
    # the frequency is what the rig measured: the mass follows the stiffness, m/k constant
    assert np.allclose([s.equivalent_mass / s.plate_stiffness for s in a], 1.47 / 260.0)
    assert min(s.coulomb_friction for s in a) >= 0.0  # clipped at zero


def test_evaluate_stops_at_the_first_failure_but_runs_through_the_requested_speed():
    scn, spec, _ = _setup()
    full = evaluate_shoe(scn, spec, through_kmh=60)
    assert [r["speed_kmh"] for r in full["rows"]] == [20, 40, 60]
    first_fail = full["first_failing_speed_kmh"]
    short = evaluate_shoe(scn, spec)
    speeds = [r["speed_kmh"] for r in short["rows"]]
    assert speeds[-1] == (first_fail or 60)
    assert short["recommended_speed_kmh"] == full["recommended_speed_kmh"]


def test_local_processes_and_a_local_dask_cluster_give_the_same_result():
    import distributed  # a test dependency ('.[test]'): this test must run, not skip
    scn, spec, params = _setup()
    local = monte_carlo(scn, spec, params, n=4, seed=11, workers=2)
    serial = monte_carlo(scn, spec, params, n=4, seed=11, workers=1)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cl:
        dask = monte_carlo(scn, spec, params, n=4, seed=11, scheduler=cl.scheduler_address)
    assert local == serial == dask  # the same draws, the same deterministic simulations, gathered in order
    other = monte_carlo(scn, spec, params, n=4, seed=12, workers=2)
    assert other["samples"] != local["samples"]
    # the interval is made of the draws' verdicts
    rec = sorted(s["recommended_speed_kmh"] or 0.0 for s in local["samples"])
    assert rec[0] <= local["interval_kmh"][0] <= local["interval_kmh"][1] <= rec[-1]
    assert len(local["sensitivity"]) == len(params)


def test_an_unreachable_scheduler_is_a_clear_error(monkeypatch):
    import shoerig.sim.montecarlo as mcmod

    monkeypatch.setattr(mcmod, "CONNECT_TIMEOUT", "1s")
    with pytest.raises(ShoerigInputError, match="cannot reach the Dask scheduler"):
        run_many(abs, [1, 2], scheduler="tcp://127.0.0.1:9")

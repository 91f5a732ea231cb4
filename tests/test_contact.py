"""The contact options of issue #13: contact damping, the paper's two contact points, stiffness convergence."""

import math

import numpy as np
import pytest

from shoerig.shoegear import Shoegear
from shoerig.sim.fem import build_rail
from shoerig.sim.passage import (PLATE_LENGTH, Profile, contact_damping, contact_time_step, simulate_pass,
                                 working_deflection)
from shoerig.sim.scenario import ScenarioError, scenario_from_dict

RHOA, EI = 14.5, 7.67e5
SHOE = Shoegear(1.47, 260.6, 120.0, viscous_damping=2.73)
PAPER_SUPPORTS = [0.8, 4.4, 9.2, 14.0, 18.8, 22.4]


def _scenario(contact, method="fem", **rail):
    r = {"length_m": 9.0, "mass_per_length_kg_per_m": RHOA, "bending_stiffness_N_m2": EI,
         "supports_m": [0.5, 3.0, 6.0, 8.5], "support_stiffness_N_per_m": 1.0e6, **rail}
    return {"rail": r, "contact": contact, "run": {"method": method}}


def _rigid_rail(length=6.0):
    # pinned every 0.2 m and 10⁴ times stiffer than the conductor rail: deflects < 1e-9 m under 130 N
    return build_rail(length, 1e10, RHOA, np.arange(0, length + 1e-9, 0.2), math.inf, element_length=0.1)


def test_the_contact_table_is_read_and_written_back():
    scn = scenario_from_dict(_scenario({"stiffness_N_per_m": 1e6, "damping_ratio": 0.3, "points": 2,
                                        "point_spacing_m": 0.2}), "t.toml")
    assert scn.run.contact_kwargs() == {"contact_stiffness": 1e6, "contact_damping_ratio": 0.3,
                                        "contact_points": 2, "point_spacing": 0.2}
    assert scn.to_dict()["contact"] == {"stiffness_N_per_m": 1e6, "damping_ratio": 0.3, "points": 2,
                                        "point_spacing_m": 0.2}
    default = scenario_from_dict(_scenario({}), "t.toml").run
    assert (default.contact_damping_ratio, default.contact_points, default.point_spacing) == (0.0, 1, PLATE_LENGTH)


@pytest.mark.parametrize("contact, method, key", [
    ({"points": 3}, "fem", "[contact].points"),
    ({"points": True}, "fem", "[contact].points"),
    ({"damping_ratio": -0.1}, "fem", "[contact].damping_ratio"),
    ({"point_spacing_m": 0.0}, "fem", "[contact].point_spacing_m"),
    ({"point_spacing_m": 5.0}, "fem", "[contact].point_spacing_m"),
    ({"law": "hertz"}, "fem", "[contact].law"),
    ({"points": 2}, "modal", "[contact].points"),
])
def test_a_bad_contact_table_is_refused_naming_its_key(contact, method, key):
    extra = {"supports_m": [0.0, 9.0], "support_stiffness_N_per_m": math.inf} if method == "modal" else {}
    with pytest.raises(ScenarioError) as e:
        scenario_from_dict(_scenario(contact, method, **extra), "t.toml")
    assert f"t.toml: {key}" in str(e.value) and "\n" not in str(e.value)


@pytest.mark.parametrize("zeta", [0.0, 0.3])
def test_two_points_at_rest_on_a_rigid_rail_share_the_nominal_force(zeta):
    r = simulate_pass(_rigid_rail(), 2.0, shoe=SHOE, nominal_force=130.0, time_step=1e-3, x_start=0.5, x_end=5.5,
                      contact_points=2, contact_damping_ratio=zeta)
    # each point has k_c/2: on a flat rigid rail each presses N/2 at the working height (the rail deflects
    # < 1e-9 m, i.e. < 5e-5 N at 5e4 N/m); damping changes nothing at rest
    np.testing.assert_allclose(r.point_forces, 65.0, atol=1e-6)
    np.testing.assert_allclose(r.contact_force, 130.0, atol=1e-6)
    assert r.deflection[-1] == pytest.approx(working_deflection(SHOE, 130.0), abs=1e-9)
    np.testing.assert_array_equal(r.point_offsets, [-PLATE_LENGTH / 2, PLATE_LENGTH / 2])


def test_a_point_beyond_the_rail_end_carries_nothing_and_the_points_sum_to_the_contact_force():
    rail = build_rail(9.0, EI, RHOA, [0.5, 3.0, 6.0, 8.5], 1e6, element_length=0.1)
    r = simulate_pass(rail, 10.0, shoe=SHOE, contact_points=2, x_end=3.0)
    off = r.x < PLATE_LENGTH / 2
    assert off.any() and np.all(r.point_forces[off, 0] == 0.0)
    assert np.all(r.point_forces[off, 1] > 100.0)
    # the plate's force is the sum of its points' (the same numbers added: exact)
    np.testing.assert_array_equal(r.point_forces.sum(axis=1), r.contact_force)


def test_contact_damping_decays_the_plate_on_contact_mode_at_its_damping_ratio():
    # a slope step at x = 1 m on a rigid rail rings the plate on the contact spring; no other damping
    zeta, kc = 0.05, 5e4
    shoe = Shoegear(1.47, 260.6, 120.0)
    prof = Profile(np.array([0.0, 1.0, 6.0]), np.array([0.0, 0.0, -0.02]))
    r = simulate_pass(_rigid_rail(), 0.5, shoe=shoe, profile=prof, contact_stiffness=kc, contact_damping_ratio=zeta,
                      time_step=2e-4, x_end=1.6)
    after = r.x > 1.0
    t, f = r.t[after], r.contact_force[after]
    quasi = np.polyval(np.polyfit(t, f, 1), t)        # the slow drift as the plate is let out
    e = f - quasi
    peaks = [i for i in range(1, e.size - 1) if e[i] > e[i - 1] and e[i] >= e[i + 1] and e[i] > 0]
    delta = math.log(e[peaks[1]] / e[peaks[3]]) / 2     # log decrement over one period, from two
    zeta_measured = delta / math.sqrt(4 * math.pi**2 + delta**2)
    wd = 2 * math.pi / (t[peaks[2]] - t[peaks[1]])
    # δ = 2πζ/√(1-ζ²); peaks sampled at 0.2 ms (1/170 of a period) and Newmark's 0.1 % period error
    # allow 3 % (measured 0.0513; later peaks drift up as the linear detrend of the let-out ages)
    assert zeta_measured == pytest.approx(zeta, rel=0.03)
    assert math.sqrt((kc + 260.6) / 1.47) == pytest.approx(wd / math.sqrt(1 - zeta**2), rel=0.01)


def test_a_damped_contact_never_pulls_and_acts_only_while_the_surfaces_overlap():
    rail = build_rail(23.2, EI, RHOA, PAPER_SUPPORTS, 1e4, element_length=0.1)
    prof = Profile(np.array([0, 3, 20.2, 23.2]), np.array([60, 0, 0, 60]) * 1e-3)
    r = simulate_pass(rail, 160 / 3.6, shoe=SHOE, profile=prof, contact_damping_ratio=1.0, contact_points=2,
                      x_end=12.0)
    assert np.all(r.point_forces >= 0.0)
    assert np.any(r.contact_force == 0.0)             # it does leave the rail (the ramp's kink at 3 m)


def test_the_time_step_follows_the_contact_period():
    # 40 steps per plate-on-contact period T = 2π sqrt(m/(k_c + k)): binds only for stiff contacts
    assert contact_time_step(SHOE, 5e4) == pytest.approx(2 * math.pi * math.sqrt(1.47 / 50260.6) / 40)
    assert contact_time_step(SHOE, 5e4) > 1e-4       # the paper's default step is unchanged
    r = simulate_pass(_rigid_rail(), 10.0, shoe=SHOE, contact_stiffness=1e9, x_end=1.0)
    assert r.time_step <= contact_time_step(SHOE, 1e9) < 1e-5
    assert contact_damping(1e6, 1.5, 0.5) == pytest.approx(math.sqrt(1.5e6))


def test_contact_statistics_converge_as_the_contact_stiffness_grows():
    # the paper's rail with rounded ramp ends (R = 50 m), contact damping ζ = 0.3 (restitution 0.45) and a
    # little stiffness-proportional rail damping (β = 3e-5 s: 1 % at 106 Hz); 120 km/h to 12 m
    rail = build_rail(23.2, EI, RHOA, PAPER_SUPPORTS, 1e4, element_length=0.1)
    prof = Profile(np.array([0, 3, 20.2, 23.2]), np.array([60, 0, 0, 60]) * 1e-3, radius=50.0)
    stats = []
    for kc in (1e7, 1e8, 1e9):
        r = simulate_pass(rail, 120 / 3.6, shoe=SHOE, profile=prof, contact_stiffness=kc, contact_damping_ratio=0.3,
                          rail_damping=(0.0, 3e-5), x_end=12.0)
        f = r.contact_force[(r.x >= 3.5) & (r.x <= 12.0)]
        stats.append((f.mean(), f.std(), f.min()))
    (m7, s7, n7), (m8, s8, n8), (m9, s9, n9) = stats
    assert n9 > 80.0                                   # no loss of contact anywhere on the flat section
    assert abs(m9 - m8) < 0.01                         # mean: measured 128.301, 128.295, 128.298 N
    assert abs(s9 - s8) < abs(s8 - s7)                 # the std's changes shrink a decade at a time
    assert abs(s9 - s8) < 0.1 * s9                     # std 3.21, 2.33, 2.16 N: the last decade moves it 8 %

"""The FEM pass (rail + penalty contact + Newmark) against closed forms and an independent model."""

import math

import numpy as np
import pytest
from _closed_forms import fryba

from shoerig.shoegear import Shoegear
from shoerig.sim.fem import build_rail
from shoerig.sim.modal import ModalSystem, simulate_modal
from shoerig.sim.passage import Profile, simulate_pass, working_deflection

RHOA, EI, SPAN, P = 14.5, 7.67e5, 4.8, 130.0


def _span(le):
    return build_rail(SPAN, EI, RHOA, [0.0, SPAN], math.inf, element_length=le)


def _fryba_error(v, le, dt):
    r = simulate_pass(_span(le), v, constant_force=True, nominal_force=P, time_step=dt, output_points=[SPAN / 2])
    exact = fryba(P, RHOA, EI, SPAN, v, r.t, SPAN / 2)
    return np.max(np.abs(r.rail_u[:, 0] - exact)) / np.max(np.abs(exact))


@pytest.mark.parametrize("v", [4.8, 24.0, 48.0])
def test_moving_force_midspan_history_matches_fryba_and_converges(v):
    errs = [_fryba_error(v, le, dt) for le, dt in ((0.4, 1e-3), (0.2, 2e-4), (0.1, 1e-4))]
    # measured 2.4e-3…3.2e-3, 3.3e-4…3.9e-4, 1.0e-4…1.5e-4: the 0.5 % bar, and each refinement helps
    assert errs[-1] < 0.005
    assert errs[0] > errs[1] > errs[2]


def test_dynamic_amplification_over_speed_matches_fryba():
    # critical speed ω1 L / π = 150 m/s for this span; DAF = max midspan / (P L³ / 48 EI)
    static = P * SPAN**3 / (48 * EI)
    for v in (20.0, 60.0, 100.0, 150.0):
        r = simulate_pass(_span(0.1), v, constant_force=True, nominal_force=P, time_step=2.5e-5,
                          output_points=[SPAN / 2])
        tt = np.linspace(0, SPAN / v, 20001)
        daf_exact = np.max(fryba(P, RHOA, EI, SPAN, v, tt, SPAN / 2)) / static
        daf = np.max(r.rail_u[:, 0]) / static
        # 0.5 % is the bar; sampling at 20001 points resolves the peak far better
        assert daf == pytest.approx(daf_exact, rel=0.005), v


def test_sparse_factorisation_equals_the_dense_solve():
    rail = build_rail(23.2, EI, RHOA, [0.8, 4.4, 9.2, 14.0, 18.8, 22.4], 1e4, element_length=0.2)
    shoe = Shoegear(1.47, 260.6, 120.0, viscous_damping=2.73, coulomb_friction=0.4)
    prof = Profile(np.array([0, 3, 20.2, 23.2]), np.array([60, 0, 0, 60]) * 1e-3)
    a = simulate_pass(rail, 30.0, shoe=shoe, profile=prof, time_step=2e-4, x_end=8.0, solver="sparse")
    b = simulate_pass(rail, 30.0, shoe=shoe, profile=prof, time_step=2e-4, x_end=8.0, solver="dense")
    # the same linear algebra up to round-off (the friction decision could flip on a tie: it does not)
    assert np.max(np.abs(a.contact_force - b.contact_force)) < 1e-6


def _rigid_rail(length=6.0):
    # pinned every 0.2 m and 10⁴ times stiffer than the conductor rail: deflects < 1e-9 m under 130 N
    return build_rail(length, 1e10, RHOA, np.arange(0, length + 1e-9, 0.2), math.inf, element_length=0.1)


@pytest.mark.parametrize("shoe", [
    Shoegear(1.47, 260.6, 120.0, viscous_damping=2.73),
    Shoegear(1.47, 260.6, 120.0, cubic_stiffness=-2.0e4, coulomb_friction=0.38, stiction_force=0.6),
])
def test_shoe_at_rest_on_a_rigid_rail_presses_with_the_nominal_force(shoe):
    r = simulate_pass(_rigid_rail(), 2.0, shoe=shoe, nominal_force=130.0, time_step=1e-3)
    # penalty contact: p0 = N/k_c makes the rest force exact; the rail deflects < 1e-9 m (·k ≪ 1e-6 N)
    assert np.max(np.abs(r.contact_force - 130.0)) < 1e-6
    assert r.deflection[-1] == pytest.approx(working_deflection(shoe, 130.0), abs=1e-9)


def test_dry_friction_shifts_the_quasi_static_contact_force_by_exactly_fc():
    # a slow pass over a valley and a crest: the surface pushes the plate in (d grows), then lets it out
    shoe = Shoegear(1.47, 260.6, 120.0, coulomb_friction=0.5, viscous_damping=0.0)
    prof = Profile(np.array([0.0, 1.0, 3.0, 5.0, 6.0]), np.array([0.0, 0.0, -10e-3, 0.0, 0.0]))
    v = 0.1  # 0.1 m/s: the plate moves at 0.5 mm/s
    r = simulate_pass(_rigid_rail(), v, shoe=shoe, nominal_force=130.0, time_step=2e-3, profile=prof)
    x, f, d = r.x, r.contact_force, r.deflection
    spring = 120.0 + 260.6 * d
    going_in = (x > 1.3) & (x < 2.7)
    coming_out = (x > 3.3) & (x < 4.7)
    e_in = f[going_in] - (spring[going_in] + 0.5)
    e_out = f[coming_out] - (spring[coming_out] - 0.5)
    # on average f = spring ± Fc exactly (measured |mean| 2e-5 N: the ringing averages out)
    assert abs(e_in.mean()) < 1e-4 and abs(e_out.mean()) < 1e-4
    # what remains is the undamped plate-on-contact ringing that the profile's kink at x = 1 m starts:
    # a velocity step Δv = v·0.005 gives the amplitude Δv·sqrt((k_c + k)·m) = 0.068 N (0.135 N here; measured
    # 0.0676 N at 0.05 m/s, independent of the time step from 5e-3 to 2e-4 s)
    ring = v * 0.005 * math.sqrt((5e4 + 260.6) * 1.47)
    assert np.max(np.abs(e_in)) < 1.01 * ring
    assert np.max(np.abs(e_out)) < 3.0 * ring  # plus the crest's kink (2Δv) on top of it


def test_plate_rests_on_its_stop_beyond_the_ramps():
    shoe = Shoegear(1.47, 260.6, 120.0, viscous_damping=2.73, restitution=0.3)
    prof = Profile(np.array([0.0, 1.0, 2.0, 4.0, 5.0, 6.0]), np.array([60, 60, 0, 0, 60, 60]) * 1e-3)
    r = simulate_pass(_rigid_rail(), 1.0, shoe=shoe, nominal_force=130.0, time_step=5e-4, profile=prof)
    off = (r.x < 0.5) | (r.x > 5.9)
    assert np.all(r.contact_force[off] == 0.0)
    # on the penalty stop: k_stop·(-d) = F0 + k·d, i.e. d = -F0 / (k_stop + k), 0.12 mm above the stop
    assert np.max(np.abs(r.deflection[r.x < 0.5] + 120.0 / (1e6 + 260.6))) < 1e-12
    on = (r.x > 2.2) & (r.x < 3.8)
    assert np.all(r.contact_force[on] > 100.0)


def test_sprung_mass_fem_agrees_with_the_converged_modal_model():
    # Table 1's shoe (m 4 kg, k 164/0.454² N/m, preload 130 N) at 48 m/s on the simply supported span;
    # the modal model keeps contact by construction, so the FEM gets a nearly rigid contact (1e8 N/m)
    ks = 164.0 / 0.454**2
    sysm = ModalSystem(RHOA, EI, SPAN, 4.0, ks, 0.0, 130.0)
    v = 48.0
    m20 = simulate_modal(sysm, v, modes=20, steps=20000)
    m40 = simulate_modal(sysm, v, modes=40, steps=20000)
    # the modal reference itself has converged in the number of modes (below 0.05 %)
    ref = m40.deflection(SPAN / 2)
    assert np.max(np.abs(m20.deflection(SPAN / 2) - ref)) < 5e-4 * np.max(np.abs(ref))
    shoe = Shoegear(4.0, ks, 120.0)
    ref_std = np.std(m40.contact_force[10:-10])
    gaps = []
    for kc in (1e7, 1e8):
        r = simulate_pass(_span(0.1), v, shoe=shoe, nominal_force=130.0, contact_stiffness=kc, time_step=1e-5,
                          output_points=[SPAN / 2])
        fem = np.interp(m40.t, r.t, r.rail_u[:, 0])
        # two independent formulations (Lagrange on sine modes / Hermite FE + penalty) give the same
        # midspan deflection: measured within 0.12 % of the peak (k_c 1e7 N/m), 0.002 % (1e8 N/m)
        assert np.max(np.abs(fem - ref)) < 2e-3 * np.max(np.abs(ref))
        gaps.append(np.std(np.interp(m40.t[10:-10], r.t, r.contact_force)) - ref_std)
    # the contact force differs by the penalty contact's own ringing (excited at the entry), which
    # fades as 1/sqrt(k_c) toward the rigid contact of the modal model: measured +0.368 N, +0.120 N
    assert 0 < gaps[1] < 0.03 * ref_std
    assert gaps[0] / gaps[1] == pytest.approx(math.sqrt(10), rel=0.15)


def test_contact_results_converge_with_the_time_step():
    rail = build_rail(23.2, EI, RHOA, [0.8, 4.4, 9.2, 14.0, 18.8, 22.4], 1e4, element_length=0.1)
    shoe = Shoegear(1.47, 260.6, 120.0, viscous_damping=2.73, coulomb_friction=0.38)
    prof = Profile(np.array([0, 3, 20.2, 23.2]), np.array([60, 0, 0, 60]) * 1e-3)
    stds = []
    for dt in (4e-4, 2e-4, 1e-4, 5e-5):
        r = simulate_pass(rail, 160 / 3.6, shoe=shoe, profile=prof, time_step=dt)
        flat = (r.x > 3) & (r.x < 20.2)
        stds.append(np.std(r.contact_force[flat]))
    diffs = np.abs(np.diff(stds))
    assert diffs[-1] < diffs[0]                      # the changes shrink as the step halves
    assert diffs[-1] < 0.005 * stds[-1]              # the default 1e-4 s is within 0.5 % of 5e-5 s


def test_slow_pass_over_a_sine_irregularity_follows_the_quasi_static_closed_form():
    # rigid rail, no friction: f = F0 + k d and f = k_c (d_w + p0 - r - d) give
    # f - N = -r · k k_c / (k + k_c); a 2 m wave at 0.5 m/s (0.25 Hz) is far below the 29 Hz contact mode
    shoe = Shoegear(1.47, 260.6, 120.0, viscous_damping=2.73)
    amp, lam = 5e-3, 2.0
    # a cosine: the surface starts level, or the plate at rest would meet a moving surface and ring
    prof = Profile(np.array([0.0, 6.0]), np.zeros(2), irregularity=((lam, amp, np.pi / 2),))
    r = simulate_pass(_rigid_rail(), 0.5, shoe=shoe, nominal_force=130.0, time_step=2e-3, profile=prof)
    expected = 130.0 - prof(r.x) * 260.6 * 5e4 / (260.6 + 5e4)
    # residual: inertia m·ẍ of a 5 mm, 0.25 Hz motion (0.018 N) and the viscous force (0.02 N); measured 0.039 N
    assert np.max(np.abs(r.contact_force - expected)) < 0.08


@pytest.mark.parametrize("e, low", [(0.9, 0.99), (0.6, 0.95)])
def test_stop_impact_rebounds_with_the_shoes_restitution(e, low):
    # the surface drops away at x = 1 m: the plate flies to its stop, arrives at the speed the spring's
    # energy gives, and must rebound to the height the restitution gives (event-driven: v_out = e·v_in)
    shoe = Shoegear(1.47, 260.6, 120.0, restitution=e)
    prof = Profile(np.array([0.0, 1.0, 1.0005, 6.0]), np.array([0, 0, 0.1, 0.1]))
    r = simulate_pass(_rigid_rail(), 0.5, shoe=shoe, nominal_force=130.0, time_step=1e-4, profile=prof, x_end=1.2)
    i0 = np.argmax(r.deflection < 0)
    dw = r.working_deflection
    v_in = math.sqrt(2 * (120.0 * dw + 260.6 * dw**2 / 2) / 1.47)
    assert abs(r.velocity[i0 - 1]) == pytest.approx(v_in, rel=1e-3)  # energy: measured within 0.02 %
    E = 0.5 * 1.47 * (e * v_in) ** 2
    apex = (-120.0 + math.sqrt(120.0**2 + 2 * 260.6 * E)) / 260.6
    # the preload acting during the 4 ms penalty contact costs some rebound (measured 0.996, 0.955)
    assert low * apex < r.deflection[i0:].max() < 1.005 * apex


def _paper_pass(kmh, engine):
    from shoerig.sim.scenario import load_scenario
    from shoerig.sim.sweep import _mesh
    scn = load_scenario("paper")
    return simulate_pass(_mesh(scn), kmh / 3.6, shoe=scn.shoegear(), nominal_force=scn.nominal_contact_force,
                         profile=scn.rail.profile_model(), contact_stiffness=scn.run.contact_stiffness,
                         time_step=scn.run.time_step, output_points=scn.run.output_points,
                         rail_damping=scn.rail.rayleigh_damping, engine=engine)


@pytest.mark.parametrize("kmh", [60, 100, 160])
def test_compiled_engine_matches_the_python_stepper_on_the_paper_scenario(kmh):
    a, b = _paper_pass(kmh, "python"), _paper_pass(kmh, "numba")
    # issue #13: same results to 1e-6 N. Only the order of round-off differs (substitution written out vs
    # LAPACK pbtrs, K_eff⁻¹ columns for the unit load); 60 and 160 km/h lose contact (1 and 11 times), which
    # amplifies it most: measured 1.5e-8 N (160), 4.5e-7 N (60)
    assert np.max(np.abs(a.contact_force - b.contact_force)) < 1e-6
    assert np.max(np.abs(a.deflection - b.deflection)) < 1e-9          # 1e-6 N over k_c = 5e4 N/m: 2e-11 m
    assert np.max(np.abs(a.rail_u - b.rail_u)) < 1e-9
    np.testing.assert_array_equal(a.t, b.t)


def test_compiled_engine_matches_the_python_stepper_with_friction_stop_and_rail_damping():
    # every branch of the shoe step (stick, slip, stop penalty, cubic and quadratic laws) and the Rayleigh term
    rail = build_rail(23.2, EI, RHOA, [0.8, 4.4, 9.2, 14.0, 18.8, 22.4], 1e4, element_length=0.2)
    shoe = Shoegear(1.47, 260.6, 120.0, viscous_damping=0.5, coulomb_friction=0.4, stiction_force=0.9,
                    cubic_stiffness=-2e3, quadratic_damping=0.3, restitution=0.5)
    prof = Profile(np.array([0, 1.5, 20.2, 23.2]), np.array([60, 0, 0, 60]) * 1e-3)
    kw = dict(shoe=shoe, profile=prof, time_step=2e-4, x_end=8.0, rail_damping=(0.5, 2e-5), output_points=[2.4])
    a = simulate_pass(rail, 30.0, engine="python", **kw)
    b = simulate_pass(rail, 30.0, engine="numba", **kw)
    assert np.any(a.contact_force == 0) and np.any(a.deflection < 0)   # it does leave the rail and hit the stop
    # round-off only (the friction decision could flip on a tie: it does not)
    assert np.max(np.abs(a.contact_force - b.contact_force)) < 1e-6
    assert np.max(np.abs(a.rail_acc - b.rail_acc)) < 1e-6


def test_whole_steps_reuse_the_factorised_rail_exactly():
    # the Monte Carlo's walks: steps of exactly h at every speed, the path ending within one step
    # after x_end, and the cached operators giving bit-for-bit what a fresh factorisation gives
    from shoerig.sim import passage

    rail = build_rail(23.2, EI, RHOA, [0.8, 4.4, 9.2, 14.0, 18.8, 22.4], 1e4, element_length=0.2)
    shoe = Shoegear(1.47, 260.6, 120.0, viscous_damping=2.73)
    prof = Profile(np.array([0, 3, 20.2, 23.2]), np.array([60, 0, 0, 60]) * 1e-3)
    kw = dict(shoe=shoe, profile=prof, time_step=2e-4, x_end=9.0, rail_damping=(0.4, 5e-5),
              contact_damping_ratio=0.1, whole_steps=True)
    runs = {}
    for v in (11.1, 30.0, 11.1):
        r = simulate_pass(rail, v, **kw)
        assert np.all(np.diff(r.t) == pytest.approx(2e-4, rel=1e-12))   # h itself, not a shortened one
        assert 9.0 <= r.x[-1] < 9.0 + v * 2e-4 + 1e-9                     # at most one step beyond x_end
        assert passage._OPERATORS[0].h == 2e-4                             # one entry, at this h
        runs.setdefault(v, []).append(r.contact_force)
    passage._OPERATORS.clear()
    fresh = simulate_pass(rail, 11.1, **kw).contact_force
    assert np.array_equal(runs[11.1][0], runs[11.1][1])    # a cache hit: the same numbers
    assert np.array_equal(runs[11.1][0], fresh)            # and the same as a fresh factorisation

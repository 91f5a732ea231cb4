"""The shoegear physics against closed-form solutions."""

import math

import numpy as np
import pytest

from shoerig.errors import ParameterError
from shoerig.shoegear import (Lever, LoadProtocol, Shoegear, decay_time, free_response, natural_frequency,
                              rest_deflection, simulate, spring_force)

K = 260.0
M = 1.5
F0 = 120.0
W = math.sqrt(K / M)


def _peaks(traj, t0, t1, n=400_001):
    """Times and values of the local maxima of d(t), refined by a parabola."""
    t = np.linspace(t0, t1, n)
    d, _ = traj(t)
    i = np.nonzero((d[1:-1] > d[:-2]) & (d[1:-1] >= d[2:]))[0] + 1
    dt = t[1] - t[0]
    a, b, c = d[i - 1], d[i], d[i + 1]
    off = 0.5 * (a - c) / (a - 2 * b + c)
    return t[i] + off * dt, b - 0.25 * (a - c) * off


def test_lever_ratio_paper_values():
    lev = Lever()
    # paper §5: 11300 N/m at 65 mm seen at 428 mm; REFERENCE_VALUES: 260.6 N/m
    assert lev.plate_stiffness(11300.0) == pytest.approx(11300 * (65 / 428) ** 2, rel=1e-12)
    assert lev.plate_stiffness(11300.0) == pytest.approx(260.6, abs=0.05)  # printed to 0.1
    x, y = lev.plate_position(np.array([0.0, 0.030]))
    assert y[0] == pytest.approx(0.428 * math.sin(math.radians(7.06)), rel=1e-12)  # 52.6 mm
    assert y[0] - y[1] == pytest.approx(0.030, abs=1e-12)  # goes down by exactly the deflection
    assert np.hypot(x, y) == pytest.approx(0.428, rel=1e-12)  # on the arc


def test_linear_viscous_free_vibration_matches_closed_form():
    zeta = 0.04
    c = 2 * zeta * math.sqrt(K * M)
    shoe = Shoegear(M, K, F0, viscous_damping=c)
    P0, P1 = 140.0, 130.0
    d0 = (P0 - F0) / K
    traj = simulate(shoe, LoadProtocol.step(0.0, P0, P1), 4.0, d0=d0)
    # closed form: x = e^{-ζωt}(A cos ωd t + B sin ωd t) about the new equilibrium
    wd = W * math.sqrt(1 - zeta**2)
    deq = (P1 - F0) / K
    A = d0 - deq
    B = zeta * W * A / wd
    t = np.linspace(0, 4.0, 20001)
    exact = deq + np.exp(-zeta * W * t) * (A * np.cos(wd * t) + B * np.sin(wd * t))
    d, _ = traj(t)
    assert np.max(np.abs(d - exact)) < 1e-9  # DOP853 at rtol 1e-10 on a 38 mm motion
    tp, dp = _peaks(traj, 0.05, 4.0)
    period = np.diff(tp)
    assert period == pytest.approx(2 * math.pi / wd, rel=1e-6)  # parabolic peak refinement
    delta = np.log((dp[:-1] - deq) / (dp[1:] - deq))
    assert delta == pytest.approx(2 * math.pi * zeta / math.sqrt(1 - zeta**2), rel=1e-5)


def test_coulomb_free_vibration_closed_form():
    fc = 0.5
    shoe = Shoegear(M, K, F0, coulomb_friction=fc)
    P0, P1 = 140.0, 130.0
    d0 = (P0 - fc - F0) / K  # at rest at the loading edge of the band
    traj = simulate(shoe, LoadProtocol.step(0.0, P0, P1), 10.0, d0=d0)
    deq = (P1 - F0) / K
    a = fc / K
    # each half cycle is a harmonic arc about deq ± a; extrema drop by 2a per half cycle
    A0 = d0 - deq
    n_half = math.ceil((A0 - a) / (2 * a))
    x_final = (-1) ** n_half * (A0 - 2 * n_half * a)
    assert traj.at_rest
    d_end, v_end = traj.final_state
    assert d_end - deq == pytest.approx(x_final, abs=1e-9)
    assert abs(d_end - deq) <= a + 1e-12  # stops inside the dead band ±Fc/k
    stick_t = [e[0] for e in traj.events if e[1] == "stick"]
    assert len(stick_t) == 1
    # motion ends after n_half half periods (the frequency is the undamped one)
    assert stick_t[0] == pytest.approx(n_half * math.pi / W, abs=1e-8)
    tp, dp = _peaks(traj, 0.05, stick_t[0] - 1e-3)
    drops = -np.diff(dp)
    assert drops == pytest.approx(4 * fc / K, abs=1e-9)  # 4 Fc / k per cycle


def test_stiction_holds_until_breakaway_then_slides_with_coulomb():
    fc, fs = 0.4, 1.0
    shoe = Shoegear(M, K, F0, coulomb_friction=fc, stiction_force=fs)
    d0 = 0.03
    P_eq = float(spring_force(d0, shoe))
    # a change smaller than the break-away force: nothing moves
    traj = simulate(shoe, LoadProtocol.step(0.1, P_eq, P_eq - 0.9), 1.0, d0=d0)
    d, v = traj(np.linspace(0, 1, 101))
    assert np.all(d == d0) and np.all(v == 0)
    # a slow ramp: it breaks away exactly when the net force reaches Fs
    rate = 2.0
    traj = simulate(shoe, LoadProtocol((0.0, 1.0), (P_eq, P_eq + rate)), 1.0, d0=d0)
    slip = [e for e in traj.events if e[1] == "slip"]
    assert slip[0][0] == pytest.approx(fs / rate, abs=1e-8)  # placed 2e-9 N past the edge: 1e-9 s
    # after a slip it overshoots and sticks again: stick-slip
    assert any(e[1] == "stick" for e in traj.events)


def test_stop_holds_plate_below_threshold_and_impacts_with_restitution():
    e = 0.5
    shoe = Shoegear(M, K, F0, viscous_damping=0.0, restitution=e)
    # below the threshold the stop holds the plate
    traj = simulate(shoe, LoadProtocol.constant(F0 - 5), 1.0)
    assert traj.final_state == (0.0, 0.0)
    # released from 20 mm with no load beyond the preload level: it flies to the stop
    d0 = 0.02
    traj = simulate(shoe, LoadProtocol.constant(F0 - 10), 2.0, d0=d0)
    impacts = [ev for ev in traj.events if ev[1] == "impact"]
    assert len(impacts) >= 2
    # energy: the first arrival speed follows from the work of the net force
    #   1/2 m v^2 = ∫ (k d + 10) dd from 0 to d0
    v1 = -math.sqrt(2 * (0.5 * K * d0**2 + 10 * d0) / M)
    assert impacts[0][3] == pytest.approx(v1, rel=1e-8)
    # the next arrival after a rebound with e·|v1| (ballistic under constant + spring force)
    # has the same speed as it left with (no damping): e·|v1|
    assert impacts[1][3] == pytest.approx(-e * abs(v1), rel=1e-7)
    assert traj.final_state == (0.0, 0.0)  # chatter ends at rest on the stop
    assert any(ev[1] == "rest_on_stop" for ev in traj.events)


@pytest.mark.parametrize("k3", [8e3, -8e3])  # the random draws reach ±8e3
def test_cubic_stiffness_equilibrium_and_small_oscillation_frequency(k3):
    shoe = Shoegear(M, K, F0, cubic_stiffness=k3)
    P = 135.0
    d = rest_deflection(P, shoe)
    assert float(spring_force(d, shoe)) == pytest.approx(P, rel=1e-13)
    f = natural_frequency(shoe, d)
    assert f == pytest.approx(math.sqrt((K + 3 * k3 * d**2) / M) / (2 * math.pi), rel=1e-13)
    # a 0.05 mm oscillation about it has that frequency (amplitude effect ~ (A/d)^2 ~ 1e-6)
    traj = simulate(shoe, LoadProtocol.constant(P), 5.0, d0=d + 5e-5)
    tp, _ = _peaks(traj, 0.01, 5.0)
    assert 1 / np.mean(np.diff(tp)) == pytest.approx(f, rel=1e-4)


def test_energy_balance_with_all_dissipation():
    # every dissipative term at once; the work they do must equal the energy lost
    shoe = Shoegear(M, K, F0, cubic_stiffness=2e4, viscous_damping=0.8, quadratic_damping=4.0,
                    coulomb_friction=0.3)
    P = 130.0
    traj = simulate(shoe, LoadProtocol.constant(P), 3.0, d0=0.07)
    t = np.linspace(0, 3.0, 300_001)
    d, v = traj(t)

    def energy(d, v):  # kinetic + spring potential − work potential of the constant load
        return 0.5 * M * v**2 + F0 * d + 0.5 * K * d**2 + 0.25 * shoe.cubic_stiffness * d**4 - P * d

    power = shoe.viscous_damping * v**2 + shoe.quadratic_damping * np.abs(v) ** 3 + 0.3 * np.abs(v)
    dissipated = np.sum(0.5 * (power[1:] + power[:-1]) * np.diff(t))
    lost = energy(d[0], v[0]) - energy(d[-1], v[-1])
    assert dissipated == pytest.approx(lost, rel=1e-6)  # trapezoid rule at 10 µs steps


def test_decay_time_definition():
    t = np.linspace(0, 10, 10001)
    d = 0.005 * np.exp(-t) * np.cos(2 * np.pi * 3 * t) + 0.02
    d[t < 1] = 0.02  # the load changes at t = 1
    d = np.where(t >= 1, 0.02 + 0.005 * np.exp(-(t - 1)) * np.cos(2 * np.pi * 3 * (t - 1)), d)
    td = decay_time(t, d, 1.0, 0.02, band=1e-3)
    # the last |x| >= 1 mm is at a peak of the cosine before the envelope drops below 1 mm
    env_cross = math.log(5.0)  # 5 mm · e^{-τ} = 1 mm
    assert td <= env_cross + 1e-9
    assert td >= env_cross - 1 / 6 - 1e-3  # within half a period (1/6 s) before it
    assert decay_time(t, np.full_like(t, 0.02), 1.0, 0.02) == 0.0


def test_bad_parameters_are_refused():
    with pytest.raises(ParameterError):
        Shoegear(-1.0, K, F0)
    with pytest.raises(ParameterError):
        Shoegear(M, K, F0, coulomb_friction=1.0, stiction_force=0.5)
    with pytest.raises(ParameterError):
        LoadProtocol((1.0, 0.0), (1.0, 2.0))


def test_load_protocol_step_is_right_continuous():
    p = LoadProtocol.step(0.5, 140.0, 130.0)
    assert p.value_before(0.5) == 140.0
    assert p.value_after(0.5) == 130.0
    assert list(p([0.0, 0.49, 0.5, 2.0])) == [140.0, 140.0, 130.0, 130.0]


@pytest.mark.parametrize("kw", [
    dict(viscous_damping=0.6),
    dict(coulomb_friction=0.5),
    dict(viscous_damping=0.3, coulomb_friction=0.4, stiction_force=0.9),
    dict(viscous_damping=0.2, restitution=0.5),
])
def test_closed_form_path_equals_the_numerical_one(kw):
    # the fast exact path (closed-form arcs) against DOP853 at rtol 1e-10
    shoe = Shoegear(M, K, F0, **kw)
    load = LoadProtocol.step(0.2, 140.0, 123.0 if "restitution" in kw else 130.0)
    d0 = rest_deflection(140.0, shoe, +1)
    a = simulate(shoe, load, 4.0, d0=d0, method="analytic")
    n = simulate(shoe, load, 4.0, d0=d0, method="numeric")
    t = np.linspace(0, 4.0, 8001)
    assert np.max(np.abs(a(t)[0] - n(t)[0])) < 1e-8  # [m]: both exact to far below a camera's reach
    assert [e[1] for e in a.events] == [e[1] for e in n.events]


@pytest.mark.parametrize("kw, after", [
    (dict(cubic_stiffness=2e4, viscous_damping=0.5), 130.0),
    (dict(cubic_stiffness=-3e3, coulomb_friction=0.3, stiction_force=0.5), 130.0),
    (dict(quadratic_damping=2.0, viscous_damping=0.1), 130.0),
    (dict(cubic_stiffness=3e4, coulomb_friction=0.2, restitution=0.4), 121.0),   # stop impacts
    (dict(viscous_damping=0.3, restitution=0.6), 121.0),                         # many impacts
    (dict(coulomb_friction=0.6, stiction_force=1.5), 131.0),                      # stops a reversal early
])
def test_compiled_free_response_equals_dop853(kw, after):
    # the identification's model of a free-vibration record, against the event-driven DOP853 path
    shoe = Shoegear(M, K, F0, **kw)
    d0 = rest_deflection(140.0, shoe)
    t = np.linspace(0.0, 6.0, 601)  # 100 frames a second, the first 0.5 s before the release
    n = simulate(shoe, LoadProtocol.constant(after), 6.0, d0=d0, t0=0.5, method="numeric")
    ref = np.where(t >= 0.5, n(np.maximum(t, 0.5))[0], d0)
    got = free_response(shoe, after, 0.5, d0, t)
    # RK4 at 400 steps a period plus cubic Hermite between steps: ~1e-9 of the swing;
    # 5e-9 m is a two-hundredth of the tracker's 1 µm noise
    assert np.max(np.abs(got - ref)) < 5e-9
    if "restitution" in kw:
        assert any(e[1] == "impact" for e in n.events)  # the case does test the stop

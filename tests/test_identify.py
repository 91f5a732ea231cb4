"""Identification against the virtual rig's truth: the pipeline must name the hidden effect.

The records here are the virtual rig's true plate positions plus 1 µm of
white noise (the tracker's error on the paper campaign is 0.9 µm RMS), so
these check the identification itself; the video pipeline is checked in
test_vision.py.
"""

import math

import numpy as np
import pytest

from shoerig.identify.dynamic import identify_dynamic, oscillation_frequency
from shoerig.identify.static import StaticPoint, identify_static
from shoerig.rig.virtual import draw_config, preset, simulate_dynamic, simulate_static

NOISE = 1e-6  # [m]


def _records(cfg, seed):
    rng = np.random.RandomState(seed)
    pts = []
    for st in cfg.static_tests:
        _, _, d = simulate_static(cfg, st, np.arange(20) / cfg.fps)
        y = -(d + rng.normal(0, NOISE, d.shape))  # height: up is positive, the stop at 0
        pts.append(StaticPoint(st.load, st.direction, float(np.mean(y)), float(np.std(y)), len(y)))
    test = cfg.dynamic_tests[0]
    traj, _ = simulate_dynamic(cfg, test)
    t = np.arange(int(round(test.duration * cfg.fps))) / cfg.fps
    d = traj(t)[0] + rng.normal(0, NOISE, t.shape)
    return pts, t, d, test


def _identify(cfg, seed):
    pts, t, d, test = _records(cfg, seed)
    S = identify_static(pts, cfg.lever)
    R = identify_dynamic(t, d, stiffness=S.plate_stiffness, threshold_force=S.threshold_force,
                         load_before=test.load_before, load_after=test.load_after,
                         cubic_stiffness=S.cubic_stiffness, weighed_mass=cfg.weighed_mass,
                         static_friction=S.friction_force,
                         static_rest_force=S.max_rest_force, static_stick_slip=S.stick_slip)
    return S, R


def _true_fn(shoe, d_rest):
    return math.sqrt((shoe.stiffness + 3 * shoe.cubic_stiffness * d_rest**2) / shoe.equivalent_mass) / (2 * math.pi)


@pytest.mark.parametrize("effects", [
    ("viscous_damping",),                      # naming friction here is a failure
    ("coulomb_friction",),
    ("viscous_damping", "coulomb_friction"),
    ("viscous_damping", "end_stop"),
    ("viscous_damping", "cubic_stiffness"),    # the seed draws a stiffening spring
    ("coulomb_friction", "cubic_stiffness"),
])
def test_hidden_effect_is_named_and_estimated(effects):
    seed = 1  # the analysis never sees it: it only sees the records
    cfg = draw_config(seed, effects)
    S, R = _identify(cfg, seed)
    shoe = cfg.shoe
    assert R.selected.effects == cfg.effects
    # the tolerances on noise-free-tracked data
    assert S.plate_stiffness == pytest.approx(shoe.stiffness, rel=0.005)
    assert R.natural_frequency == pytest.approx(_true_fn(shoe, R.rest_deflection), rel=0.002)
    p = R.selected.params
    if "coulomb_friction" in effects:
        assert p["coulomb_friction_N"] == pytest.approx(shoe.coulomb_friction, rel=0.03)
    if "viscous_damping" in effects:
        assert p["viscous_damping_N_s_per_m"] == pytest.approx(shoe.viscous_damping, rel=0.15)
    if "cubic_stiffness" in effects:
        assert p["cubic_stiffness_N_per_m3"] == pytest.approx(shoe.cubic_stiffness, rel=0.05)
    if "end_stop" in effects:
        assert p["restitution"] == pytest.approx(shoe.restitution, abs=0.05)
    # decay time of the selected model against the truth's (same definition), 0.05 s
    traj, _ = simulate_dynamic(cfg, cfg.dynamic_tests[0])
    from shoerig.shoegear import decay_time
    tt = np.arange(0, 40, 1e-3)
    dd = traj(tt)[0]
    if traj.at_rest or not np.isfinite(R.decay_time_selected):
        true_td = decay_time(tt, dd, cfg.dynamic_tests[0].t_change, traj.final_state[0])
        assert R.decay_time_selected == pytest.approx(true_td, abs=0.05)


@pytest.mark.parametrize("seed", [
    1,    # the free decay stops a reversal early: the decay shows the break-away force
    2,    # weak: the decay stops at the same reversal without it, only the static records show it
    15,   # the record ends before the plate stops; the static records rest beyond the sliding band
])
def test_stiction_is_named_and_bounded(seed):
    cfg = draw_config(seed, ["stiction"])
    S, R = _identify(cfg, seed)
    shoe = cfg.shoe
    assert R.selected.effects == ("coulomb_friction", "stiction")
    p = R.selected.params
    lo, hi = p["stiction_force_N_interval"]
    # the record bounds the break-away force to an interval, which must hold the truth ...
    assert lo <= shoe.breakaway_force <= hi
    # ... and not below the sliding friction (above it where the decay or the static rests prove it)
    assert lo >= p["coulomb_friction_N"]
    # with stiction the static records rest anywhere inside the band, not at its edges: the
    # slope is as good as that scatter allows (the pipeline then takes k from the decay centres,
    # test below); without stick-slip its standard error covers it (3 sigma)
    if not S.stick_slip:
        assert abs(S.plate_stiffness - shoe.stiffness) < 3 * S.plate_stiffness_stderr
    assert S.stick_slip or S.max_rest_force > p["coulomb_friction_N"]
    # the decay's amplitude drop per half cycle is 2 Fc / k: Fc carries k's static error, no more
    # (0.2 %: the noise-free-track frequency tolerance, the fit's own error is far below)
    assert p["coulomb_friction_N"] / shoe.coulomb_friction == pytest.approx(S.plate_stiffness / shoe.stiffness,
                                                                         rel=0.002)
    assert R.natural_frequency == pytest.approx(_true_fn(shoe, R.rest_deflection), rel=0.002)


def test_two_decay_centres_fix_the_stiffness_under_stiction():
    # with stick-slip the static slope is only as good as the band's scatter; the decays' centres
    # give k, as shoerig identify does it (identify_records, on tracks with correlated camera error)
    from _synthetic_tracks import campaign_tracks

    from shoerig.identify.records import identify_records

    cfg = draw_config(22, ["stiction"])
    assert len(cfg.dynamic_tests) == 3  # the rig films the same three records whatever it hides
    camp, st, dy, _ = campaign_tracks(cfg, 22, durations=(4.0, 3.0, 3.0))
    out = identify_records(camp, st, dy)
    static = out["static"]
    assert static["stick_slip"] and "plate_stiffness_static_N_per_m" in static
    # the 0.5 %: the centres are placed to the frame noise (~1 µm over ~20 mm apart)
    assert static["plate_stiffness_N_per_m"] == pytest.approx(cfg.shoe.stiffness, rel=0.005)
    assert static["threshold_force_N"] == pytest.approx(cfg.shoe.threshold_force, abs=0.1)  # [N]


def test_joint_fit_fixes_a_cubic_spring_under_stiction():
    # stick-slip statics hide the spring's slope and curvature; no single decay fixes the force
    # scale (every force and the mass can be scaled together), but the records at different
    # loads do when fitted together with shared parameters (identify.joint)
    from _synthetic_tracks import campaign_tracks

    from shoerig.identify.records import identify_records

    cfg = draw_config(2037, ("coulomb_friction", "stiction", "cubic_stiffness"))
    camp, st, dy, _ = campaign_tracks(cfg, 2037, durations=(4.0, 3.0, 3.0))
    out = identify_records(camp, st, dy)
    static, joint, shoe = out["static"], out["joint"], cfg.shoe
    assert static["stick_slip"] and "decays" in static["stiffness_source"]
    # the static slope is off by far more than the joint fit's error (shows the test can fail)
    assert abs(static["plate_stiffness_static_N_per_m"] / shoe.stiffness - 1) > 0.01
    # 0.1 %: the shared scale error of the camera (1e-4) and the lens residual over the swings
    assert static["plate_stiffness_N_per_m"] == pytest.approx(shoe.stiffness, rel=1e-3)
    assert joint["parameters"]["equivalent_mass_kg"] == pytest.approx(shoe.equivalent_mass, rel=1e-3)
    # 1 %: k3 is the curvature of a law seen over ~50 mm of swings, three records
    assert static["cubic_stiffness_N_per_m3"] == pytest.approx(shoe.cubic_stiffness, rel=0.01)
    assert set(out["selection"]["effects"]) == {"coulomb_friction", "stiction", "cubic_stiffness"}
    assert len(joint["records"]) >= 2  # the scale needs two loads


def test_static_records_without_stiction_do_not_scatter():
    # dry friction alone: a slowly approached plate rests at the band's edge, so the points
    # sit on the two lines (naming stiction here would be a failure)
    cfg = draw_config(1, ["coulomb_friction"])
    S, R = _identify(cfg, 1)
    assert not S.stick_slip
    assert S.rms_residual < 0.2 * 0.02  # [N]: a fifth of the stick-slip threshold STICK_SLIP_MIN
    assert S.max_rest_force < cfg.shoe.coulomb_friction
    assert "stiction" not in R.selected.effects


def test_paper_preset_discrepancy_and_gain():
    cfg = preset("paper")
    S, R = _identify(cfg, 0)
    # what the paper measured: 2.1 Hz from 0.474/0.470/0.472 s, settling in 2.7 s
    assert R.oscillation_frequency == pytest.approx(1 / 0.472, rel=0.002)
    assert R.decay_time_measured == pytest.approx(2.7, abs=0.1)
    # the published (viscous) model fitted to the record settles far later than measured ...
    assert R.decay_time_baseline > 1.5 * R.decay_time_measured
    # ... and dry friction is named as the cause, with the gain measured
    assert "coulomb_friction" in R.selected.effects
    assert R.baseline.rms / R.selected.rms > 100
    assert abs(R.decay_time_selected - R.decay_time_measured) < 0.05
    assert R.decrement["r2_linear_decay"] > R.decrement["r2_geometric_decay"]
    assert "dry (Coulomb) friction" in R.diagnosis and "8.914 kg" in R.diagnosis
    assert R.selected.shoe.equivalent_mass == pytest.approx(1.471, rel=0.002)  # not the weighed 8.914 kg


def test_static_identification_closed_form():
    # loading and unloading at exactly the band edges: F0, k and Fc come back exactly
    from shoerig.shoegear import Lever
    k, F0, Fc = 260.0, 120.0, 0.4
    pts = []
    for P in (110.0, 125.0, 130.0, 135.0, 140.0):
        for s, name in ((1, "loading"), (-1, "unloading")):
            dd = max(0.0, (P - s * Fc - F0) / k)
            pts.append(StaticPoint(P, name, -dd, 1e-6, 20))
    S = identify_static(pts, Lever())
    assert S.plate_stiffness == pytest.approx(k, rel=1e-9)
    assert S.threshold_force == pytest.approx(F0, rel=1e-9)
    assert S.friction_force == pytest.approx(Fc, rel=1e-9)
    assert not S.cubic_supported
    assert S.spring_stiffness == pytest.approx(k * (428 / 65) ** 2, rel=1e-9)
    row = next(r for r in S.table if r["load_N"] == 130.0)
    assert row["measured_mm"] == pytest.approx(10 / k * 1e3, rel=1e-9)  # mean of the two edges


def test_oscillation_frequency_from_crossings():
    t = np.arange(0, 4, 0.01)
    f = 2.1
    d = 0.03 * np.exp(-0.3 * t) * np.cos(2 * np.pi * f * t)
    fo, periods = oscillation_frequency(t, d, 0.0)
    assert len(periods) == 3
    # damped frequency, crossings interpolated linearly between 10 ms frames
    assert fo == pytest.approx(math.sqrt((2 * np.pi * f) ** 2 - 0.3**2) / (2 * np.pi), rel=1e-3)


def test_frequency_from_the_moving_part_only():
    # a plate that sticks at its first reversal (a small release with stiction), filmed by a
    # camera whose correlated error wanders by a few µm (AR(1), 0.2 s): those wiggles pass the
    # frames' own scatter but are no cycles; the frequency comes from the motion alone
    from shoerig.identify.selection import _analyse
    from shoerig.identify.signal import last_moving_time, locate_change, noise_level

    fps, w = 100.0, 2 * math.pi * 2.29          # [1/s], [rad/s] (set 27, draw 1 of the video run)
    t = np.arange(500) / fps
    tc, amp = 0.5, 5.5e-3                       # [s], [m]: half the 11 mm swing
    s = np.clip(t - tc, 0.0, math.pi / w)       # at rest, half a cycle, stuck at the reversal
    d = 0.1 + amp * (1 - np.cos(w * s))
    rng = np.random.default_rng(27)
    wander = np.zeros_like(t)
    for i in range(1, t.size):                  # AR(1), correlation time 0.2 s, 3 µm rms
        wander[i] = 0.95 * wander[i - 1] + rng.normal(0, 3e-6 * math.sqrt(1 - 0.95**2))
    d = d + wander + rng.normal(0, 0.5e-6, t.size)
    t0 = locate_change(t, d, noise_level(d))[0]
    f_all, p_all = oscillation_frequency(t, d, t0)
    assert p_all and abs(f_all / 2.29 - 1) > 0.2       # the wiggles, counted as cycles: far off
    t_still = last_moving_time(t, d, noise_level(d))
    assert abs(t_still - (tc + math.pi / w)) < 0.02    # the stop, within two frames
    assert np.isnan(oscillation_frequency(t, d, t0, t_still)[0])   # under a full period: none
    # the fit then starts from the time to the one extremum: a half period
    rec = _analyse(t, d, 240.0, 121.0, 131.0, 0.0)[0]
    assert abs(rec.w0 / w - 1) < 0.05                  # (stuck a frame or two after the reversal)

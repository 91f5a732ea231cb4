"""The selection over every effect set, against the real (correlated) error, on tracks it was not built around.

The campaigns here are the virtual rig's true plate positions with a
realistic *correlated* camera error (AR(1), drift, lens residual,
quantisation, scale: tests/_synthetic_tracks.py), identified jointly over the
rig's three records by :func:`shoerig.identify.records.identify_records`, as
``shoerig identify`` does. The effect sets are drawn uniformly from all 40
combinations by seeds the analysis never sees.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from _synthetic_tracks import campaign_tracks, expected_effects
from shoerig.identify.records import identify_records
from shoerig.identify.selection import effect_sets, fit_record
from shoerig.identify.significance import PRACTICAL
from shoerig.rig.virtual import ALL_EFFECT_SETS, draw_config, simulate_dynamic

DURATIONS = (4.0, 3.0, 3.0)  # [s] of the three records (shortened: the test budget)


def _identify(cfg, seed, level=1.0):
    camp, st, dy, truth = campaign_tracks(cfg, seed, level=level, durations=DURATIONS)
    return identify_records(camp, st, dy), truth


def test_every_physically_meaningful_set_is_a_candidate():
    sets = effect_sets()
    assert len(sets) == len(set(sets)) == 40
    # the identification's enumeration and the rig's (written independently) are the same sets
    assert set(sets) == set(ALL_EFFECT_SETS)
    for s in sets:
        assert "stiction" not in s or "coulomb_friction" in s
        assert set(s) & {"viscous_damping", "coulomb_friction"}
    assert set(PRACTICAL) == {e for s in sets for e in s}


def test_the_search_reaches_every_set():
    # one record that shows everything (it meets the stop; its static curvature is given): every
    # one of the 40 sets is fitted, or stands for a fitted one it cannot be told from, or carries
    # the reason it was not fitted; and the stiction sets the search did not start from are
    # reached from the best stiction fit's neighbours
    cfg = draw_config(4, ("viscous_damping", "coulomb_friction", "stiction", "end_stop", "cubic_stiffness"))
    test = cfg.dynamic_tests[0]
    traj, _ = simulate_dynamic(cfg, test)
    t = np.arange(int(3.0 * cfg.fps)) / cfg.fps
    d = traj(t)[0] + np.random.default_rng(0).normal(0, 1e-6, t.shape)
    rf = fit_record(t, d, stiffness=cfg.shoe.stiffness, threshold_force=cfg.shoe.threshold_force,
                    load_before=test.load_before, load_after=test.load_after,
                    cubic_stiffness=cfg.shoe.cubic_stiffness)
    assert rf.reaches_stop
    assert set(rf.fits) == set(effect_sets())
    for s, f in rf.fits.items():
        assert f.status in ("fitted", "not_fitted", "failed"), s
        if f.status != "fitted":
            assert f.reason, s
    fitted = {s for s, f in rf.fits.items() if f.status == "fitted"}
    assert len(fitted) >= 30
    assert rf.value(cfg.effects) is not None  # the truth is reached


@pytest.mark.parametrize("seed", [101, 102, 103, 104, 105, 106])
def test_hidden_effect_set_drawn_from_all_combinations_is_named(seed):
    cfg = draw_config(seed)  # uniform over the 40 sets
    out, truth = _identify(cfg, seed)
    sel = out["selection"]
    exp = expected_effects(cfg, truth)
    negligible = {n["effect"] for n in sel["negligible"]}
    named = set(sel["effects"])
    # never a wrong name; an effect present may only be missing when reported negligible
    assert named <= set(exp), (cfg.effects, sel)
    assert set(exp) - named <= negligible, (cfg.effects, sel)
    for rec in out["dynamic"]:
        assert rec["selected"]["effects"] == [e for e in sel["effects"] if e not in rec["selected"]["not_shown"]] \
            + (["unexplained"] if rec["name"] in sel["unexplained"] else [])


@pytest.mark.parametrize("seed", [201, 202])
def test_pure_viscous_draws_name_nothing_else_and_are_not_unexplained(seed):
    cfg = draw_config(seed, ("viscous_damping",))
    out, _ = _identify(cfg, seed)
    assert out["selection"]["effects"] == ["viscous_damping"]
    assert out["selection"]["unexplained"] == []  # on correlated camera error: never "unexplained"
    for rec in out["dynamic"]:
        assert "published" not in rec  # a random rig is not the paper's, whatever its lever
        assert rec["error_model"]["correlation_time_frames"] > 1.5  # the error is correlated, and seen to be
        assert len(rec["residual"]["residual_mm"]) == rec["frames_used"]
    json.dumps(out)  # the result serialises as it is


@pytest.mark.parametrize("effect, magnitude", [
    ("coulomb_friction", 0.6),       # [N]: far above the 1 % threshold: named
    ("cubic_stiffness", 12.0),       # [N/m^3]: 0.03 % over 75 mm travel (issue #12's case): not named
])
def test_magnitudes_near_the_practical_threshold(effect, magnitude):
    cfg = draw_config(301, ("viscous_damping", effect), magnitudes={effect: magnitude})
    out, truth = _identify(cfg, 301)
    sel = out["selection"]
    step = min(abs(t.load_after - t.load_before) for t in cfg.dynamic_tests)
    big = effect == "coulomb_friction" and magnitude > 0.05 * step
    assert set(sel["effects"]) <= {"viscous_damping", effect}
    if big:
        assert effect in sel["effects"]
    else:
        assert effect not in sel["effects"]
        for n in sel["negligible"]:
            assert n["bound"] >= n["value"] and n["threshold"] == PRACTICAL[n["effect"]][0]


def test_static_protocol_with_a_tiny_friction_force():
    # 0.01 N of friction under the protocol's 0.05 N/s ramp: the net force at a reversal leaves the
    # band by 0.4 mN and comes back within 16 ms, inside the solver's first step; the phase must not
    # end at its own starting instant (it did, for ever: "too many stick/slip phases")
    from shoerig.rig.virtual import StaticTest, simulate_static

    cfg = draw_config(502, ("viscous_damping", "coulomb_friction"), magnitudes={"coulomb_friction": 0.01})
    traj, _, d = simulate_static(cfg, StaticTest(131.4, "loading"), np.arange(20) / cfg.fps)
    assert traj.events[-1][1] == "stick"
    shoe = cfg.shoe
    net = 131.4 - (shoe.threshold_force + shoe.stiffness * d[-1])
    # at rest within the friction band (1e-6 N: the band's rounding tolerance and more)
    assert abs(net) <= shoe.coulomb_friction + 1e-6


def test_shoerig_identify_on_track_csvs(tmp_path, capsys):
    # CONTRACT §1 addition: records given as track CSVs (a laser sensor, an LVDT, another tracker)
    # instead of videos; no camera. The campaign says it is the paper's rig, so the published
    # model is compared (and only then)
    from shoerig.cli import main
    from shoerig.io import write_toml
    from shoerig.rig.virtual import preset

    cfg = preset("paper")
    camp, st, dy, _ = campaign_tracks(cfg, 7, durations=(3.5,))
    (tmp_path / "tracks").mkdir()
    rows = {"static": [], "dynamic": []}
    for rec in camp.static:
        tr = st[rec.index]
        name = f"tracks/static_{rec.index}.csv"
        tr.to_pandas()[["frame", "time_s", "y_mm"]].to_csv(tmp_path / name, index=False)
        rows["static"].append({"load_N": rec.load, "direction": rec.direction, "track": name})
    for rec in camp.dynamic:
        name = f"tracks/{rec.name}.csv"
        dy[rec.name].to_pandas()[["frame", "time_s", "y_mm"]].to_csv(tmp_path / name, index=False)
        rows["dynamic"].append({"name": rec.name, "track": name, "load_before_N": rec.load_before,
                                "load_after_N": rec.load_after})
    write_toml(tmp_path / "campaign.toml", {"campaign": {"name": "tracks", "paper_rig": True},
                                            "rig": {"pivot_to_plate_mm": 428.0, "pivot_to_spring_mm": 65.0},
                                            **rows})
    assert main(["identify", str(tmp_path), "--out", str(tmp_path / "out"), "--quiet"]) == 0
    ident = json.loads((tmp_path / "out" / "identification.json").read_text())
    assert ident["selection"]["effects"] == ["viscous_damping", "coulomb_friction"]
    assert "published" in ident["dynamic"][0]
    assert ident["static"]["plate_stiffness_N_per_m"] == pytest.approx(cfg.shoe.stiffness, rel=0.002)
    assert not (tmp_path / "out" / "camera.json").exists()


class _Fit:
    def __init__(self, fc, se, effects=("viscous_damping", "coulomb_friction")):
        self.effects, self.params, self.stderr = effects, {"coulomb_friction_N": fc}, {"coulomb_friction_N_stderr": se}


class _Rec:
    def __init__(self, fit):
        self._fit = fit

    def fit(self, effects):
        return self._fit


def test_campaign_friction_is_not_one_record_in_a_wrong_basin():
    from shoerig.identify.selection import campaign_friction

    # seed 1448's three records: the short small release traded its friction against its centre,
    # with the smallest Jacobian standard error of the three
    recs = [_Rec(_Fit(0.782, 3e-5)), _Rec(_Fit(0.733, 1.5e-5)), _Rec(_Fit(0.782, 3.9e-5))]
    fc, se = campaign_friction(recs, ("viscous_damping", "coulomb_friction"))
    assert fc == pytest.approx(0.782, abs=1e-12)  # the median of the three: exactly the middle value
    assert se == pytest.approx(3e-5, abs=1e-12)  # the median standard error: exactly the middle one
    assert campaign_friction(recs, ("viscous_damping",)) is None  # no sliding friction in the set


def test_sliding_friction_with_a_stop_gets_no_stiction_from_the_statics():
    # issue #12 seed 1633 (viscous + Coulomb + stop, draw 4 of its set in the benchmark): the small
    # release's own friction was 0.62 N against 0.777 N in the other records and 0.773 N at rest in
    # the statics, and stiction was named from that gap
    eff = ALL_EFFECT_SETS[(1633 - 1000) // 37]  # the benchmark's seed = 1000 + 37 j + i
    assert set(eff) == {"viscous_damping", "coulomb_friction", "end_stop"}
    cfg = draw_config(1633, eff)
    camp, st, dy, truth = campaign_tracks(cfg, 1633, durations=(5.0, 4.0, 4.0))  # the benchmark's records
    out = identify_records(camp, st, dy)
    assert tuple(out["selection"]["effects"]) == expected_effects(cfg, truth)


def test_a_stop_met_between_frames_is_within_reach():
    from shoerig.identify.selection import STOP_REACH, _closest_approach

    t = np.arange(0.0, 1.0, 0.01)  # 100 fps
    w = 2 * np.pi * 5.0
    # the plate meets the stop (deflection 0) at 1.1 m/s at t = 0.1035 s, between two frames, and rebounds
    hit = 0.70 * 0.05 * np.abs(np.sin(w * (t - 0.1035)))
    assert np.min(hit) > STOP_REACH  # the frames alone never see it closer than 1.5 mm
    assert _closest_approach(t, hit, 0.0) < STOP_REACH
    # a plate that turns 3 mm short of the stop (20 mm amplitude) is slow there: its bound stays
    # out of reach and never above its lowest frame
    turn = 0.003 + 0.02 * (1 - np.cos(w * t))
    assert STOP_REACH < _closest_approach(t, turn, 0.0) <= 0.003


def test_rescaled_fits_are_the_same_motion():
    """The second pass carries a record's fits to the joint fit's stiffness by scaling every force
    (selection.rescale_record): the trajectory is unchanged to rounding, forces scale, a restitution
    and a stop position do not."""
    from shoerig.identify.fitting import _simulate_record
    from shoerig.identify.selection import rescale_record

    cfg = draw_config(2039, ("coulomb_friction", "stiction", "cubic_stiffness", "end_stop"))
    camp, st, dy, truth = campaign_tracks(cfg, 2039, durations=(3.0, 3.0, 3.0))
    rec = camp.dynamic[0]
    tr = dy[rec.name]
    d = -tr.y * 1e-3
    d = d - d.min() + 1e-3
    k = cfg.shoe.stiffness * 1.1
    rf = fit_record(tr.time, d, stiffness=k, threshold_force=cfg.shoe.threshold_force,
                    load_before=rec.load_before, load_after=rec.load_after,
                    sets=[("coulomb_friction",), ("coulomb_friction", "end_stop"),
                          ("coulomb_friction", "stiction"), ("coulomb_friction", "stiction", "end_stop")])
    new = rescale_record(rf, cfg.shoe.stiffness, cfg.shoe.threshold_force)
    sigma = cfg.shoe.stiffness / k
    assert new.rec.base["k"] == cfg.shoe.stiffness
    for s, f in rf.fits.items():
        g = new.fits[s]
        if getattr(f, "status", "") != "fitted":
            continue
        a = _simulate_record(f.shoe, f.t_change, f.d_start, rec.load_after, tr.time)
        b = _simulate_record(g.shoe, g.t_change, g.d_start, rec.load_after, tr.time)
        assert np.max(np.abs(a - b)) < 1e-9  # [m]: the same motion (integration rounding only)
        assert g.rms == f.rms
        assert g.params["coulomb_friction_N"] == pytest.approx(sigma * f.params["coulomb_friction_N"], rel=1e-12)
        assert g.shoe.equivalent_mass == pytest.approx(sigma * f.shoe.equivalent_mass, rel=1e-12)
        if "restitution" in f.params:
            assert g.params["restitution"] == f.params["restitution"]


def test_stiction_practical_value_is_the_middle_of_its_interval():
    """A break-away force bounded to [lo, hi) has no estimate inside that interval; the practical
    value is the fit's own (the middle), the bound the upper end: a break-away force that the record
    bounds to 0.8 %-83 % of the step is not negligible (issue #12, seed 2039)."""
    from types import SimpleNamespace

    from shoerig.identify.significance import practical_measure

    step = 10.0
    f = SimpleNamespace(params={"coulomb_friction_N": 0.4, "stiction_force_N": 4.5,
                                "stiction_force_N_interval": [0.48, 8.7]}, stderr={})
    value, bound = practical_measure(f, "stiction", step, 0.07)
    assert value == pytest.approx((0.5 * (0.48 + 8.7) - 0.4) / step)
    assert bound == pytest.approx((8.7 - 0.4) / step)
    assert value > PRACTICAL["stiction"][0]
    small = SimpleNamespace(params={"coulomb_friction_N": 0.4, "stiction_force_N": 0.45,
                                    "stiction_force_N_interval": [0.42, 0.48]}, stderr={})
    assert practical_measure(small, "stiction", step, 0.07)[0] < PRACTICAL["stiction"][0]


def test_a_shoe_that_never_shows_a_full_period_is_identified():
    # heavy viscous + quadratic damping and 0.65 N of friction (the draw behind set 11 of the
    # through-video run, refused before): no record shows a full period, so no record's
    # frequency can start the others; the half periods between extrema start the fits
    from shoerig.identify.signal import locate_change, noise_level, oscillation_frequency

    effects = ("viscous_damping", "coulomb_friction", "quadratic_damping")
    cfg = draw_config(5452, effects)
    camp, st, dy, truth = campaign_tracks(cfg, 5452, durations=DURATIONS)
    for tr in dy.values():
        d = -tr.y
        assert np.isnan(oscillation_frequency(tr.time, d, locate_change(tr.time, d, noise_level(d))[0])[0])
    out = identify_records(camp, st, dy)
    assert tuple(out["selection"]["effects"]) == expected_effects(cfg, truth) == effects
    f_true = np.sqrt(cfg.shoe.stiffness / cfg.shoe.equivalent_mass) / (2 * np.pi)
    for r in out["dynamic"]:
        # 5× the goal for f_n (0.01 %): each record fits its own mass, and the smallest
        # (a 2.3 N step, one extremum) measured 0.011 %, the others 0.0004 %; a fit started in
        # the wrong half period lands percent off
        assert abs(r["natural_frequency_Hz"] / f_true - 1) < 5e-4, r["name"]


def test_a_cubic_term_of_opposite_signs_is_no_property_of_the_shoe():
    # through video (set 9 of draw 1, a viscous + Coulomb shoe), the three records' fits each
    # found a "significant" cubic term: +46 ± 8, -407 ± 86 and -5.8 ± 2.4 N/m³, and the sum of
    # their BIC named it. The shoe is the same in every record: opposite signs, each three
    # standard errors from zero, are the records' own errors.
    from types import SimpleNamespace

    from shoerig.identify.selection import signs_disagree

    def fit(v, se, e="cubic_stiffness", key="cubic_stiffness_N_per_m3"):
        return SimpleNamespace(params={key: v}, stderr={key + "_stderr": se},
                               effects=("viscous_damping", e), impacts=0)

    seen = [fit(46.0, 8.4), fit(-407.1, 86.4), fit(-5.77, 2.41)]
    assert signs_disagree(seen, "cubic_stiffness")
    assert not signs_disagree([fit(46.0, 8.4), fit(-5.77, 2.41), None], "cubic_stiffness")  # -5.77: 2.4 σ
    assert not signs_disagree([fit(-3000.0, 90.0), fit(-2800.0, 400.0)], "cubic_stiffness")   # one sign
    # a value the fit held (standard error 0: the campaign's law kept in a record that shows no
    # curvature; set 13 of draw 0, a true cubic, k3 -2824: -2798 ± 2.6, +528 held, -2817 ± 1.4)
    assert not signs_disagree([fit(-2798.2, 2.6), fit(528.4, 0.0), fit(-2816.7, 1.4)], "cubic_stiffness")
    # the other effects' parameters are ≥ 0 by their laws: never a sign to disagree on
    assert not signs_disagree([fit(1.0, 0.1, "viscous_damping", "viscous_damping_N_s_per_m"),
                               fit(-1.0, 0.1, "viscous_damping", "viscous_damping_N_s_per_m")], "viscous_damping")


def test_the_records_spread_scales_the_errors_of_a_shoe_constant():
    # the Birge ratio sqrt(chi2 / (m - 1)) about the precision-weighted mean, written out by hand
    from types import SimpleNamespace

    from shoerig.identify.significance import consistency_ratio, param_significant

    def fit(v, se, e="quadratic_damping", key="quadratic_damping_N_s2_per_m2"):
        return SimpleNamespace(params={key: v}, stderr={key + "_stderr": se},
                               effects=("viscous_damping", e), impacts=0)

    # two records: mean (1*1 + 4*0.25)/(1.25) = 1.6 with weights 1 and 0.25 (se 1 and 2);
    # chi2 = 1*(1-1.6)^2 + 0.25*(4-1.6)^2 = 0.36 + 1.44 = 1.8, m - 1 = 1
    a, b = fit(1.0, 1.0), fit(4.0, 2.0)
    assert consistency_ratio([a, b, None], "quadratic_damping") == pytest.approx(math.sqrt(1.8), rel=1e-12)
    # records that agree within their errors: never below 1 (the errors are not shrunk)
    assert consistency_ratio([fit(1.0, 1.0), fit(1.5, 1.0)], "quadratic_damping") == 1.0
    # one measurement, or a value held (standard error 0), is no spread
    assert consistency_ratio([fit(1.0, 0.1), fit(9.0, 0.0)], "quadratic_damping") == 1.0
    # the stop's restitution depends on the impact speed, stiction is an interval: not one number
    assert consistency_ratio([fit(0.2, 0.01, "end_stop", "restitution"),
                              fit(0.5, 0.01, "end_stop", "restitution")], "end_stop") == 1.0
    # issue #12's independent campaign c3: 0.44 +- 0.026 alone against three decays near zero
    seen = [fit(0.0017, 0.0051), fit(0.0068, 0.0019), fit(0.0002, 0.0015), fit(0.4404, 0.0264)]
    r = consistency_ratio(seen, "quadratic_damping")
    assert 9 < r < 11  # 9.8 by hand from these four numbers
    assert param_significant(seen[3], "quadratic_damping") and not param_significant(seen[3], "quadratic_damping", r)
    # a true term the records agree on stays, however precise they are (c5: 30 N s²/m² in all)
    true = [fit(29.988, 0.001), fit(30.036, 0.0022), fit(29.977, 0.0021), fit(30.006, 0.0189)]
    r = consistency_ratio(true, "quadratic_damping")
    assert r > 5 and all(param_significant(f, "quadratic_damping", r) for f in true)


def test_a_static_record_whose_marker_is_never_measured_is_left_out():
    # through video, sets 16 and 28 of draw 3, 13 of draw 2 and 17 of draw 1 were refused because one
    # static record's marker was measured in no frame (tilted past the detector's reach at that load,
    # or too faint): the other static records fix k and F0 as well, so it is left out and said so
    from dataclasses import replace

    from shoerig.errors import ShoerigInputError
    from shoerig.identify.records import MIN_STATIC_RECORDS
    from shoerig.rig.virtual import preset

    cfg = preset("paper")
    camp, st, dy, truth = campaign_tracks(cfg, 7, durations=(3.5,))
    full = identify_records(camp, st, dy)
    lost = camp.static[-1]
    n = len(st[lost.index].y)
    st2 = dict(st)
    st2[lost.index] = replace(st[lost.index], y=np.full(n, np.nan), quality=np.zeros(n))
    out = identify_records(camp, st2, dy)
    assert [r["name"] for r in out["static"]["records_left_out"]] == [Path(str(lost.video)).name]
    assert "not found in any frame" in out["static"]["records_left_out"][0]["reason"]
    assert full["static"]["records_left_out"] == []
    # k from one record fewer: the paper preset's static records are exact to ~1e-4 (their
    # scatter is the camera's noise), so 0.1 % is far outside what one record can move
    k, k0 = out["static"]["plate_stiffness_N_per_m"], full["static"]["plate_stiffness_N_per_m"]
    assert abs(k / k0 - 1) < 1e-3
    assert out["selection"]["effects"] == full["selection"]["effects"]
    # too few left: the error names the record
    for rec in camp.static[:len(camp.static) - MIN_STATIC_RECORDS + 1]:
        st2[rec.index] = replace(st[rec.index], y=np.full(len(st[rec.index].y), np.nan),
                                 quality=np.zeros(len(st[rec.index].y)))
    with pytest.raises(ShoerigInputError, match="not found in any frame"):
        identify_records(camp, st2, dy)


def test_a_release_below_the_threshold_is_started_from_its_flight():
    # random_protocol seed 1038 (viscous + quadratic, no restitution): both records release the
    # plate below its threshold, and it flies onto its stop and stays; no record oscillates. The
    # flight's time to the stop read as a half period started the fits at 2.2 times ω, and they
    # stayed 29-299 µm off. From rest at d0 the undamped plate meets the stop where
    # cos(ω t) = -d_eq / (d0 - d_eq), d_eq = (P - F0) / k < 0
    from shoerig.identify.selection import _flight_frequency
    from shoerig.shoegear import Shoegear, free_response

    shoe = Shoegear(equivalent_mass=1.5244, stiffness=239.21, threshold_force=103.94)
    w = math.sqrt(shoe.stiffness / shoe.equivalent_mass)
    t = np.arange(0.0, 3.6, 0.01)
    d0, load = 0.0245, 87.7
    d = free_response(shoe, load, 0.65, d0, t)
    d_eq = (load - shoe.threshold_force) / shoe.stiffness
    t_hit = math.acos(-d_eq / (d0 - d_eq)) / w
    w0 = _flight_frequency(t, d, 0.65, d0, 1e-6, shoe.stiffness, shoe.threshold_force, load)
    # the first frame on the stop is up to one frame interval after the impact (or within the
    # 0.5 mm above it that counts as there: 0.5 ms of flight at 1 m/s, 0.6 % of the 80 ms)
    assert w * t_hit / (t_hit + 0.01) <= w0 <= w * 1.01, (w0, w)
    # a record whose load stays above the threshold, or a plate that never gets there: not a flight
    assert _flight_frequency(t, d, 0.65, d0, 1e-6, shoe.stiffness, shoe.threshold_force, 110.0) is None
    assert _flight_frequency(t, np.full_like(t, d0), 0.65, d0, 1e-6, shoe.stiffness, shoe.threshold_force,
                             load) is None
    # and the record is fitted to its noise from there
    damped = Shoegear(equivalent_mass=1.5244, stiffness=239.21, threshold_force=103.94, viscous_damping=1.494,
                      quadratic_damping=7.4995)
    rng = np.random.default_rng(1038)
    d = free_response(damped, load, 0.65, d0, t) + rng.normal(0, 1e-6, t.size)
    rf = fit_record(t, d, stiffness=damped.stiffness, threshold_force=damped.threshold_force,
                    load_before=109.8, load_after=load)
    f = rf.fits[("viscous_damping", "quadratic_damping")]
    assert f.rms < 1.5e-6, f.rms   # the 1 µm drawn: the right motion leaves only it
    # (eight frames of flight do not fix the mass and the threshold apart: 1.80 kg and 108.2 N fit
    # them as well as the truth's 1.52 kg and 103.9 N; records that oscillate do)


def test_unexplained_is_judged_against_the_moving_markers_own_error():
    # independent campaign c2 (Coulomb + stop) through video: two decays fitted to 3.18 and 3.53
    # µm, their tracks' own error against the truth (3.21, 3.45 µm), were flagged "unexplained"
    # against still frames scattered by 0.4-0.6 µm: the tracker's error on a moving marker (the
    # pixel grid, the smear) is larger. The marker's scatter across its path while it moves
    # (1.5 µm there) witnesses that error; a structure beyond it is still flagged
    from shoerig.identify.selection import _unexplained
    from shoerig.shoegear import Shoegear, free_response

    shoe = Shoegear(equivalent_mass=1.45, stiffness=261.0, threshold_force=120.0, coulomb_friction=0.8)
    t = np.arange(0.0, 5.0, 0.01)
    rng = np.random.default_rng(2)
    d = free_response(shoe, 130.0, 0.3, 0.077, t)   # (Coulomb friction: still after 2.4 s, like c2's)
    # the tracker's error while the marker moves, correlated over frames (AR(1), 0.9 a frame: c2's
    # residuals had a correlation time of 9 frames), 8 µm rms along the motion and 4 across it
    moving = np.abs(np.gradient(d, t)) > 1e-4

    def ar(rms):
        e = np.zeros(t.size)
        for i in range(1, t.size):
            e[i] = 0.9 * e[i - 1] + rng.normal(0, rms * math.sqrt(1 - 0.81))
        return e * moving

    y = d + ar(8e-6) + rng.normal(0, 0.5e-6, t.size)
    x = 0.5 * (0.428 - np.sqrt(0.428**2 - d**2)) + ar(4e-6) + rng.normal(0, 0.5e-6, t.size)
    kw = dict(stiffness=shoe.stiffness, threshold_force=shoe.threshold_force, load_before=140.0, load_after=130.0,
              sets=[("coulomb_friction",)])
    alone = fit_record(t, y, **kw)
    seen = fit_record(t, y, across=x, **kw)
    f = seen.fits[("coulomb_friction",)]
    # the model is right (its residual is what the fit leaves of the tracker's error: 8 µm over the
    # 1.4 s of motion, 4.2 µm over the record) and not white
    assert 2e-6 < f.rms < 5e-6 and f.ljung_box_p < 1e-6, (f.rms, f.ljung_box_p)
    # the across-path scatter sees the error put there across the motion (4 µm and the 0.5 µm noise)
    # from below: the path's cubic takes up part of an error this slow over three swings (0.60 of it
    # here), never more than the whole (10 % for the draw)
    assert 0.4 < seen.err.across / math.hypot(4e-6, 0.5e-6) < 1.1, seen.err.across
    assert _unexplained(alone.fits[("coulomb_friction",)], alone.err)      # against the still frames
    assert not _unexplained(f, seen.err)                                     # against the moving marker's
    # a second mode along the motion only, 60 µm decaying in 0.6 s (10 µm rms over the record,
    # three times the across-path witness): beyond the tracker's error, and flagged
    y2 = y + 60e-6 * np.sin(2 * np.pi * 6.1 * (t - 0.3)) * np.exp(-(t - 0.3).clip(0) / 0.6) * (t > 0.3)
    two = fit_record(t, y2, across=x, **kw)
    assert _unexplained(two.fits[("coulomb_friction",)], two.err)


def test_a_dry_friction_plate_bouncing_off_its_stop_is_fitted_to_its_noise():
    # set 16 of draw 3 through video: Coulomb friction + the stop (restitution 0.64), released
    # from 72.7 mm under 143.1 N; the plate meets the stop twice. Started at restitution 0.5 (and
    # at the frequency the bounces shorten) every stop set ended 1.85 mm rms off — the plate
    # stopping at another reversal — and a cubic term was named to make up for it
    from shoerig.shoegear import Shoegear, free_response

    shoe = Shoegear(equivalent_mass=1.5658, stiffness=310.374, threshold_force=136.1396,
                    coulomb_friction=0.69885, restitution=0.6422)
    t = np.arange(0.0, 5.0, 0.01)
    rng = np.random.default_rng(16)
    d = free_response(shoe, 143.1, 0.5, 0.0726930, t) + rng.normal(0, 5e-6, t.size)
    rf = fit_record(t, d, stiffness=shoe.stiffness, threshold_force=shoe.threshold_force, load_before=159.4,
                    load_after=143.1)
    f = rf.fits[("coulomb_friction", "end_stop")]
    assert f.impacts == 2
    assert f.rms < 1.5 * 5e-6  # the noise drawn (5 µm): the right motion leaves only it
    assert abs(f.params["restitution"] - 0.6422) < 0.01  # 1.5 % of it: 500 frames at 5 µm fix it to ~0.1 %
    assert abs(f.params["coulomb_friction_N"] / 0.69885 - 1) < 0.01


def test_a_cubic_term_is_judged_by_the_shoes_value_not_a_small_swings():
    # set 19 of draw 0 through video (no cubic spring): the 14 mm release measured
    # -520 ± 141 N/m³, the 65 mm step -19 ± 3. Over the 75 mm travel the first moves the spring
    # force by 1.1 % (over the 0.5 % threshold), the second by 0.04 %; the shoe has one spring,
    # whose term is their precision-weighted mean
    from types import SimpleNamespace

    from shoerig.identify.significance import pooled_measure, practical_measure

    def fit(v, se):
        return SimpleNamespace(params={"cubic_stiffness_N_per_m3": v},
                               stderr={"cubic_stiffness_N_per_m3_stderr": se},
                               effects=("viscous_damping", "cubic_stiffness"), shoe=SimpleNamespace(stiffness=265.26))

    fits = [fit(-519.7, 141.0), fit(-19.2, 3.14), None]
    travel = 0.075
    assert max(practical_measure(f, "cubic_stiffness", 10.0, travel)[0] for f in fits if f) > PRACTICAL["cubic_stiffness"][0]
    value, bound = pooled_measure(fits, "cubic_stiffness", travel)
    w = np.array([141.0, 3.14]) ** -2.0
    mean = (w[0] * -519.7 + w[1] * -19.2) / w.sum()
    assert value == pytest.approx(abs(mean) * travel**2 / 265.26, rel=1e-12)
    assert bound == pytest.approx((abs(mean) + 2 * w.sum() ** -0.5) * travel**2 / 265.26, rel=1e-12)
    assert bound < PRACTICAL["cubic_stiffness"][0]
    # a term no record measures (held at the campaign's law: standard error 0) has no pooled value
    assert pooled_measure([fit(528.4, 0.0), None], "cubic_stiffness", travel) is None


def test_stick_slip_is_judged_against_the_spring_law():
    # set 13 of draw 2 (a softening spring, k3 = -3203 N/m³, sliding friction only): the static
    # band is 2.31, 2.40 and 2.58 mm wide at 19, 38 and 58 mm, a straight line leaves that as a
    # residual, and "stick-slip" then named a stiction the shoe does not have
    from scipy.optimize import brentq

    from shoerig.identify.static import StaticPoint, against_law, identify_static
    from shoerig.shoegear import Lever

    k, F0, k3, fc, top = 278.878, 130.137, -3202.8, 0.3223, 0.035

    def at_rest(P, direction, inside=0.0):
        # loading: the spring holds P - Fc; unloading P + Fc (``inside``: resting that share of the
        # band short of its edge, as stick-slip leaves it)
        f = P - fc * (1 - inside) if direction == "loading" else P + fc * (1 - inside)
        d = 0.0 if f <= F0 else brentq(lambda x: F0 + k * x + k3 * x**3 - f, 0.0, 0.2)
        return StaticPoint(P, direction, top - d, 1e-6, 20)

    loads = (120.1, 129.1, 135.4, 140.6, 145.8)
    pts = [at_rest(P, s) for P in loads for s in ("loading", "unloading")]
    S = identify_static(pts, Lever(0.428, 0.065))
    assert not S.cubic_supported and S.stick_slip   # three loads off the stop: no F-test, the line's residual
    assert not against_law(S, k, F0, k3).stick_slip  # every point at its band's edge under the true law
    # points that rest inside the band (up to 60 % of it short of the edge) stay stick-slip
    inside = (0.0, 0.6, 0.3, 0.5, 0.1)
    pts = [at_rest(P, s, i if s == "unloading" else 0.0) for P, i in zip(loads, inside) for s in ("loading", "unloading")]
    S2 = identify_static(pts, Lever(0.428, 0.065))
    assert S2.stick_slip and against_law(S2, k, F0, k3).stick_slip


def test_static_records_that_never_show_the_stop_are_refused():
    # random_protocol seed 1740 before it kept a load under the threshold: statics at 138-150 N
    # over a 131.6 N threshold. The highest was taken for the stop (every deflection then off by its
    # own 2.5 mm), the threshold read as 139.9 N and the decays were fitted 11-22 mm off, silently
    from shoerig.errors import ShoerigInputError
    from shoerig.identify.static import StaticPoint, identify_static
    from shoerig.shoegear import Lever

    k, F0, fc, top = 249.2, 131.64, 0.39, 0.035

    def at_rest(P, direction):
        f = P - fc if direction == "loading" else P + fc
        return StaticPoint(P, direction, top - max(f - F0, 0.0) / k, 1e-6, 20)

    above = [at_rest(P, s) for P in (138.0, 143.7, 145.3, 148.5, 150.3) for s in ("loading", "unloading")]
    with pytest.raises(ShoerigInputError, match="no static record shows the stop"):
        identify_static(above, Lever(0.428, 0.065))
    # one load under the threshold, and the stop is where it rests: the line is the truth's
    S = identify_static(above + [at_rest(125.0, s) for s in ("loading", "unloading")], Lever(0.428, 0.065))
    assert S.threshold_force == pytest.approx(F0, abs=1e-6) and S.plate_stiffness == pytest.approx(k, rel=1e-9)
    # one just under it, unloading (0.12 N short of where the plate would leave the stop): the
    # records are exact here, so that is far beyond the line's error (a review: a fixed 0.3 N floor
    # had refused it)
    S = identify_static(above + [at_rest(F0 - fc - 0.12, "unloading")], Lever(0.428, 0.065))
    assert S.threshold_force == pytest.approx(F0, abs=1e-6)


def test_a_campaign_whose_records_all_fly_onto_the_stop_is_refused():
    # random_protocol seed 1925 (viscous + Coulomb + stiction): a release to 123.4 N and a step
    # 117.3 -> 125.1 N, all under the 127.0 N threshold. The one record that moved is a flight onto
    # the stop; viscous damping alone was named, for a shoe with dry friction and stiction
    from shoerig.errors import ShoerigInputError

    cfg = draw_config(1925, ALL_EFFECT_SETS[25], protocol="random")
    assert all(t.load_after < cfg.shoe.threshold_force for t in cfg.dynamic_tests)
    camp, st, dy, _ = campaign_tracks(cfg, 1925, durations=None)
    with pytest.raises(ShoerigInputError, match="no free-vibration record"):
        identify_records(camp, st, dy)


def test_the_static_records_spring_law_is_named_where_the_decays_do_not_show_it():
    # random_protocol seed 1112 (viscous + quadratic + cubic, k3 -2304 N/m³): seven static loads
    # measure k3 = -2303 ± 0.9 N/m³, 4.8 % of the spring force over their 75 mm; the dynamic
    # records are two flights onto the stop and one small decay, whose summed BIC dropped the cubic
    # term (viscous + quadratic named). The static law is a fact of the shoe: the sets without it
    # are not chosen where one with it is admissible
    cfg = draw_config(1112, ALL_EFFECT_SETS[3], protocol="random")
    assert cfg.effects == ("viscous_damping", "quadratic_damping", "cubic_stiffness")
    camp, st, dy, _ = campaign_tracks(cfg, 1112, durations=None)
    out = identify_records(camp, st, dy)
    assert tuple(out["selection"]["effects"]) == cfg.effects
    # (the static term itself: 0.1 % of it, 7 loads at the camera error of _synthetic_tracks)
    assert out["static"]["cubic_stiffness_N_per_m3"] == pytest.approx(cfg.shoe.cubic_stiffness, rel=1e-3)


def test_an_effect_matters_where_a_record_measures_it():
    # set 18 of draw 0 (Coulomb + quadratic + stop, no viscous damping): the large release measured
    # a viscous term of 0.017 ± 0.001 N s/m, 0.4 % of its energy; the small release 0.26 ± 0.27,
    # 2.4 % of its energy but not measured. Named from the pair it took the significance of one and
    # the size of the other
    from types import SimpleNamespace

    from shoerig.identify.selection import _practical

    best = ("viscous_damping", "coulomb_friction", "quadratic_damping", "end_stop")
    sub = ("coulomb_friction", "quadratic_damping", "end_stop")

    def record(c, se, share):
        f = SimpleNamespace(params={"viscous_damping_N_s_per_m": c, "coulomb_friction_N": 0.756,
                                    "quadratic_damping_N_s2_per_m2": 4.35, "restitution": 0.31},
                            stderr={"viscous_damping_N_s_per_m_stderr": se, "coulomb_friction_N_stderr": 1e-4,
                                    "quadratic_damping_N_s2_per_m2_stderr": 0.002, "restitution_stderr": 5e-5},
                            effects=best, energy_share={"viscous_damping": share, "quadratic_damping": 0.6},
                            impacts=1)
        return SimpleNamespace(fit=lambda eff, f=f: f if eff == best else None, load_step=-13.1)

    kept, negligible = _practical([record(0.0168, 0.0011, 0.004), record(0.258, 0.269, 0.024)], best,
                                  {best: -10.0, sub: -9.0}, 0.08)
    assert kept == sub
    assert negligible[0]["effect"] == "viscous_damping" and negligible[0]["value"] == 0.004
    # measured where it is large, it matters (records that agree: 0.245 ± 0.02 and 0.258 ± 0.02)
    kept, _ = _practical([record(0.245, 0.02, 0.019), record(0.258, 0.02, 0.024)], best,
                         {best: -10.0, sub: -9.0}, 0.08)
    assert kept == best
    # but records that disagree by twelve of their errors (0.0168 ± 0.0011 against 0.258 ± 0.02)
    # measure it against their spread (Birge ratio 12), where neither does: its smallest size, 0.4 %
    kept, negligible = _practical([record(0.0168, 0.0011, 0.004), record(0.258, 0.02, 0.024)], best,
                                  {best: -10.0, sub: -9.0}, 0.08)
    assert kept == sub and negligible[0]["value"] == 0.004


def test_central_jacobian_is_the_slope_and_stays_in_bounds():
    # the standard errors' Jacobian: a smooth function's slope, one-sided at a bound
    from shoerig.identify.fitting import central_jacobian, se_steps

    A = np.array([[1.0, 2.0], [3.0, -1.0], [0.5, 4.0]])
    fun = lambda x: A @ (x + 0.1 * x**2)  # noqa: E731
    x = np.array([2.0, 0.0])
    J = central_jacobian(fun, x, lo=np.array([-10.0, 0.0]), hi=np.array([10.0, 10.0]),
                         steps=se_steps(x, np.array([1.0, 1.0])))
    # column 0: central difference of a quadratic is exact (to rounding); column 1 one-sided from
    # the bound at 0: the slope plus half the curvature times the step (0.1 × 1e-3)
    assert np.allclose(J[:, 0], A[:, 0] * (1 + 0.2 * 2.0), atol=1e-9)
    assert np.allclose(J[:, 1], A[:, 1] * (1 + 0.1 * 1e-3), atol=1e-9)
    # where the model cannot run on one side (NaN there), the other side's slope; on neither, none
    nan_up = lambda x: np.full(3, np.nan) if x[0] > 2.0 else fun(x)  # noqa: E731
    J = central_jacobian(nan_up, x, lo=np.array([-10.0, 0.0]), hi=np.array([10.0, 10.0]),
                         steps=np.array([1e-3, 1e-3]))
    # backward difference of x + 0.1 x² at 2: slope 1.4 less half the curvature times the step
    assert np.allclose(J[:, 0], A[:, 0] * (1 + 0.4 - 0.1 * 1e-3), atol=1e-9)
    never = lambda x: np.full(3, np.nan) if x[0] != 2.0 else fun(x)  # noqa: E731
    J = central_jacobian(never, x, lo=np.array([-10.0, 0.0]), hi=np.array([10.0, 10.0]), steps=np.array([1e-3, 1e-3]))
    assert np.all(J[:, 0] == 0.0)
    # and the load-change time's step is absolute (a record's clock may start anywhere)
    assert se_steps(np.array([15.0, 30.0, 0.0]), np.full(3, 1e-3), (1,))[1] == pytest.approx(5e-4)


def test_the_break_away_intervals_of_a_decays_stops():
    # closed form: with a linear spring the net force at rest is P - F0 - k d; a reversal the plate
    # went on from bounds the force below (its net, or the friction), the one before it above
    from types import SimpleNamespace

    from shoerig.identify.fitting import _stops, stiction_interval
    from shoerig.shoegear import Shoegear

    shoe = Shoegear(1.0, 250.0, 130.0, coulomb_friction=0.5, stiction_force=1.2)
    P, d0, d_stick = 135.0, 0.028, 0.0204   # release net |135 - 130 - 7| = 2 N; stick net 0.1 N
    traj = SimpleNamespace(events=[(0.6, "reversal", 0.012, -1.5), (0.9, "reversal", 0.024, 0.8),
                                   (1.2, "stick", d_stick, 0.0)])
    assert _stops(traj, shoe, P, d0) == [(0.6, "reversal", 1.5, pytest.approx(2.0)),
                                         (0.9, "reversal", 0.8, 1.5),
                                         (1.2, "stick", 0.5, 0.8)]          # stick net 0.1 N: the friction
    assert stiction_interval(traj, shoe, P, d0) == (0.5, 0.8)
    moving = SimpleNamespace(events=traj.events[:2])                       # still moving: from the friction
    assert stiction_interval(moving, shoe, P, d0) == (0.5, 0.8)
    assert _stops(moving, shoe, P, d0)[-1][:2] == (float("inf"), "moving")


def test_a_plate_come_to_rest_on_its_stop_bounds_no_break_away_force():
    # a release to a load under the preload throws the plate onto its stop, where it stays: the stop
    # holds it whatever its friction, so the record bounds the break-away force only from above (by
    # the bounce's reversal) and from below by the sliding friction. Before, that rest counted as a
    # stick with the net force there (14.8 N for 0.7 N of friction) as the lowest break-away force,
    # and a fit held there stuck the plate at its bounce (an independently made campaign: 349 µm
    # against 1.1 µm without stiction)
    from shoerig.identify.fitting import _stops, dense_events, stiction_interval
    from shoerig.shoegear import Shoegear, spring_force

    shoe = Shoegear(1.47, 258.0, 119.5, viscous_damping=1.5, coulomb_friction=0.6, stiction_force=1.6,
                    restitution=0.2)
    P, d0 = 105.0, 0.0795                     # 140 N -> 105 N, from the 140 N rest
    traj = dense_events(shoe, P, 0.0, d0, 2.0)
    kinds = [e[1] for e in traj.events]
    assert "impact" in kinds and kinds[-1] == "rest_on_stop", kinds
    stops = _stops(traj, shoe, P, d0)
    assert stops[-1][1] == "rest_on_stop"
    lo, hi = stiction_interval(traj, shoe, P, d0)
    assert lo == pytest.approx(0.6)           # the sliding friction, not |P - F0| = 14.5 N at the stop
    # above: the net force at the last bounce's top (a reversal in flight, a little above 14.5 N),
    # which a larger break-away force would have held; not the release's 35 N
    at_stop, release = abs(P - float(spring_force(0.0, shoe))), abs(P - float(spring_force(d0, shoe)))
    assert at_stop <= hi < at_stop + 1.0 < release, (hi, at_stop, release)


def test_refits_side_by_side_give_the_one_by_one_result(monkeypatch):
    """A record's independent refits (cross_starts, backward_starts, the records fitted after the
    frequency hint) run on forked processes: the identification is the one-by-one loop's, bit for
    bit, and the side-by-side path is the one taken."""
    import shoerig.identify.records as R
    import shoerig.identify.selection as S
    import shoerig.parallel as P

    cfg = draw_config(2039, ("coulomb_friction", "stiction", "cubic_stiffness", "end_stop"))
    camp, st, dy, truth = campaign_tracks(cfg, 2039, durations=(3.0, 3.0, 3.0))
    side = []
    orig = P.map_records

    def counted(fn, items, workers=2, order=None):
        side.append((getattr(fn, "__name__", ""), len(items), workers))
        return orig(fn, items, workers, order)

    monkeypatch.setattr(P, "map_records", counted)
    par = identify_records(camp, st, dy)
    assert any(n == "_call" and k >= 2 and w == 2 for n, k, w in side)   # refits on two processes
    monkeypatch.setattr(S, "REFIT_WORKERS", 1)
    fit_records = R.fit_records
    monkeypatch.setattr(R, "fit_records", lambda jobs, workers=None: fit_records(jobs, workers=1))
    one = identify_records(camp, st, dy)
    drop = ("seconds", "wall", "time_s")
    strip = lambda d: {k: strip(v) for k, v in d.items() if not any(x in k for x in drop)} if isinstance(d, dict) \
        else [strip(v) for v in d] if isinstance(d, list) else d  # noqa: E731
    assert repr(strip(par)) == repr(strip(one))

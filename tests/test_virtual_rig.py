"""The virtual rig: what it writes is a valid campaign whose truth is consistent."""

import csv
import json
import math

import cv2
import numpy as np
import pytest

from shoerig.campaign import load_campaign
from shoerig.cli import main
from shoerig.errors import ShoerigInputError
from shoerig.rig.virtual import (DynamicTest, StaticTest, draw_config, preset,
                                 simulate_dynamic, simulate_static)
from shoerig.shoegear import decay_time, rest_deflection
from shoerig.vision.camera import pose_look_at, project_plane_points


def _small(cfg):
    from conftest import small_config
    return small_config().with_(shoe=cfg.shoe)


@pytest.fixture(scope="module")
def campaign(small_campaign):
    return small_campaign


def _count_frames(path):
    cap = cv2.VideoCapture(str(path))
    n = 0
    while cap.read()[0]:
        n += 1
    return n


def test_written_campaign_loads_and_matches_truth(campaign):
    cfg, out, truth = campaign
    camp = load_campaign(out)
    assert [s.load for s in camp.static] == [110.0, 130.0, 130.0]
    assert camp.rig.moving_mass == pytest.approx(8.914)
    assert len(camp.camera.calibration_images) == cfg.n_calibration
    for rec, t in zip(camp.static, truth["static"]):
        assert _count_frames(rec.video) == cfg.static_frames
    dyn = camp.dynamic[0]
    tdyn = truth["dynamic"][0]
    assert _count_frames(dyn.video) == len(tdyn["frames"]["time_s"])
    assert tdyn["dropped_frames"] > 0 and dyn.timestamps is not None
    with open(dyn.timestamps) as fh:
        rows = list(csv.DictReader(fh))
    assert [int(r["frame"]) for r in rows] == tdyn["frames"]["frame"]
    np.testing.assert_allclose([float(r["time_s"]) for r in rows], tdyn["frames"]["time_s"], atol=1e-9)
    assert np.any(np.diff(tdyn["frames"]["time_s"]) > 1.5 / cfg.fps)  # the gaps are real
    assert json.loads((out / "truth.json").read_text())["effects"] == ["viscous_damping", "coulomb_friction"]


def test_truth_positions_follow_the_lever_arc(campaign):
    cfg, out, truth = campaign
    fr = truth["dynamic"][0]["frames"]
    d = np.array(fr["deflection_mm"])
    y = np.array(fr["y_mm"])
    x = np.array(fr["x_mm"])
    # the plate goes down by exactly its deflection ...
    np.testing.assert_allclose(truth["stop"]["y_mm"] - y, d, atol=1e-9)
    # ... and sideways along the arc of radius 428 mm about the pivot
    px, py = np.array(cfg.geometry.pivot) * 1e3
    np.testing.assert_allclose(np.hypot(x - px, y - py), 428.0, rtol=1e-12)


def test_static_records_sit_at_the_friction_band_edges(campaign):
    cfg, out, truth = campaign
    shoe = cfg.shoe
    slow_v = cfg.slow_rate / shoe.stiffness  # quasi-static speed at the end of the approach
    tol = 2 * slow_v / math.sqrt(shoe.stiffness / shoe.equivalent_mass) * 1e3 + 1e-6  # overshoot bound [mm]
    for rec in truth["static"]:
        side = 1.0 if rec["direction"] == "loading" else -1.0
        edge = rest_deflection(rec["load_N"], shoe, side) * 1e3
        assert rec["deflection_mm"] == pytest.approx(edge, abs=tol)
    assert truth["static"][0]["deflection_mm"] == 0.0  # 110 N: the stop holds it


def test_video_shows_the_marker_where_the_truth_says(campaign):
    cfg, out, truth = campaign
    rvec, tvec = pose_look_at(cfg.camera_position, cfg.camera_target, roll=cfg.camera_roll)
    cap = cv2.VideoCapture(str(out / truth["static"][1]["video"]))
    ok, frame = cap.read()
    g = frame[:, :, 0].astype(float)
    rec = truth["static"][1]
    p = project_plane_points([[rec["x_mm"] / 1e3, rec["y_mm"] / 1e3]], cfg.camera, rvec, tvec)[0]
    u0, v0 = int(round(p[0])), int(round(p[1]))
    h = 40
    win = g[v0 - h:v0 + h + 1, u0 - h:u0 + h + 1]
    lo, hi = np.percentile(win, 30), np.percentile(win, 99)
    w = np.clip((win - lo) / (hi - lo), 0, None)
    w[w < 0.25] = 0  # keep the marker, not the noise on the plate
    vv, uu = np.mgrid[v0 - h:v0 + h + 1, u0 - h:u0 + h + 1]
    c = np.array([(w * uu).sum() / w.sum(), (w * vv).sum() / w.sum()])
    # a crude centroid on a noisy JPEG frame, vignetting included: within 0.3 px;
    # (the perspective bias between centre and centroid is < 0.1 px, see test_camera_render)
    assert np.max(np.abs(c - p)) < 0.3


def test_occluded_frames_are_flagged_and_dark(campaign):
    cfg, out, truth = campaign
    fr = truth["dynamic"][0]["frames"]
    occ = np.array(fr["occluded"])
    t = np.array(fr["time_s"])
    assert occ.any() and np.all(occ == ((t >= 1.0) & (t < 1.1)))


def test_dynamic_truth_quantities(campaign):
    cfg, out, truth = campaign
    tdyn = truth["dynamic"][0]
    shoe = cfg.shoe
    assert tdyn["natural_frequency_Hz"] == pytest.approx(math.sqrt(shoe.stiffness / shoe.equivalent_mass)
                                                         / (2 * math.pi), rel=1e-12)
    assert tdyn["initial_deflection_mm"] == pytest.approx(rest_deflection(140.0, shoe, +1) * 1e3, abs=0.05)


def test_paper_preset_reproduces_the_measured_data():
    cfg = preset("paper")
    s = cfg.shoe
    assert s.stiffness == pytest.approx(260.6, abs=0.05)                 # 11300 N/m via the lever
    assert s.threshold_force == 120.0                                     # moves at 120 N
    t = np.arange(20) / cfg.fps
    d130 = [simulate_static(cfg, StaticTest(130.0, side), t)[2].mean() for side in ("loading", "unloading")]
    assert np.mean(d130) * 1e3 == pytest.approx(38.4, abs=0.1)          # Table 2: 38.4 mm (39 measured)
    f = math.sqrt(s.stiffness / s.equivalent_mass) / (2 * math.pi)
    assert 1 / f == pytest.approx(0.472, abs=1e-3)                       # the measured mean period
    traj, _ = simulate_dynamic(cfg, cfg.dynamic_tests[0])
    tt = np.arange(0, 5, 2e-4)
    dd, _ = traj(tt)
    td = decay_time(tt, dd, 0.5, traj.final_state[0])
    assert td == pytest.approx(2.7, abs=0.1)                              # "lasts 2.7 s"


def test_random_draws():
    cfg = draw_config(5, ["stiction"])
    assert cfg.effects == ("coulomb_friction", "stiction")               # stiction implies sliding friction
    assert cfg.shoe.breakaway_force > cfg.shoe.coulomb_friction
    with pytest.raises(ShoerigInputError, match="unknown effect"):
        draw_config(5, ["warp_drive"])
    dissipative = {"viscous_damping", "coulomb_friction", "quadratic_damping"}
    for seed in range(12):
        assert dissipative & set(draw_config(seed).effects)              # hidden draws always settle
    stop = draw_config(3, ["viscous_damping", "end_stop"])
    traj, _ = simulate_dynamic(stop, stop.dynamic_tests[0])
    t_change = stop.dynamic_tests[0].t_change
    assert sum(1 for e in traj.events if e[1] == "impact" and e[0] > t_change) >= 1
    assert draw_config(7) == draw_config(7)                              # seeded


def test_cli_writes_png_campaign(tmp_path, capsys, monkeypatch):
    # the verb end to end, on the smallest rig the CLI can make (patched preset)
    import shoerig.rig.virtual as v
    monkeypatch.setitem(v.PRESETS, "tiny", lambda seed: _small(v.preset("paper", seed)).with_(
        dynamic_tests=(DynamicTest("release", 140.0, 130.0, duration=0.2),), static_frames=2))
    assert main(["virtual-rig", str(tmp_path / "c"), "--preset", "tiny", "--format", "png", "--quiet"]) == 0
    assert "wrote" in capsys.readouterr().out
    frames = sorted((tmp_path / "c" / "videos" / "release").iterdir())
    assert len(frames) == 20
    camp = load_campaign(tmp_path / "c")
    assert camp.dynamic[0].video.is_dir()
    assert camp.dynamic[0].timestamps is not None  # a folder of frames carries no frame rate


def test_every_softening_draw_reaches_its_loads():
    # the unloading records start above the top load; a soft spring drawn with a strong softening
    # term peaked below it (seeds 6276 and 5252 of the through-video benchmark had no
    # equilibrium there and could not be rendered): every draw must have one
    from shoerig.rig.virtual import ALL_EFFECT_SETS, static_protocol

    soft = [e for e in ALL_EFFECT_SETS if "cubic_stiffness" in e]
    for seed in (6276, 5252, *range(3000, 3400)):
        for e in soft[:2] + soft[-1:]:
            cfg = draw_config(seed, e)
            for t in cfg.static_tests:
                static_protocol(cfg, t)      # raises ParameterError where there is no equilibrium


def test_a_random_protocol_is_drawn_whatever_the_shoe_hides():
    from shoerig.rig.virtual import ALL_EFFECT_SETS, random_protocol

    kinds = set()
    for seed in range(40):
        a = draw_config(seed, ALL_EFFECT_SETS[seed % len(ALL_EFFECT_SETS)], protocol="random")
        b = draw_config(seed, ("viscous_damping",), protocol="random")
        # the records do not depend on the effects (the analysis must not be told by the protocol)
        assert a.static_tests == b.static_tests and a.dynamic_tests == b.dynamic_tests
        # nor the shoe on the protocol
        assert a.shoe == draw_config(seed, a.effects).shoe
        f0 = a.shoe.threshold_force
        top = max(t.load for t in draw_config(seed, a.effects).static_tests)
        loads = [t.load for t in a.static_tests]
        assert 4 <= len(set(loads)) <= 7 and sum(ld >= f0 + 2.0 - 0.05 for ld in set(loads)) >= 3
        assert min(loads) <= f0 - 3.0 + 0.05          # (one on the stop: the deflection's origin)
        assert all(f0 - 10.05 <= ld <= top + 0.05 for ld in loads)   # (0.05: the loads' rounding)
        assert 2 <= len(a.dynamic_tests) <= 5
        assert len({t.name for t in a.dynamic_tests}) == len(a.dynamic_tests)
        for t in a.dynamic_tests:
            assert f0 - 25.05 <= min(t.load_before, t.load_after) and max(t.load_before, t.load_after) <= top + 0.05
            assert abs(t.load_after - t.load_before) >= 2.95 and 0.2 <= t.t_change <= 1.0 and 3.0 <= t.duration <= 6.0
            kinds.add("below" if t.load_after < f0 else ("release" if t.load_after < t.load_before else "step"))
    # across seeds: releases onto the stop, releases above it and upward steps all occur
    assert kinds == {"below", "release", "step"}
    assert random_protocol(3, 120.0, 140.0) == random_protocol(3, 120.0, 140.0)   # seeded
    with pytest.raises(ShoerigInputError):
        draw_config(1, protocol="peek")

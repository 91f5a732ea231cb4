"""Identification through the whole chain: virtual rig -> renderer -> video -> tracker -> identify.

The effect sets are hidden in seeded draws the analysis cannot see; the
pipeline must name exactly them. Tolerances are twice those on noise-free
tracks (test_identify.py): the tracker adds ~1 µm RMS and the camera's
calibration a scale error below 0.01 %.
"""

import math

import pytest

from shoerig.cli import main
from shoerig.rig.virtual import DynamicTest, draw_config, make_campaign


def _campaign(tmp_path_factory, seed, effects):
    cfg = draw_config(seed, effects)
    cfg = cfg.with_(static_frames=3, n_calibration=6,
                    dynamic_tests=tuple(DynamicTest(d.name, d.load_before, d.load_after, t_change=0.3, duration=3.5)
                                        for d in cfg.dynamic_tests))
    out = tmp_path_factory.mktemp(f"id{seed}") / "camp"
    truth = make_campaign(cfg, out, progress=False)
    return cfg, out, truth


@pytest.mark.slow
@pytest.mark.parametrize("seed, effects", [
    (11, ("viscous_damping",)),              # naming friction here would be a failure
    (12, ("coulomb_friction",)),
    (13, ("viscous_damping", "end_stop")),
    (14, ("coulomb_friction", "stiction")),
    (15, ("viscous_damping", "cubic_stiffness")),   # a stiffening or softening spring, as the seed draws
])
def test_video_pipeline_names_the_hidden_effect(tmp_path_factory, seed, effects, capsys):
    cfg, folder, truth = _campaign(tmp_path_factory, seed, effects)
    out = folder.parent / "out"
    assert main(["identify", str(folder), "--out", str(out), "--quiet"]) == 0
    import json
    ident = json.loads((out / "identification.json").read_text())
    dyn = ident["dynamic"][0]
    shoe = cfg.shoe
    assert [dd["selected"]["effects"] for dd in ident["dynamic"]] == [list(cfg.effects)] * len(cfg.dynamic_tests)
    st = ident["static"]
    k_rel = st["plate_stiffness_N_per_m"] / shoe.stiffness
    assert k_rel == pytest.approx(1.0, rel=0.01)                                            # 2 x 0.5 %
    if "stiction" in effects:
        # the static records stick-slip: k comes from the two releases' decay centres
        assert st["stick_slip"] and "plate_stiffness_static_N_per_m" in st
    d_rest = dyn["rest_deflection_mm"] * 1e-3
    fn = math.sqrt((shoe.stiffness + 3 * shoe.cubic_stiffness * d_rest**2) / shoe.equivalent_mass) / (2 * math.pi)
    assert dyn["natural_frequency_Hz"] == pytest.approx(fn, rel=0.004)                      # 2 x 0.2 %
    p = dyn["selected"]["parameters"]
    if "coulomb_friction" in effects:
        assert p["coulomb_friction_N"] == pytest.approx(shoe.coulomb_friction, rel=0.06)        # 2 x 3 %
    if "coulomb_friction" in effects and "stiction" not in effects:
        assert st["friction_force_N"] == pytest.approx(shoe.coulomb_friction, rel=0.06)
    if "stiction" in effects:
        lo, hi = p["stiction_force_N_interval"]
        assert lo <= shoe.breakaway_force <= hi and lo > p["coulomb_friction_N"]
    if "cubic_stiffness" in effects:
        assert p["cubic_stiffness_N_per_m3"] == pytest.approx(shoe.cubic_stiffness, rel=0.1)  # 2 x 5 %
    if "viscous_damping" in effects:
        assert p["viscous_damping_N_s_per_m"] == pytest.approx(shoe.viscous_damping, rel=0.3)  # 2 x 15 %
    if "end_stop" in effects:
        assert truth["dynamic"][0]["impacts"] >= 1
        assert p["restitution"] == pytest.approx(shoe.restitution, abs=0.1)
    if truth["dynamic"][0]["decay_time_s"] is not None:
        assert dyn["decay_time_s"] == pytest.approx(truth["dynamic"][0]["decay_time_s"], abs=0.1)  # 2 x 0.05 s
    assert dyn["gain"]["rms_residual_ratio"] >= 1.0
    # the contract's keys are all there
    for k in ("oscillation_frequency_Hz", "natural_frequency_Hz", "decay_time_s", "equivalent_mass_kg",
              "baseline", "selected", "gain", "diagnosis"):
        assert k in dyn
    assert (out / "tracks").is_dir() and len(list((out / "tracks").iterdir())) == len(cfg.static_tests) + len(cfg.dynamic_tests)

"""Identification through the whole chain: virtual rig -> renderer -> video -> tracker -> identify.

The effect sets are drawn uniformly from all 40 combinations by seeds the
analysis cannot see, and filmed with the rig's fixed protocol (a large
release, a small one, an upward step; shortened here). The pipeline must
name exactly what the records can show — or report an effect present as
negligible — and never name one that is absent. ``LOOKS`` lists the scene
looks to film with (None: the renderer's default; the vision work adds more).
"""

import json
import math

import pytest

from shoerig.cli import main
from shoerig.rig.virtual import DynamicTest, draw_config, make_campaign

#: scene looks (RigConfig.look) to run the chain with; None is the default renderer
LOOKS = [None]
DURATIONS = (3.0, 2.5, 2.5)  # [s]: the three records, shortened (rendering dominates the test's time)


def _campaign(tmp_path_factory, seed, look):
    cfg = draw_config(seed)
    cfg = cfg.with_(static_frames=3, n_calibration=6,
                    dynamic_tests=tuple(DynamicTest(d.name, d.load_before, d.load_after, t_change=0.3, duration=du)
                                        for d, du in zip(cfg.dynamic_tests, DURATIONS)))
    if look is not None:
        cfg = cfg.with_(look=look)
    out = tmp_path_factory.mktemp(f"id{seed}") / "camp"
    truth = make_campaign(cfg, out, progress=False)
    return cfg, out, truth


@pytest.mark.slow
@pytest.mark.parametrize("look", LOOKS)
@pytest.mark.parametrize("seed", [11, 14])
def test_video_pipeline_names_the_hidden_effects(tmp_path_factory, seed, look, capsys):
    cfg, folder, truth = _campaign(tmp_path_factory, seed, look)
    out = folder.parent / "out"
    assert main(["identify", str(folder), "--out", str(out), "--quiet"]) == 0
    ident = json.loads((out / "identification.json").read_text())
    sel = ident["selection"]
    expected = set(cfg.effects)
    if "end_stop" in expected and not any(r["impacts"] for r in truth["dynamic"]):
        expected.discard("end_stop")  # a stop the plate never met cannot be named
    named = set(sel["effects"])
    assert named <= expected, (cfg.effects, sel)                                   # never a wrong name
    assert expected - named <= {n["effect"] for n in sel["negligible"]}, (cfg.effects, sel)
    shoe = cfg.shoe
    st = ident["static"]
    assert st["plate_stiffness_N_per_m"] / shoe.stiffness == pytest.approx(1.0, rel=0.01)
    dyn = ident["dynamic"][0]
    d_rest = dyn["rest_deflection_mm"] * 1e-3
    fn = math.sqrt((shoe.stiffness + 3 * shoe.cubic_stiffness * d_rest**2) / shoe.equivalent_mass) / (2 * math.pi)
    assert dyn["natural_frequency_Hz"] == pytest.approx(fn, rel=0.004)
    p = dyn["selected"]["parameters"]
    if "coulomb_friction" in named:
        assert p["coulomb_friction_N"] == pytest.approx(shoe.coulomb_friction, rel=0.06)
    assert "published" not in dyn  # a random rig is not the paper's rig, whatever its lever
    for d in ident["dynamic"]:
        assert d["name"] not in sel["unexplained"] or d["selected"]["effects"][-1] == "unexplained"
        for k in ("oscillation_frequency_Hz", "natural_frequency_Hz", "decay_time_s", "equivalent_mass_kg",
                  "baseline", "selected", "gain", "diagnosis"):
            assert k in d
    assert (out / "tracks").is_dir() and len(list((out / "tracks").iterdir())) == len(cfg.static_tests) + len(cfg.dynamic_tests)

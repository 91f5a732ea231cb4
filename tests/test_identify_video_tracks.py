"""Identification on tracks measured through video: campaigns the benchmark missed, kept as data.

Each folder of ``tests/data/video_tracks`` is a campaign of the through-video
benchmark (``benchmarks/bench_video_confusion.py``: rendered with a random look,
calibrated and tracked by ``shoerig identify``) whose records give the tracks
that tracking measured (CONTRACT §1 ``track``), so the identification meets the
camera's real errors — smear over a fast swing, the lens model's residual — in
seconds, without the video. The truth is the campaign file's header.
"""

from pathlib import Path

import pytest

from shoerig.campaign import load_campaign
from shoerig.pipeline import identify_tracks, track_campaign

DATA = Path(__file__).parent / "data" / "video_tracks"


@pytest.mark.parametrize("name, effects, k, fc", [
    # stiction with a softening spring: the 14 mm release stops at its first reversal, and its fit
    # without stiction read the cubic term +5013 ± 4 N/m³ (the solver's forward-difference Jacobian
    # across that stop; ± 12 000 from a central one), refusing the cubic spring the two large
    # records measure at -3563 and -3559; the joint fit then failed without stiction
    ("set29_draw8", ("viscous_damping", "coulomb_friction", "stiction", "cubic_stiffness"), 266.1087, 0.7284),
    # stiction with a stiffening spring, quadratic drag and the stop: the step stops at the reversal
    # where its fit without stiction stops too, but only with its friction raised to that reversal's
    # net force; the stiction search never tried that reversal
    ("set38_draw8", ("coulomb_friction", "stiction", "quadratic_damping", "cubic_stiffness", "end_stop"),
     267.3296, 0.3522),
    # stiction with a softening spring and the stop, named right, but the joint fit holding one
    # break-away force stopped the large release a reversal off (244 µm) and was refused: k and Fc
    # came 7.8 % off from the decays' centres. Fitted while each record moves, the shoe is found
    ("set36_draw7", ("coulomb_friction", "stiction", "cubic_stiffness", "end_stop"), 287.6638, 0.6219),
    # the same set, whose large release (two impacts on the stop) the joint fit left out: restarted
    # from the shoe fitted while the records move, its restitution there a flat direction (0.95),
    # it stayed 482 µm off and unexplained (Fc 3.7 % off) until the restitution was scanned and the
    # break-away force held where the other records' fits bound it
    ("set36_draw9", ("coulomb_friction", "stiction", "cubic_stiffness", "end_stop"), 251.2957, 0.7118),
])
def test_stiction_with_a_cubic_spring_through_video_tracks(name, effects, k, fc):
    camp = load_campaign(DATA / name)
    st, dy, _ = track_campaign(camp, None)
    out = identify_tracks(camp, st, dy)
    assert tuple(out["selection"]["effects"]) == effects
    # issue #12's goals (k 0.05 %, Fc 0.5 %): these records reach 0.015 % and 0.09 % or better
    assert out["static"]["plate_stiffness_N_per_m"] == pytest.approx(k, rel=5e-4)
    assert out["dynamic"][0]["selected"]["parameters"]["coulomb_friction_N"] == pytest.approx(fc, rel=5e-3)


@pytest.mark.parametrize("name, effects, k", [
    # footage from an independent generator (its own renderer, camera and integrator; see the
    # campaign file's header), whose last record releases the plate below its preload onto the
    # stop at 1.5 m/s. There the tracker reads the smeared, accelerating marker 10-19 µm ahead of
    # the truth for eight frames, an error the still frames do not show, and each record's fit with
    # quadratic drag absorbed it: 0.44 ± 0.026 N s²/m² (c3) and 0.79 ± 0.069 (c4), where the other
    # records measured 0.0002-0.0068 and 0.0002-0.34, and "quadratic_damping" was named. The
    # records' spread (Birge ratio 9.8 and 6.7) is the real error of that term.
    ("indep_c3", ("viscous_damping", "cubic_stiffness", "end_stop"), 268.0),
    ("indep_c4", ("viscous_damping", "coulomb_friction", "stiction", "end_stop"), 258.0),
])
def test_an_effect_one_record_alone_claims_is_not_named(name, effects, k):
    camp = load_campaign(DATA / name)
    st, dy, _ = track_campaign(camp, None)
    out = identify_tracks(camp, st, dy)
    assert tuple(out["selection"]["effects"]) == effects
    # issue #12's goal for k (0.05 %): these tracks give 0.0124 % and -0.0026 %
    assert out["static"]["plate_stiffness_N_per_m"] == pytest.approx(k, rel=5e-4)

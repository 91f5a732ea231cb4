"""Two pieces of evidence a record that dry friction stops early gives (issue #12).

1. Its half period, when it stops within a swing or two: the camera's wander over the still part
   that follows is no extremum of the motion (closed form: dry friction leaves the half period
   π/ω as it is).
2. A load change the plate does not follow at all: dry friction holds it, with a break-away
   force of at least half the step (:class:`shoerig.identify.selection.Held`).
"""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from shoerig.identify.selection import Held, fit_record, held_consistent
from shoerig.identify.signal import last_moving_time, locate_change, moving_extrema, noise_level
from shoerig.shoegear import Shoegear, free_response


def _stopping_record(seed=0):
    """A Coulomb shoe released from rest that stops within two swings, tracked at 100 fps with 2 µm of
    white noise and, over the still part, a drift of 17 µm on the side of its last swing (a camera's
    correlated error: the last reversal's maximum is then replaced, frame by frame, by the drift's)."""
    m, k, F0 = 1.15, 228.5, 125.7
    shoe = Shoegear(equivalent_mass=m, stiffness=k, threshold_force=F0, coulomb_friction=1.2)
    t = np.arange(500) * 0.01
    load, d0 = 130.9, 0.045   # (22 mm from its rest: reversals 12 and 1 mm off it, then still; the stop not met)
    d = free_response(shoe, load, 0.5, d0, t)
    d[t < 0.5] = d0
    still = np.flatnonzero(np.abs(d - d[-1]) > 1e-9)[-1] + 1          # the first frame at rest
    side = math.copysign(1.0, d[still] - d[still - 5])                  # the last swing's direction
    rng = np.random.default_rng(seed)
    drift = np.where(t > t[still], side * 17e-6 * (t - t[still]) / (t[-1] - t[still]), 0.0)
    d = d + 2e-6 * rng.standard_normal(t.size) + drift
    return t, d, math.sqrt(k / m), shoe, load


def test_the_still_part_gives_no_extremum():
    t, d, w, shoe, load = _stopping_record()
    noise = noise_level(d)
    tc, _ = locate_change(t, d, noise)
    t_still = last_moving_time(t, d, noise)
    et, _ = moving_extrema(t, d, tc, t_still)
    # every extremum kept is one of the motion: within a frame of the plate's last motion or before
    assert et[-1] <= t_still + 0.5 * math.pi / w
    rec_w = fit_record(t, d, stiffness=shoe.stiffness, threshold_force=shoe.threshold_force, load_before=142.9,
                       load_after=load, cubic_stiffness=0.0, sets=[("coulomb_friction",)]).rec.w0
    # dry friction leaves the half period at π/ω: the start is within 5 % (extrema found to a frame,
    # 0.01 s of 0.21 s); from the drift's "extremum" seconds later it was several times too slow
    assert rec_w == pytest.approx(w, rel=0.05)


def _records(fc, se=0.01, effects=("coulomb_friction",)):
    fit = SimpleNamespace(effects=effects, params={"coulomb_friction_N": fc}, stderr={"coulomb_friction_N_stderr": se})
    return [SimpleNamespace(fit=lambda eff, f=fit: f if "coulomb_friction" in eff else None)]


def test_a_held_record_needs_dry_friction_of_half_its_step():
    held = [Held("release_137.8_135.2", 2.6)]
    assert held[0].breakaway_bound == pytest.approx(1.3)      # the net force moved by 2.6 N inside ±F_s
    # no dry friction: a free plate moves by 2.6 N / k, millimetres
    assert not held_consistent(_records(0.7), ("viscous_damping",), held)
    # sliding friction 0.7 N ± 0.01 cannot hold a 2.6 N step without a break-away force above it
    assert not held_consistent(_records(0.7), ("viscous_damping", "coulomb_friction"), held)
    assert held_consistent(_records(0.7), ("viscous_damping", "coulomb_friction", "stiction"), held)
    # 1.25 N within the 10 % margin of 1.3 N: friction alone can hold it
    assert held_consistent(_records(1.25), ("viscous_damping", "coulomb_friction"), held)
    # nothing held: every set stands
    assert held_consistent(_records(0.7), ("viscous_damping",), [])


def _stiction_records(fs, se, interval=None):
    params = {"coulomb_friction_N": 0.7, "stiction_force_N": fs}
    if interval is not None:
        params["stiction_force_N_interval"] = list(interval)
    fit = SimpleNamespace(effects=("coulomb_friction", "stiction"), params=params,
                          stderr={"coulomb_friction_N_stderr": 0.01, "stiction_force_N_stderr": se})
    return [SimpleNamespace(fit=lambda eff, f=fit: f if "stiction" in eff else None)] * 3


def test_a_held_record_needs_a_break_away_force_that_reaches_half_its_step():
    held = [Held("release_137.8_135.2", 2.6)]
    eff = ("viscous_damping", "coulomb_friction", "stiction")
    # the records' fits put the break-away force at 0.9 N ± 0.02: it cannot hold a 2.6 N step
    assert not held_consistent(_stiction_records(0.9, 0.02), eff, held)
    # 1.5 N can (above the 1.3 N bound)
    assert held_consistent(_stiction_records(1.5, 0.02), eff, held)
    # a force the records only bound: 0.8-1.4 N can reach 1.3 N, so the set stands; 0.6-1.0 N
    # cannot (1.0 N x 1.1 < 1.3 N), however wide its deviation
    assert held_consistent(_stiction_records(1.1, 0.6 / math.sqrt(12), (0.8, 1.4)), eff, held)
    assert not held_consistent(_stiction_records(0.8, 0.4 / math.sqrt(12), (0.6, 1.0)), eff, held)


def test_stiction_no_decay_can_show_is_named_from_a_held_record():
    """Set 27 of draw 12 (viscous + Coulomb + stiction + quadratic, break-away 1.73 N, sliding 0.74 N):
    both decays stop where they would without stiction, so its sets stand for their parents, and
    viscous + Coulomb + quadratic fits them to the error level; a 3.0 N load change the plate did
    not follow needs 1.5 N. Named before: viscous + Coulomb + stiction (quadratic lost, a 20 %
    friction error). The held record makes the stiction set the one chosen, with its parent's fit."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from _synthetic_tracks import campaign_tracks, expected_effects

    from shoerig.identify.records import identify_records
    from shoerig.rig.virtual import ALL_EFFECT_SETS, draw_config

    seed = 5000 + 41 * 27 + 12                      # bench_video_confusion's seed of set 27, draw 12
    cfg = draw_config(seed, ALL_EFFECT_SETS[27])
    camp, st, dy, truth = campaign_tracks(cfg, seed)
    out = identify_records(camp, st, dy)
    assert [h["name"] for h in out["selection"]["held_records"]] == ["release_114.8_111.8"]
    assert tuple(out["selection"]["effects"]) == expected_effects(cfg, truth)
    for r in out["dynamic"]:
        p = r["selected"]["parameters"]
        # (the record's own friction, to the 0.5 % of the goal; the break-away force in the
        # interval the static records' rest force and the decay's last reversal leave)
        assert p["coulomb_friction_N"] == pytest.approx(cfg.shoe.coulomb_friction, rel=0.005)
        lo, hi = p["stiction_force_N_interval"]
        assert lo <= cfg.shoe.stiction_force <= hi

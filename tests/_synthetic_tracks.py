"""Track-level campaigns from the virtual rig, with a realistic correlated camera error.

What the video pipeline's tracks look like without rendering them (a rendered
campaign costs 20–40 s here): the rig's true plate positions plus an error
that is *not* white — an AR(1) part (frame-to-frame correlation 0.9), a slow
drift, a smooth position-dependent lens-model residual, quantisation to the
tracker's resolution and a calibration scale error shared by every record.
Levels follow the tracker on the paper campaign (~1 µm RMS, 0.22 mm/px).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from shoerig.campaign import Campaign, DynamicRecord, RigSpec, StaticRecord
from shoerig.rig.virtual import simulate_dynamic, simulate_static
from shoerig.vision.track import TrackResult

#: error levels [m] and the AR(1) correlation per frame
WHITE, AR, RHO, DRIFT, LENS, QUANT, SCALE = 0.4e-6, 0.6e-6, 0.9, 0.5e-6, 0.6e-6, 0.25e-6, 1e-4


class CameraError:
    """A campaign's camera error: the lens residual and scale shared, the rest per record."""

    def __init__(self, rng, level: float = 1.0):
        self.rng = rng
        self.level = level
        self.scale = 1 + level * rng.normal(0, SCALE)
        self.lens_phase = rng.uniform(0, 2 * math.pi, 2)
        self.lens_period = rng.uniform(0.015, 0.04, 2)  # [m] of plate travel

    def lens(self, pos):
        """Position-dependent residual of the lens model [m] at plate positions ``pos`` [m]."""
        return self.level * LENS * sum(np.sin(2 * math.pi * pos / p + f) for p, f in
                                       zip(self.lens_period, self.lens_phase)) / math.sqrt(2)

    def __call__(self, t, pos):
        """Measured positions [m] of true positions ``pos`` [m] at times ``t`` [s]."""
        n = len(t)
        rng, lv = self.rng, self.level
        ar = np.empty(n)
        ar[0] = rng.normal(0, AR)
        e = rng.normal(0, AR * math.sqrt(1 - RHO**2), n)
        for i in range(1, n):
            ar[i] = RHO * ar[i - 1] + e[i]
        span = max(float(t[-1] - t[0]), 1e-3)
        drift = DRIFT * np.sin(2 * math.pi * (t - t[0]) / (span * rng.uniform(1.5, 4)) + rng.uniform(0, 6.3))
        y = pos * self.scale + lv * (ar + drift + rng.normal(0, WHITE, n)) + self.lens(pos)
        q = QUANT * max(lv, 1e-3)
        return np.round(y / q) * q


def _track(t, y):
    n = len(t)
    nan = np.full(n, np.nan)
    return TrackResult(np.arange(n), np.asarray(t, float), nan.copy(), np.asarray(y, float), np.ones(n), nan.copy(),
                       nan.copy())


def campaign_tracks(cfg, seed: int, level: float = 1.0, static_frames: int = 20, durations=None):
    """A Campaign (no camera) and its static/dynamic tracks for :func:`identify_records`.

    Heights are up positive with the stop at 0 [m]. ``durations`` [s] may
    shorten the dynamic records (default: the rig's).
    """
    rng = np.random.default_rng([seed, 99])
    cam = CameraError(rng, level)
    statics, st_tracks = [], {}
    for i, st in enumerate(cfg.static_tests):
        t = np.arange(static_frames) / cfg.fps
        _, _, d = simulate_static(cfg, st, t)
        st_tracks[i] = _track(t, cam(t, -np.asarray(d)))
        statics.append(StaticRecord(st.load, st.direction, None, None, i, Path(f"static_{i}.csv")))
    dyn, dy_tracks, truth = [], {}, []
    for j, test in enumerate(cfg.dynamic_tests):
        dur = test.duration if durations is None else durations[j]
        traj, _ = simulate_dynamic(cfg, test)
        t = np.arange(int(round(dur * cfg.fps))) / cfg.fps
        d = traj(t)[0]
        dy_tracks[test.name] = _track(t, cam(t, -d))
        dyn.append(DynamicRecord(test.name, None, test.load_before, test.load_after, None, None, j,
                                 Path(f"{test.name}.csv")))
        truth.append({"impacts": sum(1 for e in traj.events if e[1] == "impact" and test.t_change <= e[0] < dur)})
    camp = Campaign(cfg.name, Path("."), RigSpec(cfg.lever.pivot_to_plate, cfg.lever.pivot_to_spring,
                                                 cfg.weighed_mass), None, tuple(statics), tuple(dyn),
                    paper_rig=cfg.paper_rig)
    return camp, st_tracks, dy_tracks, truth


def expected_effects(cfg, truth):
    """What an identification can name: the hidden set, less a stop the plate never met."""
    eff = list(cfg.effects)
    if "end_stop" in eff and not any(r["impacts"] for r in truth):
        eff.remove("end_stop")
    return tuple(eff)

"""Significance: is an effect there (against the record's own error), and does it matter?

Statistical significance
    Camera tracks are never white: the lens model's residual, JPEG blocks and
    lighting give an error that is correlated over many frames. Each record's
    error is therefore estimated from the data — its level from the still
    parts (before the change, after the plate stopped) and the best fit's
    residual, its correlation as the integrated autocorrelation time ``τ``
    of the best-fitting candidate's residual (:func:`.signal.correlation_time`)
    — and candidates are compared by the Bayesian information criterion on
    the *effective* sample size ``n_eff = n / τ``:

    .. math::  \\mathrm{BIC_{eff}} = n_\\mathrm{eff} \\ln(\\mathrm{RSS}/n) + p \\ln n_\\mathrm{eff}

    (the log-likelihood of ``n`` samples carrying ``n_eff`` independent ones
    is ``n_eff/n`` of the white one). Standard errors are the Jacobian's
    scaled by ``√τ`` (a sandwich estimate for an AR-like error). For white
    noise ``τ ≈ 1`` and this is the ordinary BIC.

    A law's parameter is one number of the shoe, so the records that measure
    it must agree within their errors. Where they do not, their standard
    errors understate the real error (the tracker's error on a smeared,
    accelerating marker is not in the still frames): the errors are scaled
    by the Birge ratio ``R = √(χ²/(m−1))`` of the ``m`` records' estimates
    about their weighted mean (:func:`consistency_ratio`) before an effect is
    called significant.

Practical significance
    An effect that is statistically there is named only when it also matters
    to a test engineer, by a threshold in physical terms (:data:`PRACTICAL`,
    justified in the README, `shoerig identify`); smaller ones are reported as
    negligible with their bound.

Units: SI (m, s, N).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .fitting import _PARAMS, FitResult

__all__ = ["ErrorModel", "criterion", "scale_stderr", "PRACTICAL", "practical_measure", "pooled_measure",
           "SIGNED_EFFECTS",
           "param_significant", "consistency_ratio", "SHOE_CONSTANTS", "BIC_MARGIN", "UNEXPLAINED_FACTOR"]

#: ΔBIC_eff by which a richer model must win to be preferred ("very strong"
#: evidence on the Kass–Raftery scale)
BIC_MARGIN = 10.0
#: the best model's residual is "unexplained" when its RMS exceeds this many
#: times the record's error level and it is not white
UNEXPLAINED_FACTOR = 3.0

#: effects whose parameter may take either sign (the others are ≥ 0 by their law): one signed
#: number of the shoe, pooled over the records for practical significance (:func:`pooled_measure`)
#: and refused where records measure it with opposite signs (:func:`.selection.signs_disagree`)
SIGNED_EFFECTS = ("cubic_stiffness",)

#: practical thresholds: effect -> (threshold, what is compared)
PRACTICAL = {
    "coulomb_friction": (0.01, "sliding friction force / load step"),
    "stiction": (0.01, "break-away force above the sliding friction / load step"),
    "viscous_damping": (0.02, "share of the energy dissipated over the record"),
    "quadratic_damping": (0.02, "share of the energy dissipated over the record"),
    "cubic_stiffness": (0.005, "change of the spring force by the cubic term over the measured travel"),
    "end_stop": (0.05, "restitution at the stop, if the plate meets it"),
}


@dataclass
class ErrorModel:
    """A record's measurement error as estimated from the record itself.

    Attributes
    ----------
    frame : float
        Frame-to-frame noise from second differences [m].
    still : float
        Scatter of the still frames (before the change, after the stop) [m]; NaN if none.
    residual : float
        RMS residual of the best-fitting candidate [m].
    tau : float
        Integrated autocorrelation time of that residual [samples].
    n : int
        Frames fitted.
    frame_interval : float
        Median frame interval [s].
    across : float
        Scatter of the marker's across-path coordinate about the plate's path
        while it moves [m] (:func:`.signal.across_path_scatter`): the
        tracker's error on the moving marker; NaN where not measured (a track
        of one coordinate).
    """

    frame: float
    still: float
    residual: float
    tau: float
    n: int
    frame_interval: float
    across: float = float("nan")

    @property
    def n_eff(self) -> float:
        """Effective number of independent samples, ``n / τ``."""
        return max(self.n / self.tau, 2.0)

    @property
    def level(self) -> float:
        """The error level [m] a model that explains the record leaves: the larger of the still scatter
        and the frame noise (the residual of a complete model is no smaller)."""
        return max(self.frame, self.still if np.isfinite(self.still) else 0.0, 1e-7)

    @property
    def moving_level(self) -> float:
        """The error level [m] of the moving frames: :attr:`level`, or the across-path scatter
        where that is larger (the tracker's error on a moving marker exceeds the still frames')."""
        return max(self.level, self.across if np.isfinite(self.across) else 0.0)

    def to_dict(self) -> dict:
        return {"frame_noise_mm": self.frame * 1e3,
                "still_scatter_mm": self.still * 1e3 if np.isfinite(self.still) else None,
                "across_path_scatter_mm": self.across * 1e3 if np.isfinite(self.across) else None,
                "best_residual_mm": self.residual * 1e3, "correlation_time_frames": self.tau,
                "correlation_time_s": self.tau * self.frame_interval, "frames": self.n,
                "effective_samples": self.n_eff,
                "method": "BIC on the effective sample size n/tau (tau: integrated autocorrelation time "
                          "of the best fit's residual); standard errors scaled by sqrt(tau)"}


def criterion(fit: FitResult, err: ErrorModel) -> float:
    """``BIC_eff`` of a fit on its record [-] (module docstring)."""
    ne = err.n_eff
    return ne * math.log(max(fit.rms**2, 1e-30)) + fit.n_params * math.log(ne)


def scale_stderr(fit: FitResult, err: ErrorModel) -> None:
    """Scale a fit's Jacobian standard errors by ``√τ`` in place (an interval's stays)."""
    f = math.sqrt(err.tau)
    for k in list(fit.stderr):
        if k == "stiction_force_N_stderr" and "stiction_force_N_interval" in fit.params:
            continue
        fit.stderr[k] = fit.stderr[k] * f


#: effects whose parameter is one number of the shoe, measured again by every record that fits it
#: (:func:`consistency_ratio`); stiction's break-away force is an interval, a stop's restitution
#: depends on the impact speed
SHOE_CONSTANTS = ("viscous_damping", "coulomb_friction", "quadratic_damping", "cubic_stiffness")


def _measured(fits, e):
    """Effect ``e``'s parameter over the fits that measure it (a finite value, a finite non-zero
    standard error: a value the fit held is none): ``(values, weights 1/se², a fit's plate
    stiffness [N/m] or None)``; ``fits`` may hold None."""
    name = _PARAMS[e][0]
    v, w, k = [], [], None
    for f in fits:
        if f is None or e not in f.effects:
            continue
        s = f.stderr.get(name + "_stderr", 0.0)
        if np.isfinite(s) and s > 0 and np.isfinite(f.params[name]):
            v.append(f.params[name])
            w.append(s**-2)
            k = getattr(getattr(f, "shoe", None), "stiffness", k)
    return np.asarray(v, float), np.asarray(w, float), k


def consistency_ratio(fits, e) -> float:
    """Birge ratio ``R = max(1, √(χ²/(m−1)))`` [-] of effect ``e``'s parameter over the ``m`` fits
    that measure it (finite, non-zero standard error; ``fits`` may hold None), about their
    precision-weighted mean; 1 for fewer than two or an effect not in :data:`SHOE_CONSTANTS`.

    The shoe is the same in every record, so records that disagree by more than their errors
    show that those errors are too small: issue #12, an independent campaign (viscous damping
    only) whose release onto the stop at 1.5 m/s gave a quadratic damping of 0.44 ± 0.026
    N s²/m² while three decays measured 0.0017 ± 0.0051, 0.0068 ± 0.0019 and 0.0002 ± 0.0015:
    the tracker's error on the smeared, accelerating marker (10-19 µm over eight frames),
    absent from the still frames, was absorbed by the term. ``R`` = 9.8 there."""
    if e not in SHOE_CONSTANTS:
        return 1.0
    v, w, _ = _measured(fits, e)
    if len(v) < 2:
        return 1.0
    v, w = np.asarray(v), np.asarray(w)
    mean = float(np.dot(w, v) / w.sum())
    chi2 = float(np.dot(w, (v - mean) ** 2))
    return max(1.0, math.sqrt(chi2 / (len(v) - 1)))


def param_significant(fit: FitResult, e, ratio: float = 1.0) -> bool:
    """The effect's parameter is at least three (correlation-scaled) standard errors from zero,
    its standard error first multiplied by ``ratio`` (:func:`consistency_ratio`)."""
    if e == "end_stop":
        return fit.impacts > 0
    name = _PARAMS[e][0]
    v = fit.params[name]
    se = fit.stderr.get(name + "_stderr", np.nan) * ratio
    if e == "stiction":
        fc = fit.params.get("coulomb_friction_N", 0.0)
        if "stiction_force_N_interval" in fit.params:
            # proved by the record: the plate stopped where the net force exceeded
            # the sliding friction by more than three of its standard errors (and 1 %)
            excess = fit.params["stiction_force_N_interval"][0] - fc
            se_fc = fit.stderr.get("coulomb_friction_N_stderr", np.nan)
            return bool(np.isfinite(se_fc) and excess > 3 * se_fc and excess > 0.01 * fc)
        v = v - fc
    return bool(np.isfinite(se) and abs(v) >= 3 * se and abs(v) > 1e-9)


def practical_measure(fit: FitResult, e, load_step: float, travel: float):
    """How much effect ``e`` matters in ``fit``: ``(value, upper bound)`` in the terms of :data:`PRACTICAL`.

    ``load_step`` is the record's load change [N], ``travel`` the largest
    deflection measured in the campaign [m]. Bounds add two standard errors.
    """
    p, se = fit.params, fit.stderr
    step = max(abs(load_step), 1e-9)
    if e == "coulomb_friction":
        v = p["coulomb_friction_N"]
        return v / step, (v + 2 * _se(se, "coulomb_friction_N")) / step
    if e == "stiction":
        # a free decay bounds the break-away force to an interval [lo, hi) (every value in it stops
        # the plate at the same reversal: the same motion), so it has no point estimate inside it;
        # the value compared is the fit's own, the middle of the interval, as for every other
        # effect's estimate. The lower end alone is only what the record *proves*: taking it as
        # the value called a break-away force 2.3 times the sliding friction negligible (issue #12,
        # seed 2039: interval 0.8 %-83 % of the step, the plate stopping a half swing early and
        # every model without it 180 µm off), and the campaign's spring scale was lost with it.
        fc = p.get("coulomb_friction_N", 0.0)
        lo, hi = p.get("stiction_force_N_interval", (p["stiction_force_N"],) * 2)
        return (0.5 * (lo + hi) - fc) / step, (hi - fc) / step
    if e in ("viscous_damping", "quadratic_damping"):
        v = fit.energy_share.get(e, 0.0)
        return v, v
    if e == "cubic_stiffness":
        k = fit.shoe.stiffness
        k3 = p["cubic_stiffness_N_per_m3"]
        return abs(k3) * travel**2 / k, (abs(k3) + 2 * _se(se, "cubic_stiffness_N_per_m3")) * travel**2 / k
    if e == "end_stop":
        if fit.impacts == 0:
            return 0.0, 0.0
        v = p["restitution"]
        return v, v + 2 * _se(se, "restitution")
    raise KeyError(e)


def pooled_measure(fits, e, travel: float):
    """The practical measure of a signed effect (:data:`SIGNED_EFFECTS`) over a campaign's fits of
    it, from their precision-weighted mean: ``(value, upper bound)`` as :func:`practical_measure`,
    or None when no fit measures it (every standard error zero or infinite).

    The spring is the same in every record, so its cubic term is one number, and each record's
    estimate is that number plus the record's own error. A small swing measures ``k3`` over its
    own few millimetres, where the camera's systematic error (its lens-model residual, the smear
    of a moving marker) is a large share of the curvature, and then stands for the whole travel:
    issue #12, set 19 of draw 0, a 14 mm release gave −520 ± 141 N/m³ (1.1 % of the spring force
    over the 75 mm travel, "practical") where the 65 mm step gave −19 ± 3 (0.04 %). The weighted
    mean, −20 N/m³, is the shoe's. ``fits`` may hold None."""
    vals, w, k = _measured(fits, e)
    if not len(vals):
        return None
    mean = float(np.dot(w, vals) / w.sum())
    se = float(w.sum() ** -0.5)
    return abs(mean) * travel**2 / k, (abs(mean) + 2 * se) * travel**2 / k


def _se(se, name):
    v = se.get(name + "_stderr", 0.0)
    return float(v) if np.isfinite(v) else 0.0

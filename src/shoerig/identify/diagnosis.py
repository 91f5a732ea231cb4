"""Diagnosis: the identification of one record in words.

What the published (viscous-only) model gets wrong on this record, what the
selected model names as the cause, and what the equivalent mass says about
the weighed one. Pure: a string from the results.
"""

from __future__ import annotations

import math

__all__ = ["diagnose"]


def diagnose(res, weighed_mass, static_friction, k) -> str:
    """The diagnosis text of a :class:`~shoerig.identify.selection.DynamicResult` (``k`` [N/m], masses [kg], forces [N])."""
    b, s = res.baseline, res.selected
    dec = res.decrement
    parts = []
    parts.append(
        f"The published linear model with viscous damping only fits this record with an RMS residual of "
        f"{b.rms * 1e3:.3f} mm and predicts that the plate settles within 1 mm in {res.decay_time_baseline:.2f} s; "
        f"the record settles in {res.decay_time_measured:.2f} s.")
    if "r2_linear_decay" in dec:
        law = "linearly (a constant drop per cycle)" if dec["r2_linear_decay"] > dec["r2_geometric_decay"] \
            else "geometrically (a constant ratio per cycle)"
        parts.append(
            f"The successive amplitudes fall {law}: R² {dec['r2_linear_decay']:.4f} for a constant drop of "
            f"{dec['drop_per_cycle_mm']:.2f} mm per cycle against {dec['r2_geometric_decay']:.4f} for a constant "
            f"ratio of {dec['ratio_per_cycle']:.3f}.")
    if s.effects == b.effects:
        parts.append("No candidate explains the record better than viscous damping: the published model stands.")
    else:
        names = ", ".join(e.replace("_", " ") for e in s.effects)
        cause = []
        if "coulomb_friction" in s.effects:
            cause.append(f"dry (Coulomb) friction of {s.params['coulomb_friction_N']:.3f} N at the plate"
                         + (f" (the static records' loading/unloading gap gives {static_friction:.3f} N)"
                            if static_friction is not None else ""))
        if "stiction" in s.effects:
            iv = s.params.get("stiction_force_N_interval")
            cause.append(f"a break-away force of {s.params['stiction_force_N']:.3f} N above it (stiction"
                         + (f"; the data bound it to {iv[0]:.3f}–{iv[1]:.3f} N" if iv else "") + ")")
        if "quadratic_damping" in s.effects:
            cause.append(f"quadratic (velocity-squared) damping of {s.params['quadratic_damping_N_s2_per_m2']:.2f} "
                         "N·s²/m²")
        if "cubic_stiffness" in s.effects:
            kind = "hardening" if s.params["cubic_stiffness_N_per_m3"] > 0 else "softening"
            cause.append(f"a {kind} spring (k3 = {s.params['cubic_stiffness_N_per_m3']:.0f} N/m³)")
        if "end_stop" in s.effects:
            cause.append(f"impacts on the cable stop (restitution {s.params['restitution']:.2f})")
        parts.append(
            f"The cause is {'; '.join(cause) or names}. The model with {names} reduces the residual "
            f"{b.rms / s.rms:.1f}-fold to {s.rms * 1e3:.4f} mm and predicts settling in {res.decay_time_selected:.2f} s.")
    if s.note:
        parts.append(s.note)
    for n in getattr(res, "negligible", []) or []:
        parts.append(f"{n['effect'].replace('_', ' ').capitalize()} is statistically there but negligible: "
                     f"{n['measure']} {n['value']:.4g} (at most {n['bound']:.4g}) against a threshold of "
                     f"{n['threshold']:g}; not named.")
    err = getattr(res, "error", None)
    if res.unexplained:
        level = f" {err.moving_level * 1e6:.2f} µm" if err is not None else ""
        parts.append(f"The best model leaves {s.rms * 1e6:.2f} µm RMS, more than three times the record's own "
                     f"error level{level} (the still frames' scatter, the frame noise and the moving marker's "
                     "scatter across its path), and its residual is not "
                     "white (Ljung–Box p < 1e-6): structure no candidate removes, reported as 'unexplained' (the "
                     "residual is in the result).")
    m = s.shoe.equivalent_mass
    if weighed_mass:
        f_rigid = math.sqrt(k / weighed_mass) / (2 * math.pi)
        parts.append(
            f"Stiffness and frequency imply an equivalent mass of {m:.3f} kg at the plate, {weighed_mass / m:.1f} times "
            f"less than the {weighed_mass:g} kg weighed; with the weighed mass at the plate the lever would swing at "
            f"{f_rigid:.2f} Hz, not {res.oscillation_frequency:.2f} Hz. The weighed parts do not all move with the "
            "plate's full travel, or the stiffness the vibration feels is higher than the static one: the "
            "published numbers do not close under a rigid-lever model.")
    return " ".join(parts)

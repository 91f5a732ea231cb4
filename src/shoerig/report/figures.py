"""The report's figures: data in, PNG bytes out (matplotlib, Agg; no files).

Every function takes plain arrays and dicts (SI unless a name says mm or
km/h) and returns the PNG image as bytes.
"""

from __future__ import annotations

import io

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["marker_frame", "displacement", "static_points", "free_decay", "sweep_figures", "contact_history",
           "monte_carlo_histogram"]

BLUE, ORANGE, GREEN, GREY, RED = "#1f77b4", "#ff7f0e", "#2ca02c", "#7f7f7f", "#d62728"


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def marker_frame(image, u, v, title=""):
    """A video frame with the detected marker: the whole frame and a zoom [px]."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8), gridspec_kw={"width_ratios": [1.6, 1]})
    a.imshow(image, cmap="gray", vmin=0, vmax=255 if image.dtype == np.uint8 else None)
    a.plot([u], [v], "+", color=RED, ms=22, mew=1.5)
    a.set_title(title or "frame with the detected marker", fontsize=10)
    a.set_xlabel("u [px]")
    a.set_ylabel("v [px]")
    r = 40
    b.imshow(image, cmap="gray", vmin=0, vmax=255 if image.dtype == np.uint8 else None)
    b.plot([u], [v], "+", color=RED, ms=30, mew=1.2)
    b.set_xlim(u - r, u + r)
    b.set_ylim(v + r, v - r)
    b.set_title(f"zoom: centre ({u:.2f}, {v:.2f}) px", fontsize=10)
    return _png(fig)


def displacement(records):
    """Plate deflection against time for each dynamic record (the paper's Fig. 16).

    ``records``: list of (name, t [s], deflection [mm], t_change [s]).
    """
    fig, ax = plt.subplots(figsize=(10, 3.6))
    for name, t, d, tc in records:
        ax.plot(t, d, lw=0.9, label=name)
        ax.axvline(tc, color=GREY, lw=0.8, ls=":")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("deflection [mm] (down from the stop)")
    ax.invert_yaxis()
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("plate displacement (cf. paper Fig. 16); dotted: load change", fontsize=10)
    return _png(fig)


def static_points(points, k, f0, fc, k3=0.0, paper=None):
    """Static deflections, loading and unloading, with the fitted law ``P = F0 + k d + k3 d³ ± Fc``.

    ``points``: dicts with load_N, direction, deflection_mm. ``paper``: optional
    list of (load [N], deflection [mm]) measured in the paper.
    """
    fig, ax = plt.subplots(figsize=(7.5, 4.2))
    for direction, mk, col in (("loading", "v", BLUE), ("unloading", "^", ORANGE)):
        p = [q for q in points if q["direction"] == direction]
        ax.plot([q["load_N"] for q in p], [q["deflection_mm"] for q in p], mk, color=col, ms=7, label=direction)
    dmax = max(q["deflection_mm"] for q in points) * 1e-3
    d = np.linspace(0, max(dmax, 1e-3) * 1.05, 200)
    law = f0 + k * d + k3 * d**3
    ax.plot(law + fc, d * 1e3, color=BLUE, lw=0.8, label="fit, loading (+Fc)")
    ax.plot(law - fc, d * 1e3, color=ORANGE, lw=0.8, label="fit, unloading (−Fc)")
    ax.plot(law, d * 1e3, color=GREY, lw=0.8, ls="--", label="friction taken out")
    if paper:
        ax.plot(*zip(*paper), "s", mfc="none", color=GREEN, ms=8, label="paper, measured")
    ax.set_xlabel("load [N]")
    ax.set_ylabel("deflection [mm]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"static records: k = {k:.1f} N/m, F0 = {f0:.2f} N, Fc = {fc:.3f} N", fontsize=10)
    return _png(fig)


def free_decay(t, d, curves, t_change):
    """Measured free decay with model curves, and each model's residual.

    ``curves``: list of (label, model deflection at t [mm]); ``d`` in mm.
    """
    fig, (a, b) = plt.subplots(2, 1, figsize=(10, 5.6), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    a.plot(t, d, ".", ms=2.5, color="k", label="measured")
    cols = [ORANGE, GREEN, RED, GREY]
    for (label, m), c in zip(curves, cols):
        a.plot(t, m, lw=1.0, color=c, label=label)
        b.plot(t, d - m, lw=0.8, color=c, label=label)
    a.set_ylabel("deflection [mm]")
    a.invert_yaxis()
    a.legend(fontsize=8)
    a.grid(alpha=0.3)
    a.set_title("free vibration after the load change: test and models", fontsize=10)
    b.set_ylabel("residual [mm]")
    b.set_xlabel("time [s]")
    b.grid(alpha=0.3)
    b.set_xlim(t_change - 0.2, t[-1])
    return _png(fig)


def sweep_figures(sweeps, paper=None):
    """Speed-sweep statistics (the paper's Figs. 25–29) for one or more shoe models.

    ``sweeps``: list of (label, pandas.DataFrame of sweep.csv). ``paper``:
    optional dict of paper points: {"std": [(kmh, N)], "loss": [(kmh, n)], "plate": [(kmh, m/s²)]}.
    """
    fig, axs = plt.subplots(2, 3, figsize=(13, 7))
    cols = [ORANGE, BLUE, GREEN, RED]
    paper = paper or {}
    for (label, df), c in zip(sweeps, cols):
        v = df["speed_kmh"]
        axs[0, 0].plot(v, df["contact_force_mean_N"], "o-", color=c, label=label)
        axs[0, 0].fill_between(v, df["contact_force_mean_N"] - 3 * df["contact_force_std_N"],
                               df["contact_force_mean_N"] + 3 * df["contact_force_std_N"], color=c, alpha=0.12)
        axs[0, 1].plot(v, df["contact_force_std_N"], "o-", color=c, label=label)
        axs[0, 2].plot(v, df["contact_force_max_N"], "o-", color=c, label=f"{label} max")
        axs[0, 2].plot(v, df["contact_force_min_N"], "s--", color=c, label=f"{label} min")
        axs[1, 0].bar(v + (cols.index(c) - 0.5) * 6, df["loss_of_contact_count"], width=6, color=c, label=label)
        axs[1, 1].plot(v, df["plate_acceleration_max_m_s2"], "o-", color=c, label=label)
        axs[1, 2].plot(v, df["rail_acceleration_max_m_s2"], "o-", color=c, label=label)
    if "std" in paper:
        axs[0, 1].plot(*zip(*paper["std"]), "k*", ms=12, label="paper")
    if "loss" in paper:
        axs[1, 0].plot(*zip(*paper["loss"]), "k*", ms=12, label="paper")
    if "plate" in paper:
        axs[1, 1].plot(*zip(*paper["plate"]), "k*", ms=12, label="paper (≈)")
    axs[0, 0].axhline(0, color="k", lw=0.6)
    titles = ["contact force mean, band ±3σ [N] (Fig. 25)", "contact force std [N] (Fig. 26)",
              "contact force max / min [N]", "losses of contact, flat section (Fig. 27)",
              "plate acceleration max [m/s²] (Fig. 28)", "rail acceleration max [m/s²] (Fig. 29)"]
    for ax, ti in zip(axs.flat, titles):
        ax.set_title(ti, fontsize=9)
        ax.grid(alpha=0.3)
        ax.set_xlabel("speed [km/h]")
        ax.legend(fontsize=7)
    fig.tight_layout()
    return _png(fig)


def contact_history(runs, flat):
    """Contact force along the rail for a few speeds. ``runs``: list of (label, x [m], f [N])."""
    fig, ax = plt.subplots(figsize=(10, 3.6))
    for label, x, f in runs:
        ax.plot(x, f, lw=0.7, label=label)
    ax.axvspan(flat[0], flat[1], color=GREY, alpha=0.08, label="flat section (judged)")
    ax.set_xlabel("contact position along the rail [m]")
    ax.set_ylabel("contact force [N]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("contact force during the pass", fontsize=10)
    return _png(fig)


def monte_carlo_histogram(values, speeds, nominal, interval):
    """Histogram of the Monte Carlo draws' recommended speeds [km/h]."""
    fig, ax = plt.subplots(figsize=(7, 3.4))
    speeds = sorted(speeds)
    step = min(np.diff(speeds)) if len(speeds) > 1 else 10.0
    bins = np.concatenate([[0 - step / 2], np.asarray(speeds, float) - step / 2, [speeds[-1] + step / 2]])
    ax.hist(values, bins=bins, color=BLUE, alpha=0.7, rwidth=0.8)
    if nominal is not None:
        ax.axvline(nominal, color=RED, lw=1.5, label=f"estimate: {nominal:g} km/h")
    ax.axvspan(interval[0] - 1, interval[1] + 1, color=ORANGE, alpha=0.15, label=f"interval {interval[0]:g}–{interval[1]:g} km/h")
    ax.set_xlabel("recommended speed [km/h] (0: no speed passes)")
    ax.set_ylabel("draws")
    ax.legend(fontsize=8)
    ax.set_title("Monte Carlo over the identification's uncertainty", fontsize=10)
    return _png(fig)


# --- issue 13: the continuous limit and its uncertainty -------------------------------------------

def margin_against_speed(curve, bands, limit=None, lowest_failing=None, title="criterion margin against speed"):
    """The criterion's margin ``F_mean - 3σ`` [N] against speed [km/h], pass bands shaded.

    ``curve``: ``simulation.json``'s ``margin_curve`` (dicts with ``speed_kmh``,
    ``contact_force_margin_N``, ``loss_of_contact_count``, ``passes_criterion``);
    ``bands``: its ``pass_bands_kmh`` (``[[first, last], ...]``); ``limit`` and
    ``lowest_failing`` [km/h] are marked when given.
    """
    pts = sorted(curve, key=lambda c: c["speed_kmh"])
    v = np.array([c["speed_kmh"] for c in pts], float)
    m = np.array([c["contact_force_margin_N"] for c in pts], float)
    ok = np.array([bool(c["passes_criterion"]) for c in pts])
    loss = np.array([(c.get("loss_of_contact_count") or 0) > 0 for c in pts])
    fig, ax = plt.subplots(figsize=(9, 3.8))
    for i, (a, b) in enumerate(bands):
        ax.axvspan(a, b if b > a else a + 0.5, color=GREEN, alpha=0.15, lw=0,
                   label="pass band" if i == 0 else None)
    ax.plot(v, m, color=GREY, lw=0.8, zorder=1)
    ax.scatter(v[ok], m[ok], s=14, color=GREEN, zorder=2, label="passes")
    ax.scatter(v[~ok & ~loss], m[~ok & ~loss], s=14, color=ORANGE, zorder=2, label="fails: mean − 3σ ≤ 0")
    ax.scatter(v[loss], m[loss], s=18, marker="x", color=RED, zorder=2, label="fails: loss of contact")
    ax.axhline(0.0, color="k", lw=0.8)
    if limit is not None:
        ax.axvline(limit, color=BLUE, lw=1.2, ls="--", label=f"limit {limit:.0f} km/h")
    if lowest_failing is not None:
        ax.axvline(lowest_failing, color=RED, lw=0.8, ls=":", label=f"lowest failing {lowest_failing:.0f} km/h")
    ax.set_xlabel("speed [km/h]")
    ax.set_ylabel("mean − 3σ of contact force [N]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=3)
    ax.set_title(title, fontsize=10)
    return _png(fig)


def limit_distribution(limits, median, interval, robust=None, nominal=None, tolerance=None):
    """Histogram of the Monte Carlo draws' speed limits [km/h].

    ``limits``: each draw's ``speed_limit_kmh`` (``montecarlo.json`` ``samples``;
    None counted at the lowest searched speed by the caller); ``median`` and
    ``interval`` (``[5 %, 95 %]``) [km/h]; ``robust``: the robust limit (lowest
    failing speed anywhere) [km/h]; ``nominal``: the nominal scenario's limit;
    ``tolerance``: each draw's bisection tolerance [km/h] (bin width).
    """
    x = np.asarray([np.nan if v is None else v for v in limits], float)
    x = x[np.isfinite(x)]
    fig, ax = plt.subplots(figsize=(7, 3.4))
    if x.size:
        w = tolerance or max(1.0, (x.max() - x.min()) / 20 or 1.0)
        bins = np.arange(x.min() - w / 2, x.max() + w, w)
        ax.hist(x, bins=bins, color=BLUE, alpha=0.7, rwidth=0.85)
    ax.axvline(median, color="k", lw=1.5, label=f"median {median:.0f} km/h")
    ax.axvspan(interval[0], interval[1], color=ORANGE, alpha=0.15,
               label=f"5–95 %: {interval[0]:.0f}–{interval[1]:.0f} km/h")
    if nominal is not None:
        ax.axvline(nominal, color=GREEN, lw=1.2, ls="--", label=f"nominal {nominal:.0f} km/h")
    if robust is not None:
        ax.axvline(robust, color=RED, lw=1.5, ls=":", label=f"robust: fails at {robust:.0f} km/h somewhere")
    ax.set_xlabel("speed limit of the draw [km/h]")
    ax.set_ylabel("draws")
    ax.legend(fontsize=7)
    ax.set_title("speed limit over the stated ranges and the identification's errors", fontsize=10)
    return _png(fig)


def sobol_bars(indices):
    """First-order and total Sobol indices per input, with their 95 % bootstrap half-widths.

    ``indices``: ``montecarlo.json``'s ``sobol.indices`` (dicts with ``input``,
    ``S1``, ``S1_conf``, ``ST``, ``ST_conf``) [-].
    """
    names = [s["input"] for s in indices]
    y = np.arange(len(names))
    fig, ax = plt.subplots(figsize=(7, 0.45 * len(names) + 1.2))
    h = 0.38
    ax.barh(y - h / 2, [s["S1"] for s in indices], h, xerr=[s["S1_conf"] for s in indices], color=BLUE,
            alpha=0.8, label="first order S1", error_kw={"lw": 0.8})
    ax.barh(y + h / 2, [s["ST"] for s in indices], h, xerr=[s["ST_conf"] for s in indices], color=ORANGE,
            alpha=0.8, label="total ST", error_kw={"lw": 0.8})
    ax.set_yticks(y, names, fontsize=8)
    ax.invert_yaxis()
    ax.axvline(0.0, color="k", lw=0.6)
    ax.set_xlabel("share of the limit's variance [-]")
    ax.grid(alpha=0.3, axis="x")
    ax.legend(fontsize=7)
    ax.set_title("which assumption decides the limit (Sobol indices)", fontsize=10)
    return _png(fig)


__all__ += ["margin_against_speed", "limit_distribution", "sobol_bars"]


def residual(t, r_mm, noise_mm=None, unexplained=False):
    """The selected model's residual [µm] against time [s], with the frame noise band."""
    t = np.asarray(t, float)
    r = np.asarray(r_mm, float) * 1e3
    fig, ax = plt.subplots(figsize=(9, 2.6))
    ax.plot(t, r, lw=0.7, color=RED if unexplained else BLUE)
    if noise_mm:
        ax.axhspan(-noise_mm * 1e3, noise_mm * 1e3, color=GREY, alpha=0.2, lw=0, label="± frame noise")
        ax.legend(fontsize=7)
    ax.axhline(0.0, color="k", lw=0.6)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("residual [µm]")
    ax.grid(alpha=0.3)
    ax.set_title("selected model's residual" + (" — structure left: unexplained" if unexplained else ""), fontsize=10)
    return _png(fig)


__all__ += ["residual"]

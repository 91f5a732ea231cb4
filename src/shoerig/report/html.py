"""The HTML report: one self-contained file (images embedded) a test engineer hands on.

:func:`render_report` takes the run's results (plain dicts, DataFrames and
PNG bytes) and returns the HTML text; it reads and writes nothing.
"""

from __future__ import annotations

import base64
import html
import math

__all__ = ["render_report", "SECTIONS"]

#: Section ids, in order; the tests check that each is present.
SECTIONS = ["summary", "data", "calibration", "tracking", "static", "dynamic", "diagnosis", "simulation",
            "speed-limit", "paper", "log"]

CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;max-width:1180px;margin:2em auto;padding:0 1em;
color:#222;line-height:1.45}
h1{margin-bottom:.1em} h2{border-bottom:2px solid #ddd;padding-bottom:.2em;margin-top:2em}
table{border-collapse:collapse;margin:.6em 0;font-size:.92em} td,th{border:1px solid #ccc;padding:.25em .6em;text-align:right}
th{background:#f3f3f3} td.l,th.l{text-align:left}
img{max-width:100%;border:1px solid #eee;margin:.4em 0}
.verdict{font-size:1.35em;padding:.7em 1em;background:#eef6ee;border-left:6px solid #2ca02c;margin:1em 0}
.verdict.bad{background:#fbeeee;border-left-color:#d62728}
.note{color:#555;font-size:.92em} .warn{background:#fff7e0;border-left:4px solid #f0ad00;padding:.5em .8em}
pre{background:#f7f7f7;padding:.6em;overflow-x:auto;font-size:.85em}
nav a{margin-right:1em}
"""


def _img(png: bytes | None, alt: str) -> str:
    if not png:
        return f'<p class="note">({html.escape(alt)}: not available)</p>'
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{base64.b64encode(png).decode()}">'


def _f(x, fmt=".3g", none="—"):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return none
    if isinstance(x, str):
        return html.escape(x)
    return format(x, fmt)


def _table(head, rows, left=1):
    h = "".join(f'<th class="{"l" if i < left else ""}">{html.escape(c)}</th>' for i, c in enumerate(head))
    body = "".join("<tr>" + "".join(f'<td class="{"l" if i < left else ""}">{c}</td>' for i, c in enumerate(r))
                   + "</tr>" for r in rows)
    return f"<table><tr>{h}</tr>{body}</table>"


def _data_section(r: dict) -> str:
    """Where the data came from; for a virtual campaign, truth against what was identified."""
    prov = r.get("provenance") or {}
    out = ["<section id='data'><h2>Where the data came from</h2>",
           f"<p>{html.escape(prov.get('description', 'Measured campaign.'))}</p>"]
    gen = prov.get("generator") or {}
    if gen:
        out.append(_table(["generator", "value"], [[html.escape(str(k)), html.escape(str(v))] for k, v in gen.items()]))
    rows = r.get("truth_rows") or []
    if rows:
        out.append("<h3>Truth against identified</h3><p class='note'>The virtual rig knows the shoe it filmed; "
                   "errors are relative where the truth is non-zero, absolute otherwise.</p>")
        out.append(_table(["quantity", "truth", "identified", "error"], [
            [html.escape(x["quantity"] + (f" [{x['unit']}]" if x["unit"] else "")), _f(x["truth"], ".6g"),
             _f(x["identified"], ".6g"),
             (_f(100 * x["error"], "+.3f") + " %") if x["relative"] and x["error"] is not None else _f(x["error"], "+.3g")]
            for x in rows]))
    eff = r.get("effects_rows") or []
    if eff:
        out.append(_table(["record", "true effects", "named effects", "named exactly"], [
            [html.escape(e["record"]), html.escape(", ".join(e["true"]) or "none"),
             html.escape(", ".join(e["named"]) or "none"), "yes" if e["exact"] else "<b>no</b>"] for e in eff]))
    out.append("</section>")
    return "\n".join(out)


def _paper_section(r: dict) -> str:
    """The paper's numbers beside shoerig's, only for a campaign that says it is the paper's rig."""
    out = ["<section id='paper'><h2>The paper beside shoerig</h2>"]
    rows = r.get("paper_rows")
    if not rows:
        out.append("<p class='note'>This campaign does not say it is the reference paper's rig "
                   "(<code>[campaign] paper_rig = true</code>), so its numbers are not compared with the paper's.</p>")
    else:
        if r.get("preset_inputs"):
            out.append("<div class='warn'><b>Read with care:</b> this synthetic campaign was made by the virtual rig's "
                       f"<code>paper</code> preset from the paper's own numbers — {html.escape(r['preset_inputs'])}. "
                       "Where a row says <i>by construction</i>, agreement is no validation; only the rows marked "
                       "<i>prediction</i> test the method.</div>")
        out.append(_table(["quantity", "paper", "shoerig", "how to read it"],
                          [[html.escape(a), html.escape(b), html.escape(c), html.escape(d)] for a, b, c, d in rows],
                          left=4))
    out.append("</section>")
    return "\n".join(out)


def _unpack(r: dict):
    """The report's inputs as the section renderers use them."""
    ident, cam, figs = r["identification"], r["camera"], r["figures"]
    sims = r["sims"]
    _, sel_sim, sel_df = sims[0]
    return (ident, cam, figs, ident["static"], ident["dynamic"], sims, r.get("montecarlo"), sel_sim, sel_df,
            sel_sim["recommended_speed_kmh"])


def _verdict(sim: dict, mc: dict | None):
    """The headline: the speed limit (refined where the sweep was), its spread and the robust limit."""
    lim = sim.get("speed_limit_kmh", sim["recommended_speed_kmh"])
    low = sim.get("lowest_failing_speed_kmh", sim["first_failing_speed_kmh"])
    if lim is None:
        return (f"No speed meets the criterion: at {_f(low, 'g')} km/h {_f(sim.get('failure'))}.", "verdict bad")
    text = f"Recommended maximum speed: <b>{math.floor(lim + 1e-9):d} km/h</b>"
    if "speed_limit_kmh" in sim:
        bands = ", ".join(f"{a:.1f}–{b:.1f}" for a, b in sim.get("pass_bands_kmh", []))
        text += (f" (the limit, refined to {sim.get('refine_tolerance_kmh', 1):g} km/h: {lim:.1f} km/h, rounded down; "
                 f"lowest failing speed {_f(low, '.1f')} km/h; pass bands {bands or 'none'} km/h)")
    if mc and "sobol" in mc:
        lo, hi = mc["speed_limit_interval_kmh"]
        text += (f". Over the stated assumptions and the identification's errors ({mc['draws']} draws): median "
                 f"<b>{_f(mc['speed_limit_median_kmh'], '.0f')} km/h</b>, {mc['level'] * 100:.0f} % interval "
                 f"<b>{_f(lo, '.0f')}–{_f(hi, '.0f')} km/h</b>; robust limit <b>{_f(mc['robust_speed_limit_kmh'], '.1f')} "
                 f"km/h</b> (the lowest speed that fails anywhere in the ranges: {_f(mc['robust_limit_kmh'], '.1f')} km/h)")
    elif mc:
        lo, hi = mc["interval_kmh"]
        text += (f" — {mc['level'] * 100:.0f} % interval over the identification's uncertainty "
                 f"<b>{lo:g}–{hi:g} km/h</b> ({mc['draws']} Monte Carlo draws)")
    if sim.get("failure") and sim["first_failing_speed_kmh"] is not None:
        text += (f". The sweep's first failing speed, {sim['first_failing_speed_kmh']:g} km/h: "
                 f"{html.escape(sim['failure'])}.")
    return text, "verdict"


def _summary_section(r: dict) -> str:
    ident, cam, figs, st, dyn, sims, mc, sel_sim, sel_df, rec = _unpack(r)
    out = []
    out.append("<section id='summary'><h2>Summary</h2>")
    prov = r.get("provenance") or {}
    if prov.get("kind") == "virtual":
        out.append(f"<div class='warn'><b>Synthetic data.</b> {html.escape(prov.get('description', ''))}</div>")
    verdict, cls = _verdict(sel_sim, mc)
    out.append(f"<div class='{cls}'>{verdict}</div>")
    d0 = dyn[0] if dyn else None
    items = [f"Plate stiffness <b>{st['plate_stiffness_N_per_m']:.1f} N/m</b> (spring {st['spring_stiffness_N_per_m']:.0f} N/m "
             f"through the lever), threshold <b>{st['threshold_force_N']:.2f} N</b>, friction "
             f"<b>{st['friction_force_N']:.3f} N</b> at the plate."]
    if d0:
        items.append(f"Free vibration: {d0['oscillation_frequency_Hz']:.3f} Hz, settles within 1 mm in "
                     f"{d0['decay_time_measured_s']:.2f} s. The published linear viscous model predicts "
                     f"{d0['baseline']['decay_time_s']:.2f} s; the model the data ask for "
                     f"({', '.join(d0['selected']['effects'])}) predicts {d0['selected']['decay_time_s']:.2f} s with a "
                     f"{d0['gain']['rms_residual_ratio']:.0f}× smaller residual.")
    for label, sim, _ in sims[1:]:
        items.append(f"With the {html.escape(label)} the recommended speed would be "
                     f"{_f(sim['recommended_speed_kmh'], 'g')} km/h.")
    items.append(f"Criterion: {html.escape(sel_sim['criterion']['text'])}.")
    out.append("<ul>" + "".join(f"<li>{i}</li>" for i in items) + "</ul>")
    notes = sel_sim["scenario"].get("notes") or []
    if notes:
        out.append("<div class='warn'><b>Scenario assumptions</b> (" + html.escape(sel_sim['scenario'].get('source', ''))
                   + "):<ul>" + "".join(f"<li>{html.escape(n)}</li>" for n in notes) + "</ul></div>")
    out.append("</section>")

    out.append(_data_section(r))
    return "\n".join(out)


def _calibration_section(r: dict) -> str:
    ident, cam, figs, st, dyn, sims, mc, sel_sim, sel_df, rec = _unpack(r)
    out = []
    used = [p for p in cam.get("per_image", []) if p.get("used")]
    rej = [p for p in cam.get("per_image", []) if not p.get("used")]
    out.append("<section id='calibration'><h2>Camera calibration</h2>")
    out.append(_table(["quantity", "value"], [
        ["RMS reprojection error", f"{cam['rms_reprojection_px']:.3f} px"],
        ["images used", f"{len(used)} of {len(used) + len(rej)}"],
        ["scale at the plate", f"{cam['mm_per_px']:.4f} mm/px"],
        ["image size", f"{cam['image_size'][0]} × {cam['image_size'][1]} px"],
        ["focal length fx, fy", f"{cam['camera_matrix'][0][0]:.1f}, {cam['camera_matrix'][1][1]:.1f} px"],
        ["plane board RMS", _f(cam.get('plane', {}).get('rms_reprojection_px'), '.3f') + " px"],
    ]))
    for p in rej:
        out.append(f"<p class='note'>rejected {html.escape(str(p['file']))}: {html.escape(p['reason'])}</p>")
    out.append("</section>")
    return "\n".join(out)


def _tracking_section(r: dict) -> str:
    ident, cam, figs, st, dyn, sims, mc, sel_sim, sel_df, rec = _unpack(r)
    out = []
    out.append("<section id='tracking'><h2>Marker tracking</h2>")
    d0 = dyn[0] if dyn else None
    out.append(_img(figs.get("marker"), "frame with the detected marker"))
    out.append(_img(figs.get("displacement"), "displacement against time"))
    if d0:
        out.append(f"<p class='note'>{d0['frames_used']} frames used, {d0['frames_lost']} lost or below quality; "
                   f"noise {d0['noise_mm'] * 1e3:.2f} µm RMS.</p>")
    out.append("</section>")
    return "\n".join(out)


def _static_section(r: dict) -> str:
    ident, cam, figs, st, dyn, sims, mc, sel_sim, sel_df, rec = _unpack(r)
    out = []
    out.append("<section id='static'><h2>Static records</h2>")
    out.append(_img(figs.get("static"), "static points and fit"))
    rows = []
    for t in st.get("table2", []):
        rows.append([f"{t['load_N']:.0f} N", _f(t["measured_mm"], ".2f"), _f(t["model_mm"], ".2f"),
                     _f(t["difference_mm"], "+.2f"), _f(t.get("paper_simulated_mm"), ".1f"),
                     _f(t.get("paper_difference_mm"), ".1f")])
    out.append("<p>Table 2 comparison: measured (mean of loading and unloading), the linear model fitted here, "
               "and the paper's simulated values.</p>")
    out.append(_table(["load", "measured [mm]", "model [mm]", "difference [mm]", "paper simulated [mm]",
                       "paper difference [mm]"], rows))
    out.append(_table(["parameter", "estimate", "std. error"], [
        ["plate stiffness [N/m]", f"{st['plate_stiffness_N_per_m']:.2f}", _f(st.get('plate_stiffness_N_per_m_stderr'), '.2g')],
        ["spring stiffness [N/m]", f"{st['spring_stiffness_N_per_m']:.0f}", "—"],
        ["threshold [N]", f"{st['threshold_force_N']:.3f}", _f(st.get('threshold_force_N_stderr'), '.2g')],
        ["friction (half gap) [N]", f"{st['friction_force_N']:.4f}", _f(st.get('friction_force_N_stderr'), '.2g')],
        ["curvature (F-test p)", _f(st.get('curvature', {}).get('f_test_p_value'), '.3g'),
         "cubic term used" if st.get("cubic_stiffness_N_per_m3") else "linear"],
    ]))
    out.append("</section>")
    return "\n".join(out)


def _dynamic_section(r: dict) -> str:
    ident, cam, figs, st, dyn, sims, mc, sel_sim, sel_df, rec = _unpack(r)
    out = []
    out.append("<section id='dynamic'><h2>Free vibration</h2>")
    for i, dd in enumerate(dyn):
        out.append(f"<h3>{html.escape(dd['name'])}</h3>")
        out.append(_img(figs.get(f"decay_{i}"), "free decay with models"))
        rows = [["baseline: linear viscous (published form)", _f(dd["baseline"]["rms_residual_mm"], ".4f"),
                 _f(dd["baseline"]["decay_time_s"], ".2f"), _f(dd["baseline"]["bic"], ".0f")]]
        if "published" in dd:
            rows.append(["the paper's own model (§5)", _f(dd["published"]["rms_residual_mm"], ".4f"),
                         _f(dd["published"]["decay_time_s"], ".2f"), "—"])
        rows.append([f"selected: {', '.join(dd['selected']['effects'])}", _f(dd["selected"]["rms_residual_mm"], ".4f"),
                     _f(dd["selected"]["decay_time_s"], ".2f"), _f(dd["selected"]["bic"], ".0f")])
        out.append(_table(["model", "RMS residual [mm]", "predicted decay [s]", "BIC"], rows))
        p = dd["selected"]["parameters"]
        prow = [[html.escape(k), _f(v, ".5g") + (" (between {:.4g} and {:.4g})".format(*p[f"{k}_interval"])
                                                  if f"{k}_interval" in p else ""), _f(p.get(f"{k}_stderr"), ".2g")]
                for k, v in p.items() if not k.endswith("_stderr") and not isinstance(v, list)]
        out.append(_table(["selected model parameter", "estimate", "std. error"], prow))
        out.append(f"<p>Periods of the first three cycles: {', '.join(f'{x:.4f}' for x in dd['periods_s'])} s "
                   f"({dd['oscillation_frequency_Hz']:.3f} Hz); natural frequency of the selected model "
                   f"{dd['natural_frequency_Hz']:.3f} Hz; equivalent mass {dd['equivalent_mass_kg']:.3f} kg "
                   f"(weighed {_f(dd.get('weighed_mass_kg'), '.3f')} kg); decay below 1 mm measured "
                   f"{dd['decay_time_measured_s']:.2f} s.</p>")
    out.append("</section>")
    return "\n".join(out)


def _diagnosis_section(r: dict) -> str:
    ident, cam, figs, st, dyn, sims, mc, sel_sim, sel_df, rec = _unpack(r)
    out = []
    out.append("<section id='diagnosis'><h2>What the published linear model gets wrong</h2>")
    for dd in dyn:
        out.append(f"<p><b>{html.escape(dd['name'])}.</b> {html.escape(dd['diagnosis'])}</p>")
        out.append(f"<p>Gain of the selected model: residual ratio <b>{dd['gain']['rms_residual_ratio']:.1f}</b>, "
                   f"decay-time error ratio <b>{dd['gain']['decay_time_error_ratio']:.1f}</b>.</p>")
        em = dd.get("error_model")
        if em:
            out.append(f"<p class='note'>Measurement error estimated from the record: frame noise "
                       f"{_f(em.get('frame_noise_mm', 0) * 1e3, '.2f')} µm, best model's residual "
                       f"{_f(em.get('best_residual_mm', 0) * 1e3, '.2f')} µm, correlated over "
                       f"{_f(em.get('correlation_time_frames'), '.1f')} frames: {_f(em.get('effective_samples'), '.0f')} "
                       f"effective samples of {em.get('frames')}. {html.escape(em.get('method', ''))}.</p>")
        neg = dd["selected"].get("negligible") or []
        if neg:
            out.append("<p>Present but negligible (below the practical threshold, not named):</p>")
            out.append(_table(["effect", "estimate", "bound", "threshold", "measure"], [
                [html.escape(str(n.get("effect"))), _f(n.get("value"), ".4g"), _f(n.get("bound"), ".4g"),
                 _f(n.get("threshold"), ".4g"), html.escape(str(n.get("measure", "")))] for n in neg]))
        out.append(_img(figs.get(f"residual_{dyn.index(dd)}"), "residual of the selected model"))
        cands = dd.get("candidates", [])
        fitted = [c for c in cands if c.get("status", "fitted") == "fitted"][:10]
        other = [c for c in cands if c.get("status", "fitted") != "fitted"]
        out.append(_table(["candidate effects", "status", "RMS residual [mm]", "BIC (effective n)", "reason"],
                          [[html.escape(", ".join(c["effects"]) or "none"), html.escape(c.get("status", "fitted")),
                            _f(c.get("rms_residual_mm"), ".4f"), _f(c.get("bic_eff", c.get("bic")), ".1f"),
                            html.escape(c.get("reason", ""))] for c in fitted + other]))
        if other:
            out.append(f"<p class='note'>{len(other)} candidate set(s) not fitted or failed, each with its reason "
                       "(above); none is dropped silently.</p>")
    out.append("</section>")
    return "\n".join(out)


def _simulation_section(r: dict) -> str:
    ident, cam, figs, st, dyn, sims, mc, sel_sim, sel_df, rec = _unpack(r)
    out = []
    out.append("<section id='simulation'><h2>Conductor-rail simulation</h2>")
    sc = sel_sim["scenario"]
    out.append(f"<p>Rail {sc['rail']['length_m']} m, supports at {', '.join(map(str, sc['rail']['supports_m']))} m "
               f"({sc['rail']['support_stiffness_N_per_m']} N/m), contact stiffness {sc['contact']['stiffness_N_per_m']:.3g} N/m, "
               f"time step {sc['run']['time_step_s']:g} s, elements {sc['run']['element_length_m']:g} m; flat section "
               f"{sel_sim['flat_section_m'][0]:g}–{sel_sim['flat_section_m'][1]:g} m; working deflection "
               f"{sel_sim['working_deflection_mm']:.1f} mm.</p>")
    out.append(_img(figs.get("sweep"), "speed sweep"))
    out.append(_img(figs.get("history"), "contact force history"))
    for label, sim, df in sims:
        out.append(f"<h3>{html.escape(label)}</h3><p class='note'>shoe: {html.escape(str(sim['scenario']['shoegear'].get('source')))}</p>")
        rows = [[f"{x.speed_kmh:g}", f"{x.contact_force_mean_N:.1f}", f"{x.contact_force_std_N:.1f}",
                 f"{x.contact_force_min_N:.1f}", f"{x.contact_force_max_N:.1f}", f"{int(x.loss_of_contact_count)}",
                 f"{x.loss_of_contact_time_s * 1e3:.1f}", f"{x.plate_acceleration_max_m_s2:.1f}",
                 f"{x.rail_acceleration_max_m_s2:.2f}", f"{int(x.entry_ramp_loss_of_contact_count)}/{int(x.exit_ramp_loss_of_contact_count)}",
                 "pass" if x.passes_criterion else "<b>fail</b>"] for x in df.itertuples()]
        out.append(_table(["km/h", "mean [N]", "std [N]", "min [N]", "max [N]", "losses", "loss time [ms]",
                           "plate acc [m/s²]", "rail acc [m/s²]", "ramp losses in/out", "criterion"], rows, left=0))
        out.append(f"<p>On the sweep's grid: <b>{_f(sim['recommended_speed_kmh'], 'g')} km/h</b> passes with every lower "
                   f"grid speed"
                   + (f"; first failure at {sim['first_failing_speed_kmh']:g} km/h ({html.escape(sim['failure'])})"
                      if sim["first_failing_speed_kmh"] is not None else "") + ".</p>")
    out.append("</section>")
    return "\n".join(out)


def _speed_limit_section(r: dict) -> str:
    ident, cam, figs, st, dyn, sims, mc, sel_sim, sel_df, rec = _unpack(r)
    out = []
    out.append("<section id='speed-limit'><h2>Speed limit with confidence</h2>")
    out.append(_img(figs.get("margin"), "criterion margin against speed"))
    if "pass_bands_kmh" in sel_sim:
        out.append(f"<p>Criterion margin on a fine grid and every pass band's edges bisected to "
                   f"{sel_sim.get('refine_tolerance_kmh', 1):g} km/h: pass bands "
                   f"{', '.join(f'{a:.1f}–{b:.1f}' for a, b in sel_sim['pass_bands_kmh']) or 'none'} km/h; limit "
                   f"<b>{_f(sel_sim['speed_limit_kmh'], '.1f')} km/h</b>, lowest failing speed "
                   f"{_f(sel_sim['lowest_failing_speed_kmh'], '.1f')} km/h.</p>")
    if r.get("working_height"):
        out.append(f"<p class='note'>{html.escape(r['working_height'])}</p>")
    if mc and "sobol" in mc:
        st_ = mc["settings"]
        out.append(f"<p>{mc['draws']} draws ({html.escape(mc['sampler']['method'])}, N = {mc['sampler']['base_samples']}, "
                   f"seed {mc['seed']}) of the scenario's stated ranges together with the identification's standard "
                   f"errors; each draw's limit found to {st_['limit_tolerance_kmh']:g} km/h between "
                   f"{st_['speed_range_kmh'][0]:g} and {st_['speed_range_kmh'][1]:g} km/h. Limit: median "
                   f"<b>{_f(mc['speed_limit_median_kmh'], '.1f')} km/h</b>, {mc['level'] * 100:.0f} % interval "
                   f"<b>{_f(mc['speed_limit_interval_kmh'][0], '.1f')}–{_f(mc['speed_limit_interval_kmh'][1], '.1f')} "
                   f"km/h</b>; robust limit <b>{_f(mc['robust_speed_limit_kmh'], '.1f')} km/h</b>; "
                   f"{mc['draws_with_no_passing_speed']} draws with no passing speed. Executor: "
                   f"{html.escape(mc.get('executor', 'local processes'))}.</p>")
        out.append(_img(figs.get("limit_distribution"), "distribution of the speed limit"))
        out.append(_img(figs.get("sobol"), "Sobol indices"))
        idx = {s["input"]: s for s in mc["sobol"]["indices"]}
        rows = [[html.escape(i["name"]), html.escape(i["distribution"]),
                 html.escape(", ".join(f"{v:g}" for v in i["parameters"])) + (" (× nominal)" if i["relative"] else ""),
                 _f(idx.get(i["group"], {}).get("S1"), ".2f"), _f(idx.get(i["group"], {}).get("ST"), ".2f"),
                 html.escape(i.get("reason", ""))] for i in mc["inputs"]]
        out.append(_table(["assumption", "distribution", "range", "S1", "ST", "why this range"], rows))
        top = max(mc["sobol"]["indices"], key=lambda s: s["ST"], default=None)
        if top:
            out.append(f"<p>The assumption that decides the limit most: <b>{html.escape(top['input'])}</b> "
                       f"(total Sobol index {top['ST']:.2f}).</p>")
    elif mc:
        out.append(f"<p>{mc['draws']} draws of the shoe from the identification's standard errors (seed {mc['seed']}): "
                   f"recommended speed median <b>{mc['recommended_speed_kmh']:g} km/h</b>, "
                   f"{mc['level'] * 100:.0f} % interval <b>{mc['interval_kmh'][0]:g}–{mc['interval_kmh'][1]:g} km/h</b>."
                   " The scenario states no [uncertainty]: the assumptions nobody measured are held at their values.</p>")
        out.append(_img(figs.get("montecarlo"), "Monte Carlo histogram"))
    else:
        out.append("<p class='note'>No Monte Carlo was run (no standard errors and no [uncertainty], or --mc 0).</p>")
    out.append("</section>")

    out.append(_paper_section(r))
    return "\n".join(out)


def _log_section(r: dict) -> str:
    ident, cam, figs, st, dyn, sims, mc, sel_sim, sel_df, rec = _unpack(r)
    out = []
    out.append("<section id='log'><h2>What was done</h2><pre>" + html.escape("\n".join(r["log"])) + "</pre>")
    out.append(f"<p class='note'>{html.escape(r.get('versions', ''))}</p></section>")
    return "\n".join(out)


def render_report(r: dict) -> str:
    """The report's HTML.

    ``r`` holds: ``title``, ``campaign``, ``camera`` (camera.json),
    ``identification`` (identification.json), ``sims`` (list of (label,
    simulation.json, sweep DataFrame)), ``montecarlo`` (or None),
    ``figures`` (name -> PNG bytes), ``provenance`` (where the data came
    from), ``truth_rows`` / ``effects_rows`` (a virtual campaign's truth
    against the identification), ``paper_rows`` (list of (quantity, paper,
    shoerig, how to read it), or None when the campaign is not the paper's
    rig), ``preset_inputs`` (the paper numbers a virtual preset was built
    from), ``log`` (lines), ``versions``.
    """
    out = [f"<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'><title>{html.escape(r['title'])}</title>"
           f"<style>{CSS}</style></head><body>"]
    out.append(f"<h1>{html.escape(r['title'])}</h1><p class='note'>{html.escape(r.get('subtitle', ''))}</p>")
    out.append("<nav>" + "".join(f"<a href='#{s}'>{s.replace('-', ' ')}</a>" for s in SECTIONS) + "</nav>")
    out.append(_summary_section(r))
    out.append(_calibration_section(r))
    out.append(_tracking_section(r))
    out.append(_static_section(r))
    out.append(_dynamic_section(r))
    out.append(_diagnosis_section(r))
    out.append(_simulation_section(r))
    out.append(_speed_limit_section(r))
    out.append(_log_section(r))
    out.append("</body></html>")
    return "\n".join(out)

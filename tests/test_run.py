"""`shoerig run` end to end on a small virtual campaign: the report, its verdict, reuse, interruption."""

import json
import math
import re
from pathlib import Path

import pandas as pd
import pytest
from test_sweep import small_scenario, write_scenario

from shoerig.cli import main
from shoerig.report.html import SECTIONS

pytestmark = pytest.mark.slow


#: the example campaign committed at the repository root (preset 'example': 12 short static records and
#: one 2 s release; it identifies in ~7 s)
EXAMPLE = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    camp = EXAMPLE
    truth = json.loads((EXAMPLE / "truth.json").read_text())
    base = tmp_path_factory.mktemp("run")
    scn = write_scenario(base / "scenario.toml", small_scenario(speeds_kmh=[20, 60, 120]))
    out = base / "out"
    rc = main(["run", str(camp), "--scenario", str(scn), "--out", str(out), "--mc", "3", "--quiet"])
    assert rc == 0
    return camp, scn, out, truth


def _expected_verdict(sweep):
    rec = None
    for r in sweep.sort_values("speed_kmh").itertuples():
        if r.loss_of_contact_count == 0 and r.contact_force_mean_N - 3 * r.contact_force_std_N > 0:
            rec = r.speed_kmh
        else:
            break
    return rec


def test_report_holds_every_section_and_is_self_contained(finished_run):
    _, _, out, _ = finished_run
    html = (out / "report.html").read_text(encoding="utf-8")
    for s in SECTIONS:
        assert f"id='{s}'" in html, s
    # images embedded, nothing fetched from elsewhere
    assert len(re.findall(r'src="data:image/png;base64,', html)) >= 7
    assert not re.search(r'(src|href)="(https?:|file:|/)', html)
    for must in ("Recommended maximum speed", "Table 2", "What the published linear model gets wrong",
                 "Monte Carlo", "The paper beside shoerig", "RMS reprojection error"):
        assert must in html, must
    # provenance: the example campaign is synthetic, and the report says so and checks it against its truth
    assert "Synthetic data." in html and "Truth against identified" in html


def test_report_truth_table_is_the_truth(finished_run):
    """The truth-vs-identified table reads truth.json's own numbers (not the identification's)."""
    _, _, out, truth = finished_run
    from shoerig.io import read_identification

    ident = read_identification(out)
    assert ident.provenance.kind == "virtual" and ident.provenance.truth == truth
    rows = {r["quantity"]: r for r in ident.truth_table()}
    k = rows["plate stiffness"]
    assert k["truth"] == truth["shoegear"]["plate_stiffness_N_per_m"]
    assert k["identified"] == ident.plate_stiffness
    # 0.5 %: the identification benchmark's stiffness tolerance on virtual campaigns
    assert abs(k["error"]) < 5e-3


def test_recommended_speed_and_interval_are_consistent_with_the_sweep(finished_run):
    _, _, out, _ = finished_run
    sweep = pd.read_csv(out / "sweep.csv")
    sim = json.loads((out / "simulation.json").read_text())
    mc = json.loads((out / "montecarlo.json").read_text())
    rec = _expected_verdict(sweep)
    assert sim["recommended_speed_kmh"] == rec
    # the Monte Carlo recommends on the sweep's grid what its refined limit allows (issue 13: the grid's
    # own verdict can skip a failing band between grid speeds, as it does on this rail at 40 km/h)
    on_grid = max((v for v in sweep.speed_kmh if v <= sim["speed_limit_kmh"]), default=None)
    assert mc["nominal"]["recommended_speed_kmh"] == on_grid
    speeds = set(sweep.speed_kmh) | {0.0}
    lo, hi = mc["interval_kmh"]
    assert lo in speeds and hi in speeds and lo <= hi
    # the draws move the parameters by their standard errors (1e-4 relative here): the estimate's own
    # verdict lies inside the interval
    assert lo <= (on_grid or 0.0) <= hi
    html = (out / "report.html").read_text(encoding="utf-8")
    # the headline is the refined limit: below the first failing grid speed, at or above the last passing one
    # unless the refinement found a failing band the grid skipped
    lim = sim["speed_limit_kmh"]
    if lim is not None:
        # the headline rounds the refined limit down to whole km/h (a limit a driver can keep)
        assert f"Recommended maximum speed: <b>{math.floor(lim + 1e-9):d} km/h</b>" in html
        assert sim["first_failing_speed_kmh"] is None or lim < sim["first_failing_speed_kmh"]
        assert [b for b in sim["pass_bands_kmh"] if b[0] <= lim <= b[1]], "the limit lies in a pass band"
    assert "robust limit <b>" in html and "median" in html
    # the baseline (published linear viscous shoe) has its own sweep beside it
    base = pd.read_csv(out / "baseline" / "sweep.csv")
    assert json.loads((out / "baseline" / "simulation.json").read_text())["recommended_speed_kmh"] == _expected_verdict(base)


def test_rerun_reuses_finished_steps_and_redoes_changed_ones(finished_run):
    camp, scn, out, _ = finished_run
    mtime = (out / "identification.json").stat().st_mtime_ns
    assert main(["run", str(camp), "--scenario", str(scn), "--out", str(out), "--mc", "3", "--quiet"]) == 0
    log = (out / "run.log").read_text().splitlines()
    tail = log[-6:]
    assert any("identify: inputs unchanged, reusing" in line for line in tail)
    assert any("monte carlo: unchanged, reusing" in line for line in tail)
    assert (out / "identification.json").stat().st_mtime_ns == mtime
    # a changed scenario re-runs the simulation but not the identification
    scn2 = write_scenario(scn.parent / "scenario2.toml", small_scenario(speeds_kmh=[20, 60]))
    assert main(["run", str(camp), "--scenario", str(scn2), "--out", str(out), "--mc", "0", "--quiet"]) == 0
    tail = (out / "run.log").read_text().splitlines()[-7:]
    assert any("identify: inputs unchanged" in line for line in tail)
    assert any(line.split("  ", 1)[1].startswith("simulate (identified shoe (selected model)): 2 speeds") for line in tail)
    assert list(pd.read_csv(out / "sweep.csv").speed_kmh) == [20, 60]


def test_an_interrupted_step_is_not_trusted_later(finished_run, tmp_path, monkeypatch):
    camp, scn, _, _ = finished_run
    out = tmp_path / "out"
    import shoerig.sim.montecarlo as mcmod

    def boom(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(mcmod, "monte_carlo", boom)
    assert main(["run", str(camp), "--scenario", str(scn), "--out", str(out), "--mc", "2", "--quiet"]) == 130
    assert not (out / "montecarlo.json").exists() and not (out / ".shoerig" / "montecarlo.json").exists()
    assert not (out / "report.html").exists()
    assert not list(out.rglob("*.partial"))
    monkeypatch.undo()
    assert main(["run", str(camp), "--scenario", str(scn), "--out", str(out), "--mc", "2", "--quiet"]) == 0
    tail = (out / "run.log").read_text().splitlines()[-6:]
    assert any("identify: inputs unchanged, reusing" in line for line in tail)
    assert any(line.split("  ", 1)[1].startswith("monte carlo: 2 draws") for line in tail)
    assert (out / "report.html").is_file()


def test_run_refuses_bad_input_before_any_work(tmp_path, capsys):
    camp = EXAMPLE
    bad = small_scenario()
    bad["rail"]["supports_m"] = [0.5, 30.0]
    scn = write_scenario(tmp_path / "bad.toml", bad)
    assert main(["run", str(camp), "--scenario", str(scn), "--out", str(tmp_path / "o"), "--quiet"]) == 2
    assert "supports_m[1]: 30.0 m lies outside the rail" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
    assert main(["run", str(tmp_path / "nowhere"), "--scenario", "paper", "--out", str(tmp_path / "o2"),
                 "--quiet"]) == 2
    assert not (tmp_path / "o2").exists()

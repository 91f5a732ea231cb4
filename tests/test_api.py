"""The Python API (issue 10): the functions the CLI calls, typed results, and unusable output paths."""

import json
from pathlib import Path

import pandas as pd
import pytest
from test_sweep import small_scenario, write_scenario

import shoerig
from shoerig.cli import main
from shoerig.io import read_simulation, write_simulation
from shoerig.results import Identification
from shoerig.sim.scenario import scenario_from_dict
from shoerig.shoegear import Shoegear

EXAMPLE = Path(__file__).resolve().parents[1]


def test_simulate_api_equals_the_cli_and_round_trips(tmp_path):
    """shoerig.simulate and `shoerig simulate` are one code path: same sweep; to/from files loses nothing."""
    d = small_scenario(speeds_kmh=[20, 60])
    scn = write_scenario(tmp_path / "s.toml", d)
    sim = shoerig.simulate(scn, workers=1)
    assert main(["simulate", str(scn), "--out", str(tmp_path / "cli"), "--workers", "1", "--quiet"]) == 0
    cli = pd.read_csv(tmp_path / "cli" / "sweep.csv")
    # the CSV keeps 9 significant digits
    pd.testing.assert_frame_equal(sim.to_pandas().reset_index(drop=True), cli, check_dtype=False, rtol=1e-8)
    write_simulation(tmp_path / "api", sim)
    back = read_simulation(tmp_path / "api", "x")
    assert back.recommended_speed_kmh == sim.recommended_speed_kmh
    assert sorted(back.runs) == [20.0, 60.0]
    # a Shoegear given directly replaces [shoegear]: a stiffer shoe changes the working deflection
    stiff = Shoegear(equivalent_mass=1.47, stiffness=400.0, threshold_force=120.0, viscous_damping=2.73)
    other = shoerig.simulate(scenario_from_dict(d), shoe=stiff, workers=1)
    assert other.data["working_deflection_mm"] == pytest.approx(sim.data["working_deflection_mm"] * 260.6 / 400.0,
                                                               rel=1e-3)  # (130 - 120)/k, penalty set aside: 0.1 %


def test_identification_object_round_trip_and_shoe():
    data = json.loads((EXAMPLE / "truth.json").read_text())
    fake = {"campaign": "x", "static": {"plate_stiffness_N_per_m": 260.0, "threshold_force_N": 120.0,
                                        "friction_force_N": 0.4},
            "dynamic": [{"name": "r", "equivalent_mass_kg": 1.5,
                         "selected": {"effects": ["coulomb_friction"], "parameters": {"coulomb_friction_N": 0.38,
                                                                                      "coulomb_friction_N_stderr": 0.01}},
                         "baseline": {"parameters": {"viscous_damping_N_s_per_m": 2.0}}}]}
    ident = Identification.from_json(fake, truth=data)
    assert Identification.from_json(ident.to_json()).data == ident.data
    shoe = ident.shoe()
    assert (shoe.stiffness, shoe.coulomb_friction, shoe.viscous_damping, shoe.equivalent_mass) == (260.0, 0.38, 0.0, 1.5)
    assert ident.shoe("baseline").viscous_damping == 2.0


def test_unusable_output_paths_exit_2_in_one_line(tmp_path, capsys):
    f = tmp_path / "taken"
    f.write_text("x")
    assert main(["identify", str(EXAMPLE), "--out", str(f), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "exists and is not a folder" in err[0]
    assert main(["calibrate", str(EXAMPLE), "--out", str(tmp_path)]) == 2
    assert "is a folder" in capsys.readouterr().err
    scn = write_scenario(tmp_path / "s.toml", small_scenario(speeds_kmh=[20]))
    assert main(["simulate", str(scn), "--out", str(f), "--quiet"]) == 2
    assert f.read_text() == "x"  # nothing overwritten


@pytest.mark.slow
def test_readme_python_example_runs(monkeypatch, capsys):
    """The README's Python API example, exactly as written, from the repository root."""
    import re

    text = (EXAMPLE / "README.md").read_text(encoding="utf-8")
    block = re.search(r"## Python API.*?```python\n(.*?)```", text, re.S).group(1)
    monkeypatch.chdir(EXAMPLE)
    ns = {}
    exec(compile(block, "README.md", "exec"), ns)
    assert isinstance(ns["ident"], Identification) and ns["ident"].provenance.kind == "virtual"
    assert ns["sim"].recommended_speed_kmh is not None
    assert "speed_kmh" in capsys.readouterr().out


def test_shoerig_identify_is_the_api_even_after_the_subpackage_is_imported(monkeypatch):
    """`import shoerig.identify.static` binds shoerig.identify to the subpackage; it must still call the API."""
    import shoerig.api
    import shoerig.identify.static  # noqa: F401

    seen = {}
    monkeypatch.setattr(shoerig.api, "identify", lambda campaign, **kw: seen.setdefault("args", (campaign, kw)))
    shoerig.identify("somewhere", progress=False)
    assert seen["args"] == ("somewhere", {"progress": False})

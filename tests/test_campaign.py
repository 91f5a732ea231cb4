"""Campaign loading (CONTRACT §1): valid campaigns load, malformed ones are refused clearly."""

import pytest

from shoerig.campaign import load_campaign
from shoerig.cli import main
from shoerig.errors import CampaignError

VALID = """
[campaign]
name = "t"

[rig]
pivot_to_plate_mm = 428.0
pivot_to_spring_mm = 65.0
moving_mass_kg = 8.914

[camera]
calibration_images = "calibration/cal_*.png"
plane_image = "calibration/plane.png"
board = { inner_corners = [9, 6], square_mm = 12.0 }

[[static]]
load_N = 130.0
direction = "loading"
video = "videos/s.avi"

[[dynamic]]
name = "release"
video = "videos/d.avi"
load_before_N = 140.0
load_after_N = 130.0
"""


@pytest.fixture
def folder(tmp_path):
    (tmp_path / "calibration").mkdir()
    (tmp_path / "videos").mkdir()
    for f in ["calibration/cal_00.png", "calibration/cal_01.png", "calibration/plane.png",
              "videos/s.avi", "videos/d.avi"]:
        (tmp_path / f).write_bytes(b"x")
    (tmp_path / "campaign.toml").write_text(VALID)
    return tmp_path


def test_valid_campaign_loads(folder):
    c = load_campaign(folder)
    assert c.name == "t"
    assert c.rig.pivot_to_plate == pytest.approx(0.428)
    assert len(c.camera.calibration_images) == 2  # the glob matched both
    assert c.camera.board.square == pytest.approx(0.012)
    assert c.static[0].load == 130.0 and c.static[0].direction == "loading"
    assert c.dynamic[0].load_after == 130.0
    assert load_campaign(folder / "campaign.toml").name == "t"  # the file works as well as the folder


@pytest.mark.parametrize("old, new, names", [
    ('name = "t"', 'name = "t"\ncolour = "red"', ["[campaign]", "colour"]),
    ('load_N = 130.0', 'load_N = "abc"', ["[[static]][0].load_N", "expected a number"]),
    ('load_N = 130.0', 'load_N = -5.0', ["[[static]][0].load_N", "negative"]),
    ('direction = "loading"', 'direction = "sideways"', ["[[static]][0].direction", "sideways"]),
    ('video = "videos/s.avi"', 'video = "videos/missing.avi"', ["[[static]][0].video", "missing.avi"]),
    ('inner_corners = [9, 6]', 'inner_corners = [9]', ["inner_corners"]),
    ('square_mm = 12.0', 'square_mm = 0', ["square_mm", "positive"]),
    ('"calibration/cal_*.png"', '"calibration/none_*.png"', ["calibration_images", "matches no file"]),
    ('load_after_N = 130.0', 'load_after_N = 140.0', ["load_after_N", "load change"]),
    ('pivot_to_spring_mm = 65.0\n', '', ["[rig]", "pivot_to_spring_mm"]),
    ('[campaign]', '[campaign', ["not valid TOML"]),
])
def test_malformed_campaign_is_refused_naming_file_and_key(folder, old, new, names):
    text = VALID.replace(old, new, 1)
    assert text != VALID
    (folder / "campaign.toml").write_text(text)
    with pytest.raises(CampaignError) as e:
        load_campaign(folder)
    msg = str(e.value)
    assert "campaign.toml" in msg
    for n in names:
        assert n in msg


def test_missing_campaign_file(tmp_path):
    with pytest.raises(CampaignError, match="no campaign here"):
        load_campaign(tmp_path)


def test_cli_bad_input_exits_2_with_one_message(tmp_path, capsys):
    (tmp_path / "keep.txt").write_text("mine")
    assert main(["virtual-rig", str(tmp_path), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "not empty" in err and "Traceback" not in err
    assert (tmp_path / "keep.txt").read_text() == "mine"  # nothing touched
    assert main(["virtual-rig", str(tmp_path / "x"), "--effects", "magic", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "unknown effect" in err and "magic" in err
    assert not (tmp_path / "x").exists()
    assert main(["virtual-rig", str(tmp_path / "y"), "--preset", "nope", "--quiet"]) == 2
    assert "unknown preset" in capsys.readouterr().err


def test_the_repository_example_campaign_loads():
    from pathlib import Path
    import json
    root = Path(__file__).resolve().parents[1]
    camp = load_campaign(root)
    truth = json.loads((root / "truth.json").read_text())
    assert camp.name == truth["generator"]["name"] == "shoegear-example"
    assert len(camp.static) == len(truth["static"]) == 12
    size = sum(p.stat().st_size for d in ("videos", "calibration") for p in (root / d).rglob("*"))
    assert size < 20e6  # the budget for the committed example


def test_paper_rig_key(folder):
    assert load_campaign(folder).paper_rig is False  # never inferred from the lever's dimensions
    (folder / "campaign.toml").write_text(VALID.replace('name = "t"', 'name = "t"\npaper_rig = true'))
    assert load_campaign(folder).paper_rig is True
    (folder / "campaign.toml").write_text(VALID.replace('name = "t"', 'name = "t"\npaper_rig = "yes"'))
    with pytest.raises(CampaignError, match=r"\[campaign\].paper_rig"):
        load_campaign(folder)


def test_track_instead_of_video(folder):
    (folder / "tracks").mkdir()
    (folder / "tracks" / "d.csv").write_text("frame,time_s,y_mm\n0,0.0,-10.0\n")
    text = VALID.replace('video = "videos/d.avi"', 'track = "tracks/d.csv"')
    (folder / "campaign.toml").write_text(text)
    c = load_campaign(folder)
    assert c.dynamic[0].video is None and c.dynamic[0].track == (folder / "tracks" / "d.csv").resolve()
    both = VALID.replace('video = "videos/d.avi"', 'video = "videos/d.avi"\ntrack = "tracks/d.csv"')
    (folder / "campaign.toml").write_text(both)
    with pytest.raises(CampaignError, match="exactly one of 'video' and 'track'"):
        load_campaign(folder)
    # a campaign of tracks only needs no camera
    tracks_only = text.replace('video = "videos/s.avi"', 'track = "tracks/d.csv"')
    cam = tracks_only[tracks_only.index("[camera]"):tracks_only.index("[[static]]")]
    (folder / "campaign.toml").write_text(tracks_only.replace(cam, ""))
    assert load_campaign(folder).camera is None
    (folder / "campaign.toml").write_text(text.replace(cam, ""))
    with pytest.raises(CampaignError, match="camera"):
        load_campaign(folder)


def test_a_static_record_may_give_its_frames_timestamps(folder):
    # a folder of frames has no frame rate: an independently written campaign gave its static
    # records timestamps as its dynamic ones, and was refused for an unknown key
    (folder / "videos" / "s_timestamps.csv").write_text("frame,time_s\n0,0.0\n")
    text = VALID.replace('video = "videos/s.avi"', 'video = "videos/s.avi"\ntimestamps = "videos/s_timestamps.csv"')
    (folder / "campaign.toml").write_text(text)
    c = load_campaign(folder)
    assert c.static[0].timestamps == (folder / "videos" / "s_timestamps.csv").resolve()
    assert c.dynamic[0].timestamps is None
    (folder / "campaign.toml").write_text(text.replace("s_timestamps.csv", "none.csv"))
    with pytest.raises(CampaignError, match=r"\[\[static\]\]\[0\]\.timestamps"):
        load_campaign(folder)
    (folder / "tracks").mkdir()
    (folder / "tracks" / "s.csv").write_text("frame,time_s,y_mm\n0,0.0,-10.0\n")
    (folder / "campaign.toml").write_text(text.replace('video = "videos/s.avi"', 'track = "tracks/s.csv"'))
    with pytest.raises(CampaignError, match="only with a video"):
        load_campaign(folder)


def test_track_names_keep_a_frame_folders_whole_name(tmp_path):
    # frame folders named by their load: the stem of "static_117.6_loading" is "static_117", the
    # same as "static_117.6_unloading"'s, and one record's tracks/*.csv overwrote the other's
    from types import SimpleNamespace

    from shoerig.pipeline import track_names

    for name in ("static_117.6_loading", "static_117.6_unloading"):
        (tmp_path / name).mkdir()
    rec = SimpleNamespace
    camp = SimpleNamespace(
        static=[rec(index=0, video=tmp_path / "static_117.6_loading", track=None),
                rec(index=1, video=tmp_path / "static_117.6_unloading", track=None),
                rec(index=2, video=tmp_path / "a" / "s.avi", track=None),
                rec(index=3, video=tmp_path / "b" / "s.mp4", track=None),
                rec(index=4, video=tmp_path / "c" / "s_2.mp4", track=None)],
        dynamic=[rec(name="release", video=None, track=tmp_path / "tracks" / "release_150.3.csv")])
    assert track_names(camp) == {("static", 0): "static_117.6_loading", ("static", 1): "static_117.6_unloading",
                                 ("static", 2): "s", ("static", 3): "s_2", ("static", 4): "s_2_2",
                                 ("dynamic", "release"): "release_150.3"}


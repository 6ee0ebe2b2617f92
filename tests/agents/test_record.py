import json

import pytest

from agents.record import RecordConfig, main, record


def test_an_episode_video_is_written_with_its_log(tmp_path):
    out = tmp_path / "videos"
    log = record(RecordConfig(env="grasp", poses="gt", episodes=2, out_dir=str(out)))
    assert [entry["seed"] for entry in log] == [10_000, 10_001]
    videos = sorted(p.name for p in out.glob("*.mp4"))
    assert videos == ["scripted-grasp-gt-episode-0.mp4", "scripted-grasp-gt-episode-1.mp4"]
    assert all((out / name).stat().st_size > 1000 for name in videos)
    written = json.loads((out / "scripted-grasp-gt.json").read_text())
    assert written["episodes"] == log and written["config"]["poses"] == "gt"


def test_bad_record_options_are_refused(capsys):
    with pytest.raises(SystemExit) as exit_:
        main(["--poses", "telepathy"])
    assert exit_.value.code == 2
    assert "poses must be one of" in capsys.readouterr().err

import json

import pytest

from agents.evaluate import (
    Agent,
    family_statistics,
    format_families,
    main,
    pose_statistics,
    run_episodes,
)


def test_scripted_episodes_report_success_and_pose_errors():
    result = run_episodes(Agent("scripted"), "OVE6D/ClutterGrasp-v0", "gt", episodes=2,
                          objects_max=3, progress=False)
    assert result["episodes"] == 2 and len(result["per_episode"]) == 2
    assert sum(f["episodes"] for f in result["by_family"].values()) == 2
    assert 0.0 <= result["success_rate"] <= 1.0
    errors = result["pose_errors"]
    assert errors["valid_rate"] == 1.0 and errors["add_recall"] == 1.0
    assert errors["median_translation_error_m"] < 1e-6
    assert set(result["reestimates"]) == {"right", "wrong", "not_valid"}
    assert result["reestimates"] == {k: sum(e["reestimates"][k] for e in result["per_episode"])
                                     for k in result["reestimates"]}


def test_pose_statistics_on_a_hand_made_log():
    log = [{"valid": True, "add_correct": True, "translation_error_m": 0.002,
            "rotation_error_deg": 1.0, "time_ms": 30.0},
           {"valid": True, "add_correct": False, "translation_error_m": 0.004,
            "rotation_error_deg": 3.0, "time_ms": 50.0},
           {"valid": False}, {"valid": False}]
    stats = pose_statistics(log)
    assert stats == {"valid_rate": 0.5, "add_recall": 0.5, "median_translation_error_m": 0.003,
                     "median_rotation_error_deg": 2.0, "median_time_ms": 40.0}
    assert pose_statistics([{"valid": False}]) == {"valid_rate": 0.0}


def test_family_statistics_on_a_hand_made_log():
    log = [{"family": "box", "success": False}, {"family": "can", "success": True},
           {"family": "box", "success": True}, {"family": "box", "success": False}]
    by_family = family_statistics(log)
    assert by_family == {"box": {"episodes": 3, "successes": 1},
                         "can": {"episodes": 1, "successes": 1}}
    assert list(by_family) == ["box", "can"]  # most episodes first
    table = format_families([{"policy": "runs/a", "env": "E-v0", "poses": "gt",
                              "by_family": by_family},
                             {"policy": "runs/b", "env": "E-v0", "poses": "gt",
                              "by_family": {"can": {"episodes": 2, "successes": 0}}}])
    assert table.splitlines()[2:] == ["| a | E-v0 | gt | 1/3 | 1/1 |",
                                      "| b | E-v0 | gt | – | 0/2 |"]


def test_cli_writes_results_plot_and_tables(tmp_path):
    argv = ["--episodes", "1", "--env", "OVE6D/ClutterGrasp-v0", "--poses", "gt",
            "--objects-max", "3", "--out-dir", str(tmp_path), "--doc", str(tmp_path / "doc.md")]
    assert main(argv) == 0
    results = json.loads((tmp_path / "results.json").read_text())
    assert [(r["policy"], r["poses"]) for r in results] == [("scripted", "gt")]
    assert (tmp_path / "success.png").stat().st_size > 1000
    tables = (tmp_path / "table.md").read_text()
    assert "| scripted | OVE6D/ClutterGrasp-v0 | gt | 1 |" in tables
    assert (tmp_path / "doc.md").read_text() == (
        f"```text\npython -m agents.evaluate {' '.join(argv)}\n```\n\n{tables}")


def test_learned_policies_act_only_in_the_mode_they_were_trained_in(tmp_path):
    with pytest.raises(ValueError, match="acts in OVE6D/ClutterGrasp-v0"):
        run_episodes(Agent("sac-gt"), "OVE6D/ClutterPick-v0", "gt", episodes=1)
    with pytest.raises(ValueError, match="not a folder written by agents.train"):
        run_episodes(Agent(str(tmp_path)), "OVE6D/ClutterPick-v0", "gt", episodes=1)


def test_min_score_reaches_the_estimator_of_the_wrapper():
    from agents.common import pose_config
    from ove6d.estimator import MIN_SCORE

    assert pose_config("estimated").estimator.min_score == MIN_SCORE
    config = pose_config("estimated", min_score=0.0)
    assert config.estimator.min_score == 0.0 and config.estimator.icp == "after"
    with pytest.raises(ValueError, match="min_score must be finite"):
        pose_config("estimated", min_score=float("nan"))


def test_episodes_played_by_ray_tasks_are_the_serial_episodes(ray_workers):
    serial, remote = (run_episodes(Agent("scripted"), "OVE6D/ClutterPick-v0", "gt", episodes=3,
                                   objects_max=3, progress=False, parallel=parallel)
                      for parallel in (None, ray_workers))
    keys = ("seed", "target", "success", "divergence")
    assert [[e[k] for k in keys] for e in remote["per_episode"]] == \
           [[e[k] for k in keys] for e in serial["per_episode"]]
    assert remote["success_rate"] == serial["success_rate"]

"""The environment soak (``python -m envs.soak``): a seeded, bounded run of 200 short
random-action episodes across both environments, half of them behind the pose-estimation
wrapper, and the command's counting of what must never happen."""

import json

import numpy as np
import pytest

import envs  # noqa: F401
from envs import soak as soak_module
from envs.clutter_env import ClutterEnv
from envs.pick_v0 import ClutterPickEnv
from envs.scene import ClutterScene
from envs.soak import (
    FAILURES,
    SoakConfig,
    format_memory,
    format_table,
    main,
    memory_growth,
    soak,
)

SMALL = {"per_family": 1, "objects_min": 2, "objects_max": 4, "settle_max_steps": 300,
         "estimate_every": 0, "progress": False}
SMALL_ARGS = ["--per-family", "1", "--objects-min", "2", "--objects-max", "4",
              "--settle-max-steps", "300", "--no-progress"]


def test_random_actions_never_crash_and_every_divergence_is_flagged(tmp_path):
    pick = soak(SoakConfig(env_ids=("OVE6D/ClutterPick-v0",), episodes=150, steps=4,
                           out_file=str(tmp_path / "pick.json"), **SMALL))
    grasp = soak(SoakConfig(env_ids=("OVE6D/ClutterGrasp-v0",), episodes=50, steps=1,
                            out_file=str(tmp_path / "grasp.json"), **SMALL))
    for summary in (pick, grasp):
        assert summary["ok"], (format_table(summary), summary["crash_examples"])
        assert [summary["totals"][k] for k in FAILURES] == [0] * len(FAILURES)
        assert {r["route"] for r in summary["rows"]} == {"env", "ground_truth"}
    assert pick["totals"]["episodes"] == 150 and grasp["totals"]["steps"] == 50
    assert json.loads((tmp_path / "grasp.json").read_text()) == json.loads(json.dumps(grasp))
    flagged = pick["totals"]["flagged_divergences"] + grasp["totals"]["flagged_divergences"]
    assert flagged < 20  # divergence is the exception, not the rule


def test_the_command_runs_every_route_writes_its_summary_and_exits_0(tmp_path, capsys):
    out = tmp_path / "soak" / "summary.json"
    status = main(["--episodes", "4", "--steps", "2", "--estimate-every", "2", "--views", "200",
                   "--db-dir", str(tmp_path / "codebooks"), "--out-file", str(out), *SMALL_ARGS])
    assert status == 0
    summary = json.loads(out.read_text())
    assert {(r["env"], r["route"]) for r in summary["rows"]} == {
        (env_id, route) for env_id in ("OVE6D/ClutterPick-v0", "OVE6D/ClutterGrasp-v0")
        for route in ("env", "estimate")}
    assert summary["ok"] and summary["totals"]["episodes"] == 4
    assert "| total |  | 4 |" in capsys.readouterr().out
    assert not list(out.parent.glob("*.tmp*"))  # written atomically: no temporary left


@pytest.mark.filterwarnings("ignore:.*not within the observation space")
def test_crashes_and_nan_observations_are_counted_and_fail_the_command(tmp_path, monkeypatch,
                                                                        capsys):
    step, calls = ClutterPickEnv.step, []

    def faulty_step(self, action):
        calls.append(1)
        if len(calls) == 2:
            raise RuntimeError("injected fault")
        observation, *rest = step(self, action)
        if len(calls) == 3:
            observation["target_pose"][0] = np.nan
        return observation, *rest

    monkeypatch.setattr(ClutterPickEnv, "step", faulty_step)
    out = tmp_path / "soak.json"
    status = main(["--episodes", "3", "--steps", "2", "--env-ids", "OVE6D/ClutterPick-v0",
                   "--routes", "env", "--estimate-every", "0", "--out-file", str(out),
                   *SMALL_ARGS])
    assert status == 1
    summary = json.loads(out.read_text())
    assert summary["totals"]["crashes"] == 1 and summary["totals"]["episodes"] == 3
    assert summary["totals"]["nonfinite_observations"] == 1
    crash = summary["crash_examples"][0]
    assert crash["episode"] == 0 and crash["error"].startswith("RuntimeError: injected fault (")
    assert crash["seed"] == SoakConfig(episodes=3).schedule()[0][2]
    printed = capsys.readouterr().out
    assert "crash in episode 0" in printed and "FAILED" in printed


def test_divergences_the_env_does_not_flag_are_counted(tmp_path, monkeypatch):
    monkeypatch.setattr(ClutterEnv, "_simulate", lambda self, run: (run(), None)[1])  # no flag
    monkeypatch.setattr(ClutterScene, "diverged", lambda self: "injected")
    summary = soak(SoakConfig(episodes=2, steps=3, env_ids=("OVE6D/ClutterPick-v0",),
                              routes=("env",), out_file=str(tmp_path / "soak.json"), **SMALL))
    totals = summary["totals"]
    assert not summary["ok"]
    assert totals["unflagged_at_reset"] == 2 and totals["unflagged_divergences"] == 2 + 6
    assert totals["flagged_divergences"] == 0


def test_the_schedule_alternates_ids_cycles_routes_and_replays_an_episode_alone(tmp_path):
    config = SoakConfig(episodes=8, routes=("env", "ground_truth"), steps=2,
                        out_file=str(tmp_path / "soak.json"), **{**SMALL, "estimate_every": 3})
    schedule = config.schedule()
    assert [(env_id[6:], route) for env_id, route, _ in schedule] == [
        ("ClutterPick-v0", "env"), ("ClutterGrasp-v0", "env"),
        ("ClutterPick-v0", "ground_truth"), ("ClutterGrasp-v0", "ground_truth"),
        ("ClutterPick-v0", "estimate"), ("ClutterGrasp-v0", "estimate"),
        ("ClutterPick-v0", "ground_truth"), ("ClutterGrasp-v0", "ground_truth")]
    assert len({seed for _, _, seed in schedule}) == 8
    assert SoakConfig(episodes=20, estimate_every=3).schedule()[:8] == schedule  # a longer run
    assert soak_module.replay(config, 2) == soak_module.replay(config, 2)
    assert main(["--episodes", "8", "--steps", "2", "--replay", "1", *SMALL_ARGS]) == 0


def test_resident_memory_is_sampled_every_n_episodes_and_reported(tmp_path):
    config = SoakConfig(episodes=7, steps=2, env_ids=("OVE6D/ClutterPick-v0",), routes=("env",),
                        memory_every=2, out_file=str(tmp_path / "soak.json"), **SMALL)
    assert config.warmup_episodes() == 3  # half of a run shorter than memory_warmup
    summary = soak(config)
    memory = summary["memory"]
    assert [s["episode"] for s in memory["samples"]] == [2, 3, 4, 6, 7]
    assert all(s["rss_mb"] > 50 for s in memory["samples"])  # an interpreter with MuJoCo
    assert all(20 < s["private_mb"] < s["rss_mb"] for s in memory["samples"])  # libraries mapped
    assert memory["peak_rss_mb"] >= max(s["rss_mb"] for s in memory["samples"])
    growth = memory["growth"]
    assert growth["from_episode"] >= 3 and growth["max_growth_mb"] == 50.0
    assert summary["ok"] == growth["ok"]
    assert json.loads((tmp_path / "soak.json").read_text())["memory"] == memory
    table = format_memory(summary)
    assert table.startswith("| episode | resident MiB | private MiB |") and "| 7 |" in table
    assert "private memory growth after the warm-up (episode 3)" in table


def test_memory_growth_after_the_warm_up_beyond_the_limit_fails():
    flat = [(10, 900.0), (100, 1300.0), (150, 1310.0), (200, 1320.0)]
    check = memory_growth(flat, 100, 50.0)  # what the warm-up grew does not count
    assert check["ok"] and check["from_mb"] == 1300.0 and check["growth_mb"] == 20.0
    growing = [(100, 1300.0), (150, 1349.0), (200, 1351.0), (250, 1340.0)]
    check = memory_growth(growing, 100, 50.0)  # the peak after the warm-up counts, not the end
    assert not check["ok"] and check["peak_mb"] == 1351.0 and check["growth_mb"] == 51.0
    assert memory_growth(growing, 100, 0.0)["ok"]  # no limit
    assert memory_growth(growing, 120, 50.0)["from_episode"] == 100  # the last sample before
    assert memory_growth([(5, 700.0)], 5, 50.0)["growth_mb"] == 0.0
    # A warm-up ending on a passing high hides nothing that grows after it.
    dip = [(100, 1300.0), (250, 1250.0), (500, 1290.0), (750, 1280.0), (1000, 1310.0)]
    check = memory_growth(dip, 100, 50.0)
    assert check["growth_mb"] == 60.0 and check["from_episode"] == 250 and not check["ok"]
    assert memory_growth([(100, 1300.0), (200, 1200.0)], 100, 50.0)["growth_mb"] == 0.0
    with pytest.raises(ValueError, match="warm-up"):
        memory_growth(growing, 50, 50.0)
    with pytest.raises(ValueError, match="increasing"):
        memory_growth([(100, 1.0), (100, 2.0)], 100, 50.0)
    with pytest.raises(ValueError, match="max_growth_mb"):
        memory_growth(flat, 100, -1.0)


def test_the_warm_up_waits_for_every_env_and_route_and_the_limit_is_configurable(tmp_path,
                                                                                 monkeypatch,
                                                                                 capsys):
    assert SoakConfig(episodes=1000).warmup_episodes() == 100
    assert SoakConfig(episodes=40, estimate_every=0).warmup_episodes() == 20
    assert SoakConfig(episodes=30, estimate_every=10).warmup_episodes() == 20  # estimate: 18, 19
    with pytest.raises(ValueError, match="max_growth_mb"):
        SoakConfig(max_growth_mb=-1.0)
    with pytest.raises(ValueError, match="memory_every"):
        SoakConfig(memory_every=0)
    readings = iter(range(1000, 100000, 30))  # 30 MiB more at every sample
    monkeypatch.setattr(soak_module, "private_mb", lambda: float(next(readings)))
    args = ["--episodes", "4", "--steps", "1", "--env-ids", "OVE6D/ClutterPick-v0", "--routes",
            "env", "--estimate-every", "0", "--memory-every", "1", "--out-file",
            str(tmp_path / "soak.json"), *SMALL_ARGS]
    assert main([*args, "--max-growth-mb", "100"]) == 0  # 2 -> 4: +60
    assert main([*args, "--max-growth-mb", "50"]) == 1
    summary = json.loads((tmp_path / "soak.json").read_text())
    assert not summary["ok"] and summary["totals"]["crashes"] == 0
    assert summary["memory"]["growth"]["growth_mb"] == 60.0
    assert "TOO MUCH" in capsys.readouterr().out
    # Pages of mapped files (codebooks read further) are reported, not limited.
    monkeypatch.setattr(soak_module, "private_mb", lambda: 900.0)
    monkeypatch.setattr(soak_module, "resident_mb", lambda: float(next(readings)))
    assert main([*args, "--max-growth-mb", "50"]) == 0
    samples = json.loads((tmp_path / "soak.json").read_text())["memory"]["samples"]
    assert samples[-1]["rss_mb"] - samples[0]["rss_mb"] == 90.0
    assert {s["private_mb"] for s in samples} == {900.0}


def test_the_goal_form_soaks_by_id_with_the_estimator_inside_it(tmp_path):
    summary = soak(SoakConfig(env_ids=("OVE6D/ClutterPickGoal-v0",), episodes=6, steps=3,
                              routes=("env", "ground_truth"), out_file=str(tmp_path / "goal.json"),
                              max_growth_mb=0.0, **{**SMALL, "estimate_every": 3, "views": 100,
                                 "db_dir": str(tmp_path / "db")}))
    assert summary["ok"], (format_table(summary), summary["crash_examples"])
    assert {r["route"] for r in summary["rows"]} == {"env", "ground_truth", "estimate"}
    assert summary["totals"]["steps"] == 18

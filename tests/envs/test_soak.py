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
from envs.soak import FAILURES, SoakConfig, format_table, main, soak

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

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO, SAC

from agents.curves import plot_curves, read_monitor, rolling_mean
from agents.train import (
    TrainConfig,
    build_model,
    build_vec_env,
    learn_while_stepping,
    load_policy,
    make_policy_env,
    train,
)
from envs.scene import clutter_config


def _config(tmp_path, **overrides):
    values = {"poses": "gt", "steps": 6, "minutes": 0.0, "n_envs": 1, "objects": "test",
              "objects_max": 3, "learning_starts": 2, "batch_size": 4,
              "out_dir": str(tmp_path / "run")}
    return TrainConfig(**{**values, **overrides})


def test_sac_run_writes_a_policy_that_loads_without_pickle(tmp_path):
    summary = train(_config(tmp_path))
    run = tmp_path / "run"
    assert summary["steps"] == summary["episodes"] == 6  # a grasp episode is one step
    for name in ("policy.zip", "policy.safetensors", "config.json", "progress.csv",
                 "monitor.csv"):
        assert (run / name).is_file(), name
    assert json.loads((run / "config.json").read_text())["config"]["algo"] == "sac"
    assert len((run / "monitor.csv").read_text().splitlines()) == 2 + 6  # header lines + eps
    policy, model = load_policy(run), SAC.load(run / "policy.zip")
    assert model.gradient_steps == 1  # as configured, though it trained while stepping
    observations = np.random.default_rng(0).normal(size=(5, 14)).astype(np.float32)
    np.testing.assert_allclose(policy.predict(observations, deterministic=True)[0],
                               model.predict(observations, deterministic=True)[0], atol=1e-6)
    assert len(read_monitor(run)["is_success"]) == 6
    plot_curves([str(run)], tmp_path / "curves.png", window=3)
    assert (tmp_path / "curves.png").stat().st_size > 1000


def test_rolling_mean_by_hand():
    np.testing.assert_allclose(rolling_mean(np.array([1.0, 0, 1, 1]), 2), [1, 0.5, 0.5, 1])
    np.testing.assert_allclose(rolling_mean(np.array([1.0, 0, 1, 1]), 10), [1, 0.5, 2 / 3, 0.75])


def test_ppo_in_two_subprocess_envs(tmp_path):
    summary = train(_config(tmp_path, algo="ppo", n_envs=2, steps=8, batch_size=8))
    assert summary["steps"] >= 8
    model = PPO.load(tmp_path / "run" / "policy.zip")
    assert model.n_envs == 2


@pytest.mark.parametrize("overlapped", [False, True])
def test_learning_while_stepping_trains_as_often_as_sb3_does_after_the_step(tmp_path,
                                                                           overlapped):
    config = _config(tmp_path, steps=10, train_freq=2, gradient_steps=3,
                     learn_while_stepping=overlapped)
    env = build_vec_env(config)
    model = build_model(config, env)
    if overlapped:
        learn_while_stepping(model, env, config)
    model.learn(total_timesteps=10)
    assert model._n_updates == 4 * 3  # after steps 4, 6, 8 and 10 (learning starts after 2)
    env.close()
    with pytest.raises(ValueError, match="learn_while_stepping needs"):
        learn_while_stepping(model, build_vec_env(_config(tmp_path, learn_while_stepping=False)),
                             config)


def test_clutter_preset_reaches_the_training_scenes():
    scene = make_policy_env("gt", views=100, clutter="dense", objects_max=0).unwrapped.scene
    assert scene.config == clutter_config("dense")
    with pytest.raises(ValueError, match="clutter must be one of"):
        TrainConfig(clutter="pile")
    with pytest.raises(ValueError, match="train_freq must be >= 1"):
        TrainConfig(train_freq=0)


def test_bad_configs_and_folders_raise(tmp_path):
    with pytest.raises(ValueError, match="algo must be one of"):
        TrainConfig(algo="dqn")
    with pytest.raises(ValueError, match="poses must be one of"):
        TrainConfig(poses="oracle")
    with pytest.raises(ValueError, match="policy.safetensors"):
        (tmp_path / "config.json").write_text("{}")
        load_policy(tmp_path)


def test_a_rerun_resumes_sac_from_its_numbered_checkpoint(tmp_path):
    from agents.checkpoints import latest_checkpoint

    first = train(_config(tmp_path, steps=6))
    assert first["resumed_at"] == 0
    checkpoint = latest_checkpoint(tmp_path / "run")
    assert checkpoint.name == f"{6:010d}"
    with np.load(checkpoint / "replay.npz", allow_pickle=False) as replay:
        assert int(replay["pos"]) == 6
    second = train(_config(tmp_path, steps=10))
    assert second["resumed_at"] == 6 and second["steps"] == 10
    assert latest_checkpoint(tmp_path / "run").name == f"{10:010d}"
    assert not (checkpoint / "replay.npz").exists()  # one buffer kept: the newest's
    assert (checkpoint / "state.pt").is_file()
    assert len(read_monitor(tmp_path / "run")["is_success"]) == 10  # both sessions' episodes
    assert (tmp_path / "run" / f"resumed-{6:010d}.monitor.csv").is_file()
    with pytest.raises(ValueError, match="another algorithm"):
        train(_config(tmp_path, algo="ppo", steps=12, batch_size=8))
    (latest_checkpoint(tmp_path / "run") / "replay.npz").unlink()  # carried without its buffer
    third = train(_config(tmp_path, steps=12))
    assert third["resumed_at"] == 10 and third["steps"] == 12


def test_shipped_policies_load_by_name_with_their_own_architecture():
    for name, width in (("sac-estimated", 128), ("sac-gt", 128), ("her-pick", 256)):
        policy = load_policy(name)
        assert policy.actor.latent_pi[0].out_features == width
    with pytest.raises(ValueError, match="shipped policies"):
        load_policy("no-such-policy")


def test_the_shipped_her_pick_run_acts_in_todays_goal_spaces_within_its_budget():
    from envs.goal_wrapper import goal_spaces

    run = Path(__file__).parents[2] / "training" / "her-pick"
    policy = load_policy(run)
    assert policy.actor.latent_pi[0].out_features == 256
    shipped = load_policy("her-pick")  # the run's policy, shipped in the package by name
    for key, value in policy.state_dict().items():
        assert torch.equal(shipped.state_dict()[key], value), key
    observations = {k: np.stack([space.sample() for _ in range(3)])
                    for k, space in goal_spaces()[0].spaces.items()}
    actions = policy.predict(observations, deterministic=True)[0]
    assert actions.shape == (3, 5) and np.abs(actions).max() <= 1.0
    written = json.loads((run / "config.json").read_text())
    assert sum(s["config"]["minutes"] for s in written["stages"]) <= 240  # the 4 h budget
    assert written["stages"][-1]["steps"] == written["steps"]


def test_her_pick_from_scratch_resumes_with_its_episodes_and_hides_the_true_goal(tmp_path,
                                                                                 monkeypatch):
    from agents.checkpoints import latest_checkpoint
    from envs.goal_wrapper import goal_spaces

    monkeypatch.setenv("OVE6D_CACHE", str(tmp_path / "cache"))  # its own scene bank
    overrides = {"env": "pick", "her": True, "steps": 320, "learning_starts": 160,
                 "batch_size": 8, "buffer_size": 1000, "scene_bank": 2}
    first = train(_config(tmp_path, **overrides))
    assert first["steps"] == 320 and first["episodes"] == 2
    checkpoint = latest_checkpoint(tmp_path / "run")
    with np.load(checkpoint / "replay.npz", allow_pickle=False) as replay:
        assert replay["observations.desired_goal"].shape == (1000, 1, 3)
        np.testing.assert_array_equal(replay["ep_length"][:300, 0], 150)  # two whole episodes
    stage = {"steps": 360, "start_above_grasp": 1.0, "lift_min_m": 0.07, "episode_steps": 20}
    resumed = train(_config(tmp_path, **{**overrides, **stage}))  # a curriculum stage
    assert resumed["resumed_at"] == 320 and resumed["steps"] == 360
    stages = json.loads((tmp_path / "run" / "config.json").read_text())["stages"]
    assert [s["steps"] for s in stages] == [320, 360]
    assert [s["config"]["start_above_grasp"] for s in stages] == [0.0, 1.0]
    episodes = read_monitor(tmp_path / "run")
    assert episodes["l"].tolist() == [150, 150, 20, 20]
    assert episodes["start"][:2].tolist() == ["env", "env"]
    assert set(episodes["start"][2:]) <= {"above_grasp", "env"}  # "env" where refused
    plot_curves([str(tmp_path / "run")], tmp_path / "curves.png", window=2)
    assert (tmp_path / "curves.png").stat().st_size > 1000
    from stable_baselines3.common.buffers import DictReplayBuffer

    policy = load_policy(tmp_path / "run")
    model = SAC.load(tmp_path / "run" / "policy.zip", custom_objects={  # HER's needs an env
        "replay_buffer_class": DictReplayBuffer, "replay_buffer_kwargs": {}})
    rng = np.random.default_rng(0)
    observations = {k: np.stack([space.sample() for _ in range(4)])
                    for k, space in goal_spaces()[0].spaces.items()}
    actions = policy.predict(observations, deterministic=True)[0]
    np.testing.assert_allclose(actions, model.predict(observations, deterministic=True)[0],
                               atol=1e-6)
    observations["achieved_goal"] = rng.normal(size=(4, 3)).astype(np.float32)
    np.testing.assert_array_equal(policy.predict(observations, deterministic=True)[0], actions)
    from agents.evaluate import Agent, run_episodes

    agent = Agent(str(tmp_path / "run"))
    assert agent.env_ids() == ("OVE6D/ClutterPick-v0",)
    result = run_episodes(agent, "OVE6D/ClutterPick-v0", "gt", episodes=1, objects_max=3,
                          progress=False)
    assert len(result["per_episode"]) == 1 and result["success_rate"] in (0.0, 1.0)


def test_her_needs_the_pick_env_and_sac():
    with pytest.raises(ValueError, match="her needs"):
        TrainConfig(her=True)
    with pytest.raises(ValueError, match="her needs"):
        TrainConfig(her=True, env="pick", algo="ppo")
    with pytest.raises(ValueError, match="lift_min_m"):
        TrainConfig(env="pick", lift_min_m=0.5)
    with pytest.raises(ValueError, match="episode_steps"):
        TrainConfig(env="pick", episode_steps=0)

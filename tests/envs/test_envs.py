import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import envs  # noqa: F401  (registers the ids)
from envs.scene import SceneConfig

SMALL = {"pool_per_family": 1,
         "scene_config": SceneConfig(objects_min=2, objects_max=3, settle_max_steps=400)}
IDS = ("OVE6D/ClutterPick-v0", "OVE6D/ClutterGrasp-v0")


@pytest.fixture(scope="module", params=IDS)
def env(request):
    env = gym.make(request.param, **SMALL)
    yield env
    env.close()


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_gymnasium_and_sb3_checkers_pass(env):
    gym_check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env.unwrapped, warn=False)


def test_registered_with_time_limits():
    assert gym.spec("OVE6D/ClutterPick-v0").max_episode_steps == 150
    assert gym.spec("OVE6D/ClutterGrasp-v0").max_episode_steps == 1


def test_same_seed_same_episode_other_seed_other_scene(env):
    obs_a, info_a = env.reset(seed=11)
    action = env.action_space.sample()
    step_a = env.step(action)
    obs_b, info_b = env.reset(seed=11)
    step_b = env.step(action)
    for key in obs_a:
        np.testing.assert_array_equal(obs_a[key], obs_b[key])
        np.testing.assert_array_equal(step_a[0][key], step_b[0][key])
    np.testing.assert_array_equal(info_a["t_obj2table_m"], info_b["t_obj2table_m"])
    np.testing.assert_array_equal(step_a[4]["t_obj2table_m"], step_b[4]["t_obj2table_m"])
    _, info_c = env.reset(seed=12)
    assert info_c["object_names"] != info_a["object_names"] or not np.allclose(
        info_c["t_obj2table_m"], info_a["t_obj2table_m"])


def test_info_carries_ground_truth_and_success(env):
    obs, info = env.reset(seed=3)
    n = len(info["object_names"])
    assert info["R_obj2table"].shape == (n, 3, 3) and info["visible_fraction"].shape == (n,)
    assert info["visible_fraction"][info["target_index"]] >= 0.3
    np.testing.assert_allclose(obs["target_pose"][:3], info["t_obj2table_m"][info["target_index"]],
                               atol=1e-6)
    assert info["is_success"] is False and set(info["reward_parts"]) == {"reach", "grasp", "lift",
                                                                         "success"}


def test_invalid_actions_raise(env):
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(7))
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.full(env.action_space.shape, np.nan))


def test_a_diverging_simulation_is_flagged_restored_and_truncated(env):
    env.reset(seed=5)
    scene = env.unwrapped.scene
    before = scene.data.qpos.copy()
    dof = scene._qvel[scene.active[0]]
    scene.data.qvel[dof : dof + 3] = [0.0, 0.0, 1e9]  # an object shot out of the workspace
    obs, reward, terminated, truncated, info = env.step(np.zeros(env.action_space.shape))
    assert truncated and info["diverged"] and info["divergence"]
    assert reward == 0.0
    assert all(np.isfinite(v).all() for v in obs.values())
    np.testing.assert_array_equal(scene.data.qpos, before)  # the state before the step


def test_image_observations_show_the_target():
    env = gym.make("OVE6D/ClutterGrasp-v0", image_observations=True, render_mode="rgb_array",
                   **SMALL)
    obs, _ = env.reset(seed=2)
    assert env.observation_space.contains(obs)
    assert obs["depth"].shape == (240, 320) and (obs["depth"] > 0).mean() > 0.5
    assert (obs["segmentation"] == obs["target_label"][0]).sum() > 50
    assert env.render().shape == (240, 320, 3)
    env.close()


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="reward_type"):
        gym.make("OVE6D/ClutterGrasp-v0", reward_type="shaped", **SMALL)
    with pytest.raises(ValueError, match="objects must be a split"):
        gym.make("OVE6D/ClutterGrasp-v0", objects="kitchen")

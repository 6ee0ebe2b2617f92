import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401  (registers the ids)
from envs.goal_wrapper import GOAL_TOLERANCE_M, LIFT_GOAL_M, GoalPickWrapper
from envs.scene import SceneConfig
from tests.envs.env_checks import check_without_warnings

CONFIG = SceneConfig(objects_min=2, objects_max=3)


@pytest.fixture(scope="module")
def env():
    env = GoalPickWrapper(gym.make("OVE6D/ClutterPick-v0", scene_config=CONFIG, pool_per_family=1))
    yield env
    env.close()


def test_goals_are_the_perceived_target_lifted_and_the_true_target(env):
    observation, info = env.reset(seed=0)
    base = env.unwrapped
    _, t = base.scene.object_poses()
    np.testing.assert_allclose(observation["achieved_goal"], t[base.target], atol=1e-6)
    # ground-truth poses here: the perceived position is the true one
    np.testing.assert_allclose(observation["desired_goal"],
                               t[base.target] + [0.0, 0.0, LIFT_GOAL_M], atol=1e-6)
    assert observation["observation"].shape == (20,) and observation["observation"][18] == 1.0
    assert not info["goal_reached"]
    assert info["goal_distance_m"] == pytest.approx(LIFT_GOAL_M, abs=1e-6)
    assert env.observation_space.contains(observation)


def test_reward_is_zero_within_the_tolerance_else_minus_one_and_batches(env):
    desired = np.zeros((3, 3))
    achieved = np.array([[0.0, 0.0, 0.9 * GOAL_TOLERANCE_M], [0.0, 1.1 * GOAL_TOLERANCE_M, 0.0],
                         [0.0, 0.0, 0.0]])
    np.testing.assert_array_equal(env.compute_reward(achieved, desired, [{}] * 3), [0, -1, 0])
    env.reset(seed=1)
    _, reward, _, _, info = env.step(np.zeros(5, dtype=np.float32))
    assert reward == -1.0 and not info["goal_reached"]


def test_passes_gymnasiums_and_sb3s_env_checkers_without_warnings(env):
    check_without_warnings(env)  # SB3's checks the GoalEnv API (compute_reward) too


def test_only_the_pick_env_is_accepted():
    grasp = gym.make("OVE6D/ClutterGrasp-v0", scene_config=CONFIG, pool_per_family=1)
    with pytest.raises(TypeError, match="ClutterPick-v0"):
        GoalPickWrapper(grasp)
    grasp.close()

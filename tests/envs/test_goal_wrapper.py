import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401  (registers the ids)
from envs.goal_wrapper import GOAL_TOLERANCE_M, LIFT_GOAL_M, GoalPickConfig, GoalPickWrapper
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
    vector = observation["observation"]
    assert vector.shape == (26,) and vector[18] == 1.0
    np.testing.assert_allclose(vector[20:23], t[base.target] - vector[:3], atol=1e-6)
    np.testing.assert_allclose(vector[23:26], [0.0, 0.0, LIFT_GOAL_M], atol=1e-6)
    assert not info["goal_reached"] and info["start"] == "env"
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


@pytest.fixture(scope="module")
def curriculum_env():
    config = GoalPickConfig(start_above_grasp=1.0, lift_min_m=0.07)
    env = GoalPickWrapper(gym.make("OVE6D/ClutterPick-v0", scene_config=CONFIG,
                                   pool_per_family=1), config)
    yield env
    env.close()


def test_curriculum_starts_over_the_perceived_grasp_and_draws_the_lift(curriculum_env):
    env, config = curriculum_env, curriculum_env.config
    for seed in range(3):
        observation, info = env.reset(seed=seed)
        base = env.unwrapped
        assert info["start"] == "above_grasp"
        (x, y, z), yaw = env.perceived_grasp()
        wrist, wrist_yaw = base.gripper.wrist_pose()
        np.testing.assert_allclose(observation["observation"][:3], wrist, atol=1e-6)
        assert np.abs(wrist[:2] - [x, y]).max() <= config.start_offset_m + 1e-6
        low, high = config.start_clearance_m
        assert z + low - 1e-3 <= wrist[2] <= z + high + 1e-3  # the wrist rests where placed
        assert abs(np.angle(np.exp(1j * (wrist_yaw - yaw)))) <= config.start_yaw_noise_rad + 1e-3
        _, t = base.scene.object_poses()
        np.testing.assert_allclose([x, y], t[base.target][:2], atol=0.05)  # GT poses here
        lift = observation["desired_goal"][2] - t[base.target][2]
        assert config.lift_min_m - 1e-6 <= lift <= LIFT_GOAL_M + 1e-6
        assert env.observation_space.contains(observation)


def test_curriculum_draws_repeat_under_a_seed(curriculum_env):
    first, _ = curriculum_env.reset(seed=5)
    again, _ = curriculum_env.reset(seed=5)
    for key in first:
        np.testing.assert_array_equal(first[key], again[key])


def test_a_start_inside_the_pile_is_refused_and_leaves_the_gripper(curriculum_env):
    curriculum_env.reset(seed=0)
    base = curriculum_env.unwrapped
    before = base.gripper.wrist_pose()[0]
    _, t = base.scene.object_poses()
    assert not base.place_wrist(t[base.target] + [0.0, 0.0, 0.05], 0.0)  # pads in the target
    np.testing.assert_allclose(base.gripper.wrist_pose()[0], before, atol=1e-9)
    with pytest.raises(ValueError, match="finite"):
        base.place_wrist(np.array([0.0, np.nan, 0.3]), 0.0)


def test_grasped_starts_hold_the_target_so_lifting_reaches_the_goal():
    config = GoalPickConfig(start_grasped=1.0)
    env = GoalPickWrapper(gym.make("OVE6D/ClutterPick-v0", scene_config=CONFIG,
                                   pool_per_family=1), config)
    starts, reached = [], 0
    for seed in range(6):
        observation, info = env.reset(seed=seed)
        starts.append(info["start"])
        if info["start"] != "grasped":
            continue
        assert observation["observation"][6:8].tolist() == [1.0, 1.0]  # both pads on it
        for _ in range(10):  # fingers shut, straight up: 10 x 2 cm
            _, reward, _, _, info = env.step(np.array([0, 0, 1, 0, 1], dtype=np.float32))
        reached += info["goal_reached"] and reward == 0.0
    env.close()
    assert starts.count("grasped") >= 5 and reached == starts.count("grasped")


@pytest.mark.parametrize("bad", [{"start_above_grasp": 1.5}, {"lift_min_m": -0.01},
                                 {"start_grasped": 0.6, "start_above_grasp": 0.6},
                                 {"start_yaw_noise_rad": -0.1},
                                 {"lift_min_m": LIFT_GOAL_M + 0.01},
                                 {"start_clearance_m": (0.1, 0.05)}, {"start_offset_m": -1.0}])
def test_bad_curricula_raise(bad):
    with pytest.raises(ValueError, match=next(iter(bad)) if len(bad) == 1 else "<= 1"):
        GoalPickConfig(**bad)


def test_config_must_be_a_goal_pick_config(env):
    with pytest.raises(TypeError, match="GoalPickConfig"):
        GoalPickWrapper(env.env, {"start_above_target": 1.0})


class _NoPoseAtReset(gym.Wrapper):
    """Perception that fails at reset and succeeds afterwards (the true pose): what the
    pose-estimation wrapper reports when its first estimate is refused."""

    def reset(self, **kwargs):
        observation, info = self.env.reset(**kwargs)
        pose = np.zeros(7, dtype=np.float32)
        pose[3] = 1.0
        return {**observation, "target_pose": pose, "pose_valid": np.zeros(1, np.float32)}, info

    def step(self, action):
        observation, *rest = self.env.step(action)
        return {**observation, "pose_valid": np.ones(1, np.float32)}, *rest


def test_a_goal_unseen_at_reset_is_placed_at_the_first_valid_pose():
    env = GoalPickWrapper(_NoPoseAtReset(gym.make("OVE6D/ClutterPick-v0", scene_config=CONFIG,
                                                  pool_per_family=1)))
    observation, _ = env.reset(seed=0)
    np.testing.assert_allclose(observation["desired_goal"], [0.0, 0.0, LIFT_GOAL_M])
    assert observation["observation"][18] == 0.0
    np.testing.assert_array_equal(observation["observation"][20:26], 0.0)
    observation, *_ = env.step(np.zeros(5, dtype=np.float32))
    base = env.unwrapped
    _, t = base.scene.object_poses()
    np.testing.assert_allclose(observation["desired_goal"],
                               t[base.target] + [0.0, 0.0, LIFT_GOAL_M], atol=1e-3)
    assert observation["observation"][18] == 1.0
    env.close()


def test_the_goal_id_makes_the_same_episodes_as_the_wrapper_by_hand(env):
    made = gym.make("OVE6D/ClutterPickGoal-v0", scene_config=CONFIG, pool_per_family=1)
    try:
        assert made.spec.max_episode_steps == 150
        by_id, _ = made.reset(seed=3)
        by_hand, _ = env.reset(seed=3)
        for key in ("observation", "achieved_goal", "desired_goal"):
            np.testing.assert_array_equal(by_id[key], by_hand[key])
        achieved, desired = np.zeros((2, 3)), np.array([[0.0, 0.0, 0.01], [0.0, 0.0, 1.0]])
        np.testing.assert_array_equal(  # what HER calls, through gym.make's wrappers
            made.get_wrapper_attr("compute_reward")(achieved, desired, [{}] * 2), [0, -1])
    finally:
        made.close()


def test_sb3_her_trains_on_the_goal_id_as_made():
    from stable_baselines3 import SAC, HerReplayBuffer

    made = gym.make("OVE6D/ClutterPickGoal-v0", scene_config=CONFIG, pool_per_family=1,
                    max_episode_steps=20)
    model = SAC("MultiInputPolicy", made, replay_buffer_class=HerReplayBuffer, learning_starts=40,
                batch_size=16, buffer_size=200, seed=0,
                replay_buffer_kwargs={"n_sampled_goal": 2, "goal_selection_strategy": "future"})
    model.learn(60)
    assert model.num_timesteps == 60 and model.replay_buffer.size() == 60
    made.close()


def test_the_goal_id_refuses_a_reward_type_and_a_foreign_perception():
    with pytest.raises(ValueError, match="reward_type"):
        gym.make("OVE6D/ClutterPickGoal-v0", reward_type="dense")
    with pytest.raises(TypeError, match="PoseEstimationConfig"):
        gym.make("OVE6D/ClutterPickGoal-v0", perception={"masks": "gt"})

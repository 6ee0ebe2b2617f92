import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401  (registers the ids)
from agents.common import make_env
from agents.grasp_frame import OBS_SIZE, OFFSET_M, YAW_OFFSET_RAD, GraspFrameWrapper
from envs.scene import SceneConfig
from envs.wrappers import PoseEstimationConfig, PoseEstimationWrapper
from ove6d.estimator import EstimatorConfig
from ove6d.objects.library import make_object, split_keys


@pytest.fixture(scope="module")
def env():
    env = GraspFrameWrapper(make_env("OVE6D/ClutterGrasp-v0", "gt", objects_max=3))
    yield env
    env.close()


def test_observation_is_the_planned_grasp_and_zero_action_executes_it(env):
    observation, info = env.reset(seed=4)
    assert observation.shape == (OBS_SIZE,) and env.observation_space.contains(observation)
    g = info["base_grasp"]
    assert observation[0] == 1.0
    np.testing.assert_allclose(observation[1:4], g.position_m, atol=1e-6)
    position, yaw = env.grasp(np.zeros(4))
    np.testing.assert_allclose(position, g.position_m)
    assert yaw == pytest.approx(g.yaw_rad)


def test_actions_shift_across_along_and_turn_within_bounds(env):
    env.reset(seed=4)
    g = env.base_grasp
    across = np.array([-np.sin(g.yaw_rad), np.cos(g.yaw_rad)])  # the fingers' closing axis
    position, yaw = env.grasp(np.array([1.0, 0.0, 0.0, -1.0]))
    np.testing.assert_allclose(position[:2] - g.position_m[:2], OFFSET_M * across, atol=1e-9)
    assert yaw == pytest.approx(g.yaw_rad - YAW_OFFSET_RAD)
    clipped, _ = env.grasp(np.array([5.0, 0.0, 0.0, 0.0]))
    np.testing.assert_allclose(clipped, position)
    with pytest.raises(ValueError, match="4 finite"):
        env.grasp(np.array([np.nan, 0, 0, 0]))


def test_scripted_grasp_succeeds_through_the_frame(env):
    wins = 0
    for seed in range(3):
        env.reset(seed=seed)
        wins += env.step(np.zeros(4, np.float32))[4]["is_success"]
    assert wins >= 2


def test_invalid_pose_falls_back_to_the_observed_target_points(tmp_path):
    objects = [make_object(f, s) for f, s in split_keys("test", 1)[:3]]
    base = gym.make("OVE6D/ClutterGrasp-v0", objects=objects,
                    scene_config=SceneConfig(objects_min=2, objects_max=3, settle_max_steps=600))
    env = GraspFrameWrapper(PoseEstimationWrapper(base, PoseEstimationConfig(
        views=200, db_dir=str(tmp_path), estimator=EstimatorConfig(min_mask_pixels=10**7))))
    observation, info = env.reset(seed=0)
    assert observation[0] == 0.0 and not info["pose_estimate"]["valid"]
    k = info["target_index"]
    centre = info["t_obj2table_m"][k][:2]
    assert np.linalg.norm(info["base_grasp"].position_m[:2] - centre) < 0.05
    env.close()


def test_needs_the_grasp_env_behind_a_pose_wrapper():
    with pytest.raises(TypeError, match="PoseEstimationWrapper"):
        GraspFrameWrapper(gym.make("OVE6D/ClutterGrasp-v0", pool_per_family=1))
    with pytest.raises(TypeError, match="ClutterGrasp"):
        GraspFrameWrapper(make_env("OVE6D/ClutterPick-v0", "gt"))


def test_the_frame_wrapper_continues_after_pickle_and_deepcopy():
    from envs.wrappers import PoseEstimationConfig, PoseEstimationWrapper
    from tests.envs.test_pickle import SMALL, check_copies_continue

    truth = PoseEstimationConfig(pose_source="ground_truth")
    env = GraspFrameWrapper(PoseEstimationWrapper(gym.make("OVE6D/ClutterGrasp-v0", **SMALL),
                                                  truth))
    check_copies_continue(env, seed=6, before=0, after=1)

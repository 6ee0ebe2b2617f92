import gymnasium as gym
import numpy as np

import envs  # noqa: F401
from agents.scripted import ScriptedGraspPolicy, ScriptedPickPolicy, ground_truth_obstacles
from envs.scene import SceneConfig

SMALL = {"pool_per_family": 1,
         "scene_config": SceneConfig(objects_min=3, objects_max=4, settle_max_steps=600)}


def _successes(env_id, policy, seeds):
    env = gym.make(env_id, **SMALL)
    wins = 0
    for seed in seeds:
        observation, info = env.reset(seed=seed)
        policy.reset(env.unwrapped.target_object.mesh, ground_truth_obstacles(env, info))
        done = False
        while not done:
            observation, _, terminated, truncated, info = env.step(policy(observation))
            done = terminated or truncated
        wins += info["is_success"]
    env.close()
    return wins


def test_scripted_grasp_primitive_picks_with_ground_truth_poses():
    assert _successes("OVE6D/ClutterGrasp-v0", ScriptedGraspPolicy(), range(5)) >= 4


def test_scripted_per_step_pick_lifts_the_target():
    assert _successes("OVE6D/ClutterPick-v0", ScriptedPickPolicy(), range(2)) == 2


def test_obstacles_behind_the_wrapper_are_seen_points_and_known_surfaces_not_the_target():
    from agents.scripted import episode_inputs
    from envs.wrappers import PoseEstimationConfig, PoseEstimationWrapper

    env = PoseEstimationWrapper(gym.make("OVE6D/ClutterGrasp-v0", **SMALL),
                                PoseEstimationConfig(pose_source="ground_truth"))
    _, info = env.reset(seed=2)
    mesh, obstacles = episode_inputs(env, info)
    k = info["target_index"]
    assert mesh is env.unwrapped.target_object.mesh
    others = [i for i in range(len(info["object_names"])) if i != k]
    for i in others:  # every other object is represented near its true position
        distance = np.linalg.norm(obstacles - info["t_obj2table_m"][i], axis=1).min()
        assert distance < 0.1
    # no obstacle point inside the target's own footprint core
    centre = info["t_obj2table_m"][k]
    inner = np.linalg.norm(obstacles[:, :2] - centre[:2], axis=1) < 0.005
    assert not (inner & (obstacles[:, 2] > 0.01)).any()
    env.close()

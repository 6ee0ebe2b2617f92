import gymnasium as gym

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

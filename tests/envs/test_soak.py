"""Seeded, bounded soak: 200 short episodes of random actions across both environments."""

import gymnasium as gym
import numpy as np

import envs  # noqa: F401
from envs.scene import SceneConfig

SMALL = {"pool_per_family": 1,
         "scene_config": SceneConfig(objects_min=2, objects_max=4, settle_max_steps=300)}


def _soak(env_id, episodes, steps):
    env = gym.make(env_id, max_episode_steps=steps, **SMALL)
    env.action_space.seed(0)
    flagged = 0
    for episode in range(episodes):
        obs, info = env.reset(seed=1000 + episode)
        done = False
        while not done:
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            assert all(np.isfinite(v).all() for v in obs.values()), (env_id, episode)
            assert np.isfinite(reward)
            if info["diverged"]:
                flagged += 1
                assert truncated
            else:  # nothing unflagged: the state the episode goes on from is sound
                assert env.unwrapped.scene.diverged() is None, (env_id, episode)
            done = terminated or truncated
    env.close()
    return flagged


def test_random_actions_never_crash_and_every_divergence_is_flagged():
    flagged = _soak("OVE6D/ClutterPick-v0", episodes=150, steps=4)
    flagged += _soak("OVE6D/ClutterGrasp-v0", episodes=50, steps=1)
    assert flagged < 20  # divergence is the exception, not the rule

"""What the env tests share: Gymnasium's and SB3's checkers with no warning allowed."""

import gc
import warnings

import gymnasium as gym
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

WRAPPER_NOTICE = "is different from the unwrapped version"
"""Gymnasium's check_env says this of every wrapped env (gym.make wraps); nothing else may warn."""


def check_without_warnings(env: gym.Env) -> None:
    """Gymnasium's and SB3's checkers (render check included); any warning but the wrapper
    notice fails. ResourceWarnings are left out: they come from other tests' objects that the
    garbage collector happens to finalise meanwhile, not from the env."""
    gc.collect()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(env)
        sb3_check_env(env)
    assert [str(w.message) for w in caught if WRAPPER_NOTICE not in str(w.message)
            and not issubclass(w.category, ResourceWarning)] == []

"""What the env tests share: Gymnasium's and SB3's checkers with no warning allowed."""

import gc
import warnings

import gymnasium as gym
from gymnasium.utils.env_checker import check_env as gym_check_env
from gymnasium.utils.passive_env_checker import env_render_passive_checker
from stable_baselines3.common.env_checker import check_env as sb3_check_env

WRAPPER_NOTICE = "is different from the unwrapped version"
"""Gymnasium's check_env says this of every wrapped env (gym.make wraps); nothing else may warn."""


def check_without_warnings(env: gym.Env) -> None:
    """Gymnasium's and SB3's checkers (render check included); any warning but the wrapper
    notice fails. ResourceWarnings are left out: they come from other tests' objects that the
    garbage collector happens to finalise meanwhile, not from the env.

    Gymnasium's render check makes the env in every declared mode; ``human`` needs a window
    system that these tests do not have (``tests/envs/test_human_view.py`` checks it on Xvfb),
    so the check runs here for the other modes, as Gymnasium runs it."""
    gc.collect()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gym_check_env(env, skip_render_check=True)
        _check_render_modes(env)
        sb3_check_env(env)
    assert [str(w.message) for w in caught if WRAPPER_NOTICE not in str(w.message)
            and not issubclass(w.category, ResourceWarning)] == []


def _check_render_modes(env: gym.Env) -> None:
    """Gymnasium's render check (``check_env``'s own steps) for every declared mode but
    ``human``."""
    if env.render_mode is not None:
        env_render_passive_checker(env)
    if env.spec is None:
        return
    for mode in env.metadata["render_modes"]:
        if mode != "human":
            made = env.spec.make(render_mode=mode)
            made.reset()
            env_render_passive_checker(made)
            made.close()

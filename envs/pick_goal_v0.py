"""``OVE6D/ClutterPickGoal-v0``: ``OVE6D/ClutterPick-v0`` in Gymnasium-Robotics' goal form, by id.

``gym.make("OVE6D/ClutterPickGoal-v0")`` gives the pick env behind
:class:`~envs.goal_wrapper.GoalPickWrapper` (observation ``observation`` / ``achieved_goal`` /
``desired_goal``, ``compute_reward`` batched, sparse reward 0 / -1), optionally with the
pose-estimation wrapper between them (``perception=PoseEstimationConfig(...)``), so
``target_pose`` and the goal are *perceived*. SB3's ``HerReplayBuffer`` takes the made env as
it is (it reaches ``compute_reward`` through the wrappers ``gym.make`` adds). The time limit
is the pick env's 150 steps (``max_episode_steps`` overrides it).
"""

from __future__ import annotations

from typing import Any

from envs.goal_wrapper import GoalPickConfig, GoalPickWrapper
from envs.pick_v0 import ClutterPickEnv
from envs.wrappers import PoseEstimationConfig, PoseEstimationWrapper


def make_pick_goal_env(perception: PoseEstimationConfig | None = None,
                       goal: GoalPickConfig | None = None, **env_kwargs: Any
                       ) -> GoalPickWrapper:
    """The goal-form pick env (the entry point of ``OVE6D/ClutterPickGoal-v0``).

    Args:
        perception: what the pose-estimation wrapper perceives (None: true poses, no wrapper).
        goal: the episodes' starts and goals (default :class:`GoalPickConfig`: the task as
            evaluated).
        env_kwargs: :class:`~envs.pick_v0.ClutterPickEnv`'s arguments (``clutter``,
            ``render_mode``, ``reward_type`` is the goal's and is refused, ...).

    Raises:
        TypeError: ``perception`` not a :class:`PoseEstimationConfig` (or ``goal`` not a
            :class:`GoalPickConfig`). ValueError: ``reward_type`` given (the goal form's
            reward is its own).
    """
    if perception is not None and not isinstance(perception, PoseEstimationConfig):
        raise TypeError(f"perception must be a PoseEstimationConfig or None, got "
                        f"{type(perception).__name__}")
    if "reward_type" in env_kwargs:
        raise ValueError("reward_type: the goal form's reward is compute_reward's (0 within "
                         "the goal tolerance, else -1); leave it out")
    env = ClutterPickEnv(**env_kwargs)
    if perception is not None:
        env = PoseEstimationWrapper(env, perception)
    return GoalPickWrapper(env, goal)

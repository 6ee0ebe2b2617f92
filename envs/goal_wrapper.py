"""``OVE6D/ClutterPick-v0`` as a goal-conditioned env (Gymnasium-Robotics' ``GoalEnv`` API), so
that hindsight experience replay (SB3's ``HerReplayBuffer``) can relabel its episodes.

Convention: table frame, metres. The goal is a position of the target's object frame origin
(its bounding-box centre, :mod:`ove6d.objects`): ``desired_goal`` is where the target was
*perceived* at reset (the ``target_pose`` the inner env reports: an estimate behind
:class:`~envs.wrappers.PoseEstimationWrapper`, ground truth without it) raised by
:data:`LIFT_GOAL_M`; ``achieved_goal`` is where the target truly is (the simulator's pose).
``achieved_goal`` is privileged — HER needs it to recompute rewards — so a policy must not read
it: :data:`POLICY_KEYS` are the keys a policy may see (``agents.train`` builds its features from
them only). Reward (sparse, Fetch-style): 0 when the target is within
:data:`GOAL_TOLERANCE_M` of the goal, else -1. ``info["is_success"]`` stays the inner env's (the
target held by both pads 10 cm above the table); ``info["goal_reached"]`` is the goal test.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from envs.clutter_env import ClutterEnv
from envs.wrappers import MAX_POSE_AGE_STEPS

LIFT_GOAL_M = 0.15
"""The goal lies this far above the perceived target (its lowest point then clears the 10 cm
of ``is_success``)."""
GOAL_TOLERANCE_M = 0.05
POLICY_KEYS = ("observation", "desired_goal")
OBSERVATION_PARTS = ("gripper", "target_pose", "target_size", "pose_valid", "pose_age")
OBSERVATION_SIZE = 8 + 7 + 3 + 1 + 1
POSE_AGE_SCALE_STEPS = 150.0  # pose_age = steps since the estimate / this (an episode's length)
GOAL_BOUND_M = 2.0
"""Bound of positions in the observation (the workspace is ±1.5 m, 2 m high)."""


def goal_spaces() -> tuple[spaces.Dict, spaces.Box]:
    """The wrapper's observation and action spaces, without building an env (loading policies)."""
    low = np.full(OBSERVATION_SIZE, -GOAL_BOUND_M, dtype=np.float32)  # positions, unit vectors
    high = np.full(OBSERVATION_SIZE, GOAL_BOUND_M, dtype=np.float32)
    low[-1], high[-1] = 0.0, MAX_POSE_AGE_STEPS / POSE_AGE_SCALE_STEPS
    vector = spaces.Box(low, high, dtype=np.float32)
    goal = spaces.Box(-GOAL_BOUND_M, GOAL_BOUND_M, shape=(3,), dtype=np.float32)
    observation = spaces.Dict({"observation": vector, "achieved_goal": goal,
                               "desired_goal": goal})
    return observation, spaces.Box(-1.0, 1.0, shape=(5,), dtype=np.float32)


class GoalPickWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Goal-conditioned ``ClutterPick-v0`` (see the module docstring).

    ``observation`` (20,) float32 is the inner observation flattened: ``gripper`` (8),
    ``target_pose`` (7), ``target_size`` (3), ``pose_valid`` (1; 1 without a pose-estimation
    wrapper) and ``pose_age`` (1: steps since the pose was estimated / 150; 0 without one).

    Raises:
        TypeError: the innermost env is not ``OVE6D/ClutterPick-v0``'s.
    """

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)
        base = env.unwrapped
        if not isinstance(base, ClutterEnv) or base.action_space.shape != (5,):
            raise TypeError(f"GoalPickWrapper needs OVE6D/ClutterPick-v0 (possibly behind the "
                            f"pose-estimation wrapper), got {base!r}")
        self.observation_space, _ = goal_spaces()
        self._desired = np.zeros(3, dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        observation, info = self.env.reset(seed=seed, options=options)
        self._desired = (np.asarray(observation["target_pose"][:3], dtype=np.float32)
                         + np.float32([0.0, 0.0, LIFT_GOAL_M]))
        achieved = self._achieved()
        return self._goal_observation(observation, achieved), self._goal_info(info, achieved)

    def step(self, action):
        observation, _, terminated, truncated, info = self.env.step(action)
        achieved = self._achieved()
        info = self._goal_info(info, achieved)
        reward = 0.0 if info["goal_reached"] else -1.0
        return self._goal_observation(observation, achieved), reward, terminated, truncated, info

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray,
                       info) -> np.ndarray:
        """0 within :data:`GOAL_TOLERANCE_M`, else -1; goals (..., 3), batched (HER)."""
        distance = np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal), axis=-1)
        return -(distance > GOAL_TOLERANCE_M).astype(np.float32)

    # ------------------------------------------------------------------ internals
    def _achieved(self) -> np.ndarray:
        base = self.env.unwrapped
        _, t = base.scene.object_poses()
        return t[base.target].astype(np.float32)

    def _goal_observation(self, observation: dict, achieved: np.ndarray) -> dict:
        valid = observation.get("pose_valid", np.ones(1, dtype=np.float32))
        age = observation.get("pose_age_steps", np.zeros(1, dtype=np.float32))
        vector = np.concatenate([observation["gripper"], observation["target_pose"],
                                 observation["target_size"], valid,
                                 np.asarray(age, dtype=np.float32) / POSE_AGE_SCALE_STEPS])
        return {"observation": vector.astype(np.float32),
                "achieved_goal": np.clip(achieved, -GOAL_BOUND_M, GOAL_BOUND_M),
                "desired_goal": np.clip(self._desired, -GOAL_BOUND_M, GOAL_BOUND_M)}

    def _goal_info(self, info: dict, achieved: np.ndarray) -> dict:
        reached = bool(self.compute_reward(achieved, self._desired, info) == 0.0)
        return {**info, "goal_reached": reached,
                "goal_distance_m": float(np.linalg.norm(achieved - self._desired))}

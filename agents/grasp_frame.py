"""Observation and action spaces for learned policies in ``OVE6D/ClutterGrasp-v0``: a
residual around the scripted planner's grasp.

The planner (:func:`agents.scripted.grasp_from_observation`) turns the observed pose, the
target's mesh and the observed obstacles into a top-down grasp; the policy sees a compact
description of it and outputs a bounded correction. A zero action is the planner's grasp, so
learning starts from a sensible prior and spends its few thousand episodes on what the
planner gets wrong under pose errors (how deep, how far off-centre, how turned).

Observation (``OBS_SIZE``,) float32: pose valid flag, planned pad-centre position (3), cos 2ψ
and sin 2ψ of its yaw ψ (the gripper is half-turn symmetric), object width across the fingers
over the maximum opening, log(1 + obstacle points the fingers sweep), the target's extents
(3) and the table's up axis in the object frame (3, from the observed pose).

Action (4,) in [-1, 1]: the correction — shifts across and along the fingers and in height,
each up to ``OFFSET_M``, and a yaw change up to ``YAW_OFFSET_RAD``.

Convention: table frame (metres, z up); yaw as :mod:`envs.gripper`. When the pose is invalid
or no grasp fits, the base grasp is the centre of the target's observed points (depth inside
its mask), ``FALLBACK_DEPTH_M`` below their top, yaw 0.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.env_util import is_wrapped

from agents.grasping import TopDownGrasp
from agents.scripted import episode_inputs, grasp_from_observation
from envs.grasp_v0 import ClutterGraspEnv, grasp_action
from envs.gripper import LOWEST_PAD_CENTRE_M, MAX_OPENING_M
from envs.wrappers import PoseEstimationWrapper, observed_points_table
from ove6d.transforms import matrix_from_quat_wxyz

OBS_SIZE = 14
OFFSET_M = 0.03
YAW_OFFSET_RAD = np.pi / 4
FALLBACK_DEPTH_M = 0.03


def frame_spaces() -> tuple[spaces.Box, spaces.Box]:
    """The observation (``OBS_SIZE``,) and action (4,) spaces a learned policy works in."""
    return (spaces.Box(-np.inf, np.inf, shape=(OBS_SIZE,), dtype=np.float32),
            spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32))


class GraspFrameWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Flat residual observation/action spaces (module docstring) over a
    :class:`PoseEstimationWrapper` around ``OVE6D/ClutterGrasp-v0``."""

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)
        if not isinstance(env.unwrapped, ClutterGraspEnv):
            raise TypeError(f"GraspFrameWrapper needs OVE6D/ClutterGrasp-v0, got {env.unwrapped!r}")
        if not is_wrapped(env, PoseEstimationWrapper):
            raise TypeError("GraspFrameWrapper needs a PoseEstimationWrapper inside it (use "
                            "agents.common.make_env)")
        self.observation_space, self.action_space = frame_spaces()
        self.base_grasp: TopDownGrasp | None = None
        self._features = np.zeros(OBS_SIZE, dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        observation, info = self.env.reset(seed=seed, options=options)
        self.base_grasp = self._plan(observation, info)
        self._features = self._describe(observation, self.base_grasp)
        return self._features.copy(), {**info, "base_grasp": self.base_grasp}

    def step(self, action: np.ndarray):
        position, yaw = self.grasp(action)
        _, reward, terminated, truncated, info = self.env.step(grasp_action(position, yaw))
        return self._features.copy(), reward, terminated, truncated, info

    def grasp(self, action: np.ndarray) -> tuple[np.ndarray, float]:
        """The grasp (pad-centre position (3,), yaw) an action asks for."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (4,) or not np.isfinite(a).all():
            raise ValueError(f"action must be 4 finite numbers, got {action!r}")
        a = np.clip(a, -1.0, 1.0)
        g = self.base_grasp
        across = np.array([-np.sin(g.yaw_rad), np.cos(g.yaw_rad)])  # the closing direction
        along = np.array([np.cos(g.yaw_rad), np.sin(g.yaw_rad)])
        xy = g.position_m[:2] + OFFSET_M * (a[0] * across + a[1] * along)
        z = max(g.position_m[2] + OFFSET_M * a[2], LOWEST_PAD_CENTRE_M)
        return np.array([*xy, z]), float(g.yaw_rad + YAW_OFFSET_RAD * a[3])

    def _plan(self, observation: dict, info: dict) -> TopDownGrasp:
        mesh, obstacles = episode_inputs(self.env, info)
        grasp = grasp_from_observation(observation, mesh, obstacles)
        if grasp is not None:
            return grasp
        frame, mask = self.env.get_wrapper_attr("frame"), self.env.get_wrapper_attr("target_mask")
        points = observed_points_table(frame, mask)
        if len(points) == 0:
            return TopDownGrasp(np.array([0.0, 0.0, 0.05]), 0.0, MAX_OPENING_M, 0)
        z = max(points[:, 2].max() - FALLBACK_DEPTH_M, LOWEST_PAD_CENTRE_M)
        return TopDownGrasp(np.array([*points[:, :2].mean(axis=0), z]), 0.0, MAX_OPENING_M, 0)

    @staticmethod
    def _describe(observation: dict, grasp: TopDownGrasp) -> np.ndarray:
        valid = float(np.asarray(observation["pose_valid"])[0])
        R = matrix_from_quat_wxyz(np.asarray(observation["target_pose"][3:], dtype=np.float64))
        features = [valid, *grasp.position_m, np.cos(2 * grasp.yaw_rad),
                    np.sin(2 * grasp.yaw_rad), grasp.width_m / MAX_OPENING_M,
                    np.log1p(grasp.collisions), *observation["target_size"],
                    *(R.T[:, 2] * valid)]
        return np.asarray(features, dtype=np.float32)


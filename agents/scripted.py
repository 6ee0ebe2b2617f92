"""Scripted top-down pick policies that act on the target pose in the observation (ground truth
in the plain environments, an estimate behind :class:`envs.wrappers.PoseEstimationWrapper`)
and the target's mesh, for both environment modes. ``python -m agents.evaluate`` scores them.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import trimesh

from agents.grasping import (
    TopDownGrasp,
    obstacle_points,
    plan_top_down_grasp,
    preshaped_opening,
)
from envs.grasp_v0 import grasp_action
from envs.gripper import FINGER_TRAVEL_M, MAX_OPENING_M, PAD_OFFSET_M
from envs.pick_v0 import MAX_STEP_M, MAX_YAW_STEP_RAD
from envs.wrappers import observed_points_table
from ove6d.transforms import matrix_from_quat_wxyz


def grasp_from_observation(observation: dict, mesh: trimesh.Trimesh,
                           obstacles: np.ndarray | None = None,
                           opening_m: float = MAX_OPENING_M,
                           preshape_margin_m: float | None = None,
                           slide_step_m: float = 0.0) -> TopDownGrasp | None:
    """Plan a top-down grasp for the target at the pose the observation reports; None when it
    fits no direction or the observation flags the pose invalid (``pose_valid`` 0)."""
    if float(np.asarray(observation.get("pose_valid", [1.0]))[0]) < 0.5:
        return None
    pose = np.asarray(observation["target_pose"], dtype=np.float64)
    return plan_top_down_grasp(mesh, matrix_from_quat_wxyz(pose[3:]), pose[:3], obstacles,
                               opening_m, preshape_margin_m=preshape_margin_m,
                               slide_step_m=slide_step_m)


def ground_truth_obstacles(env: gym.Env, info: dict) -> np.ndarray:
    """Surface points of every scene object but the target, at their true poses."""
    scene, k = env.unwrapped.scene, info["target_index"]
    others = [i for i in range(len(scene.objects)) if i != k]
    return obstacle_points([scene.objects[i].mesh for i in others], info["R_obj2table"][others],
                           info["t_obj2table_m"][others])


def episode_inputs(env: gym.Env, info: dict) -> tuple[trimesh.Trimesh, np.ndarray]:
    """What a planner gets at the start of an episode: the target's mesh and the obstacles.

    Behind a :class:`PoseEstimationWrapper`: the depth points outside the target's mask plus
    the surfaces of the other objects at the poses the wrapper knows (ground truth, or
    estimates with ``estimate_all``), which fill in the sides the camera does not see. In a
    plain env: the other objects' true surfaces."""
    mesh = env.unwrapped.target_object.mesh
    try:
        frame = env.get_wrapper_attr("frame")
    except AttributeError:
        return mesh, ground_truth_obstacles(env, info)
    scene, k = env.unwrapped.scene, info["target_index"]
    known = {i: pose for i, pose in env.get_wrapper_attr("scene_poses").items() if i != k}
    surfaces = obstacle_points([scene.objects[i].mesh for i in known],
                               np.array([R for R, _ in known.values()]).reshape(-1, 3, 3),
                               np.array([t for _, t in known.values()]).reshape(-1, 3))
    seen = observed_points_table(frame, ~env.get_wrapper_attr("target_mask"))
    return mesh, np.concatenate([seen, surfaces])


class ScriptedGraspPolicy:
    """For ``OVE6D/ClutterGrasp-v0``: one planned grasp (the table centre if none fits)."""

    SLIDE_STEP_M = 0.01

    def reset(self, mesh: trimesh.Trimesh, obstacles: np.ndarray | None = None) -> None:
        self.mesh, self.obstacles = mesh, obstacles

    def __call__(self, observation: dict) -> np.ndarray:
        grasp = grasp_from_observation(observation, self.mesh, self.obstacles,
                                       slide_step_m=self.SLIDE_STEP_M)
        if grasp is None:
            return grasp_action(np.array([0.0, 0.0, 0.05]), 0.0)
        return grasp_action(grasp.position_m, grasp.yaw_rad)


class ScriptedPickPolicy:
    """For ``OVE6D/ClutterPick-v0``: a waypoint follower — over the grasp at a safe height,
    above it, down, close, up.

    The grasp is planned once, at the first step of an episode, for fingers pre-opened to the
    object's width plus ``PRESHAPE_MARGIN_M`` in each closing direction (a narrower path
    through the clutter; the sweep of each direction checked at its own gap)."""

    APPROACH_M = 0.12
    SAFE_Z_M = 0.45
    LIFT_M = 0.25
    CLOSE_STEPS = 12
    PRESHAPE_MARGIN_M = 0.03
    SLIDE_STEP_M = 0.01
    MAX_DESCENT_STEPS = 30  # blocked on the way down (clutter): close where the fingers are

    def reset(self, mesh: trimesh.Trimesh, obstacles: np.ndarray | None = None) -> None:
        self.mesh, self.obstacles = mesh, obstacles
        self.grasp: TopDownGrasp | None = None
        self.phase, self.closing, self.open_command, self.descent = "over", 0, -1.0, 0

    def _plan(self, observation: dict) -> None:
        self.grasp = grasp_from_observation(observation, self.mesh, self.obstacles,
                                            preshape_margin_m=self.PRESHAPE_MARGIN_M,
                                            slide_step_m=self.SLIDE_STEP_M)
        if self.grasp is None:
            return
        opening = float(preshaped_opening(self.grasp.width_m, self.PRESHAPE_MARGIN_M))
        closing = (MAX_OPENING_M - opening) / 2 / FINGER_TRAVEL_M  # 0 open ... 1 closed
        self.open_command = 2.0 * closing - 1.0

    def __call__(self, observation: dict) -> np.ndarray:
        if self.grasp is None:
            self._plan(observation)
            if self.grasp is None:
                return np.zeros(5, dtype=np.float32)
        g = observation["gripper"]
        position, yaw = g[:3].astype(np.float64), float(np.arctan2(g[4], g[3]))
        wrist = self.grasp.position_m + np.array([0.0, 0.0, PAD_OFFSET_M])
        fingers = self.open_command
        if self.phase == "over":
            goal = np.array([wrist[0], wrist[1], max(self.SAFE_Z_M, wrist[2] + self.APPROACH_M)])
            if position[2] < goal[2] - 0.01:  # first straight up, then across
                goal = np.array([position[0], position[1], goal[2]])
            elif np.linalg.norm(goal - position) < 0.01:
                self.phase = "above"
        if self.phase == "above":
            goal = wrist + np.array([0.0, 0.0, self.APPROACH_M])
            if np.linalg.norm(goal - position) < 0.01:
                self.phase = "down"
        if self.phase == "down":
            goal = wrist
            self.descent += 1
            if np.linalg.norm(goal - position) < 0.006 or self.descent >= self.MAX_DESCENT_STEPS:
                self.phase = "close"
        if self.phase == "close":
            goal, fingers = wrist, 1.0
            self.closing += 1
            if self.closing >= self.CLOSE_STEPS:
                self.phase = "lift"
        if self.phase == "lift":
            goal, fingers = wrist + np.array([0.0, 0.0, self.LIFT_M]), 1.0
        turn = np.angle(np.exp(2j * (self.grasp.yaw_rad - yaw))) / 2  # half-turn symmetric
        action = np.concatenate([np.clip((goal - position) / MAX_STEP_M, -1, 1),
                                 [np.clip(turn / MAX_YAW_STEP_RAD, -1, 1), fingers]])
        return action.astype(np.float32)

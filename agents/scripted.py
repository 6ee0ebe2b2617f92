"""Scripted top-down pick policies that act on the target pose in the observation (ground truth
in the plain environments, an estimate behind the pose-estimation wrapper) and the target's
mesh, for both environment modes; and their success-rate evaluation.

``python -m agents.scripted --episodes 100`` scores both modes over seeded episodes.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import trimesh
from tqdm import tqdm

from agents.grasping import TopDownGrasp, obstacle_points, plan_top_down_grasp
from envs.grasp_v0 import grasp_action
from envs.gripper import FINGER_TRAVEL_M, MAX_OPENING_M, PAD_OFFSET_M
from envs.pick_v0 import MAX_STEP_M, MAX_YAW_STEP_RAD
from ove6d.transforms import matrix_from_quat_wxyz

ENV_IDS = ("OVE6D/ClutterGrasp-v0", "OVE6D/ClutterPick-v0")


def grasp_from_observation(observation: dict, mesh: trimesh.Trimesh,
                           obstacles: np.ndarray | None = None,
                           opening_m: float = MAX_OPENING_M) -> TopDownGrasp | None:
    """Plan a top-down grasp for the target at the pose the observation reports."""
    pose = np.asarray(observation["target_pose"], dtype=np.float64)
    return plan_top_down_grasp(mesh, matrix_from_quat_wxyz(pose[3:]), pose[:3], obstacles,
                               opening_m)


def ground_truth_obstacles(env: gym.Env, info: dict) -> np.ndarray:
    """Surface points of every scene object but the target, at their true poses."""
    scene, k = env.unwrapped.scene, info["target_index"]
    others = [i for i in range(len(scene.objects)) if i != k]
    return obstacle_points([scene.objects[i].mesh for i in others], info["R_obj2table"][others],
                           info["t_obj2table_m"][others])


class ScriptedGraspPolicy:
    """For ``OVE6D/ClutterGrasp-v0``: one planned grasp (the table centre if none fits)."""

    def reset(self, mesh: trimesh.Trimesh, obstacles: np.ndarray | None = None) -> None:
        self.mesh, self.obstacles = mesh, obstacles

    def __call__(self, observation: dict) -> np.ndarray:
        grasp = grasp_from_observation(observation, self.mesh, self.obstacles)
        if grasp is None:
            return grasp_action(np.array([0.0, 0.0, 0.05]), 0.0)
        return grasp_action(grasp.position_m, grasp.yaw_rad)


class ScriptedPickPolicy:
    """For ``OVE6D/ClutterPick-v0``: a waypoint follower — over the grasp at a safe height,
    above it, down, close, up.

    The grasp is planned once, at the first step of an episode, for fingers pre-opened to the
    object's width plus ``PRESHAPE_MARGIN_M`` (a narrower path through the clutter)."""

    APPROACH_M = 0.12
    SAFE_Z_M = 0.45
    LIFT_M = 0.25
    CLOSE_STEPS = 12
    PRESHAPE_MARGIN_M = 0.03
    MAX_DESCENT_STEPS = 30  # blocked on the way down (clutter): close where the fingers are

    def reset(self, mesh: trimesh.Trimesh, obstacles: np.ndarray | None = None) -> None:
        self.mesh, self.obstacles = mesh, obstacles
        self.grasp: TopDownGrasp | None = None
        self.phase, self.closing, self.open_command, self.descent = "over", 0, -1.0, 0

    def _plan(self, observation: dict) -> None:
        wide = grasp_from_observation(observation, self.mesh, self.obstacles)
        if wide is None:
            return
        opening = min(wide.width_m + self.PRESHAPE_MARGIN_M, MAX_OPENING_M)
        narrow = grasp_from_observation(observation, self.mesh, self.obstacles, opening)
        self.grasp = narrow if narrow is not None else wide
        if narrow is not None:  # finger command giving that gap (0 open ... 1 closed)
            closing = (MAX_OPENING_M - opening) / 2 / FINGER_TRAVEL_M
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


def evaluate(env_id: str, episodes: int, seed: int = 0, **env_kwargs) -> dict:
    """Success rate of the scripted policy for ``env_id`` over seeded episodes."""
    env = gym.make(env_id, **env_kwargs)
    policy = ScriptedGraspPolicy() if "Grasp" in env_id else ScriptedPickPolicy()
    episodes_log, start = [], time.perf_counter()
    for episode in tqdm(range(episodes), desc=env_id, unit="episode"):
        observation, info = env.reset(seed=seed + episode)
        policy.reset(env.unwrapped.target_object.mesh, ground_truth_obstacles(env, info))
        done = False
        while not done:
            observation, _, terminated, truncated, info = env.step(policy(observation))
            done = terminated or truncated
        episodes_log.append({"seed": seed + episode, "target": info["target_name"],
                             "success": bool(info["is_success"]),
                             "divergence": info["divergence"]})
    env.close()
    return {"env": env_id, "episodes": episodes,
            "success_rate": float(np.mean([e["success"] for e in episodes_log])),
            "diverged": sum(e["divergence"] is not None for e in episodes_log),
            "seconds": time.perf_counter() - start, "per_episode": episodes_log}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m agents.scripted",
                                     description="Success of the scripted top-down pick with "
                                     "ground-truth poses, in both environment modes.")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0, help="first episode seed")
    parser.add_argument("--env", choices=ENV_IDS, action="append", help="default: both")
    parser.add_argument("--out", default="outputs/scripted/results.json")
    args = parser.parse_args(argv)
    results = [evaluate(env_id, args.episodes, args.seed) for env_id in args.env or ENV_IDS]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2))
    print("| environment | episodes | success | diverged | seconds |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for r in results:
        print(f"| {r['env']} | {r['episodes']} | {100 * r['success_rate']:.0f} % | "
              f"{r['diverged']} | {r['seconds']:.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())

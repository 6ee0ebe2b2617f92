"""``OVE6D/ClutterPick-v0`` as a goal-conditioned env (Gymnasium-Robotics' ``GoalEnv`` API), so
that hindsight experience replay (SB3's ``HerReplayBuffer``) can relabel its episodes.

Convention: table frame, metres. The goal is a position of the target's object frame origin
(its bounding-box centre, :mod:`ove6d.objects`): ``desired_goal`` is where the target was first
*perceived* (the ``target_pose`` the inner env reports: an estimate behind
:class:`~envs.wrappers.PoseEstimationWrapper`, ground truth without it; at reset, or at the
first valid estimate when the one at reset failed) raised by :data:`LIFT_GOAL_M`;
``achieved_goal`` is where the target truly is (the simulator's pose).
``achieved_goal`` is privileged — HER needs it to recompute rewards — so a policy must not read
it: :data:`POLICY_KEYS` are the keys a policy may see (``agents.train`` builds its features from
them only). Reward (sparse, Fetch-style): 0 when the target is within
:data:`GOAL_TOLERANCE_M` of the goal, else -1. ``info["is_success"]`` stays the inner env's (the
target held by both pads 10 cm above the table); ``info["goal_reached"]`` is the goal test.

Curriculum (:class:`GoalPickConfig`): training may start episodes with the open gripper at or
above a grasp of the *perceived* target, or with its fingers closed on it, and draw the goal's
height from a range, so that early exploration moves the target and hindsight goals carry a
signal; the defaults are the task as evaluated.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from envs.gripper import PAD_OFFSET_M, narrowest_width, pad_band
from envs.pick_v0 import ClutterPickEnv
from envs.scene import posed_hull_points
from envs.wrappers import MAX_POSE_AGE_STEPS
from ove6d.transforms import matrix_from_quat_wxyz

LIFT_GOAL_M = 0.15
"""The goal lies this far above the perceived target (its lowest point then clears the 10 cm
of ``is_success``)."""
GOAL_TOLERANCE_M = 0.05
POLICY_KEYS = ("observation", "desired_goal")
OBSERVATION_PARTS = ("gripper", "target_pose", "target_size", "pose_valid", "pose_age",
                     "target_from_wrist", "goal_from_target")
OBSERVATION_SIZE = 8 + 7 + 3 + 1 + 1 + 3 + 3
GRIP_DEPTH_M = 0.03
"""A grasped start's pad centres: this far below the perceived target's top (at most down to
:data:`envs.gripper.LOWEST_PAD_CENTRE_M`)."""
POSE_AGE_SCALE_STEPS = 150.0  # pose_age = steps since the estimate / this (an episode's length)
GOAL_BOUND_M = 2.0
"""Bound of positions in the observation (the workspace is ±1.5 m, 2 m high)."""


@dataclass(frozen=True)
class GoalPickConfig:
    """What an episode of :class:`GoalPickWrapper` starts from and aims at.

    Convention: table frame, metres, radians. The grasp of an episode is the perceived target's
    (:meth:`GoalPickWrapper.perceived_grasp`: pads across its narrowest horizontal width near
    its top). ``start_grasped``: the probability that an episode starts with the fingers closed
    there (HER's pick-and-place starts half its training episodes from a grasped state).
    ``start_above_grasp``: the probability that it starts with the gripper open over the grasp,
    raised by U(``start_clearance_m``), ±``start_offset_m`` sideways and
    ±``start_yaw_noise_rad`` off its yaw (clearance 0: around the target, ready to close).
    Otherwise, or when the pose estimate failed or the start would touch anything, an episode
    starts where the env puts the gripper (above the pile).
    ``lift_min_m``: the goal lies U(``lift_min_m``, :data:`LIFT_GOAL_M`) above the perceived
    target (the default: always the full lift).
    """

    start_grasped: float = 0.0
    start_above_grasp: float = 0.0
    start_clearance_m: tuple[float, float] = (0.0, 0.12)
    start_offset_m: float = 0.01
    start_yaw_noise_rad: float = 0.5
    lift_min_m: float = LIFT_GOAL_M

    def __post_init__(self) -> None:
        for name in ("start_above_grasp", "start_grasped"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be a probability in [0, 1], got "
                                 f"{getattr(self, name)}")
        if self.start_above_grasp + self.start_grasped > 1.0:
            raise ValueError(f"start_above_grasp + start_grasped must be <= 1, got "
                             f"{self.start_above_grasp} + {self.start_grasped}")
        low, high = self.start_clearance_m
        if not 0.0 <= low <= high:
            raise ValueError(f"start_clearance_m must be (low, high) with 0 <= low <= high, "
                             f"got {self.start_clearance_m}")
        for name in ("start_offset_m", "start_yaw_noise_rad"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.lift_min_m <= LIFT_GOAL_M:
            raise ValueError(f"lift_min_m must be in [0, {LIFT_GOAL_M}], got {self.lift_min_m}")


def goal_spaces() -> tuple[spaces.Dict, spaces.Box]:
    """The wrapper's observation and action spaces, without building an env (loading policies)."""
    low = np.full(OBSERVATION_SIZE, -GOAL_BOUND_M, dtype=np.float32)  # positions, unit vectors
    high = np.full(OBSERVATION_SIZE, GOAL_BOUND_M, dtype=np.float32)
    low[19], high[19] = 0.0, MAX_POSE_AGE_STEPS / POSE_AGE_SCALE_STEPS
    vector = spaces.Box(low, high, dtype=np.float32)
    goal = spaces.Box(-GOAL_BOUND_M, GOAL_BOUND_M, shape=(3,), dtype=np.float32)
    observation = spaces.Dict({"observation": vector, "achieved_goal": goal,
                               "desired_goal": goal})
    return observation, spaces.Box(-1.0, 1.0, shape=(5,), dtype=np.float32)


def goal_reward(achieved_goal: np.ndarray, desired_goal: np.ndarray, info=None) -> np.ndarray:
    """0 within :data:`GOAL_TOLERANCE_M`, else -1; goals (..., 3), batched (HER). A function of
    the goals alone (``info`` is unused), so a learner may compute it in its own process."""
    distance = np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal), axis=-1)
    return -(distance > GOAL_TOLERANCE_M).astype(np.float32)


class GoalPickWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Goal-conditioned ``ClutterPick-v0`` (see the module docstring).

    ``observation`` (26,) float32 is the inner observation flattened: ``gripper`` (8),
    ``target_pose`` (7), ``target_size`` (3), ``pose_valid`` (1; 1 without a pose-estimation
    wrapper), ``pose_age`` (1: steps since the pose was estimated / 150; 0 without one), then
    the perceived target's position minus the wrist's (3; 0 while the pose is not valid) and
    the goal minus the perceived target (3), differences a small network learns from faster.
    Episodes start as ``config`` says (:class:`GoalPickConfig`); ``info["start"]`` says
    (at every step) which start the episode got: ``"env"``, ``"above_grasp"``, ``"grasped"`` or
    ``"grasp_missed"`` (the fingers closed there but not both on the target).

    Raises:
        TypeError: the innermost env is not ``OVE6D/ClutterPick-v0``'s, or ``config`` is not
            a :class:`GoalPickConfig`.
    """

    def __init__(self, env: gym.Env, config: GoalPickConfig | None = None) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, config=config)
        gym.Wrapper.__init__(self, env)
        base = env.unwrapped
        if not isinstance(base, ClutterPickEnv):
            raise TypeError(f"GoalPickWrapper needs OVE6D/ClutterPick-v0 (possibly behind the "
                            f"pose-estimation wrapper), got {base!r}")
        if config is not None and not isinstance(config, GoalPickConfig):
            raise TypeError(f"config must be a GoalPickConfig, got {type(config).__name__}")
        self.config = config or GoalPickConfig()
        self.observation_space, _ = goal_spaces()
        self._desired = np.zeros(3, dtype=np.float32)
        self._lift_m = np.float32(LIFT_GOAL_M)
        self._anchored = False
        self._rng = np.random.default_rng()
        self._started = "env"
        self._observation: dict = {}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        observation, info = self.env.reset(seed=seed, options=options)
        if seed is not None:  # the curriculum's draws: their own stream, seeded with the episode
            self._rng = np.random.default_rng([seed, 0x60A1])
        self._lift_m = np.float32(self._rng.uniform(self.config.lift_min_m, LIFT_GOAL_M))
        self._desired = np.float32([0.0, 0.0, self._lift_m])
        self._anchored = False
        self._anchor_goal(observation)
        self._observation = observation
        self._started = start = self._start()
        if start != "env":
            observation = {**observation, "gripper": self.env.unwrapped.gripper_observation()}
        achieved = self._achieved()
        return self._goal_observation(observation, achieved), self._goal_info(info, achieved)

    def step(self, action):
        observation, _, terminated, truncated, info = self.env.step(action)
        self._anchor_goal(observation)
        self._observation = observation
        achieved = self._achieved()
        info = self._goal_info(info, achieved)
        reward = 0.0 if info["goal_reached"] else -1.0
        return self._goal_observation(observation, achieved), reward, terminated, truncated, info

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray,
                       info) -> np.ndarray:
        """:func:`goal_reward` (HER's relabelling calls it)."""
        return goal_reward(achieved_goal, desired_goal, info)

    # ------------------------------------------------------------------ internals
    @staticmethod
    def _pose_valid(observation: dict) -> bool:
        return bool(observation.get("pose_valid", np.ones(1))[0] > 0.5)

    def perceived_grasp(self) -> tuple[np.ndarray, float] | None:
        """Wrist position (3,) and yaw that put the open pads across the target's narrowest
        horizontal width, their centres :data:`GRIP_DEPTH_M` below its top, at the pose the
        policy perceives (the target's mesh hull there); None while that pose is not valid."""
        if not self._pose_valid(self._observation):
            return None
        pose = np.asarray(self._observation["target_pose"], dtype=np.float64)
        points = posed_hull_points(self.env.unwrapped.target_object.mesh,
                                   matrix_from_quat_wxyz(pose[3:]), pose[:3])
        z, band = pad_band(points, GRIP_DEPTH_M)
        _, direction, centre = narrowest_width(band)
        yaw = float(np.angle(np.exp(1j * (direction - np.pi / 2))))  # wrist y axis along it
        return np.array([centre[0], centre[1], z + PAD_OFFSET_M]), yaw

    def _start(self) -> str:
        """Draw the episode's start (see :class:`GoalPickConfig`) and put the gripper there."""
        draw, config, base = self._rng.random(), self.config, self.env.unwrapped
        grasp = self.perceived_grasp()
        if grasp is None or draw >= config.start_above_grasp + config.start_grasped:
            return "env"
        position, yaw = grasp
        if draw < config.start_grasped:
            held = base.grip_at(position, yaw)
            return "env" if held is None else "grasped" if held else "grasp_missed"
        offset = self._rng.uniform(-1.0, 1.0, size=2) * config.start_offset_m
        raised = position + [*offset, self._rng.uniform(*config.start_clearance_m)]
        turned = yaw + self._rng.uniform(-1.0, 1.0) * config.start_yaw_noise_rad
        return "above_grasp" if base.place_wrist(raised, turned) else "env"

    def _achieved(self) -> np.ndarray:
        base = self.env.unwrapped
        _, t = base.scene.object_poses()
        return t[base.target].astype(np.float32)

    def _anchor_goal(self, observation: dict) -> None:
        """Put the goal the episode's lift above the target where it is first perceived: at
        reset, or at the first valid estimate after a failed one (until then it lies that
        lift above the table frame's origin, and the policy sees ``pose_valid`` 0)."""
        if not self._anchored and self._pose_valid(observation):
            target = np.asarray(observation["target_pose"][:3], dtype=np.float32)
            self._desired = target + np.float32([0.0, 0.0, self._lift_m])
            self._anchored = True

    def _goal_observation(self, observation: dict, achieved: np.ndarray) -> dict:
        seen = self._pose_valid(observation)
        age = observation.get("pose_age_steps", np.zeros(1, dtype=np.float32))
        target = np.asarray(observation["target_pose"][:3], dtype=np.float32)
        target_from_wrist = target - observation["gripper"][:3] if seen else np.zeros(3)
        goal_from_target = self._desired - target if seen else np.zeros(3)
        vector = np.concatenate([observation["gripper"], observation["target_pose"],
                                 observation["target_size"], np.float32([seen]),
                                 np.asarray(age, dtype=np.float32) / POSE_AGE_SCALE_STEPS,
                                 np.clip(target_from_wrist, -GOAL_BOUND_M, GOAL_BOUND_M),
                                 np.clip(goal_from_target, -GOAL_BOUND_M, GOAL_BOUND_M)])
        return {"observation": vector.astype(np.float32),
                "achieved_goal": np.clip(achieved, -GOAL_BOUND_M, GOAL_BOUND_M),
                "desired_goal": np.clip(self._desired, -GOAL_BOUND_M, GOAL_BOUND_M)}

    def _goal_info(self, info: dict, achieved: np.ndarray) -> dict:
        reached = bool(self.compute_reward(achieved, self._desired, info) == 0.0)
        return {**info, "start": self._started, "goal_reached": reached,
                "goal_distance_m": float(np.linalg.norm(achieved - self._desired))}

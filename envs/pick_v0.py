"""``OVE6D/ClutterPick-v0``: pick the target out of clutter with per-step gripper control.

Action (5,) in [-1, 1]: wrist displacement (Δx, Δy, Δz) up to ``MAX_STEP_M`` each, yaw change
up to ``MAX_YAW_STEP_RAD``, and the finger command (-1 open … 1 closed). One step lasts
``FRAME_SKIP`` physics steps of 2 ms (25 Hz control); the wrist target moves along a straight
line within the step. Episodes are cut at 150 steps (6 s); success is judged at every step
and reported in ``info["is_success"]`` (the target held ≥ 10 cm above the table).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from envs.clutter_env import ClutterEnv

MAX_STEP_M = 0.02
MAX_YAW_STEP_RAD = 0.15
FRAME_SKIP = 20
WORKSPACE_LOW = np.array([-0.4, -0.4, 0.03])
WORKSPACE_HIGH = np.array([0.4, 0.4, 0.6])
START_M = np.array([0.0, 0.0, 0.45])  # where the wrist starts, above the pile


class ClutterPickEnv(ClutterEnv):
    """Per-step control (see the module docstring and :class:`envs.clutter_env.ClutterEnv`)."""

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(5,), dtype=np.float32)

    def _start_episode(self) -> bool:
        """Bring the wrist from its parking spot to ``START_M``, above the pile."""
        self._simulate(lambda: self.gripper.move(START_M, 0.0, speed_m_s=1.0, settle_steps=50))
        return True

    def step(self, action: np.ndarray):
        action = self._check_action(action)
        position, yaw = self.gripper.target
        goal = np.clip(position + MAX_STEP_M * action[:3], WORKSPACE_LOW, WORKSPACE_HIGH)
        goal_yaw = float(np.angle(np.exp(1j * (yaw + MAX_YAW_STEP_RAD * action[3]))))
        self.gripper.set_fingers((action[4] + 1.0) / 2.0)
        diverged = self._simulate(lambda: self.gripper.move(goal, goal_yaw, steps=FRAME_SKIP))
        return self._transition(diverged, terminated=False)

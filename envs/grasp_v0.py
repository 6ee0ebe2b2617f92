"""``OVE6D/ClutterGrasp-v0``: pick the target out of clutter with one grasp primitive.

Action (4,) in [-1, 1]: the grasp pose in the table frame, scaled to the reachable box — pad
centre x, y in ±``REACH_XY_M``, z in [0, ``REACH_Z_M``], wrist yaw in ±π/2 (the gripper is
symmetric under a half-turn); :func:`grasp_action` converts a physical grasp. The env then
executes the whole primitive in simulation — open, travel at ``SAFE_Z_M`` to above the grasp,
descend to ``APPROACH_M`` above it, then to it, close, lift by ``LIFT_M`` and hold — and returns
one transition; the episode ends there.
"""

from __future__ import annotations

import mujoco
import numpy as np
from gymnasium import spaces

from envs.clutter_env import ClutterEnv
from envs.gripper import PAD_OFFSET_M

REACH_XY_M = 0.3
REACH_Z_M = 0.3
APPROACH_M = 0.15
LIFT_M = 0.25
SAFE_Z_M = 0.6  # travel height, above any pile


def grasp_action(position_m: np.ndarray, yaw_rad: float) -> np.ndarray:
    """Normalised action (4,) float32 of a grasp: pad-centre position (3,) and yaw."""
    yaw = float(np.angle(np.exp(2j * yaw_rad)) / 2)  # the half-turn symmetry: into ±π/2
    p = np.asarray(position_m, dtype=np.float64)
    action = [p[0] / REACH_XY_M, p[1] / REACH_XY_M, 2 * p[2] / REACH_Z_M - 1, yaw / (np.pi / 2)]
    return np.clip(np.array(action, dtype=np.float32), -1.0, 1.0)


def action_grasp(action: np.ndarray) -> tuple[np.ndarray, float]:
    """Inverse of :func:`grasp_action`: pad-centre position (3,) and yaw."""
    a = np.asarray(action, dtype=np.float64)
    return (np.array([a[0] * REACH_XY_M, a[1] * REACH_XY_M, (a[2] + 1) / 2 * REACH_Z_M]),
            float(a[3] * np.pi / 2))


class ClutterGraspEnv(ClutterEnv):
    """Pick the target out of physical clutter with one grasp primitive.

    ## Description
    The scene, target and gripper of ``OVE6D/ClutterPick-v0``; the agent chooses one grasp
    and the env executes it in simulation: open, travel at ``SAFE_Z_M`` to above the grasp,
    descend to ``APPROACH_M`` above it, then to it, close, lift by ``LIFT_M`` and hold.

    ## Action Space
    ``Box(-1, 1, (4,), float32)`` (:func:`grasp_action` converts a physical grasp):

    | index | action | range |
    |---|---|---|
    | 0-1 | pad centre x, y (table frame) | ±``REACH_XY_M`` = ±0.3 m |
    | 2 | pad centre z | 0 … ``REACH_Z_M`` = 0.3 m |
    | 3 | wrist yaw | ±π/2 (the gripper is symmetric under a half-turn) |

    ## Observation Space
    As ``OVE6D/ClutterPick-v0`` (``gripper``, ``target_pose``, ``target_size`` and, with
    ``image_observations=True``, ``depth``, ``segmentation``, ``target_label``).

    ## Rewards
    As ``OVE6D/ClutterPick-v0``, judged once the primitive has run.

    ## Starting State
    A freshly settled scene drawn from ``np_random``; the wrist parked beside the table.

    ## Episode End
    Terminates after its one step (so it is registered without a time limit); truncated
    instead when the physics diverges during the primitive (state restored,
    ``info["diverged"]``).

    ## Arguments
    As ``OVE6D/ClutterPick-v0``; see :class:`ClutterEnv`.

    ## Version History
    - v0: initial release.
    """

    metadata = {**ClutterEnv.metadata, "render_fps": 0.28}
    """One rendered frame per step, and a step simulates the whole primitive: 3.5-3.8 s."""

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)

    def step(self, action: np.ndarray):
        position, yaw = action_grasp(self._check_action(action))
        wrist = position + np.array([0.0, 0.0, PAD_OFFSET_M])
        above = wrist + np.array([0.0, 0.0, APPROACH_M])

        def primitive() -> None:
            g = self.gripper
            g.set_fingers(0.0)
            g.move(np.array([above[0], above[1], max(SAFE_Z_M, above[2])]), yaw, speed_m_s=1.0)
            g.move(above, yaw, speed_m_s=1.0, settle_steps=50)
            g.move(wrist, yaw, speed_m_s=0.25, settle_steps=50)
            g.set_fingers(1.0)
            mujoco.mj_step(self.scene.model, self.scene.data, nstep=250)
            g.move(wrist + np.array([0.0, 0.0, LIFT_M]), yaw, speed_m_s=0.25, settle_steps=150)

        diverged = self._simulate(primitive)
        return self._transition(diverged, terminated=True)

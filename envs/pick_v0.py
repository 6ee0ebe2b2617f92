"""``OVE6D/ClutterPick-v0``: pick the target out of clutter with per-step gripper control.

Action (5,) in [-1, 1]: wrist displacement (Δx, Δy, Δz) up to ``MAX_STEP_M`` each, yaw change
up to ``MAX_YAW_STEP_RAD``, and the finger command (-1 open … 1 closed). One step lasts
``FRAME_SKIP`` physics steps of 2 ms (25 Hz control); the wrist target moves along a straight
line within the step. Episodes are cut at 150 steps (6 s); success is judged at every step
and reported in ``info["is_success"]`` (the target held ≥ 10 cm above the table).
"""

from __future__ import annotations

import mujoco
import numpy as np
from gymnasium import spaces

from envs.clutter_env import ClutterEnv

MAX_STEP_M = 0.02
MAX_YAW_STEP_RAD = 0.15
FRAME_SKIP = 20
TIMESTEP_S = 0.002  # the asset's <option timestep>
WORKSPACE_LOW = np.array([-0.4, -0.4, 0.03])
WORKSPACE_HIGH = np.array([0.4, 0.4, 0.6])
START_M = np.array([0.0, 0.0, 0.45])  # where the wrist starts, above the pile
START_CLEARANCE_M = 0.15  # the wrist starts at least this high above the pile's top (pads: 0.095)


class ClutterPickEnv(ClutterEnv):
    """Pick the target out of physical clutter with per-step control of a parallel-jaw gripper.

    ## Description
    6-10 procedural objects (:mod:`ove6d.objects`) are dropped onto a table and settled by
    MuJoCo; one of them, at least 30 % visible to the depth camera and narrow enough for the
    gripper, is the target. The wrist is a welded mocap body (position + yaw, fingers pointing
    down); the fingers are force-limited position actuators.

    ## Action Space
    ``Box(-1, 1, (5,), float32)``:

    | index | action | scale |
    |---|---|---|
    | 0-2 | wrist displacement Δx, Δy, Δz (table frame) | ``MAX_STEP_M`` = 0.02 m per unit |
    | 3 | wrist yaw change | ``MAX_YAW_STEP_RAD`` = 0.15 rad per unit |
    | 4 | finger command | -1 open … 1 closed |

    The wrist goal stays in the workspace box ``WORKSPACE_LOW`` … ``WORKSPACE_HIGH``.

    ## Observation Space
    ``Dict``:

    | key | shape | meaning |
    |---|---|---|
    | ``gripper`` | (8,) | wrist position (m), cos and sin of its yaw, finger opening (m), |
    | | | left and right pad touching the target (0/1) |
    | ``target_pose`` | (7,) | the target's position (m) and quaternion wxyz, table frame |
    | ``target_size`` | (3,) | the target's bounding-box extents (m) |
    | ``depth`` | (H, W) | z-depth (m); with ``image_observations=True`` |
    | ``segmentation`` | (H, W) | instance labels, k + 1 for scene object k; likewise |
    | ``target_label`` | (1,) | the target's label; likewise |

    ## Rewards
    ``reward_type="sparse"``: 1 on success, else 0. ``"dense"``: ``reach + grasp + lift +
    success``, with ``reach`` = −distance from the pad centre to the target's centre (m),
    ``grasp`` = 1 while both pads touch it, ``lift`` = its height gain over the success height
    (0-1, only while grasped). The parts are in ``info["reward_parts"]``.

    ## Starting State
    A freshly settled scene drawn from ``np_random`` (or one of ``scene_bank`` settled
    scenes), camera pose sampled around the table, the wrist at rest 0.45 m above the table
    centre (0.15 m above the pile's top when that is higher), fingers open.

    ## Episode End
    Never terminates; truncated after 150 steps (6 s) by the registered time limit, or at
    once when the physics diverges (the state before the step is restored and
    ``info["diverged"]`` is set). ``info["is_success"]``: the target held by both pads with its
    lowest point at least 0.10 m above the table.

    ## Arguments
    ``gym.make("OVE6D/ClutterPick-v0", render_mode=None, objects="test",
    pool_per_family=2, scene_config=SceneConfig(), camera=None, reward_type="sparse",
    image_observations=False, target_min_visible=0.3, scene_bank=0,
    scene_bank_seed=0)``; see :class:`ClutterEnv`.

    ## Version History
    - v0: initial release.
    """

    metadata = {**ClutterEnv.metadata, "render_fps": round(1 / (FRAME_SKIP * TIMESTEP_S))}
    """One rendered frame per step of ``FRAME_SKIP`` physics steps: 25 per simulated second."""

    def __init__(self, **kwargs) -> None:
        super().__init__(**kwargs)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(5,), dtype=np.float32)

    def _start_episode(self) -> None:
        """Put the wrist, open and at rest, at ``START_M`` (higher above a taller pile)."""
        pile_top_m = max(self.scene.hull_points(k)[:, 2].max() for k in range(len(self.scene.active)))
        start = START_M.copy()
        start[2] = min(max(start[2], pile_top_m + START_CLEARANCE_M), WORKSPACE_HIGH[2])
        self.gripper.place(start, 0.0)
        mujoco.mj_forward(self.scene.model, self.scene.data)

    def place_wrist(self, position_m: np.ndarray, yaw_rad: float) -> bool:
        """Move the gripper, open and at rest, to another start pose before the first step (a
        start curriculum, :class:`envs.goal_wrapper.GoalPickConfig`); the position is clipped to
        the workspace. Returns False, and leaves the gripper where it was, when it would touch
        anything there.

        Raises:
            ValueError: a position that is not 3 finite numbers or a non-finite yaw.
        """
        position = np.asarray(position_m, dtype=np.float64)
        if position.shape != (3,) or not np.isfinite(position).all() or not np.isfinite(yaw_rad):
            raise ValueError(f"place_wrist needs a finite (3,) position and yaw, got "
                             f"{position_m!r}, {yaw_rad!r}")
        before = self.gripper.target
        self.gripper.place(np.clip(position, WORKSPACE_LOW, WORKSPACE_HIGH), float(yaw_rad))
        mujoco.mj_forward(self.scene.model, self.scene.data)
        if not self._gripper_in_contact():
            return True
        self.gripper.place(*before)
        mujoco.mj_forward(self.scene.model, self.scene.data)
        return False

    def grip_at(self, position_m: np.ndarray, yaw_rad: float, steps: int = 5 * FRAME_SKIP
                ) -> bool | None:
        """Start an episode holding the target: :meth:`place_wrist` there, then close the
        fingers for ``steps`` physics steps. Returns None, with the gripper left where it was,
        when the open gripper would touch anything there or the physics diverged; else whether
        both pads touch the target once closed."""
        before = self.gripper.target
        if not self.place_wrist(position_m, yaw_rad):
            return None
        self.gripper.set_fingers(1.0)
        position, yaw = self.gripper.target
        if self._simulate(lambda: self.gripper.move(position, yaw, steps=steps)) is not None:
            self.gripper.place(*before)  # the state is the placed one's: objects untouched
            mujoco.mj_forward(self.scene.model, self.scene.data)
            return None
        return all(self.gripper.touching(self._target_geoms))

    def gripper_observation(self) -> np.ndarray:
        """The observation's ``gripper`` entry (8,) for the current state."""
        return self.gripper.state(self._target_geoms)

    def _gripper_in_contact(self) -> bool:
        d, geoms = self.scene.data, self.gripper.geoms
        return any(int(c.geom1) in geoms or int(c.geom2) in geoms for c in d.contact[: d.ncon])

    def step(self, action: np.ndarray):
        action = self._check_action(action)
        position, yaw = self.gripper.target
        goal = np.clip(position + MAX_STEP_M * action[:3], WORKSPACE_LOW, WORKSPACE_HIGH)
        goal_yaw = float(np.angle(np.exp(1j * (yaw + MAX_YAW_STEP_RAD * action[3]))))
        self.gripper.set_fingers((action[4] + 1.0) / 2.0)
        diverged = self._simulate(lambda: self.gripper.move(goal, goal_yaw, steps=FRAME_SKIP))
        return self._transition(diverged, terminated=False)

"""The parallel-jaw gripper of the tabletop asset: a free wrist welded to a mocap target and two
position-controlled fingers with a bounded force (grasps hold by contact friction only).

Convention: table frame (metres, z up). The wrist pose is its position and a yaw about z (the
fingers close along the wrist's y axis, so yaw 0 grasps across the table's y axis); the
gripper is symmetric under a half-turn of yaw. Finger command: 0 = fully open, 1 = fully closed.
"""

from __future__ import annotations

import cv2
import mujoco
import numpy as np

MAX_OPENING_M = 0.12  # gap between the pads, open
PAD_OFFSET_M = 0.055  # pad centres below the wrist origin
PAD_HALF_SIZE_M = np.array([0.012, 0.006, 0.04])  # along the wrist's x, y (closing), z
TABLE_CLEARANCE_M = 0.004  # pads stay this far above the table
LOWEST_PAD_CENTRE_M = PAD_HALF_SIZE_M[2] + TABLE_CLEARANCE_M  # table frame z
FINGER_TRAVEL_M = 0.064  # joint range; pads meet at 0.06


class Gripper:
    """Commands and state of the gripper in a model built from ``assets/tabletop.xml``."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        self.model, self.data = model, data
        self._mocap = model.body("wrist_target").mocapid[0]
        self._wrist = model.body("wrist").id
        self._fingers = [model.joint(n).qposadr[0] for n in ("finger_left", "finger_right")]
        self._wrist_qpos = model.joint("wrist").qposadr[0]
        self._wrist_dofs = model.joint("wrist").dofadr[0] + np.arange(6)
        self._finger_dofs = [model.joint(n).dofadr[0] for n in ("finger_left", "finger_right")]
        self._actuators = [model.actuator(n).id for n in ("finger_left", "finger_right")]
        self.pads = (model.geom("pad_left").id, model.geom("pad_right").id)
        self.geoms = set(np.flatnonzero(np.isin(model.geom_bodyid, [
            self._wrist, model.body("finger_left").id, model.body("finger_right").id])).tolist())
        self._is_gripper_geom = np.zeros(model.ngeom, dtype=bool)
        self._is_gripper_geom[list(self.geoms)] = True

    def __getstate__(self) -> dict:
        """Without ``data``: the scene that owns this gripper pickles the physics and attaches
        it again."""
        return {k: v for k, v in self.__dict__.items() if k != "data"}

    # ------------------------------------------------------------------ commands
    @property
    def target(self) -> tuple[np.ndarray, float]:
        """The mocap target: position (3,) and yaw (rad)."""
        q = self.data.mocap_quat[self._mocap]
        return self.data.mocap_pos[self._mocap].copy(), float(2 * np.arctan2(q[3], q[0]))

    def set_target(self, position_m: np.ndarray, yaw_rad: float) -> None:
        self.data.mocap_pos[self._mocap] = position_m
        self.data.mocap_quat[self._mocap] = [np.cos(yaw_rad / 2), 0.0, 0.0, np.sin(yaw_rad / 2)]

    def place(self, position_m: np.ndarray, yaw_rad: float) -> None:
        """Teleport the gripper, open and at rest, to a pose (wrist and its mocap target);
        call ``mj_forward`` before reading state. Only where nothing is in the way."""
        self.set_target(position_m, yaw_rad)
        self.set_fingers(0.0)
        q = self._wrist_qpos
        self.data.qpos[q : q + 3] = position_m
        self.data.qpos[q + 3 : q + 7] = self.data.mocap_quat[self._mocap]
        self.data.qpos[self._fingers] = 0.0
        self.data.qvel[self._wrist_dofs] = 0.0
        self.data.qvel[self._finger_dofs] = 0.0

    def set_fingers(self, closing: float) -> None:
        """Finger command in [0, 1] (0 open, 1 closed; the force limit decides the grip)."""
        self.data.ctrl[self._actuators] = float(np.clip(closing, 0.0, 1.0)) * FINGER_TRAVEL_M

    def move(self, position_m: np.ndarray, yaw_rad: float, speed_m_s: float = 0.4,
             yaw_speed_rad_s: float = 3.0, settle_steps: int = 0, steps: int | None = None
             ) -> int:
        """Drive the target to a pose along a straight line, stepping the physics: at bounded
        speed, or in exactly ``steps`` steps; then ``settle_steps`` more. Returns the number of
        physics steps taken."""
        start, start_yaw = self.target
        goal = np.asarray(position_m, dtype=np.float64)
        turn = np.angle(np.exp(1j * (yaw_rad - start_yaw)))
        if steps is None:
            steps = int(np.ceil(max(np.linalg.norm(goal - start) / speed_m_s,
                                    abs(turn) / yaw_speed_rad_s) / self.model.opt.timestep))
        for k in range(1, steps + 1):
            self.set_target(start + (goal - start) * k / steps, start_yaw + turn * k / steps)
            mujoco.mj_step(self.model, self.data)
        if settle_steps:
            mujoco.mj_step(self.model, self.data, nstep=settle_steps)
        return steps + settle_steps

    # ------------------------------------------------------------------ state
    def wrist_pose(self) -> tuple[np.ndarray, float]:
        """Simulated wrist position (3,) and yaw."""
        R = self.data.xmat[self._wrist].reshape(3, 3)
        return self.data.xpos[self._wrist].copy(), float(np.arctan2(R[1, 0], R[0, 0]))

    def opening_m(self) -> float:
        """Gap between the pads."""
        q = self.data.qpos[self._fingers]
        return float(max(MAX_OPENING_M - q.sum(), 0.0))

    def pad_centre(self) -> np.ndarray:
        """Midpoint between the pads (3,), where a grasped object sits."""
        return self.data.geom_xpos[list(self.pads)].mean(axis=0)

    def touching(self, geoms: set[int]) -> tuple[bool, bool]:
        """Whether the left and the right pad are in contact with any of ``geoms``."""
        pairs = self.data.contact.geom[: self.data.ncon]
        touched = np.isin(pairs, list(geoms)).any(axis=1)  # (ncon,) pairs with one of ``geoms``
        return tuple(bool(np.any(touched & (pairs == pad).any(axis=1))) for pad in self.pads)

    def in_contact(self, is_other_geom: np.ndarray) -> bool:
        """Whether any gripper geom touches a geom flagged in ``is_other_geom`` ((ngeom,) bool):
        what a wrist force/torque sensor or tactile fingers report, not which object."""
        pairs = self.data.contact.geom[: self.data.ncon]
        mine = self._is_gripper_geom
        return bool(np.any((mine[pairs[:, 0]] & is_other_geom[pairs[:, 1]])
                           | (mine[pairs[:, 1]] & is_other_geom[pairs[:, 0]])))

    def state(self, held: set[int]) -> np.ndarray:
        """(8,) float32: wrist position, cos and sin of yaw, opening, pad contacts with
        ``held`` (left, right)."""
        position, yaw = self.wrist_pose()
        left, right = self.touching(held)
        return np.array([*position, np.cos(yaw), np.sin(yaw), self.opening_m(), left, right],
                        dtype=np.float32)


def closing_directions(angles: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``angles`` horizontal closing directions evenly over [0, π): angles (A,), unit vectors
    across the fingers (A, 2) and along them (A, 2; the first turned by +90°)."""
    phi = np.linspace(0.0, np.pi, angles, endpoint=False)
    d = np.stack([np.cos(phi), np.sin(phi)], axis=1)
    return phi, d, np.stack([-d[:, 1], d[:, 0]], axis=1)


def footprint_widths(points_xy: np.ndarray, across: np.ndarray, along: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray]:
    """A horizontal footprint's extent across the fingers for each closing direction of
    :func:`closing_directions` (its ``across`` and ``along`` unit vectors, (A, 2) each):
    ``(widths_m (A,), centres_xy (A, 2))``, a centre being the middle of the footprint's
    extents across and along that direction."""
    points = np.asarray(points_xy, dtype=np.float64)
    u, v = points @ across.T, points @ along.T  # (V, A)
    widths = u.max(axis=0) - u.min(axis=0)
    centres = (across * ((u.max(0) + u.min(0)) / 2)[:, None]
               + along * ((v.max(0) + v.min(0)) / 2)[:, None])
    return widths, centres


def narrowest_width(points_xy: np.ndarray, angles: int = 90
                    ) -> tuple[float, float, np.ndarray]:
    """Narrowest extent of a horizontal footprint: ``(width_m, direction_rad, centre_xy)``,
    the direction being the one the fingers would close along (in [0, π))."""
    phi, across, along = closing_directions(angles)
    widths, centres = footprint_widths(points_xy, across, along)
    best = int(np.argmin(widths))
    return float(widths[best]), float(phi[best]), centres[best]


def planar_outline(points_xy: np.ndarray) -> np.ndarray:
    """The vertices (V', 2) of the convex hull of ``points_xy`` (V, 2): a footprint's extent in
    every direction, from a fraction of the points (a superquadric's hull has ~2,000 vertices,
    its outline ~80)."""
    points = np.asarray(points_xy, dtype=np.float64)
    return points[cv2.convexHull(points.astype(np.float32), returnPoints=False)[:, 0]]


def pad_band(points_m: np.ndarray, depth_m: float) -> tuple[float, np.ndarray]:
    """Where the pads of a top-down grasp close on an object's (table-frame, (V, 3)) hull
    points: their centres' height ``depth_m`` below its top (never below
    :data:`LOWEST_PAD_CENTRE_M`) and the footprint (B, 2) of the points the pads reach there
    (all points' when fewer than 3 are in reach)."""
    z = max(float(points_m[:, 2].max()) - depth_m, LOWEST_PAD_CENTRE_M)
    band = points_m[points_m[:, 2] >= z - PAD_HALF_SIZE_M[2]]
    return z, (band if len(band) >= 3 else points_m)[:, :2]

"""Clutter scenes: a MuJoCo table, a parallel-jaw gripper and a pool of objects, some of which
are dropped from random poses and settled by the physics each reset; a depth camera placed
around the table renders depth, instance masks and ground truth.

Convention: the table frame is the world frame (metres, z up, table top at z = 0, centred at
the origin). Object poses are ``R_obj2table, t_obj2table_m`` or, in frames, ``R_obj2cam,
t_obj2cam_m`` (OpenCV camera axes). An object's frame is its mesh's canonical frame (body
origin = mesh origin; MuJoCo's internal mesh recentring is undone by the geom offset it adds).
Objects of the pool that are not in the current scene are *parked*: hidden, collision-free,
gravity-compensated, far from the table.

Clutter presets (:data:`CLUTTER_PRESETS`, :func:`clutter_config`): ``light`` (6-10 objects
spread out: most are more than 90 % visible), ``dense`` (14-20 objects dropped onto a small
area, so that they lean on, stack on and hide each other) and ``bin`` (15-25 objects in a
tote with walls, the camera looking in from above).
"""

from __future__ import annotations

import copy
import hashlib
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from importlib import resources
from typing import Literal

import mujoco
import numpy as np

from envs.gripper import Gripper
from ove6d.bop import bbox_xywh
from ove6d.camera import Camera, mujoco_camera_rotation
from ove6d.config import check_fields
from ove6d.objects.library import TabletopObject
from ove6d.render import MeshRenderer, configure_camera, measurement_renderer, palette_rgba, render_depth
from ove6d.transforms import look_at_rotation, quat_wxyz_from_matrix, random_rotations

ASSET = "tabletop.xml"
_HIDDEN_GROUP = 5
_COLLISION_GROUP = 3  # convex pieces: simulated, never drawn
_PARK_Z_M = 3.0
GRIPPER_PARK_M = (0.0, 0.6, 0.5)
TABLE_HALF_M = 0.4  # half the asset's table top


@dataclass(frozen=True)
class SceneConfig:
    """Scene sampling and settling."""

    objects_min: int = field(default=6, metadata={"help": "fewest objects in a scene"})
    objects_max: int = field(default=10, metadata={"help": "most objects in a scene"})
    drop_spread_m: float = field(default=0.15, metadata={
        "help": "objects drop above a square of ± this half-width around the table centre"})
    drop_height_m: float = field(default=0.2, metadata={
        "help": "drop heights range over this much above the table"})
    settle_max_steps: int = field(default=3000, metadata={"help": "physics steps to settle, at most"})
    settle_speed_m_s: float = field(default=0.005, metadata={
        "help": "settled when every object moves slower than this (and 10× in rad/s)"})
    camera_distance_m: tuple[float, float] = field(default=(0.5, 1.2), metadata={
        "help": "camera distance to the table centre"})
    camera_elevation_deg: tuple[float, float] = field(default=(35.0, 80.0), metadata={
        "help": "camera elevation above the table plane"})
    workspace_half_m: float = field(default=1.5, metadata={
        "help": "objects farther out (or below the floor) have left the workspace: the "
                "simulation flung them (falling off the table onto the floor is physics)"})
    tote_half_m: float = field(default=0.0, metadata={
        "help": "inner half-width of a tote on the table centre (0: no tote)"})
    tote_height_m: float = field(default=0.12, metadata={"help": "height of the tote's walls"})

    def __post_init__(self) -> None:
        check_fields(self)
        # Comparisons written so that NaN fails them too.
        if not 1 <= self.objects_min <= self.objects_max:
            raise ValueError(f"need 1 <= objects_min <= objects_max, got {self.objects_min}, "
                             f"{self.objects_max}")
        for name in ("drop_spread_m", "drop_height_m", "settle_max_steps"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"SceneConfig.{name} must be >= 0, got {getattr(self, name)!r}")
        if not self.settle_speed_m_s > 0:
            raise ValueError(f"SceneConfig.settle_speed_m_s must be > 0, got "
                             f"{self.settle_speed_m_s!r}")
        if not self.workspace_half_m > TABLE_HALF_M:
            raise ValueError(f"SceneConfig.workspace_half_m must exceed the table's half-width "
                             f"{TABLE_HALF_M} m (objects on the table are inside the workspace), "
                             f"got {self.workspace_half_m!r}")
        lo, hi = self.camera_distance_m
        if not 0 < lo <= hi:
            raise ValueError(f"camera_distance_m must be 0 < lo <= hi, got {self.camera_distance_m}")
        lo, hi = self.camera_elevation_deg
        if not 0 < lo <= hi < 90:
            raise ValueError(f"camera_elevation_deg must lie in (0, 90), got "
                             f"{self.camera_elevation_deg}")
        if not (0.0 <= self.tote_half_m <= 0.35 and self.tote_height_m > 0):
            raise ValueError(f"tote_half_m must lie in [0, 0.35] (the table is 0.4) and "
                             f"tote_height_m be > 0, got {self.tote_half_m}, "
                             f"{self.tote_height_m}")
        if self.tote_half_m and self.drop_spread_m > self.tote_half_m:
            raise ValueError(f"drop_spread_m ({self.drop_spread_m}) must not exceed "
                             f"tote_half_m ({self.tote_half_m})")


ClutterLevel = Literal["light", "dense", "bin"]
CLUTTER_PRESETS: dict[str, SceneConfig] = {
    "light": SceneConfig(),
    "dense": SceneConfig(objects_min=14, objects_max=20, drop_spread_m=0.05, drop_height_m=0.3,
                         settle_max_steps=4000, camera_distance_m=(0.45, 0.9),
                         camera_elevation_deg=(12.0, 45.0)),
    "bin": SceneConfig(objects_min=15, objects_max=25, drop_spread_m=0.15, drop_height_m=0.4,
                       settle_max_steps=4000, tote_half_m=0.2, tote_height_m=0.15,
                       camera_distance_m=(0.55, 1.0), camera_elevation_deg=(55.0, 85.0)),
}
"""Named clutter levels (see the module docstring)."""


def clutter_config(name: str, objects_min: int = 0, objects_max: int = 0,
                   pool_size: int | None = None) -> SceneConfig:
    """The :class:`SceneConfig` of a named clutter level, its object counts overridden (0
    keeps the preset's) and capped at ``pool_size`` objects.

    Raises:
        ValueError: an unknown name, or counts with objects_min > objects_max.
    """
    if name not in CLUTTER_PRESETS:
        raise ValueError(f"unknown clutter preset {name!r}; choose from {list(CLUTTER_PRESETS)}")
    preset = CLUTTER_PRESETS[name]
    low, high = objects_min or preset.objects_min, objects_max or preset.objects_max
    if pool_size is not None:
        low, high = min(low, pool_size), min(high, pool_size)
    return replace(preset, objects_min=low, objects_max=high)


def capped_clutter_config(name: str, objects_max: int = 0) -> SceneConfig:
    """The named preset with at most ``objects_max`` objects a scene, from half of that up
    (never more than the preset's least; 0 keeps the preset's counts): what training scenes
    capped by ``--objects-max`` hold.

    Raises:
        ValueError: an unknown name, or ``objects_max`` < 0.
    """
    if objects_max < 0:
        raise ValueError(f"objects_max must be >= 0, got {objects_max}")
    preset = clutter_config(name)
    if not objects_max:
        return preset
    return clutter_config(name, objects_min=min(preset.objects_min, max(1, objects_max // 2)),
                          objects_max=objects_max)


@dataclass(frozen=True)
class SceneFrame:
    """One rendered view of the scene; object ``k`` is the ``k``-th object in the scene.

    Attributes:
        depth_m: (H, W) float32 z-depth, 0 = no surface.
        labels: (H, W) int32 instance segmentation: ``k + 1`` for scene object k, 0 for
            background, table and gripper.
        masks_full: (N, H, W) bool unoccluded silhouettes (the part inside the image).
        px_count_all: (N,) int pixels of each whole unoccluded silhouette, the part beyond the
            image border included (BOP's ``px_count_all``, rendered on a larger canvas).
        bbox_obj: (N, 4) int BOP boxes ``[x, y, width, height]`` of the whole silhouettes, the
            part beyond the border included (x, y may be negative; -1s when not in view).
        visible_fraction: (N,) visible pixels / ``px_count_all`` (BOP's ``visib_fract``).
        R_obj2cam: (N, 3, 3), t_obj2cam_m: (N, 3) ground-truth poses.
        camera: intrinsics (``camera.K``). R_cam2table, t_cam2table_m: the camera's pose.
        rgb: (H, W, 3) uint8 or None.
        gripper_mask: (H, W) bool pixels where the camera sees the gripper: what a robot knows
            of its own body from its kinematics and geometry (self-filtering), not an object.
    """

    depth_m: np.ndarray
    labels: np.ndarray
    masks_full: np.ndarray
    px_count_all: np.ndarray
    bbox_obj: np.ndarray
    visible_fraction: np.ndarray
    R_obj2cam: np.ndarray
    t_obj2cam_m: np.ndarray
    camera: Camera
    R_cam2table: np.ndarray
    t_cam2table_m: np.ndarray
    rgb: np.ndarray | None = None
    gripper_mask: np.ndarray | None = None

    def mask_visible(self, k: int) -> np.ndarray:
        """(H, W) bool visible mask of scene object ``k``."""
        return self.labels == k + 1


@dataclass(frozen=True)
class SettledScene:
    """A settled scene, enough to restore it exactly (:meth:`ClutterScene.restore`).

    Attributes:
        active: (N,) int64 sorted pool indices of the scene objects.
        qpos: (nq,) float64, qvel: (nv,) float64 the model's state once settled (gripper
            parked).
        settle_steps: physics steps settling took.
    """

    active: np.ndarray
    qpos: np.ndarray
    qvel: np.ndarray
    settle_steps: int


@dataclass(frozen=True)
class PhysicsSnapshot:
    """An ``MjData``'s state that ``pickle`` can carry: ``mj_getState(mjSTATE_INTEGRATION)``
    (time, positions, velocities, actuation, warm start, controls, applied forces, mocap) and
    the trees' sleep state. Restored, the physics continues as the original's within ~1e-8 m
    over hundreds of steps (MuJoCo keeps some sleep bookkeeping no API exposes)."""

    integration: np.ndarray
    tree_asleep: np.ndarray

    @classmethod
    def of(cls, model: mujoco.MjModel, data: mujoco.MjData) -> PhysicsSnapshot:
        kind = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(model, kind))
        mujoco.mj_getState(model, data, state, kind)
        return cls(state, data.tree_asleep.copy())

    def restored(self, model: mujoco.MjModel) -> mujoco.MjData:
        data = mujoco.MjData(model)
        mujoco.mj_setState(model, data, self.integration, mujoco.mjtState.mjSTATE_INTEGRATION)
        data.tree_asleep[:] = self.tree_asleep
        mujoco.mj_forward(model, data)
        return data


def view_option() -> mujoco.MjvOption:
    """What a view of the scene draws: neither parked objects nor collision geoms."""
    option = mujoco.MjvOption()
    option.geomgroup[_HIDDEN_GROUP] = 0
    option.geomgroup[_COLLISION_GROUP] = 0
    return option


class ClutterScene:
    """A tabletop with a gripper and a pool of objects (see the module docstring).

    Args:
        pool: the objects a scene is drawn from (all compiled into one model once).
        config: sampling and settling settings.
        camera: intrinsics and image size of the depth camera.
    """

    def __init__(self, pool: Sequence[TabletopObject], config: SceneConfig | None = None,
                 camera: Camera | None = None) -> None:
        self.config = config or SceneConfig()
        if len(pool) < self.config.objects_max:
            raise ValueError(f"the pool has {len(pool)} objects, scenes need up to "
                             f"{self.config.objects_max}")
        self.pool = list(pool)
        self.camera = camera or Camera.linemod()
        self.model = _build_model(self.pool, self.camera, self.config)
        self.model_digest = _model_digest(self.model)
        """SHA-256 of the compiled model's bytes (before any scene changes them)."""
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._bodies = np.array([m.body(f"object{i}").id for i in range(len(pool))])
        self._qpos = np.array([m.jnt_qposadr[m.body_jntadr[b]] for b in self._bodies])
        self._qvel = np.array([m.jnt_dofadr[m.body_jntadr[b]] for b in self._bodies])
        self._visual = np.array([m.geom(f"object{i}_visual").id for i in range(len(pool))])
        self._collision = [np.flatnonzero(m.geom_bodyid == b)[1:] for b in self._bodies]
        self._geom_to_label = np.zeros(m.ngeom + 1, dtype=np.int32)
        # The gripper: the wrist (a body of the world) and everything attached below it.
        self._geom_is_gripper = np.append(m.body_rootid[m.geom_bodyid] == m.body("wrist").id,
                                          False)
        self._camera_id = m.camera("sensor").id
        self._camera_mount = m.body("camera_mount").mocapid[0]
        self.gripper = Gripper(m, self.data)
        self._option = view_option()
        self._renderer: mujoco.Renderer | None = None  # depth and labels
        self._rgb_renderer: mujoco.Renderer | None = None  # colour, multisampled
        self._mesh_renderer: MeshRenderer | None = None
        self._hulls: dict[int, np.ndarray] = {}
        self.active: list[int] = []
        self._settle_steps = 0
        self.R_cam2table = np.eye(3)
        self.t_cam2table_m = np.zeros(3)

    # ------------------------------------------------------------------ scene
    @property
    def objects(self) -> list[TabletopObject]:
        """The objects of the current scene, in scene order."""
        return [self.pool[i] for i in self.active]

    def reset(self, rng: np.random.Generator, count: int | None = None) -> int:
        """Draw a new scene: ``count`` objects (default: uniform in the config's range) from
        the pool, dropped from random non-overlapping poses and settled; the camera placed
        anew. Returns the number of physics steps settling took."""
        cfg = self.config
        count = int(rng.integers(cfg.objects_min, cfg.objects_max + 1)) if count is None else count
        if not 1 <= count <= len(self.pool):
            raise ValueError(f"count must be in [1, {len(self.pool)}], got {count}")
        mujoco.mj_resetData(self.model, self.data)
        self.active = sorted(rng.choice(len(self.pool), size=count, replace=False).tolist())
        for i in range(len(self.pool)):
            self._set_active(i, i in self.active)
        self._drop(rng, self.active)
        self.park_gripper()
        mujoco.mj_forward(self.model, self.data)
        steps = self.settle()
        for _ in range(3):  # whatever bounced off the table is dropped again, from above
            fallen = [i for i, off in zip(self.active, self._off_table()) if off]
            if not fallen:
                break
            self._drop(rng, fallen, above_all=True)
            steps += self.settle()
        for i in [i for i, off in zip(self.active, self._off_table()) if off]:
            self.active.remove(i)  # still off the table: not part of this scene
            self._set_active(i, False)
        for i in self.active:
            self._set_active(i, True)  # labels follow the final scene order
        self.place_camera(*self.sample_camera(rng))
        self._settle_steps = steps
        return steps

    def settled_state(self) -> SettledScene:
        """The scene as :meth:`reset` left it (call before stepping anything else)."""
        return SettledScene(np.array(self.active, dtype=np.int64), self.data.qpos.copy(),
                            self.data.qvel.copy(), self._settle_steps)

    def restore(self, settled: SettledScene) -> int:
        """Put back a settled scene: its objects, their state, the gripper parked; the camera
        stays where it is. Returns the physics steps the scene took to settle."""
        if settled.qpos.shape != (self.model.nq,) or settled.qvel.shape != (self.model.nv,):
            raise ValueError(f"settled state of another model: qpos {settled.qpos.shape}, qvel "
                             f"{settled.qvel.shape}, this model has nq={self.model.nq}, "
                             f"nv={self.model.nv}")
        mujoco.mj_resetData(self.model, self.data)
        self.active = [int(i) for i in settled.active]
        for i in range(len(self.pool)):
            self._set_active(i, i in self.active)
        self.park_gripper()
        self.data.qpos[:] = settled.qpos
        self.data.qvel[:] = settled.qvel
        self.place_camera(self.R_cam2table, self.t_cam2table_m)  # the reset moved its mount
        mujoco.mj_forward(self.model, self.data)
        self._settle_steps = settled.settle_steps
        return settled.settle_steps

    def settle(self, max_steps: int | None = None, check_every: int = 25) -> int:
        """Step the physics until every scene object is at rest or ``max_steps`` passed.

        Sleeping is off while a scene settles: frozen half-settled islands made piles that the
        estimator found harder (dense bench ADD(-S) 3-4 points lower) and scripted picks that
        failed more often. Episodes then sleep what stays at rest."""
        max_steps = self.config.settle_max_steps if max_steps is None else max_steps
        steps = 0
        flags = self.model.opt.enableflags
        self.model.opt.enableflags = flags & ~int(mujoco.mjtEnableBit.mjENBL_SLEEP)
        try:
            while steps < max_steps:
                mujoco.mj_step(self.model, self.data, nstep=check_every)
                steps += check_every
                linear, angular = self.max_speeds()
                if linear < self.config.settle_speed_m_s and \
                        angular < 10 * self.config.settle_speed_m_s:
                    break
        finally:
            self.model.opt.enableflags = flags
        return steps

    def max_speeds(self) -> tuple[float, float]:
        """Largest linear (m/s) and angular (rad/s) speed among the scene objects."""
        if not self.active:
            return 0.0, 0.0
        dofs = self._qvel[self.active][:, None] + np.arange(6)
        qvel = self.data.qvel[dofs]
        return (float(np.linalg.norm(qvel[:, :3], axis=1).max()),
                float(np.linalg.norm(qvel[:, 3:], axis=1).max()))

    def object_geoms(self, k: int) -> set[int]:
        """Collision geom ids of scene object ``k``."""
        return set(self._collision[self.active[k]].tolist())

    def hull_points(self, k: int) -> np.ndarray:
        """Convex-hull vertices (V, 3) of scene object ``k`` at its pose, table frame."""
        body = self._bodies[self.active[k]]
        return self._hull(self.active[k]) @ self.data.xmat[body].reshape(3, 3).T + \
            self.data.xpos[body]

    def object_poses(self) -> tuple[np.ndarray, np.ndarray]:
        """Scene objects' poses in the table frame: R (N, 3, 3), t (N, 3)."""
        bodies = self._bodies[self.active]
        return (self.data.xmat[bodies].reshape(-1, 3, 3).copy(),
                self.data.xpos[bodies].copy())

    def diverged(self) -> str | None:
        """Why the simulation can no longer be trusted, or None: non-finite state, a MuJoCo
        instability warning, or a scene object outside the workspace."""
        d = self.data
        if not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()):
            return "non-finite state"
        for warning in (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS,
                        mujoco.mjtWarning.mjWARN_BADQVEL):
            if d.warning[warning].number > 0:
                return f"MuJoCo warning {warning.name}"
        _, t = self.object_poses()
        half = self.config.workspace_half_m
        floor = self.model.geom("floor").pos[2]
        outside = (np.abs(t[:, :2]) > half).any(axis=1) | (t[:, 2] < floor - 0.1) | (t[:, 2] > 2.0)
        if outside.any():
            return f"object {self.objects[int(np.argmax(outside))].name} left the workspace"
        return None

    def park_gripper(self) -> None:
        """Put the gripper, open, beside the table above its far edge (out of the way of
        falling objects)."""
        self.gripper.place(np.array(GRIPPER_PARK_M), 0.0)

    # ------------------------------------------------------------------ camera
    def sample_camera(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """A camera pose ``(R_cam2table, eye_m)`` at a random distance, elevation and azimuth,
        looking at the table centre."""
        cfg = self.config
        distance = rng.uniform(*cfg.camera_distance_m)
        elevation = np.deg2rad(rng.uniform(*cfg.camera_elevation_deg))
        azimuth = rng.uniform(0.0, 2 * np.pi)
        eye = distance * np.array([np.cos(elevation) * np.cos(azimuth),
                                   np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
        return look_at_rotation(eye, np.zeros(3), up=np.array([0.0, 0.0, 1.0])), eye

    def place_camera(self, R_cam2table: np.ndarray, t_cam2table_m: np.ndarray) -> None:
        """Move the depth camera (OpenCV axes) to this pose in the table frame."""
        self.R_cam2table = np.asarray(R_cam2table, dtype=np.float64)
        self.t_cam2table_m = np.asarray(t_cam2table_m, dtype=np.float64)
        self.data.mocap_pos[self._camera_mount] = self.t_cam2table_m
        self.data.mocap_quat[self._camera_mount] = quat_wxyz_from_matrix(
            mujoco_camera_rotation(self.R_cam2table))

    def render(self, rgb: bool = False, full_masks: bool = True) -> SceneFrame:
        """Render depth, instance labels (and RGB) through the depth camera, with ground truth.

        ``full_masks=False`` skips the unoccluded silhouettes (then ``masks_full`` is empty,
        ``px_count_all`` zero, ``bbox_obj`` -1 and ``visible_fraction`` NaN): one render
        instead of one more per object.
        """
        renderer = self._prepare_renderer()
        depth = render_depth(renderer, self.data, self.camera, self._camera_id, self._option)
        geoms = self._geoms_seen(renderer)
        labels = self._geom_to_label[geoms]
        image = self._rgb() if rgb else None
        R, t = self._poses_in_camera()
        count = len(self.active)
        if full_masks:
            masks, px_all, boxes = self._full_silhouettes(R, t)
            fraction = self._visible_fraction(labels, px_all)
        else:
            masks = np.zeros((0, *self.camera.shape), dtype=bool)
            px_all, boxes = np.zeros(count, dtype=np.int64), np.full((count, 4), -1)
            fraction = np.full(count, np.nan)
        return SceneFrame(depth, labels, masks, px_all, boxes, fraction, R, t,
                          self.camera, self.R_cam2table.copy(), self.t_cam2table_m.copy(), image,
                          self._geom_is_gripper[geoms])

    def visible_fraction(self) -> np.ndarray:
        """(N,) float64 each scene object's visible fraction from the camera, as
        ``render().visible_fraction``, for the cost of one labels pass and a small window per
        object."""
        labels = self._geom_to_label[self._geoms_seen(self._prepare_renderer())]
        _, px_all, _ = self._full_silhouettes(*self._poses_in_camera())
        return self._visible_fraction(labels, px_all)

    def render_rgb(self) -> np.ndarray:
        """(H, W, 3) uint8 colour image through the depth camera."""
        self._update_view()
        return self._rgb()

    def __getstate__(self) -> dict:
        """For ``pickle``: everything but the GL contexts (a copy makes its own when it first
        renders) and the view option (rebuilt); the physics as MuJoCo's integration state and
        sleep state (:class:`PhysicsSnapshot`), since a pickled ``MjData`` of MuJoCo 4.2 drops
        its sleep state and fails its next step."""
        state = self._shareable()
        state["data"] = PhysicsSnapshot.of(self.model, self.data)
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        if isinstance(self.data, PhysicsSnapshot):
            self.data = self.data.restored(self.model)
        self.gripper.data = self.data
        self._option = view_option()
        self._renderer = self._rgb_renderer = self._mesh_renderer = None

    def __deepcopy__(self, memo: dict) -> ClutterScene:
        """``copy.deepcopy``: as :meth:`__getstate__`, but ``MjData`` copied whole (bit-exact:
        the copy continues exactly as the original)."""
        twin = ClutterScene.__new__(ClutterScene)
        memo[id(self)] = twin
        twin.__setstate__(copy.deepcopy(self._shareable(), memo))
        return twin

    def _shareable(self) -> dict:
        state = self.__dict__.copy()
        for name in ("_option", "_renderer", "_rgb_renderer", "_mesh_renderer"):
            state.pop(name)
        return state

    def close(self) -> None:
        """Free the GL contexts."""
        for renderer in (self._renderer, self._rgb_renderer):
            if renderer is not None:
                renderer.close()
        self._renderer = self._rgb_renderer = None
        if self._mesh_renderer is not None:
            self._mesh_renderer.close()
            self._mesh_renderer = None

    # ------------------------------------------------------------------ internals
    def _set_active(self, i: int, active: bool) -> None:
        m, body = self.model, self._bodies[i]
        m.geom_group[self._visual[i]] = 0 if active else _HIDDEN_GROUP
        flag = 1 if active else 0  # MuJoCo's broadphase also reads the per-body OR of its geoms
        m.geom_contype[self._collision[i]] = m.body_contype[body] = flag
        m.geom_conaffinity[self._collision[i]] = m.body_conaffinity[body] = flag
        m.body_gravcomp[body] = 0.0 if active else 1.0
        self._geom_to_label[self._visual[i]] = 0
        if active:
            self._geom_to_label[self._visual[i]] = self.active.index(i) + 1
        else:
            q = self._qpos[i]
            self.data.qpos[q : q + 3] = [5.0 + 0.5 * i, 5.0, _PARK_Z_M]
            self.data.qpos[q + 3 : q + 7] = [1.0, 0.0, 0.0, 0.0]

    def _off_table(self) -> np.ndarray:
        """(N,) bool: scene objects whose origin is below the table top or beyond its edge
        (beyond the tote's walls when there is one)."""
        _, t = self.object_poses()
        half = self.config.tote_half_m or self.model.geom("table_top").size[0]
        return (t[:, 2] < -0.02) | (np.abs(t[:, :2]) > half).any(axis=1)

    def _drop(self, rng: np.random.Generator, indices: list[int], above_all: bool = False
              ) -> None:
        """Random orientations; positions whose bounding spheres do not overlap (each other
        and, with ``above_all``, the scene objects already resting)."""
        cfg = self.config
        placed: list[tuple[np.ndarray, float]] = []
        if above_all:
            _, t = self.object_poses()
            placed = [(t[k], 0.5 * self.pool[i].diameter_m) for k, i in enumerate(self.active)
                      if i not in indices]
        rotations = random_rotations(rng, len(indices))
        for k, i in enumerate(indices):
            radius = 0.5 * self.pool[i].diameter_m
            floor = max((c[2] + r for c, r in placed), default=0.0) if above_all else 0.0
            for _ in range(1000):
                centre = np.array([*rng.uniform(-cfg.drop_spread_m, cfg.drop_spread_m, 2),
                                   floor + radius + 0.01 + rng.uniform(0.0, cfg.drop_height_m)])
                if all(np.linalg.norm(centre - c) > radius + r for c, r in placed):
                    break
            else:  # crowded: stack it above everything
                top = max(c[2] + r for c, r in placed)
                centre = np.array([*rng.uniform(-cfg.drop_spread_m, cfg.drop_spread_m, 2),
                                   top + radius + 0.01])
            placed.append((centre, radius))
            # The body origin is the mesh origin; put the bounding-box centre at ``centre``.
            offset = rotations[k] @ np.asarray(self.pool[i].mesh.bounds).mean(axis=0)
            q, v = self._qpos[i], self._qvel[i]
            self.data.qpos[q : q + 3] = centre - offset
            self.data.qpos[q + 3 : q + 7] = quat_wxyz_from_matrix(rotations[k])
            self.data.qvel[v : v + 6] = 0.0

    def _prepare_renderer(self) -> mujoco.Renderer:
        """The scene's depth and labels renderer, with the camera and kinematics up to date."""
        if self._renderer is None:
            self._renderer = measurement_renderer(self.model, self.camera.height,
                                                  self.camera.width)
        self._update_view()
        return self._renderer

    def _update_view(self) -> None:
        """Poses from qpos (rendering needs no more) and the camera's intrinsics and lights."""
        mujoco.mj_kinematics(self.model, self.data)
        configure_camera(self.model, self._camera_id, self.camera)
        mujoco.mj_camlight(self.model, self.data)

    def _geoms_seen(self, renderer: mujoco.Renderer) -> np.ndarray:
        """(H, W) the geom id seen at each pixel (``ngeom`` where none): index
        ``_geom_to_label`` for instance labels (k + 1 for scene object k, 0 elsewhere)."""
        renderer.enable_segmentation_rendering()
        renderer.update_scene(self.data, camera=self._camera_id, scene_option=self._option)
        geoms = renderer.render()[..., 0]
        renderer.disable_segmentation_rendering()
        return np.where(geoms < 0, self.model.ngeom, geoms)

    def _visible_fraction(self, labels: np.ndarray, px_count_all: np.ndarray) -> np.ndarray:
        visible = np.bincount(labels.ravel(), minlength=len(self.active) + 1)[1:]
        return np.minimum(visible / np.maximum(px_count_all, 1), 1.0)

    def _poses_in_camera(self) -> tuple[np.ndarray, np.ndarray]:
        """Scene objects' ``R_obj2cam`` (N, 3, 3) and ``t_obj2cam_m`` (N, 3)."""
        R_world, t_world = self.object_poses()
        R_t2c, t_t2c = self.R_cam2table.T, -self.R_cam2table.T @ self.t_cam2table_m
        return R_t2c @ R_world, t_world @ R_t2c.T + t_t2c

    def _rgb(self) -> np.ndarray:
        """(H, W, 3) uint8 through the camera :meth:`_update_view` configured."""
        if self._rgb_renderer is None:
            self._rgb_renderer = mujoco.Renderer(self.model, self.camera.height,
                                                 self.camera.width)
        renderer = self._rgb_renderer
        renderer.update_scene(self.data, camera=self._camera_id, scene_option=self._option)
        return renderer.render().copy()

    def _full_silhouettes(self, R: np.ndarray, t: np.ndarray
                          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unoccluded silhouettes (N, H, W) of the active objects at poses ``R``, ``t`` (camera
        frame), their whole pixel counts (N,) and BOP boxes (N, 4). Each object is rendered
        alone in a window around its projected convex hull, on the pixel grid of a canvas three
        times as wide and tall centred on the image (as BOP's ``calc_gt_info``), so that a part
        beyond the image border counts too; a window costs a fraction of a full image."""
        W, H = self.camera.width, self.camera.height
        corners, windows = [], []
        for k, index in enumerate(self.active):
            x0, y0, x1, y1 = self._silhouette_window(self._hull(index) @ R[k].T + t[k])
            corners.append((x0, y0))
            windows.append(replace(self.camera, width=_window_size(x1 - x0, 3 * W),
                                   height=_window_size(y1 - y0, 3 * H), cx=self.camera.cx - x0,
                                   cy=self.camera.cy - y0))
        depths = self._object_renderer().render_depth_each(windows, R, t, self.active)
        masks = np.zeros((len(self.active), H, W), dtype=bool)
        counts, boxes = [], []
        for k, ((x0, y0), depth) in enumerate(zip(corners, depths)):
            whole = depth[: 2 * H - y0, : 2 * W - x0] > 0  # the canvas ends at (2W, 2H)
            ix0, iy0 = max(x0, 0), max(y0, 0)  # the part of the window inside the image
            ix1, iy1 = max(ix0, min(x0 + whole.shape[1], W)), max(iy0, min(y0 + whole.shape[0], H))
            masks[k, iy0:iy1, ix0:ix1] = whole[iy0 - y0 : iy1 - y0, ix0 - x0 : ix1 - x0]
            counts.append(int(whole.sum()))
            boxes.append(bbox_xywh(whole, (-x0, -y0)))
        return masks, np.array(counts, dtype=np.int64), np.array(boxes).reshape(-1, 4)

    def _silhouette_window(self, points_cam: np.ndarray) -> tuple[int, int, int, int]:
        """Pixel box ``x0, y0, x1, y1`` (canvas grid: the image spans [0, W) × [0, H), the
        canvas [-W, 2W) × [-H, 2H)) holding the projection of ``points_cam`` (V, 3), padded by
        2 px; the whole canvas when a point is not in front of the near plane."""
        W, H = self.camera.width, self.camera.height
        z = points_cam[:, 2]
        if z.min() <= self.camera.znear_m:
            return -W, -H, 2 * W, 2 * H
        u = self.camera.fx * points_cam[:, 0] / z + self.camera.cx
        v = self.camera.fy * points_cam[:, 1] / z + self.camera.cy
        x0 = int(np.clip(np.floor(u.min()) - 2, -W, 2 * W - 1))
        y0 = int(np.clip(np.floor(v.min()) - 2, -H, 2 * H - 1))
        x1 = int(np.clip(np.ceil(u.max()) + 3, x0 + 1, 2 * W))
        y1 = int(np.clip(np.ceil(v.max()) + 3, y0 + 1, 2 * H))
        return x0, y0, x1, y1

    def _hull(self, index: int) -> np.ndarray:
        """Convex-hull vertices (V, 3) of pool object ``index`` in its frame (cached)."""
        if index not in self._hulls:
            self._hulls[index] = np.asarray(self.pool[index].mesh.convex_hull.vertices)
        return self._hulls[index]

    def _object_renderer(self) -> MeshRenderer:
        if self._mesh_renderer is None:
            self._mesh_renderer = MeshRenderer([o.mesh for o in self.pool], 3 * self.camera.width,
                                               3 * self.camera.height)
        return self._mesh_renderer


TOTE_WALL_M = 0.03  # thick enough that settling objects never sink through


def _add_tote(spec: mujoco.MjSpec, half_m: float, height_m: float) -> None:
    """Four walls standing on the table around its centre (the table top is the floor)."""
    tote = spec.worldbody.add_body(name="tote")
    out = half_m + TOTE_WALL_M / 2
    for k, (x, y, sx, sy) in enumerate([(out, 0, TOTE_WALL_M / 2, out + TOTE_WALL_M / 2),
                                        (-out, 0, TOTE_WALL_M / 2, out + TOTE_WALL_M / 2),
                                        (0, out, out + TOTE_WALL_M / 2, TOTE_WALL_M / 2),
                                        (0, -out, out + TOTE_WALL_M / 2, TOTE_WALL_M / 2)]):
        tote.add_geom(name=f"tote_wall{k}", type=mujoco.mjtGeom.mjGEOM_BOX,
                      size=[sx, sy, height_m / 2], pos=[x, y, height_m / 2],
                      rgba=[0.35, 0.45, 0.6, 1.0], contype=1, conaffinity=1, condim=4,
                      friction=[0.8, 0.02, 0.002])


def _window_size(pixels: int, cap: int) -> int:
    """A render window's side for ``pixels``: 64, 128, 256, 512 or ``cap`` (few sizes: one GL
    context each)."""
    for size in (64, 128, 256, 512):
        if pixels <= size <= cap:
            return size
    return cap


def posed_hull_points(mesh, R_obj2table: np.ndarray, t_obj2table_m: np.ndarray) -> np.ndarray:
    """Convex-hull vertices (V, 3) of ``mesh`` at a pose, in the table frame."""
    return np.asarray(mesh.convex_hull.vertices) @ np.asarray(R_obj2table).T + t_obj2table_m


def _model_digest(model: mujoco.MjModel) -> str:
    buffer = np.zeros(mujoco.mj_sizeModel(model), dtype=np.uint8)
    mujoco.mj_saveModel(model, None, buffer)
    return hashlib.sha256(buffer.tobytes()).hexdigest()


def _build_model(pool: Sequence[TabletopObject], camera: Camera, config: SceneConfig
                 ) -> mujoco.MjModel:
    """The tabletop asset, a tote when the config has one, and one free body per pool object
    (visual mesh + convex pieces)."""
    with resources.as_file(resources.files("envs") / "assets" / ASSET) as path:
        spec = mujoco.MjSpec.from_file(str(path))
    spec.visual.global_.offwidth = max(camera.width, 640)
    spec.visual.global_.offheight = max(camera.height, 480)
    if config.tote_half_m:
        _add_tote(spec, config.tote_half_m, config.tote_height_m)
    for i, obj in enumerate(pool):
        if not obj.collision_parts:
            raise ValueError(f"object {obj.name!r} has no collision pieces")
        body = spec.worldbody.add_body(name=f"object{i}", pos=[5.0 + 0.5 * i, 5.0, _PARK_Z_M])
        body.add_freejoint()
        visual = spec.add_mesh(name=f"object{i}_visual")
        visual.uservert = np.asarray(obj.mesh.vertices).ravel().tolist()
        visual.userface = np.asarray(obj.mesh.faces).ravel().tolist()
        visual.inertia = mujoco.mjtMeshInertia.mjMESH_INERTIA_SHELL
        body.add_geom(name=f"object{i}_visual", type=mujoco.mjtGeom.mjGEOM_MESH,
                      meshname=f"object{i}_visual", contype=0, conaffinity=0, density=0.0,
                      group=_HIDDEN_GROUP, rgba=palette_rgba(i))
        for j, part in enumerate(obj.collision_parts):
            piece = spec.add_mesh(name=f"object{i}_piece{j}")
            piece.uservert = np.asarray(part.vertices).ravel().tolist()
            body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"object{i}_piece{j}",
                          density=obj.density_kg_m3, group=_COLLISION_GROUP, contype=0,
                          conaffinity=0, condim=6, friction=[0.9, 0.005, 0.002])
    return spec.compile()


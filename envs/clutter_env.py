"""What the two tabletop pick environments share: the clutter scene, target choice,
observations, success, rewards and divergence handling.

Convention: table frame (metres, z up, top at z = 0). ``target_pose`` is the target's object
frame in the table frame: position (3) and quaternion (w, x, y, z). Success: the target is held
by both pads with its lowest point at least ``LIFT_SUCCESS_M`` above the table.
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

from envs.gripper import MAX_OPENING_M, narrowest_width, planar_outline
from envs.human_view import HumanWindow, check_window_system
from envs.scene import (
    CLUTTER_PRESETS,
    ClutterLevel,
    ClutterScene,
    SceneConfig,
    clutter_config,
    view_option,
)
from envs.scene_bank import SceneBank, check_bank_arguments
from ove6d.camera import Camera
from ove6d.objects.library import SPLITS, TabletopObject, make_object, per_family_for, split_keys
from ove6d.transforms import quat_wxyz_from_matrix

LIFT_SUCCESS_M = 0.10
REWARD_TYPES = ("sparse", "dense")


def default_camera() -> Camera:
    """The LINEMOD intrinsics at half resolution (320×240): observation images stay cheap."""
    K = Camera.linemod().K * np.array([[0.5], [0.5], [1.0]])
    return Camera.from_K(K, 320, 240)


def pose_vector(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The (7,) float32 ``target_pose`` layout of a pose: position (3) and quaternion wxyz."""
    return np.concatenate([t, quat_wxyz_from_matrix(R)]).astype(np.float32)


def object_pool(objects: str | Sequence[TabletopObject], per_family: int) -> list[TabletopObject]:
    """Procedural objects of a split (``per_family`` each) or the given objects."""
    if isinstance(objects, str):
        if objects not in SPLITS:
            raise ValueError(f"objects must be a split {SPLITS} or a list of objects, "
                             f"got {objects!r}")
        return [make_object(f, s) for f, s in split_keys(objects, per_family)]
    return list(objects)


class ClutterEnv(gym.Env):
    """Base class; subclasses define the action space and :meth:`step`.

    Args:
        render_mode: None, "human" (a window, redrawn at every reset and step: needs a
            display, :mod:`envs.human_view`), "rgb_array" (the depth camera's colour view,
            (H, W, 3) uint8) or "depth_array" (its z-depth, (H, W) float32 metres).
        objects: a split name ("train", "val", "test", "heldout") or a list of objects.
        pool_per_family: objects per family in a split's pool (default: 2, or more when the
            scenes need more objects).
        clutter: the clutter preset, ``light``, ``dense`` or ``bin``
            (:data:`envs.scene.CLUTTER_PRESETS`).
        scene_config: scene sampling instead of the preset's; its object counts bound the
            clutter.
        camera: the depth camera's intrinsics (default :func:`default_camera`).
        reward_type: "sparse" (1 on success) or "dense" (shaped, see :meth:`_reward`).
        image_observations: add depth, segmentation and the target's label to observations.
        target_min_visible: the target is drawn among graspable objects at least this visible,
            a fraction in (0, 1].
        scene_bank: 0 settles a fresh scene at every reset; N > 0 draws each reset's scene
            among N settled scenes kept on disk (:class:`~envs.scene_bank.SceneBank`, settled
            the first time they are drawn or by ``python -m envs.scene_bank``), with a fresh
            camera and target: resets in milliseconds instead of seconds.
        scene_bank_seed: the bank's seed (which N scenes).

    Raises:
        ValueError: a render mode, reward type or clutter preset not among the allowed ones,
            ``pool_per_family`` < 1, ``target_min_visible`` outside (0, 1] (NaN included),
            ``scene_bank`` outside 0 … 1,000,000, a negative ``scene_bank_seed``.
        TypeError: an argument of the wrong type (``scene_config`` not a :class:`SceneConfig`,
            ``camera`` not a :class:`~ove6d.camera.Camera`, a non-integer ``pool_per_family``,
            a non-bool ``image_observations``, a non-number ``target_min_visible``, a non-integer
            ``scene_bank`` or ``scene_bank_seed``).

    :meth:`step` before the first :meth:`reset` (or after a reset that raised) raises
    ``gymnasium.error.ResetNeeded``, as ``gym.make``'s order check does.
    """

    metadata = {"render_modes": ["human", "rgb_array", "depth_array"], "render_fps": 25}
    """``render_fps``: simulated frames per second of one step (subclasses set theirs)."""

    def __init__(self, render_mode: str | None = None,
                 objects: str | Sequence[TabletopObject] = "test",
                 pool_per_family: int | None = None, clutter: ClutterLevel = "light",
                 scene_config: SceneConfig | None = None, camera: Camera | None = None,
                 reward_type: str = "sparse", image_observations: bool = False,
                 target_min_visible: float = 0.3, scene_bank: int = 0,
                 scene_bank_seed: int = 0) -> None:
        _check_arguments(self.metadata["render_modes"], render_mode, pool_per_family, clutter,
                         scene_config, camera, reward_type, image_observations,
                         target_min_visible)
        check_bank_arguments(scene_bank, scene_bank_seed, off_allowed=True)
        if render_mode == "human":
            check_window_system()
        self.render_mode = render_mode
        self._window: HumanWindow | None = None
        self.reward_type = reward_type
        self.image_observations = image_observations
        self.target_min_visible = target_min_visible
        scene_config = scene_config or clutter_config(clutter)
        pool_per_family = per_family_for(objects if isinstance(objects, str) else "test",
                                         scene_config.objects_max, pool_per_family or 0)
        self.scene = ClutterScene(object_pool(objects, pool_per_family), scene_config,
                                  camera or default_camera())
        self.bank = SceneBank(self.scene, scene_bank, scene_bank_seed) if scene_bank else None
        self.gripper = self.scene.gripper
        self.observation_space = self._observation_space()
        self.target = 0
        self._target_geoms: set[int] = set()
        self._is_object_geom = np.zeros(self.scene.model.ngeom, dtype=bool)
        self._reset_info: dict = {}
        self._needs_reset = True  # until a reset has succeeded

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._needs_reset = True
        for _ in range(20):
            settle_steps = self._new_scene()
            visible_fraction = self.scene.visible_fraction()
            candidates = [k for k in range(len(self.scene.active))
                          if visible_fraction[k] >= self.target_min_visible
                          and self._graspable(k)]
            if candidates:
                break
        else:
            raise RuntimeError(f"no object narrower than the gripper's opening and at least "
                               f"{self.target_min_visible:.0%} visible (target_min_visible) in 20 "
                               f"scenes; lower target_min_visible or check the object pool")
        self.target = int(candidates[self.np_random.integers(len(candidates))])
        self._target_geoms = self.scene.object_geoms(self.target)
        self._is_object_geom[:] = False
        for k in range(len(self.scene.active)):
            self._is_object_geom[list(self.scene.object_geoms(k))] = True
        self._reset_info = {"settle_steps": settle_steps, "visible_fraction": visible_fraction}
        self._start_episode()
        self._needs_reset = False
        if self.render_mode == "human":
            self.render()
        return self._observation(None), self._info(diverged=None)

    def render(self) -> np.ndarray | None:
        if self.render_mode == "human":
            if self._window is None:
                self._window = HumanWindow(self.scene.model, view_option())
            self._window.show(self.scene.data)
            return None
        if self.render_mode == "rgb_array":
            return self.scene.render_rgb()
        if self.render_mode == "depth_array":
            return self.scene.render(full_masks=False).depth_m.astype(np.float32)
        return None

    def close(self) -> None:
        if self._window is not None:
            self._window.close()
            self._window = None
        self.scene.close()

    def __getstate__(self) -> dict:
        """Without the window (a copy opens its own when it renders)."""
        return {**self.__dict__, "_window": None}

    def _new_scene(self) -> int:
        """A settled scene and a camera pose drawn from ``np_random`` (from the bank when there
        is one); returns the settle steps it took."""
        if self.bank is None:
            return self.scene.reset(self.np_random)
        settled = self.bank.get(int(self.np_random.integers(self.bank.size)))
        steps = self.scene.restore(settled)
        self.scene.place_camera(*self.scene.sample_camera(self.np_random))
        return steps

    # ------------------------------------------------------------------ helpers for subclasses
    @property
    def target_object(self) -> TabletopObject:
        return self.scene.objects[self.target]

    def gripper_touches_objects(self) -> bool:
        """Whether the gripper touches any scene object now (the table does not count): the
        contact a wrist force/torque sensor or tactile fingers report, never which object or
        how it moved. A perception wrapper reads it to know when the scene may have changed
        (:class:`envs.wrappers.PoseEstimationWrapper`'s ``when="on_change"``)."""
        return self.gripper.in_contact(self._is_object_geom)

    def _start_episode(self) -> None:
        """Per-mode set-up once the scene and target are drawn. The default does nothing."""

    def _check_action(self, action: np.ndarray) -> np.ndarray:
        """The action as float64, clipped to [-1, 1], once the env has been reset (every
        :meth:`step` starts here).

        Raises:
            gymnasium.error.ResetNeeded: no successful :meth:`reset` yet.
            ValueError: a wrongly shaped action, or one with NaN or inf.
        """
        if self._needs_reset:
            raise ResetNeeded(f"{type(self).__name__}.step() called before reset(): call "
                              f"reset() first (again after a reset that raised)")
        action = np.asarray(action, dtype=np.float64)
        if action.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {action.shape}")
        if not np.isfinite(action).all():
            raise ValueError(f"action contains NaN or inf: {action}")
        return np.clip(action, -1.0, 1.0)

    def _simulate(self, run) -> str | None:
        """Call ``run()`` (which steps the physics); on divergence restore the state from before
        and return why, else None."""
        d = self.scene.data
        saved = [x.copy() for x in (d.qpos, d.qvel, d.act, d.ctrl, d.mocap_pos, d.mocap_quat)]
        run()
        reason = self.scene.diverged()
        if reason is not None:
            d.qpos[:], d.qvel[:], d.act[:], d.ctrl[:], d.mocap_pos[:], d.mocap_quat[:] = saved
            mujoco.mj_forward(self.scene.model, d)
        return reason

    def _transition(self, diverged: str | None, terminated: bool):
        frame = self.scene.render(full_masks=False) if self.image_observations else None
        parts = self._reward_parts()
        reward = 0.0 if diverged else (parts["success"] if self.reward_type == "sparse"
                                       else sum(parts.values()))
        info = self._info(diverged, parts)
        if self.render_mode == "human":
            self.render()
        return self._observation(frame), float(reward), terminated, diverged is not None, info

    # ------------------------------------------------------------------ internals
    def _observation_space(self) -> spaces.Dict:
        """Finite bounds: positions within the workspace the divergence check enforces (an
        object beyond it ends the episode), unit quaternions, depth up to the far plane."""
        half = self.scene.config.workspace_half_m
        low_z, high_z = float(self.scene.model.geom("floor").pos[2]) - 0.1, 2.0
        position_low, position_high = [-half, -half, low_z], [half, half, high_z]
        gripper = spaces.Box(np.array([*position_low, -1, -1, 0, 0, 0], dtype=np.float32),
                             np.array([*position_high, 1, 1, MAX_OPENING_M + 0.01, 1, 1],
                                      dtype=np.float32))
        pose = spaces.Box(np.array([*position_low, -1, -1, -1, -1], dtype=np.float32),
                          np.array([*position_high, 1, 1, 1, 1], dtype=np.float32))
        fields = {"gripper": gripper, "target_pose": pose,
                  "target_size": spaces.Box(0.0, 2 * half, shape=(3,), dtype=np.float32)}
        if self.image_observations:
            shape = self.scene.camera.shape
            top = self.scene.config.objects_max
            fields.update(depth=spaces.Box(0.0, self.scene.camera.zfar_m, shape=shape,
                                           dtype=np.float32),
                          segmentation=spaces.Box(0, top, shape=shape, dtype=np.int32),
                          target_label=spaces.Box(1, top, shape=(1,), dtype=np.int32))
        return spaces.Dict(fields)

    def _observation(self, frame) -> dict:
        R, t = self.scene.object_poses()
        k = self.target
        obs = {"gripper": self.gripper.state(self._target_geoms),
               "target_pose": pose_vector(R[k], t[k]),
               "target_size": np.asarray(self.target_object.extents_m, dtype=np.float32)}
        if self.image_observations:
            frame = self.scene.render(full_masks=False) if frame is None else frame
            obs.update(depth=frame.depth_m.astype(np.float32),
                       segmentation=frame.labels.astype(np.int32),
                       target_label=np.array([k + 1], dtype=np.int32))
        return obs

    def _graspable(self, k: int) -> bool:
        width, _, _ = narrowest_width(planar_outline(self.scene.hull_points(k)[:, :2]))
        return width <= MAX_OPENING_M - 0.01

    def _reward_parts(self) -> dict:
        """Dense terms: ``reach`` −distance from the pad centre to the target's centre,
        ``grasp`` 1 when both pads touch it, ``lift`` its height gain up to the success
        height (0-1, only while grasped), ``success`` 1 on success."""
        points = self.scene.hull_points(self.target)
        centre = (points.min(axis=0) + points.max(axis=0)) / 2
        grasp = float(all(self.gripper.touching(self._target_geoms)))
        lift = float(np.clip(points[:, 2].min() / LIFT_SUCCESS_M, 0.0, 1.0)) * grasp
        return {"reach": -float(np.linalg.norm(self.gripper.pad_centre() - centre)),
                "grasp": grasp, "lift": lift, "success": float(lift >= 1.0)}

    def _info(self, diverged: str | None, parts: dict | None = None) -> dict:
        """Per-object arrays have ``scene_config.objects_max`` rows whatever the scene holds
        (zeros beyond ``object_count``: NaN would make equal infos compare unequal), so
        vector envs can stack infos."""
        parts = parts or self._reward_parts()
        R, t = self.scene.object_poses()
        rows = self.scene.config.objects_max
        return {"is_success": bool(parts["success"]), "reward_parts": parts,
                "diverged": diverged is not None, "divergence": diverged,
                "target_index": self.target, "target_name": self.target_object.name,
                "object_count": len(self.scene.objects),
                "object_names": [o.name for o in self.scene.objects],
                "R_obj2table": _padded(R, rows), "t_obj2table_m": _padded(t, rows),
                "settle_steps": self._reset_info["settle_steps"],
                "visible_fraction": _padded(self._reset_info["visible_fraction"], rows)}


def _check_arguments(render_modes: list[str], render_mode, pool_per_family, clutter,
                     scene_config, camera, reward_type, image_observations,
                     target_min_visible) -> None:
    """Refuse constructor arguments a scene cannot be built or a target drawn from, before
    any work (see :class:`ClutterEnv`'s Raises)."""
    if render_mode is not None and not (isinstance(render_mode, str)
                                        and render_mode in render_modes):
        raise ValueError(f"render_mode must be None or one of {render_modes}, got "
                         f"{render_mode!r}")
    if not (isinstance(reward_type, str) and reward_type in REWARD_TYPES):
        raise ValueError(f"reward_type must be one of {REWARD_TYPES}, got {reward_type!r}")
    if not (isinstance(clutter, str) and clutter in CLUTTER_PRESETS):
        raise ValueError(f"clutter must be one of {tuple(CLUTTER_PRESETS)}, got {clutter!r}")
    if pool_per_family is not None:
        if isinstance(pool_per_family, bool) or not isinstance(pool_per_family, numbers.Integral):
            raise TypeError(f"pool_per_family must be None or an int, got {pool_per_family!r}")
        if pool_per_family < 1:
            raise ValueError(f"pool_per_family must be >= 1 (None: the default), got "
                             f"{pool_per_family!r}")
    if scene_config is not None and not isinstance(scene_config, SceneConfig):
        raise TypeError(f"scene_config must be None or a SceneConfig, got "
                        f"{type(scene_config).__name__}")
    if camera is not None and not isinstance(camera, Camera):
        raise TypeError(f"camera must be None or a Camera, got {type(camera).__name__}")
    if not isinstance(image_observations, (bool, np.bool_)):
        raise TypeError(f"image_observations must be a bool, got {image_observations!r}")
    if isinstance(target_min_visible, (bool, np.bool_)) or not isinstance(target_min_visible,
                                                                          numbers.Real):
        raise TypeError(f"target_min_visible must be a number in (0, 1], got "
                        f"{target_min_visible!r}")
    if not 0.0 < target_min_visible <= 1.0:  # NaN fails too
        raise ValueError(f"target_min_visible must lie in (0, 1] (a visible fraction), got "
                         f"{target_min_visible!r}")


def _padded(values: np.ndarray, rows: int) -> np.ndarray:
    """``values`` (N, ...) float64 with zero rows appended up to ``rows``."""
    out = np.zeros((rows, *np.shape(values)[1:]))
    out[: len(values)] = values
    return out

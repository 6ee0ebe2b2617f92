"""Observation wrapper that puts perception between the simulator and the policy: the env's
depth camera is rendered, the OVE6D estimator finds the target from the depth image and a mask,
and the estimate replaces the ground-truth ``target_pose`` in the observation. The mask is the
simulator's visible mask (maybe degraded) or, with ``masks="predicted"``, the instance of the
segmenter's (:mod:`ove6d.segmentation`) that OVE6D's verification picks for the target
(:mod:`ove6d.identification`; the target alone competes for the instances, or every scene
object with ``estimate_all``): no simulator id reaches the policy.

Convention: poses in observations are the target's object frame in the table frame (metres,
position + quaternion w, x, y, z), as in :mod:`envs.clutter_env`; the estimator works in the
camera frame and the wrapper converts with the camera's (known) pose on the table.

Added observation entries: ``pose_valid`` (1,) 1 when ``target_pose`` holds an estimate the
estimator stands behind (status "ok"), 0 when estimation failed or was "low_confidence" (then
``target_pose`` is zeros with the identity quaternion, never a stale or NaN pose);
``pose_age_steps`` (1,) env steps since the pose was estimated (poses go stale as the
object moves). ``info["pose_estimate"]`` has the status, score and errors against the current
ground truth of the pose in the observation, and ``time_ms`` in the reset or step that
estimated it; with ``masks="predicted"``, ``tracked``: whether the target's instance was the one
its last valid pose in the episode still explained (``track``) rather than identified afresh.

Rendering: with ``render_mode="rgb_array"`` the frames (Gymnasium's ``RecordVideo`` records
them) carry the target's outline at its true pose now (green) and at the pose in the
observation (magenta, when valid), and the estimate's status.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Literal

import cv2
import gymnasium as gym
import numpy as np
from gymnasium import spaces

from envs.clutter_env import pose_vector
from envs.masks import MaskLevel, degrade_mask
from envs.scene import SceneFrame
from envs.sensor import DepthNoiseLevel, apply_depth_noise
from ove6d.cache import resolve_codebook_dir
from ove6d.codebook_db import CodebookDatabase
from ove6d.config import check_fields
from ove6d.estimator import EstimatorConfig, PoseEstimate, PoseEstimator
from ove6d.identification import identify
from ove6d.mesh import ObjectModel
from ove6d.metrics import add_or_adds_error, rotation_error, translation_error
from ove6d.network import OVE6DNet
from ove6d.pretrained import DEFAULT_WEIGHTS, load_network, weights_path
from ove6d.segmentation.segmenter import DEFAULT_SEGMENTER, InstanceSegmenter
from ove6d.transforms import matrix_from_quat_wxyz
from ove6d.visualize import ESTIMATE_COLOR, TRUE_COLOR, draw_outline, silhouette

PoseSource = Literal["estimate", "ground_truth"]
MaskSource = Literal[MaskLevel, "predicted"]
When = Literal["reset", "every_k", "on_change", "on_demand"]
INVALID_POSE = np.array([0, 0, 0, 1, 0, 0, 0], dtype=np.float32)
MAX_POSE_AGE_STEPS = 1e6
"""Observation bound of ``pose_age_steps`` (episodes are far shorter)."""


@dataclass(frozen=True)
class PoseEstimationConfig:
    """What the wrapper perceives and when (defaults: GT visible masks, clean depth, estimate
    once per episode, ICP after selection)."""

    pose_source: PoseSource = field(default="estimate", metadata={
        "help": "estimate (OVE6D) or ground_truth (same observation layout, for comparison)"})
    masks: MaskSource = field(default="gt", metadata={
        "help": "the simulator's visible masks at a degradation level, or predicted: the "
                "segmenter's instances from the depth image, the target's found by OVE6D's "
                "verification (ove6d.identification)"})
    segmenter: str = field(default=DEFAULT_SEGMENTER, metadata={
        "help": "with masks=predicted: segmenter weights, shipped name or file"})
    track: bool = field(default=False, metadata={
        "help": "with masks=predicted, a re-estimate within an episode keeps the instances "
                "an object's last valid pose still explains where its pose there agrees, and "
                "looks only near that pose otherwise (ove6d.identification.tracked): a third "
                "of the wrong poses, half of the right ones (docs/perception-in-the-loop.md); "
                "off: every estimate identifies afresh"})
    depth_noise: DepthNoiseLevel = field(default="none", metadata={"help": "depth noise level"})
    when: When = field(default="reset", metadata={
        "help": "estimate at reset only; every k steps; on change: at most every k steps, "
                "and only after the gripper touched an object since the last estimate (what "
                "a wrist force/torque sensor tells; nothing else moves the objects once they "
                "have settled); or on demand (request_estimate())"})
    every_k_steps: int = field(default=10, metadata={
        "help": "period when when=every_k, shortest period when when=on_change"})
    views: int = field(default=4000, metadata={"help": "codebook viewpoints N"})
    weights: str = field(default=DEFAULT_WEIGHTS, metadata={"help": "shipped name or file"})
    db_dir: str = field(default="", metadata={
        "help": "codebook database (default: the user cache, one folder per N)"})
    estimate_all: bool = field(default=False, metadata={
        "help": "also estimate every visible object (into info['all_pose_estimates'])"})
    estimator: EstimatorConfig = field(default_factory=lambda: EstimatorConfig(icp="after"))
    """The cascade's settings (ICP after selection by default; target masks with fewer than
    ``estimator.min_mask_pixels`` pixels are refused: pose_valid 0)."""

    def __post_init__(self) -> None:
        check_fields(self)
        if self.every_k_steps < 1:
            raise ValueError(f"every_k_steps must be >= 1, got {self.every_k_steps}")
        if self.views < 1:
            raise ValueError(f"views must be >= 1, got {self.views}")


class PoseEstimationWrapper(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Replace the target's ground-truth pose in a ``ClutterEnv`` observation by an estimate.

    Codebooks of every object in the env's pool are built once (or found in the shared cache)
    when the wrapper is created. The perceived frame (noisy depth, the mask used for the
    target) stays available as ``frame`` / ``target_mask`` for planners that need the point
    cloud (see :func:`observed_points_table`), and ``scene_poses`` maps scene object indices to
    the (R_obj2table, t_obj2table_m) it knows: every object's with ground truth, the valid
    estimates otherwise (the target's, and with ``estimate_all`` every visible object's).
    """

    def __init__(self, env: gym.Env, config: PoseEstimationConfig | None = None,
                 progress: bool = False) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, config=config, progress=progress)
        gym.Wrapper.__init__(self, env)
        self.config = config or PoseEstimationConfig()
        self._config_json = json.dumps(asdict(self.config))  # a fresh copy in every info
        base = env.unwrapped
        if not hasattr(base, "scene") or "target_pose" not in base.observation_space.spaces:
            raise TypeError("PoseEstimationWrapper needs an OVE6D clutter env "
                            f"(OVE6D/ClutterGrasp-v0 or OVE6D/ClutterPick-v0), got {base!r}")
        self.observation_space = spaces.Dict({
            **env.observation_space.spaces,
            "pose_valid": spaces.Box(0.0, 1.0, shape=(1,), dtype=np.float32),
            "pose_age_steps": spaces.Box(0.0, MAX_POSE_AGE_STEPS, shape=(1,), dtype=np.float32)})
        self._build_perception(progress)
        self._rng = np.random.default_rng()
        self._requested = False
        self._touched = False  # the gripper touched an object since the last estimate
        self._errors: tuple[bytes, dict] = (b"", {})  # the pose errors' key and values
        self._pose = INVALID_POSE.copy()
        self._age = 0
        self._estimate_info: dict = {}
        self.frame: SceneFrame | None = None
        self.target_mask: np.ndarray | None = None
        self.scene_poses: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._last_valid: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # the priors to track

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        observation, info = self.env.reset(seed=seed, options=options)
        if seed is not None:  # perception noise: its own stream, seeded with the episode
            self._rng = np.random.default_rng([seed, 0x6D])
        self._last_valid = {}  # priors come from this episode only
        self._perceive()
        return self._observation(observation), self._info(info)

    def step(self, action):
        observation, reward, terminated, truncated, info = self.env.step(action)
        self._age += 1
        when, period = self.config.when, self.config.every_k_steps
        if when == "on_change":
            self._touched |= self.env.unwrapped.gripper_touches_objects()
        due = ((when == "every_k" and self._age >= period)
               or (when == "on_change" and self._touched and self._age >= period)
               or (when == "on_demand" and self._requested))
        if due and not (terminated or truncated):
            self._perceive()
        return self._observation(observation), reward, terminated, truncated, self._info(info)

    def render(self):
        """The env's frame; an ``rgb_array`` frame with the target's true outline (green), the
        outline of the pose in the observation (magenta, when valid) and the estimate's
        status (see the module docstring)."""
        image = self.env.render()
        if self.render_mode != "rgb_array" or image is None or self.frame is None:
            return image
        image = np.ascontiguousarray(image).copy()
        base, frame = self.env.unwrapped, self.frame
        mesh = base.target_object.mesh
        R, t = base.scene.object_poses()
        poses = [(R[base.target], t[base.target], TRUE_COLOR, 2)]
        if self._valid():
            poses.append((matrix_from_quat_wxyz(self._pose[3:].astype(np.float64)),
                          self._pose[:3].astype(np.float64), ESTIMATE_COLOR, 1))
        for R_obj, t_obj, color, thickness in poses:
            draw_outline(image, silhouette(mesh.vertices, mesh.faces,
                                           *self._to_camera(R_obj, t_obj), frame.camera),
                         color, thickness)
        for row, (text, color) in enumerate((
                (f"perceived: {self._estimate_info.get('status', '')}, {self._age} steps old",
                 ESTIMATE_COLOR), ("true", TRUE_COLOR))):
            cv2.putText(image, text, (6, 16 + 16 * row), cv2.FONT_HERSHEY_SIMPLEX, 0.45, color, 1,
                        cv2.LINE_AA)
        return image

    def request_estimate(self) -> None:
        """Estimate again at the next step (``when="on_demand"``)."""
        if self.config.when != "on_demand":
            raise ValueError(f"request_estimate needs when='on_demand', the wrapper has "
                             f"when={self.config.when!r}")
        self._requested = True

    def close(self) -> None:
        if self._estimator is not None:
            self._estimator.close()
        super().close()

    def __getstate__(self) -> dict:
        """Everything but the estimator and segmenter, which a copy builds again from the
        config (the codebooks from the database on disk): ``pickle`` and ``copy.deepcopy``
        give a wrapper that continues the episode."""
        state = self.__dict__.copy()
        state.pop("_estimator")
        state.pop("_segmenter")
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._build_perception(progress=False)

    # ------------------------------------------------------------------ internals
    def _build_perception(self, progress: bool) -> None:
        """The estimator (and, for predicted masks, the segmenter) the config asks for."""
        self._estimator: PoseEstimator | None = None
        self._segmenter: InstanceSegmenter | None = None
        if self.config.pose_source != "estimate":
            return
        if self.config.masks == "predicted":
            self._segmenter = InstanceSegmenter(self.config.segmenter)
        pool = self.env.unwrapped.scene.pool
        network, database = ensure_codebooks(pool, self.config, progress)
        self._estimator = PoseEstimator(network, database, self.config.estimator)
        self._estimator.prepare([obj.name for obj in pool])  # no cold first call

    def _perceive(self) -> None:
        """Render, corrupt as configured, estimate the target (and maybe all objects)."""
        base = self.env.unwrapped
        frame = base.scene.render(full_masks=False)
        depth = apply_depth_noise(frame.depth_m, frame.camera, self.config.depth_noise, self._rng)
        k = base.target
        ids = list(range(len(base.scene.active))) if self.config.estimate_all else [k]
        self.frame = replace(frame, depth_m=depth)
        self._requested, self._touched, self._age = False, False, 0
        if self._segmenter is not None:
            self._perceive_predicted(ids)
            return
        level = "gt" if self.config.masks == "predicted" else self.config.masks  # GT poses
        masks = {i: degrade_mask(frame.mask_visible(i), level, self._rng) for i in ids}
        self.target_mask = masks[k]
        if self._estimator is None:  # ground truth through the same layout
            R, t = base.scene.object_poses()
            self._pose = pose_vector(R[k], t[k])
            self._estimate_info = {"status": "ground_truth", "score": 1.0, "time_ms": 0.0}
            self.scene_poses = {i: (R[i], t[i]) for i in range(len(t))}
            return
        results = self._estimator.estimate(depth, frame.camera,
                                           [(base.scene.objects[i].name, masks[i]) for i in ids])
        self._keep_estimates(dict(zip(ids, results)))

    def _perceive_predicted(self, ids: list[int]) -> None:
        """Masks from the segmenter; which instance is which object, by verification, an
        object's last valid pose in the episode its prior with ``track``. The gripper's own
        pixels are no readings first (self-filtering: a robot knows where its body is), so
        that a gripper near the target is neither an instance nor part of one."""
        base, frame = self.env.unwrapped, self.frame
        depth = np.where(frame.gripper_mask, 0.0, frame.depth_m).astype(np.float32)
        labels = self._segmenter.segment(depth, frame.camera).labels
        names = [base.scene.objects[i].name for i in ids]
        priors = [PoseEstimate(name, "ok", *self._to_camera(*self._last_valid[i]))
                  if self.config.track and i in self._last_valid else None
                  for i, name in zip(ids, names)]
        found = identify(self._estimator, depth, frame.camera, labels, names, priors=priors)
        chosen = dict(zip(ids, found))
        target = chosen[base.target]
        self.target_mask = target.mask(labels)
        self._keep_estimates({i: a.estimate for i, a in chosen.items()})
        self._estimate_info["tracked"] = target.tracked

    def _keep_estimates(self, estimates: dict[int, PoseEstimate]) -> None:
        """The target's pose for the observation, every valid pose for ``scene_poses``."""
        base = self.env.unwrapped
        target = estimates[base.target]
        self._pose = pose_vector(*self._to_table(target)) if target.ok else INVALID_POSE.copy()
        self._estimate_info = {"status": target.status, "score": float(target.score),
                               "time_ms": float(target.timings_ms.get("total", 0.0))}
        self.scene_poses = {i: self._to_table(r) for i, r in estimates.items() if r.ok}
        self._last_valid.update(self.scene_poses)
        if self.config.estimate_all:
            self._estimate_info["all"] = {
                base.scene.objects[i].name: {"status": r.status, "score": float(r.score),
                                             "pose": pose_vector(*self._to_table(r)).tolist() if r.ok
                                             else None}
                for i, r in estimates.items()}

    def _to_table(self, estimate: PoseEstimate) -> tuple[np.ndarray, np.ndarray]:
        """An estimate's (R_obj2table, t_obj2table_m)."""
        R_c2t, t_c2t = self.frame.R_cam2table, self.frame.t_cam2table_m
        return R_c2t @ estimate.R_obj2cam, R_c2t @ estimate.t_obj2cam_m + t_c2t

    def _to_camera(self, R_obj2table: np.ndarray, t_obj2table_m: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
        """A table-frame pose's (R_obj2cam, t_obj2cam_m) in the perceived frame's camera (the
        inverse of :meth:`_to_table`)."""
        R_t2c = self.frame.R_cam2table.T
        return R_t2c @ R_obj2table, R_t2c @ (t_obj2table_m - self.frame.t_cam2table_m)

    def _valid(self) -> bool:
        return self._estimate_info.get("status") in ("ok", "ground_truth")

    def _observation(self, observation: dict) -> dict:
        return {**observation, "target_pose": self._pose.copy(),
                "pose_valid": np.array([float(self._valid())], dtype=np.float32),
                "pose_age_steps": np.array([float(self._age)], dtype=np.float32)}

    def _pose_errors(self, R_gt: np.ndarray, t_gt: np.ndarray) -> dict:
        """ADD(-S), its correctness, translation and rotation errors of the observation's pose
        against the target's true pose; computed again only when either changed (a target at
        rest keeps its pose bit for bit, and ADD-S costs ~1.5 ms a step)."""
        obj = self.env.unwrapped.target_object
        key = (obj.name.encode() + self._pose.tobytes() + np.asarray(R_gt).tobytes()
               + np.asarray(t_gt).tobytes())
        if key != self._errors[0]:
            R = matrix_from_quat_wxyz(self._pose[3:].astype(np.float64))
            t = self._pose[:3].astype(np.float64)
            add = add_or_adds_error(R, t, R_gt, t_gt, obj.mesh.vertices, obj.symmetry)
            self._errors = (key, {
                "add_m": add, "add_correct": bool(add <= 0.1 * obj.diameter_m),
                "translation_error_m": translation_error(t, t_gt),
                "rotation_error_deg": float(np.rad2deg(rotation_error(R, R_gt, obj.symmetry)))})
        return dict(self._errors[1])

    def _info(self, info: dict) -> dict:
        """The estimate's status, score and time, and its errors against the current truth."""
        hide = {"all"} if self._age == 0 else {"all", "time_ms"}  # time: where it was spent
        estimate = {**{k: v for k, v in self._estimate_info.items() if k not in hide},
                    "valid": self._valid(), "age_steps": self._age,
                    "config": json.loads(self._config_json)}
        if estimate["valid"]:
            k = self.env.unwrapped.target
            estimate.update(self._pose_errors(info["R_obj2table"][k], info["t_obj2table_m"][k]))
        info = {**info, "pose_estimate": estimate}
        if "all" in self._estimate_info:
            info["all_pose_estimates"] = self._estimate_info["all"]
        return info


def ensure_codebooks(objects: Sequence[ObjectModel], config: PoseEstimationConfig,
                     progress: bool = False) -> tuple[OVE6DNet, CodebookDatabase]:
    """Build the missing codebooks of ``objects`` into ``config.db_dir`` (call it once before
    starting several envs in parallel, so that they do not build the same codebook twice)."""
    network = load_network(weights_path(config.weights))
    database = CodebookDatabase(resolve_codebook_dir(config.db_dir, config.views))
    for obj in objects:
        database.ensure(network, obj, config.views, progress=progress)
    return network, database


def observed_points_table(frame: SceneFrame, pixels: np.ndarray | None = None,
                          min_height_m: float = 0.005, stride: int = 2) -> np.ndarray:
    """Depth points (P, 3) above the table, table frame: the scene as the camera sees it.

    Args:
        pixels: (H, W) bool pixels to use (default all), e.g. a target mask or its complement.
        min_height_m: points at most this high count as the table.
        stride: take every ``stride``-th pixel in each direction.
    """
    keep = np.zeros(frame.camera.shape, dtype=bool)
    keep[::stride, ::stride] = True
    if pixels is not None:
        keep &= np.asarray(pixels, dtype=bool)
    points = frame.camera.backproject(frame.depth_m, keep) @ frame.R_cam2table.T
    points += frame.t_cam2table_m
    return points[points[:, 2] > min_height_m]

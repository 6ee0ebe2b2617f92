"""The OVE6D cascade: pose of known-mesh objects from one depth image and their masks.

Per target (an object id and its mask): preprocess the masked depth (median depth, mask
centroid, ``t_init``, zoomed crop) → encode → top-K viewpoint retrieval from the object's
codebook → in-plane regression for all K in one batch → verification, keep top-P → location
refinement by rendering each hypothesis at ``[R_p | t_init]`` (``t_p = 2·t_init − t_syn``) →
selection by the depth outlier ratio at ``0.1·diameter`` → optional point-to-plane ICP
(Open3D), on every hypothesis before selection or on the winner after it. When none of the P
fits (best outlier ratio above ``more_above_ratio``: typically a heavily occluded target whose
crop misleads verification), ICP after selection starts from several poses,
``icp_per_round`` at a time until one fits (a small visible patch fits several rotations; ICP
tells them apart): the ``icp_ppf_poses`` poses point-pair features (:mod:`ove6d.ppf`) find
for the target's points (``icp_ppf_start``), then the P. Where that search ends above
``accept_ratio`` (no fit), or without the PPF start, the next hypotheses of the
verification ranking, up to ``top_p_more``, are refined and scored too and ICP starts from
the best ``icp_starts`` of them; without ICP those extra hypotheses are the only search.

Convention: poses are object-to-camera, OpenCV camera axes (x right, y down, z forward),
metres. Depth is z-depth in metres; 0, NaN and inf mean "no reading". The outlier ratio is
visibility-aware: a rendered pixel where the scene is nearer than the hypothesis and outside
the mask is an occlusion, not evidence against it; a rendered pixel where the scene is *behind*
the hypothesis, and a mask pixel the hypothesis does not cover, are outliers; a mask pixel
without a depth reading counts neither way.
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Literal, get_args

import numpy as np
import torch

from ove6d.camera import Camera, crop_image, uncrop_image
from ove6d.codebook import Codebook, dequantize_crops, verify_deferred
from ove6d.codebook_db import CodebookDatabase
from ove6d.config import check_fields, check_range
from ove6d.descriptors import histogram_descriptor
from ove6d.devices import module_device, to_numpy
from ove6d.inplane import alignment_scores, search_inplane
from ove6d.mesh import surface_samples
from ove6d.network import (
    OVE6DNet,
    angle_to_cos_sin,
    cos_sin_to_angle,
    for_inference,
    rotate_images,
)
from ove6d.ppf import PpfModel, build_ppf_model, ppf_poses_of_points
from ove6d.preprocess import Crop, initial_location, preprocess
from ove6d.registration import import_open3d, refine_object_pose
from ove6d.render import MeshRenderer
from ove6d.transforms import inplane_rotation

IcpMode = Literal["off", "before", "after"]
RetrievalMode = Literal["learned", "histogram"]
VerificationMode = Literal["depth", "network"]
LocationMode = Literal["paper", "occlusion-aware"]
ICP_MODES: tuple[str, ...] = get_args(IcpMode)
MIN_INPLANE_STEP_DEG = 0.5
MIN_SCORE = 0.8
"""Default ``min_score``: calibrated on the dense bench (docs/reliability.md: "When the answer
is ok")."""
STAGES = ("preprocess", "encode", "retrieve", "inplane", "verify", "refine", "select", "icp")


@dataclass(frozen=True)
class EstimatorConfig:
    """Cascade settings; the defaults are the paper's (K=50, P=5, no ICP) but for the location
    refinement, occlusion-aware by default (``location="paper"`` is the paper's: measured in
    docs/benchmarks.md, it loses 2 points of ADD(-S) on dense clutter and on light), and, with
    ``icp="after"``, point-pair-feature poses as the first ICP starts when no hypothesis fits
    (``icp_ppf_start``; docs/benchmarks.md, "Point-pair features" and "Speed"). The codebook's
    size N is the codebook's own (:meth:`CodebookDatabase.ensure`)."""

    topk: int = field(default=50, metadata={"help": "retrieved viewpoints K"})
    top_p: int = field(default=5, metadata={"help": "verified hypotheses P kept for selection"})
    outlier_factor: float = field(default=0.1, metadata={
        "help": "depth outlier threshold as a fraction of the diameter"})
    inplane_search_deg: float = field(default=10.0, metadata={
        "help": "coarse step of the crop-space in-plane search after regression, degrees "
                "(0.5..90; 0 = off)"})
    verification: VerificationMode = field(default="depth", metadata={
        "help": "rank the K in-plane hypotheses by crop depth agreement (depth) or by the "
                "network's verification head (network, the paper's; encodes the K views' "
                "crops per query, as codebooks keep no feature maps)"})
    icp: IcpMode = field(default="off", metadata={"help": "ICP before or after selection"})
    icp_iterations: int = field(default=30, metadata={"help": "ICP iterations per scale"})
    icp_points: int = field(default=600, metadata={"help": "observed points used by ICP"})
    icp_starts: int = field(default=10, metadata={
        "help": "icp=after: hypotheses ICP starts from when none fits (best outlier ratio "
                "above more_above_ratio), beside the PPF poses; the one agreeing best after "
                "ICP wins (1: the selected one only)"})
    icp_per_round: int = field(default=5, metadata={
        "help": "icp=after from several starts: ICP from this many at a time, best first, "
                "stopping after the round where one fits (outlier ratio at most "
                "more_above_ratio); 0: all icp_starts at once"})
    icp_ppf_start: bool = field(default=True, metadata={
        "help": "icp=after, when no hypothesis fits: ICP first from the point-pair-feature "
                "poses of the target's points (ove6d.ppf), then from the hypotheses"})
    icp_ppf_poses: int = field(default=3, metadata={
        "help": "icp_ppf_start: the point-pair-feature poses (clusters of most votes) ICP "
                "starts from"})
    retrieval: RetrievalMode = field(default="learned", metadata={
        "help": "viewpoint retrieval: learned embeddings or non-learned depth histograms"})
    min_mask_pixels: int = field(default=30, metadata={"help": "smaller masks are refused"})
    render_size: int = field(default=96, metadata={"help": "side of hypothesis renders, px"})
    render_margin: float = field(default=1.6, metadata={
        "help": "hypothesis render window as a multiple of the diameter"})
    location: LocationMode = field(default="occlusion-aware", metadata={
        "help": "location refinement: the paper's t = 2·t_init − t_syn, or that corrected by "
                "renders that hide what the scene occludes (occlusion-aware)"})
    location_iterations: int = field(default=2, metadata={
        "help": "corrections of the occlusion-aware location refinement"})
    top_p_more: int = field(default=15, metadata={
        "help": "verified hypotheses tried in all when none of the P fits (P..this; <= P: off; "
                "50, all K, the default before: +0.4 point of dense ADD(-S) for twice the "
                "renders, docs/benchmarks.md 'Speed')"})
    more_above_ratio: float = field(default=0.1, metadata={
        "help": "the P 'fit' when the best outlier ratio is at most this"})
    accept_ratio: float = field(default=0.1, metadata={
        "help": "icp=after with the PPF start, when none of the P fits: ICP from the PPF poses "
                "and the P ends the search at this outlier ratio or lower; above it the next "
                "hypotheses (top_p_more) are made and ICP tried from them too (1: never)"})
    min_score: float = field(default=MIN_SCORE, metadata={
        "help": "poses scoring less (1 - outlier ratio) are 'low_confidence', not 'ok'"})
    renderer_objects: int = field(default=64, metadata={
        "help": "meshes the hypothesis renderer holds at most (~1.3 MB each), the most "
                "recently estimated first; a frame with more objects gets them all (also "
                "the objects whose point-pair tables are kept)"})

    def __post_init__(self) -> None:
        check_fields(self)
        for name, high in (("topk", 1000), ("top_p", 1000), ("icp_iterations", 1000),
                           ("icp_points", 100_000), ("min_mask_pixels", None),
                           ("render_size", 512), ("location_iterations", 20),
                           ("top_p_more", 1000), ("renderer_objects", 100_000),
                           ("icp_starts", 1000), ("icp_per_round", 1000),
                           ("icp_ppf_poses", 100)):
            check_range(self, name, 0 if name in ("top_p_more", "icp_per_round") else 1, high)
        if self.top_p > self.topk:
            raise ValueError(f"top_p ({self.top_p}) cannot exceed topk ({self.topk})")
        check_range(self, "outlier_factor", 0, 1, low_open=True)
        if self.inplane_search_deg != 0:  # 0 = off; finer than half a degree is noise
            check_range(self, "inplane_search_deg", MIN_INPLANE_STEP_DEG, 90)
        check_range(self, "render_margin", 1, 10)
        check_range(self, "more_above_ratio", 0, 1)
        check_range(self, "accept_ratio", 0, 1)
        check_range(self, "min_score", 0, 1)


@dataclass(frozen=True)
class Hypothesis:
    """One pose hypothesis of the cascade.

    Attributes:
        R_obj2cam: (3, 3). t_obj2cam_m: (3,) after location refinement (and ICP in "before").
        view_index: codebook row it came from. similarity: retrieval cosine similarity.
        verification: verification score (higher = more consistent).
        outlier_ratio: depth outlier ratio at selection (lower is better; 1 = nothing agrees).
    """

    R_obj2cam: np.ndarray
    t_obj2cam_m: np.ndarray
    view_index: int
    similarity: float
    verification: float
    outlier_ratio: float


@dataclass(frozen=True)
class PoseEstimate:
    """The estimator's answer for one target.

    Attributes:
        object_id: the codebook it was matched against.
        status: "ok"; "low_confidence": a pose whose score is below the configured
            ``min_score`` (returned, but not to be trusted); or why there is no pose:
            "empty_mask", "mask_too_small", "no_valid_depth", "implausible_depth" (the depth
            under the mask lies outside the camera's range: units?), "implausible_pose" (the
            cascade's answer is not finite or not in front of the camera).
        R_obj2cam, t_obj2cam_m: the selected pose (after ICP when enabled); None without one.
        score: ``1 − outlier_ratio`` of the returned pose in [0, 1]; 0 without a pose.
        hypotheses: the P hypotheses, ranked by outlier ratio (best first).
        t_init_m: (3,) initial location from the mask and median depth, or None.
        timings_ms: milliseconds per stage (see ``STAGES``) and "total".
        message: why, in words, when the status is not "ok".
    """

    object_id: str
    status: str
    R_obj2cam: np.ndarray | None = None
    t_obj2cam_m: np.ndarray | None = None
    score: float = 0.0
    hypotheses: tuple[Hypothesis, ...] = ()
    t_init_m: np.ndarray | None = None
    timings_ms: dict = field(default_factory=dict)
    message: str = ""

    @property
    def ok(self) -> bool:
        """A pose we stand behind."""
        return self.status == "ok"

    @property
    def has_pose(self) -> bool:
        """A pose is returned ("ok" or "low_confidence")."""
        return self.R_obj2cam is not None

    def to_json(self) -> dict:
        """JSON-ready dict (lists, floats; a non-finite number becomes null)."""
        def arr(x):
            return None if x is None else np.asarray(x).tolist()

        return _finite_or_none({
                "object_id": self.object_id, "status": self.status, "message": self.message,
                "R_obj2cam": arr(self.R_obj2cam), "t_obj2cam_m": arr(self.t_obj2cam_m),
                "score": self.score, "t_init_m": arr(self.t_init_m),
                "timings_ms": {k: round(v, 3) for k, v in self.timings_ms.items()},
                "hypotheses": [{"R_obj2cam": arr(h.R_obj2cam), "t_obj2cam_m": arr(h.t_obj2cam_m),
                                "view_index": h.view_index, "similarity": h.similarity,
                                "verification": h.verification,
                                "outlier_ratio": h.outlier_ratio} for h in self.hypotheses]})


@dataclass
class _Window:
    """A target's hypothesis-render window: crop camera with the observation resampled."""

    camera: Camera
    depth_m: np.ndarray  # (S, S) scene depth, 0 = none
    mask: np.ndarray  # (S, S) bool target mask with valid depth
    holes: np.ndarray  # (S, S) bool target mask without a reading: no evidence either way

    @cached_property
    def points_m(self) -> np.ndarray:
        """(N, 3) camera-frame points of the target mask (what ICP registers), made once."""
        return self.camera.backproject(self.depth_m, self.mask)

    def occluded(self, render_m: np.ndarray, threshold_m: float) -> np.ndarray:
        """(S, S) bool: pixels of a hypothesis render the scene hides, where the scene is more
        than ``threshold_m`` in front of it outside the target mask."""
        scene = self.depth_m
        return (render_m > 0) & ~self.mask & (scene > 0) & (scene < render_m - threshold_m)


class PoseEstimator:
    """Estimate poses of objects whose codebooks are in a database (or given directly).

    Args:
        network: the network that made the codebooks (its ``weights_id`` is checked); it runs
            on the device of its parameters (``network.to("cuda")`` before: on the GPU).
        codebooks: a :class:`CodebookDatabase` (opened lazily, per object id) or a mapping
            object id → :class:`Codebook`.
        config: cascade settings.
    """

    def __init__(self, network: OVE6DNet, codebooks: CodebookDatabase | Mapping[str, Codebook],
                 config: EstimatorConfig | None = None) -> None:
        self.network = for_inference(network)
        self._device = module_device(self.network)
        self.config = config or EstimatorConfig()
        self.weights_id = getattr(network, "weights_id", "untrained")
        self._database = codebooks if isinstance(codebooks, CodebookDatabase) else None
        self._codebooks: dict[str, Codebook] = {}
        if self._database is None:
            for object_id, codebook in codebooks.items():
                self._codebooks[object_id] = self._check_codebook(codebook)
        self._renderer: MeshRenderer | None = None
        self._renderer_ids: list[str] = []
        self._last_used: dict[str, None] = {}  # object ids, least recently estimated first
        self._surface_points: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._ppf_models: dict[str, PpfModel] = {}

    # ---------------------------------------------------------------- public API
    def estimate(self, depth_m: np.ndarray, camera: Camera,
                 targets: Sequence[tuple[str, np.ndarray]]) -> list[PoseEstimate]:
        """Poses of several targets in one frame, in the order given.

        Args:
            depth_m: (H, W) z-depth in metres (0 / NaN / inf = no reading).
            camera: the camera that took it (its size must match the depth image).
            targets: ``(object_id, mask)`` pairs; a mask is (H, W) bool or integer (non-zero =
                object). The same object id may appear several times (several instances).

        Raises:
            ValueError: wrong shapes, negative depth, an unknown object id, a codebook of other
                weights.
            TypeError: a non-numeric depth or a float mask.
        """
        depth = _check_depth(depth_m, camera)
        masks = [_check_mask(mask, camera, object_id) for object_id, mask in targets]
        codebooks = [self._queried(object_id) for object_id, _ in targets]
        results: list[PoseEstimate | None] = [None] * len(targets)
        crops: list[tuple[int, Crop, float]] = []
        for i, (codebook, mask) in enumerate(zip(codebooks, masks)):
            start = time.perf_counter()
            status, message, crop = self._preprocess(depth, mask, camera, codebook)
            if crop is None:
                results[i] = PoseEstimate(codebook.object_id, status,
                                          timings_ms={"total": _ms_since(start)},
                                          message=message)
            else:
                crops.append((i, crop, _ms_since(start)))
        if crops:
            self._ensure_renderer({codebooks[i].object_id for i, _, _ in crops})
            start = time.perf_counter()
            features, embeddings = self._encode(np.stack([c.image for _, c, _ in crops]))
            encode_ms = _ms_since(start) / len(crops)
            for row, (i, crop, preprocess_ms) in enumerate(crops):
                timings = {"preprocess": preprocess_ms, "encode": encode_ms}
                results[i] = self._cascade(depth, camera, masks[i], codebooks[i], crop,
                                           features[row : row + 1], embeddings[row], timings)
        return results  # type: ignore[return-value]

    def estimate_one(self, depth_m: np.ndarray, camera: Camera, object_id: str,
                     mask: np.ndarray) -> PoseEstimate:
        """Pose of one target (see :meth:`estimate`)."""
        return self.estimate(depth_m, camera, [(object_id, mask)])[0]

    @contextmanager
    def settings(self, **changes: object) -> Iterator[None]:
        """Calls inside the block run with these :class:`EstimatorConfig` fields changed (for
        example ``icp="off"`` for cheap trial estimates); the config is restored after.

        Raises:
            TypeError / ValueError: an unknown field or a bad value (as the config's).
        """
        previous = self.config
        self.config = replace(previous, **changes)
        try:
            yield
        finally:
            self.config = previous

    def retrieval_similarity(self, depth_m: np.ndarray, camera: Camera,
                             targets: Sequence[tuple[str, np.ndarray]]) -> np.ndarray:
        """(n,) float32 the best cosine similarity of each target's crop to its object's
        codebook embeddings (the cascade's first step alone, all crops encoded in one batch),
        -1 where the mask gives no crop. Cheap evidence of which mask shows which object.

        Raises:
            ValueError: as :meth:`estimate`.
            TypeError: as :meth:`estimate`.
        """
        depth = _check_depth(depth_m, camera)
        similarity = np.full(len(targets), -1.0, dtype=np.float32)
        crops = []
        for i, (object_id, mask) in enumerate(targets):
            codebook = self._queried(object_id)
            _, _, crop = self._preprocess(depth, _check_mask(mask, camera, object_id), camera,
                                          codebook)
            if crop is not None:
                crops.append((i, codebook, crop))
        if crops:
            _, embeddings = self._encode(np.stack([c.image for _, _, c in crops]))
            for (i, codebook, _), embedding in zip(crops, embeddings):
                similarity[i] = float(np.max(codebook.embeddings @ embedding))
        return similarity

    def agreements(self, depth_m: np.ndarray, camera: Camera,
                   targets: Sequence[tuple[np.ndarray, PoseEstimate]], inlier_factor: float
                   ) -> np.ndarray:
        """(n,) ``1 −`` the outlier ratio of each estimate's pose on its mask with mask pixels
        counted as inliers only within ``inlier_factor ×`` the diameter of the render
        (occlusion still decided at ``outlier_factor``): a stricter score than the estimate's
        own, to tell apart objects of nearly one shape (0 without a pose).

        Raises:
            ValueError: as :meth:`estimate`; ``inlier_factor`` not in (0, 1].
        """
        if not 0 < inlier_factor <= 1:
            raise ValueError(f"inlier_factor must be in (0, 1], got {inlier_factor}")
        depth = _check_depth(depth_m, camera)
        posed = {e.object_id for _, e in targets if e.has_pose}
        if posed:
            self._ensure_renderer(posed)
        agreement = np.zeros(len(targets))
        for i, (mask, estimate) in enumerate(targets):
            if not estimate.has_pose:
                continue
            codebook = self.codebook(estimate.object_id)
            window = self._window(depth, camera, _check_mask(mask, camera, codebook.object_id),
                                  estimate.t_init_m, codebook.diameter_m)
            agreement[i] = 1.0 - self._outlier_ratios(
                window, self._renderer_ids.index(codebook.object_id), estimate.R_obj2cam[None],
                estimate.t_obj2cam_m[None], codebook.diameter_m, inlier_factor)[0]
        return agreement

    def explained(self, depth_m: np.ndarray, camera: Camera,
                  estimates: Sequence[PoseEstimate], inlier_factor: float) -> list[np.ndarray]:
        """(H, W) bool per estimate: the pixels its posed object covers where the depth reading
        lies within ``inlier_factor ×`` the diameter of the render, whatever mask they are in
        (all False without a pose). The render is the hypotheses' (``render_size`` px around
        the pose), read back at the image's pixels by nearest neighbour: what a mask that
        missed part of its object leaves out.

        Raises:
            ValueError: as :meth:`estimate`; ``inlier_factor`` not in (0, 1].
        """
        if not 0 < inlier_factor <= 1:
            raise ValueError(f"inlier_factor must be in (0, 1], got {inlier_factor}")
        depth = _check_depth(depth_m, camera)
        posed = {e.object_id for e in estimates if e.has_pose}
        if posed:
            self._ensure_renderer(posed)
        found = [np.zeros(depth.shape, dtype=bool) for _ in estimates]
        size = self.config.render_size
        for estimate, pixels in zip(estimates, found):
            if not estimate.has_pose:
                continue
            codebook = self.codebook(estimate.object_id)
            window, center_uv, size_px = camera.object_crop(
                estimate.t_obj2cam_m, codebook.diameter_m, size, self.config.render_margin)
            render = self._renderer.render_depth_batch(
                window, estimate.R_obj2cam[None], estimate.t_obj2cam_m[None],
                self._renderer_ids.index(codebook.object_id))[0]
            drawn = uncrop_image(render, center_uv, size_px, camera.shape)
            pixels[...] = ((drawn > 0) & (depth > 0)
                           & (np.abs(drawn - depth) <= inlier_factor * codebook.diameter_m))
        return found

    def prepare(self, object_ids: Sequence[str]) -> None:
        """Open these codebooks and set up the hypothesis renderer (GL context included), Open3D
        and the point-pair tables of ICP's first starts now, so that the first :meth:`estimate`
        call is as fast as the next ones (the renderer and the tables take the first
        ``renderer_objects`` of them)."""
        object_ids = list(dict.fromkeys(object_ids))
        for object_id in object_ids:
            codebook = self.codebook(object_id)
            if self.config.icp != "off":
                self._model_surface(codebook)
        if self.config.icp != "off":
            import_open3d()
        if self.config.icp == "after" and self.config.icp_ppf_start:
            for object_id in object_ids[: self.config.renderer_objects]:
                self._ppf_model(self.codebook(object_id))
        self._ensure_renderer(set(object_ids[: self.config.renderer_objects]))

    @property
    def rendered_object_ids(self) -> tuple[str, ...]:
        """The objects the hypothesis renderer holds now (sorted)."""
        return tuple(self._renderer_ids) if self._renderer is not None else ()

    def codebook(self, object_id: str) -> Codebook:
        """The codebook of ``object_id`` (opened from the database on first use; the checksums
        of what every query reads are checked on its first query, see
        :func:`~ove6d.codebook.verify_deferred`)."""
        if object_id not in self._codebooks:
            if self._database is None:
                raise ValueError(f"unknown object id {object_id!r}; known: {sorted(self._codebooks)}")
            self._codebooks[object_id] = self._check_codebook(
                self._database.open(object_id, self.weights_id, defer_checks=True))
        return self._codebooks[object_id]

    def _queried(self, object_id: str) -> Codebook:
        """:meth:`codebook`, its deferred checks done (once)."""
        codebook = self.codebook(object_id)
        if codebook.unchecked is not None:
            codebook = self._codebooks[object_id] = verify_deferred(codebook)
        return codebook

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> PoseEstimator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---------------------------------------------------------------- stages
    def _check_codebook(self, codebook: Codebook) -> Codebook:
        if codebook.meta["weights_id"] != self.weights_id:
            raise ValueError(
                f"codebook of {codebook.object_id!r} was made with weights "
                f"{codebook.meta['weights_id']}, the estimator uses {self.weights_id}; rebuild it")
        if codebook.meta["input_size"] != self.network.config.input_size:
            raise ValueError(f"codebook of {codebook.object_id!r} has {codebook.meta['input_size']}"
                             f" px crops, the network takes {self.network.config.input_size}")
        return codebook

    def _preprocess(self, depth: np.ndarray, mask: np.ndarray, camera: Camera,
                    codebook: Codebook) -> tuple[str, str, Crop | None]:
        """(status, message, crop); the crop is None when there is no pose to look for."""
        pixels = int(mask.sum())
        if pixels == 0:
            return "empty_mask", "", None
        if pixels < self.config.min_mask_pixels:
            return "mask_too_small", "", None
        readings = depth[mask]
        readings = readings[readings > 0]
        if len(readings) == 0:
            return "no_valid_depth", "no depth reading under the mask", None
        median = float(np.median(readings))
        if not camera.znear_m <= median <= camera.zfar_m:
            return "implausible_depth", _depth_hint(median, camera), None
        crop = preprocess(depth, mask, camera, codebook.diameter_m,
                          self.network.config.input_size, codebook.meta["crop_margin"])
        if crop is None:
            return "no_valid_depth", "too few depth readings under the mask", None
        return "ok", "", crop

    @torch.no_grad()
    def _encode(self, images: np.ndarray) -> tuple[torch.Tensor, np.ndarray]:
        features = self.network.features(torch.from_numpy(images)[:, None].to(self._device))
        return features, to_numpy(self.network.embed(features))

    @torch.no_grad()
    def _cascade(self, depth: np.ndarray, camera: Camera, mask: np.ndarray, codebook: Codebook,
                 crop: Crop, query_features: torch.Tensor, embedding: np.ndarray,
                 timings: dict) -> PoseEstimate:
        cfg = self.config
        clock = _Clock(timings)
        if cfg.retrieval == "learned":
            similarity = codebook.embeddings @ embedding
        else:
            similarity = codebook.histograms @ histogram_descriptor(crop.image[None])[0]
        k = min(cfg.topk, len(similarity))
        top = np.argpartition(-similarity, k - 1)[:k] if k < len(similarity) else np.arange(k)
        top = top[np.argsort(-similarity[top], kind="stable")]
        clock.lap("retrieve")

        terms = torch.from_numpy(_read_rows(codebook.inplane_terms, top, np.float32))
        cos_sin = self.network.inplane_from_terms(query_features, terms.to(self._device))
        theta = to_numpy(cos_sin_to_angle(cos_sin))
        views = dequantize_crops(codebook.crops.rows(top))
        if cfg.inplane_search_deg > 0:
            theta, alignment = search_inplane(crop.image, views, theta, cfg.outlier_factor,
                                              cfg.inplane_search_deg)
            cos_sin = angle_to_cos_sin(torch.from_numpy(theta).float()).to(self._device)
        elif cfg.verification == "depth":
            alignment = alignment_scores(crop.image, views, theta[:, None],
                                         cfg.outlier_factor)[:, 0]
        R_virtual = inplane_rotation(theta) @ codebook.rotations[top]
        clock.lap("inplane")

        if cfg.verification == "network":  # the views' feature maps, from their crops
            view_features = self.network.features(torch.from_numpy(views)[:, None]
                                                  .to(self._device))
            query = query_features.expand(k, -1, -1, -1)
            verification = self.network.verify(query, rotate_images(view_features, cos_sin))
            verification = to_numpy(verification)
        else:
            verification = alignment
        order = np.argsort(-verification, kind="stable")
        p = min(cfg.top_p, k)
        kept = order[:p]
        clock.lap("verify")

        window = self._window(depth, camera, mask, crop.t_init_m, codebook.diameter_m)
        index = self._renderer_ids.index(codebook.object_id)
        R_p, t_p, ratios = self._located_and_scored(window, index, codebook,
                                                    crop.R_ray @ R_virtual[kept], crop.t_init_m,
                                                    clock)
        more = order[p : max(p, min(cfg.top_p_more, k))]
        fits = ratios.min() <= cfg.more_above_ratio
        # with the PPF start, ICP from it and the P first; the next ones unless one is accepted
        ppf_first = (cfg.icp == "after" and cfg.icp_ppf_start and not fits
                     and len(window.points_m) >= 3)
        if len(more) and not fits and not ppf_first:
            kept, R_p, t_p, ratios = self._with_more(window, index, codebook, crop, R_virtual,
                                                     more, (kept, R_p, t_p, ratios), clock)
        clock.lap("select")
        ranked = np.argsort(ratios, kind="stable")
        R, t, ratio = R_p[ranked[0]], t_p[ranked[0]], float(ratios[ranked[0]])
        if cfg.icp == "after":
            starts = [(R_p[j], t_p[j]) for j in ranked[: 1 if fits else cfg.icp_starts]]
            if ppf_first:
                starts = self._ppf_poses(window, codebook) + starts
            R, t, ratio = self._icp_rounds(window, index, codebook, starts, (R, t, ratio))
            clock.lap("icp")
            if ppf_first and len(more) and ratio > cfg.accept_ratio:
                tried = len(ratios)
                kept, R_p, t_p, ratios = self._with_more(window, index, codebook, crop,
                                                         R_virtual, more,
                                                         (kept, R_p, t_p, ratios), clock)
                ranked = np.argsort(ratios, kind="stable")
                if ratios[ranked[0]] < ratio:  # a new hypothesis agrees better
                    R, t, ratio = R_p[ranked[0]], t_p[ranked[0]], float(ratios[ranked[0]])
                new = [j for j in ranked[: cfg.icp_starts] if j >= tried]
                fits = ratios[ranked[0]] <= cfg.more_above_ratio  # then ICP from it alone
                starts = [(R_p[j], t_p[j]) for j in new[: 1 if fits else len(new)]]
                R, t, ratio = self._icp_rounds(window, index, codebook, starts, (R, t, ratio))
                clock.lap("icp")
        hypotheses = tuple(Hypothesis(R_p[j], t_p[j], int(top[kept[j]]),
                                      float(similarity[top[kept[j]]]),
                                      float(verification[kept[j]]), float(ratios[j]))
                           for j in ranked)
        timings["total"] = sum(timings.values())
        if not (np.isfinite(R).all() and np.isfinite(t).all() and np.isfinite(ratio)
                and camera.znear_m <= t[2] <= camera.zfar_m):
            return PoseEstimate(codebook.object_id, "implausible_pose", t_init_m=crop.t_init_m,
                                timings_ms=timings, message=f"the cascade's answer t = {t} m is "
                                "not finite or not in front of the camera")
        score = 1.0 - ratio
        if score < cfg.min_score:
            return PoseEstimate(codebook.object_id, "low_confidence", R, t, score, hypotheses,
                                crop.t_init_m, timings, f"score {score:.3f} < min_score "
                                f"{cfg.min_score}: the depth disagrees with every hypothesis")
        return PoseEstimate(codebook.object_id, "ok", R, t, score, hypotheses, crop.t_init_m,
                            timings)

    def _window(self, depth: np.ndarray, camera: Camera, mask: np.ndarray, t_init: np.ndarray,
                diameter_m: float) -> _Window:
        size = self.config.render_size
        crop_camera, center_uv, size_px = camera.object_crop(t_init, diameter_m, size,
                                                             self.config.render_margin)
        window_depth = crop_image(depth, center_uv, size_px, size)
        inside = crop_image(mask, center_uv, size_px, size)
        return _Window(crop_camera, window_depth, inside & (window_depth > 0),
                       inside & ~(window_depth > 0))

    def _located_and_scored(self, window: _Window, index: int, codebook: Codebook,
                            R_p: np.ndarray, t_init: np.ndarray, clock: _Clock
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Hypotheses' rotations (M, 3, 3) → refined locations (M, 3) and outlier ratios (M,);
        with ``icp="before"`` each is replaced by its ICP result where that agrees better."""
        t_p = self._refine_location(window, index, R_p, t_init, codebook.diameter_m)
        clock.lap("refine")
        if self.config.icp == "before":
            refined = [self._icp(window, codebook, R, t) for R, t in zip(R_p, t_p)]
            R_icp = np.array([R for R, _ in refined])
            t_icp = np.array([t for _, t in refined])
            clock.lap("icp")
        ratios = self._outlier_ratios(window, index, R_p, t_p, codebook.diameter_m)
        if self.config.icp == "before":
            ratios_icp = self._outlier_ratios(window, index, R_icp, t_icp, codebook.diameter_m)
            use = ratios_icp <= ratios
            R_p, t_p = np.where(use[:, None, None], R_icp, R_p), np.where(use[:, None], t_icp, t_p)
            ratios = np.minimum(ratios, ratios_icp)
        clock.lap("select")
        return R_p, t_p, ratios

    def _refine_location(self, window: _Window, index: int, R_p: np.ndarray,
                         t_init: np.ndarray, diameter_m: float) -> np.ndarray:
        """``t_p = 2·t_init − t_syn``: ``t_syn`` is what preprocessing makes of a render at
        ``[R_p | t_init]``, so the bias of the mask-centroid-and-median estimate cancels.

        That holds when the object is seen whole. ``location="occlusion-aware"`` then corrects
        each ``t_p`` ``location_iterations`` times by ``t_obs − t_vis``: ``t_vis`` is the same
        estimate from a render at ``[R_p | t_p]`` without the pixels the scene hides (scene
        depth more than ``outlier_factor·d`` in front, outside the target mask), ``t_obs``
        the observed one in the same window, so a half-hidden object's bias cancels too."""
        renders = self._renderer.render_depth_batch(window.camera, R_p, t_init, index)
        t_p = np.repeat(t_init[None], len(R_p), axis=0)
        for j, render in enumerate(renders):
            located = initial_location(render, render > 0, window.camera)
            if located is not None:
                t_p[j] = 2.0 * t_init - located[0]
        if self.config.location != "occlusion-aware":
            return t_p
        observed = initial_location(window.depth_m, window.mask, window.camera)
        if observed is None:
            return t_p
        threshold = self.config.outlier_factor * diameter_m
        for _ in range(self.config.location_iterations):
            renders = self._renderer.render_depth_batch(window.camera, R_p, t_p, index)
            for j, render in enumerate(renders):
                seen = (render > 0) & ~window.occluded(render, threshold)
                located = initial_location(render, seen, window.camera)
                if located is not None:
                    t_p[j] = t_p[j] + observed[0] - located[0]
        return t_p

    def _outlier_ratios(self, window: _Window, index: int, R: np.ndarray, t: np.ndarray,
                        diameter_m: float, inlier_factor: float | None = None) -> np.ndarray:
        """(M,) depth outlier ratios of poses (see the module docstring); a mask pixel is an
        inlier within ``inlier_factor·d`` of the render (default ``outlier_factor``, which
        always decides occlusion)."""
        threshold = self.config.outlier_factor * diameter_m
        tolerance = threshold if inlier_factor is None else inlier_factor * diameter_m
        renders = self._renderer.render_depth_batch(window.camera, R, t, index)
        scene, mask = window.depth_m, window.mask
        ratios = np.ones(len(R))
        for j, render in enumerate(renders):
            drawn = render > 0
            inlier = drawn & mask & (np.abs(render - scene) <= tolerance)
            considered = ((drawn & ~window.occluded(render, threshold)) | mask) & ~window.holes
            count = int(considered.sum())
            if count:
                ratios[j] = 1.0 - inlier.sum() / count
        return ratios

    def _with_more(self, window: _Window, index: int, codebook: Codebook, crop: Crop,
                   R_virtual: np.ndarray, more: np.ndarray,
                   so_far: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], clock: _Clock
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The hypotheses so far (verification ranks ``kept``, rotations, locations, outlier
        ratios) with the next ones of the verification ranking, ``more``, refined and scored."""
        kept, R_p, t_p, ratios = so_far
        R_m, t_m, ratios_m = self._located_and_scored(
            window, index, codebook, crop.R_ray @ R_virtual[more], crop.t_init_m, clock)
        return (np.concatenate([kept, more]), np.concatenate([R_p, R_m]),
                np.concatenate([t_p, t_m]), np.concatenate([ratios, ratios_m]))

    def _icp_rounds(self, window: _Window, index: int, codebook: Codebook,
                    starts: list[tuple[np.ndarray, np.ndarray]],
                    incumbent: tuple[np.ndarray, np.ndarray, float]
                    ) -> tuple[np.ndarray, np.ndarray, float]:
        """``icp="after"``: ICP from ``starts``, ``icp_per_round`` at a time in their order,
        stopping after the round where a result fits (outlier ratio at most
        ``more_above_ratio``). Returns the pose and outlier ratio that agree best of the
        ``incumbent`` and the results (a result is kept unless it agrees less)."""
        per_round = self.config.icp_per_round or max(len(starts), 1)
        best = None  # the first result of the lowest outlier ratio
        for first in range(0, len(starts), per_round):
            refined = [self._icp(window, codebook, R, t)
                       for R, t in starts[first : first + per_round]]
            R_icp = np.array([R for R, _ in refined])
            t_icp = np.array([t for _, t in refined])
            ratios = self._outlier_ratios(window, index, R_icp, t_icp, codebook.diameter_m)
            j = int(np.argmin(ratios))
            if best is None or ratios[j] < best[2]:
                best = R_icp[j], t_icp[j], float(ratios[j])
            if ratios[j] <= self.config.more_above_ratio:  # one fits: stop
                break
        return best if best is not None and best[2] <= incumbent[2] else incumbent

    def _icp(self, window: _Window, codebook: Codebook, R: np.ndarray, t: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray]:
        """Point-to-plane ICP of the observed points onto the camera-facing model surface at
        ``(R, t)``; returns the corrected pose (unchanged when too few points)."""
        return refine_object_pose(window.points_m,
                                  self._model_surface(codebook), codebook.diameter_m, R, t,
                                  self.config.icp_iterations, self.config.icp_points)

    def _ppf_poses(self, window: _Window, codebook: Codebook
                   ) -> list[tuple[np.ndarray, np.ndarray]]:
        """The ``icp_ppf_poses`` point-pair-feature poses of the window's target points, most
        votes first."""
        return [(R, t) for R, t, _ in ppf_poses_of_points(self._ppf_model(codebook),
                                                          window.points_m,
                                                          self.config.icp_ppf_poses)]

    def _ppf_model(self, codebook: Codebook) -> PpfModel:
        """The object's hashed point pairs (made on first use; the ``renderer_objects`` most
        recently used objects' are kept)."""
        model = self._ppf_models.pop(codebook.object_id, None)
        if model is None:
            model = build_ppf_model(*self._model_surface(codebook), codebook.diameter_m)
        self._ppf_models[codebook.object_id] = model  # the most recent last
        while len(self._ppf_models) > self.config.renderer_objects:
            self._ppf_models.pop(next(iter(self._ppf_models)))
        return model

    def _model_surface(self, codebook: Codebook) -> tuple[np.ndarray, np.ndarray]:
        """Surface samples and face normals (object frame) of a codebook's mesh, cached."""
        if codebook.object_id not in self._surface_points:
            self._surface_points[codebook.object_id] = surface_samples(codebook.model.mesh)
        return self._surface_points[codebook.object_id]

    def _ensure_renderer(self, object_ids: set[str]) -> None:
        """A renderer holding ``object_ids``, its GL context created up front. When one of them
        is missing it is rebuilt at least twice as large (n distinct objects cost O(log n)
        rebuilds, not n: a rebuild compiles every mesh), up to ``renderer_objects`` meshes:
        ``object_ids``, then the most recently estimated objects, then others of the database
        (rendering one of 1000 costs ~10 % more than one of 10, but memory grows with each)."""
        for object_id in sorted(object_ids):
            self._last_used.pop(object_id, None)
            self._last_used[object_id] = None
        if self._renderer is not None and object_ids <= set(self._renderer_ids):
            return
        capacity = max(len(object_ids), min(self.config.renderer_objects,
                                            max(1, 2 * len(self._renderer_ids))))
        wanted = dict.fromkeys(sorted(object_ids))
        for object_id in (*reversed(self._last_used), *self._codebooks):
            if len(wanted) >= capacity:
                break
            wanted.setdefault(object_id)
        if self._database is not None and len(wanted) < capacity:
            for object_id in self._database.ids():
                if len(wanted) >= capacity:
                    break
                if object_id not in wanted:
                    try:
                        self.codebook(object_id)
                    except (ValueError, FileNotFoundError):  # unusable: not asked for either
                        continue
                    wanted[object_id] = None
        if not wanted:  # prepare([]) before any codebook exists
            return
        self.close()
        self._renderer_ids = sorted(wanted)
        size = self.config.render_size
        self._renderer = MeshRenderer([self._codebooks[i].model.mesh for i in self._renderer_ids],
                                      size, size)
        warm_up = Camera(size, size, size, size, size / 2, size / 2)
        self._renderer.render_depth_batch(warm_up, np.eye(3)[None], np.array([0.0, 0.0, 1.0]))


class _Clock:
    """Adds the milliseconds since the previous lap to ``timings[stage]``."""

    def __init__(self, timings: dict) -> None:
        self.timings = timings
        self.last = time.perf_counter()

    def lap(self, stage: str) -> None:
        now = time.perf_counter()
        self.timings[stage] = self.timings.get(stage, 0.0) + 1000.0 * (now - self.last)
        self.last = now


def _read_rows(array: np.ndarray, rows: np.ndarray, dtype: type) -> np.ndarray:
    """``array[rows]`` as ``dtype``, reading a memory-mapped file in row order."""
    order = np.argsort(rows)
    out = np.empty((len(rows), *array.shape[1:]), dtype)
    out[order] = array[rows[order]]
    return out


def _finite_or_none(value):
    """``value`` (nested dicts, lists, numbers) with NaN and inf replaced by None (JSON null)."""
    if isinstance(value, dict):
        return {k: _finite_or_none(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_finite_or_none(v) for v in value]
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def _ms_since(start: float) -> float:
    return 1000.0 * (time.perf_counter() - start)


def _depth_hint(median_m: float, camera: Camera) -> str:
    """Why a median depth outside the camera's range is implausible, and what to check."""
    text = (f"median depth under the mask is {median_m:.4g} m, outside the camera's range "
            f"[{camera.znear_m}, {camera.zfar_m}] m")
    if camera.znear_m <= median_m * 0.001 <= camera.zfar_m:
        return text + "; millimetres read as metres? (a depth scale of 0.001 m per unit)"
    if camera.znear_m <= median_m * 1000 <= camera.zfar_m:
        return text + "; metres scaled as millimetres? (a depth scale of 1 m per unit)"
    return text + "; check the depth image's units and scale"


def _check_depth(depth_m: np.ndarray, camera: Camera) -> np.ndarray:
    depth = np.asarray(depth_m)
    if not np.issubdtype(depth.dtype, np.number) or np.issubdtype(depth.dtype, np.complexfloating):
        raise TypeError(f"depth_m must be a real numeric array, got dtype {depth.dtype}")
    if depth.ndim != 2 or depth.shape != camera.shape:
        raise ValueError(f"depth_m has shape {depth.shape}, the camera expects {camera.shape}")
    depth = depth.astype(np.float32)
    finite = np.isfinite(depth)
    if (depth[finite] < 0).any():
        raise ValueError("depth_m has negative values; depth must be z-depth in metres "
                         "(0, NaN or inf for missing readings)")
    return np.where(finite, depth, 0.0).astype(np.float32)


def _check_mask(mask: np.ndarray, camera: Camera, object_id: str) -> np.ndarray:
    mask = np.asarray(mask)
    if not (mask.dtype == bool or np.issubdtype(mask.dtype, np.integer)):
        raise TypeError(f"mask of {object_id!r} must be bool or integer, got dtype {mask.dtype}")
    if mask.shape != camera.shape:
        raise ValueError(f"mask of {object_id!r} has shape {mask.shape}, the depth image and "
                         f"camera have {camera.shape}")
    return mask != 0

"""Which predicted instance shows object X: identity by OVE6D's own evidence, not by ids.

With a segmenter's masks the estimator no longer knows which mask belongs to the object it is
asked for. For each named object: instances wider than the object can be (3-D extent above
``extent_slack`` × its diameter) are ruled out; the rest are ranked by the cheap first step
of the cascade, the cosine similarity of the instance's crop to the object's codebook
(:meth:`PoseEstimator.retrieval_similarity`, every pair in one batch); the cascade then runs
on the best candidate, and on the next ones while the pose found is not ``ok`` or the next
candidate's similarity is within ``margin`` of the one tried, up to ``candidates``; the pose
with the best verification (``ok`` first, then score ``1 − outlier ratio``) wins. Objects are
served in order of their best similarity, and an instance taken by one object is not offered
to the next (one object per instance).

Convention: labels (H, W) integer, 0 = not an object; poses as :mod:`ove6d.estimator`.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from ove6d.camera import Camera
from ove6d.config import check_fields, check_range
from ove6d.estimator import PoseEstimate, PoseEstimator


@dataclass(frozen=True)
class IdentifyConfig:
    candidates: int = field(default=3, metadata={
        "help": "instances the cascade runs on per object, at most"})
    margin: float = field(default=0.02, metadata={
        "help": "a further candidate is tried while its similarity is this close to the last"})
    extent_slack: float = field(default=1.3, metadata={
        "help": "an instance wider (3-D) than this × the object's diameter is not the object"})

    def __post_init__(self) -> None:
        check_fields(self)
        if self.candidates < 1:
            raise ValueError(f"IdentifyConfig.candidates must be >= 1, got {self.candidates}")
        check_range(self, "margin", 0.0, 2.0)
        check_range(self, "extent_slack", 0.0, None, low_open=True)


@dataclass(frozen=True)
class Identified:
    """One named object's answer.

    Attributes:
        object_id: the object asked for. label: the instance chosen (0: none fitted).
        estimate: the pose on that instance (status ``no_instance`` when no instance could
            be the object); its ``timings_ms`` add ``identify``, what ranking and the other
            tries cost, to its ``total``. tried: the instance labels the cascade ran on.
        similarity: the chosen instance's retrieval similarity (-1 without one).
    """

    object_id: str
    label: int
    estimate: PoseEstimate
    tried: tuple[int, ...] = ()
    similarity: float = -1.0


def instance_extents_m(depth_m: np.ndarray, camera: Camera, labels: np.ndarray) -> np.ndarray:
    """(n,) 3-D extent in metres of instances 1..n: the diagonal of the box spanned by the 5th
    to 95th percentiles of their back-projected points along each camera axis (0 without
    readings)."""
    n = int(labels.max(initial=0))
    extents = np.zeros(n)
    valid = depth_m > 0
    for k in range(1, n + 1):
        mask = (labels == k) & valid
        if mask.sum() < 3:
            continue
        points = camera.backproject(depth_m, mask)
        lo, hi = np.percentile(points, [5, 95], axis=0)
        extents[k - 1] = float(np.linalg.norm(hi - lo))
    return extents


def identify(estimator: PoseEstimator, depth_m: np.ndarray, camera: Camera, labels: np.ndarray,
             object_ids: Sequence[str], config: IdentifyConfig | None = None
             ) -> list[Identified]:
    """Choose an instance of ``labels`` for each of ``object_ids`` and estimate its pose there
    (see the module docstring); answers in the order of ``object_ids``.

    Raises:
        ValueError: labels of another shape than the depth image, unknown object ids (as
            :meth:`PoseEstimator.estimate`).
    """
    config = config or IdentifyConfig()
    labels = np.asarray(labels)
    depth = np.nan_to_num(np.asarray(depth_m, dtype=np.float32), nan=0.0, posinf=0.0)
    if labels.shape != depth.shape:
        raise ValueError(f"labels {labels.shape} and depth {depth.shape} differ in shape")
    n = int(labels.max(initial=0))
    masks = [labels == k for k in range(1, n + 1)]
    extents = instance_extents_m(depth, camera, labels)
    pairs = [(o, k) for o in range(len(object_ids)) for k in range(n)
             if extents[k] <= config.extent_slack
             * estimator.codebook(object_ids[o]).diameter_m]
    start = time.perf_counter()
    similarity = estimator.retrieval_similarity(
        depth, camera, [(object_ids[o], masks[k]) for o, k in pairs])
    ranking_ms = 1e3 * (time.perf_counter() - start) / max(len(object_ids), 1)
    ranked: list[list[tuple[float, int]]] = [[] for _ in object_ids]
    for (o, k), s in zip(pairs, similarity):
        if s > -1.0:
            ranked[o].append((float(s), k))
    for candidates in ranked:
        candidates.sort(key=lambda c: -c[0])
    answers: list[Identified | None] = [None] * len(object_ids)
    taken: set[int] = set()
    for o in sorted(range(len(object_ids)), key=lambda o: -ranked[o][0][0] if ranked[o] else 2):
        answers[o] = _best_instance(estimator, depth, camera, object_ids[o], masks,
                                    [c for c in ranked[o] if c[1] not in taken], config,
                                    ranking_ms)
        if answers[o].label:
            taken.add(answers[o].label - 1)
    return answers  # type: ignore[return-value]


def _best_instance(estimator: PoseEstimator, depth: np.ndarray, camera: Camera, object_id: str,
                   masks: list[np.ndarray], candidates: list[tuple[float, int]],
                   config: IdentifyConfig, ranking_ms: float) -> Identified:
    best: tuple[tuple[bool, float], int, PoseEstimate, float] | None = None
    tried: list[int] = []
    spent_ms = ranking_ms
    for j, (similarity, k) in enumerate(candidates[: config.candidates]):
        if j and best is not None and best[0][0] and \
                candidates[j - 1][0] - similarity > config.margin:
            break
        estimate = estimator.estimate_one(depth, camera, object_id, masks[k])
        tried.append(k + 1)
        spent_ms += estimate.timings_ms.get("total", 0.0)
        rank = (estimate.ok, estimate.score if estimate.has_pose else -1.0)
        if best is None or rank > best[0]:
            best = (rank, k + 1, estimate, similarity)
    if best is None:
        return Identified(object_id, 0, PoseEstimate(
            object_id, "no_instance", timings_ms={"identify": spent_ms, "total": spent_ms},
            message="no predicted instance can be this object (none, or every one wider "
            "than the object or taken by another)"))
    _, label, estimate, similarity = best
    # The pose's own stages, and the rest of what finding it cost (ranking, other tries).
    own = estimate.timings_ms.get("total", 0.0)
    timings = {**estimate.timings_ms, "identify": spent_ms - own, "total": spent_ms}
    return Identified(object_id, label, replace(estimate, timings_ms=timings), tuple(tried),
                      similarity)

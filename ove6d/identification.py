"""Which predicted instance shows object X: identity by OVE6D's own evidence, not by ids.

With a segmenter's masks the estimator no longer knows which mask belongs to the object it is
asked for. For each named object: instances wider than the object can be (3-D extent above
``extent_slack`` × its diameter; generous, since predicted instances may merge neighbours)
are ruled out; the rest are ranked by the cheap first step of the cascade, the cosine
similarity of the instance's crop to the object's codebook
(:meth:`PoseEstimator.retrieval_similarity`, every pair in one batch); the cascade runs on the
``candidates`` most similar ones. Objects and instances are then paired by verification, the
best pairs first (``ok`` before ``low_confidence``, then score ``1 − outlier ratio``), one
object per instance; an object whose tried instances all went to others tries its next
candidates. A wrong object posed on an instance rarely fits its depth, so verification tells
instances apart far better than the similarity alone. The trials run in one batch, without
ICP and without the extra hypotheses the cascade tries when none fits
(:meth:`PoseEstimator.settings`); the chosen pairs run once more with the estimator's own
settings.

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
    """How instances are offered to each named object (see the module docstring)."""

    candidates: int = field(default=3, metadata={
        "help": "instances the cascade runs on per object: the most similar ones"})
    extent_slack: float = field(default=2.0, metadata={
        "help": "an instance wider (3-D) than this × the object's diameter is not the object"})

    def __post_init__(self) -> None:
        check_fields(self)
        if self.candidates < 1:
            raise ValueError(f"IdentifyConfig.candidates must be >= 1, got {self.candidates}")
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
    start = time.perf_counter()
    pairs = [(o, k) for o in range(len(object_ids)) for k in range(n)
             if extents[k] <= config.extent_slack
             * estimator.codebook(object_ids[o]).diameter_m]
    similarity = estimator.retrieval_similarity(
        depth, camera, [(object_ids[o], masks[k]) for o, k in pairs])
    ranked: list[list[tuple[float, int]]] = [[] for _ in object_ids]
    for (o, k), s in zip(pairs, similarity):
        if s > -1.0:
            ranked[o].append((float(s), k))
    for candidates in ranked:
        candidates.sort(key=lambda c: -c[0])
    spent_ms = [1e3 * (time.perf_counter() - start) / max(len(object_ids), 1)] * len(object_ids)
    tries: dict[tuple[int, int], PoseEstimate] = {}

    def attempt(pairs: list[tuple[int, int]]) -> None:
        """The cascade on these (object, instance) pairs, in one batch."""
        found = estimator.estimate(depth, camera, [(object_ids[o], masks[k]) for o, k in pairs])
        for (o, k), estimate in zip(pairs, found):
            tries[o, k] = estimate
            spent_ms[o] += estimate.timings_ms.get("total", 0.0)

    # Trials: neither ICP nor the extra hypotheses tried when none fits (those are for the
    # winner; a wrong object is exactly the case where none fits).
    trial = {"icp": "off", "top_p_more": 0}
    with estimator.settings(**trial):
        attempt([(o, k) for o, candidates in enumerate(ranked)
                 for _, k in candidates[: config.candidates]])
        chosen = _assign(tries)
        retry = []
        for o in [o for o in range(len(object_ids)) if o not in chosen]:  # theirs were taken
            free = [k for _, k in ranked[o] if k not in chosen.values()]
            retry += [(o, k) for k in free[: config.candidates] if (o, k) not in tries]
        if retry:
            attempt(retry)
        rest = {(o, k): e for (o, k), e in tries.items()
                if o not in chosen and k not in chosen.values()}
        chosen.update(_assign(rest))
    if chosen and estimator.config != replace(estimator.config, **trial):
        attempt(list(chosen.items()))  # the chosen pairs once more, with the own settings
    answers = []
    for o, object_id in enumerate(object_ids):
        tried = tuple(k + 1 for oo, k in tries if oo == o)
        if o not in chosen:
            answers.append(Identified(object_id, 0, PoseEstimate(
                object_id, "no_instance", timings_ms={"identify": spent_ms[o],
                                                      "total": spent_ms[o]},
                message="no predicted instance can be this object (none, or every one wider "
                "than the object or taken by another)"), tried))
            continue
        k = chosen[o]
        estimate = tries[o, k]
        own = estimate.timings_ms.get("total", 0.0)
        timings = {**estimate.timings_ms, "identify": spent_ms[o] - own, "total": spent_ms[o]}
        answers.append(Identified(object_id, k + 1, replace(estimate, timings_ms=timings), tried,
                                  next(s for s, kk in ranked[o] if kk == k)))
    return answers


def _assign(tries: dict[tuple[int, int], PoseEstimate]) -> dict[int, int]:
    """Object → instance, the best verified pairs first (``ok``, then score), one object per
    instance and one instance per object."""
    def rank(pair: tuple[int, int]) -> tuple[bool, float]:
        estimate = tries[pair]
        return estimate.ok, estimate.score if estimate.has_pose else -1.0

    chosen: dict[int, int] = {}
    for o, k in sorted(tries, key=rank, reverse=True):
        if o not in chosen and k not in chosen.values() and tries[o, k].has_pose:
            chosen[o] = k
    return chosen

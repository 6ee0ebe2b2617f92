"""Which predicted instance shows object X: identity by OVE6D's own evidence, not by ids.

With a segmenter's masks the estimator no longer knows which mask belongs to the object it is
asked for. The masks offered to each named object are the predicted instances and, with
``join_touching``, the unions of two touching ones (a segmenter often splits a long object, a
tool's handle from its head; the object's pose on the union tells whether it is one). A mask
whose 3-D extent exceeds ``extent_slack`` × the object's diameter cannot be the object and is
not offered (:func:`mask_extent_m`: the widest spread of its points along 13 directions, which
a true mask's points cannot exceed by more than noise). The rest are ranked by the cascade's
cheap first step, the cosine similarity of the mask's crop to the object's codebook
(:meth:`PoseEstimator.retrieval_similarity`, every pair in one batch), and the cascade runs on
the ``candidates`` most similar ones, with ICP from its selected hypothesis
(``refine_trials``). Objects and masks are then paired by a strict agreement, the share of
the mask's depth explained within ``inlier_factor`` × the diameter
(:meth:`PoseEstimator.agreements`; the estimate's own score allows 0.1 × d, which two cans of
nearly one size both meet), the best pairs first, each instance to one object, then two
objects exchange their masks where that agrees more in sum; an object whose tried masks all
went to others tries its next candidates. An object whose mask still agrees less than
``contest_below``, or that has none, then runs on its next ``candidates`` most similar masks,
those other objects took included, and every pair is assigned again, ``contest_rounds``
times (in dense clutter the instance a weak object lacks is most often one a wrong object
took). Then the poses split what the segmenter merged: a connected part of a chosen mask that
its pose leaves unexplained, at least ``split_min`` of the mask, is offered to the
``candidates`` most similar weak objects, and leaves the mask for the one that agrees with it
more than with its own mask (and above one half); its answer is that part of the instance
(:attr:`Identified.removed` holds what the mask leaves out). A chosen mask then
grows by what its pose explains (:meth:`PoseEstimator.explained`): the instances no other
object holds whose pixels the pose explains for at least ``grow_share``, and the unlabelled
pixels it explains (a split object's third part, a missed edge), the pose estimated again on
the grown mask, up to :data:`_GROW_ROUNDS` rounds. The trials run in one batch,
without the extra hypotheses and ICP starts the cascade tries when none fits (those are for
the winner; a wrong object is exactly the case where none fits); a chosen pair runs once
more with the estimator's own settings where those could answer otherwise (another ICP mode,
or a trial whose selection did not fit).

In a stream (a robot's camera, the env wrapper's re-estimates), an object's last answer is a
prior for the next frame (``priors``): where the prior still explains an instance (its render
within ``inlier_factor`` × d of at least ``grow_share`` of the instance's pixels) and the pose
estimated there agrees at ``track_min`` or more, the object keeps that instance
(:func:`tracked`); the others are identified as above among the rest, each offered only the
masks near its prior (``track_radius``): an object does not jump across the table between two
frames, while a look-alike there fits as well as it does.

Measured on the bench's frames (docs/segmentation.md, "Poses on predicted masks").

Convention: labels (H, W) integer, 0 = not an object; instances are their labels 1..n;
poses as :mod:`ove6d.estimator`.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from ove6d.camera import Camera
from ove6d.config import check_fields, check_range
from ove6d.estimator import EstimatorConfig, PoseEstimate, PoseEstimator

_DIRECTIONS = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 0], [1, -1, 0], [1, 0, 1],
                        [1, 0, -1], [0, 1, 1], [0, 1, -1], [1, 1, 1], [1, 1, -1], [1, -1, 1],
                        [-1, 1, 1]], dtype=np.float64)
_DIRECTIONS /= np.linalg.norm(_DIRECTIONS, axis=1, keepdims=True)
_GROW_ROUNDS = 3
"""Rounds of growing the chosen masks, each with a new pose on the grown ones (a pose on a
partial mask leans toward its part and explains only some of the rest)."""
_GROW_MIN = 0.05
"""A chosen mask grows (and its pose is estimated again) by at least this share of its pixels
or not at all."""
_SPLIT_MARGIN_PX = 2
"""A chosen mask's unexplained part is what lies farther than this from the pixels its pose
explains (and is this thick at least): the render's edge and the sensor's noise leave
slivers."""
_TRIMMED_PERCENT = 2.0
"""Per side, the share of a mask's points its extent ignores (flying pixels at edges)."""


@dataclass(frozen=True)
class IdentifyConfig:
    """How masks are offered to each named object (see the module docstring)."""

    candidates: int = field(default=3, metadata={
        "help": "masks the cascade runs on per object: the most similar ones"})
    extent_slack: float = field(default=1.2, metadata={
        "help": "a mask whose 3-D extent exceeds this × the object's diameter is not the "
                "object"})
    join_touching: bool = field(default=True, metadata={
        "help": "also offer the union of two touching instances (a split object)"})
    inlier_factor: float = field(default=0.05, metadata={
        "help": "pairs are ranked by the share of the mask's depth within this × the "
                "diameter of the object's pose"})
    refine_trials: bool = field(default=True, metadata={
        "help": "ICP from the selected hypothesis in every trial (sharper evidence)"})
    contest_below: float = field(default=0.8, metadata={
        "help": "an object whose chosen mask agrees less than this, or that has none, runs on "
                "its next most similar masks too, those other objects took included, and every "
                "pair is assigned again (0: off)"})
    contest_rounds: int = field(default=2, metadata={
        "help": "rounds of that contest, each on the next most similar masks"})
    grow_share: float = field(default=0.5, metadata={
        "help": "a chosen mask takes the instances no other object has whose pixels the "
                "object's pose explains (depth within inlier_factor × d of its render) for at "
                "least this share, and the unlabelled pixels it explains; the pose is "
                "estimated again there (a split object's third part; 1: off)"})
    track_min: float = field(default=0.5, metadata={
        "help": "with prior poses (a stream's last answers): an object keeps the instances its "
                "prior explains where its pose there agrees at least this (the instance it "
                "was on is strong evidence: a hand or a neighbour hiding part of it lowers "
                "the agreement; 1: only perfect agreement)"})
    track_radius: float = field(default=1.0, metadata={
        "help": "with prior poses: an object its prior does not keep is offered only the masks "
                "whose median point lies within this × its diameter of the prior's position "
                "(objects do not jump between two frames of a stream; none near: no instance)"})
    split_min: float = field(default=0.1, metadata={
        "help": "a connected part of a chosen mask that its pose leaves unexplained, at least "
                "this share of the mask, is offered to the objects without a mask or below "
                "contest_below, and leaves the mask for the one it fits (two objects the "
                "segmenter merged; 1: off)"})

    def __post_init__(self) -> None:
        check_fields(self)
        if self.candidates < 1:
            raise ValueError(f"IdentifyConfig.candidates must be >= 1, got {self.candidates}")
        check_range(self, "extent_slack", 0.0, None, low_open=True)
        check_range(self, "inlier_factor", 0.0, 1.0, low_open=True)
        check_range(self, "grow_share", 0.0, 1.0, low_open=True)
        check_range(self, "split_min", 0.0, 1.0, low_open=True)
        check_range(self, "contest_below", 0.0, 1.0)
        check_range(self, "track_min", 0.0, 1.0)
        check_range(self, "track_radius", 0.0, None, low_open=True)
        if self.contest_rounds < 0:
            raise ValueError(f"IdentifyConfig.contest_rounds must be >= 0, got "
                             f"{self.contest_rounds}")


@dataclass(frozen=True)
class Identified:
    """One named object's answer.

    Attributes:
        object_id: the object asked for. instances: the labels of the mask chosen (one, or
            two touching ones joined, and the instances its pose explained; empty: none
            fitted).
        estimate: the pose on that mask (status ``no_instance`` when no mask could be the
            object); its ``timings_ms`` add ``identify``, what ranking and the other tries
            cost, to its ``total``. tried: the masks the cascade ran on, as label tuples.
        similarity: the chosen mask's retrieval similarity (-1 without one, or ``tracked``).
        agreement: the chosen pair's strict agreement the pairing went by (0 without one).
        unlabelled: (H, W) bool, the pixels of no instance the pose explained, which the mask
            took too (None: none).
        removed: (H, W) bool, the pixels of its instances the mask leaves to another object
            (a merged instance split by the poses, see :func:`identify`; None: none).
        tracked: the mask is the one its prior pose kept (:func:`tracked`), not one
            identification chose.
    """

    object_id: str
    instances: tuple[int, ...]
    estimate: PoseEstimate
    tried: tuple[tuple[int, ...], ...] = ()
    similarity: float = -1.0
    agreement: float = 0.0
    unlabelled: np.ndarray | None = None
    removed: np.ndarray | None = None
    tracked: bool = False

    def mask(self, labels: np.ndarray) -> np.ndarray:
        """(H, W) bool: the chosen mask, the instances' pixels in ``labels`` and the unlabelled
        pixels taken, less the removed ones (all False without one)."""
        mask = _mask_of(labels, self.instances, self.unlabelled)
        return mask & ~self.removed if self.removed is not None else mask


def mask_extent_m(depth_m: np.ndarray, camera: Camera, mask: np.ndarray) -> float:
    """3-D extent in metres of a mask's points: the largest spread between the 2nd and 98th
    percentiles of their projections on 13 directions (the axes, face and body diagonals).
    At most the diameter of the object the points lie on, up to noise (unlike the diagonal
    of their bounding box, up to √3 × it); 0 with fewer than 3 readings."""
    valid = np.asarray(mask, dtype=bool) & (depth_m > 0)
    if valid.sum() < 3:
        return 0.0
    projected = camera.backproject(depth_m, valid) @ _DIRECTIONS.T
    lo, hi = np.percentile(projected, [_TRIMMED_PERCENT, 100 - _TRIMMED_PERCENT], axis=0)
    return float((hi - lo).max())


def touching_pairs(labels: np.ndarray, gap_px: int = 2) -> list[tuple[int, int]]:
    """Pairs ``(a, b)``, ``a < b``, of instance labels whose pixels come within ``gap_px``
    of each other along a row or a column."""
    labels = np.asarray(labels)
    pairs: set[tuple[int, int]] = set()
    for shift in range(1, gap_px + 1):
        for a, b in ((labels[:, :-shift], labels[:, shift:]),
                     (labels[:-shift], labels[shift:])):
            meet = (a > 0) & (b > 0) & (a != b)
            for u, v in zip(a[meet].ravel(), b[meet].ravel()):
                pairs.add((int(min(u, v)), int(max(u, v))))
    return sorted(pairs)


def offered_masks(labels: np.ndarray, join_touching: bool) -> list[tuple[int, ...]]:
    """The masks identification offers, as label tuples: every instance, then (with
    ``join_touching``) every touching pair."""
    singles = [(k,) for k in range(1, int(np.asarray(labels).max(initial=0)) + 1)]
    return singles + (touching_pairs(labels) if join_touching else [])


def identify(estimator: PoseEstimator, depth_m: np.ndarray, camera: Camera, labels: np.ndarray,
             object_ids: Sequence[str], config: IdentifyConfig | None = None,
             priors: Sequence[PoseEstimate | None] | None = None) -> list[Identified]:
    """Choose a mask of ``labels`` for each of ``object_ids`` and estimate its pose there
    (see the module docstring); answers in the order of ``object_ids``.

    ``priors``, one per object (None: none), are poses in this camera's frame known from
    before, the last frame's answers of a stream: an object whose prior still explains some
    instances (:func:`tracked`) keeps those when its pose there agrees at ``track_min`` or
    more; the others are identified among the rest, each among the masks near its prior
    (``track_radius``; none near: no instance).

    Raises:
        ValueError: labels of another shape than the depth image, unknown object ids (as
            :meth:`PoseEstimator.estimate`), priors not one per object or of other objects.
    """
    config = config or IdentifyConfig()
    labels = np.asarray(labels)
    depth = np.nan_to_num(np.asarray(depth_m, dtype=np.float32), nan=0.0, posinf=0.0)
    if labels.shape != depth.shape:
        raise ValueError(f"labels {labels.shape} and depth {depth.shape} differ in shape")
    if priors is None:
        return _search(estimator, depth, camera, labels, list(object_ids), config, {})
    if len(priors) != len(object_ids):
        raise ValueError(f"priors must be one per object ({len(object_ids)}), got "
                         f"{len(priors)}")
    for object_id, prior in zip(object_ids, priors):
        if prior is not None and prior.object_id != object_id:
            raise ValueError(f"the prior for {object_id!r} is a pose of {prior.object_id!r}")
    kept = tracked(estimator, depth, camera, labels, object_ids, priors, config)
    rest = [o for o in range(len(object_ids)) if o not in kept]
    held = np.isin(labels, [k for answer in kept.values() for k in answer.instances])
    near = {j: priors[o].t_obj2cam_m for j, o in enumerate(rest)
            if priors[o] is not None and priors[o].has_pose}
    found = dict(zip(rest, _search(estimator, depth, camera, np.where(held, 0, labels),
                                   [object_ids[o] for o in rest], config, near)))
    for o, answer in found.items():  # the held pixels are no one else's
        if answer.unlabelled is not None:
            found[o] = replace(answer, unlabelled=answer.unlabelled & ~held)
    return [kept[o] if o in kept else found[o] for o in range(len(object_ids))]


def _search(estimator: PoseEstimator, depth: np.ndarray, camera: Camera, labels: np.ndarray,
            object_ids: list[str], config: IdentifyConfig, near: dict[int, np.ndarray]
            ) -> list[Identified]:
    """:func:`identify` without priors; an object in ``near`` is offered only the masks whose
    median point lies within ``track_radius`` × its diameter of that position (metres, this
    camera's frame)."""
    if not object_ids:
        return []
    search = _Search(estimator, depth, camera, labels, object_ids, config, near)
    with estimator.settings(**search.trial_settings):
        chosen = search.first_choice()
        for _ in range(config.contest_rounds):
            contested = search.contest(chosen)
            if contested is None:
                break
            chosen = contested
        chosen, split = search.split_merged(chosen)
    final = search.grow(chosen, split)
    return search.answers(chosen, final, split)


class _Search:
    """One frame's identification: the offered masks, each object's ranking of them, the trials
    run so far (object, mask) → (estimate, agreement), and the time spent per object."""

    def __init__(self, estimator: PoseEstimator, depth: np.ndarray, camera: Camera,
                 labels: np.ndarray, object_ids: list[str], config: IdentifyConfig,
                 near: dict[int, np.ndarray]) -> None:
        start = time.perf_counter()
        self.estimator, self.depth, self.camera = estimator, depth, camera
        self.given = self.labels = labels  # labels: a copy once split-off parts get labels
        self.object_ids, self.config = object_ids, config
        self.offered = offered_masks(labels, config.join_touching)
        self.masks = [np.isin(labels, instances) for instances in self.offered]
        self.sources: dict[int, int] = {}  # a split-off part's label → its instance
        self.tries: dict[tuple[int, int], tuple[PoseEstimate, float]] = {}
        self.trial_settings = {"icp": "after" if config.refine_trials else "off",
                               "icp_starts": 1, "top_p_more": 0}
        extents = [mask_extent_m(depth, camera, mask) for mask in self.masks]
        diameters = [estimator.codebook(o).diameter_m for o in object_ids]
        centres = {m: _median_point(depth, camera, mask) for m, mask in enumerate(self.masks)
                   if near}
        pairs = [(o, m) for o in range(len(object_ids)) for m in range(len(self.offered))
                 if extents[m] <= config.extent_slack * diameters[o]
                 and (o not in near or np.linalg.norm(centres[m] - near[o])
                      <= config.track_radius * diameters[o])]
        self.ranked: list[list[tuple[float, int]]] = [[] for _ in object_ids]
        for (o, m), s in zip(pairs, self.similarity(pairs)):
            if s > -1.0:
                self.ranked[o].append((float(s), m))
        for candidates in self.ranked:
            candidates.sort(key=lambda c: -c[0])
        each_ms = 1e3 * (time.perf_counter() - start) / max(len(object_ids), 1)
        self.spent_ms = [each_ms] * len(object_ids)

    def similarity(self, pairs: list[tuple[int, int]]) -> np.ndarray:
        """The retrieval similarity of each (object, mask) pair."""
        return self.estimator.retrieval_similarity(
            self.depth, self.camera, [(self.object_ids[o], self.masks[m]) for o, m in pairs])

    def attempt(self, pairs: list[tuple[int, int]]) -> None:
        """The cascade on these (object, mask) pairs, in one batch, and their agreement."""
        found = self.estimator.estimate(self.depth, self.camera, [
            (self.object_ids[o], self.masks[m]) for o, m in pairs])
        begin = time.perf_counter()
        agreement = self.estimator.agreements(
            self.depth, self.camera, [(self.masks[m], e) for (_, m), e in zip(pairs, found)],
            self.config.inlier_factor)
        each_ms = 1e3 * (time.perf_counter() - begin) / max(len(pairs), 1)
        for (o, m), estimate, agrees in zip(pairs, found, agreement):
            self.tries[o, m] = estimate, float(agrees)
            self.spent_ms[o] += estimate.timings_ms.get("total", 0.0) + each_ms

    def first_choice(self) -> dict[int, int]:
        """Object → mask after trials on each object's ``candidates`` most similar masks; an
        object whose tried masks all went to others tries its next ones, those still free."""
        count = self.config.candidates
        self.attempt([(o, m) for o, candidates in enumerate(self.ranked)
                      for _, m in candidates[:count]])
        chosen = _assign(self.tries, self.offered)
        taken = {k for m in chosen.values() for k in self.offered[m]}
        retry = [(o, m) for o in range(len(self.object_ids)) if o not in chosen
                 for m in [m for _, m in self.ranked[o] if taken.isdisjoint(self.offered[m])]
                 [:count] if (o, m) not in self.tries]
        if retry:
            self.attempt(retry)
            rest = {(o, m): tried for (o, m), tried in self.tries.items()
                    if o not in chosen and taken.isdisjoint(self.offered[m])}
            chosen.update(_assign(rest, self.offered))
        return chosen

    def weak(self, chosen: dict[int, int]) -> list[int]:
        """The objects without a chosen mask or whose chosen pair agrees less than
        ``contest_below``."""
        return [o for o in range(len(self.object_ids)) if o not in chosen
                or self.tries[o, chosen[o]][1] < self.config.contest_below]

    def contest(self, chosen: dict[int, int]) -> dict[int, int] | None:
        """Every pair assigned again after the weak objects tried their next ``candidates``
        most similar masks, those others took included (None: nothing left to try)."""
        contest = [(o, m) for o in self.weak(chosen) for m in
                   [m for _, m in self.ranked[o] if (o, m) not in self.tries]
                   [: self.config.candidates]]
        if not contest:
            return None
        self.attempt(contest)  # the instance a weak object lacks is often one another took
        return _assign(self.tries, self.offered)

    def split_merged(self, chosen: dict[int, int]) -> tuple[dict[int, int], set[int]]:
        """The choice after the weak objects tried the parts of chosen masks their poses leave
        unexplained (:func:`_unexplained_parts`, :func:`_split_off`), and the instances parts
        left."""
        weak = self.weak(chosen)
        parts = _unexplained_parts(self.estimator, self.depth, self.camera, self.labels, chosen,
                                   self.tries, self.offered, weak, self.config)
        if not parts:
            return chosen, set()
        self.labels = self.labels.astype(np.int64)  # a copy, with room for the parts' labels
        base = len(self.offered)
        for j, (_, parent, part) in enumerate(parts):
            self.offered.append((int(self.labels.max()) + 1 + j,))
            self.masks.append(part)
            self.sources[self.offered[-1][0]] = parent
        trials = [(o, base + j) for j, (owner, _, _) in enumerate(parts) for o in weak
                  if o != owner]
        by_part: dict[int, list[tuple[float, int]]] = {}
        for (o, m), s in zip(trials, self.similarity(trials)):
            if s > -1.0:
                by_part.setdefault(m, []).append((float(s), o))
                self.ranked[o].append((float(s), m))
        self.attempt([(o, m) for m, objects in by_part.items()  # the most similar weak objects
                      for _, o in sorted(objects, reverse=True)[: self.config.candidates]])
        return _split_off(self.tries, chosen, parts, base, weak, self.labels, self.offered)

    def grow(self, chosen: dict[int, int], split: set[int]
             ) -> dict[int, tuple[tuple[int, ...], np.ndarray | None]]:
        """Object → (instances, unlabelled pixels) of its final mask: the chosen masks grown by
        what their poses explain (:func:`_grown`), the poses estimated again on the grown
        masks, and with the estimator's own settings where those could answer otherwise, up
        to :data:`_GROW_ROUNDS` rounds (``tries`` holds the new poses)."""
        final = {o: (self.offered[m], None) for o, m in chosen.items()}
        rerun = [o for o, m in chosen.items()
                 if _differs_with_own_settings(self.tries[o, m][0], self.estimator.config,
                                               self.trial_settings["icp"])
                 or not split.isdisjoint(self.offered[m])]
        posed = sorted(chosen, key=lambda o: -self.tries[o, chosen[o]][1])  # best agreeing first
        for _ in range(_GROW_ROUNDS):
            begin = time.perf_counter()
            grown = _grown(self.estimator, self.depth, self.camera, self.labels, final,
                           {o: self.tries[o, chosen[o]][0] for o in posed}, self.config)
            for o in chosen:
                self.spent_ms[o] += 1e3 * (time.perf_counter() - begin) / len(chosen)
            final.update(grown)
            rerun = sorted(set(rerun) | set(grown))
            if not rerun:
                break
            estimates = self.estimator.estimate(self.depth, self.camera, [
                (self.object_ids[o], _mask_of(self.labels, *final[o])) for o in rerun])
            for o, estimate in zip(rerun, estimates):
                self.tries[o, chosen[o]] = estimate, self.tries[o, chosen[o]][1]
                self.spent_ms[o] += estimate.timings_ms.get("total", 0.0)
            if not grown:
                break
            # Only a new pose explains more: a mask that did not grow cannot grow on its old
            # pose (the others only take instances away from it).
            posed, rerun = [o for o in posed if o in rerun], []
        return final

    def answers(self, chosen: dict[int, int],
                final: dict[int, tuple[tuple[int, ...], np.ndarray | None]], split: set[int]
                ) -> list[Identified]:
        """Each object's :class:`Identified`, in the order of ``object_ids``."""
        answers = []
        for o, object_id in enumerate(self.object_ids):
            tried = tuple(tuple(self.sources.get(k, k) for k in self.offered[m])
                          for oo, m in self.tries if oo == o)
            if o not in chosen:
                answers.append(Identified(object_id, (), PoseEstimate(
                    object_id, "no_instance", timings_ms={"identify": self.spent_ms[o],
                                                          "total": self.spent_ms[o]},
                    message="no predicted instance can be this object (none, or every one "
                    "wider than the object or taken by another)"), tried))
                continue
            m = chosen[o]
            estimate, agreement = self.tries[o, m]
            spent = estimate.timings_ms.get("total", 0.0)
            timings = {**estimate.timings_ms, "identify": self.spent_ms[o] - spent,
                       "total": self.spent_ms[o]}
            instances, unlabelled = final[o]
            original = tuple(sorted({self.sources.get(k, k) for k in instances}))
            removed = (np.isin(self.given, original) & ~np.isin(self.labels, instances)
                       if split else None)
            answers.append(Identified(
                object_id, original, replace(estimate, timings_ms=timings), tried,
                next(s for s, mm in self.ranked[o] if mm == m), agreement, unlabelled,
                removed if removed is not None and removed.any() else None))
        return answers


def tracked(estimator: PoseEstimator, depth_m: np.ndarray, camera: Camera, labels: np.ndarray,
            object_ids: Sequence[str], priors: Sequence[PoseEstimate | None],
            config: IdentifyConfig | None = None) -> dict[int, Identified]:
    """Object index → answer for the objects whose prior pose still holds: the instances of
    which the prior explains (:meth:`PoseEstimator.explained`, ``inlier_factor``) at least
    ``grow_share`` of the pixels, where the cascade's pose (the estimator's own settings)
    agrees at ``track_min`` or more; an instance two priors claim goes to the better
    agreeing one, and the other is not kept (an object that moved, or was hidden, is
    identified as usual)."""
    config = config or IdentifyConfig()
    start = time.perf_counter()
    posed = [o for o, prior in enumerate(priors) if prior is not None and prior.has_pose]
    if not posed:
        return {}
    explained = estimator.explained(depth_m, camera, [priors[o] for o in posed],
                                    config.inlier_factor)
    sizes = np.bincount(labels.ravel(), minlength=int(labels.max(initial=0)) + 1)
    claims = {}
    for o, pixels in zip(posed, explained):
        instances = tuple(_explained_instances(labels, sizes, pixels, config.grow_share))
        if instances:
            claims[o] = instances
    if not claims:
        return {}
    masks = {o: np.isin(labels, instances) for o, instances in claims.items()}
    found = estimator.estimate(depth_m, camera, [(object_ids[o], masks[o]) for o in claims])
    agreement = estimator.agreements(depth_m, camera, [(masks[o], e) for o, e
                                                       in zip(claims, found)],
                                     config.inlier_factor)
    estimated_ms = sum(e.timings_ms.get("total", 0.0) for e in found)
    each_ms = max(1e3 * (time.perf_counter() - start) - estimated_ms, 0.0) / len(claims)
    kept: dict[int, Identified] = {}
    held: set[int] = set()
    for agrees, o, estimate in sorted(zip(agreement, claims, found), key=lambda c: -c[0]):
        if agrees < config.track_min or not held.isdisjoint(claims[o]):
            continue
        held.update(claims[o])
        total = estimate.timings_ms.get("total", 0.0) + each_ms
        kept[o] = Identified(object_ids[o], claims[o], replace(estimate, timings_ms={
            **estimate.timings_ms, "identify": each_ms, "total": total}),
            (claims[o],), -1.0, float(agrees), tracked=True)
    return kept


def _explained_instances(labels: np.ndarray, sizes: np.ndarray, pixels: np.ndarray,
                         share: float) -> list[int]:
    """The instances of ``labels`` (``sizes``: their pixel counts, by label) of which
    ``pixels`` hold at least ``share``; labels without pixels are none of them."""
    counts = np.bincount(labels[pixels], minlength=len(sizes))
    return [int(k) + 1 for k in np.flatnonzero((counts[1:] >= share * sizes[1:])
                                               & (sizes[1:] > 0))]


def _median_point(depth: np.ndarray, camera: Camera, mask: np.ndarray) -> np.ndarray:
    """(3,) the median of a mask's points in metres (camera frame; inf without a reading)."""
    valid = mask & (depth > 0)
    if not valid.any():
        return np.full(3, np.inf)
    return np.median(camera.backproject(depth, valid), axis=0)


def _unexplained_parts(estimator: PoseEstimator, depth: np.ndarray, camera: Camera,
                       labels: np.ndarray, chosen: dict[int, int],
                       tries: dict[tuple[int, int], tuple[PoseEstimate, float]],
                       offered: list[tuple[int, ...]], weak: list[int], config: IdentifyConfig
                       ) -> list[tuple[int, int, np.ndarray]]:
    """(owner, instance, (H, W) bool part) for each connected part of a chosen mask's instance
    that its pose leaves unexplained (depth farther than ``outlier_factor`` × d from the render, or
    outside it, by more than :data:`_SPLIT_MARGIN_PX`) and that holds at least ``split_min``
    of the mask: where two objects the segmenter merged into one instance lie (none without
    weak objects, or with ``split_min`` 1)."""
    owners = list(chosen)
    if not weak or not owners or config.split_min >= 1.0:
        return []
    explained = estimator.explained(depth, camera, [tries[o, chosen[o]][0] for o in owners],
                                    estimator.config.outlier_factor)
    kernel = np.ones((2 * _SPLIT_MARGIN_PX + 1,) * 2, dtype=np.uint8)
    parts = []
    for o, pixels in zip(owners, explained):
        mask = np.isin(labels, offered[chosen[o]])
        smallest = max(config.split_min * mask.sum(), 1)
        covered = cv2.dilate(pixels.astype(np.uint8), kernel) > 0
        for k in offered[chosen[o]]:
            rest = cv2.morphologyEx(((labels == k) & ~covered).astype(np.uint8), cv2.MORPH_OPEN,
                                    kernel)
            count, pieces, stats, _ = cv2.connectedComponentsWithStats(rest, connectivity=4)
            parts += [(o, k, pieces == j) for j in range(1, count)
                      if stats[j, cv2.CC_STAT_AREA] >= smallest]
    return parts


def _split_off(tries: dict[tuple[int, int], tuple[PoseEstimate, float]], chosen: dict[int, int],
               parts: list[tuple[int, int, np.ndarray]], base: int, weak: list[int],
               labels: np.ndarray, offered: list[tuple[int, ...]]
               ) -> tuple[dict[int, int], set[int]]:
    """The weak objects' best trials on the split-off parts (``offered[base:]``), best first,
    a part to one object, where it agrees more than the object's chosen mask (or it has
    none) and at least half its pixels: the part then gets its own label in ``labels`` (in
    place) and leaves its instance. Returns the new choice of masks and the instances parts
    left."""
    chosen = dict(chosen)
    split: set[int] = set()
    fits = sorted(((tries[o, m][1], o, m) for o in weak for m in range(base, len(offered))
                   if (o, m) in tries and tries[o, m][0].has_pose
                   and parts[m - base][0] != o), reverse=True)
    placed: set[int] = set()
    for agreement, o, m in fits:
        current = tries[o, chosen[o]][1] if o in chosen else 0.0
        if m in placed or agreement <= max(current, 0.5) or (
                o in chosen and chosen[o] >= base):
            continue
        _, parent, part = parts[m - base]
        labels[part] = offered[m][0]
        split.add(parent)
        chosen[o] = m
        placed.add(m)
    return chosen, split


def _grown(estimator: PoseEstimator, depth: np.ndarray, camera: Camera, labels: np.ndarray,
           masks: dict[int, tuple[tuple[int, ...], np.ndarray | None]],
           estimates: dict[int, PoseEstimate], config: IdentifyConfig
           ) -> dict[int, tuple[tuple[int, ...], np.ndarray]]:
    """Object → (instances, unlabelled pixels) of the masks that grow, of ``masks`` (object →
    its instances and unlabelled pixels): each takes the instances of no mask whose pixels its
    pose in ``estimates`` explains (:meth:`PoseEstimator.explained`) for at least
    ``grow_share``, in the order of ``estimates`` (an instance to one object), and the pixels
    of no instance it explains; a mask that would grow by less than :data:`_GROW_MIN` of its
    pixels stays as it is."""
    if config.grow_share >= 1.0 or not estimates:
        return {}
    explained = estimator.explained(depth, camera, list(estimates.values()),
                                    config.inlier_factor)
    taken = {k for instances, _ in masks.values() for k in instances}
    sizes = np.bincount(labels.ravel(), minlength=int(labels.max(initial=0)) + 1)
    grown = {}
    for o, pixels in zip(estimates, explained):
        instances, unlabelled = masks[o]
        extra = [k for k in _explained_instances(labels, sizes, pixels, config.grow_share)
                 if k not in taken]
        more = pixels & (labels == 0)
        if unlabelled is not None:
            more &= ~unlabelled
        before = sizes[list(instances)].sum() + (0 if unlabelled is None else unlabelled.sum())
        if sizes[extra].sum() + more.sum() < _GROW_MIN * before:
            continue
        taken.update(extra)
        grown[o] = (tuple(sorted((*instances, *extra))),
                    more if unlabelled is None else unlabelled | more)
    return grown


def _mask_of(labels: np.ndarray, instances: tuple[int, ...], unlabelled: np.ndarray | None
             ) -> np.ndarray:
    """(H, W) bool: ``instances``' pixels of ``labels`` and the ``unlabelled`` ones."""
    mask = np.isin(labels, instances)
    return mask | unlabelled if unlabelled is not None else mask


def _differs_with_own_settings(trial: PoseEstimate, own: EstimatorConfig, trial_icp: str
                               ) -> bool:
    """Whether the cascade with the estimator's own settings could answer otherwise than this
    trial did: another ICP mode, or a selection that did not fit (its best outlier ratio above
    ``more_above_ratio``), where the own settings try more hypotheses or ICP starts."""
    if own.icp != trial_icp:
        return True
    if not trial.hypotheses or trial.hypotheses[0].outlier_ratio <= own.more_above_ratio:
        return False
    return own.top_p_more > own.top_p or (own.icp == "after" and own.icp_starts > 1)


def _assign(tries: dict[tuple[int, int], tuple[PoseEstimate, float]],
            offered: list[tuple[int, ...]]) -> dict[int, int]:
    """Object → offered mask, the pairs of highest agreement first, one object per instance
    and one mask per object; then two objects exchange their masks wherever both were tried
    on the other's and the exchange agrees more in sum (two near-identical objects: the best
    pair first can give each the other's mask)."""
    chosen: dict[int, int] = {}
    taken: set[int] = set()
    for (o, m), (estimate, _) in sorted(tries.items(), key=lambda item: -item[1][1]):
        if o not in chosen and taken.isdisjoint(offered[m]) and estimate.has_pose:
            chosen[o] = m
            taken.update(offered[m])

    def agreement(o: int, m: int) -> float:
        tried = tries.get((o, m))
        return tried[1] if tried is not None and tried[0].has_pose else -np.inf

    exchanged = True
    while exchanged:
        exchanged = False
        for a, b in itertools.combinations(sorted(chosen), 2):
            ma, mb = chosen[a], chosen[b]
            if agreement(a, mb) + agreement(b, ma) > agreement(a, ma) + agreement(b, mb) + 1e-9:
                chosen[a], chosen[b], exchanged = mb, ma, True
    return chosen

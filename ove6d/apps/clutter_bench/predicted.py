"""``ove6d bench --masks predicted``: the targets' masks from the segmenter, not the simulator.

Each frame is segmented once (:class:`InstanceSegmenter`); which instance is a target's is
decided by ``--identity``: ``verify`` runs :func:`ove6d.identification.identify` once per frame
for each OVE6D method, with its own estimator (its poses are that method's answers, so each
OVE6D column is the whole loop of that method); the peers estimate on the instances the first
OVE6D method listed chose and are charged its identification time (``identify`` in their
timings, so that the methods' times stay comparable); ``overlap`` takes the instance
overlapping the target's true mask most (what the paper's protocol does to isolate mask
quality). Either way every target is scored; one without an instance gets an empty mask (no
pose). The right instance for a target is the one overlapping its true visible mask most (none
when nothing overlaps it); a target's mask is right when it holds its right instance and every
instance in it overlaps that target's true mask more than any other's (identification may join
two touching instances, and split off the part of an instance another object's pose does not
explain: a split instance counts its part in the mask).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from ove6d.apps.clutter_bench.config import PEERS, BenchConfig
from ove6d.apps.clutter_bench.frames import Frame
from ove6d.estimator import PoseEstimate, PoseEstimator
from ove6d.identification import identify
from ove6d.segmentation.segmenter import InstanceSegmenter


def best_overlap(labels: np.ndarray, mask: np.ndarray) -> int:
    """The instance of ``labels`` with the most pixels in ``mask`` (0: none)."""
    counts = np.bincount(labels[mask].ravel(), minlength=1)
    counts[0] = 0
    return int(counts.argmax()) if counts.max() > 0 else 0


def holds_only(labels: np.ndarray, mask: np.ndarray, true_masks: list[np.ndarray], i: int
               ) -> bool:
    """Whether every instance's share of ``mask`` (its pixels of each label of ``labels``; an
    instance split by identification counts its part only) overlaps true mask ``i`` more than
    any other of ``true_masks``."""
    pieces = np.bincount(labels[mask].ravel(), minlength=int(labels.max(initial=0)) + 1)
    overlap = np.array([np.bincount(labels[mask & m].ravel(), minlength=len(pieces))
                        for m in true_masks])
    return all(overlap[:, k].argmax() == i and overlap[i, k] > 0
               for k in np.flatnonzero(pieces[1:]) + 1)


class PredictedMasks:
    """Segmentation and identity for the frames of one bench part."""

    def __init__(self, config: BenchConfig) -> None:
        self.config = config
        self.segmenter = InstanceSegmenter(config.segmenter)
        self.segment_ms: list[float] = []

    def apply(self, frame: Frame, estimators: dict[str, PoseEstimator]
              ) -> tuple[Frame, dict[str, list[PoseEstimate]], list[dict]]:
        """The frame with predicted target masks (the first OVE6D method's with ``verify``), the
        identifying methods' answers (``verify``: every OVE6D method's; none with
        ``overlap``), and one identity row per target and identifying method."""
        start = time.perf_counter()
        labels = self.segmenter.segment(frame.depth_m, frame.camera).labels
        self.segment_ms.append(1e3 * (time.perf_counter() - start))
        right = [best_overlap(labels, t.mask) for t in frame.targets]
        names = [t.name for t in frame.targets]
        trues = [t.mask for t in frame.targets]
        answers: dict[str, list[PoseEstimate]] = {}
        choices: dict[str, tuple[list[tuple[int, ...]], list[np.ndarray]]] = {}
        if self.config.identity == "overlap":
            chosen = [(r,) if r else () for r in right]
            choices["overlap"] = chosen, [np.isin(labels, c) for c in chosen]
        else:
            for by in [m for m in self.config.methods if m not in PEERS]:
                found = identify(estimators[by], frame.depth_m, frame.camera, labels, names,
                                 self.config.identify)
                choices[by] = [a.instances for a in found], [a.mask(labels) for a in found]
                answers[by] = [a.estimate for a in found]
        rows = [{"scene": frame.scene_id, "im_id": frame.im_id, "object": t.name,
                 "visible_fraction": t.visible, "identified_by": by, "instances": list(c),
                 "right_instance": r,
                 "correct": bool(r and r in c and holds_only(labels, m, trues, i))}
                for by, (chosen, masks) in choices.items()
                for i, (t, c, r, m) in enumerate(zip(frame.targets, chosen, right, masks))]
        _, masks = next(iter(choices.values()))
        targets = [replace(t, mask=m) for t, m in zip(frame.targets, masks)]
        return replace(frame, targets=targets), answers, rows


def charge_identification(poses: dict[str, list[PoseEstimate]],
                          found: dict[str, list[PoseEstimate]]) -> None:
    """Add the ``identify`` time of the first identifying method in ``found``, target by
    target, to the answers in ``poses`` of every method that did not identify (the peers, on
    that method's instances; in place; nothing to do without ``found``)."""
    if not found:
        return
    cost = [a.timings_ms.get("identify", 0.0) for a in next(iter(found.values()))]
    for method in [m for m in poses if m not in found]:
        poses[method] = [replace(e, timings_ms={**e.timings_ms, "identify": c,
                                                "total": e.timings_ms["total"] + c})
                         for e, c in zip(poses[method], cost)]


def identity_summary(rows: list[dict]) -> dict:
    """Share of targets given the right instance, per identifying method: all, ≥ 30 %
    visible, and the targets that have a right instance at all (segmented)."""
    summary = {}
    for by in sorted({r["identified_by"] for r in rows}):
        mine = [r for r in rows if r["identified_by"] == by]
        seen = [r for r in mine if r["visible_fraction"] >= 0.3]
        segmented = [r for r in mine if r["right_instance"]]
        summary[by] = {"targets": len(mine), "correct": _share(mine),
                       "targets_visible_0.3": len(seen), "correct_visible_0.3": _share(seen),
                       "segmented": len(segmented), "correct_of_segmented": _share(segmented)}
    return summary


def _share(rows: list[dict]) -> float | None:
    return float(np.mean([r["correct"] for r in rows])) if rows else None

"""Scores of the benchmark: one row per (target, method) and their summaries.

Metrics as BOP'19 defines them (:mod:`ove6d.metrics`): ADD(-S) recall at 0.1·d; AR_VSD,
AR_MSSD and AR_MSPD over BOP's threshold grids and AR, their mean; symmetry-aware rotation
and translation errors (medians); the median time per target. A target without an estimate
is a miss for every recall.
"""

from __future__ import annotations

import numpy as np

from ove6d.apps.clutter_bench.frames import Frame, Target
from ove6d.apps.score_threshold import flag_scores
from ove6d.estimator import PoseEstimate
from ove6d.metrics import (
    MSPD_THRESHOLDS_PX,
    MSSD_THRESHOLDS,
    VSD_THRESHOLDS,
    add_or_adds_error,
    mspd_error,
    mssd_error,
    recall,
    rotation_error,
    translation_error,
    vsd_errors,
)
from ove6d.render import MeshRenderer

VISIBILITY_BINS = ((0.1, 0.3), (0.3, 0.5), (0.5, 0.7), (0.7, 0.9), (0.9, 1.01))
ERROR_COLUMNS = ("add_d", "mssd_d", "mspd_px", "vsd_ar", "rotation_deg", "translation_mm")


def score_target(frame: Frame, target: Target, obj, method: str, estimate: PoseEstimate,
                 renderer: MeshRenderer, index: int, gt_depth_m: np.ndarray) -> dict:
    """One ``targets.csv`` row: errors of ``estimate`` against the target's ground truth
    (``obj`` its model, ``index`` its mesh in ``renderer``, ``gt_depth_m`` its rendering at
    the true pose). ``vsd_ar`` is the target's recall over the VSD τ × θ grid."""
    row = {"scene": frame.scene_id, "im_id": frame.im_id, "object": obj.name,
           "family": getattr(obj, "family", "user"), "visible_fraction": target.visible,
           "method": method, "status": estimate.status, "score": estimate.score,
           "ms": estimate.timings_ms["total"]}
    if not estimate.has_pose:
        return {**row, **dict.fromkeys(ERROR_COLUMNS, float("nan"))}
    R, t, camera = estimate.R_obj2cam, estimate.t_obj2cam_m, frame.camera
    points, d = obj.mesh.vertices, obj.diameter_m
    est_depth = renderer.render(camera, R[None], t[None], [index]).depth_m
    vsd = vsd_errors(frame.depth_m, est_depth, gt_depth_m, camera.K, d)
    return {**row,
            "add_d": add_or_adds_error(R, t, target.R_gt, target.t_gt, points, obj.symmetry) / d,
            "mssd_d": mssd_error(R, t, target.R_gt, target.t_gt, points, obj.symmetry) / d,
            "mspd_px": mspd_error(R, t, target.R_gt, target.t_gt, points, camera.K,
                                  obj.symmetry) * 640 / camera.width,
            "vsd_ar": recall(vsd[None], VSD_THRESHOLDS),
            "rotation_deg": float(np.rad2deg(rotation_error(R, target.R_gt, obj.symmetry))),
            "translation_mm": 1000 * translation_error(t, target.t_gt)}


def summarize(rows: list[dict]) -> dict:
    """Recalls, ARs, median errors, times (:func:`time_summary`) and the target count of a set
    of rows."""
    if not rows:
        return {"targets": 0}
    column = {k: np.array([r[k] for r in rows], dtype=np.float64) for k in ERROR_COLUMNS + ("ms",)}
    ar = {"ar_vsd": float(np.nan_to_num(column["vsd_ar"], nan=0.0).mean()),
          "ar_mssd": recall(column["mssd_d"], MSSD_THRESHOLDS),
          "ar_mspd": recall(column["mspd_px"], MSPD_THRESHOLDS_PX)}
    return {"targets": len(rows), "add_recall": recall(column["add_d"], 0.1),
            "ar": float(np.mean(list(ar.values()))), **ar,
            "rotation_median_deg": float(np.nanmedian(column["rotation_deg"])),
            "translation_median_mm": float(np.nanmedian(column["translation_mm"])),
            **time_summary(column["ms"]), **ok_flag_scores(rows)}


def time_summary(ms: np.ndarray) -> dict:
    """``ms_median``, ``ms_mean``, ``ms_p90`` and ``ms_max`` of times per object: what one
    object usually costs, what thousands cost on average, and the tail."""
    return {"ms_median": float(np.median(ms)), "ms_mean": float(np.mean(ms)),
            "ms_p90": float(np.percentile(ms, 90)), "ms_max": float(np.max(ms))}


def ok_flag_scores(rows: list[dict]) -> dict:
    """How far status "ok" can be trusted: ``ok_precision``, the share of "ok" answers that
    are right (ADD(-S) < 0.1·d), and ``ok_recall``, the share of right answers that are "ok"
    (NaN when there are none); ``ok_share``, the share of targets answered "ok"."""
    ok = np.array([r["status"] == "ok" for r in rows])
    right = np.array([r["add_d"] < 0.1 for r in rows])  # NaN (no pose) compares False
    share, precision, recall = flag_scores(ok, right)
    return {"ok_share": share, "ok_precision": precision, "ok_recall": recall}


def aggregate(rows: list[dict]) -> dict:
    """Summaries of one method's rows: all targets, those ≥ 30 % visible, and per
    visible-fraction bin."""
    visible = [r for r in rows if r["visible_fraction"] >= 0.3]
    return {"all": summarize(rows), "visible_0.3": summarize(visible),
            "bins": {bin_label(lo, hi): summarize(
                [r for r in rows if lo <= r["visible_fraction"] < hi])
                for lo, hi in VISIBILITY_BINS}}


def bin_label(lo: float, hi: float) -> str:
    """``"0.1-0.3"``, …, ``"0.9-1.0"``."""
    return f"{lo:.1f}-{min(hi, 1.0):.1f}"

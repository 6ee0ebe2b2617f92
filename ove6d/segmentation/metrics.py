"""Instance segmentation scored as UOIS does (Xie et al.; Dave et al. 2019's P/R/F).

Predicted and true instances are matched one-to-one by the Hungarian algorithm on their
F-measure. Overlap precision = matched intersection pixels / all predicted object pixels,
recall = the same / all true object pixels, F their harmonic mean. Boundary P/R/F: the same
over boundary pixels, a boundary pixel counting as matched when the other mask's boundary lies
within ``ceil(0.003 · image diagonal)`` pixels (3 px at 640×480). An object is *detected* when
its matched F exceeds 0.75 (UOIS's strict threshold). Empty cases as UOIS: no prediction and
objects → P 1, R 0, F 0; predictions and no object → P 0, R 1, F 0; neither → 1, 1, 1.

Convention: label images (H, W) integer, 0 = not an object (background, table, tote),
any other value one instance. A boundary pixel is an object pixel with a 4-neighbour outside
its instance (the image border does not count as outside).
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

DETECTED_F = 0.75


def boundary_tolerance_px(shape: tuple[int, int]) -> int:
    """Boundary matching radius for an image of ``shape`` (UOIS: 0.3 % of the diagonal)."""
    return int(np.ceil(0.003 * np.hypot(*shape)))


def boundary_map(mask: np.ndarray) -> np.ndarray:
    """(H, W) bool inner boundary of a bool mask (see the module's Convention)."""
    mask = np.asarray(mask, dtype=bool)
    inner = mask.copy()
    inner[1:, :] &= mask[:-1, :]
    inner[:-1, :] &= mask[1:, :]
    inner[:, 1:] &= mask[:, :-1]
    inner[:, :-1] &= mask[:, 1:]
    return mask & ~inner


def segmentation_scores(predicted: np.ndarray, true: np.ndarray) -> dict:
    """UOIS metrics of one image.

    Args:
        predicted: (H, W) integer label image (0 = not an object), the segmentation scored.
        true: (H, W) integer label image of the true instances, likewise.

    Returns:
        ``overlap_p/r/f``, ``boundary_p/r/f`` (floats), ``objects`` (true instances),
        ``predicted_objects``, ``detected`` (true instances matched with F > 0.75), and per
        true instance in increasing label order: ``true_ids`` (n,), ``object_f`` (n,) its
        matched Overlap F (0 unmatched) and ``matched_ids`` (n,) the predicted label matched
        to it (0 none).

    Raises:
        ValueError: shapes differ or arrays are not 2-D integer images.
    """
    predicted, true = _check_labels(predicted, "predicted"), _check_labels(true, "true")
    if predicted.shape != true.shape:
        raise ValueError(f"predicted {predicted.shape} and true {true.shape} labels differ in "
                         "shape")
    true_ids = np.unique(true[true > 0])
    pred_ids = np.unique(predicted[predicted > 0])
    result = {"objects": len(true_ids), "predicted_objects": len(pred_ids), "detected": 0,
              "true_ids": true_ids, "object_f": np.zeros(len(true_ids)),
              "matched_ids": np.zeros(len(true_ids), dtype=np.int64)}
    if not len(pred_ids) or not len(true_ids):
        p, r, f = (1.0, 0.0, 0.0) if len(true_ids) else (0.0, 1.0, 0.0) if len(pred_ids) \
            else (1.0, 1.0, 1.0)
        return {**result, "overlap_p": p, "overlap_r": r, "overlap_f": f, "boundary_p": p,
                "boundary_r": r, "boundary_f": f}
    t_index = np.searchsorted(true_ids, true)
    p_index = np.searchsorted(pred_ids, predicted)
    both = (true > 0) & (predicted > 0)
    nt, npred = len(true_ids), len(pred_ids)
    intersection = np.bincount(t_index[both] * npred + p_index[both],
                               minlength=nt * npred).reshape(nt, npred).astype(np.float64)
    true_px = np.bincount(t_index[true > 0], minlength=nt).astype(np.float64)
    pred_px = np.bincount(p_index[predicted > 0], minlength=npred).astype(np.float64)
    F = 2 * intersection / (true_px[:, None] + pred_px[None, :])
    rows, cols = linear_sum_assignment(F, maximize=True)
    matched = F[rows, cols] > 0
    rows, cols = rows[matched], cols[matched]
    result["object_f"][rows] = F[rows, cols]
    result["matched_ids"][rows] = pred_ids[cols]
    result["detected"] = int(np.sum(F[rows, cols] > DETECTED_F))
    overlap = _prf(intersection[rows, cols].sum(), pred_px.sum(), true_px.sum())
    radius = boundary_tolerance_px(true.shape)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    pred_boundary_px = sum(int(boundary_map(predicted == i).sum()) for i in pred_ids)
    true_boundary_px = sum(int(boundary_map(true == i).sum()) for i in true_ids)
    tp_p = tp_r = 0
    for r, c in zip(rows, cols):
        bp = boundary_map(predicted == pred_ids[c])
        bt = boundary_map(true == true_ids[r])
        tp_p += int((bp & _dilate(bt, kernel)).sum())
        tp_r += int((bt & _dilate(bp, kernel)).sum())
    p_b = tp_p / pred_boundary_px if pred_boundary_px else 0.0
    r_b = tp_r / true_boundary_px if true_boundary_px else 0.0
    boundary = (p_b, r_b, _f(p_b, r_b))
    return {**result, "overlap_p": overlap[0], "overlap_r": overlap[1], "overlap_f": overlap[2],
            "boundary_p": boundary[0], "boundary_r": boundary[1], "boundary_f": boundary[2]}


def _prf(tp: float, predicted: float, true: float) -> tuple[float, float, float]:
    p = tp / predicted if predicted else 0.0
    r = tp / true if true else 0.0
    return p, r, _f(p, r)


def _f(p: float, r: float) -> float:
    return 2 * p * r / (p + r) if p + r > 0 else 0.0


def _dilate(mask: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    return cv2.dilate(mask.astype(np.uint8), kernel).astype(bool)


def _check_labels(labels: np.ndarray, name: str) -> np.ndarray:
    labels = np.asarray(labels)
    if labels.ndim != 2 or not np.issubdtype(labels.dtype, np.integer):
        raise ValueError(f"{name} labels must be a 2-D integer image, got {labels.dtype} "
                         f"{labels.shape}")
    return labels

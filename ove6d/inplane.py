"""In-plane angle search: align a codebook view's crop to the query crop by rotating it about
the crop centre, scored by depth agreement (the crop-space twin of the outlier ratio).

The network regresses one angle per retrieved view; when it is off (a weak in-plane head, a
near-symmetric silhouette), a brute-force search over angles on the preprocessed crops finds the
rotation that makes the two depth crops agree, for a fraction of a render's cost.

Convention: crops as in :mod:`ove6d.preprocess` (normalised depth in diameters, 0 = background);
angles as in :func:`ove6d.network.rotate_images` (``query ≈ rotate(view, θ)``: content at offset
p from the centre moves to ``Rot(θ) p``), radians. Rotation resamples nearest-neighbour so that
object edges never blend with the background.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

MAX_RESAMPLED = 1 << 22
"""Most resampled pixels the coarse search holds at once (each a few bytes in several arrays)."""


def rotation_indices(size: int, theta_rad: np.ndarray, pixels: np.ndarray | None = None
                     ) -> np.ndarray:
    """Gather indices (A, P) into a flattened (size, size) image that rotate it by each angle,
    evaluated at the flat output ``pixels`` (P,) (default: all size²); pixels that come from
    outside the image index ``size²`` (a zero the caller appends)."""
    pixels = np.arange(size * size) if pixels is None else np.asarray(pixels)
    c = (size - 1) / 2
    y, x = np.divmod(pixels, size)
    x, y = (x - c).astype(np.float32), (y - c).astype(np.float32)
    theta = np.asarray(theta_rad, dtype=np.float32)[:, None]
    cos, sin = np.cos(theta), np.sin(theta)
    x_in = np.rint(c + cos * x + sin * y).astype(np.int32)  # the source is Rot(-θ) p
    y_in = np.rint(c - sin * x + cos * y).astype(np.int32)
    inside = (x_in >= 0) & (x_in < size) & (y_in >= 0) & (y_in < size)
    return np.where(inside, y_in * size + x_in, size * size)


def alignment_scores(query: np.ndarray, views: np.ndarray, theta_rad: np.ndarray,
                     tolerance: float) -> np.ndarray:
    """Agreement (K, A) of ``query`` (S, S) with each of ``views`` (K, S, S) rotated by each of
    its angles ``theta_rad`` (K, A), or by each of the angles (A,) shared by all: pixels where
    both crops show the object within ``tolerance`` (diameters) of each other, as a fraction of
    the union of their silhouettes.

    Only the query's object pixels are resampled (inliers can only lie there); a view's
    silhouette area is taken before rotation (rotation preserves it up to resampling).
    """
    k, size = len(views), query.shape[0]
    on = np.flatnonzero(query > 0)
    if len(on) == 0:  # (K, A) either way: shared angles (A,) or per view (K, A)
        return np.zeros((k, np.shape(theta_rad)[-1]))
    flat = np.concatenate([views.reshape(k, -1), np.zeros((k, 1), views.dtype)], axis=1)
    if theta_rad.ndim == 1:  # angles shared by every view: one index map per angle
        rotated = flat[:, rotation_indices(size, theta_rad, on)]  # (K, A, P)
    else:
        index = rotation_indices(size, theta_rad.reshape(-1), on).reshape(k, -1, len(on))
        rotated = np.take_along_axis(flat[:, None, :], index, axis=2)
    # |q − v| <= tolerance as v in [lo, hi], with lo above 0 so that background (0) is out:
    # two comparisons of the gathered values, no temporaries of their differences
    q = query.reshape(-1)[on]
    lo = np.maximum(q - tolerance, np.finfo(np.float32).tiny).astype(rotated.dtype)
    hi = (q + tolerance).astype(rotated.dtype)
    inlier = np.count_nonzero((rotated >= lo) & (rotated <= hi), axis=2)
    view_area = np.count_nonzero(views.reshape(k, -1) > 0, axis=1)[:, None]
    union = np.maximum(len(on) + view_area - np.count_nonzero(rotated > 0, axis=2), 1)
    return inlier / union


def search_inplane(query: np.ndarray, views: np.ndarray, theta_rad: np.ndarray,
                   tolerance: float = 0.1, coarse_step_deg: float = 10.0,
                   fine_steps_deg: Sequence[float] = (5.0, 2.5)) -> tuple[np.ndarray, np.ndarray]:
    """Best in-plane angle per view and its alignment score.

    A coarse search on half-resolution crops over all angles (every ``coarse_step_deg``, plus
    each view's initial angle), then at full resolution ±each fine step around the best.

    Args:
        query: (S, S) query crop. views: (K, S, S) codebook crops. theta_rad: (K,) initial
            angles (the network's regression). tolerance: depth agreement, in diameters.

    Returns:
        ``(theta_rad (K,), score (K,))``, scores in [0, 1].
    """
    query = np.asarray(query, dtype=np.float32)
    views = np.asarray(views, dtype=np.float32)
    theta_rad = np.asarray(theta_rad, dtype=np.float64).reshape(-1)
    if views.ndim != 3 or views.shape[1:] != query.shape or len(theta_rad) != len(views):
        raise ValueError(f"search_inplane: query {query.shape}, views {views.shape} and "
                         f"{len(theta_rad)} angles do not match")
    if not coarse_step_deg > 0:
        raise ValueError(f"coarse_step_deg must be > 0, got {coarse_step_deg}")
    k = len(views)
    grid = np.deg2rad(np.arange(0.0, 360.0, coarse_step_deg))
    small_query, small_views = query[::2, ::2], views[:, ::2, ::2]
    per_angle = k * max(int((small_query > 0).sum()), 1)  # resampled pixels per angle
    step = max(1, MAX_RESAMPLED // per_angle)  # angles per chunk: bounded memory at any step
    coarse = np.concatenate(
        [alignment_scores(small_query, small_views, theta_rad[:, None], tolerance)]
        + [alignment_scores(small_query, small_views, grid[s : s + step], tolerance)
           for s in range(0, len(grid), step)], 1)
    candidates = np.concatenate([theta_rad[:, None], np.broadcast_to(grid, (k, len(grid)))], 1)
    best = candidates[np.arange(k), coarse.argmax(axis=1)]
    score = alignment_scores(query, views, best[:, None], tolerance)[:, 0]
    for step in fine_steps_deg:
        tries = best[:, None] + np.deg2rad([-step, step])[None]
        s = alignment_scores(query, views, tries, tolerance)
        which = s.argmax(axis=1)
        top = s[np.arange(k), which]
        better = top > score
        best = np.where(better, tries[np.arange(k), which], best)
        score = np.where(better, top, score)
    return best, score

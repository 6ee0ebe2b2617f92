"""Images for people: coloured depth, instance labels, side-by-side montages (uint8 BGR) and
pose outlines."""

from __future__ import annotations

import cv2
import numpy as np


def colorize_depth(depth_m: np.ndarray, near_m: float | None = None,
                   far_m: float | None = None) -> np.ndarray:
    """(H, W) depth in metres -> (H, W, 3) uint8 BGR (turbo colormap, near = red), black where
    depth is 0. The range defaults to the 1st-99th percentile of valid depths."""
    depth = np.asarray(depth_m, dtype=np.float32)
    valid = depth > 0
    out = np.zeros(depth.shape + (3,), dtype=np.uint8)
    if not valid.any():
        return out
    lo = float(np.percentile(depth[valid], 1)) if near_m is None else near_m
    hi = float(np.percentile(depth[valid], 99)) if far_m is None else far_m
    scaled = np.clip((hi - depth) / max(hi - lo, 1e-6), 0.0, 1.0)
    colored = cv2.applyColorMap((scaled * 255).astype(np.uint8), cv2.COLORMAP_TURBO)
    out[valid] = colored[valid]
    return out


def label_colors(count: int) -> np.ndarray:
    """``count + 1`` distinct BGR colours (uint8); index 0 (background) is black."""
    hues = (np.arange(count) * 0.618034 * 180) % 180
    hsv = np.stack([hues, np.full(count, 200), np.full(count, 255)], axis=1).astype(np.uint8)
    bgr = cv2.cvtColor(hsv[None], cv2.COLOR_HSV2BGR)[0]
    return np.concatenate([np.zeros((1, 3), np.uint8), bgr])


def colorize_labels(labels: np.ndarray, count: int | None = None) -> np.ndarray:
    """(H, W) integer labels, 0 = background -> (H, W, 3) uint8 BGR."""
    labels = np.asarray(labels)
    count = int(labels.max()) if count is None else count
    return label_colors(max(count, 1))[np.clip(labels, 0, max(count, 1))]


def montage(panels: list[np.ndarray], titles: list[str], gap_px: int = 8) -> np.ndarray:
    """Panels (H, W, 3) of equal height side by side, each titled, on a dark background."""
    if len(panels) != len(titles):
        raise ValueError("montage needs one title per panel")
    height = max(p.shape[0] for p in panels)
    bar = 28
    tiles = []
    for panel, title in zip(panels, titles):
        tile = np.full((height + bar, panel.shape[1], 3), 32, dtype=np.uint8)
        tile[bar : bar + panel.shape[0]] = panel
        cv2.putText(tile, title, (6, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (240, 240, 240), 1,
                    cv2.LINE_AA)
        tiles.append(tile)
        tiles.append(np.full((height + bar, gap_px, 3), 32, dtype=np.uint8))
    return np.concatenate(tiles[:-1], axis=1)



def draw_outline(image: np.ndarray, mask: np.ndarray, color: tuple[int, int, int],
                 thickness: int = 2) -> None:
    """Draw (in place) the outline of a (H, W) bool mask on a (H, W, 3) uint8 image."""
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL,
                                   cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(image, contours, -1, color, thickness, cv2.LINE_AA)


TRUE_COLOR, ESTIMATE_COLOR = (80, 220, 80), (255, 0, 255)
"""Green and magenta: the same in RGB and BGR."""


def silhouette(vertices: np.ndarray, faces: np.ndarray, R_obj2cam: np.ndarray,
               t_obj2cam_m: np.ndarray, camera) -> np.ndarray:
    """(H, W) bool: the pixels a mesh covers at a pose, unoccluded, its triangles filled after
    projection (no GL context: for drawing, not for scoring).

    Args:
        vertices: (V, 3) metres, object frame. faces: (F, 3) vertex indices.
        camera: a :class:`~ove6d.camera.Camera`; triangles with a vertex behind it are left out.

    Convention: OpenCV camera axes (x right, y down, z forward), object-to-camera pose.
    """
    points = np.asarray(vertices, dtype=np.float64) @ np.asarray(R_obj2cam).T + t_obj2cam_m
    mask = np.zeros(camera.shape, dtype=np.uint8)
    faces = np.asarray(faces)
    ahead = faces[(points[faces, 2] > 0).all(axis=1)]
    if len(ahead):
        uv = camera.project(points)
        triangles = np.round(uv[ahead]).astype(np.int32)
        cv2.fillPoly(mask, list(triangles), 1)
    return mask.astype(bool)


def pose_overlay(depth_m: np.ndarray, camera, renderer, poses) -> np.ndarray:
    """Coloured depth (H, W, 3) with each object's unoccluded outline at its true pose (green)
    and at its estimate (magenta). ``poses``: ``(mesh index, R_gt, t_gt, R_est, t_est)`` for a
    :class:`ove6d.render.MeshRenderer`; ``R_est`` None draws the true outline only."""
    image = colorize_depth(depth_m)
    for index, R_gt, t_gt, R, t in poses:
        draw_outline(image, renderer.render(camera, R_gt[None], t_gt[None], [index]).mask(index),
                     TRUE_COLOR)
        if R is not None:
            draw_outline(image, renderer.render(camera, R[None], t[None], [index]).mask(index),
                         ESTIMATE_COLOR, thickness=1)
    return image

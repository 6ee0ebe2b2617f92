"""Top-down parallel-jaw grasp planning from an object's mesh and its pose on the table.

The fingers close horizontally, so a top-down grasp is a position, a yaw and the width the
object presents across the fingers. Planned on the convex hull of the posed mesh: for each
horizontal closing direction, the object's extent across the fingers (of the part the pads
can reach) and its centre; among directions where the object fits, the one whose fingers,
open, sweep through the fewest obstacle points on the way down, then the narrowest.

Convention: table frame (metres, z up, top at z = 0); yaw as :mod:`envs.gripper` (fingers
close along the wrist's y axis).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import trimesh

from envs.gripper import (
    MAX_OPENING_M,
    PAD_HALF_SIZE_M,
    PAD_OFFSET_M,
    closing_directions,
    footprint_widths,
    pad_band,
)
from envs.scene import posed_hull_points

PALM_HALF_SIZE_M = np.array([0.025, 0.08, 0.015])
FINGER_CLEARANCE_M = 0.004


@dataclass(frozen=True)
class TopDownGrasp:
    """Pad-centre position (3,), wrist yaw (rad), object width across the fingers (m) and
    the number of obstacle points the open fingers would sweep through (0 = clear)."""

    position_m: np.ndarray
    yaw_rad: float
    width_m: float
    collisions: int = 0


def obstacle_points(meshes: Sequence[trimesh.Trimesh], R_obj2table: np.ndarray,
                    t_obj2table_m: np.ndarray, count: int = 400, seed: int = 0) -> np.ndarray:
    """Surface samples (M·count, 3) of posed meshes, table frame: what the fingers must miss."""
    if len(meshes) == 0:
        return np.zeros((0, 3))
    samples = [np.asarray(trimesh.sample.sample_surface(m, count, seed=seed)[0]) @ R.T + t
               for m, R, t in zip(meshes, R_obj2table, t_obj2table_m)]
    return np.concatenate(samples)


def plan_top_down_grasp(mesh: trimesh.Trimesh, R_obj2table: np.ndarray,
                        t_obj2table_m: np.ndarray, obstacles: np.ndarray | None = None,
                        opening_m: float = MAX_OPENING_M, depth_m: float = 0.03,
                        angles: int = 180) -> TopDownGrasp | None:
    """The best top-down grasp of the posed object, or None when it fits no direction.

    Args:
        obstacles: (P, 3) points of everything else (see :func:`obstacle_points`).
        opening_m: finger gap while descending; the object must be narrower by a clearance.
        depth_m: how far below the object's top the pad centres go (less for flat objects:
            the pads stay ``envs.gripper.TABLE_CLEARANCE_M`` above the table).
    """
    z, band = pad_band(posed_hull_points(mesh, R_obj2table, t_obj2table_m), depth_m)
    phi, d, n = closing_directions(angles)
    widths, centres = footprint_widths(band, d, n)  # of what the pads can touch
    fits = widths <= opening_m - 2 * FINGER_CLEARANCE_M
    if not fits.any():
        return None
    collisions = np.zeros(angles, dtype=int)
    if obstacles is not None and len(obstacles):
        collisions = _swept_collisions(np.asarray(obstacles, dtype=np.float64), centres, d, n, z,
                                       opening_m)
    order = np.lexsort((widths, collisions, ~fits))
    best = int(order[0])
    yaw = float(np.angle(np.exp(1j * (phi[best] - np.pi / 2))))  # wrist y axis along d
    return TopDownGrasp(np.array([*centres[best], z]), yaw, float(widths[best]),
                        int(collisions[best]))


def _swept_collisions(obstacles: np.ndarray, centres: np.ndarray, d: np.ndarray, n: np.ndarray,
                      z: float, opening_m: float) -> np.ndarray:
    """Obstacle points (per direction) inside the open pads' or the palm's path from above
    the object down to the grasp height."""
    rel = obstacles[None, :, :2] - centres[:, None, :]  # (A, P, 2)
    u = np.einsum("apk,ak->ap", rel, d)  # across the fingers
    v = np.einsum("apk,ak->ap", rel, n)
    h = obstacles[None, :, 2]
    pad_y = opening_m / 2 + PAD_HALF_SIZE_M[1]
    in_pads = ((np.abs(np.abs(u) - pad_y) <= PAD_HALF_SIZE_M[1] + FINGER_CLEARANCE_M)
               & (np.abs(v) <= PAD_HALF_SIZE_M[0] + FINGER_CLEARANCE_M)
               & (h >= z - PAD_HALF_SIZE_M[2]))
    palm_bottom = z + PAD_OFFSET_M - PALM_HALF_SIZE_M[2]
    in_palm = ((np.abs(u) <= PALM_HALF_SIZE_M[1]) & (np.abs(v) <= PALM_HALF_SIZE_M[0])
               & (h >= palm_bottom))
    return (in_pads | in_palm).sum(axis=1)

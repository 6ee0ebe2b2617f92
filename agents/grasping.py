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
    planar_outline,
)
from envs.scene import posed_hull_points

PALM_HALF_SIZE_M = np.array([0.025, 0.08, 0.015])
FINGER_CLEARANCE_M = 0.004
SLIDE_STEPS = 5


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
                        angles: int = 180, preshape_margin_m: float | None = None,
                        slide_step_m: float = 0.0) -> TopDownGrasp | None:
    """The best top-down grasp of the posed object, or None when it fits no direction.

    Args:
        obstacles: (P, 3) points of everything else (see :func:`obstacle_points`).
        opening_m: finger gap while descending; the object must be narrower by a clearance.
        depth_m: how far below the object's top the pad centres go (less for flat objects:
            the pads stay ``envs.gripper.TABLE_CLEARANCE_M`` above the table).
        preshape_margin_m: when given, the fingers descend opened to the object's width in
            each direction plus this (at most ``opening_m``), and each direction's sweep is
            checked at its own gap (:func:`preshaped_opening`): a narrow side is not
            refused for obstacles only a fully open hand would meet.
        slide_step_m: when positive, the pads may also close up to :data:`SLIDE_STEPS` such
            steps either way along the fingers from the footprint's middle (a long object
            grasped where its neighbours leave room), on the slice of the object they cover;
            among grasps as clear, the least moved wins.
    """
    z, band = pad_band(posed_hull_points(mesh, R_obj2table, t_obj2table_m), depth_m)
    phi, d, n = closing_directions(angles)
    widths, centres = footprint_widths(band, d, n)  # of what the pads can touch
    offsets = np.zeros(angles)
    if slide_step_m:  # the same directions with the pads moved along the object
        steps = [k * slide_step_m for k in range(1, SLIDE_STEPS + 1) for k in (k, -k)]
        slid_widths, slid_centres = _slid(planar_outline(band), d, n, steps)
        widths = np.concatenate([widths, *slid_widths])
        centres = np.concatenate([centres, *slid_centres])
        offsets = np.concatenate([offsets, np.repeat(steps, angles)])
        phi, d, n = (np.tile(a, (1 + len(steps),) + (1,) * (a.ndim - 1)) for a in (phi, d, n))
    fits = widths <= opening_m - 2 * FINGER_CLEARANCE_M
    if not fits.any():
        return None
    openings = (np.full(len(widths), opening_m) if preshape_margin_m is None
                else preshaped_opening(widths, preshape_margin_m, opening_m))
    collisions = np.zeros(len(widths), dtype=int)
    if obstacles is not None and len(obstacles):
        collisions = _swept_collisions(np.asarray(obstacles, dtype=np.float64), centres, d, n, z,
                                       openings)
    order = np.lexsort((widths, np.abs(offsets), collisions, ~fits))
    best = int(order[0])
    yaw = float(np.angle(np.exp(1j * (phi[best] - np.pi / 2))))  # wrist y axis along d
    return TopDownGrasp(np.array([*centres[best], z]), yaw, float(widths[best]),
                        int(collisions[best]))


def _slid(outline: np.ndarray, d: np.ndarray, n: np.ndarray, offsets_m: Sequence[float]
          ) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Per offset of ``offsets_m`` and closing direction (``d`` across, ``n`` along the
    fingers, (A, 2) each), the pads moved that far along ``n`` from the middle of the convex
    ``outline`` (V, 2): the width across the fingers of the outline's slice the pads cover
    there and the grasp centre, ``(widths [(A,)], centres [(A, 2)])``. A slice the pads would
    not fully cover (past the object's end) gets an infinite width."""
    u, v = outline @ d.T, outline @ n.T  # (V, A), the same for every offset
    u_next, v_next = np.roll(u, -1, axis=0), np.roll(v, -1, axis=0)
    v_lo, v_hi = v.min(axis=0), v.max(axis=0)
    widths, centres = [], []
    for offset_m in offsets_m:
        middle = (v_hi + v_lo) / 2 + offset_m
        lo, hi = middle - PAD_HALF_SIZE_M[0], middle + PAD_HALF_SIZE_M[0]
        inside = (v >= lo) & (v <= hi)
        u_in = [np.where(inside, u, np.inf).min(axis=0), np.where(inside, u, -np.inf).max(axis=0)]
        for line in (lo, hi):  # where the outline's edges cross the slice's two sides
            crossing = (v - line) * (v_next - line) < 0
            share = np.divide(line - v, v_next - v, out=np.zeros_like(v), where=crossing)
            at = u + share * (u_next - u)
            u_in = [np.minimum(u_in[0], np.where(crossing, at, np.inf).min(axis=0)),
                    np.maximum(u_in[1], np.where(crossing, at, -np.inf).max(axis=0))]
        covered = (lo >= v_lo) & (hi <= v_hi)  # then the slice is not empty
        width, across = np.full(len(d), np.inf), np.zeros(len(d))
        width[covered] = u_in[1][covered] - u_in[0][covered]
        across[covered] = (u_in[1][covered] + u_in[0][covered]) / 2
        widths.append(width)
        centres.append(d * across[:, None] + n * middle[:, None])
    return widths, centres


def preshaped_opening(width_m: np.ndarray | float, margin_m: float,
                      opening_m: float = MAX_OPENING_M) -> np.ndarray:
    """The finger gap a hand pre-opened to an object of ``width_m`` descends with: the width
    plus ``margin_m``, at most ``opening_m``."""
    return np.minimum(np.asarray(width_m, dtype=np.float64) + margin_m, opening_m)


def _swept_collisions(obstacles: np.ndarray, centres: np.ndarray, d: np.ndarray, n: np.ndarray,
                      z: float, openings_m: np.ndarray) -> np.ndarray:
    """Obstacle points (per direction) inside the open pads' (gap ``openings_m`` (A,)) or the
    palm's path from above the object down to the grasp height."""
    rel = obstacles[None, :, :2] - centres[:, None, :]  # (A, P, 2)
    u = np.einsum("apk,ak->ap", rel, d)  # across the fingers
    v = np.einsum("apk,ak->ap", rel, n)
    h = obstacles[None, :, 2]
    pad_y = openings_m[:, None] / 2 + PAD_HALF_SIZE_M[1]
    in_pads = ((np.abs(np.abs(u) - pad_y) <= PAD_HALF_SIZE_M[1] + FINGER_CLEARANCE_M)
               & (np.abs(v) <= PAD_HALF_SIZE_M[0] + FINGER_CLEARANCE_M)
               & (h >= z - PAD_HALF_SIZE_M[2]))
    palm_bottom = z + PAD_OFFSET_M - PALM_HALF_SIZE_M[2]
    in_palm = ((np.abs(u) <= PALM_HALF_SIZE_M[1]) & (np.abs(v) <= PALM_HALF_SIZE_M[0])
               & (h >= palm_bottom))
    return (in_pads | in_palm).sum(axis=1)

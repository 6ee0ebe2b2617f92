"""Mesh building blocks for the procedural families, each with its own convex collision pieces.

Convention: metres; the revolution axis is +z; a 2D profile point is ``(r, z)`` with ``r >= 0``.
A generator knows its parts, so it emits convex pieces directly instead of decomposing later:
a solid of revolution is cut into slabs, a hollow wall into ring sectors, a tube into segments.
"""

from __future__ import annotations

import numpy as np
import trimesh

_POLE_EPS = 1e-9


def revolve(profile_rz: np.ndarray, segments: int = 96) -> trimesh.Trimesh:
    """Watertight mesh of a closed (r, z) polygon revolved about the z axis.

    Args:
        profile_rz: (P, 2) vertices of a simple closed polygon in the half-plane r >= 0 (the
            closing edge is implied). Vertices on the axis (r = 0) become poles.
        segments: number of angular steps.
    """
    profile = np.asarray(profile_rz, dtype=np.float64)
    if profile.ndim != 2 or profile.shape[1] != 2 or np.any(profile[:, 0] < -_POLE_EPS):
        raise ValueError("profile_rz must be (P, 2) with r >= 0")
    angles = 2 * np.pi * np.arange(segments) / segments
    rings = [np.array([[0.0, 0.0, z]]) if r <= _POLE_EPS
             else np.stack([r * np.cos(angles), r * np.sin(angles), np.full(segments, z)], 1)
             for r, z in profile]
    return ring_stack(rings, closed=True)


def ring_stack(rings: list[np.ndarray], closed: bool) -> trimesh.Trimesh:
    """Watertight mesh through a sequence of vertex rings, consecutive rings joined by quads.

    Args:
        rings: each (S, 3) with the same S, or (1, 3) for a pole (a fan joins it).
        closed: join the last ring back to the first (a revolved loop); when False, the first
            and last entries must be poles (a sphere-like surface from pole to pole).
    """
    vertices = np.concatenate(rings)
    starts = np.cumsum([0] + [len(r) for r in rings[:-1]])
    index = [start + np.arange(len(r)) for start, r in zip(starts, rings)]
    segments = max(len(r) for r in rings)
    nxt = np.roll(np.arange(segments), -1)
    faces: list[np.ndarray] = []
    for i in range(len(rings) if closed else len(rings) - 1):
        a, b = index[i], index[(i + 1) % len(rings)]
        if len(a) == 1 and len(b) == 1:
            continue  # an edge along the axis bounds nothing
        if len(a) == 1:
            faces.append(np.stack([np.full(segments, a[0]), b[nxt], b], axis=1))
        elif len(b) == 1:
            faces.append(np.stack([a, a[nxt], np.full(segments, b[0])], axis=1))
        else:
            faces.append(np.stack([a, a[nxt], b[nxt]], axis=1))
            faces.append(np.stack([a, b[nxt], b], axis=1))
    mesh = trimesh.Trimesh(vertices, np.concatenate(faces), process=True)
    return _outward(mesh)


def revolved_parts(pieces_rz: list[np.ndarray], segments: int = 48,
                   chord_tolerance_m: float = 0.0025, sector_steps: int = 4
                   ) -> list[trimesh.Trimesh]:
    """Convex collision parts of a solid of revolution given as convex 2D pieces.

    A piece that touches the axis revolves into one convex solid (its outer boundary is concave
    in z, as for slabs of a bottle). A piece off the axis (a wall, a torus ring) is split into
    angular sectors, each replaced by its convex hull; there are just enough sectors (8 to 16)
    that a hull's chord cuts at most ``chord_tolerance_m`` into the space inside the piece; a
    sector's outer arc is sampled in ``sector_steps`` steps.
    """
    parts = []
    for piece in pieces_rz:
        piece = np.asarray(piece, dtype=np.float64)
        r_in = piece[:, 0].min()
        if r_in <= 1e-6:
            parts.append(_revolved_hull(piece, 0.0, 2 * np.pi, segments))
        else:
            half_angle = np.arccos(max(-1.0, 1.0 - chord_tolerance_m / r_in))
            sectors = int(np.clip(np.ceil(np.pi / half_angle), 8, 16))
            edges = np.linspace(0.0, 2 * np.pi, sectors + 1)
            parts += [_revolved_hull(piece, a0, a1, sector_steps)
                      for a0, a1 in zip(edges[:-1], edges[1:])]
    return parts


def _revolved_hull(piece_rz: np.ndarray, a0: float, a1: float, steps: int) -> trimesh.Trimesh:
    angles = np.linspace(a0, a1, steps + 1)
    r, z = piece_rz[:, 0], piece_rz[:, 1]
    points = np.stack([np.outer(np.cos(angles), r), np.outer(np.sin(angles), r),
                       np.broadcast_to(z, (len(angles), len(z)))], axis=-1).reshape(-1, 3)
    return trimesh.convex.convex_hull(points)


def merge_convex_strips(strips_rz: list[np.ndarray], tolerance_m: float = 0.001
                        ) -> list[np.ndarray]:
    """Greedily merge consecutive convex 2D strips while the convex hull of the merged run stays
    within ``tolerance_m`` of the strips themselves: few pieces that hug the profile."""
    pieces: list[np.ndarray] = []
    run = [strips_rz[0]]
    for strip in strips_rz[1:]:
        if _hull_excess_m(run + [strip]) <= tolerance_m:
            run.append(strip)
        else:
            pieces.append(np.concatenate(run))
            run = [strip]
    pieces.append(np.concatenate(run))
    return pieces


def _hull_excess_m(strips: list[np.ndarray], samples: int = 256) -> float:
    """How far the convex hull of the strips reaches beyond them: the largest distance from a
    point of the hull's boundary to the nearest strip (strips are convex polygons)."""
    from scipy.spatial import ConvexHull

    points = np.concatenate(strips)
    hull = points[ConvexHull(points).vertices]
    edges = np.roll(hull, -1, axis=0) - hull
    lengths = np.linalg.norm(edges, axis=1)
    offsets = np.linspace(0.0, lengths.sum(), samples, endpoint=False)
    index = np.searchsorted(np.cumsum(lengths), offsets, side="right")
    start = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    frac = (offsets - start[index]) / np.maximum(lengths[index], 1e-12)
    probes = hull[index] + edges[index] * frac[:, None]
    distance = np.full(samples, np.inf)
    for strip in strips:
        distance = np.minimum(distance, _distance_to_convex_polygon(probes, strip))
    return float(distance.max())


def _distance_to_convex_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    a = polygon
    b = np.roll(polygon, -1, axis=0)
    ab = b - a  # (E, 2)
    ap = points[:, None, :] - a[None]  # (N, E, 2)
    cross = ab[None, :, 0] * ap[..., 1] - ab[None, :, 1] * ap[..., 0]
    inside = (cross >= -1e-12).all(axis=1) | (cross <= 1e-12).all(axis=1)
    t = np.clip((ap * ab[None]).sum(-1) / np.maximum((ab**2).sum(-1), 1e-24)[None], 0.0, 1.0)
    nearest = a[None] + t[..., None] * ab[None]
    d = np.linalg.norm(points[:, None, :] - nearest, axis=-1).min(axis=1)
    return np.where(inside, 0.0, d)


def solid_profile_strips(r: np.ndarray, z: np.ndarray) -> list[np.ndarray]:
    """Axis-touching trapezoids between consecutive samples of an outer radius curve r(z)."""
    return [np.array([[0.0, z[i]], [r[i], z[i]], [r[i + 1], z[i + 1]], [0.0, z[i + 1]]])
            for i in range(len(z) - 1)]


def wall_strips(outer_rz: np.ndarray, inner_rz: np.ndarray) -> list[np.ndarray]:
    """Quads between matched samples of an outer and an inner wall curve."""
    return [np.array([outer_rz[i], outer_rz[i + 1], inner_rz[i + 1], inner_rz[i]])
            for i in range(len(outer_rz) - 1)]


def tube_arc(center: np.ndarray, major_radius: float, minor_radius: float, angle0: float,
             angle1: float, arc_segments: int = 24, tube_segments: int = 24) -> trimesh.Trimesh:
    """Watertight capped tube along a circular arc in the x-z plane about ``center`` (3,).

    The arc point at angle a is ``center + R (cos a, 0, sin a)``; a mug handle spans about
    (-90°, 90°) on the +x side of the body.
    """
    rings = _tube_rings(center, major_radius, minor_radius, angle0, angle1, arc_segments,
                        tube_segments)
    n_rings, m = rings.shape[:2]
    vertices = np.concatenate([rings.reshape(-1, 3), rings[[0, -1]].mean(axis=1)])
    idx = np.arange(n_rings * m).reshape(n_rings, m)
    nxt = np.roll(np.arange(m), -1)
    faces = []
    for i in range(n_rings - 1):
        a, b = idx[i], idx[i + 1]
        faces += [np.stack([a, b, b[nxt]], 1), np.stack([a, b[nxt], a[nxt]], 1)]
    cap0, cap1 = n_rings * m, n_rings * m + 1
    faces.append(np.stack([np.full(m, cap0), idx[0], idx[0][nxt]], 1))
    faces.append(np.stack([np.full(m, cap1), idx[-1][nxt], idx[-1]], 1))
    return _outward(trimesh.Trimesh(vertices, np.concatenate(faces), process=True))


def tube_arc_parts(center: np.ndarray, major_radius: float, minor_radius: float, angle0: float,
                   angle1: float, pieces: int = 6) -> list[trimesh.Trimesh]:
    """Convex hulls of ``pieces`` consecutive stretches of :func:`tube_arc`."""
    edges = np.linspace(angle0, angle1, pieces + 1)
    return [trimesh.convex.convex_hull(
        _tube_rings(center, major_radius, minor_radius, a0, a1, 3, 16).reshape(-1, 3))
        for a0, a1 in zip(edges[:-1], edges[1:])]


def _tube_rings(center: np.ndarray, major_radius: float, minor_radius: float, angle0: float,
                angle1: float, arc_segments: int, tube_segments: int) -> np.ndarray:
    arc = np.linspace(angle0, angle1, arc_segments + 1)
    phi = 2 * np.pi * np.arange(tube_segments) / tube_segments
    radial = np.stack([np.cos(arc), np.zeros_like(arc), np.sin(arc)], axis=1)  # (A, 3)
    binormal = np.array([0.0, 1.0, 0.0])
    ring_radius = major_radius + minor_radius * np.cos(phi)  # (T,)
    points = (np.asarray(center)[None, None, :]
              + radial[:, None, :] * ring_radius[None, :, None]
              + binormal[None, None, :] * (minor_radius * np.sin(phi))[None, :, None])
    return points  # (A, T, 3)


def solid_of_revolution(r: np.ndarray, z: np.ndarray) -> tuple[trimesh.Trimesh, list]:
    """Closed solid from an outer radius curve r(z) (bottom to top), with its convex slabs."""
    profile = np.concatenate([[[0.0, z[0]]], np.stack([r, z], 1), [[0.0, z[-1]]]])
    pieces = merge_convex_strips(solid_profile_strips(r, z))
    return revolve(profile), revolved_parts(pieces)


def open_vessel(outer_rz: np.ndarray, inner_rz: np.ndarray, bottom_m: float,
                sector_steps: int = 4) -> tuple[trimesh.Trimesh, list]:
    """Open-topped vessel: outer wall bottom→rim, inner wall with matched samples, a solid base
    of thickness ``bottom_m``. ``outer_rz[0]`` is the outer foot at z = 0 and ``inner_rz[0]`` the
    inner foot at z = ``bottom_m``; ``sector_steps`` as in :func:`revolved_parts`."""
    profile = np.concatenate([[[0.0, 0.0]], outer_rz, inner_rz[::-1], [[0.0, bottom_m]]])
    base = np.array([[0.0, 0.0], outer_rz[0], inner_rz[0], [0.0, bottom_m]])
    pieces = [base] + merge_convex_strips(wall_strips(outer_rz, inner_rz))
    return revolve(profile), revolved_parts(pieces, sector_steps=sector_steps)


def box_between(lo: list[float], hi: list[float]) -> trimesh.Trimesh:
    """Axis-aligned box from corner ``lo`` to corner ``hi`` (metres)."""
    lo_a, hi_a = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    mesh = trimesh.creation.box(extents=hi_a - lo_a)
    mesh.apply_translation((lo_a + hi_a) / 2)
    return mesh


def union(meshes: list[trimesh.Trimesh]) -> trimesh.Trimesh:
    """Boolean union (manifold3d engine): one watertight mesh."""
    return _outward(trimesh.boolean.union(meshes, engine="manifold"))


def _outward(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    if mesh.volume < 0:
        mesh.invert()
    return mesh

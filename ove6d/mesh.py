"""Object meshes: loading with units, validation, canonical frame, metadata and export.

Convention: meshes are held in metres in the object's canonical frame, whose origin is the
centre of the axis-aligned bounding box. Files are written in millimetres by default (BOP).
"""

from __future__ import annotations

import hashlib
import logging
import os
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
import trimesh

from ove6d.symmetry import Symmetry
from ove6d.transforms import fibonacci_sphere

UNIT_SCALE_TO_M = {"m": 1.0, "cm": 0.01, "mm": 0.001}
MESH_SUFFIXES = (".obj", ".ply", ".stl", ".glb", ".gltf", ".off")
MIN_DIAMETER_M = 0.005
MAX_DIAMETER_M = 5.0
MAX_COORDINATE_M = 1000.0
"""Vertices farther from the origin (after unit conversion) are refused as they load."""
DIAMETER_EXACT_MAX = 4096
MAX_FACES = 5_000_000
MAX_FILE_BYTES = 1 << 30
DIAMETER_DIRECTIONS = 500


@dataclass(frozen=True, eq=False)
class ObjectModel:
    """What the estimator needs to know about an object: its mesh and symmetry.

    Attributes:
        name: object id, unique within a codebook database or scene.
        mesh: triangle mesh in metres, canonical frame.
        symmetry: rotational symmetries (default none).
    """

    name: str
    mesh: trimesh.Trimesh
    symmetry: Symmetry = field(default_factory=Symmetry.none)

    @cached_property
    def diameter_m(self) -> float:
        """Largest distance between two vertices, metres."""
        return mesh_diameter(self.mesh)

    @cached_property
    def extents_m(self) -> np.ndarray:
        """Bounding-box side lengths (3,), metres."""
        return np.asarray(self.mesh.extents, dtype=np.float64)

    @cached_property
    def mesh_hash(self) -> str:
        """SHA-256 of the vertices and faces: identifies the geometry (codebooks, caches)."""
        return mesh_hash(self.mesh)


def mesh_diameter(mesh: trimesh.Trimesh) -> float:
    """Largest vertex-to-vertex distance in the mesh's units: exact up to
    :data:`DIAMETER_EXACT_MAX` vertices; beyond, over the extreme vertices along
    :data:`DIAMETER_DIRECTIONS` directions and their opposites (at most 0.3 % below the exact
    value), then along the best pair's own direction. Time O(N), memory bounded for any mesh
    (no convex hull: qhull on a million cospherical vertices takes minutes and gigabytes)."""
    points = np.asarray(mesh.vertices, dtype=np.float64)
    if len(points) <= DIAMETER_EXACT_MAX:
        return _farthest_pair(points)[0]
    # The diameter's ends are the extremes along its own direction; along a direction within
    # angle a of it, the extremes lie at least cos(a)·diameter apart.
    directions = fibonacci_sphere(DIAMETER_DIRECTIONS).astype(np.float32)
    ends = _extremes(points, directions)
    diameter, (i, j) = _farthest_pair(points[ends])
    axis = (points[ends[i]] - points[ends[j]]) / max(diameter, 1e-12)
    return max(diameter, _farthest_pair(points[_extremes(points, axis[None])])[0])


def _extremes(points: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Indices of the vertices (N, 3) lowest and highest along each direction (D, 3), in
    chunks of bounded memory."""
    best_low = np.full(len(directions), np.inf)
    best_high = np.full(len(directions), -np.inf)
    at_low = np.zeros(len(directions), np.int64)
    at_high = np.zeros(len(directions), np.int64)
    rows = max(1, (1 << 23) // len(directions))
    for start in range(0, len(points), rows):
        heights = directions @ points[start : start + rows].T.astype(np.float32)  # (D, rows)
        for best, at, pick in ((best_low, at_low, np.argmin), (best_high, at_high, np.argmax)):
            index = pick(heights, axis=1)
            value = heights[np.arange(len(directions)), index]
            better = value < best if pick is np.argmin else value > best
            best[better], at[better] = value[better], start + index[better]
    return np.unique(np.concatenate([at_low, at_high]))


def _farthest_pair(points: np.ndarray) -> tuple[float, tuple[int, int]]:
    """The largest distance among ``points`` (M, 3) and its pair of indices, O(M²) time in
    chunks of bounded memory (squared distances as ``|p|² + |q|² − 2 p·q``, by matrix
    products)."""
    best, pair = 0.0, (0, 0)
    norms = (points**2).sum(axis=1)
    rows = max(1, (1 << 22) // len(points))  # about 32 MB of float64 at a time
    for start in range(0, len(points), rows):
        chunk = points[start : start + rows]
        d2 = norms[start : start + rows, None] + norms[None, :] - 2.0 * chunk @ points.T
        k = int(d2.argmax())
        if d2.flat[k] > best:
            best, pair = float(d2.flat[k]), (start + k // len(points), k % len(points))
    i, j = pair  # the exact distance of the pair found (the product form rounds)
    return float(np.linalg.norm(points[i] - points[j])), pair


def mesh_hash(mesh: trimesh.Trimesh) -> str:
    """SHA-256 hex digest of float64 vertices and int64 faces."""
    h = hashlib.sha256()
    h.update(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes())
    return h.hexdigest()


def recenter(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """Copy of ``mesh`` translated so that its bounding-box centre is the origin."""
    out = mesh.copy()
    out.apply_translation(-np.asarray(mesh.bounds).mean(axis=0))
    return out


def validate_mesh(mesh: trimesh.Trimesh, source: str) -> None:
    """Raise ``ValueError`` naming ``source`` if the mesh cannot serve as an object (in metres).

    Checks: has vertices and faces, all finite, non-degenerate (non-zero area, not flat), and a
    size (bounding-box diagonal) between 5 mm and 5 m (outside that the ``units`` are almost
    surely wrong).
    """
    if not isinstance(mesh, trimesh.Trimesh):
        raise TypeError(f"{source}: expected a triangle mesh, got {type(mesh).__name__}")
    if len(mesh.vertices) == 0:
        raise ValueError(f"{source}: mesh is empty (no vertices)")
    if len(mesh.faces) == 0:
        raise ValueError(f"{source}: mesh has no faces (a point cloud cannot be rendered)")
    if not np.all(np.isfinite(mesh.vertices)):
        raise ValueError(f"{source}: mesh has non-finite (NaN or inf) vertex coordinates")
    if not mesh.area > 0:
        raise ValueError(f"{source}: mesh has zero surface area (all faces degenerate)")
    if float(np.min(mesh.extents)) < 1e-4:
        raise ValueError(f"{source}: mesh is flat (zero volume: bounding box "
                         f"{np.round(mesh.extents, 6).tolist()} m)")
    size = float(np.linalg.norm(mesh.extents))  # within sqrt(3) of the diameter, in O(N)
    if not MIN_DIAMETER_M <= size <= MAX_DIAMETER_M:
        raise ValueError(
            f"{source}: object size (bounding-box diagonal) is {size:.4g} m after unit "
            f"conversion, outside [{MIN_DIAMETER_M}, {MAX_DIAMETER_M}] m; check the units "
            f"option (m, cm, mm)")


def _read_mesh_file(path: Path) -> trimesh.Trimesh | trimesh.Scene | trimesh.PointCloud:
    """trimesh's reading of one open file, so a file deleted or replaced after the open (a
    codebook writer's cleanup) cannot change what is read; side files (materials, buffers)
    resolve beside it."""
    try:
        file = path.open("rb")
    except FileNotFoundError:  # deleted since the caller's check
        raise FileNotFoundError(f"mesh file not found: {path}") from None
    with file:
        if os.fstat(file.fileno()).st_size > MAX_FILE_BYTES:
            raise ValueError(f"{path}: larger than {MAX_FILE_BYTES >> 20} MB; simplify the mesh")
        try:  # process=False: trimesh's processing would silently drop NaN rows
            return trimesh.load(file, file_type=path.suffix.lower()[1:], process=False,
                                resolver=trimesh.resolvers.FilePathResolver(path))
        except Exception as exc:
            raise ValueError(f"{path}: could not read mesh ({exc})") from exc


def mesh_files(folder: str | Path) -> list[Path]:
    """The mesh files (:data:`MESH_SUFFIXES`) directly in ``folder``, sorted by name.

    Raises:
        ValueError: ``folder`` is not a folder, or holds no mesh file.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise ValueError(f"{folder}: not a folder")
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() in MESH_SUFFIXES and p.is_file())
    if not files:
        raise ValueError(f"{folder}: no mesh files ({', '.join(MESH_SUFFIXES)})")
    return files


def load_mesh(path: str | Path, units: str = "m", center: bool = True) -> trimesh.Trimesh:
    """Read OBJ/PLY/STL/GLB/GLTF/OFF into one triangle mesh in metres.

    Args:
        path: mesh file; scenes with several parts are merged.
        units: unit of the file's coordinates: ``"m"``, ``"cm"`` or ``"mm"``.
        center: move the bounding-box centre to the origin (the canonical frame).

    Raises:
        FileNotFoundError: no such file.
        ValueError: unknown units or suffix, unreadable file, or a mesh failing
            :func:`validate_mesh`; the message names the file.
    """
    path = Path(path)
    if units not in UNIT_SCALE_TO_M:
        raise ValueError(f"units must be one of {sorted(UNIT_SCALE_TO_M)}, got {units!r}")
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise ValueError(f"{path}: unsupported mesh format {path.suffix!r}; use {MESH_SUFFIXES}")
    if not path.is_file():
        raise FileNotFoundError(f"mesh file not found: {path}")
    loaded = _read_mesh_file(path)
    if isinstance(loaded, trimesh.Scene):
        parts = [g for g in loaded.dump() if isinstance(g, trimesh.Trimesh)] if loaded.geometry else []
        if not parts:
            raise ValueError(f"{path}: mesh is empty (the file holds no triangles)")
        loaded = trimesh.util.concatenate(parts)
    if isinstance(loaded, trimesh.PointCloud):
        raise ValueError(f"{path}: mesh has no faces (a point cloud cannot be rendered)")
    if not isinstance(loaded, trimesh.Trimesh):
        raise ValueError(f"{path}: file holds no triangle mesh ({type(loaded).__name__})")
    if not np.all(np.isfinite(loaded.vertices)):
        raise ValueError(f"{path}: mesh has non-finite (NaN or inf) vertex coordinates")
    faces = np.asarray(loaded.faces)
    if faces.ndim != 2 or faces.shape[1] != 3 or (len(faces) and (
            faces.min() < 0 or faces.max() >= len(loaded.vertices))):
        raise ValueError(f"{path}: faces index vertices that do not exist (a damaged file)")
    if len(faces) > MAX_FACES:
        raise ValueError(f"{path}: {len(faces)} faces, more than {MAX_FACES}; simplify the mesh")
    vertices_m = np.asarray(loaded.vertices, dtype=np.float64) * UNIT_SCALE_TO_M[units]
    farthest_m = float(np.abs(vertices_m).max(initial=0.0))
    if farthest_m > MAX_COORDINATE_M:  # before trimesh's vertex merging overflows on them
        raise ValueError(f"{path}: vertex coordinates reach {farthest_m:.4g} m after unit "
                         f"conversion, more than {MAX_COORDINATE_M:g} m from the origin; check "
                         f"the units option (m, cm, mm)")
    try:
        mesh = trimesh.Trimesh(vertices_m, faces, process=True)
    except Exception as exc:  # trimesh's processing of absurd coordinates (overflows)
        raise ValueError(f"{path}: could not process the mesh ({exc!r})") from exc
    validate_mesh(mesh, str(path))
    return recenter(mesh) if center else mesh


def load_object_model(path: str | Path, units: str = "m", name: str | None = None,
                      symmetry: Symmetry | None = None, center: bool = True) -> ObjectModel:
    """:func:`load_mesh` plus a name (default: the file stem) and an optional symmetry."""
    path = Path(path)
    mesh = load_mesh(path, units=units, center=center)
    return ObjectModel(name or path.stem, mesh, symmetry or Symmetry.none())


def export_mesh(mesh: trimesh.Trimesh, path: str | Path, units: str = "mm") -> Path:
    """Write ``mesh`` (metres) to OBJ or PLY by the path's suffix, scaled to ``units``."""
    path = Path(path)
    if units not in UNIT_SCALE_TO_M:
        raise ValueError(f"units must be one of {sorted(UNIT_SCALE_TO_M)}, got {units!r}")
    if path.suffix.lower() not in (".obj", ".ply"):
        raise ValueError(f"export_mesh writes .obj or .ply, got {path.suffix!r}")
    scaled = trimesh.Trimesh(np.asarray(mesh.vertices) / UNIT_SCALE_TO_M[units],
                             np.asarray(mesh.faces), process=False)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".ply":
        scaled.export(path, file_type="ply", encoding="ascii")
    else:
        scaled.export(path, file_type="obj", include_normals=False, include_texture=False)
    return path


def simplified(mesh: trimesh.Trimesh, max_faces: int) -> trimesh.Trimesh:
    """``mesh`` itself when it has at most ``max_faces`` faces, else a quadric-decimated copy
    with ``max_faces`` (Open3D): for renders, where a million triangles cost minutes and change
    no pixel."""
    if len(mesh.faces) <= max_faces:
        return mesh
    from ove6d.registration import import_open3d

    o3d = import_open3d()
    dense = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(np.asarray(mesh.vertices)),
                                      o3d.utility.Vector3iVector(np.asarray(mesh.faces)))
    coarse = dense.simplify_quadric_decimation(target_number_of_triangles=max_faces)
    return trimesh.Trimesh(np.asarray(coarse.vertices), np.asarray(coarse.triangles),
                           process=True)


class _ShortSampleFilter(logging.Filter):
    """Drops trimesh's "only got N/M samples!": fewer even samples than asked is expected."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not record.getMessage().startswith("only got ")


def surface_samples(mesh: trimesh.Trimesh, count: int = 3000, seed: int = 0
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Evenly spread surface points (N ≤ count, 3; fewer where the surface is small, silently)
    and their face normals (N, 3), seeded."""
    quiet = _ShortSampleFilter()
    trimesh_log = logging.getLogger(trimesh.sample.__name__)
    trimesh_log.addFilter(quiet)
    try:
        points, faces = trimesh.sample.sample_surface_even(mesh, count, seed=seed)
    finally:
        trimesh_log.removeFilter(quiet)
    return np.asarray(points), np.asarray(mesh.face_normals[faces])

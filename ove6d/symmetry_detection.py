"""Finding an object's rotational symmetries from its mesh alone.

A rigid transform is a symmetry when it maps the mesh onto itself within a tolerance (BOP's
meaning): every point of an even sample of the surface lands within ``tolerance_d`` diameters of
the surface (1 % by default). Any symmetry keeps the surface's area centroid fixed, so every
axis passes through it. Candidate axes are the principal axes of the surface, the mesh frame's
axes, and in both frames the directions through the faces, edges and vertices of the bounding
box and of a cube; each is tested for a continuous symmetry (turns by several unrelated angles)
and else for n-fold turns (n = 8, 6, 5, 4, 3, 2: the highest that fits). A continuous axis is
then tested for the half-turn that swaps its two ends; discrete turns are closed into their
group.

For a mesh file, :func:`mesh_file_symmetry` takes the user's word first: a BOP-style
``STEM.symmetry.json`` beside the file (``symmetries_discrete`` / ``symmetries_continuous`` in
the file's frame, millimetres); otherwise it detects, cached by mesh hash under
``cache_dir("symmetry")``.

Convention: the result is a :class:`~ove6d.symmetry.Symmetry` in the mesh's frame and units
(metres): ``x ↦ S x + s`` with ``s = c − S c`` for the centroid ``c``; a continuous axis passes
through ``c``. A point is tested against a dense surface sample (KD-tree) and, where that is
not conclusive, against the exact surface.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from ove6d.cache import cache_dir
from ove6d.config import check_fields, check_range
from ove6d.files import write_atomically
from ove6d.mesh import mesh_diameter, mesh_hash
from ove6d.symmetry import Symmetry
from ove6d.transforms import axis_angle_matrix

CONTINUOUS_TURNS_RAD = (0.61, 1.37, 2.29)
"""Turns that together no finite group of order <= 8 contains: passing all means continuous."""
SAME_AXIS_COS = 0.99999
"""Axes closer than 0.26° are one candidate."""
PROBE_POINTS = 100
MAX_GROUP = 60


@dataclass(frozen=True)
class SymmetryDetectionConfig:
    """Settings of :func:`detect_symmetry`."""

    tolerance_d: float = field(default=0.01, metadata={
        "help": "largest surface distance of a symmetry, as a fraction of the diameter"})
    samples: int = field(default=1500, metadata={"help": "surface points each transform moves"})
    reference_samples: int = field(default=60000, metadata={
        "help": "surface points they are compared with"})
    orders: tuple[int, ...] = field(default=(8, 6, 5, 4, 3, 2), metadata={
        "help": "n-fold symmetries tried, highest first"})
    seed: int = field(default=0, metadata={"help": "seed of the surface samples"})

    def __post_init__(self) -> None:
        check_fields(self)
        check_range(self, "tolerance_d", 0, 0.2, low_open=True)
        check_range(self, "samples", 100, 100_000)
        check_range(self, "reference_samples", 1000, 1_000_000)
        if not self.orders or min(self.orders) < 2 or max(self.orders) > 12:
            raise ValueError(f"SymmetryDetectionConfig.orders must lie in 2..12, got "
                             f"{self.orders}")


def detect_symmetry(mesh: trimesh.Trimesh, config: SymmetryDetectionConfig | None = None
                    ) -> Symmetry:
    """The rotational symmetries of ``mesh`` (see the module docstring)."""
    config = config or SymmetryDetectionConfig()
    checker = _Checker(mesh, config)
    axes = _candidate_axes(mesh, checker.center, checker.reference)
    for axis in axes:
        if all(checker.fits(axis_angle_matrix(axis, a)) for a in CONTINUOUS_TURNS_RAD):
            return _revolution(axis, checker)
    group = np.eye(3)[None]
    for axis in axes:
        for order in sorted(config.orders, reverse=True):
            turn = axis_angle_matrix(axis, 2 * np.pi / order)
            if _contains(group, turn) or not checker.fits(turn):
                continue
            larger = _close_group(group, turn)
            # Turns about nearly the same axis both fit within the tolerance but generate no
            # finite group: keep a generator only if every element it brings fits too.
            if larger is not None and all(checker.fits(R) for R in larger[len(group):]):
                group = larger
            break
    return _rigid(checker.center, group)


def mesh_file_symmetry(path: str | Path, mesh: trimesh.Trimesh, shift_m: np.ndarray | None = None,
                       config: SymmetryDetectionConfig | None = None) -> Symmetry:
    """The symmetry of a mesh file's object, ``mesh`` being the file loaded in metres and moved
    by ``shift_m`` (e.g. recentred): the ``STEM.symmetry.json`` beside the file when there is
    one (ValueError naming it when malformed), else :func:`detect_symmetry`, cached."""
    path = Path(path)
    shift = np.zeros(3) if shift_m is None else np.asarray(shift_m, dtype=np.float64)
    sidecar = path.with_name(f"{path.stem}.symmetry.json")
    if sidecar.is_file():
        return read_bop_symmetry(sidecar).shifted(shift)
    config = config or SymmetryDetectionConfig()
    cached = cache_dir("symmetry") / f"{mesh_hash(mesh)[:32]}-{config.tolerance_d:g}.json"
    try:
        return Symmetry.from_json(json.loads(cached.read_text()))
    except (OSError, ValueError, TypeError):  # absent or damaged: detect again
        pass
    symmetry = detect_symmetry(mesh, config)
    cached.parent.mkdir(parents=True, exist_ok=True)
    write_atomically(cached, lambda tmp: Path(tmp).write_text(json.dumps(symmetry.to_json())))
    return symmetry


def read_bop_symmetry(path: str | Path) -> Symmetry:
    """A JSON file with BOP's ``symmetries_discrete`` / ``symmetries_continuous`` (mm); ValueError
    naming the file when it is not one."""
    path = Path(path)
    try:
        info = json.loads(path.read_text())
        if not isinstance(info, dict):
            raise ValueError("not a JSON object")
        return Symmetry.from_bop(info)
    except (ValueError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not a BOP symmetry description ({exc})") from exc


class _Checker:
    """Whether a rotation about the surface centroid maps the mesh onto itself."""

    def __init__(self, mesh: trimesh.Trimesh, config: SymmetryDetectionConfig) -> None:
        self.mesh = mesh
        self.tolerance = config.tolerance_d * mesh_diameter(mesh)
        areas = mesh.area_faces
        self.center = (mesh.triangles_center * areas[:, None]).sum(0) / areas.sum()
        points, _ = trimesh.sample.sample_surface(mesh, config.samples, seed=config.seed)
        reference, _ = trimesh.sample.sample_surface(mesh, config.reference_samples,
                                                          seed=config.seed + 1)
        order = np.random.default_rng(config.seed).permutation(len(points))
        self.points = np.asarray(points)[order] - self.center
        self.reference = np.asarray(reference)
        self.tree = cKDTree(np.concatenate([self.reference, mesh.vertices]))

    def fits(self, R: np.ndarray) -> bool:
        moved = self.points @ R.T + self.center
        for part in (moved[:PROBE_POINTS], moved[PROBE_POINTS:]):  # most candidates fail fast
            distance, _ = self.tree.query(part, distance_upper_bound=4 * self.tolerance)
            unsure = part[distance > self.tolerance]  # the sample's gaps: ask the exact surface
            if len(unsure) > 0.02 * len(part):
                return False
            if len(unsure):
                _, exact, _ = trimesh.proximity.closest_point(self.mesh, unsure)
                if np.any(exact > self.tolerance):
                    return False
        return True


def _candidate_axes(mesh: trimesh.Trimesh, center: np.ndarray, surface: np.ndarray
                    ) -> list[np.ndarray]:
    """Unit axes through the centroid worth testing, distinct up to sign: the mesh frame's
    first, then the surface's principal axes (from ``surface`` points: a mesh's vertices
    need not be spread symmetrically even when its surface is)."""
    vertices = np.asarray(mesh.vertices) - center
    _, principal = np.linalg.eigh(np.cov((surface - center).T))
    frames = [np.eye(3), principal.T[::-1]]  # rows are the frame's axes
    cube = np.array([[1, 1, 0], [1, -1, 0], [1, 0, 1], [1, 0, -1], [0, 1, 1], [0, 1, -1],
                     [1, 1, 1], [1, 1, -1], [1, -1, 1], [1, -1, -1]], dtype=np.float64)
    axes: list[np.ndarray] = []
    for frame in frames:
        local = vertices @ frame.T
        extents = np.abs(local).max(axis=0)
        for direction in [*np.eye(3), *(cube * extents), *cube]:
            axis = direction @ frame
            norm = np.linalg.norm(axis)
            if norm < 1e-12:
                continue
            axis = axis / norm
            if all(abs(axis @ other) < SAME_AXIS_COS for other in axes):
                axes.append(axis)
    return axes


def _revolution(axis: np.ndarray, checker: _Checker) -> Symmetry:
    """The continuous symmetry about ``axis``, with the end-swapping half-turn if it fits."""
    helper = np.eye(3)[int(np.argmin(np.abs(axis)))]
    across = np.cross(axis, helper)
    across /= np.linalg.norm(across)
    flip = axis_angle_matrix(across, np.pi)
    discrete = np.stack([np.eye(3), flip]) if checker.fits(flip) else np.eye(3)[None]
    return Symmetry(discrete, continuous_axis=axis,
                    discrete_t_m=checker.center - discrete @ checker.center,
                    continuous_offset_m=checker.center)


def _contains(group: np.ndarray, R: np.ndarray) -> bool:
    return bool((np.abs(group - R).reshape(len(group), -1).max(axis=1) < 1e-3).any())


def _close_group(group: np.ndarray, generator: np.ndarray) -> np.ndarray | None:
    """The group (G, 3, 3) generated by ``group`` and ``generator``, its old elements first, or
    None when it exceeds ``MAX_GROUP`` elements (the rotations form no finite group)."""
    elements = list(group)
    frontier = [generator]
    while frontier:
        candidate = _orthonormal(frontier.pop())
        if _contains(np.stack(elements), candidate):
            continue
        if len(elements) == MAX_GROUP:
            return None
        elements.append(candidate)
        frontier += [candidate @ g for g in elements] + [g @ candidate for g in elements]
    return np.stack(elements)


def _orthonormal(R: np.ndarray) -> np.ndarray:
    """The rotation nearest to ``R`` (products drift by rounding)."""
    u, _, vt = np.linalg.svd(R)
    return u @ vt


def _rigid(center: np.ndarray, rotations: np.ndarray) -> Symmetry:
    return Symmetry(rotations, discrete_t_m=center - rotations @ center)

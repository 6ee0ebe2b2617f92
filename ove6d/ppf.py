"""Point-pair features (Drost et al., CVPR 2010): the classical depth-only pose peer.

A pair of oriented points ``(m1, n1), (m2, n2)`` has the feature ``F = (‖d‖, ∠(n1, d),
∠(n2, d), ∠(n1, n2))`` with ``d = m2 − m1``, quantised (distance in steps of
``distance_step × diameter``, angles in ``angle_bins`` steps of π). The model's pairs are
hashed by feature once per object (:class:`PpfModel`). For a scene reference point, every
scene pair sharing a quantised feature with a model pair votes for that model point and the
rotation ``θ`` about the reference normal that carries one pair onto the other; the peak of a
reference's votes is a pose. Poses of all references are clustered (rotation within
``cluster_deg``, translation within ``cluster_factor × diameter``) and the cluster with the
most votes wins. Everything is vectorised over the pairs; no learned part.

Convention: points and normals (N, 3) in metres, normals unit length and oriented outwards
(model) / towards the camera (scene); the pose maps model to camera: ``x_cam = R x + t``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ove6d.config import check_fields, check_range
from ove6d.registration import camera_facing_normals

NORMAL_RADIUS = 0.05
"""Observed points' normals from their neighbours within this × the diameter."""


@dataclass(frozen=True)
class PpfConfig:
    """Quantisation, sampling and clustering of the point-pair-feature peer: Drost's 30 angle
    bins, but points sampled (and distances quantised) every 0.1 × d rather than 0.05 × d,
    which in NumPy costs ~25× the time a query (docs/benchmarks.md, "Point-pair features")."""

    distance_step: float = field(default=0.1, metadata={
        "help": "feature distance quantum and point sampling step, × the diameter"})
    angle_bins: int = field(default=30, metadata={"help": "quanta of π for feature angles"})
    reference_step: int = field(default=5, metadata={
        "help": "every this many sampled scene points is a reference point"})
    cluster_deg: float = field(default=30.0, metadata={
        "help": "poses within this rotation (and the translation) form one cluster"})
    cluster_factor: float = field(default=0.1, metadata={
        "help": "poses within this × the diameter in translation form one cluster"})

    def __post_init__(self) -> None:
        check_fields(self)
        check_range(self, "distance_step", 0.005, 0.5)
        check_range(self, "angle_bins", 4, 360)
        check_range(self, "reference_step", 1, 1000)
        check_range(self, "cluster_deg", 0.0, 180.0, low_open=True)
        check_range(self, "cluster_factor", 0.0, 1.0, low_open=True)


@dataclass(frozen=True)
class PpfModel:
    """One object's hashed point pairs: ``keys`` (P,) sorted feature keys, with the first
    point ``first`` (P,) and angle ``alpha`` (P,) of each pair; ``points`` / ``normals``
    (N, 3) the sampled model."""

    points: np.ndarray
    normals: np.ndarray
    keys: np.ndarray
    first: np.ndarray
    alpha: np.ndarray
    diameter_m: float
    config: PpfConfig


def build_ppf_model(points: np.ndarray, normals: np.ndarray, diameter_m: float,
                    config: PpfConfig | None = None) -> PpfModel:
    """Hash every ordered pair of the model's points, subsampled on a grid of
    ``distance_step × diameter`` (see the module docstring).

    Raises:
        ValueError: points and normals of different or wrong shapes, fewer than 3 points, a
            non-positive diameter.
    """
    config = config or PpfConfig()
    points, normals = _check_oriented(points, normals, "model")
    if not diameter_m > 0:
        raise ValueError(f"diameter_m must be > 0, got {diameter_m}")
    keep = _grid_sample(points, config.distance_step * diameter_m)
    points, normals = points[keep], normals[keep]
    n = len(points)
    first, second = np.nonzero(~np.eye(n, dtype=bool))
    keys, alpha = _pair_features(points, normals, first, second, diameter_m, config)
    order = np.argsort(keys, kind="stable")
    return PpfModel(points, normals, keys[order], first[order], alpha[order], diameter_m,
                    config)


def ppf_pose(model: PpfModel, scene_points: np.ndarray, scene_normals: np.ndarray
             ) -> tuple[np.ndarray, np.ndarray, int]:
    """The model's pose in the scene by voting (see the module docstring): ``(R (3, 3),
    t (3,), votes)``; votes is the winning cluster's, 0 (and the identity at the scene's
    centroid) when no pair matched.

    Raises:
        ValueError: scene points and normals of different or wrong shapes, fewer than 3.
    """
    return ppf_poses(model, scene_points, scene_normals, 1)[0]


def ppf_poses(model: PpfModel, scene_points: np.ndarray, scene_normals: np.ndarray,
              count: int) -> list[tuple[np.ndarray, np.ndarray, int]]:
    """The poses of the ``count`` clusters with most votes (fewer when there are fewer), most
    first, as :func:`ppf_pose` gives the first."""
    scene_points, scene_normals = _check_oriented(scene_points, scene_normals, "scene")
    keep = _grid_sample(scene_points, model.config.distance_step * model.diameter_m)
    return _vote(model, scene_points[keep], scene_normals[keep], count,
                 scene_points.mean(axis=0))


def ppf_poses_of_points(model: PpfModel, points_m: np.ndarray, count: int = 1
                        ) -> list[tuple[np.ndarray, np.ndarray, int]]:
    """:func:`ppf_poses` of camera-frame points (N, 3): sampled as the model was, each sample's
    normal from its neighbours among all the points within ``NORMAL_RADIUS ×`` the diameter,
    turned towards the camera.

    Raises:
        ValueError: points not (N, 3), fewer than 3.
    """
    points = np.asarray(points_m, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 3:
        raise ValueError(f"scene points must be (N, 3) with N >= 3, got {points.shape}")
    sampled = points[_grid_sample(points, model.config.distance_step * model.diameter_m)]
    normals = camera_facing_normals(points, NORMAL_RADIUS * model.diameter_m, sampled)
    return _vote(model, sampled, normals, count, points.mean(axis=0))


def _vote(model: PpfModel, points: np.ndarray, normals: np.ndarray, count: int,
          centroid: np.ndarray) -> list[tuple[np.ndarray, np.ndarray, int]]:
    """:func:`ppf_poses` of sampled scene points (any number) and their unit normals; the
    identity at ``centroid`` with 0 votes when no pair matched."""
    if count < 1:
        raise ValueError(f"count must be >= 1, got {count}")
    config, diameter = model.config, model.diameter_m
    references = np.arange(0, len(points), config.reference_step)
    near = np.linalg.norm(points[references, None] - points[None], axis=2) <= diameter
    near[np.arange(len(references)), references] = False  # a point is no pair of its own
    ref_index, other = np.nonzero(near)
    first = references[ref_index]
    keys, alpha_scene = _pair_features(points, normals, first, other, diameter, config)
    lo = np.searchsorted(model.keys, keys, side="left")
    hi = np.searchsorted(model.keys, keys, side="right")
    counts = hi - lo
    if counts.sum() == 0:
        return [(np.eye(3), np.array(centroid, dtype=np.float64), 0)]
    pair = np.repeat(np.arange(len(keys)), counts)
    match = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts) + lo[pair]
    bins = config.angle_bins * 2  # θ over the full turn
    theta = np.mod(alpha_scene[pair] - model.alpha[match], 2 * np.pi)
    theta_bin = np.minimum((theta / (2 * np.pi) * bins).astype(np.int64), bins - 1)
    n_model = len(model.points)
    cell = (ref_index[pair] * n_model + model.first[match]) * bins + theta_bin
    votes = np.bincount(cell, minlength=len(references) * n_model * bins)
    votes = votes.reshape(len(references), n_model * bins)
    best = votes.argmax(axis=1)
    peak = votes[np.arange(len(references)), best]
    poses = []
    for r in np.nonzero(peak > 0)[0]:
        m, b = divmod(int(best[r]), bins)
        R, t = _pair_pose(model.points[m], model.normals[m], points[references[r]],
                          normals[references[r]], (b + 0.5) * 2 * np.pi / bins)
        poses.append((int(peak[r]), R, t))
    clusters = _clusters(poses, np.deg2rad(config.cluster_deg), config.cluster_factor * diameter)
    return [(R, t, int(votes)) for votes, R, t in clusters[:count]]


def _check_oriented(points: np.ndarray, normals: np.ndarray, name: str
                    ) -> tuple[np.ndarray, np.ndarray]:
    points = np.asarray(points, dtype=np.float64)
    normals = np.asarray(normals, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or normals.shape != points.shape:
        raise ValueError(f"{name} points {points.shape} and normals {normals.shape} must both "
                         "be (N, 3)")
    if len(points) < 3:
        raise ValueError(f"{name} needs at least 3 points, got {len(points)}")
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    return points, normals / np.maximum(length, 1e-12)


def _grid_sample(points: np.ndarray, step_m: float) -> np.ndarray:
    """Indices of one point (the first) per cell of a ``step_m`` grid, in the input's order."""
    cells = np.floor(points / step_m).astype(np.int64)
    _, keep = np.unique(cells, axis=0, return_index=True)
    keep.sort()
    return keep


def _pair_features(points: np.ndarray, normals: np.ndarray, first: np.ndarray,
                   second: np.ndarray, diameter_m: float, config: PpfConfig
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Quantised feature keys (P,) and angles α (P,) of the pairs ``(first, second)``: α is
    the angle of the second point about the x axis once the first sits at the origin with
    its normal along x."""
    d = points[second] - points[first]
    distance = np.linalg.norm(d, axis=1)
    unit = d / np.maximum(distance, 1e-12)[:, None]
    n1, n2 = normals[first], normals[second]

    def angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.arccos(np.clip(np.einsum("ij,ij->i", a, b), -1.0, 1.0))

    quantum = np.pi / config.angle_bins
    bins = config.angle_bins + 1
    parts = [np.minimum(np.floor(a / quantum).astype(np.int64), bins - 1)
             for a in (angle(n1, unit), angle(n2, unit), angle(n1, n2))]
    step = np.floor(distance / (config.distance_step * diameter_m)).astype(np.int64)
    keys = ((step * bins + parts[0]) * bins + parts[1]) * bins + parts[2]
    local = np.einsum("nij,nj->ni", _to_x_axis(normals)[first], d)  # one per point
    return keys, np.arctan2(local[:, 2], local[:, 1])


def _to_x_axis(normals: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations taking each unit normal onto +x (Rodrigues; -x by a half-turn
    about z)."""
    x = np.array([1.0, 0.0, 0.0])
    axis = np.cross(normals, x)
    sin = np.linalg.norm(axis, axis=1)
    cos = normals @ x
    k = axis / np.maximum(sin, 1e-12)[:, None]
    K = np.zeros((len(normals), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    R = np.eye(3) + sin[:, None, None] * K + (1 - cos)[:, None, None] * (K @ K)
    flipped = (sin < 1e-9) & (cos < 0)
    R[flipped] = np.diag([-1.0, -1.0, 1.0])
    return R


def _pair_pose(model_point: np.ndarray, model_normal: np.ndarray, scene_point: np.ndarray,
               scene_normal: np.ndarray, theta: float) -> tuple[np.ndarray, np.ndarray]:
    """Model → scene: both reference points to the origin with their normals along x, then
    the model turned by ``theta`` about x."""
    R_m = _to_x_axis(model_normal[None])[0]
    R_s = _to_x_axis(scene_normal[None])[0]
    c, s = np.cos(theta), np.sin(theta)
    R_x = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    R = R_s.T @ R_x @ R_m
    return R, scene_point - R @ model_point


def _clusters(poses: list[tuple[int, np.ndarray, np.ndarray]], max_angle_rad: float,
              max_shift_m: float) -> list[list]:
    """Greedy clustering, most votes first: ``[votes in all, R, t of its strongest pose]`` of
    each cluster, most votes first."""
    poses = sorted(poses, key=lambda p: -p[0])
    clusters: list[list] = []
    for votes, R, t in poses:
        for cluster in clusters:
            cos = (np.trace(cluster[1].T @ R) - 1) / 2
            if (np.linalg.norm(cluster[2] - t) <= max_shift_m
                    and np.arccos(np.clip(cos, -1, 1)) <= max_angle_rad):
                cluster[0] += votes
                break
        else:
            clusters.append([votes, R, t])
    return sorted(clusters, key=lambda c: -c[0])

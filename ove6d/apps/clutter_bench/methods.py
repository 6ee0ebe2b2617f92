"""The benchmark's methods, each answering with the estimator's :class:`PoseEstimate`.

OVE6D's variants run :class:`PoseEstimator` (all targets of a frame in one call); the peers
run per target: Open3D FPFH + RANSAC, point-pair features (:mod:`ove6d.ppf`, each object's
pairs hashed once), or the centroid estimate ``t_init`` with the identity rotation, each
followed by the same ICP as OVE6D's (:func:`refine_object_pose`). The peers rank nothing:
their score is 1.
"""

from __future__ import annotations

import time

import numpy as np

from ove6d.apps.clutter_bench.config import PEERS, BenchConfig
from ove6d.apps.clutter_bench.frames import Frame
from ove6d.estimator import EstimatorConfig, PoseEstimate, PoseEstimator
from ove6d.mesh import ObjectModel, surface_samples
from ove6d.ppf import PpfModel, build_ppf_model, ppf_poses_of_points
from ove6d.preprocess import initial_location
from ove6d.registration import fpfh_ransac_pose, import_open3d, refine_object_pose

MIN_PEER_POINTS = 30


class Peers:
    """The peer methods of ``methods`` over one object pool, their one-time set-up (surface
    samples, Open3D, each object's point-pair table) done here, so no target's time has it."""

    def __init__(self, pool: list[ObjectModel], icp: EstimatorConfig,
                 methods: tuple[str, ...]) -> None:
        run = set(methods) & set(PEERS)
        self.objects = {o.name: o for o in pool}
        self.surfaces = {o.name: surface_samples(o.mesh) for o in pool} if run else {}
        self.icp = icp
        self.ppf_models: dict[str, PpfModel] = {
            o.name: build_ppf_model(*self.surfaces[o.name], o.diameter_m)
            for o in pool} if "ppf+icp" in run else {}
        if run:
            import_open3d()

    def estimate(self, method: str, frame: Frame) -> list[PoseEstimate]:
        """``method``'s estimate of every target of ``frame``."""
        return [self._one(method, frame, target.name, target.mask) for target in frame.targets]

    def _one(self, method: str, frame: Frame, name: str, mask: np.ndarray) -> PoseEstimate:
        start = time.perf_counter()
        obj, surface = self.objects[name], self.surfaces[name]
        observed = frame.camera.backproject(frame.depth_m, mask)
        if len(observed) < MIN_PEER_POINTS:
            return PoseEstimate(name, "mask_too_small",
                                timings_ms={"total": 1000 * (time.perf_counter() - start)})
        t_init = initial_location(frame.depth_m, mask, frame.camera)[0]
        if method == "fpfh+ransac+icp":
            R, t = fpfh_ransac_pose(observed, *surface, voxel_m=0.05 * obj.diameter_m)
        elif method == "ppf+icp":
            R, t, _ = ppf_poses_of_points(self.ppf_models[name], observed)[0]
        elif method == "centroid+icp":
            R, t = np.eye(3), t_init
        else:
            raise ValueError(f"unknown peer method {method!r}; choose from {PEERS}")
        R, t = refine_object_pose(observed, surface, obj.diameter_m, R, t,
                                  self.icp.icp_iterations, self.icp.icp_points)
        return PoseEstimate(name, "ok", R, t, score=1.0, t_init_m=t_init,
                            timings_ms={"total": 1000 * (time.perf_counter() - start)})


def run_method(method: str, frame: Frame, estimators: dict[str, PoseEstimator],
               peers: Peers) -> list[PoseEstimate]:
    """``method``'s estimates of ``frame``'s targets, in target order."""
    if method in estimators:
        return estimators[method].estimate(frame.depth_m, frame.camera,
                                           [(t.name, t.mask) for t in frame.targets])
    return peers.estimate(method, frame)


def make_estimators(config: BenchConfig, network, database) -> dict[str, PoseEstimator]:
    """One :class:`PoseEstimator` per OVE6D method of the run."""
    return {m: PoseEstimator(network, database, config.method_estimator(m))
            for m in config.methods if m not in PEERS}

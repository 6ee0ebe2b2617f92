"""Point-pair features: the classical peer recovers rendered poses and its own moved copy."""

import numpy as np
import pytest

from ove6d.camera import Camera
from ove6d.mesh import surface_samples
from ove6d.metrics import add_or_adds_error, rotation_error
from ove6d.objects.library import make_object
from ove6d.ppf import PpfConfig, build_ppf_model, ppf_pose, ppf_poses, ppf_poses_of_points
from ove6d.registration import refine_object_pose
from ove6d.render import MeshRenderer
from ove6d.transforms import random_rotations

CAMERA = Camera.linemod()


def test_a_moved_copy_of_the_model_is_found_without_icp():
    obj = make_object("blob", 9)
    points, normals = surface_samples(obj.mesh)
    model = build_ppf_model(points, normals, obj.diameter_m, PpfConfig(distance_step=0.05))
    R = random_rotations(np.random.default_rng(2), 1)[0]
    t = np.array([0.05, -0.02, 0.8])
    found_R, found_t, votes = ppf_pose(model, points @ R.T + t, normals @ R.T)
    assert votes > 0
    assert np.rad2deg(rotation_error(found_R, R)) < 3  # its own pairs vote for the pose
    assert np.linalg.norm(found_t - t) < 0.02 * obj.diameter_m
    several = ppf_poses(model, points @ R.T + t, normals @ R.T, 3)
    assert 1 <= len(several) <= 3 and several[0][2] == votes  # the strongest cluster first
    np.testing.assert_array_equal(several[0][0], found_R)


def test_rendered_views_are_recovered_with_icp_after():
    rng = np.random.default_rng(0)
    right, total = 0, 0
    for family in ("blob", "box", "bottle", "tool"):
        obj = make_object(family, 3)
        surface = surface_samples(obj.mesh)
        model = build_ppf_model(*surface, obj.diameter_m)
        with MeshRenderer([obj.mesh]) as renderer:
            for R in random_rotations(rng, 3):
                t = np.array([0.02, -0.01, 0.7])
                frame = renderer.render(CAMERA, R[None], t[None], [0])
                observed = CAMERA.backproject(frame.depth_m, frame.mask(0))
                several = ppf_poses_of_points(model, observed, 3)
                votes = [v for _, _, v in several]
                assert len(several) == 3 and votes == sorted(votes, reverse=True)
                assert all(rotation_error(R_other, several[0][0]) > np.deg2rad(30)
                           or np.linalg.norm(t_other - several[0][1]) > 0.1 * obj.diameter_m
                           for R_other, t_other, _ in several[1:])  # other clusters
                R_ppf, t_ppf, _ = several[0]
                R_icp, t_icp = refine_object_pose(observed, surface, obj.diameter_m, R_ppf,
                                                  t_ppf, 30, 600)
                error = add_or_adds_error(R_icp, t_icp, R, t, obj.mesh.vertices, obj.symmetry)
                right += error < 0.1 * obj.diameter_m
                total += 1
    assert right >= 0.8 * total


def test_bad_inputs_raise_clear_errors():
    points = np.random.default_rng(0).normal(size=(50, 3))
    with pytest.raises(ValueError, match="normals"):
        build_ppf_model(points, points[:-1], 0.1)
    with pytest.raises(ValueError, match="diameter"):
        build_ppf_model(points, points, 0.0)
    model = build_ppf_model(points, points, 1.0)
    with pytest.raises(ValueError, match="at least 3"):
        ppf_pose(model, points[:2], points[:2])
    with pytest.raises(ValueError, match="count"):
        ppf_poses(model, points, points, 0)
    with pytest.raises(ValueError, match="N >= 3"):
        ppf_poses_of_points(model, points[:2])
    clump = np.array([0.0, 0.0, 0.7]) + 1e-4 * points[:10]
    (R, t, votes), = ppf_poses_of_points(model, clump)  # 10 points, 1 sample: no pair
    assert votes == 0 and np.allclose(t, clump.mean(axis=0)) and np.allclose(R, np.eye(3))
    with pytest.raises(ValueError, match="angle_bins"):
        PpfConfig(angle_bins=2)

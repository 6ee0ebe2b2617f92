import numpy as np
import trimesh

from ove6d.registration import camera_facing_normals, import_open3d, refine_pose_icp
from ove6d.transforms import axis_angle_matrix


def _box_surface(count=3000):
    mesh = trimesh.creation.box(extents=[0.12, 0.08, 0.05])
    points, faces = trimesh.sample.sample_surface_even(mesh, count, seed=0)
    return np.asarray(points), np.asarray(mesh.face_normals[faces])


def test_open3d_imports():
    o3d = import_open3d()
    assert hasattr(o3d.pipelines.registration, "registration_icp")


def test_icp_pulls_a_perturbed_pose_back_onto_the_observed_surface():
    points, normals = _box_surface()
    R_true = axis_angle_matrix(np.array([1.0, 2.0, 0.5]) / np.linalg.norm([1.0, 2.0, 0.5]), 0.7)
    t_true = np.array([0.02, -0.01, 0.6])
    observed = points @ R_true.T + t_true
    facing = np.einsum("ij,ij->i", observed, normals @ R_true.T) < 0
    observed = observed[facing]  # what a depth camera sees
    R_start = axis_angle_matrix(np.array([0.0, 0.0, 1.0]), np.deg2rad(6.0)) @ R_true
    t_start = t_true + np.array([0.006, -0.004, 0.008])
    R, t = refine_pose_icp(observed, points, normals, R_start, t_start, (0.02, 0.005))
    angle = np.arccos(np.clip((np.trace(R.T @ R_true) - 1) / 2, -1, 1))
    assert np.rad2deg(angle) < 0.5 and np.linalg.norm(t - t_true) < 1e-3


def test_icp_returns_the_input_when_there_is_too_little_to_register():
    points, normals = _box_surface()
    R, t = np.eye(3), np.array([0.0, 0.0, 0.5])
    R_out, t_out = refine_pose_icp(np.zeros((3, 3)), points, normals, R, t, (0.02,))
    assert R_out is R and t_out is t


def test_camera_facing_normals_of_a_sphere_are_radial_and_face_the_camera():
    centre = np.array([0.02, -0.01, 0.7])
    directions = np.random.default_rng(0).normal(size=(4000, 3))
    points = centre + 0.05 * directions / np.linalg.norm(directions, axis=1, keepdims=True)
    points = points[np.einsum("ij,ij->i", points - centre, points) < 0]  # the camera's side
    normals = camera_facing_normals(points, 0.01)
    radial = (points - centre) / 0.05
    assert np.einsum("ij,ij->i", normals, radial).min() > 0.99  # outward = towards the camera
    some = points[::50]  # normals at a few points from the neighbours among all
    np.testing.assert_allclose(camera_facing_normals(points, 0.01, some), normals[::50],
                               atol=1e-9)


def test_camera_facing_normals_without_neighbours_face_the_camera():
    points = np.array([[0.0, 0.0, 1.0], [0.5, 0.0, 1.0], [0.0, 0.5, 1.0]])
    normals = camera_facing_normals(points, 0.01)  # each point alone within 1 cm
    np.testing.assert_allclose(normals, -points / np.linalg.norm(points, axis=1, keepdims=True))

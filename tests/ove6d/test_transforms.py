import numpy as np
import pytest

from ove6d.camera import Camera
from ove6d.transforms import (
    as_rotation_matrices,
    axis_angle_matrix,
    fibonacci_sphere,
    inplane_rotation,
    look_at_rotation,
    matrix_from_quat_wxyz,
    quat_wxyz_from_matrix,
    random_rotations,
    rotation_angle_rad,
)


def test_quaternion_round_trip(rng):
    R = random_rotations(rng, 200)
    np.testing.assert_allclose(matrix_from_quat_wxyz(quat_wxyz_from_matrix(R)), R, atol=1e-9)


@pytest.mark.parametrize("angle_rad", [np.pi, np.pi - 1e-9, np.pi - 1e-12, np.pi / 2, 1e-9])
def test_quaternion_round_trip_of_half_turns_and_near_half_turns(rng, angle_rad):
    axes = np.concatenate([np.eye(3), -np.eye(3), rng.normal(size=(1000, 3))])
    R = np.stack([axis_angle_matrix(a, angle_rad) for a in axes])
    q = quat_wxyz_from_matrix(R)
    assert np.all(q[:, 0] >= 0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(rotation_angle_rad(matrix_from_quat_wxyz(q), R), 0.0, atol=1e-6)
    np.testing.assert_allclose(matrix_from_quat_wxyz(q), R, atol=1e-9)


def test_quaternion_agrees_with_mujoco(rng):
    import mujoco

    R = np.concatenate([random_rotations(rng, 50),
                        np.stack([axis_angle_matrix(a, np.pi) for a in rng.normal(size=(50, 3))])])
    for matrix, q in zip(R, quat_wxyz_from_matrix(R)):
        expected = np.zeros(4)
        mujoco.mju_mat2Quat(expected, matrix.ravel())
        assert min(np.abs(q - expected).max(), np.abs(q + expected).max()) < 1e-9


def test_axis_angle_known_value():
    R = axis_angle_matrix(np.array([0.0, 0.0, 1.0]), np.pi / 2)
    np.testing.assert_allclose(R @ [1.0, 0, 0], [0.0, 1, 0], atol=1e-12)


def test_inplane_rotation_spins_image_about_principal_point():
    camera = Camera(200, 200, 300.0, 300.0, 99.5, 99.5)
    point = np.array([[0.05, 0.0, 1.0]])  # right of the centre
    turned = (inplane_rotation(np.pi / 2) @ point.T).T
    uv = camera.project(turned)[0]
    assert uv[1] > camera.cy + 10  # x right turns into y down: clockwise on screen
    assert abs(uv[0] - camera.cx) < 1e-9


def test_rotation_angle():
    R = axis_angle_matrix(np.array([1.0, 1, 0]), 0.3)
    assert rotation_angle_rad(np.eye(3), R) == pytest.approx(0.3)


def test_look_at_puts_target_at_centre_and_up_upwards():
    camera = Camera(640, 480, 500.0, 500.0, 319.5, 239.5)
    eye = np.array([0.6, -0.4, 0.5])
    R_cam2world = look_at_rotation(eye, np.zeros(3), up=np.array([0.0, 0.0, 1.0]))
    assert np.linalg.det(R_cam2world) == pytest.approx(1.0)

    def to_cam(p):
        return (R_cam2world.T @ (p - eye))[None]

    np.testing.assert_allclose(camera.project(to_cam(np.zeros(3)))[0], [319.5, 239.5], atol=1e-9)
    above = camera.project(to_cam(np.array([0.0, 0.0, 0.1])))[0]
    assert above[1] < 239.5 - 10  # higher in the world = higher in the image (smaller v)


def test_look_at_rejects_degenerate_input():
    with pytest.raises(ValueError, match="coincide"):
        look_at_rotation(np.ones(3), np.ones(3), np.array([0.0, 0, 1]))
    with pytest.raises(ValueError, match="parallel"):
        look_at_rotation(np.array([0.0, 0, 1]), np.zeros(3), np.array([0.0, 0, 1]))


def test_as_rotation_matrices_rejects_non_rotations():
    with pytest.raises(ValueError, match="shape"):
        as_rotation_matrices(np.eye(4))
    with pytest.raises(ValueError, match="rotation"):
        as_rotation_matrices(np.diag([1.0, 1.0, -1.0]))
    with pytest.raises(ValueError, match="NaN"):
        as_rotation_matrices(np.full((3, 3), np.nan))


def test_fibonacci_sphere_is_near_uniform():
    v = fibonacci_sphere(2000)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0)
    assert np.abs(v.mean(axis=0)).max() < 0.01
    # every direction has a lattice point within ~2.5x the mean spacing
    probes = fibonacci_sphere(97) @ axis_angle_matrix(np.array([1.0, 2, 3]), 0.7).T
    nearest = np.arccos(np.clip(probes @ v.T, -1, 1)).min(axis=1)
    assert nearest.max() < 2.5 * np.sqrt(4 * np.pi / 2000)


def test_viewpoint_rotations_are_look_at_rotations_row_by_row_poles_included():
    from ove6d.transforms import fibonacci_sphere, look_at_rotation, viewpoint_rotations

    d = np.concatenate([fibonacci_sphere(500), [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]])
    R = viewpoint_rotations(d)
    for direction, R_obj2cam in zip(d, R):
        up = [0.0, 0.0, 1.0] if abs(direction[2]) < 0.999 else [1.0, 0.0, 0.0]
        np.testing.assert_array_equal(R_obj2cam, look_at_rotation(direction, np.zeros(3),
                                                                  np.array(up)).T)
    np.testing.assert_allclose(np.einsum("nji,nj->ni", R, np.tile([0, 0, 1.0], (len(d), 1))),
                               -d, atol=1e-12)  # the camera looks along -direction

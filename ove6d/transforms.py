"""Rotations and rigid transforms shared by every module.

Convention: rotation matrices act on column vectors, ``x_cam = R_obj2cam @ x_obj + t_obj2cam``;
quaternions are MuJoCo's scalar-first ``(w, x, y, z)``; camera frames follow OpenCV
(x right, y down, z forward); lengths are metres.
"""

from __future__ import annotations

import numpy as np


def as_rotation_matrices(R: np.ndarray, name: str = "R") -> np.ndarray:
    """Check that ``R`` is a (3, 3) or (B, 3, 3) array of proper rotations and return it as float64.

    Raises:
        ValueError: wrong shape, non-finite entries, or a matrix that is not orthonormal with det +1.
    """
    R = np.asarray(R, dtype=np.float64)
    if R.shape[-2:] != (3, 3) or R.ndim not in (2, 3):
        raise ValueError(f"{name} must have shape (3, 3) or (B, 3, 3), got {R.shape}")
    if not np.all(np.isfinite(R)):
        raise ValueError(f"{name} contains NaN or inf")
    gram = np.einsum("...ji,...jk->...ik", R, R)
    if not np.allclose(gram, np.eye(3), atol=1e-4) or not np.all(np.linalg.det(R) > 0):
        raise ValueError(f"{name} is not a rotation matrix (orthonormal with determinant +1)")
    return R


def quat_wxyz_from_matrix(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4), scalar first, w >= 0.

    Shepperd's method: of the four ways to read a quaternion off R, each row takes the one
    whose pivot (4·w², 4·x², 4·y² or 4·z²) is largest, so no division is ever by a small
    number; exact half-turns (w = 0) and angles near π come out right.
    """
    R = np.asarray(R, dtype=np.float64)
    m = {f"{i}{j}": R[..., i, j] for i in range(3) for j in range(3)}
    trace = m["00"] + m["11"] + m["22"]
    # Row k is 4·q·q_k for the pivot component q_k; any row gives q after normalising.
    candidates = np.stack([
        np.stack([1 + trace, m["21"] - m["12"], m["02"] - m["20"], m["10"] - m["01"]], -1),
        np.stack([m["21"] - m["12"], 1 + m["00"] - m["11"] - m["22"], m["01"] + m["10"],
                  m["02"] + m["20"]], -1),
        np.stack([m["02"] - m["20"], m["01"] + m["10"], 1 - m["00"] + m["11"] - m["22"],
                  m["12"] + m["21"]], -1),
        np.stack([m["10"] - m["01"], m["02"] + m["20"], m["12"] + m["21"],
                  1 - m["00"] - m["11"] + m["22"]], -1),
    ], axis=-2)  # (..., 4 candidates, 4)
    pivot = np.argmax(np.stack([trace, m["00"], m["11"], m["22"]], -1), axis=-1)
    q = np.take_along_axis(candidates, pivot[..., None, None], axis=-2)[..., 0, :]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def matrix_from_quat_wxyz(q: np.ndarray) -> np.ndarray:
    """Quaternions (..., 4), scalar first, any norm > 0 -> rotation matrices (..., 3, 3)."""
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def axis_angle_matrix(axis: np.ndarray, angle_rad: float | np.ndarray) -> np.ndarray:
    """Rotation about a unit ``axis`` (3,) by ``angle_rad`` (scalar or (B,)) -> (3, 3) or (B, 3, 3)."""
    axis = np.asarray(axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    angle = np.asarray(angle_rad, dtype=np.float64)
    half = angle[..., None] / 2
    q = np.concatenate([np.cos(half), np.sin(half) * axis], axis=-1)
    return matrix_from_quat_wxyz(q)


def inplane_rotation(theta_rad: float | np.ndarray) -> np.ndarray:
    """Rotation by ``theta_rad`` about the camera's optical axis (+z): Rz(θ), (3, 3) or (B, 3, 3).

    Convention: applied on the left of an object-to-camera rotation, ``Rz(θ) @ R_obj2cam`` spins
    the object's image by θ about the principal point (clockwise on screen, as y points down).
    """
    return axis_angle_matrix(np.array([0.0, 0.0, 1.0]), theta_rad)


def random_rotations(rng: np.random.Generator, count: int) -> np.ndarray:
    """``count`` rotations drawn uniformly from SO(3) (uniform unit quaternions) -> (count, 3, 3)."""
    q = rng.normal(size=(count, 4))
    return matrix_from_quat_wxyz(q)


def look_at_rotation(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Camera-to-world rotation (3, 3) of an OpenCV camera at ``eye`` looking at ``target``.

    Columns are the camera's x (right), y (down) and z (forward) axes in world coordinates;
    ``up`` is the world direction that should appear upwards in the image.

    Raises:
        ValueError: eye equals target, or the viewing direction is parallel to ``up``.
    """
    forward = np.asarray(target, dtype=np.float64) - np.asarray(eye, dtype=np.float64)
    norm = np.linalg.norm(forward)
    if norm < 1e-12:
        raise ValueError("look_at_rotation: eye and target coincide")
    z = forward / norm
    x = np.cross(z, np.asarray(up, dtype=np.float64))
    if np.linalg.norm(x) < 1e-9:
        raise ValueError("look_at_rotation: viewing direction is parallel to the up vector")
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def fibonacci_sphere(count: int) -> np.ndarray:
    """``count`` near-uniform unit vectors on the sphere (Fibonacci lattice) -> (count, 3)."""
    if count < 1:
        raise ValueError(f"fibonacci_sphere needs count >= 1, got {count}")
    i = np.arange(count, dtype=np.float64) + 0.5
    z = 1.0 - 2.0 * i / count
    r = np.sqrt(np.maximum(0.0, 1.0 - z * z))
    phi = np.pi * (1.0 + 5**0.5) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def rotation_angle_rad(R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
    """Geodesic angle between rotations (..., 3, 3) in radians, in [0, π]."""
    R_rel = np.einsum("...ji,...jk->...ik", R_a, R_b)
    cos = (np.trace(R_rel, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.arccos(np.clip(cos, -1.0, 1.0))


def viewpoint_rotations(directions: np.ndarray) -> np.ndarray:
    """Object-to-camera rotations (N, 3, 3) of cameras looking at the object's origin from unit
    ``directions`` (N, 3) (camera positions in the object frame), object +z shown upwards (+x
    when looking along z). The viewing direction ``R.T @ e_z`` is ``-direction``. Row by row
    what :func:`look_at_rotation` gives (transposed), in one vectorised pass."""
    d = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    up = np.where((np.abs(d[:, 2]) < 0.999)[:, None], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    z = -d / np.linalg.norm(d, axis=1, keepdims=True)
    x = np.cross(z, up)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)  # rows: the camera axes in the object frame

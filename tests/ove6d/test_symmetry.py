import numpy as np
import pytest

from ove6d.symmetry import Symmetry
from ove6d.transforms import rotation_angle_rad


def _is_group(rotations: np.ndarray) -> bool:
    products = np.einsum("aij,bjk->abik", rotations, rotations).reshape(-1, 3, 3)
    return all(rotation_angle_rad(rotations, P).min() < 1e-6 for P in products)


def test_discrete_groups_are_closed():
    assert _is_group(Symmetry.box().discrete)
    assert _is_group(Symmetry.cyclic(np.array([0.0, 0, 1]), 4).discrete)
    assert _is_group(Symmetry.cyclic(np.array([0.0, 0, 1]), 3, flip_axis=np.array([1.0, 0, 0]))
                     .discrete)


def test_kinds_and_sampled_rotations():
    assert Symmetry.none().kind == "none"
    assert Symmetry.box().kind == "discrete"
    can = Symmetry.revolution(np.array([0.0, 0, 2]), flip_axis=np.array([1.0, 0, 0]))
    assert can.kind == "continuous"
    np.testing.assert_allclose(can.continuous_axis, [0.0, 0.0, 1.0])
    assert can.rotations(continuous_steps=12).shape == (24, 3, 3)


def test_json_round_trip():
    sym = Symmetry.revolution(np.array([0.0, 1, 0]), flip_axis=np.array([1.0, 0, 0]))
    back = Symmetry.from_json(sym.to_json())
    np.testing.assert_allclose(back.discrete, sym.discrete)
    np.testing.assert_allclose(back.continuous_axis, sym.continuous_axis)


def test_bop_form():
    info = Symmetry.box().to_bop()
    assert len(info["symmetries_discrete"]) == 3
    T = np.array(info["symmetries_discrete"][0]).reshape(4, 4)
    np.testing.assert_allclose(T[3], [0, 0, 0, 1])
    assert "symmetries_continuous" not in info


def test_invalid_symmetries_raise():
    with pytest.raises(ValueError, match="identity"):
        Symmetry(np.diag([1.0, -1, -1])[None])
    with pytest.raises(ValueError, match="order"):
        Symmetry.cyclic(np.array([0.0, 0, 1]), 0)
    with pytest.raises(ValueError, match="non-zero"):
        Symmetry(np.eye(3)[None], continuous_axis=np.zeros(3))
    with pytest.raises(ValueError, match="dict"):
        Symmetry.from_json([1, 2])


def test_transforms_about_an_offset_axis_keep_points_on_their_circle():
    offset = np.array([0.01, -0.02, 0.0])
    symmetry = Symmetry(np.eye(3)[None], continuous_axis=np.array([0.0, 0, 1]),
                        continuous_offset_m=offset)
    angles = np.linspace(0, 2 * np.pi, 7)
    points = offset + np.stack([0.03 * np.cos(angles), 0.03 * np.sin(angles),
                                np.linspace(-0.05, 0.05, 7)], axis=1)
    R, t = symmetry.transforms(max_step_d=0.1)
    assert len(R) == 32  # ceil(π / 0.1)
    moved = np.einsum("gij,nj->gni", R, points) + t[:, None]
    np.testing.assert_allclose(np.linalg.norm((moved - offset)[..., :2], axis=-1), 0.03)
    np.testing.assert_allclose(moved[..., 2], np.broadcast_to(points[:, 2], moved.shape[:2]))
    back = Symmetry.from_bop(symmetry.to_bop())
    np.testing.assert_allclose(back.continuous_offset_m, offset)
    np.testing.assert_allclose(Symmetry.from_json(symmetry.to_json()).continuous_offset_m, offset)
    with pytest.raises(ValueError, match="max_step_d"):
        symmetry.transforms(0.0)

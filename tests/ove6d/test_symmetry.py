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

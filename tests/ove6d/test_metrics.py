import numpy as np
import pytest

from ove6d.metrics import (
    add_error,
    add_or_adds_error,
    adds_error,
    rotation_error,
    translation_error,
)
from ove6d.symmetry import Symmetry
from ove6d.transforms import axis_angle_matrix

SQUARE = np.array([[1.0, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0]]) * 0.05  # 4-fold about z


def test_identity_pose_has_zero_errors():
    R, t = np.eye(3), np.array([0.0, 0.0, 1.0])
    assert add_error(R, t, R, t, SQUARE) == 0.0
    assert adds_error(R, t, R, t, SQUARE) == 0.0
    assert translation_error(t, t) == 0.0
    assert rotation_error(R, R) == 0.0


def test_a_translation_offset_is_the_add_error():
    R, t = np.eye(3), np.zeros(3)
    assert add_error(R, t + [0.003, 0.004, 0.0], R, t, SQUARE) == pytest.approx(0.005)
    assert translation_error(t + [0.0, 0.0, 0.02], t) == pytest.approx(0.02)


def test_a_symmetry_rotation_costs_add_but_not_adds():
    R_sym = axis_angle_matrix(np.array([0.0, 0.0, 1.0]), np.pi / 2)
    t = np.array([0.0, 0.0, 0.5])
    # Each point moves to its neighbour: distance 0.05·√2.
    assert add_error(R_sym, t, np.eye(3), t, SQUARE) == pytest.approx(0.05 * np.sqrt(2))
    assert adds_error(R_sym, t, np.eye(3), t, SQUARE) == pytest.approx(0.0, abs=1e-12)
    four_fold = Symmetry.cyclic(np.array([0.0, 0.0, 1.0]), 4)
    assert add_or_adds_error(R_sym, t, np.eye(3), t, SQUARE, four_fold) == pytest.approx(0.0)
    assert rotation_error(R_sym, np.eye(3), four_fold) == pytest.approx(0.0, abs=1e-6)
    assert rotation_error(R_sym, np.eye(3)) == pytest.approx(np.pi / 2)


def test_bad_model_points_raise():
    with pytest.raises(ValueError, match="model points"):
        add_error(np.eye(3), np.zeros(3), np.eye(3), np.zeros(3), np.zeros((0, 3)))

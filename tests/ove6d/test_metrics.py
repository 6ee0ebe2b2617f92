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


def test_mssd_and_mspd_of_known_offsets():
    from ove6d.metrics import mspd_error, mssd_error

    K = np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 1]])
    t = np.array([0.0, 0.0, 1.0])
    shifted = t + [0.01, 0.0, 0.0]
    assert mssd_error(np.eye(3), shifted, np.eye(3), t, SQUARE) == pytest.approx(0.01)
    assert mspd_error(np.eye(3), shifted, np.eye(3), t, SQUARE, K) == pytest.approx(5.0)
    R_sym = axis_angle_matrix(np.array([0.0, 0.0, 1.0]), np.pi / 2)
    four_fold = Symmetry.cyclic(np.array([0.0, 0.0, 1.0]), 4)
    assert mssd_error(R_sym, t, np.eye(3), t, SQUARE, four_fold) == pytest.approx(0.0, abs=1e-12)
    assert mssd_error(R_sym, t, np.eye(3), t, SQUARE) == pytest.approx(0.05 * np.sqrt(2))


def test_vsd_on_hand_made_depth_images():
    from ove6d.metrics import vsd_error

    test = np.full((10, 10), 1.0)
    gt = np.zeros((10, 10))
    gt[2:6, 2:6] = 0.9  # a 4×4 object in front of a wall at 1 m
    assert vsd_error(test * np.where(gt > 0, 0.9, 1.0), gt, gt) == 0.0
    observed = np.where(gt > 0, 0.9, 1.0)
    shifted = np.zeros((10, 10))
    shifted[2:6, 4:8] = 0.9  # half overlapping: 8 of 24 union pixels agree
    assert vsd_error(observed, shifted, gt) == pytest.approx(16 / 24)
    deeper = np.where(gt > 0, 0.9 + 0.03, 0.0)  # 3 cm off: beyond tau = 2 cm, but visible
    assert vsd_error(observed, deeper, gt, delta_m=0.05) == pytest.approx(1.0)
    hidden = np.zeros((10, 10))
    hidden[2:6, 2:6] = 1.5  # behind the wall: not visible at all
    assert vsd_error(observed, hidden, gt) == pytest.approx(1.0)


def test_recall_averages_over_thresholds_and_counts_nan_as_miss():
    from ove6d.metrics import recall

    errors = np.array([0.01, 0.04, 0.2, np.nan])
    assert recall(errors, 0.05) == pytest.approx(0.5)
    assert recall(errors, np.array([0.02, 0.05, 0.3])) == pytest.approx((1 + 2 + 3) / 12)


def test_an_error_exactly_at_the_threshold_is_a_miss_as_in_bop():
    from ove6d.metrics import recall

    R, t = np.eye(3), np.zeros(3)
    diameter = 0.1
    error = add_error(R, t + [0.1 * diameter, 0.0, 0.0], R, t, SQUARE)
    assert error == pytest.approx(0.1 * diameter)
    assert recall([error], 0.1 * diameter) == 0.0  # BOP counts e < θ
    assert recall([error * 0.999], 0.1 * diameter) == 1.0

import warnings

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
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no division warnings: points behind are infinitely off
        assert mspd_error(np.eye(3), -t, np.eye(3), t, SQUARE, K) == np.inf


def test_vsd_compares_distances_not_z_depths():
    from ove6d.metrics import distance_image, vsd_errors

    K = np.array([[1.0, 0, 1], [0, 1, 1], [0, 0, 1]])  # 3×3 image: rays at 0, 45° and 54.7°
    factor = np.sqrt(1 + np.array([[2, 1, 2], [1, 0, 1], [2, 1, 2]]))
    np.testing.assert_allclose(distance_image(np.ones((3, 3)), K), factor)
    missing = np.zeros((3, 3))  # no test depth: every rendered pixel is visible (BOP'19)
    gt, est = np.full((3, 3), 1.0), np.full((3, 3), 1.027)
    # distance differences 0.027·factor: centre 0.027, edges 0.0382, corners 0.0468;
    # tau = 0.005 … 0.05 for a 0.1 m object
    expected = [1, 1, 1, 1, 1, 8 / 9, 8 / 9, 4 / 9, 4 / 9, 0]
    np.testing.assert_allclose(vsd_errors(missing, est, gt, K, 0.1), expected)


def _vsd_case():
    """A 1×6 image worked out by hand from BOP'19's definition (δ = 15 mm, d = 0.2 m).

    pixel:   0: GT only · 1: both agree · 2: no test depth, both 65 mm apart · 3: the estimate
    is 17.5 mm behind the test depth (not visible by itself) where the GT is visible, 12.5 mm
    apart · 4: an occluder hides both · 5: estimate only.
    """
    test = np.array([[1.0, 1.0, 0.0, 1.0, 0.5, 1.0]])
    gt = np.array([[0.9, 0.9, 0.9, 1.005, 0.9, 0.0]])
    est = np.array([[0.0, 0.9, 0.965, 1.0175, 0.9, 0.9]])
    K = np.array([[1000.0, 0, 2.5], [0, 1000, 0], [0, 0, 1]])  # rays ~1e-5 off axis
    return test, est, gt, K


def test_vsd_counts_the_estimate_visible_where_the_gt_is_visible():
    from ove6d.metrics import vsd_errors

    test, est, gt, K = _vsd_case()
    # union {0, 1, 2, 3, 5}; 0 and 5 in one only; of {1, 2, 3}: pixel 3 wrong at tau = 0.01·d…
    expected = [4 / 5] + [3 / 5] * 5 + [2 / 5] * 4
    np.testing.assert_allclose(vsd_errors(test, est, gt, K, 0.2), expected, atol=1e-9)
    # without the GT term pixel 3 would be in one mask only: at least 3/5 everywhere
    assert vsd_errors(test, est, gt, K, 0.2)[-1] < 3 / 5
    assert vsd_errors(test, gt, gt, K, 0.2).max() == 0.0
    hidden = np.where(gt > 0, 2.0, 0.0)  # far behind everything: never visible
    assert vsd_errors(test, hidden, gt, K, 0.2).min() == 1.0


def test_ar_vsd_over_the_bop19_grids_by_hand():
    from ove6d.metrics import VSD_THRESHOLDS, recall, vsd_errors

    test, est, gt, K = _vsd_case()
    errors = vsd_errors(test, est, gt, K, 0.2)
    # 0.8 and 0.6 pass no theta <= 0.5; 0.4 passes theta 0.45 and 0.5: 4 taus × 2 / 100 cells
    assert recall(errors[None], VSD_THRESHOLDS) == pytest.approx(0.08)
    targets = np.stack([errors, np.zeros(10), np.full(10, np.nan)])  # perfect; no estimate
    assert recall(targets, VSD_THRESHOLDS) == pytest.approx((0.08 + 1 + 0) / 3)


def test_vsd_bad_input_raises():
    from ove6d.metrics import vsd_errors

    test, est, gt, K = _vsd_case()
    with pytest.raises(ValueError, match="differ in shape"):
        vsd_errors(test, est[:, :3], gt, K, 0.2)
    with pytest.raises(ValueError, match="diameter_m"):
        vsd_errors(test, est, gt, K, 0.0)


def test_mssd_of_a_can_matches_dense_sampling_of_its_symmetry(rng):
    import trimesh

    from ove6d.metrics import mspd_error, mssd_error

    can = trimesh.creation.cylinder(radius=0.04, height=0.12, sections=64)
    points, diameter = can.vertices, np.sqrt(0.08**2 + 0.12**2)
    z, x = np.array([0.0, 0, 1]), np.array([1.0, 0, 0])
    symmetry = Symmetry.revolution(z, flip_axis=x)
    assert len(symmetry.transforms()[0]) == 2 * 315  # BOP: ceil(π / 0.01) steps per flip
    dense_group = [axis_angle_matrix(z, a) @ D for a in np.linspace(0, 2 * np.pi, 20000)
                   for D in symmetry.discrete]
    R_gt, t_gt = axis_angle_matrix(np.array([1.0, 2, 3]), 0.8), np.array([0.02, -0.01, 0.7])
    t_est = t_gt + [0.002, 0.0, -0.001]
    for k, spin in enumerate([0.3, *rng.uniform(0, 2 * np.pi, 4)]):
        R_est = R_gt @ axis_angle_matrix(z, spin) @ axis_angle_matrix(x, 0.05)
        dense = min(np.linalg.norm(points @ R_est.T - points @ (R_gt @ S).T + (t_est - t_gt),
                                   axis=1).max() for S in dense_group)
        error = mssd_error(R_est, t_est, R_gt, t_gt, points, symmetry)
        # the rim moves at most 0.01·d per step, so half of that at worst; 5° steps: 1.2 mm off
        assert dense - 1e-9 <= error <= dense + (1e-4 if k == 0 else 0.005 * diameter)
    K = np.array([[572.4, 0, 325.3], [0, 573.6, 242.0], [0, 0, 1]])
    R_sym = R_gt @ axis_angle_matrix(z, 2 * np.pi * 7 / 315) @ symmetry.discrete[1]
    assert mspd_error(R_sym, t_gt, R_gt, t_gt, points, K, symmetry) == pytest.approx(0, abs=1e-9)
    assert mssd_error(R_sym, t_gt, R_gt, t_gt, points, symmetry) == pytest.approx(0, abs=1e-12)


def test_a_bop_symmetry_with_translation_round_trips_read_metric_write():
    from ove6d.bop import symmetry_from_bop
    from ove6d.metrics import mssd_error

    # a box centred at x = 20 mm: its half-turn about the vertical line through the centre is
    # x ↦ Rz(π) x + (40 mm, 0, 0)
    box = np.array([[x, y, z] for x in (-0.03, 0.07) for y in (-0.03, 0.03)
                    for z in (-0.02, 0.02)])
    entry = {"symmetries_discrete": [[-1, 0, 0, 40, 0, -1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]]}
    symmetry = symmetry_from_bop(entry, "models_info.json, object 1")
    np.testing.assert_allclose(symmetry.discrete_t_m[1], [0.04, 0.0, 0.0])
    R_gt, t_gt = axis_angle_matrix(np.array([0.0, 1, 1]), 0.4), np.array([0.0, 0.0, 0.8])
    S, s = symmetry.discrete[1], symmetry.discrete_t_m[1]
    R_alike, t_alike = R_gt @ S, R_gt @ s + t_gt  # looks exactly like the GT
    assert mssd_error(R_alike, t_alike, R_gt, t_gt, box, symmetry) == pytest.approx(0, abs=1e-12)
    dropped = Symmetry(symmetry.discrete)  # the translation part ignored
    assert mssd_error(R_alike, t_alike, R_gt, t_gt, box, dropped) > 0.03
    assert symmetry.to_bop() == entry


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

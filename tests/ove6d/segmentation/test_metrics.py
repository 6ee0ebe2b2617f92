"""UOIS metrics on hand-made label images: every count below is worked out by hand."""

import numpy as np
import pytest

from ove6d.segmentation.metrics import boundary_map, boundary_tolerance_px, segmentation_scores


def _two_squares() -> np.ndarray:
    true = np.zeros((40, 40), dtype=np.int32)
    true[2:12, 2:12] = 1  # 100 px
    true[20:30, 20:40] = 2  # 200 px
    return true


def test_a_perfect_prediction_scores_one_whatever_its_label_values():
    true = _two_squares()
    predicted = np.where(true == 1, 7, np.where(true == 2, 3, 0))
    s = segmentation_scores(predicted, true)
    assert s["overlap_f"] == pytest.approx(1.0) and s["boundary_f"] == pytest.approx(1.0)
    assert s["detected"] == 2 and list(s["matched_ids"]) == [7, 3]


def test_a_merged_pair_matches_the_larger_object_only():
    true = _two_squares()
    predicted = (true > 0).astype(np.int32)  # one instance over both: 300 px
    s = segmentation_scores(predicted, true)
    # Hungarian pairs the merged mask with object 2: intersection 200 of 300 predicted pixels.
    assert s["overlap_p"] == pytest.approx(200 / 300)
    assert s["overlap_r"] == pytest.approx(200 / 300)
    assert s["object_f"] == pytest.approx([0.0, 2 * 200 / (300 + 200)])
    assert s["detected"] == 1  # F 0.8 > 0.75; object 1 is unmatched


def test_a_split_object_loses_recall_not_precision():
    true = np.zeros((40, 40), dtype=np.int32)
    true[10:20, 0:20] = 1  # 200 px
    predicted = np.zeros_like(true)
    predicted[10:20, 0:10] = 1
    predicted[10:20, 10:20] = 2
    s = segmentation_scores(predicted, true)
    assert s["overlap_p"] == pytest.approx(100 / 200)  # the unmatched half is a false positive
    assert s["overlap_r"] == pytest.approx(100 / 200)
    assert s["object_f"][0] == pytest.approx(2 * 100 / 300)
    assert s["detected"] == 0


def test_a_missed_object_lowers_recall():
    true = _two_squares()
    predicted = np.where(true == 2, 1, 0)
    s = segmentation_scores(predicted, true)
    assert s["overlap_p"] == pytest.approx(1.0)
    assert s["overlap_r"] == pytest.approx(200 / 300)
    assert s["overlap_f"] == pytest.approx(0.8)
    assert list(s["object_f"]) == [0.0, 1.0] and s["detected"] == 1


@pytest.mark.parametrize(("pred_any", "true_any", "prf"), [
    (False, True, (1.0, 0.0, 0.0)), (True, False, (0.0, 1.0, 0.0)), (False, False, (1.0, 1.0, 1.0))])
def test_empty_cases_follow_uois(pred_any, true_any, prf):
    true = _two_squares() if true_any else np.zeros((40, 40), dtype=np.int32)
    predicted = _two_squares() if pred_any else np.zeros((40, 40), dtype=np.int32)
    s = segmentation_scores(predicted, true)
    assert (s["overlap_p"], s["overlap_r"], s["overlap_f"]) == prf
    assert (s["boundary_p"], s["boundary_r"], s["boundary_f"]) == prf


def test_boundaries_within_the_tolerance_match():
    assert boundary_tolerance_px((480, 640)) == 3
    true = np.zeros((480, 640), dtype=np.int32)
    true[100:200, 100:200] = 1
    shifted = np.roll(true, 3, axis=1)
    far = np.roll(true, 8, axis=1)
    near, off = segmentation_scores(shifted, true), segmentation_scores(far, true)
    assert near["boundary_f"] == pytest.approx(1.0)
    # Shifted 8 px (rims of 396 px): of the top and bottom rows, the 92 overlapping pixels
    # and the 3 within 3 px of the true right column match (2 × 95); of the left column, the
    # 3 pixels next to the true top row and the 3 next to the bottom row (6).
    assert off["boundary_p"] == pytest.approx(196 / 396)
    assert off["boundary_f"] == pytest.approx(196 / 396)


def test_boundary_map_is_the_inner_four_connected_rim():
    mask = np.zeros((6, 6), dtype=bool)
    mask[1:5, 1:5] = True
    rim = boundary_map(mask)
    assert rim.sum() == 12 and not rim[2:4, 2:4].any()


def test_labels_of_other_shapes_or_types_are_refused():
    with pytest.raises(ValueError, match="shape"):
        segmentation_scores(np.zeros((4, 4), int), np.zeros((4, 5), int))
    with pytest.raises(ValueError, match="integer"):
        segmentation_scores(np.zeros((4, 4)), np.zeros((4, 4), int))

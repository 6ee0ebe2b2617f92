import cv2
import numpy as np
import pytest

from envs.masks import degrade_mask


def _disc():
    mask = np.zeros((240, 320), np.uint8)
    cv2.circle(mask, (160, 120), 50, 1, -1)
    return mask.astype(bool)


def _iou(a, b):
    return (a & b).sum() / (a | b).sum()


def test_gt_is_unchanged_and_levels_degrade_more_and_more():
    mask = _disc()
    assert np.array_equal(degrade_mask(mask, "gt", np.random.default_rng(0)), mask)
    ious = {level: np.mean([_iou(degrade_mask(mask, level, np.random.default_rng(s)), mask)
                            for s in range(20)]) for level in ("mild", "moderate", "severe")}
    assert 0.9 < ious["mild"] < 1.0
    assert ious["severe"] < ious["moderate"] < ious["mild"]
    assert ious["severe"] > 0.4  # still a mask of the object


def test_degradation_is_seeded():
    mask = _disc()
    a = degrade_mask(mask, "moderate", np.random.default_rng(5))
    assert np.array_equal(a, degrade_mask(mask, "moderate", np.random.default_rng(5)))
    assert not np.array_equal(a, degrade_mask(mask, "moderate", np.random.default_rng(6)))


def test_empty_masks_stay_empty_and_bad_input_raises():
    empty = np.zeros((10, 10), bool)
    assert not degrade_mask(empty, "severe", np.random.default_rng(0)).any()
    with pytest.raises(ValueError, match="unknown mask level"):
        degrade_mask(empty, "awful", np.random.default_rng(0))
    with pytest.raises(ValueError, match="2-D bool or integer"):
        degrade_mask(np.zeros((4, 4), np.float32), "mild", np.random.default_rng(0))


def test_the_mask_level_type_lists_every_named_level():
    from typing import get_args

    from envs.masks import MASK_LEVELS, MaskLevel

    assert set(get_args(MaskLevel)) == set(MASK_LEVELS)

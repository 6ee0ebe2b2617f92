import numpy as np
import pytest

from ove6d.segmentation.depth_regions import (
    DepthRegionConfig,
    depth_jumps,
    split_at_depth_jumps,
)

from .scenes import TABLE_M, boxes_on_a_table

CONFIG = DepthRegionConfig()


def _two_boxes_of_two_heights():
    """Box 1 (6 cm tall) and box 2 (15 cm tall) touching along column 300."""
    depth, labels, camera = boxes_on_a_table([(100, 300, 100, 300), (150, 250, 300, 380)])
    depth[labels == 2] = TABLE_M - 0.15
    return depth, labels


def test_a_jump_is_a_change_of_more_than_the_share_of_the_nearer_reading():
    depth = np.full((20, 20), 0.8, np.float32)
    depth += 0.005 * np.arange(20)[None, :]  # a steep but continuous slope: 5 mm a pixel
    assert not depth_jumps(depth, 0.015).any()
    depth[:, 10:] += 0.02  # a 2 cm step between columns 9 and 10
    jumps = depth_jumps(depth, 0.015)
    assert np.array_equal(np.flatnonzero(jumps.any(axis=0)), [9, 10]) and jumps[:, 9:11].all()
    depth[5, 3] = 0.0  # no reading beside readings
    assert depth_jumps(depth, 0.015)[4:7, 3].all() and depth_jumps(depth, 0.015)[5, 2]


def test_bleeding_across_an_occluding_edge_goes_back_to_the_instance_there():
    depth, true = _two_boxes_of_two_heights()
    bled = true.copy()
    bled[150:250, 300:320] = 1  # instance 1 spills 20 columns onto the taller box
    labels, scores = split_at_depth_jumps(bled, np.array([0.9, 0.8]), depth, CONFIG, 60)
    assert np.array_equal(labels, true) and np.array_equal(scores, np.float32([0.9, 0.8]))


def test_an_absorbed_object_becomes_an_instance_with_the_score_it_came_from():
    depth, true = _two_boxes_of_two_heights()
    depth, true = depth.copy(), true.copy()
    depth[380:460, 400:560], true[380:460, 400:560] = TABLE_M - 0.06, 3  # a third, larger box
    absorbed = np.where(true == 1, 1, np.where(true > 0, 2, 0))  # boxes 2 and 3: one instance
    labels, scores = split_at_depth_jumps(absorbed, np.array([0.9, 0.8]), depth, CONFIG, 60)
    # Instance 2's home is box 3 (its larger region); box 2 is new, scored 0.8, ranked last.
    assert labels.max() == 3 and np.array_equal(scores, np.float32([0.9, 0.8, 0.8]))
    for k, box in ((1, 1), (2, 3), (3, 2)):
        assert np.array_equal(labels == k, true == box)


def test_instances_side_by_side_at_one_depth_keep_the_network_grouping():
    depth, true, _ = boxes_on_a_table([(100, 300, 100, 300), (100, 300, 300, 400)])
    shifted = true.copy()
    shifted[100:300, 300:310] = 1  # the boundary between two boxes of one height is off
    labels, scores = split_at_depth_jumps(shifted, np.array([0.9, 0.8]), depth, CONFIG, 60)
    assert np.array_equal(labels, shifted) and len(scores) == 2


def test_a_homeless_region_under_the_smallest_instance_size_loses_its_pixels():
    depth, true = _two_boxes_of_two_heights()
    depth = depth.copy()
    depth[400:405, 400:410] = TABLE_M - 0.1  # 50 pixels, a box of its own
    labels_in = np.where(true > 0, 1, 0)
    labels_in[400:405, 400:410] = 1
    labels, scores = split_at_depth_jumps(labels_in, np.array([0.7]), depth, CONFIG, 60)
    assert not labels[400:405, 400:410].any()
    assert np.array_equal(labels == 1, true == 1) and np.array_equal(labels == 2, true == 2)
    assert np.array_equal(scores, np.float32([0.7, 0.7]))


def test_without_cutting_or_without_instances_nothing_changes():
    depth, true = _two_boxes_of_two_heights()
    merged = (true > 0).astype(np.int32)
    off = DepthRegionConfig(cut_at_jumps=False)
    labels, scores = split_at_depth_jumps(merged, np.array([0.5]), depth, off, 60)
    assert np.array_equal(labels, merged) and np.array_equal(scores, np.float32([0.5]))
    labels, scores = split_at_depth_jumps(np.zeros_like(true), np.zeros(0), depth, CONFIG, 60)
    assert not labels.any() and len(scores) == 0


@pytest.mark.parametrize("field, value", [("jump_rel", 0.0), ("jump_rel", float("nan")),
                                          ("home_share", 1.5), ("home_share", 0.0)])
def test_bad_region_settings_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        DepthRegionConfig(**{field: value})

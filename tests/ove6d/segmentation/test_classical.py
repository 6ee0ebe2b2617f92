import numpy as np

from ove6d.segmentation.classical import segment_classical
from ove6d.segmentation.metrics import segmentation_scores

from .scenes import boxes_on_a_table


def test_the_classical_peer_finds_two_boxes_apart_and_not_the_table():
    depth, labels, camera = boxes_on_a_table([(100, 200, 100, 220), (250, 380, 350, 500)])
    predicted = segment_classical(depth, camera)
    s = segmentation_scores(predicted, labels)
    assert s["predicted_objects"] == 2 and s["detected"] == 2 and s["overlap_f"] > 0.95
    assert not predicted[labels == 0].any()  # the table is not an object


def test_the_classical_peer_merges_touching_boxes():
    depth, labels, camera = boxes_on_a_table([(100, 200, 100, 220), (100, 200, 220, 300)])
    assert segment_classical(depth, camera).max() == 1  # its known weakness


def test_the_classical_peer_is_deterministic_and_finds_nothing_in_an_empty_image():
    depth, _, camera = boxes_on_a_table([(100, 200, 100, 220)])
    assert np.array_equal(segment_classical(depth, camera), segment_classical(depth, camera))
    assert not segment_classical(np.zeros_like(depth), camera).any()

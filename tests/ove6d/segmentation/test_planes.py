import cv2
import numpy as np
import pytest

from ove6d.segmentation.instances import without_pixels
from ove6d.segmentation.planes import (
    SupportConfig,
    sampled_points,
    support_pixels,
    support_planes,
)

from .scenes import TABLE_M, boxes_on_a_table


def _tilted_table_and_wall():
    """Points of a table tilted 20° about x, 0.8 m away, and a wall square to it, with noise."""
    rng = np.random.default_rng(0)
    a = np.deg2rad(20.0)
    table_normal = np.array([0.0, -np.sin(a), -np.cos(a)])  # towards the camera
    e1, e2 = np.array([1.0, 0.0, 0.0]), np.cross(table_normal, [1.0, 0.0, 0.0])
    centre = -0.8 * table_normal
    table = centre + rng.uniform(-0.3, 0.3, (3000, 1)) * e1 + rng.uniform(-0.3, 0.3, (3000, 1)) * e2
    wall = (centre + 0.25 * e1 + rng.uniform(-0.3, 0.3, (800, 1)) * e2
            + rng.uniform(0.0, 0.15, (800, 1)) * table_normal)
    points = np.concatenate([table, wall]) + rng.normal(0, 0.001, (3800, 3))
    return points, table_normal


def test_the_table_comes_first_then_a_wall_square_to_it():
    points, table_normal = _tilted_table_and_wall()
    planes = support_planes(points, 0.006, 4, 0.08, seed=0)
    assert len(planes) == 2
    table, wall = planes
    assert table.normal @ table_normal > 0.999  # oriented towards the camera
    assert abs(table.height_m(np.zeros((1, 3)))[0] - 0.8) < 0.005
    assert len(table.inliers) > 0.97 * 3000 and abs(wall.normal @ table.normal) < 0.05
    assert np.all(np.abs(wall.height_m(points[wall.inliers])) <= 0.006)


def test_planes_are_the_same_for_the_same_seed_and_none_without_points():
    points, _ = _tilted_table_and_wall()
    a, b = (support_planes(points, 0.006, 4, 0.08, seed=3) for _ in range(2))
    assert all(np.array_equal(p.normal, q.normal) and np.array_equal(p.inliers, q.inliers)
               for p, q in zip(a, b))
    assert support_planes(np.zeros((2, 3)), 0.006, 4, 0.08) == []


def test_instances_grown_onto_the_table_get_their_own_pixels_back():
    depth, labels, camera = boxes_on_a_table([(100, 200, 100, 220), (250, 380, 350, 500)])
    kernel = np.ones((9, 9), np.uint8)
    grown = np.maximum(cv2.dilate((labels == 1).astype(np.uint8), kernel),
                       2 * cv2.dilate((labels == 2).astype(np.uint8), kernel)).astype(np.int32)
    on = support_pixels(grown, depth, camera, SupportConfig())
    assert np.array_equal(on, (grown > 0) & (labels == 0))  # the ring, and only the ring
    cleared, scores = without_pixels(grown, np.array([0.9, 0.8]), on, 60)
    assert np.array_equal(cleared, labels) and np.array_equal(scores, np.float32([0.9, 0.8]))
    v, u, points = sampled_points(depth, camera, 8)
    assert np.allclose(points[:, 2], depth[v, u]) and u.max() < camera.width


def test_a_large_flat_face_the_network_calls_an_object_is_not_a_support():
    # One box covering most of the image: its top is the largest plane, and it is foreground.
    depth, labels, camera = boxes_on_a_table([(20, 460, 20, 620)])
    assert not support_pixels(labels, depth, camera, SupportConfig()).any()
    assert not support_pixels(labels, depth, camera, SupportConfig(clearance_m=0)).any()


def test_an_instance_left_without_enough_pixels_is_dropped_and_the_rest_renumbered():
    labels = np.zeros((10, 10), np.int32)
    labels[0:2, 0:2], labels[5:9, 5:9] = 1, 2
    cleared, scores = without_pixels(labels, np.array([0.9, 0.7]), labels == 1, 4)
    assert cleared.max() == 1 and (cleared == 1).sum() == 16
    assert np.array_equal(scores, np.float32([0.7]))


@pytest.mark.parametrize("field, value", [("clearance_m", -0.001), ("stride", 0),
                                          ("background_share", 1.5), ("distance_m", 0.0)])
def test_bad_support_settings_are_refused(field, value):
    with pytest.raises(ValueError, match=field):
        SupportConfig(**{field: value})


def test_the_table_sits_where_the_scenes_put_it():
    depth, _, camera = boxes_on_a_table([(100, 200, 100, 220)])
    _, _, points = sampled_points(depth, camera, 8)
    table = support_planes(points, 0.006, 4, 0.08)[0]
    assert abs(table.offset_m - TABLE_M) < 1e-6 and table.normal[2] < -0.999999

"""The shipped segmenter on a seeded clutter scene, and what it does with bad input."""

import numpy as np
import pytest

from envs.scene import ClutterScene, clutter_config
from ove6d.camera import Camera
from ove6d.objects.library import make_object, split_keys
from ove6d.segmentation.metrics import segmentation_scores
from ove6d.segmentation.segmenter import InstanceSegmenter, load_segmenter


@pytest.fixture(scope="module")
def segmenter():
    return InstanceSegmenter()


@pytest.fixture(scope="module")
def light_frame():
    """A seeded light scene of unseen test-split objects on the table, above the floor."""
    objects = [make_object(f, s) for f, s in split_keys("test", 1)]
    scene = ClutterScene(objects, clutter_config("light", pool_size=len(objects)),
                         Camera.linemod())
    try:
        scene.reset(np.random.default_rng(3))
        return scene.render()
    finally:
        scene.close()


def test_the_shipped_weights_segment_unseen_objects_in_a_seeded_scene(segmenter, light_frame):
    result = segmenter.segment(light_frame.depth_m, light_frame.camera)
    assert result.status == "ok" and result.labels.shape == (480, 640)
    assert np.all(np.diff(result.scores) <= 0) and 0 < result.scores.min() <= result.scores.max() <= 1
    scores = segmentation_scores(result.labels, light_frame.labels)
    assert scores["overlap_f"] > 0.8 and scores["detected"] >= 0.7 * scores["objects"]
    assert not result.labels[light_frame.depth_m == 0].any()  # nothing where nothing is seen


def test_the_same_image_gives_the_same_instances(segmenter, light_frame):
    a = segmenter.segment(light_frame.depth_m, light_frame.camera)
    b = segmenter.segment(light_frame.depth_m.copy(), light_frame.camera)
    assert np.array_equal(a.labels, b.labels) and np.allclose(a.scores, b.scores)


def test_an_image_without_readings_is_an_empty_answer_with_a_status(segmenter):
    camera = Camera.linemod()
    for depth in (np.zeros(camera.shape), np.full(camera.shape, np.nan)):
        result = segmenter.segment(depth, camera)
        assert result.status == "no_depth" and result.count == 0 and not result.labels.any()


def test_bad_input_is_refused_with_a_clear_error(segmenter, light_frame):
    with pytest.raises(ValueError, match="millimetres"):
        segmenter.segment(light_frame.depth_m * 1000, light_frame.camera)
    with pytest.raises(ValueError, match="wrong camera"):
        segmenter.segment(light_frame.depth_m[:, :600], light_frame.camera)
    with pytest.raises(TypeError, match="real-valued"):
        segmenter.segment(light_frame.depth_m > 0, light_frame.camera)


def test_weights_that_are_missing_or_damaged_are_refused(tmp_path):
    with pytest.raises(FileNotFoundError, match="segmenter"):
        load_segmenter("no-such-weights")
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"not safetensors at all")
    (tmp_path / "bad.json").write_text('{"network": {"width_px": 160, "channels": [16, 32, 48, 64]}}')
    with pytest.raises(ValueError, match="not a readable"):
        load_segmenter(str(bad))
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(ValueError, match="not a network config"):
        load_segmenter(str(bad))

import numpy as np
import pytest
import torch

from ove6d.segmentation.features import resample_labels
from ove6d.segmentation.instances import GroupingConfig, group_instances, training_targets
from ove6d.segmentation.metrics import segmentation_scores
from ove6d.segmentation.network import OFFSET_SCALE


def _labels() -> np.ndarray:
    labels = np.zeros((480, 640), dtype=np.int32)
    labels[100:220, 100:260] = 1
    labels[100:220, 260:380] = 2  # touches instance 1
    labels[300:420, 400:600] = 3
    yy, xx = np.mgrid[0:480, 0:640]
    labels[(yy - 380) ** 2 + (xx - 150) ** 2 < 50 ** 2] = 4
    return labels


def _perfect_maps(labels: np.ndarray, width_px: int = 160) -> torch.Tensor:
    small = resample_labels(labels, (labels.shape[0] * width_px // labels.shape[1], width_px))
    t = training_targets(small, width_px)
    logit = np.where(t["foreground"] > 0, 8.0, -8.0)
    return torch.from_numpy(np.concatenate([logit[None], t["heatmap"][None], t["offset"]]))


def test_targets_point_every_object_pixel_at_its_centre():
    labels = np.zeros((12, 16), dtype=np.int32)
    labels[2:5, 3:8] = 1  # centre (u 5, v 3)
    t = training_targets(labels, 16)
    assert t["offset"][0, 2, 3] * OFFSET_SCALE == pytest.approx(2.0)
    assert t["offset"][1, 2, 3] * OFFSET_SCALE == pytest.approx(1.0)
    assert t["heatmap"][3, 5] == pytest.approx(1.0) and t["heatmap"].argmax() == 3 * 16 + 5
    assert not t["offset"][:, labels == 0].any() and t["foreground"].sum() == 15


def test_grouping_perfect_maps_recovers_the_instances_at_full_resolution():
    labels = _labels()
    predicted, scores = group_instances(_perfect_maps(labels), labels.shape, GroupingConfig())
    s = segmentation_scores(predicted, labels)
    assert s["predicted_objects"] == 4 and s["detected"] == 4
    assert s["overlap_f"] > 0.97 and s["boundary_f"] > 0.9  # touching pair split at their seam
    assert np.all(np.diff(scores) <= 0) and scores.max() <= 1.0


def test_instances_below_the_size_floor_and_weak_peaks_are_dropped():
    labels = _labels()
    maps = _perfect_maps(labels)
    big = GroupingConfig(min_pixels=20_000)  # only instance 3 (24,000 px) is that large
    predicted, _ = group_instances(maps, labels.shape, big)
    assert set(np.unique(predicted)) == {0, 1}
    weak = maps.clone()
    weak[1] *= 0.5  # every peak at most 0.5
    none, scores = group_instances(weak, labels.shape, GroupingConfig(centre_min=0.6))
    assert not none.any() and len(scores) == 0
    assert group_instances(weak, labels.shape, GroupingConfig())[0].max() == 4


def test_grouping_settings_are_checked():
    with pytest.raises(ValueError, match="odd"):
        GroupingConfig(nms_px=4)
    with pytest.raises(ValueError, match="foreground"):
        GroupingConfig(foreground=1.5)

"""The instance segmenter: a depth image and its camera in, object instances out.

``InstanceSegmenter(weights).segment(depth_m, camera)`` checks the image, resamples it to the
network's working width, predicts foreground, centre heatmap and offsets, and groups them into
instances at the input's resolution (:mod:`ove6d.segmentation.instances`), then takes away
their pixels that lie on the table or a tote wall (:mod:`ove6d.segmentation.planes`: the
coarse foreground bleeds onto them around every object), and decides the instances region by
region between the depth image's jumps (:mod:`ove6d.segmentation.depth_regions`: bleeding
across an occluding edge goes back, an object absorbed by a neighbour's instance gets its own).
Shipped weights live
in ``ove6d/weights/<name>.safetensors`` with ``<name>.json`` (network config, training config)
and ``<name>_train_log.csv``, loaded without unpickling.

Convention: depth is z-depth in metres (0, NaN, inf = no reading); labels 0 = not an object
(background, table, tote walls) or no reading (nothing is seen there), 1..n instances by
decreasing score.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import torch

from ove6d.camera import Camera
from ove6d.pretrained import load_weights, weights_path
from ove6d.segmentation.depth_regions import DepthRegionConfig, split_at_depth_jumps
from ove6d.segmentation.features import (
    MIN_VALID_FRACTION,
    geometry_channels,
    pad_to_stride,
    to_working,
)
from ove6d.segmentation.instances import GroupingConfig, group_instances, without_pixels
from ove6d.segmentation.network import SegNet, SegNetConfig
from ove6d.segmentation.planes import SupportConfig, support_pixels

DEFAULT_SEGMENTER = "segmenter-cpu"
Status = Literal["ok", "no_objects", "no_depth"]


@dataclass(frozen=True)
class Segmentation:
    """Instances of one depth image.

    Attributes:
        labels: (H, W) int32, 0 = not an object, k = instance k.
        scores: (n,) float32 confidence of instance k + 1, in [0, 1], decreasing.
        status: ``ok`` (instances found), ``no_objects`` (a valid image without any), or
            ``no_depth`` (fewer than 1 % of the pixels hold a reading: nothing to segment).
        timings_ms: ``network``, ``grouping``, ``support`` (clearing the support planes) and
            ``regions`` (deciding between depth jumps) time.
    """

    labels: np.ndarray
    scores: np.ndarray
    status: Status
    timings_ms: dict = field(default_factory=dict)

    @property
    def count(self) -> int:
        return len(self.scores)

    def masks(self) -> np.ndarray:
        """(n, H, W) bool masks, instance 1 first."""
        return self.labels[None] == np.arange(1, self.count + 1)[:, None, None]


def load_segmenter(name: str = DEFAULT_SEGMENTER) -> SegNet:
    """Segmentation network from shipped weights ``name`` or a ``.safetensors`` path (its
    ``.json`` config beside it), in eval mode. Exported from a run by ``ove6d export-weights``.

    Raises:
        FileNotFoundError: weights or config missing. ValueError: unreadable or mismatched.
    """
    return load_weights(weights_path(name), lambda network: SegNet(SegNetConfig(
        width_px=network["width_px"], channels=tuple(network["channels"]))))


class InstanceSegmenter:
    """Class-agnostic instances from depth alone (see the module docstring).

    Args:
        weights: shipped weights name or a ``.safetensors`` path; or a :class:`SegNet`.
        grouping: how peaks and foreground become instances.
        support: how instances are cleared of the table's and walls' pixels.
        regions: how instances are decided between depth jumps.
    """

    def __init__(self, weights: str | SegNet = DEFAULT_SEGMENTER,
                 grouping: GroupingConfig | None = None,
                 support: SupportConfig | None = None,
                 regions: DepthRegionConfig | None = None) -> None:
        self.network = weights if isinstance(weights, SegNet) else load_segmenter(weights)
        self.network.eval()
        self.network.to(memory_format=torch.channels_last)
        self.grouping = grouping or GroupingConfig()
        self.support = support or SupportConfig()
        self.regions = regions or DepthRegionConfig()
        self.width_px = self.network.config.width_px

    @torch.no_grad()
    def segment(self, depth_m: np.ndarray, camera: Camera) -> Segmentation:
        """Instances of ``depth_m`` (H, W) seen through ``camera``.

        Raises:
            TypeError: not a real-valued array, or not a :class:`~ove6d.camera.Camera` (see
                :func:`ove6d.segmentation.features.check_depth`).
            ValueError: not 2-D, another shape than the camera's, or millimetres given as
                metres.
        """
        start = time.perf_counter()
        working = to_working(depth_m, camera, self.width_px)
        if working.valid_fraction < MIN_VALID_FRACTION:
            return Segmentation(np.zeros(camera.shape, dtype=np.int32),
                                np.zeros(0, dtype=np.float32), "no_depth")
        h, w = working.depth_m.shape
        inputs = pad_to_stride(geometry_channels(working.depth_m, working.camera))
        x = torch.from_numpy(inputs[None]).contiguous(memory_format=torch.channels_last)
        maps = self.network(x)[0, :, :h, :w]
        network_ms = 1e3 * (time.perf_counter() - start)
        labels, scores = group_instances(maps, camera.shape, self.grouping,
                                         valid=working.readings)
        grouped_ms = 1e3 * (time.perf_counter() - start)
        min_pixels = self.grouping.min_pixels_for(camera.shape)
        on_support = support_pixels(labels, working.input_m, camera, self.support)
        labels, scores = without_pixels(labels, scores, on_support, min_pixels)
        supported_ms = 1e3 * (time.perf_counter() - start)
        labels, scores = split_at_depth_jumps(labels, scores, working.input_m, self.regions,
                                              min_pixels)
        timings = {"network": network_ms, "grouping": grouped_ms - network_ms,
                   "support": supported_ms - grouped_ms,
                   "regions": 1e3 * (time.perf_counter() - start) - supported_ms}
        return Segmentation(labels, scores, "ok" if len(scores) else "no_objects", timings)

"""Synthetic depth images with known instances: boxes on a table seen from straight above."""

import numpy as np

from ove6d.camera import Camera

TABLE_M = 0.8


def boxes_on_a_table(boxes_px: list[tuple[int, int, int, int]], height_m: float = 0.06
                     ) -> tuple[np.ndarray, np.ndarray, Camera]:
    """Depth (480, 640) of a table plane 0.8 m below a LINEMOD camera looking straight down,
    with flat-topped boxes ``(row0, row1, col0, col1)`` ``height_m`` tall; the labels (box k
    is k + 1) and the camera."""
    camera = Camera.linemod()
    depth = np.full(camera.shape, TABLE_M, dtype=np.float32)
    labels = np.zeros(camera.shape, dtype=np.int32)
    for k, (r0, r1, c0, c1) in enumerate(boxes_px):
        depth[r0:r1, c0:c1] = TABLE_M - height_m
        labels[r0:r1, c0:c1] = k + 1
    return depth, labels, camera

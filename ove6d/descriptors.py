"""Non-learned viewpoint descriptor: a depth-value histogram plus a radial silhouette profile.

Both are invariant to in-plane rotation by construction (they ignore the angle around the crop
centre), so cosine similarity between them retrieves viewpoints as the learned encoder does.
The baseline the learned embedding must beat, and an option for codebook retrieval.

Shapes: crops (B, S, S) float32 as :func:`ove6d.preprocess.preprocess` makes them -> (B, D).
"""

from __future__ import annotations

import numpy as np

from ove6d.preprocess import OFFSET

DEPTH_BINS = 24
RADIAL_BINS = 16


def histogram_descriptor(crops: np.ndarray, depth_range: float = 0.6) -> np.ndarray:
    """(B, S, S) crops -> (B, 24 + 16) L2-normalised descriptors.

    The depth part histograms object pixels' normalised depth in ``OFFSET ± depth_range``; the
    radial part histograms their distance from the crop centre in [0, S/√2]. Each part is
    normalised by the object's pixel count, so the silhouette size enters only through the
    radial shape.
    """
    crops = np.asarray(crops, dtype=np.float32)
    if crops.ndim != 3 or crops.shape[1] != crops.shape[2]:
        raise ValueError(f"crops must have shape (B, S, S), got {crops.shape}")
    size = crops.shape[1]
    centre = (size - 1) / 2
    yy, xx = np.mgrid[:size, :size]
    radius = np.hypot(yy - centre, xx - centre) / (size / np.sqrt(2))
    radial_bin = np.minimum((radius * RADIAL_BINS).astype(int), RADIAL_BINS - 1).ravel()
    out = np.zeros((len(crops), DEPTH_BINS + RADIAL_BINS), dtype=np.float32)
    edges = np.linspace(OFFSET - depth_range, OFFSET + depth_range, DEPTH_BINS + 1)
    for i, crop in enumerate(crops):
        mask = crop.ravel() > 0
        count = max(int(mask.sum()), 1)
        out[i, :DEPTH_BINS] = np.histogram(crop.ravel()[mask], bins=edges)[0] / count
        out[i, DEPTH_BINS:] = np.bincount(radial_bin[mask], minlength=RADIAL_BINS) / count
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    return out / np.maximum(norm, 1e-12)

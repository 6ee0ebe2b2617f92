import numpy as np
import pytest

from envs.sensor import DEPTH_NOISE_LEVELS, apply_depth_noise
from ove6d.camera import Camera

CAMERA = Camera.linemod()


def _plane(z_m):
    return np.full(CAMERA.shape, z_m, dtype=np.float32)


def test_none_is_exact_and_levels_are_seeded():
    depth = _plane(0.8)
    np.testing.assert_array_equal(apply_depth_noise(depth, CAMERA, "none", np.random.default_rng(0)),
                                  depth)
    a = apply_depth_noise(depth, CAMERA, "kinect", np.random.default_rng(3))
    b = apply_depth_noise(depth, CAMERA, "kinect", np.random.default_rng(3))
    c = apply_depth_noise(depth, CAMERA, "kinect", np.random.default_rng(4))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_axial_noise_grows_with_depth_squared_as_the_kinect_model():
    rng = np.random.default_rng(0)
    for z in (0.6, 1.2):
        noisy = apply_depth_noise(_plane(z), CAMERA, "kinect", rng)
        valid = noisy > 0
        expected = 0.0012 + 0.0019 * (z - 0.4) ** 2
        # Quantisation adds its step²/12 to the variance.
        step = (1 / (580 * 0.075 * 8)) * z**2
        assert noisy[valid].std() == pytest.approx(np.sqrt(expected**2 + step**2 / 12), rel=0.15)
        assert abs(noisy[valid].mean() - z) < 1e-3


def test_holes_edges_and_grazing_surfaces_lose_readings():
    depth = _plane(0.8)
    depth[200:280, 280:360] = 0.6  # a box in front: depth jumps at its edges
    noisy = apply_depth_noise(depth, CAMERA, "high", np.random.default_rng(1))
    assert 0 < (noisy == 0).mean() < 0.2
    edge = np.zeros(CAMERA.shape, bool)
    edge[199:201, 280:360] = True
    assert (noisy[edge] == 0).mean() > 0.5
    v = np.arange(CAMERA.height, dtype=np.float32)[:, None]
    tilted = np.broadcast_to(0.5 + 0.02 * v, CAMERA.shape).copy()  # a steep floor
    assert (apply_depth_noise(tilted, CAMERA, "high", np.random.default_rng(1)) == 0).mean() > 0.5


def test_unknown_level_and_wrong_shape_raise():
    with pytest.raises(ValueError, match="unknown depth noise level"):
        apply_depth_noise(_plane(1.0), CAMERA, "terrible", np.random.default_rng(0))
    with pytest.raises(ValueError, match="camera expects"):
        apply_depth_noise(np.ones((10, 10)), CAMERA, "low", np.random.default_rng(0))
    assert set(DEPTH_NOISE_LEVELS) == {"none", "low", "kinect", "high"}


def test_the_depth_noise_type_lists_every_named_level():
    from typing import get_args

    from envs.sensor import DEPTH_NOISE_LEVELS, DepthNoiseLevel

    assert set(get_args(DepthNoiseLevel)) == set(DEPTH_NOISE_LEVELS)

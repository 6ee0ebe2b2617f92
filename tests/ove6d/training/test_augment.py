import cv2
import numpy as np
import pytest

from ove6d.training.augment import AugmentConfig, augment_depth, occluder


def _blob():
    depth = np.zeros((96, 96), np.float32)
    yy, xx = np.mgrid[:96, :96]
    inside = (yy - 48) ** 2 + (xx - 48) ** 2 < 30**2
    depth[inside] = 0.7 + 0.001 * (yy[inside] - 48)
    return depth


def test_occluder_hides_the_requested_fraction(rng):
    mask = _blob() > 0
    for _ in range(20):
        hidden = (occluder(mask, (0.2, 0.5), rng) & mask).sum() / mask.sum()
        assert 0.2 <= hidden <= 0.5


def test_a_sliver_that_rescaling_erases_is_augmented_without_error(rng):
    depth = np.zeros((64, 64), np.float32)
    depth[:, 31] = 0.5  # a knife seen edge-on: one pixel wide
    config = AugmentConfig(rescale_prob=1.0, rescale_range=(0.2, 0.2), occlusion_prob=1.0)
    assert not occluder(np.zeros((8, 8), bool), (0.1, 0.4), rng).any()
    for _ in range(10):
        out = augment_depth(depth, 0.2, rng, config)
        assert out.shape == depth.shape and np.all(out[depth == 0] == 0)


def test_augmentation_keeps_background_and_is_seeded():
    depth = _blob()
    config = AugmentConfig(occlusion_prob=1.0, blur_prob=1.0, rescale_prob=1.0, cutout_prob=1.0)
    a = augment_depth(depth, 0.2, np.random.default_rng(3), config)
    b = augment_depth(depth, 0.2, np.random.default_rng(3), config)
    c = augment_depth(depth, 0.2, np.random.default_rng(4), config)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    # nothing appears away from the object (coarse rescaling may grow its edge by a block)
    near = cv2.dilate((depth > 0).astype(np.uint8), np.ones((13, 13), np.uint8)) > 0
    assert (a[~near] == 0).all()
    assert (a >= 0).all() and a.dtype == np.float32
    assert 0 < (a > 0).sum() < (depth > 0).sum()


def test_noise_scales_with_the_diameter(rng):
    depth = _blob()
    config = AugmentConfig(occlusion_prob=0, rescale_prob=0, blur_prob=0, cutout_prob=0,
                           erode_max_px=0, noise_max_fraction=0.01)
    spreads = []
    for diameter in (0.05, 0.5):
        noisy = [augment_depth(depth, diameter, rng, config) - depth for _ in range(10)]
        spreads.append(np.mean([np.abs(n[depth > 0]).mean() for n in noisy]))
    assert 5 < spreads[1] / spreads[0] < 20


@pytest.mark.parametrize("bad, message", [
    ({"blur_prob": 1.5}, "blur_prob must lie in"),
    ({"occlusion_range": (0.5, 0.2)}, "occlusion_range must be"),
    ({"cutout_range": (0.1,)}, "cutout_range must be"),
    ({"rescale_range": (0.0, 0.8)}, "rescale_range must be > 0"),
    ({"erode_max_px": -1}, "erode_max_px"),
])
def test_bad_augmentation_settings_raise(bad, message):
    with pytest.raises(ValueError, match=message):
        AugmentConfig(**bad)

import numpy as np
import pytest
import torch

from envs.clutter_triplets import ClutterTripletConfig, ClutterTripletSampler
from ove6d.network import angle_to_cos_sin, rotate_images
from ove6d.objects.library import make_object
from ove6d.training.augment import AugmentConfig
from ove6d.training.triplets import TripletConfig

NO_AUGMENT = AugmentConfig(occlusion_prob=0.0, rescale_prob=0.0, noise_max_fraction=0.0,
                           blur_prob=0.0, cutout_prob=0.0, erode_max_px=0)
FAMILIES = ("box", "can", "bottle", "bowl", "tool", "torus", "jar", "cup", "blob", "superquadric")


@pytest.fixture(scope="module")
def sampler():
    objects = [make_object(family, 0) for family in FAMILIES]
    s = ClutterTripletSampler(objects, 32, ClutterTripletConfig(clutter="light", cameras=4),
                              TripletConfig(objects_per_batch=3, views_per_object=4), NO_AUGMENT)
    yield s
    s.close()


@pytest.fixture(scope="module")
def batch(sampler):
    return sampler.sample(np.random.default_rng(3))


def test_batch_is_well_formed(batch):
    n = len(batch.anchors)
    assert batch.anchors.shape == batch.queries.shape == (n, 32, 32)
    assert batch.R_anchor.shape == (n, 3, 3) and batch.ignore.shape == (n, n)
    owners, counts = np.unique(batch.object_index, return_counts=True)
    assert len(owners) == 3 and counts.min() >= 2 and counts.max() <= 4
    negative = batch.negative
    assert (negative != np.arange(n)).all()
    assert (batch.object_index[negative] == batch.object_index).all()
    assert not batch.ignore[np.arange(n), np.arange(n)].any()


def test_positive_is_the_query_viewpoint_and_the_query_is_its_visible_part(batch):
    anchors = torch.as_tensor(batch.anchors[:, None])
    turned = rotate_images(anchors, angle_to_cos_sin(torch.as_tensor(batch.theta_rad)))
    turned = turned.numpy()[:, 0] > 0
    query = batch.queries > 0
    inside = (turned & query).sum(axis=(1, 2)) / query.sum(axis=(1, 2))
    assert np.median(inside) > 0.97 and inside.min() > 0.85  # query ⊂ rotated anchor
    visible = query.sum(axis=(1, 2)) / (batch.anchors > 0).sum(axis=(1, 2))
    assert visible.min() >= 0.1 and visible.max() < 1.1
    # A wrong in-plane angle does not fit: the supervision is the real one.
    wrong = rotate_images(anchors, angle_to_cos_sin(torch.as_tensor(batch.theta_rad + 1.5)))
    wrong = wrong.numpy()[:, 0] > 0
    assert np.median((wrong & query).sum(axis=(1, 2)) / query.sum(axis=(1, 2))) < \
        np.median(inside) - 0.05


def test_deterministic_per_seed(sampler, batch):
    again = sampler.sample(np.random.default_rng(3))
    for key, value in batch.to_arrays().items():
        np.testing.assert_array_equal(value, again.to_arrays()[key])


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="cameras"):
        ClutterTripletConfig(cameras=1)
    with pytest.raises(ValueError, match="visible_min"):
        ClutterTripletConfig(visible_min=0.0)
    with pytest.raises(ValueError, match="clutter"):
        ClutterTripletConfig(clutter="heap")
    with pytest.raises(ValueError, match="hold up to"):
        ClutterTripletSampler([make_object("box", 0)] * 3, 32)

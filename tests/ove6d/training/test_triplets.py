import numpy as np
import pytest
import torch

from ove6d.network import angle_to_cos_sin, rotate_images
from ove6d.objects.library import make_object
from ove6d.training.augment import AugmentConfig
from ove6d.training.triplets import TripletConfig, TripletSampler
from ove6d.transforms import axis_angle_matrix

NO_AUGMENT = AugmentConfig(occlusion_prob=0.0, rescale_prob=0.0, noise_max_fraction=0.0,
                           blur_prob=0.0, cutout_prob=0.0, erode_max_px=0)


@pytest.fixture(scope="module")
def sampler():
    objects = [make_object("mug", 2), make_object("can", 2), make_object("bracket", 2)]
    s = TripletSampler(objects, 64, TripletConfig(objects_per_batch=3, views_per_object=6),
                       NO_AUGMENT)
    yield s
    s.close()


def test_deterministic_per_seed(sampler):
    a = sampler.sample(np.random.default_rng(5)).to_arrays()
    b = sampler.sample(np.random.default_rng(5)).to_arrays()
    c = sampler.sample(np.random.default_rng(6)).to_arrays()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    assert not np.array_equal(a["anchors"], c["anchors"])
    assert a["anchors"].shape == (18, 64, 64) and a["ignore"].shape == (18, 18)


def test_query_is_the_anchor_turned_in_plane(sampler):
    batch = sampler.sample(np.random.default_rng(1))
    anchors = torch.from_numpy(batch.anchors)[:, None]
    turned = rotate_images(anchors, angle_to_cos_sin(torch.from_numpy(batch.theta_rad)))
    turned = turned[:, 0].numpy()
    ious, depth_errors = [], []
    for i in range(len(turned)):
        q, t = batch.queries[i] > 0, turned[i] > 0.4  # bilinear edges of the anchor cut
        both = q & t
        ious.append(both.sum() / (q | t).sum())
        assert ious[-1] > 0.7, f"view {i}: IoU {ious[-1]:.2f}"  # thin plates: few pixels
        depth_errors.append(np.median(np.abs(batch.queries[i][both] - turned[i][both])))
    # A turned render is re-cropped about its own box: thin parts seen edge-on shift a little
    # (one bracket view 0.04); the opposite angle gives 0.11-0.31.
    assert np.mean(ious) > 0.85 and np.median(depth_errors) < 0.02 and max(depth_errors) < 0.06


def test_symmetric_views_are_never_negatives(sampler):
    batch = sampler.sample(np.random.default_rng(2))
    n = 6
    for slot in range(3):
        rows = slice(slot * n, (slot + 1) * n)
        obj = sampler.objects[batch.object_index[slot * n]]
        angles = obj.symmetry.viewpoint_angles(batch.R_anchor[rows], batch.R_anchor[rows])
        close = (angles < np.deg2rad(8.0)) & ~np.eye(n, dtype=bool)
        np.testing.assert_array_equal(batch.ignore[rows, rows], close)
    # negatives: same object, another anchor, not flagged
    for i, j in enumerate(batch.negative):
        assert i != j and batch.object_index[i] == batch.object_index[j]
        assert not batch.ignore[i, j]


def test_can_views_differing_only_about_the_axis_are_flagged():
    can = make_object("can", 2)
    R = np.stack([axis_angle_matrix(np.array([1.0, 0, 0]), 1.0),
                  axis_angle_matrix(np.array([1.0, 0, 0]), 1.0) @ axis_angle_matrix(
                      np.array([0.0, 0, 1]), 2.0)])
    angles = can.symmetry.viewpoint_angles(R, R)
    assert np.degrees(angles[0, 1]) < 1e-6  # spinning a can about its axis: same view
    box = make_object("box", 2)
    assert np.degrees(box.symmetry.viewpoint_angles(R, R)[0, 1]) > 20

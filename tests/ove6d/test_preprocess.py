import numpy as np
import trimesh

from ove6d.camera import Camera
from ove6d.objects.library import make_object
from ove6d.preprocess import _median, preprocess, preprocess_batch, ray_rotation
from ove6d.render import MeshRenderer
from ove6d.transforms import random_rotations


def test_ray_rotation_takes_the_axis_to_the_ray():
    for d in ([0.3, -0.2, 1.0], [0.0, 0.0, 1.0], [-1.0, 0.5, 0.2]):
        R = ray_rotation(np.array(d))
        np.testing.assert_allclose(R @ [0, 0, 1.0], np.array(d) / np.linalg.norm(d), atol=1e-12)
        assert np.linalg.det(R) > 0.999


def test_initial_location_of_a_sphere():
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=0.04)
    camera = Camera.linemod()
    t = np.array([0.15, -0.1, 0.8])
    with MeshRenderer([sphere]) as renderer:
        frame = renderer.render(camera, np.eye(3)[None], t[None])
    crop = preprocess(frame.depth_m, frame.mask(0), camera, 0.08, 64)
    direction = crop.t_init_m / np.linalg.norm(crop.t_init_m)
    assert np.degrees(np.arccos(direction @ (t / np.linalg.norm(t)))) < 0.2
    assert 0.75 < crop.t_init_m[2] < 0.8  # the visible surface is nearer than the centre


def test_off_axis_view_equals_the_centred_view_of_the_virtual_camera(rng):
    """The crop of an object far off the optical axis is the crop of the same object seen
    straight on with rotation R_ray.T @ R: the viewpoint the codebook has to retrieve."""
    obj = make_object("mug", 1)
    camera = Camera.linemod()
    R = random_rotations(rng, 1)[0]
    t = np.array([0.25, 0.17, 0.7])  # ~25° off axis
    with MeshRenderer([obj.mesh]) as renderer:
        off = renderer.render(camera, R[None], t[None])
        crop_off = preprocess(off.depth_m, off.mask(0), camera, obj.diameter_m, 64)
        R_virtual = crop_off.R_ray.T @ R
        t_virtual = crop_off.R_ray.T @ t
        on = renderer.render(camera, R_virtual[None], t_virtual[None])
        crop_on = preprocess(on.depth_m, on.mask(0), camera, obj.diameter_m, 64)
    both = crop_off.mask & crop_on.mask
    iou = both.sum() / (crop_off.mask | crop_on.mask).sum()
    assert iou > 0.9
    assert np.median(np.abs(crop_off.image[both] - crop_on.image[both])) < 0.01
    # and the correction matters here: the virtual camera is turned by more than 10°
    assert np.degrees(np.arccos((np.trace(crop_off.R_ray) - 1) / 2)) > 10


def test_empty_mask_gives_none():
    camera = Camera(64, 64, 60.0, 60.0, 31.5, 31.5)
    assert preprocess(np.zeros((64, 64)), np.zeros((64, 64), bool), camera, 0.1, 32) is None
    depth = np.full((64, 64), np.nan)
    assert preprocess(depth, np.ones((64, 64), bool), camera, 0.1, 32) is None


def test_a_batch_gives_each_view_the_crop_it_gets_alone(rng):
    """One object's views through one camera: the batch's crops are the crops one by one, bit
    for bit (a codebook's views and a query must see identical preprocessing), an empty view
    included."""
    obj = make_object("mug", 2)
    camera = Camera(96, 96, 150.0, 150.0, 47.5, 47.5)
    R = random_rotations(rng, 6)
    t = np.array([[0.01 * i, -0.005 * i, 0.5 + 0.02 * i] for i in range(6)])
    with MeshRenderer([obj.mesh], 96, 96) as renderer:
        depths = np.stack([renderer.render(camera, R[i : i + 1], t[i : i + 1]).depth_m
                           for i in range(6)])
    masks = depths > 0
    masks[2] = False  # nothing of view 2
    masks[4, :48] = False  # half of view 4
    batch = preprocess_batch(depths, masks, camera, obj.diameter_m, 64)
    assert batch[2] is None
    for depth, mask, crop in zip(depths, masks, batch):
        alone = preprocess(depth, mask, camera, obj.diameter_m, 64)
        if alone is None:
            assert crop is None
            continue
        np.testing.assert_array_equal(crop.image, alone.image)
        np.testing.assert_array_equal(crop.mask, alone.mask)
        np.testing.assert_array_equal(crop.R_ray, alone.R_ray)
        assert crop.median_depth_m == alone.median_depth_m


def test_the_median_is_numpys(rng):
    for n in (1, 2, 7, 10, 1001):
        values = rng.normal(size=n).astype(np.float32)
        assert _median(values) == float(np.median(values))

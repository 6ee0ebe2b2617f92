import mujoco
import numpy as np
import pytest
import trimesh

from ove6d.camera import Camera, crop_image
from ove6d.objects.library import make_object
from ove6d.render import (
    MeshRenderer,
    SizedRenderer,
    configure_camera,
    measurement_renderer,
    render_depth,
)
from ove6d.transforms import random_rotations

CAMERAS = [
    Camera.linemod(),
    Camera(320, 240, 300.0, 340.0, 150.3, 130.7),  # fx != fy, off-centre principal point
    Camera(200, 300, 410.0, 380.0, 90.2, 170.9),  # portrait
]


@pytest.fixture(scope="module")
def sphere_renderer():
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.02)
    with MeshRenderer([sphere], 640, 480) as renderer:
        yield renderer


@pytest.mark.parametrize("camera", CAMERAS, ids=["linemod", "anisotropic", "portrait"])
def test_sphere_centroid_lands_on_projection(sphere_renderer, camera):
    for centre in ([0.05, -0.04, 0.8], [-0.06, 0.05, 0.6], [0.0, 0.0, 1.0]):
        centre = np.array(centre)
        frame = sphere_renderer.render(camera, np.eye(3)[None], centre[None])
        rows, cols = np.nonzero(frame.labels == 1)
        assert len(rows) > 50
        expected = camera.project(centre[None])[0]
        assert abs(cols.mean() - expected[0]) < 0.25  # issue target: 1 px
        assert abs(rows.mean() - expected[1]) < 0.25


def test_depth_is_z_depth_not_ray_length():
    wall = trimesh.creation.box(extents=[4.0, 4.0, 0.01])  # a plane facing the camera
    camera = Camera(160, 120, 80.0, 80.0, 79.5, 59.5)  # wide field of view: corners are oblique
    with MeshRenderer([wall], 160, 120) as renderer:
        frame = renderer.render(camera, np.eye(3)[None], np.array([[0.0, 0.0, 1.005]]))
    assert (frame.depth_m > 0).all()
    np.testing.assert_allclose(frame.depth_m, 1.0, atol=2e-4)


@pytest.fixture(scope="module")
def mug():
    return make_object("mug", 3)


def test_backprojected_depth_lies_on_the_mesh(mug, rng):
    camera = Camera.linemod()
    with MeshRenderer([mug.mesh], 640, 480) as renderer:
        for R, z in zip(random_rotations(rng, 3), (0.5, 0.75, 1.0)):
            t = np.array([0.03, -0.02, z])
            frame = renderer.render(camera, R[None], t[None])
            points_cam = camera.backproject(frame.depth_m)
            assert len(points_cam) > 300
            points_obj = (points_cam - t) @ R  # inverse of R x + t
            _, distance, _ = trimesh.proximity.closest_point(mug.mesh, points_obj[::7])
            assert np.median(distance) < 1e-3, f"median {np.median(distance) * 1e3:.2f} mm at {z} m"


def test_masks_match_valid_depth(mug, rng):
    camera = CAMERAS[1]
    with MeshRenderer([mug.mesh], 640, 480) as renderer:
        frame = renderer.render(camera, random_rotations(rng, 1), np.array([[0.0, 0.0, 0.6]]))
    np.testing.assert_array_equal(frame.mask(0), frame.depth_m > 0)
    assert frame.depth_m.dtype == np.float32 and frame.labels.dtype == np.int32


def test_nearer_object_owns_the_overlap():
    a = trimesh.creation.box(extents=[0.1, 0.1, 0.02])
    b = trimesh.creation.box(extents=[0.1, 0.1, 0.02])
    camera = Camera(160, 120, 150.0, 150.0, 79.5, 59.5)
    with MeshRenderer([a, b], 160, 120) as renderer:
        R = np.stack([np.eye(3)] * 2)
        frame = renderer.render(camera, R, np.array([[0.03, 0.0, 0.8], [-0.03, 0.0, 0.6]]))
        alone = [renderer.render(camera, R[:1], t[None], indices=[i]).mask(i)
                 for i, t in enumerate(np.array([[0.03, 0.0, 0.8], [-0.03, 0.0, 0.6]]))]
    overlap = alone[0] & alone[1]
    assert overlap.sum() > 100
    assert (frame.labels[overlap] == 2).all()  # mesh 1 is nearer
    np.testing.assert_allclose(frame.depth_m[overlap], 0.59, atol=1e-3)


def test_batch_depth_equals_single_renders(mug, rng):
    camera = Camera(128, 128, 200.0, 200.0, 63.5, 63.5)
    R = random_rotations(rng, 4)
    with MeshRenderer([mug.mesh], 128, 128) as renderer:
        batch = renderer.render_depth_batch(camera, R, np.array([0.0, 0.0, 0.7]))
        for i in range(4):
            single = renderer.render(camera, R[i : i + 1], np.array([[0.0, 0.0, 0.7]]))
            np.testing.assert_array_equal(batch[i], single.depth_m)


def test_depth_each_equals_batch_renders_through_each_camera(mug, rng):
    other = make_object("can", 1)
    cameras = [Camera(64, 64, 200.0, 200.0, 31.5, 31.5), Camera(128, 96, 250.0, 240.0, 70.2, 40.8)]
    R, t = random_rotations(rng, 2), np.array([[0.0, 0.0, 0.7], [0.01, -0.02, 0.6]])
    with MeshRenderer([mug.mesh, other.mesh], 128, 128) as renderer:
        each = renderer.render_depth_each(cameras, R, t, [1, 0])
        for camera, image, k, index in zip(cameras, each, range(2), [1, 0]):
            assert image.shape == camera.shape and (image > 0).sum() > 100
            np.testing.assert_array_equal(
                image, renderer.render_depth_batch(camera, R[k : k + 1], t[k], index)[0])
        with pytest.raises(ValueError, match="one camera per mesh"):
            renderer.render_depth_each(cameras, R, t, [0])


def test_depth_and_segmentation_need_no_multisampling(mug, rng):
    """The measurement renderer's single-sample buffer without a shadow map reads the pixels a
    4-sample one with the model's shadow map does."""
    camera = Camera(160, 120, 150.0, 150.0, 79.5, 59.5)
    with MeshRenderer([mug.mesh], 160, 120) as meshes:
        meshes.render(camera, random_rotations(rng, 1), np.array([[0.0, 0.0, 0.3]]))
        model, data = meshes.model, meshes.data
        configure_camera(model, 0, camera)
        assert model.vis.quality.offsamples == 4
        single = measurement_renderer(model, 120, 160)
        assert model.vis.quality.offsamples == 4  # the model is left as it was
        assert model.vis.quality.shadowsize == 4096
        multi = SizedRenderer(model, 120, 160)  # the model's 4 samples and shadow map
        option = mujoco.MjvOption()
        depths = [render_depth(r, data, camera, 0, option) for r in (single, multi)]
        labels = []
        for r in (single, multi):
            r.enable_segmentation_rendering()
            r.update_scene(data, camera=0, scene_option=option)
            labels.append(r.render())
            r.close()
    assert (depths[0] > 0).sum() > 500
    np.testing.assert_array_equal(depths[0], depths[1])
    np.testing.assert_array_equal(labels[0], labels[1])


def test_crop_camera_render_matches_cropped_full_frame(mug):
    camera = Camera.linemod()
    t = np.array([0.08, -0.05, 0.7])
    crop_camera, center, size = camera.object_crop(t, mug.diameter_m, 128)
    with MeshRenderer([mug.mesh], 640, 480) as renderer:
        full = renderer.render(camera, np.eye(3)[None], t[None]).depth_m
        direct = renderer.render(crop_camera, np.eye(3)[None], t[None]).depth_m
    cropped = crop_image(full, center, size, 128)
    both = (direct > 0) & (cropped > 0)
    union = (direct > 0) | (cropped > 0)
    assert both.sum() / union.sum() > 0.95
    assert np.median(np.abs(direct[both] - cropped[both])) < 1e-3


def test_renderer_rejects_bad_requests(mug):
    with MeshRenderer([mug.mesh], 64, 64) as renderer:
        with pytest.raises(ValueError, match="exceeds"):
            renderer.render(Camera.linemod(), np.eye(3)[None], np.array([[0, 0, 1.0]]))
        small = Camera(64, 64, 60.0, 60.0, 31.5, 31.5)
        with pytest.raises(ValueError, match="poses"):
            renderer.render(small, np.eye(3)[None], np.zeros((2, 3)))
        with pytest.raises(ValueError, match="NaN"):
            renderer.render(small, np.eye(3)[None], np.full((1, 3), np.nan))
        with pytest.raises(ValueError, match="out of range"):
            renderer.render(small, np.eye(3)[None], np.array([[0, 0, 1.0]]), indices=[3])
    with pytest.raises(ValueError, match="at least one"):
        MeshRenderer([])


def test_one_gl_context_renders_every_image_size_as_a_fresh_renderer_does(mug, rng):
    """Windows of many sizes (a scene's silhouettes) share one GL context (a context per size,
    ~90 MB of native memory each, grew a soak by hundreds of MB) and read the pixels a renderer
    made for that size alone reads."""
    R, t = random_rotations(rng, 1), np.array([[0.01, -0.02, 0.5]])
    cameras = [Camera(w, h, 260.0, 250.0, w / 2 - 3.2, h / 2 + 1.7)
               for w, h in ((256, 192), (64, 128), (160, 120), (128, 64))]
    with MeshRenderer([mug.mesh], 256, 192) as shared:
        frames = [shared.render(camera, R, t) for camera in cameras]
        assert len([v for v in vars(shared).values() if isinstance(v, mujoco.Renderer)]) == 1
        for camera, frame in zip(cameras, frames):
            with MeshRenderer([mug.mesh], camera.width, camera.height) as alone:
                fresh = alone.render(camera, R, t)
            assert frame.depth_m.shape == camera.shape and frame.mask(0).sum() > 100
            np.testing.assert_array_equal(frame.depth_m, fresh.depth_m)
            np.testing.assert_array_equal(frame.labels, fresh.labels)

import numpy as np
import pytest

from ove6d.camera import Camera, crop_image, mujoco_camera_intrinsics, uncrop_image


def test_from_K_round_trip():
    camera = Camera.linemod()
    assert camera.K[0, 0] == pytest.approx(572.4114)
    assert Camera.from_K(camera.K, 640, 480) == camera


@pytest.mark.parametrize(
    ("K", "message"),
    [
        (np.eye(4), "3x3"),
        (np.array([[500.0, 0, 320], [0, 500, 240], [0, 0, 2]]), "form"),
        (np.array([[500.0, 1.0, 320], [0, 500, 240], [0, 0, 1]]), "skew"),
        (np.array([[0.0, 0, 320], [0, 500, 240], [0, 0, 1]]), "singular"),
        (np.array([[np.nan, 0, 320], [0, 500, 240], [0, 0, 1]]), "NaN"),
    ],
)
def test_from_K_rejects_bad_matrices(K, message):
    with pytest.raises(ValueError, match=message):
        Camera.from_K(K, 640, 480)


def test_bad_parameters_raise():
    with pytest.raises(ValueError, match="width"):
        Camera(0, 480, 500.0, 500.0, 320.0, 240.0)
    with pytest.raises(ValueError, match="znear"):
        Camera(640, 480, 500.0, 500.0, 320.0, 240.0, znear_m=2.0, zfar_m=1.0)


def test_project_backproject_inverse(rng):
    camera = Camera(320, 240, 300.0, 330.0, 150.2, 130.7)
    depth = rng.uniform(0.4, 1.2, size=camera.shape).astype(np.float32)
    depth[:10] = 0  # no measurement
    points = camera.backproject(depth)
    assert len(points) == (depth > 0).sum()
    uv = camera.project(points)
    v, u = np.nonzero(depth > 0)
    np.testing.assert_allclose(uv, np.stack([u, v], 1), atol=1e-4)


def test_backproject_rejects_shape_mismatch():
    camera = Camera.linemod()
    with pytest.raises(ValueError, match="shape"):
        camera.backproject(np.ones((10, 10)))


def test_points_behind_camera_project_to_nan():
    uv = Camera.linemod().project(np.array([[0.0, 0.0, -1.0]]))
    assert np.isnan(uv).all()


def test_crop_camera_matches_crop_image_geometry():
    camera = Camera(640, 480, 572.0, 574.0, 325.3, 242.0)
    point = np.array([[0.03, -0.02, 0.7]])
    center, size = (340.0, 230.0), (90.0, 60.0)
    crop = camera.crop(center, size, 64)
    image = np.zeros(camera.shape, np.uint8)
    u, v = np.round(camera.project(point)[0]).astype(int)
    image[v - 2 : v + 3, u - 2 : u + 3] = 1
    cropped = crop_image(image, center, size, 64)
    rows, cols = np.nonzero(cropped)
    expected = crop.project(point)[0]
    assert abs(cols.mean() - expected[0]) < 1.0
    assert abs(rows.mean() - expected[1]) < 1.0


def test_uncrop_image_puts_a_crop_back_where_it_was_cut():
    rng = np.random.default_rng(0)
    image = rng.uniform(0.5, 1.0, (480, 640)).astype(np.float32)
    center, size = (300.5, 200.5), (64.0, 64.0)  # pixel-aligned, no resampling
    back = uncrop_image(crop_image(image, center, size, 64), center, size, image.shape)
    np.testing.assert_array_equal(back[169:233, 269:333], image[169:233, 269:333])
    assert not back[:169].any() and not back[233:].any() and not back[:, 333:].any()
    coarse = uncrop_image(crop_image(image, center, (128.0, 128.0), 32), center, (128.0, 128.0),
                          image.shape)  # 4x downsampled: each crop pixel covers 4 x 4 pixels
    assert (coarse > 0).sum() == 128 * 128
    assert np.isin(coarse[coarse > 0], image).all()


def test_object_crop_normalises_apparent_size():
    camera = Camera.linemod()
    near, _, _ = camera.object_crop(np.array([0.1, 0.0, 0.5]), 0.2, 128)
    far, _, _ = camera.object_crop(np.array([0.1, 0.0, 1.0]), 0.2, 128)
    # focal / depth is the same: an object of the same size spans the same pixels
    assert near.fx / 0.5 == pytest.approx(far.fx / 1.0)
    assert near.fx == pytest.approx(near.fy)
    assert near.project(np.array([[0.1, 0.0, 0.5]]))[0] == pytest.approx([63.5, 63.5])


def test_mujoco_intrinsics_express_pixels():
    attrs = mujoco_camera_intrinsics(Camera.linemod())
    assert attrs["sensorsize"] == (640.0, 480.0)
    assert attrs["focal"] == pytest.approx((572.4114, 573.57043))

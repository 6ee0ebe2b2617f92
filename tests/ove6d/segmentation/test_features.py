import numpy as np
import pytest

from ove6d.camera import Camera
from ove6d.segmentation.features import (
    CHANNELS,
    POINT_SCALE,
    check_depth,
    geometry_channels,
    pad_to_stride,
    scaled_camera,
    to_working,
)


def test_a_scaled_camera_projects_points_where_the_resampled_image_has_them():
    camera = Camera.linemod()
    small = scaled_camera(camera, (120, 160))
    points = np.array([[0.1, -0.05, 0.8], [-0.2, 0.1, 1.1]])
    # Pixel centres: full-resolution u maps to (u + 0.5) / 4 - 0.5.
    assert small.project(points) == pytest.approx((camera.project(points) + 0.5) / 4 - 0.5)


def test_check_depth_cleans_what_is_no_reading_and_refuses_the_rest():
    camera = Camera(4, 3, 100.0, 100.0, 1.5, 1.0)
    depth = np.full((3, 4), 0.7)
    depth[0, 0], depth[0, 1], depth[0, 2] = np.nan, np.inf, -1.0
    clean = check_depth(depth, camera)
    assert clean.dtype == np.float32 and list(clean[0, :3]) == [0.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="millimetres"):
        check_depth(depth * 1000, camera)
    with pytest.raises(ValueError, match="wrong camera"):
        check_depth(np.ones((4, 3)), camera)
    with pytest.raises(ValueError, match="2-D"):
        check_depth(np.ones((3, 4, 1)), camera)
    with pytest.raises(TypeError, match="real-valued"):
        check_depth(np.ones((3, 4), dtype=bool), camera)
    with pytest.raises(TypeError, match="Camera"):
        check_depth(depth, camera.K)


def test_a_plane_facing_the_camera_has_normals_towards_it():
    camera = Camera.linemod()
    work = to_working(np.full(camera.shape, 0.9, dtype=np.float32), camera, 160)
    x = geometry_channels(work.depth_m, work.camera)
    assert x.shape == (CHANNELS, 120, 160)
    inner = x[:, 2:-2, 2:-2]
    assert inner[3:5] == pytest.approx(0.0, abs=1e-5) and inner[5] == pytest.approx(-1.0)
    assert inner[2] == pytest.approx(0.0)  # z minus the median z
    u0 = round(work.camera.cx)
    assert x[0, 60, u0 + 10] == pytest.approx(POINT_SCALE * 0.9 * (u0 + 10 - work.camera.cx)
                                              / work.camera.fx, rel=1e-5)


def test_pixels_without_a_reading_are_zero_in_every_channel():
    camera = Camera.linemod()
    depth = np.full(camera.shape, 0.9, dtype=np.float32)
    depth[:, :320] = 0.0
    work = to_working(depth, camera, 160)
    x = geometry_channels(work.depth_m, work.camera)
    assert not x[:, :, :80].any() and x[6, :, 81:].all()
    assert work.valid_fraction == pytest.approx(0.5)


def test_padding_reaches_the_stride():
    assert pad_to_stride(np.ones((2, 121, 161)), 8).shape == (2, 128, 168)
    assert pad_to_stride(np.ones((120, 160)), 8).shape == (120, 160)

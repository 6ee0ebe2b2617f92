import numpy as np
import pytest

from envs.gripper import (
    LOWEST_PAD_CENTRE_M,
    closing_directions,
    footprint_widths,
    narrowest_width,
    pad_band,
    planar_outline,
)


def _rectangle(width_m: float, length_m: float, yaw_rad: float, centre_xy) -> np.ndarray:
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * [length_m / 2, width_m / 2]
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    return corners @ np.array([[c, s], [-s, c]]) + centre_xy


def test_narrowest_width_of_a_turned_rectangle():
    # 4 cm x 10 cm, long side along 30°: the fingers close along 120° across 4 cm
    points = _rectangle(0.04, 0.10, np.radians(30), [0.2, -0.1])
    width, direction, centre = narrowest_width(points, angles=180)
    assert width == pytest.approx(0.04, abs=1e-9)
    assert direction == pytest.approx(np.radians(120), abs=1e-9)
    np.testing.assert_allclose(centre, [0.2, -0.1], atol=1e-9)


def test_footprint_widths_per_direction():
    points = _rectangle(0.04, 0.10, 0.0, [0.0, 0.0])  # long side along x
    phi, across, along = closing_directions(4)  # 0°, 45°, 90°, 135°
    widths, centres = footprint_widths(points, across, along)
    np.testing.assert_allclose(phi, np.radians([0, 45, 90, 135]))
    diagonal = (0.10 + 0.04) / np.sqrt(2)  # a rectangle's extent along 45°
    np.testing.assert_allclose(widths, [0.10, diagonal, 0.04, diagonal], atol=1e-12)
    np.testing.assert_allclose(centres, 0.0, atol=1e-12)


def test_pad_band_keeps_what_the_pads_reach():
    # a 20 cm tall post (2 cm wide) on a 10 cm wide base 4 cm high
    base = np.array([[x, y, z] for x in (-0.05, 0.05) for y in (-0.05, 0.05) for z in (0, 0.04)])
    post = np.array([[x, y, z] for x in (-0.01, 0.01) for y in (-0.01, 0.01) for z in (0.04, 0.2)])
    z, band = pad_band(np.concatenate([base, post]), depth_m=0.03)
    assert z == pytest.approx(0.17)
    assert np.abs(band).max() == pytest.approx(0.01)  # only the post's top: the base is lower


def test_pad_band_of_a_flat_object_stays_above_the_table():
    flat = np.array([[x, y, z] for x in (-0.03, 0.03) for y in (-0.02, 0.02) for z in (0, 0.01)])
    z, band = pad_band(flat, depth_m=0.03)
    assert z == pytest.approx(LOWEST_PAD_CENTRE_M)
    assert len(band) == 4  # the top face's corners: the pads' bottom reaches 4 mm up


def test_pad_band_falls_back_to_the_whole_footprint_under_a_point():
    pyramid = np.array([[0.0, 0.0, 0.2], [0.05, 0.0, 0.0], [-0.05, 0.03, 0.0], [-0.05, -0.03, 0.0]])
    _, band = pad_band(pyramid, depth_m=0.03)  # only the apex is in reach
    np.testing.assert_allclose(band, pyramid[:, :2])


def test_planar_outline_keeps_the_extent_in_every_direction(rng):
    square = _rectangle(0.04, 0.04, 0.3, [0.1, -0.2])
    inside = rng.uniform(-0.015, 0.015, (200, 2)) + [0.1, -0.2]
    outline = planar_outline(np.concatenate([inside, square]))
    assert sorted(map(tuple, outline)) == sorted(map(tuple, square))
    cloud = rng.normal(size=(2000, 2)) * [0.05, 0.02]
    phi, across, along = closing_directions(90)
    np.testing.assert_allclose(footprint_widths(planar_outline(cloud), across, along)[0],
                               footprint_widths(cloud, across, along)[0], atol=1e-12)

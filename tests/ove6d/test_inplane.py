import numpy as np
import pytest
import torch

from ove6d.inplane import alignment_scores, rotation_indices, search_inplane
from ove6d.network import angle_to_cos_sin, rotate_images


def _asymmetric_crop(size=64):
    image = np.zeros((size, size), np.float32)
    image[18:44, 20:30] = 1.0  # an L-shaped slab with a depth ramp
    image[36:44, 30:48] = 1.2
    image[18:44, 20:30] += np.linspace(0, 0.3, 26)[:, None]
    return image


def _network_rotation(image, theta):
    cos_sin = angle_to_cos_sin(torch.tensor([theta], dtype=torch.float32))
    return rotate_images(torch.from_numpy(image)[None, None], cos_sin).numpy()[0, 0]


def test_rotation_indices_match_the_network_rotation_convention():
    image = _asymmetric_crop()
    theta = np.deg2rad(37.0)
    flat = np.append(image.ravel(), 0.0)
    ours = flat[rotation_indices(64, np.array([theta]))[0]].reshape(64, 64) > 0
    theirs = _network_rotation((image > 0).astype(np.float32), theta) > 0.5
    mirrored = _network_rotation((image > 0).astype(np.float32), -theta) > 0.5
    area = (image > 0).sum()
    assert (ours != theirs).sum() < 0.05 * area  # the same up to a few edge pixels
    assert (ours != mirrored).sum() > 0.3 * area  # and not the opposite sense


def test_alignment_score_is_one_for_identical_crops_and_drops_when_rotated():
    image = _asymmetric_crop()
    scores = alignment_scores(image, image[None], np.deg2rad([0.0, 20.0, 90.0]), 0.1)
    assert scores.shape == (1, 3)
    assert scores[0, 0] == pytest.approx(1.0)
    assert scores[0, 2] < scores[0, 1] < 0.9


@pytest.mark.parametrize("true_deg", [-150.0, -20.0, 63.0, 178.0])
def test_search_finds_the_in_plane_angle_from_a_wrong_start(true_deg):
    view = _asymmetric_crop()
    flat = np.append(view.ravel(), 0.0)
    query = flat[rotation_indices(64, np.deg2rad([true_deg]))[0]].reshape(64, 64)
    theta, score = search_inplane(query, np.stack([view, view]), np.deg2rad([0.0, true_deg + 90]))
    error = np.rad2deg(np.angle(np.exp(1j * (theta - np.deg2rad(true_deg)))))
    assert np.abs(error).max() <= 2.5
    assert score.min() > 0.9


def test_search_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match="do not match"):
        search_inplane(np.zeros((64, 64)), np.zeros((3, 32, 32)), np.zeros(3))


def test_the_coarse_search_in_chunks_finds_what_one_pass_finds(monkeypatch):
    image = _asymmetric_crop()
    views = np.stack([_network_rotation(image, np.deg2rad(-a)) for a in (30.0, 95.0, 200.0)])
    start = np.zeros(3)
    whole = search_inplane(image, views, start, coarse_step_deg=5.0)
    monkeypatch.setattr("ove6d.inplane.MAX_RESAMPLED", 1)  # one angle per chunk
    chunked = search_inplane(image, views, start, coarse_step_deg=5.0)
    np.testing.assert_array_equal(whole[0], chunked[0])
    np.testing.assert_array_equal(whole[1], chunked[1])


def test_search_on_a_query_too_small_for_the_coarse_pass_keeps_the_start_angles():
    # One object pixel at an odd row and column: the half-resolution coarse crop is empty.
    query = np.zeros((64, 64), np.float32)
    query[33, 33] = 1.0
    views = np.stack([_asymmetric_crop(), _asymmetric_crop()])
    theta, score = search_inplane(query, views, np.deg2rad([10.0, 40.0]))
    assert theta.shape == score.shape == (2,)
    np.testing.assert_array_less(score, 0.05)  # nothing of the query agrees with a view

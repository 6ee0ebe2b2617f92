import numpy as np

from ove6d.apps.view_ambiguity import oracle_errors_deg, turned
from ove6d.symmetry import Symmetry
from ove6d.transforms import fibonacci_sphere, viewpoint_rotations


def _crops(rng, count, size=32):
    yy, xx = np.mgrid[:size, :size]
    crops = np.zeros((count, size, size), np.float32)
    for crop in crops:  # an off-centre ellipse and a bar: no in-plane symmetry
        cy, cx = rng.uniform(10, 22, size=2)
        crop[((yy - cy) / 6) ** 2 + ((xx - cx) / 3) ** 2 < 1] = rng.uniform(0.3, 0.6)
        crop[4:8, int(rng.integers(4, 20)):26] = rng.uniform(0.6, 0.9)
    return crops


def test_turning_by_a_full_circle_changes_nothing_and_a_quarter_turn_moves_content():
    crops = _crops(np.random.default_rng(0), 2)
    out = turned(crops, np.array([0.0, 90.0, 360.0]))
    assert out.shape == (2, 3, 32, 32)
    np.testing.assert_allclose(out[:, 0], crops, atol=1e-6)
    np.testing.assert_allclose(out[:, 2], crops, atol=1e-5)
    assert np.abs(out[:, 1] - crops).mean() > 0.01


def test_the_oracle_finds_a_view_turned_in_plane_and_scores_its_viewpoint_error():
    rng = np.random.default_rng(1)
    cb_R = viewpoint_rotations(fibonacci_sphere(5))
    cb_crops = _crops(rng, 5)
    # Query: view 3 turned by 60 degrees (a multiple of the search step); its true viewpoint is
    # view 3's, so the error is 0; labelled with view 0's viewpoint instead, it is their angle.
    query = turned(cb_crops[3:4], np.array([-60.0]))[:, 0]
    error = oracle_errors_deg(query, cb_R[3:4], cb_crops, cb_R, Symmetry.none(), 30.0)
    assert error[0] < 1e-6
    wrong = oracle_errors_deg(query, cb_R[0:1], cb_crops, cb_R, Symmetry.none(), 30.0)
    expected = np.rad2deg(np.arccos(np.clip(cb_R[0][2] @ cb_R[3][2], -1, 1)))
    assert abs(wrong[0] - expected) < 1e-3

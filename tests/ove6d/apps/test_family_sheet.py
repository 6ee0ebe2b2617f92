import numpy as np

from ove6d.apps.family_sheet import family_panels, shaded_depth
from ove6d.camera import Camera
from ove6d.objects.library import FAMILIES


def test_a_plane_facing_the_camera_is_lit_fully_and_a_tilted_one_less():
    camera = Camera(40, 40, 50.0, 50.0, 19.5, 19.5)
    facing = np.full((40, 40), 0.5)
    facing[:, :5] = 0.0  # background
    v = np.arange(40)[:, None] * np.ones((1, 40))
    tilted = 0.5 + 0.01 * v  # slopes away along y
    grey_facing, grey_tilted = shaded_depth(facing, camera), shaded_depth(tilted, camera)
    assert np.all(grey_facing[:, :5] == 1.0)
    np.testing.assert_allclose(grey_facing[5:-5, 10:-5], 0.9, atol=1e-6)
    assert grey_tilted[5:-5, 5:-5].max() < 0.85


def test_every_family_gets_a_panel_with_the_object_in_view():
    panels = family_panels(seed=0)
    assert [title.split(" ")[0] for title, _ in panels] == list(FAMILIES)
    for title, image in panels:
        drawn = image < 1.0
        assert drawn.mean() > 0.01, title
        # nothing is cut off: the border stays background
        assert not (drawn[0].any() or drawn[-1].any() or drawn[:, 0].any() or drawn[:, -1].any()), title

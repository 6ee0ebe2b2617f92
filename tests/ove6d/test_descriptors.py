import numpy as np
import pytest

from ove6d.descriptors import histogram_descriptor


def test_invariant_to_in_plane_quarter_turns(rng):
    crops = np.zeros((1, 32, 32), np.float32)
    crops[0, 5:20, 8:14] = rng.uniform(0.7, 1.3, size=(15, 6))
    turned = np.rot90(crops, k=1, axes=(1, 2)).copy()
    np.testing.assert_allclose(histogram_descriptor(crops), histogram_descriptor(turned),
                               atol=1e-6)


def test_distinguishes_shapes_and_is_unit_norm():
    a = np.zeros((1, 32, 32), np.float32)
    a[0, 10:22, 10:22] = 1.0  # flat square
    b = np.zeros((1, 32, 32), np.float32)
    b[0, 2:30, 15:17] = np.linspace(0.6, 1.4, 28)[:, None]  # long slanted bar
    da, db = histogram_descriptor(a), histogram_descriptor(b)
    np.testing.assert_allclose(np.linalg.norm(da), 1.0, rtol=1e-6)
    assert float((da @ db.T)[0, 0]) < 0.5


def test_bad_shape():
    with pytest.raises(ValueError, match="shape"):
        histogram_descriptor(np.zeros((32, 32)))

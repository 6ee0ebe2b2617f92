"""Shared fixtures: one renderer per mesh set, reused within a test module."""

import numpy as np
import pytest

from ove6d.gl import select_headless_gl

select_headless_gl()  # before any test imports mujoco


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


@pytest.fixture(scope="session")
def ray_workers():
    """A local Ray cluster of 2 workers shared by the tests of the Ray paths; its
    ``ParallelConfig``. Skipped, with the reason, where Ray is not installed."""
    pytest.importorskip("ray", reason="Ray is not installed (pip install 'ove6d-sim[ray]'): "
                                      "the Ray paths go untested")
    from ove6d.parallel import ParallelConfig, ray_session

    config = ParallelConfig(ray_workers=2)
    with ray_session(config):
        yield config

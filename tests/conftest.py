"""Shared fixtures: one renderer per mesh set, reused within a test module."""

import numpy as np
import pytest

from ove6d.gl import select_headless_gl

select_headless_gl()  # before any test imports mujoco


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)

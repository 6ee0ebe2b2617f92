"""Shared fixtures: one renderer per mesh set, reused within a test module."""

import numpy as np
import pytest


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)

"""OVE6D: depth-based 6D pose estimation of objects never seen in training.

The library (camera, render, mesh, symmetry, preprocess, network, codebook, estimator,
registration, metrics, bop, inout, pretrained, visualize, objects, training) imports no
application; the applications (the ``ove6d`` command, demo, benchmarks, network evaluation)
live in :mod:`ove6d.apps`. Importing the package imports nothing heavy:
``ove6d.load_pretrained`` loads torch on first use.
"""

from __future__ import annotations

from typing import Any

__version__ = "0.2.0"

__all__ = ["__version__", "load_pretrained"]


def __getattr__(name: str) -> Any:
    if name == "load_pretrained":
        from ove6d.pretrained import load_pretrained

        return load_pretrained
    raise AttributeError(f"module 'ove6d' has no attribute {name!r}")

"""Class-agnostic instance segmentation of tabletop depth images (masks for the estimator)."""

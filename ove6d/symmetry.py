"""Rotational symmetries of objects, as BOP describes them.

Convention: symmetries act in the object frame about its origin (our canonical frame is the
bounding-box centre, through which every symmetry axis of a procedural object passes). A
symmetry ``S`` leaves the object's surface unchanged, so poses ``R`` and ``R @ S`` look alike.
The group is ``{Rot(axis, φ) @ D : φ ∈ [0, 2π), D ∈ discrete}`` when an axis is continuous,
otherwise ``discrete`` alone. ``discrete`` always holds the identity first.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ove6d.transforms import as_rotation_matrices, axis_angle_matrix


@dataclass(frozen=True, eq=False)
class Symmetry:
    """A finite set of rotations, optionally combined with a continuous symmetry axis.

    Attributes:
        discrete: (S, 3, 3) rotations, identity first.
        continuous_axis: unit (3,) axis of a continuous rotational symmetry, or None.
    """

    discrete: np.ndarray
    continuous_axis: np.ndarray | None = None

    def __post_init__(self) -> None:
        discrete = as_rotation_matrices(self.discrete, "Symmetry.discrete").reshape(-1, 3, 3)
        if not np.allclose(discrete[0], np.eye(3), atol=1e-6):
            raise ValueError("Symmetry.discrete must start with the identity")
        object.__setattr__(self, "discrete", discrete)
        if self.continuous_axis is not None:
            axis = np.asarray(self.continuous_axis, dtype=np.float64).reshape(3)
            if not np.linalg.norm(axis) > 1e-9:
                raise ValueError("Symmetry.continuous_axis must be a non-zero 3-vector")
            object.__setattr__(self, "continuous_axis", axis / np.linalg.norm(axis))

    @classmethod
    def none(cls) -> Symmetry:
        """No symmetry."""
        return cls(np.eye(3)[None])

    @classmethod
    def cyclic(cls, axis: np.ndarray, order: int, flip_axis: np.ndarray | None = None) -> Symmetry:
        """``order``-fold rotations about ``axis``; with ``flip_axis`` also the 180° turns about
        it (a dihedral group of 2·order elements)."""
        if order < 1:
            raise ValueError(f"symmetry order must be >= 1, got {order}")
        rotations = axis_angle_matrix(axis, 2 * np.pi * np.arange(order) / order)
        if flip_axis is not None:
            flip = axis_angle_matrix(flip_axis, np.pi)
            rotations = np.concatenate([rotations, rotations @ flip])
        return cls(rotations)

    @classmethod
    def box(cls) -> Symmetry:
        """The four rotations of a box with three different side lengths: identity and the
        half-turns about x, y and z."""
        return cls(np.stack([np.eye(3), np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]),
                             np.diag([-1.0, -1, 1])]))

    @classmethod
    def revolution(cls, axis: np.ndarray, flip_axis: np.ndarray | None = None) -> Symmetry:
        """Continuous symmetry about ``axis``; with ``flip_axis`` (perpendicular) also the
        half-turn that swaps the two ends (a can or a torus, not a bottle)."""
        discrete = np.eye(3)[None]
        if flip_axis is not None:
            discrete = np.stack([np.eye(3), axis_angle_matrix(flip_axis, np.pi)])
        return cls(discrete, continuous_axis=axis)

    @property
    def kind(self) -> str:
        """``"none"``, ``"discrete"`` or ``"continuous"``."""
        if self.continuous_axis is not None:
            return "continuous"
        return "discrete" if len(self.discrete) > 1 else "none"

    def rotations(self, continuous_steps: int = 36) -> np.ndarray:
        """All symmetry rotations (S', 3, 3), the continuous axis sampled every 360°/steps."""
        if self.continuous_axis is None:
            return self.discrete.copy()
        spins = axis_angle_matrix(self.continuous_axis,
                                  2 * np.pi * np.arange(continuous_steps) / continuous_steps)
        return np.einsum("aij,djk->adik", spins, self.discrete).reshape(-1, 3, 3)

    def viewpoint_angles(self, R_a: np.ndarray, R_b: np.ndarray) -> np.ndarray:
        """Symmetry-aware angles (N, M) in radians between the viewing directions of rotations
        R_a (N, 3, 3) and R_b (M, 3, 3), ignoring in-plane rotation.

        The viewing direction of ``R_obj2cam`` in the object frame is ``R.T @ e_z`` (its third
        row); a symmetry S maps it to ``S.T @ v``. About a continuous axis only the angle to
        the axis matters.
        """
        v_a = np.asarray(R_a, dtype=np.float64).reshape(-1, 3, 3)[:, 2]
        v_b = np.asarray(R_b, dtype=np.float64).reshape(-1, 3, 3)[:, 2]
        orbit_b = np.einsum("sji,mj->smi", self.discrete, v_b)  # S^T v_b: (S, M, 3)
        if self.continuous_axis is None:
            cos = np.einsum("ni,smi->snm", v_a, orbit_b)
            return np.arccos(np.clip(cos, -1.0, 1.0)).min(axis=0)
        axis = self.continuous_axis
        elev_a = np.arccos(np.clip(v_a @ axis, -1.0, 1.0))
        elev_b = np.arccos(np.clip(orbit_b @ axis, -1.0, 1.0))  # (S, M)
        return np.abs(elev_a[None, :, None] - elev_b[:, None, :]).min(axis=0)

    def rotation_errors(self, R_est: np.ndarray, R_true: np.ndarray,
                        continuous_steps: int = 360) -> np.ndarray:
        """Symmetry-aware geodesic errors (N,) in radians: ``min_S angle(R_est, R_true @ S)``."""
        R_est = np.asarray(R_est, dtype=np.float64).reshape(-1, 3, 3)
        R_true = np.asarray(R_true, dtype=np.float64).reshape(-1, 3, 3)
        group = self.rotations(continuous_steps)  # (G, 3, 3)
        candidates = np.einsum("nij,gjk->ngik", R_true, group)
        cos = (np.einsum("nji,ngjk->ngik", R_est, candidates).trace(axis1=2, axis2=3) - 1) / 2
        return np.arccos(np.clip(cos, -1.0, 1.0)).min(axis=1)

    def to_bop(self) -> dict:
        """BOP ``models_info.json`` fields: ``symmetries_discrete`` (row-major 4×4, mm) and
        ``symmetries_continuous`` (axis and offset)."""
        info: dict = {}
        if len(self.discrete) > 1:
            mats = []
            for R in self.discrete[1:]:
                T = np.eye(4)
                T[:3, :3] = R
                mats.append([round(float(x), 9) for x in T.ravel()])
            info["symmetries_discrete"] = mats
        if self.continuous_axis is not None:
            info["symmetries_continuous"] = [
                {"axis": [float(x) for x in self.continuous_axis], "offset": [0.0, 0.0, 0.0]}]
        return info

    def to_json(self) -> dict:
        """JSON-safe description (see :meth:`from_json`)."""
        axis = None if self.continuous_axis is None else self.continuous_axis.tolist()
        return {"discrete": self.discrete.tolist(), "continuous_axis": axis}

    @classmethod
    def from_json(cls, data: dict) -> Symmetry:
        """Inverse of :meth:`to_json`."""
        if not isinstance(data, dict) or "discrete" not in data:
            raise ValueError(f"symmetry description must be a dict with 'discrete', got {data!r}")
        return cls(np.asarray(data["discrete"], dtype=np.float64), data.get("continuous_axis"))

"""Symmetries of objects, as BOP describes them.

Convention: a symmetry is a rigid transform ``(S, s)`` of the object frame (metres),
``x ↦ S x + s``, that leaves the object's surface unchanged, so poses ``(R, t)`` and
``(R S, R s + t)`` look alike. Our procedural objects have every symmetry axis through their
origin (the bounding-box centre), so their ``s`` is zero; BOP models may carry a translation
(``symmetries_discrete`` are 4×4) and a continuous axis may pass through an ``offset``. The
group is ``{C(φ) ∘ D : φ ∈ [0, 2π), D ∈ discrete}`` with ``C(φ)`` the turn by φ about the
continuous axis (through its offset) when there is one, otherwise ``discrete`` alone.
``discrete`` always holds the identity first. Rotation-only queries (rotation errors,
viewpoint angles) use the rotation parts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ove6d.transforms import as_rotation_matrices, axis_angle_matrix


@dataclass(frozen=True, eq=False)
class Symmetry:
    """A finite set of rigid transforms, optionally combined with a continuous symmetry axis.

    Attributes:
        discrete: (S, 3, 3) rotations, identity first.
        continuous_axis: unit (3,) axis of a continuous rotational symmetry, or None.
        discrete_t_m: (S, 3) translations of the discrete symmetries in metres (default zero;
            the identity's must be zero).
        continuous_offset_m: (3,) a point on the continuous axis in metres (default origin).
    """

    discrete: np.ndarray
    continuous_axis: np.ndarray | None = None
    discrete_t_m: np.ndarray | None = None
    continuous_offset_m: np.ndarray | None = None

    def __post_init__(self) -> None:
        discrete = as_rotation_matrices(self.discrete, "Symmetry.discrete").reshape(-1, 3, 3)
        if not np.allclose(discrete[0], np.eye(3), atol=1e-6):
            raise ValueError("Symmetry.discrete must start with the identity")
        object.__setattr__(self, "discrete", discrete)
        shift = (np.zeros((len(discrete), 3)) if self.discrete_t_m is None
                 else np.asarray(self.discrete_t_m, dtype=np.float64))
        if shift.shape != (len(discrete), 3) or not np.all(np.isfinite(shift)):
            raise ValueError(f"Symmetry.discrete_t_m must be finite with shape "
                             f"({len(discrete)}, 3), got {shift.shape}")
        if np.abs(shift[0]).max() > 1e-9:
            raise ValueError("Symmetry.discrete_t_m must start with the identity's zero shift")
        object.__setattr__(self, "discrete_t_m", shift)
        offset = (np.zeros(3) if self.continuous_offset_m is None
                  else np.asarray(self.continuous_offset_m, dtype=np.float64).reshape(3))
        if not np.all(np.isfinite(offset)):
            raise ValueError("Symmetry.continuous_offset_m must be finite")
        object.__setattr__(self, "continuous_offset_m", offset)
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

    def transforms(self, max_step_d: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
        """The symmetry transforms as the BOP toolkit enumerates them: rotations (G, 3, 3)
        and translations (G, 3) in metres.

        A continuous axis is cut into ``ceil(π / max_step_d)`` equal turns, so that no point
        within half a diameter of the axis moves more than ``max_step_d`` diameters between
        neighbouring steps (BOP evaluates with 0.01: 315 steps). Turn ``C`` about the axis
        through offset ``o`` is ``(C, o − C o)``; combined with discrete ``(D, d)`` it gives
        ``(C D, C d + o − C o)``.
        """
        if not max_step_d > 0:
            raise ValueError(f"max_step_d must be > 0, got {max_step_d}")
        if self.continuous_axis is None:
            return self.discrete.copy(), self.discrete_t_m.copy()
        steps = math.ceil(math.pi / max_step_d)
        spins = axis_angle_matrix(self.continuous_axis, 2 * np.pi * np.arange(steps) / steps)
        spin_t = self.continuous_offset_m - spins @ self.continuous_offset_m  # (C, 3)
        R = np.einsum("cij,djk->cdik", spins, self.discrete).reshape(-1, 3, 3)
        t = (np.einsum("cij,dj->cdi", spins, self.discrete_t_m) + spin_t[:, None]).reshape(-1, 3)
        return R, t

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

    def equivalent(self, other: Symmetry, tolerance_deg: float = 2.0) -> bool:
        """The same kind, continuous axis (up to sign) and discrete rotations as ``other``, each
        within ``tolerance_deg`` (translations are not compared)."""
        if self.kind != other.kind or len(self.discrete) != len(other.discrete):
            return False
        if self.kind == "continuous":
            return abs(self.continuous_axis @ other.continuous_axis) > \
                np.cos(np.deg2rad(tolerance_deg))
        trace_min = 1 + 2 * np.cos(np.deg2rad(tolerance_deg))
        return all(any(np.trace(a.T @ b) > trace_min for b in other.discrete)
                   for a in self.discrete)

    def shifted(self, shift_m: np.ndarray) -> Symmetry:
        """The same symmetries in a frame moved by ``shift_m`` (``x' = x + shift``): ``(S, s)``
        becomes ``(S, s + shift − S shift)``, an axis offset ``o`` becomes ``o + shift``."""
        shift = np.asarray(shift_m, dtype=np.float64).reshape(3)
        return Symmetry(self.discrete, self.continuous_axis,
                        self.discrete_t_m + shift - self.discrete @ shift,
                        self.continuous_offset_m + shift)

    def to_bop(self) -> dict:
        """BOP ``models_info.json`` fields: ``symmetries_discrete`` (row-major 4×4, translation
        in mm) and ``symmetries_continuous`` (axis and offset in mm); see :meth:`from_bop`."""
        info: dict = {}
        if len(self.discrete) > 1:
            mats = []
            for R, t in zip(self.discrete[1:], self.discrete_t_m[1:]):
                T = np.eye(4)
                T[:3, :3], T[:3, 3] = R, t * 1000.0
                mats.append([round(float(x), 9) for x in T.ravel()])
            info["symmetries_discrete"] = mats
        if self.continuous_axis is not None:
            info["symmetries_continuous"] = [
                {"axis": [float(x) for x in self.continuous_axis],
                 "offset": [float(x) for x in self.continuous_offset_m * 1000.0]}]
        return info

    @classmethod
    def from_bop(cls, info: dict) -> Symmetry:
        """A ``models_info.json`` entry's symmetries (4×4 discrete transforms with translations
        in mm, continuous axes with offsets in mm). BOP allows several continuous axes; a rigid
        object has at most one that is not implied by the others, so more than one raises.

        Raises:
            ValueError: malformed matrices or axes, or more than one continuous axis.
        """
        try:
            mats = [np.asarray(m, dtype=np.float64).reshape(4, 4)
                    for m in info.get("symmetries_discrete", [])]
            continuous = info.get("symmetries_continuous", [])
            if len(continuous) > 1:
                raise ValueError(f"{len(continuous)} continuous symmetry axes (at most 1 supported)")
            axis = np.asarray(continuous[0]["axis"], dtype=np.float64) if continuous else None
            offset = (np.asarray(continuous[0].get("offset", [0, 0, 0]), dtype=np.float64) / 1000.0
                      if continuous else None)
            return cls(np.stack([np.eye(3)] + [m[:3, :3] for m in mats]), axis,
                       np.stack([np.zeros(3)] + [m[:3, 3] / 1000.0 for m in mats]), offset)
        except (ValueError, TypeError, KeyError, AttributeError) as error:
            raise ValueError(f"bad symmetries ({error})") from error

    def to_json(self) -> dict:
        """JSON-safe description (see :meth:`from_json`)."""
        axis = None if self.continuous_axis is None else self.continuous_axis.tolist()
        return {"discrete": self.discrete.tolist(), "continuous_axis": axis,
                "discrete_t_m": self.discrete_t_m.tolist(),
                "continuous_offset_m": self.continuous_offset_m.tolist()}

    @classmethod
    def from_json(cls, data: dict) -> Symmetry:
        """Inverse of :meth:`to_json` (translations default to zero)."""
        if not isinstance(data, dict) or "discrete" not in data:
            raise ValueError(f"symmetry description must be a dict with 'discrete', got {data!r}")
        return cls(np.asarray(data["discrete"], dtype=np.float64), data.get("continuous_axis"),
                   data.get("discrete_t_m"), data.get("continuous_offset_m"))

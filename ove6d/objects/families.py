"""Procedural, seeded generators of ShapeNet-like tabletop object families.

Convention: metres; each generator builds the object upright (z up) in a frame of its own
choosing; :func:`ove6d.objects.library.make_object` recentres it at the bounding-box centre.
Every generator returns a watertight visual mesh, the convex collision pieces it is made of,
its rotational symmetry (axes through the bounding-box centre) and a material density.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import trimesh

from ove6d.objects import primitives as prim
from ove6d.symmetry import Symmetry

X, Y, Z = np.eye(3)


@dataclass(frozen=True, eq=False)
class Shape:
    """A generated object before recentring."""

    mesh: trimesh.Trimesh
    collision_parts: list[trimesh.Trimesh]
    symmetry: Symmetry
    density_kg_m3: float


def bottle(rng: np.random.Generator) -> Shape:
    radius = rng.uniform(0.025, 0.045)
    body_h = rng.uniform(0.09, 0.15)
    shoulder_h = rng.uniform(0.02, 0.04)
    neck_r = rng.uniform(0.010, 0.016)
    neck_h = rng.uniform(0.02, 0.04)
    bevel = 0.004
    s = np.linspace(0.0, 1.0, 10)[1:]
    z = np.concatenate([[0.0, bevel * 0.3, bevel], [body_h],
                        body_h + shoulder_h * s, [body_h + shoulder_h + neck_h]])
    r = np.concatenate([[radius - bevel, radius - bevel * 0.3, radius], [radius],
                        neck_r + (radius - neck_r) * np.cos(s * np.pi / 2), [neck_r]])
    mesh, parts = prim.solid_of_revolution(r, z)
    return Shape(mesh, parts, Symmetry.revolution(Z), rng.uniform(500, 900))


def can(rng: np.random.Generator) -> Shape:
    radius = rng.uniform(0.025, 0.05)
    height = rng.uniform(0.06, 0.15)
    bevel = rng.uniform(0.002, 0.006)
    z = np.array([0.0, bevel, height - bevel, height])
    r = np.array([radius - bevel, radius, radius, radius - bevel])
    mesh, parts = prim.solid_of_revolution(r, z)
    return Shape(mesh, parts, Symmetry.revolution(Z, flip_axis=X), rng.uniform(300, 900))


def jar(rng: np.random.Generator) -> Shape:
    radius = rng.uniform(0.035, 0.06)
    height = rng.uniform(0.06, 0.13)
    lid_r = radius * rng.uniform(0.8, 0.92)
    lid_h = rng.uniform(0.012, 0.025)
    neck_h = 0.006
    z = np.array([0.0, 0.004, height * 0.8, height, height + neck_h, height + neck_h,
                  height + neck_h + lid_h])
    r = np.array([radius - 0.004, radius, radius, lid_r * 0.95, lid_r * 0.95, lid_r, lid_r])
    z[5] += 1e-4  # strictly increasing: the lid overhangs the neck by a step
    mesh, parts = prim.solid_of_revolution(r, z)
    return Shape(mesh, parts, Symmetry.revolution(Z), rng.uniform(600, 1200))


def cup(rng: np.random.Generator) -> Shape:
    foot_r = rng.uniform(0.025, 0.035)
    top_r = foot_r * rng.uniform(1.1, 1.4)
    height = rng.uniform(0.07, 0.12)
    wall = rng.uniform(0.003, 0.005)
    bottom = rng.uniform(0.004, 0.008)
    zo = np.linspace(0.0, height, 6)
    ro = foot_r + (top_r - foot_r) * zo / height
    zi = np.linspace(bottom, height, 6)
    ri = foot_r + (top_r - foot_r) * zi / height - wall
    mesh, parts = prim.open_vessel(np.stack([ro, zo], 1), np.stack([ri, zi], 1), bottom)
    return Shape(mesh, parts, Symmetry.revolution(Z), rng.uniform(500, 1000))


def bowl(rng: np.random.Generator) -> Shape:
    top_r = rng.uniform(0.05, 0.10)
    height = rng.uniform(0.4, 0.7) * top_r
    foot_r = top_r * rng.uniform(0.4, 0.55)
    wall = rng.uniform(0.004, 0.007)
    bottom = wall * 1.2
    s = np.linspace(0.0, 1.0, 12)
    zo = height * s
    ro = foot_r + (top_r - foot_r) * np.sqrt(s)
    zi = bottom + (height - bottom) * s
    ri = foot_r + (top_r - foot_r) * np.sqrt(s) - wall
    mesh, parts = prim.open_vessel(np.stack([ro, zo], 1), np.stack([ri, zi], 1), bottom)
    return Shape(mesh, parts, Symmetry.revolution(Z), rng.uniform(800, 1500))


def mug(rng: np.random.Generator) -> Shape:
    radius = rng.uniform(0.035, 0.05)
    height = rng.uniform(0.08, 0.11)
    wall = rng.uniform(0.004, 0.006)
    bottom = 0.006
    zo = np.array([0.0, height])
    zi = np.array([bottom, height])
    body, body_parts = prim.open_vessel(np.stack([[radius, radius], zo], 1),
                                    np.stack([[radius - wall] * 2, zi], 1), bottom)
    minor = rng.uniform(0.006, 0.009)
    major = rng.uniform(0.3, 0.4) * height
    a0, a1 = -np.deg2rad(80), np.deg2rad(80)
    # The arc's ends sit in the middle of the wall: the handle never pokes into the cavity.
    center = np.array([radius - wall / 2 - major * np.cos(a1), 0.0, height / 2])
    handle = prim.tube_arc(center, major, minor, a0, a1)
    mesh = prim.union([body, handle])
    parts = body_parts + prim.tube_arc_parts(center, major, minor, a0, a1)
    return Shape(mesh, parts, Symmetry.none(), rng.uniform(1500, 2300))


def box(rng: np.random.Generator) -> Shape:
    while True:  # three clearly different sides: exactly the four half-turn symmetries
        dims = np.sort(rng.uniform(0.04, 0.20, size=3))
        if np.all(dims[1:] / dims[:-1] > 1.12):
            break
    dims = rng.permutation(dims)
    mesh = trimesh.creation.box(extents=dims)
    return Shape(mesh, [mesh.copy()], Symmetry.box(), rng.uniform(150, 600))


def tool(rng: np.random.Generator) -> Shape:
    length = rng.uniform(0.12, 0.22)
    handle_r = rng.uniform(0.009, 0.015)
    head = np.array([rng.uniform(0.02, 0.035), rng.uniform(0.025, 0.04), rng.uniform(0.06, 0.1)])
    handle = trimesh.creation.cylinder(radius=handle_r, height=length, sections=64,
                                       transform=trimesh.transformations.rotation_matrix(
                                           np.pi / 2, Y))
    head_box = trimesh.creation.box(extents=head)
    head_box.apply_translation([length / 2 - head[0] / 2, 0.0, 0.0])
    mesh = prim.union([handle, head_box])
    # Half-turn about the handle axis (x) maps the centred head onto itself.
    return Shape(mesh, [handle.convex_hull, head_box.copy()], Symmetry.cyclic(X, 2),
                 rng.uniform(700, 1400))


def bracket(rng: np.random.Generator) -> Shape:
    thickness = rng.uniform(0.005, 0.012)
    width = rng.uniform(0.02, 0.05)
    if rng.random() < 0.5:  # L: two legs of clearly different length, no rotational symmetry
        a = rng.uniform(0.06, 0.15)
        b = a * rng.uniform(0.45, 0.8)
        legs = [prim.box_between([0, 0, 0], [a, thickness, width]),
                prim.box_between([0, 0, 0], [thickness, b, width])]
        symmetry = Symmetry.none()
    else:  # T: bar on top of a centred stem, symmetric under a half-turn about the stem (y)
        a = rng.uniform(0.06, 0.14)
        b = rng.uniform(0.05, 0.12)
        legs = [prim.box_between([-a / 2, b - thickness, 0], [a / 2, b, width]),
                prim.box_between([-thickness / 2, 0, 0], [thickness / 2, b, width])]
        symmetry = Symmetry.cyclic(Y, 2)
    return Shape(prim.union(legs), [leg.copy() for leg in legs], symmetry,
                 rng.uniform(2500, 2800))


def torus(rng: np.random.Generator) -> Shape:
    minor = rng.uniform(0.008, 0.02)
    major = rng.uniform(max(0.03, 2.2 * minor), 0.08)
    phi = 2 * np.pi * np.arange(48) / 48
    profile = np.stack([major + minor * np.cos(phi), minor * np.sin(phi)], 1)
    mesh = prim.revolve(profile)
    parts = prim.revolved_parts([profile[::2]])
    return Shape(mesh, parts, Symmetry.revolution(Z, flip_axis=X), rng.uniform(400, 1200))


def superquadric(rng: np.random.Generator) -> Shape:
    while True:
        semi = rng.uniform(0.02, 0.09, size=3)
        s = np.sort(semi)
        if np.all(s[1:] / s[:-1] > 1.12):
            break
    e1, e2 = rng.uniform(0.3, 1.4, size=2)
    eta = np.linspace(-np.pi / 2, np.pi / 2, 33)[1:-1]  # symmetric grids keep the symmetry
    omega = np.linspace(-np.pi, np.pi, 65)[:-1]

    def spow(x: np.ndarray, e: float) -> np.ndarray:
        return np.sign(x) * np.abs(x) ** e

    ce, se = spow(np.cos(eta), e1)[:, None], spow(np.sin(eta), e1)[:, None]
    rings = np.stack([semi[0] * ce * spow(np.cos(omega), e2)[None],
                      semi[1] * ce * spow(np.sin(omega), e2)[None],
                      np.broadcast_to(semi[2] * se, (len(eta), len(omega)))], axis=-1)
    poles = [np.array([[0.0, 0.0, -semi[2]]]), np.array([[0.0, 0.0, semi[2]]])]
    mesh = prim.ring_stack([poles[0], *rings, poles[1]], closed=False)  # convex: exponents <= 2
    return Shape(mesh, [mesh.copy()], Symmetry.box(), rng.uniform(300, 1200))


def blob(rng: np.random.Generator) -> Shape:
    semi = rng.uniform(0.025, 0.08, size=3)
    directions = rng.normal(size=(rng.integers(14, 40), 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    points = directions * semi * rng.uniform(0.75, 1.0, size=(len(directions), 1))
    mesh = trimesh.convex.convex_hull(points)
    return Shape(mesh, [mesh.copy()], Symmetry.none(), rng.uniform(300, 1500))


TABLETOP_FAMILIES: dict[str, Callable[[np.random.Generator], Shape]] = {
    "bottle": bottle, "can": can, "jar": jar, "cup": cup, "bowl": bowl, "mug": mug, "box": box,
    "tool": tool, "bracket": bracket, "torus": torus, "superquadric": superquadric, "blob": blob,
}
"""The ShapeNet-like tabletop families of the scenes, name -> generator (in library order)."""

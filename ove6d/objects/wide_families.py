"""Procedural families that widen the network's training distribution beyond the tabletop ten.

Ten training families are too few for the viewpoint encoder to generalise to unseen categories
(ShapeNet has thousands of shapes in dozens of categories). These families add what the
tabletop set lacks: thin and flat things (plates, lids, cutlery, frames), objects with holes
and handles (washers, pipes, funnels, buckets, nuts), ShapeNet-like toy categories (lamp,
table, chair, car, airplane) and compositional random shapes (unions of 2–6 primitives,
polycubes), whose symmetry is found by :func:`~ove6d.symmetry_detection.detect_symmetry`.
They train the network; the scenes' default pools keep the tabletop families.

Convention: as :mod:`ove6d.objects.families` (metres, built upright, recentred at the
bounding-box centre by :func:`ove6d.objects.library.make_object`; symmetry axes through that
centre); every generator returns its convex collision pieces.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import trimesh

from ove6d.objects import primitives as prim
from ove6d.objects.families import Shape
from ove6d.symmetry import Symmetry
from ove6d.symmetry_detection import detect_symmetry

X, Y, Z = np.eye(3)


def _annulus(r_in: float, r_out: float, height: float) -> tuple[trimesh.Trimesh, list]:
    """Hollow cylinder (a washer or a pipe) from z = 0 to ``height``, with its ring sectors."""
    section = np.array([[r_in, 0.0], [r_out, 0.0], [r_out, height], [r_in, height]])
    return prim.revolve(section), prim.revolved_parts([section])


def _cylinder_between(p0: np.ndarray, p1: np.ndarray, radius: float, sections: int = 32
                      ) -> trimesh.Trimesh:
    return trimesh.creation.cylinder(radius=radius, segment=np.stack([p0, p1]), sections=sections)


def _composite(parts: list[trimesh.Trimesh], symmetry: Symmetry, density: float) -> Shape:
    """A union of convex parts, which are also its collision pieces."""
    return Shape(prim.union(parts), [p.convex_hull for p in parts], symmetry, density)


def plate(rng: np.random.Generator) -> Shape:
    top_r = rng.uniform(0.07, 0.12)
    height = rng.uniform(0.012, 0.022)
    foot_r = top_r * rng.uniform(0.55, 0.7)
    wall = rng.uniform(0.003, 0.005)
    s = np.linspace(0.0, 1.0, 8)
    outer = np.stack([foot_r + (top_r - foot_r) * s ** 0.6, height * s], 1)
    inner = np.stack([outer[:, 0] - wall, wall + (height - wall) * s], 1)
    mesh, parts = prim.open_vessel(outer, inner, wall)
    return Shape(mesh, parts, Symmetry.revolution(Z), rng.uniform(1800, 2500))


def lid(rng: np.random.Generator) -> Shape:
    radius = rng.uniform(0.04, 0.08)
    thickness = rng.uniform(0.006, 0.012)
    knob_r = rng.uniform(0.008, 0.016)
    knob_h = rng.uniform(0.01, 0.025)
    bevel = 0.002
    z = np.array([0.0, bevel, thickness, thickness + 1e-4, thickness + 0.7 * knob_h,
                  thickness + knob_h])
    r = np.array([radius - bevel, radius, radius, knob_r * 0.8, knob_r, knob_r * 0.7])
    mesh, parts = prim.solid_of_revolution(r, z)
    return Shape(mesh, parts, Symmetry.revolution(Z), rng.uniform(700, 1500))


def washer(rng: np.random.Generator) -> Shape:
    r_in = rng.uniform(0.008, 0.03)
    r_out = max(0.022, r_in + rng.uniform(0.008, 0.03))
    mesh, parts = _annulus(r_in, r_out, rng.uniform(0.004, 0.014))
    return Shape(mesh, parts, Symmetry.revolution(Z, flip_axis=X), rng.uniform(2000, 7800))


def pipe(rng: np.random.Generator) -> Shape:
    r_out = rng.uniform(0.012, 0.04)
    wall = rng.uniform(0.003, min(0.008, r_out / 2))
    mesh, parts = _annulus(r_out - wall, r_out, rng.uniform(0.06, 0.2))
    return Shape(mesh, parts, Symmetry.revolution(Z, flip_axis=X), rng.uniform(900, 2500))


def vase(rng: np.random.Generator) -> Shape:
    height = rng.uniform(0.12, 0.24)
    foot_r = rng.uniform(0.025, 0.04)
    belly_r = foot_r * rng.uniform(1.2, 1.8)
    neck_r = rng.uniform(0.014, 0.025)
    lip_r = neck_r * rng.uniform(1.0, 1.5)
    wall = rng.uniform(0.003, 0.005)
    s = np.linspace(0.0, 1.0, 16)
    belly_at, neck_at = rng.uniform(0.3, 0.5), rng.uniform(0.75, 0.88)
    r = np.interp(s, [0.0, belly_at, neck_at, 1.0], [foot_r, belly_r, neck_r, lip_r])
    r = np.convolve(np.pad(r, 1, mode="edge"), np.ones(3) / 3, mode="valid")  # soften corners
    outer = np.stack([r, height * s], 1)
    inner = np.stack([r - wall, height * s], 1)
    inner[0, 1] = wall  # the base: a solid floor of one wall's thickness
    mesh, parts = prim.open_vessel(outer, inner, wall)
    return Shape(mesh, parts, Symmetry.revolution(Z), rng.uniform(1500, 2500))


def funnel(rng: np.random.Generator) -> Shape:
    """A cone over a spout, open at both ends (a hole through its axis)."""
    top_r = rng.uniform(0.04, 0.08)
    spout_r = rng.uniform(0.008, 0.014)
    spout_h = rng.uniform(0.03, 0.07)
    cone_h = rng.uniform(0.6, 1.0) * (top_r - spout_r)
    wall = rng.uniform(0.0025, 0.004)
    outer = np.array([[spout_r, 0.0], [spout_r, spout_h], [top_r, spout_h + cone_h]])
    inner = outer - [wall, 0.0]
    mesh = prim.revolve(np.concatenate([outer, inner[::-1]]))
    parts = prim.revolved_parts(prim.merge_convex_strips(prim.wall_strips(outer, inner)))
    return Shape(mesh, parts, Symmetry.revolution(Z), rng.uniform(900, 1400))


def lamp(rng: np.random.Generator) -> Shape:
    """Base, stem and a shade closed at the top, open below."""
    base_r = rng.uniform(0.035, 0.06)
    base_h = rng.uniform(0.01, 0.02)
    stem_r = rng.uniform(0.005, 0.009)
    stem_h = rng.uniform(0.08, 0.14)
    stand, stand_parts = prim.solid_of_revolution(
        np.array([base_r, base_r, stem_r, stem_r]),
        np.array([0.0, base_h, base_h + 1e-4, base_h + stem_h]))
    shade_h = rng.uniform(0.04, 0.07)
    shade_bottom_r = rng.uniform(0.045, 0.075)
    shade_top_r = shade_bottom_r * rng.uniform(0.45, 0.7)
    wall = 0.003
    # An open vessel turned upside down: its floor is the shade's top.
    outer = np.array([[shade_top_r, 0.0], [shade_bottom_r, shade_h]])
    inner = np.array([[shade_top_r - wall, wall], [shade_bottom_r - wall, shade_h]])
    shade, shade_parts = prim.open_vessel(outer, inner, wall)
    flip = np.diag([1.0, -1.0, -1.0, 1.0])  # a half-turn about x
    flip[2, 3] = base_h + stem_h + wall / 2  # the stem ends inside the shade's top
    shade.apply_transform(flip)
    shade_parts = [p.copy().apply_transform(flip).convex_hull for p in shade_parts]
    return Shape(prim.union([stand, shade]), stand_parts + shade_parts, Symmetry.revolution(Z),
                 rng.uniform(900, 1800))


def bucket(rng: np.random.Generator) -> Shape:
    """A tapered open vessel with a handle arching over it (a half-turn symmetry about z)."""
    radius = rng.uniform(0.04, 0.07)
    height = rng.uniform(0.07, 0.13)
    foot_r = radius * rng.uniform(0.75, 0.9)
    wall = rng.uniform(0.004, 0.006)
    zo = np.array([0.0, height])
    outer = np.stack([[foot_r, radius], zo], 1)
    inner = np.stack([[foot_r - wall, radius - wall], [wall, height]], 1)
    body, parts = prim.open_vessel(outer, inner, wall, sector_steps=8)
    minor = rng.uniform(0.0025, 0.004)
    major = radius - wall / 2
    center = np.array([0.0, 0.0, height - 0.01])
    handle = prim.tube_arc(center, major, minor, 0.0, np.pi)
    parts = parts + prim.tube_arc_parts(center, major, minor, 0.0, np.pi, pieces=8)
    return Shape(prim.union([body, handle]), parts, Symmetry.cyclic(Z, 2),
                 rng.uniform(800, 1400))


def spoon(rng: np.random.Generator) -> Shape:
    """An elliptic head and a handle rising away from it (no rotational symmetry)."""
    head = trimesh.creation.icosphere(subdivisions=3)
    head.apply_scale([rng.uniform(0.02, 0.03), rng.uniform(0.012, 0.02),
                      rng.uniform(0.004, 0.007)])
    length = rng.uniform(0.09, 0.14)
    handle = trimesh.creation.box(extents=[length, rng.uniform(0.008, 0.013),
                                           rng.uniform(0.003, 0.005)])
    tilt = trimesh.transformations.rotation_matrix(-np.deg2rad(rng.uniform(8, 20)), Y)
    handle.apply_translation([length / 2, 0.0, 0.0])
    handle.apply_transform(tilt)
    handle.apply_translation([head.extents[0] * 0.3, 0.0, 0.0])
    return _composite([head, handle], Symmetry.none(), rng.uniform(2500, 7800))


def fork(rng: np.random.Generator) -> Shape:
    """A flat handle, neck and 3–4 tines; a half-turn about its long axis maps it onto itself."""
    thickness = rng.uniform(0.003, 0.005)
    handle_l, handle_w = rng.uniform(0.08, 0.12), rng.uniform(0.01, 0.016)
    neck_l, neck_w = rng.uniform(0.015, 0.025), rng.uniform(0.018, 0.026)
    tine_l, tines = rng.uniform(0.025, 0.045), int(rng.integers(3, 5))
    tine_w = neck_w / (2 * tines - 1)
    t = thickness / 2
    parts = [prim.box_between([0.0, -handle_w / 2, -t], [handle_l, handle_w / 2, t]),
             prim.box_between([-neck_l, -neck_w / 2, -t], [0.001, neck_w / 2, t])]
    for k in range(tines):
        y0 = -neck_w / 2 + 2 * k * tine_w
        parts.append(prim.box_between([-neck_l - tine_l, y0, -t], [-neck_l + 0.001, y0 + tine_w, t]))
    return _composite(parts, Symmetry.cyclic(X, 2), rng.uniform(7000, 7900))


def knife(rng: np.random.Generator) -> Shape:
    """A thick handle and a thin blade with a straight edge and a back that falls to the tip."""
    handle_l = rng.uniform(0.08, 0.11)
    handle = prim.box_between([-handle_l, -rng.uniform(0.008, 0.011), -0.006],
                              [0.002, rng.uniform(0.008, 0.011), 0.006])
    blade_l, blade_w = rng.uniform(0.09, 0.14), rng.uniform(0.016, 0.03)
    t = rng.uniform(0.0015, 0.0025)
    outline = np.array([[0.0, -blade_w / 2], [blade_l, -blade_w / 2 + 0.15 * blade_w],
                        [blade_l * rng.uniform(0.6, 0.8), blade_w / 2], [0.0, blade_w / 2]])
    blade = trimesh.convex.convex_hull(np.concatenate(
        [np.column_stack([outline, np.full(4, z)]) for z in (-t, t)]))
    return _composite([handle, blade], Symmetry.none(), rng.uniform(3000, 7800))


def _distinct_sides(rng: np.random.Generator, low: float, high: float) -> tuple[float, float]:
    """Two side lengths at least 15 % apart (no quarter-turn symmetry)."""
    while True:
        a, b = rng.uniform(low, high, size=2)
        if max(a, b) / min(a, b) > 1.15:
            return float(a), float(b)


def tray(rng: np.random.Generator) -> Shape:
    """A shallow rectangular tray: a floor and four walls."""
    length, width = _distinct_sides(rng, 0.1, 0.24)
    height, wall = rng.uniform(0.015, 0.04), rng.uniform(0.004, 0.006)
    a, b = length / 2, width / 2
    parts = [prim.box_between([-a, -b, 0.0], [a, b, wall]),
             prim.box_between([-a, -b, 0.0], [-a + wall, b, height]),
             prim.box_between([a - wall, -b, 0.0], [a, b, height]),
             prim.box_between([-a, -b, 0.0], [a, -b + wall, height]),
             prim.box_between([-a, b - wall, 0.0], [a, b, height])]
    return _composite(parts, Symmetry.cyclic(Z, 2), rng.uniform(500, 1200))


def frame(rng: np.random.Generator) -> Shape:
    """A flat rectangular frame around a rectangular hole."""
    width, height = _distinct_sides(rng, 0.08, 0.22)
    border, t = rng.uniform(0.01, 0.025), rng.uniform(0.006, 0.015) / 2
    a, b = width / 2, height / 2
    parts = [prim.box_between([-a, -b, -t], [a, -b + border, t]),
             prim.box_between([-a, b - border, -t], [a, b, t]),
             prim.box_between([-a, -b, -t], [-a + border, b, t]),
             prim.box_between([a - border, -b, -t], [a, b, t])]
    return _composite(parts, Symmetry.box(), rng.uniform(500, 1200))


def table(rng: np.random.Generator) -> Shape:
    """A toy table: a rectangular top on four legs."""
    length, width = _distinct_sides(rng, 0.08, 0.2)
    height, top_t = rng.uniform(0.05, 0.12), rng.uniform(0.006, 0.012)
    leg_r, inset = rng.uniform(0.004, 0.008), rng.uniform(0.01, 0.02)
    parts = [prim.box_between([-length / 2, -width / 2, height - top_t],
                              [length / 2, width / 2, height])]
    for sx in (-1, 1):
        for sy in (-1, 1):
            foot = np.array([sx * (length / 2 - inset), sy * (width / 2 - inset), 0.0])
            parts.append(_cylinder_between(foot, foot + [0.0, 0.0, height - top_t / 2], leg_r))
    return _composite(parts, Symmetry.cyclic(Z, 2), rng.uniform(500, 900))


def chair(rng: np.random.Generator) -> Shape:
    """A toy chair: seat, four legs and a backrest."""
    seat = rng.uniform(0.05, 0.09)
    seat_h, seat_t = rng.uniform(0.04, 0.07), rng.uniform(0.006, 0.01)
    back_h, back_t = rng.uniform(0.04, 0.08), rng.uniform(0.005, 0.01)
    leg = rng.uniform(0.005, 0.009)
    s = seat / 2
    parts = [prim.box_between([-s, -s, seat_h - seat_t], [s, s, seat_h]),
             prim.box_between([-s, s - back_t, seat_h - seat_t / 2], [s, s, seat_h + back_h])]
    for x0 in (-s, s - leg):
        for y0 in (-s, s - leg):
            parts.append(prim.box_between([x0, y0, 0.0], [x0 + leg, y0 + leg, seat_h - seat_t / 2]))
    return _composite(parts, Symmetry.none(), rng.uniform(500, 900))


def car(rng: np.random.Generator) -> Shape:
    """A toy car: body, a cabin set back from the middle, four wheels."""
    length, width = rng.uniform(0.1, 0.2), rng.uniform(0.045, 0.08)
    body_h, cabin_h = rng.uniform(0.02, 0.035), rng.uniform(0.015, 0.03)
    wheel_r, wheel_w = rng.uniform(0.012, 0.02), rng.uniform(0.008, 0.014)
    lift = wheel_r * 0.8
    cabin_l = length * rng.uniform(0.35, 0.5)
    cabin_x = -length * rng.uniform(0.1, 0.2)
    parts = [prim.box_between([-length / 2, -width / 2, lift], [length / 2, width / 2, lift + body_h]),
             prim.box_between([cabin_x - cabin_l / 2, -width / 2 + 0.004, lift + body_h - 0.001],
                              [cabin_x + cabin_l / 2, width / 2 - 0.004, lift + body_h + cabin_h])]
    axle = length / 2 - wheel_r * 1.3
    for x in (-axle, axle):
        for sy in (-1, 1):
            inner = np.array([x, sy * (width / 2 - 0.002), wheel_r])
            parts.append(_cylinder_between(inner, inner + [0.0, sy * wheel_w, 0.0], wheel_r))
    return _composite(parts, Symmetry.none(), rng.uniform(400, 900))


def airplane(rng: np.random.Generator) -> Shape:
    """A toy airplane: fuselage, wings ahead of the middle, tailplane and fin."""
    length, radius = rng.uniform(0.12, 0.22), rng.uniform(0.008, 0.014)
    fuselage = trimesh.creation.capsule(height=length - 2 * radius, radius=radius, count=[16, 16])
    fuselage.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, Y))
    span, chord = rng.uniform(0.1, 0.22), rng.uniform(0.02, 0.04)
    t = rng.uniform(0.003, 0.005)
    wing_x = length * rng.uniform(0.05, 0.15)
    tail_x = -length / 2 + radius
    tail_span, tail_chord = span * rng.uniform(0.3, 0.45), chord * rng.uniform(0.5, 0.8)
    fin_h = rng.uniform(0.02, 0.04)
    parts = [fuselage,
             prim.box_between([wing_x - chord / 2, -span / 2, -t / 2],
                              [wing_x + chord / 2, span / 2, t / 2]),
             prim.box_between([tail_x, -tail_span / 2, -t / 2],
                              [tail_x + tail_chord, tail_span / 2, t / 2]),
             prim.box_between([tail_x, -t / 2, 0.0], [tail_x + tail_chord, t / 2, radius + fin_h])]
    return _composite(parts, Symmetry.none(), rng.uniform(300, 800))


def dumbbell(rng: np.random.Generator) -> Shape:
    """Two discs joined by a bar: a solid of revolution whose ends swap under a half-turn."""
    weight_r, weight_h = rng.uniform(0.02, 0.04), rng.uniform(0.012, 0.03)
    bar_r, bar_h = rng.uniform(0.006, 0.012), rng.uniform(0.04, 0.1)
    bevel = 0.002
    top = 2 * weight_h + bar_h
    z = np.array([0.0, bevel, weight_h, weight_h + 1e-4, weight_h + bar_h,
                  weight_h + bar_h + 1e-4, top - bevel, top])
    r = np.array([weight_r - bevel, weight_r, weight_r, bar_r, bar_r, weight_r, weight_r,
                  weight_r - bevel])
    mesh, parts = prim.solid_of_revolution(r, z)
    return Shape(mesh, parts, Symmetry.revolution(Z, flip_axis=X), rng.uniform(2000, 7800))


def nut(rng: np.random.Generator) -> Shape:
    """A hexagonal prism with a round hole: six-fold about its axis and the end-over-end flip."""
    radius = rng.uniform(0.02, 0.04)
    hole_r = radius * rng.uniform(0.35, 0.6)
    height = rng.uniform(0.008, 0.025)
    prism = trimesh.creation.cylinder(radius=radius, height=height, sections=6)
    hole = trimesh.creation.cylinder(radius=hole_r, height=2 * height, sections=64)
    mesh = trimesh.boolean.difference([prism, hole], engine="manifold")
    corners = radius * np.stack([np.cos(np.arange(7) * np.pi / 3),
                                 np.sin(np.arange(7) * np.pi / 3)], 1)
    parts = []
    for k in range(12):  # two pieces per side: each the hull of half a side and its arc of hole
        a0, a1 = k * np.pi / 6, (k + 1) * np.pi / 6
        side = k // 2
        mid = (corners[side] + corners[side + 1]) / 2
        outer = [corners[side], mid] if k % 2 == 0 else [mid, corners[side + 1]]
        arc = hole_r * np.stack([np.cos(np.linspace(a0, a1, 5)), np.sin(np.linspace(a0, a1, 5))], 1)
        ring = np.concatenate([outer, arc])
        parts.append(trimesh.convex.convex_hull(np.concatenate(
            [np.column_stack([ring, np.full(len(ring), z)]) for z in (-height / 2, height / 2)])))
    return Shape(mesh, parts, Symmetry.cyclic(Z, 6, flip_axis=X), rng.uniform(7000, 7900))


def pyramid(rng: np.random.Generator) -> Shape:
    """A square frustum: four-fold about its axis."""
    base = rng.uniform(0.05, 0.12) / 2
    top = base * rng.uniform(0.0, 0.5)
    height = rng.uniform(0.04, 0.12)
    square = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])
    points = np.concatenate([np.column_stack([square * base, np.zeros(4)]),
                             np.column_stack([square * max(top, 1e-4), np.full(4, height)])])
    mesh = trimesh.convex.convex_hull(points)
    return Shape(mesh, [mesh.copy()], Symmetry.cyclic(Z, 4), rng.uniform(400, 1500))


def cross(rng: np.random.Generator) -> Shape:
    """A plus-shaped plate: four-fold about its axis and the flip about an arm."""
    arm, width = rng.uniform(0.025, 0.08), rng.uniform(0.01, 0.025)
    t = rng.uniform(0.008, 0.02) / 2
    parts = [prim.box_between([-arm, -width / 2, -t], [arm, width / 2, t]),
             prim.box_between([-width / 2, -arm, -t], [width / 2, arm, t])]
    return _composite(parts, Symmetry.cyclic(Z, 4, flip_axis=X), rng.uniform(500, 1500))


def _random_primitive(rng: np.random.Generator, size_m: float) -> trimesh.Trimesh:
    """A box, cylinder, sphere or capsule of about ``size_m``, turned at random."""
    kind = rng.integers(4)
    if kind == 0:
        mesh = trimesh.creation.box(extents=size_m * rng.uniform(0.3, 1.0, size=3))
    elif kind == 1:
        mesh = trimesh.creation.cylinder(radius=size_m * rng.uniform(0.15, 0.5),
                                         height=size_m * rng.uniform(0.3, 1.0), sections=32)
    elif kind == 2:
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=size_m * rng.uniform(0.25, 0.5))
    else:
        radius = size_m * rng.uniform(0.12, 0.3)
        mesh = trimesh.creation.capsule(height=size_m * rng.uniform(0.3, 0.8), radius=radius,
                                        count=[12, 12])
    rotation = trimesh.transformations.random_rotation_matrix(rng.random(3))
    return mesh.apply_transform(rotation)


def _scaled_composite(rng: np.random.Generator, parts: list[trimesh.Trimesh]) -> Shape:
    """Union of ``parts`` scaled to a tabletop size, recentred, with its detected symmetry."""
    mesh = prim.union(parts)
    scale = rng.uniform(0.07, 0.2) / float(mesh.extents.max())
    center = -np.asarray(mesh.bounds).mean(axis=0)
    for m in [mesh, *parts]:
        m.apply_translation(center)
        m.apply_scale(scale)
    return Shape(mesh, [p.convex_hull for p in parts], detect_symmetry(mesh),
                 rng.uniform(300, 1500))


def assembly(rng: np.random.Generator) -> Shape:
    """Union of 2–6 random primitives, each centred on the surface of one placed before."""
    parts = [_random_primitive(rng, 1.0)]
    for _ in range(int(rng.integers(1, 6))):
        anchor = parts[int(rng.integers(len(parts)))]
        point, _ = trimesh.sample.sample_surface(anchor, 1, seed=int(rng.integers(2**31)))
        parts.append(_random_primitive(rng, rng.uniform(0.3, 0.8)).apply_translation(point[0]))
    return _scaled_composite(rng, parts)


def polycube(rng: np.random.Generator) -> Shape:
    """4–9 face-connected cubes of a 3×3×3 grid (notches, overhangs, sometimes a hole)."""
    cells = {(1, 1, 1)}
    steps = np.concatenate([np.eye(3, dtype=int), -np.eye(3, dtype=int)])
    target = int(rng.integers(4, 10))
    while len(cells) < target:
        cell = np.array(sorted(cells)[int(rng.integers(len(cells)))]) + steps[rng.integers(6)]
        if np.all((cell >= 0) & (cell <= 2)):
            cells.add(tuple(int(c) for c in cell))
    grow = 0.01  # neighbours overlap: cubes meeting along an edge stay one manifold solid
    parts = [prim.box_between(np.array(c) - grow, np.array(c) + 1.0 + grow) for c in sorted(cells)]
    return _scaled_composite(rng, parts)


WIDE_FAMILIES: dict[str, Callable[[np.random.Generator], Shape]] = {
    "plate": plate, "lid": lid, "washer": washer, "pipe": pipe, "vase": vase, "funnel": funnel,
    "lamp": lamp, "bucket": bucket, "spoon": spoon, "fork": fork, "knife": knife, "tray": tray,
    "frame": frame, "table": table, "chair": chair, "car": car, "airplane": airplane,
    "dumbbell": dumbbell, "nut": nut, "pyramid": pyramid, "cross": cross, "assembly": assembly,
    "polycube": polycube,
}
"""Training-breadth families, name -> generator (in library order, after the tabletop ones)."""

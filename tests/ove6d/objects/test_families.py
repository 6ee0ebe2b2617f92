import numpy as np
import pytest
import trimesh

from ove6d.camera import Camera
from ove6d.objects.library import FAMILIES, make_object
from ove6d.render import MeshRenderer
from ove6d.transforms import axis_angle_matrix, random_rotations

SEEDS = (0, 1, 2)


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_objects_are_watertight_graspable_and_centred(family):
    for seed in SEEDS:
        obj = make_object(family, seed)
        mesh = obj.mesh
        assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
        assert mesh.body_count == 1  # one solid: every part is attached
        assert 0.04 <= obj.extents_m.max() <= 0.25, obj.extents_m
        np.testing.assert_allclose(np.asarray(mesh.bounds).mean(axis=0), 0.0, atol=1e-9)
        assert obj.mass_kg == pytest.approx(obj.density_kg_m3 * mesh.volume)
        assert obj.diameter_m >= obj.extents_m.max()
        assert obj.diameter_m <= np.linalg.norm(obj.extents_m) + 1e-9


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_deterministic_per_seed_and_distinct_across_seeds(family):
    a, b, c = make_object(family, 7), make_object(family, 7), make_object(family, 8)
    np.testing.assert_array_equal(a.mesh.vertices, b.mesh.vertices)
    np.testing.assert_array_equal(a.mesh.faces, b.mesh.faces)
    assert a.mesh_hash == b.mesh_hash != c.mesh_hash
    assert not np.allclose(a.extents_m, c.extents_m)


def _sample_inside(mesh: trimesh.Trimesh, count: int, rng) -> np.ndarray:
    lo, hi = mesh.bounds
    points = rng.uniform(lo, hi, size=(count * 5, 3))
    return points[mesh.contains(points)][:count]


def _sample_in_part(part: trimesh.Trimesh, count: int, rng) -> np.ndarray:
    lo, hi = part.bounds
    points = rng.uniform(lo, hi, size=(count * 4, 3))
    return points[_inside_convex(part, points)][:count]


def _inside_convex(part: trimesh.Trimesh, points: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    normals, origins = part.face_normals, part.triangles[:, 0]
    return (np.einsum("fk,nk->nf", normals, points)
            - np.einsum("fk,fk->f", normals, origins)[None] <= tol).all(axis=1)


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_collision_parts_are_convex_cover_the_object_and_hug_it(family, rng):
    obj = make_object(family, 1)
    for part in obj.collision_parts:
        assert part.is_watertight
        assert part.volume == pytest.approx(part.convex_hull.volume, rel=1e-6)
    inside = _sample_inside(obj.mesh, 600, rng)
    covered = np.zeros(len(inside), dtype=bool)
    for part in obj.collision_parts:
        covered |= _inside_convex(part, inside)
    assert covered.mean() > 0.97
    # Collision geometry may bulge out of the visual mesh (hull chords) by a few mm at most:
    # a mug's cavity stays open, a bracket's inner corner stays empty.
    samples = np.concatenate([_sample_in_part(p, 120, rng) for p in obj.collision_parts])
    outside = samples[~obj.mesh.contains(samples)]
    if len(outside):
        _, distance, _ = trimesh.proximity.closest_point(obj.mesh, outside)
        assert distance.max() < 0.004, f"collision bulges {distance.max() * 1e3:.1f} mm out"


def test_mug_has_an_open_cavity():
    mug = make_object("mug", 0)
    top_centre = np.array([[0.0, 0.0, mug.extents_m[2] / 2 - 0.01]])
    # the handle shifts the bounding box: find the body axis as the centre of the top rim
    body_axis_x = mug.mesh.vertices[mug.mesh.vertices[:, 2] > mug.extents_m[2] / 2 - 1e-6][:, 0]
    top_centre[0, 0] = (body_axis_x.min() + body_axis_x.max()) / 2
    assert not mug.mesh.contains(top_centre)[0]


def _symmetric_renders(obj, R, S):
    camera = Camera(160, 160, 400.0, 400.0, 79.5, 79.5)
    t = np.array([[0.0, 0.0, 4.0 * obj.diameter_m]])
    with MeshRenderer([obj.mesh], 160, 160) as renderer:
        a = renderer.render(camera, R[None], t).depth_m
        b = renderer.render(camera, (R @ S)[None], t).depth_m
    return a, b


SYMMETRIC = sorted(f for f in FAMILIES if make_object(f, 0).symmetry.kind != "none")


@pytest.mark.parametrize("family", SYMMETRIC)
def test_symmetric_families_render_identically_under_their_symmetries(family, rng):
    obj = make_object(family, 0)
    R = random_rotations(rng, 1)[0]
    symmetries = list(obj.symmetry.discrete[1:])
    if obj.symmetry.continuous_axis is not None:
        symmetries.append(axis_angle_matrix(obj.symmetry.continuous_axis, rng.uniform(0.1, 6.2)))
    for S in symmetries:
        a, b = _symmetric_renders(obj, R, S)
        both = (a > 0) & (b > 0)
        assert both.sum() > 500
        assert ((a > 0) ^ (b > 0)).sum() < 0.01 * both.sum()  # silhouettes agree
        assert np.percentile(np.abs(a[both] - b[both]), 99) < 1e-3


def test_asymmetric_object_is_not_symmetric_under_a_half_turn():
    obj = make_object("mug", 0)  # guards the test above: it can fail
    a, b = _symmetric_renders(obj, np.eye(3), axis_angle_matrix(np.array([0.0, 0, 1]), np.pi))
    both = (a > 0) & (b > 0)
    assert ((a > 0) ^ (b > 0)).sum() > 0.05 * both.sum()


@pytest.mark.parametrize("family", ["washer", "pipe", "funnel", "nut", "frame"])
def test_objects_with_holes_let_their_axis_through(family):
    for seed in SEEDS:
        obj = make_object(family, seed)
        axis = np.linspace(-0.5, 0.5, 21)[:, None] * obj.extents_m * [0.0, 0.0, 1.0]
        assert not obj.mesh.contains(axis).any(), obj.name
        ray = obj.mesh.ray.intersects_any([[0.0, 0.0, -1.0]], [[0.0, 0.0, 1.0]])
        assert not ray[0], obj.name


@pytest.mark.parametrize("family", ["plate", "lid", "knife", "fork", "frame", "washer"])
def test_thin_and_flat_families_are_thin(family):
    for seed in SEEDS:
        extents = np.sort(make_object(family, seed).extents_m)
        assert extents[0] < 0.25 * extents[2], (family, seed, extents)


def test_compositional_shapes_are_unions_of_two_to_six_primitives_or_four_to_nine_cubes():
    for seed in range(8):
        assert 2 <= len(make_object("assembly", seed).collision_parts) <= 6
        assert 4 <= len(make_object("polycube", seed).collision_parts) <= 9

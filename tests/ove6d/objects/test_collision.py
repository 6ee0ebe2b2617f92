import numpy as np
import pytest
import trimesh

from ove6d.mesh import export_mesh
from ove6d.objects import collision
from ove6d.objects.library import load_user_object


def _l_shape() -> trimesh.Trimesh:
    a = trimesh.creation.box(extents=[0.12, 0.02, 0.04])
    a.apply_translation([0.06, 0.01, 0.02])
    b = trimesh.creation.box(extents=[0.02, 0.08, 0.04])
    b.apply_translation([0.01, 0.04, 0.02])
    return trimesh.boolean.union([a, b], engine="manifold")


def test_coacd_splits_an_l_shape_and_caches_by_hash(tmp_path, monkeypatch):
    mesh = _l_shape()
    parts = collision.convex_decomposition(mesh, cache_dir=tmp_path)
    assert len(parts) >= 2
    assert sum(p.volume for p in parts) < 1.1 * mesh.volume  # not just one hull of the L
    assert sum(p.volume for p in parts) > 0.9 * mesh.volume
    assert len(list(tmp_path.glob("*.npz"))) == 1

    def refuse(*args, **kwargs):
        raise AssertionError("cache miss: CoACD ran again")

    monkeypatch.setattr(collision, "_decompose", refuse)
    cached = collision.convex_decomposition(mesh, cache_dir=tmp_path)
    assert len(cached) == len(parts)
    for p, q in zip(parts, cached):
        np.testing.assert_array_equal(p.vertices, q.vertices)
    # Another mesh (or other parameters) is another cache entry.
    with pytest.raises(AssertionError, match="cache miss"):
        collision.convex_decomposition(mesh, threshold=0.1, cache_dir=tmp_path)


def test_user_object_from_file(tmp_path):
    path = export_mesh(_l_shape(), tmp_path / "bracket.ply", units="mm")
    obj = load_user_object(path, units="mm", density_kg_m3=2700.0, cache_dir=tmp_path / "cache")
    assert obj.family == "user" and obj.name == "bracket"
    assert len(obj.collision_parts) >= 2
    assert obj.mass_kg == pytest.approx(2700.0 * obj.mesh.volume)
    np.testing.assert_allclose(np.asarray(obj.mesh.bounds).mean(axis=0), 0.0, atol=1e-9)


def test_an_open_mesh_decomposes_in_bounded_time(tmp_path):
    from ove6d.objects.library import make_object

    can = make_object("can", 3).mesh
    top = can.triangles_center[:, 2] > can.bounds[1, 2] - 1e-4
    open_can = trimesh.Trimesh(can.vertices, can.faces[~top])  # not watertight
    assert not open_can.is_watertight
    parts = collision.convex_decomposition(open_can, cache_dir=tmp_path, time_limit_s=60)
    assert len(parts) >= 1 and all(p.is_convex for p in parts)
    inside = trimesh.sample.volume_mesh(can, 300)  # the pieces fill the closed can
    covered = np.any([p.contains(inside) for p in parts], axis=0)
    assert covered.mean() > 0.9


def test_past_the_time_limit_the_hulls_of_the_connected_parts_stand_in(tmp_path, caplog):
    ball = trimesh.creation.icosphere(radius=0.01)
    ball.apply_translation([0.1, 0.0, 0.0])
    mesh = trimesh.util.concatenate([trimesh.creation.box((0.02, 0.02, 0.02)), ball])
    parts = collision.convex_decomposition(mesh, cache_dir=tmp_path, time_limit_s=0.01)
    assert len(parts) == 2 and "did not decompose" in caplog.text
    assert len(list(tmp_path.glob("*.npz"))) == 1  # cached: no second wait

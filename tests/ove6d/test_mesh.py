import warnings

import numpy as np
import pytest
import trimesh

from ove6d.mesh import (
    ObjectModel,
    export_mesh,
    load_mesh,
    load_object_model,
    mesh_diameter,
    surface_samples,
)
from ove6d.objects.library import make_object


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".stl", ".glb", ".off"])
def test_load_formats_with_units_and_recentring(tmp_path, suffix):
    box = trimesh.creation.box(extents=[10.0, 6.0, 4.0])  # centimetres
    box.apply_translation([3.0, -2.0, 7.0])
    path = tmp_path / f"box{suffix}"
    box.export(path)
    mesh = load_mesh(path, units="cm")
    np.testing.assert_allclose(mesh.extents, [0.10, 0.06, 0.04], atol=1e-9)
    np.testing.assert_allclose(np.asarray(mesh.bounds).mean(axis=0), 0.0, atol=1e-9)
    kept = load_mesh(path, units="cm", center=False)
    np.testing.assert_allclose(np.asarray(kept.bounds).mean(axis=0), [0.03, -0.02, 0.07], atol=1e-9)


def test_export_in_millimetres_round_trips(tmp_path):
    obj = make_object("jar", 2)
    for suffix in (".obj", ".ply"):
        path = export_mesh(obj.mesh, tmp_path / f"jar{suffix}", units="mm")
        raw = trimesh.load(path, force="mesh")
        np.testing.assert_allclose(raw.extents, obj.extents_m * 1000, rtol=1e-5)
        back = load_mesh(path, units="mm")
        assert abs(back.volume - obj.mesh.volume) < 1e-3 * obj.mesh.volume


def test_object_model_metadata(tmp_path):
    path = tmp_path / "blob.ply"
    export_mesh(make_object("blob", 0).mesh, path)
    model = load_object_model(path, units="mm")
    assert isinstance(model, ObjectModel) and model.name == "blob"
    assert model.symmetry.kind == "none"
    assert model.diameter_m == pytest.approx(mesh_diameter(model.mesh))
    assert len(model.mesh_hash) == 64


def test_diameter_of_a_box_is_its_diagonal():
    box = trimesh.creation.box(extents=[0.3, 0.4, 1.2])
    assert mesh_diameter(box) == pytest.approx(1.3)


def test_diameter_of_a_large_mesh_is_within_a_thousandth_and_takes_no_hull():
    sphere = trimesh.creation.icosphere(subdivisions=6, radius=0.1)  # 40 962 cospherical vertices
    assert len(sphere.vertices) > 10_000
    assert mesh_diameter(sphere) == pytest.approx(0.2, rel=1e-3)
    rng = np.random.default_rng(0)
    for _ in range(5):  # clouds against the exact O(N²) value
        points = rng.normal(size=(6000, 3)) * rng.uniform(0.1, 1.0, 3)
        exact = max(np.sqrt(((points[i : i + 500, None] - points[None]) ** 2).sum(-1)).max()
                    for i in range(0, len(points), 500))
        cloud = trimesh.Trimesh(points, np.zeros((0, 3), int), process=False)
        assert exact * 0.999 <= mesh_diameter(cloud) <= exact * (1 + 1e-12)


def _write(path, text):
    path.write_text(text)
    return path


def test_bad_meshes_raise_naming_the_file(tmp_path):
    cases = {
        "empty.obj": ("", "empty|no triangle mesh"),
        "nan.obj": ("v 0 0 0\nv 1 0 0\nv nan 1 0\nv 0 0 1\nf 1 2 3\nf 1 2 4\nf 1 3 4\nf 2 3 4\n",
                    "non-finite"),
        "points.ply": ("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                       "property float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n",
                       "no faces|no triangle mesh"),
        "flat.obj": ("v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0.1 0.1 0\nf 1 2 3\nf 2 4 3\n", "flat"),
    }
    for name, (text, message) in cases.items():
        path = _write(tmp_path / name, text)
        with pytest.raises(ValueError, match=message) as info:
            load_mesh(path)
        assert name in str(info.value)


def test_absurd_size_points_at_units(tmp_path):
    path = tmp_path / "mm_box.stl"
    trimesh.creation.box(extents=[80.0, 50.0, 30.0]).export(path)  # millimetres
    with pytest.raises(ValueError, match="units"):
        load_mesh(path, units="m")  # 80 m wide: wrong units
    assert load_mesh(path, units="mm").extents.max() == pytest.approx(0.08)


def test_coordinates_far_from_the_origin_are_refused_before_processing(tmp_path):
    path = tmp_path / "far_box.obj"
    box = trimesh.creation.box(extents=[0.08, 0.05, 0.03])
    box.apply_translation([1e30, 0.0, 0.0])  # finite, but vertex merging would overflow
    box.export(path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # refused by our check, not after a numpy warning
        with pytest.raises(ValueError, match="from the origin; check the units"):
            load_mesh(path, units="mm")


def test_bad_arguments(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_mesh(tmp_path / "missing.obj")
    path = _write(tmp_path / "mesh.xyz", "1 2 3")
    with pytest.raises(ValueError, match="unsupported"):
        load_mesh(path)
    with pytest.raises(ValueError, match="units"):
        load_mesh(path, units="inch")


def test_surface_samples_fall_short_quietly(caplog):
    box = trimesh.creation.box((0.1, 0.1, 0.1))
    box = trimesh.Trimesh(box.vertices, np.concatenate([box.faces] * 8), process=False)  # 8 layers
    points, normals = surface_samples(box, 3000)
    assert 0 < len(points) < 3000 and normals.shape == points.shape
    assert "only got" not in caplog.text  # trimesh's line stays out of our output
    trimesh.sample.sample_surface_even(box, 3000)  # and trimesh's own calls still log it
    assert "only got" in caplog.text

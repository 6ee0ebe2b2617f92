import numpy as np
import pytest
import trimesh

from ove6d.apps.symmetry_check import noisy_remesh
from ove6d.objects.library import FAMILIES, make_object
from ove6d.symmetry import Symmetry
from ove6d.symmetry_detection import SymmetryDetectionConfig, detect_symmetry


def _maps_onto_itself(mesh, symmetry, tolerance_m):
    points, _ = trimesh.sample.sample_surface_even(mesh, 500, seed=9)
    R, t = symmetry.transforms(max_step_d=0.2)
    for R_s, t_s in zip(R, t):
        _, distance, _ = trimesh.proximity.closest_point(mesh, points @ R_s.T + t_s)
        if distance.max() > tolerance_m:
            return False
    return True


@pytest.mark.parametrize("family", list(FAMILIES))
def test_every_family_symmetry_is_recovered_from_the_mesh_alone(family):
    for seed in (1, 4):
        obj = make_object(family, seed)
        found = detect_symmetry(obj.mesh)
        assert found.equivalent(obj.symmetry), (obj.name, found.kind, len(found.discrete))
        assert _maps_onto_itself(obj.mesh, found, 0.012 * obj.diameter_m)


@pytest.mark.parametrize("family", ["can", "box", "tool", "torus", "mug"])
def test_symmetry_survives_remeshing_and_noise_of_a_fifth_of_a_percent(family):
    obj = make_object(family, 2)
    remeshed = noisy_remesh(obj.mesh, obj.diameter_m)
    assert detect_symmetry(remeshed).equivalent(obj.symmetry)


def test_an_almost_symmetric_object_is_not_symmetric_at_one_percent():
    cup = make_object("cup", 2)
    d = cup.diameter_m
    radius = np.abs(cup.mesh.vertices[:, 0]).max()
    knob = trimesh.creation.box((0.03 * d, 0.03 * d, 0.03 * d))  # a handle 3 % of its size
    knob.apply_translation([radius + 0.015 * d, 0.0, 0.0])
    marked = trimesh.util.concatenate([cup.mesh, knob])
    assert detect_symmetry(cup.mesh).kind == "continuous"
    assert detect_symmetry(marked).kind == "none"  # an open cup has no half-turn either


def test_axes_through_an_off_centre_point_carry_their_translation():
    box = trimesh.creation.box((0.1, 0.2, 0.3))
    box.apply_translation([0.05, -0.02, 0.4])
    found = detect_symmetry(box)
    assert len(found.discrete) == 4
    np.testing.assert_allclose(found.discrete_t_m[1:] + np.einsum(
        "sij,j->si", found.discrete[1:], [0.05, -0.02, 0.4]), [[0.05, -0.02, 0.4]] * 3,
        atol=1e-3)


def test_bad_settings_are_refused():
    with pytest.raises(ValueError, match="tolerance_d"):
        SymmetryDetectionConfig(tolerance_d=0.0)
    with pytest.raises(ValueError, match="orders"):
        SymmetryDetectionConfig(orders=(1, 2))
    with pytest.raises(TypeError, match="samples must be int"):
        SymmetryDetectionConfig(samples=10.5)


def test_a_mesh_file_symmetry_is_cached_and_a_sidecar_json_overrides_it(tmp_path, monkeypatch):
    import json

    import ove6d.symmetry_detection as detection
    from ove6d.mesh import export_mesh, load_mesh
    from ove6d.symmetry_detection import mesh_file_symmetry

    monkeypatch.setenv("OVE6D_CACHE", str(tmp_path / "cache"))
    path = export_mesh(make_object("can", 3).mesh, tmp_path / "can.ply", units="mm")
    mesh = load_mesh(path, units="mm", center=False)
    first = mesh_file_symmetry(path, mesh)
    assert first.kind == "continuous" and len(first.discrete) == 2

    def no_detection(*args, **kwargs):
        raise AssertionError("detected again")

    monkeypatch.setattr(detection, "detect_symmetry", no_detection)
    assert mesh_file_symmetry(path, mesh).equivalent(first)  # from the cache
    sidecar = tmp_path / "can.symmetry.json"
    sidecar.write_text(json.dumps({}))  # the user says: no symmetry
    assert mesh_file_symmetry(path, mesh).kind == "none"
    sidecar.write_text(json.dumps({"symmetries_continuous": [{"axis": [0, 0, 1],
                                                              "offset": [0, 0, 10.0]}]}))
    moved = mesh_file_symmetry(path, mesh, shift_m=np.array([0.0, 0.0, -0.01]))
    np.testing.assert_allclose(moved.continuous_offset_m, 0.0, atol=1e-12)  # 10 mm - 10 mm
    sidecar.write_text("[1, 2")
    with pytest.raises(ValueError, match="can.symmetry.json: not a BOP symmetry"):
        mesh_file_symmetry(path, mesh)


def test_user_objects_get_their_detected_symmetry_in_their_recentred_frame(tmp_path,
                                                                          monkeypatch):
    from ove6d.mesh import export_mesh
    from ove6d.objects.library import load_user_object

    monkeypatch.setenv("OVE6D_CACHE", str(tmp_path / "cache"))
    box = trimesh.creation.box((0.05, 0.08, 0.12))
    box.apply_translation([0.2, 0.0, 0.1])  # the file's origin is far from the box
    path = export_mesh(box, tmp_path / "brick.obj", units="mm")
    obj = load_user_object(path, units="mm", cache_dir=tmp_path / "collision")
    assert obj.symmetry.equivalent(Symmetry.box())
    np.testing.assert_allclose(obj.symmetry.discrete_t_m, 0.0, atol=1e-4)

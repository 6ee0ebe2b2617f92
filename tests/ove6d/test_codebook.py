import dataclasses
import json

import numpy as np
import pytest

from ove6d.codebook import (
    build_codebook,
    dequantize_crops,
    load_codebook,
    quantize_crops,
    save_codebook,
)
from ove6d.network import build_network
from ove6d.objects.library import make_object


@pytest.fixture(scope="module")
def network():
    net = build_network("tiny")
    net.weights_id = "test-weights"
    return net


def test_codebook_round_trips_through_disk(tmp_path, network):
    obj = make_object("can", 3)
    codebook = build_codebook(network, obj, views=40)
    assert codebook.embeddings.shape == (40, 64)
    assert codebook.features.dtype == np.float16 and len(codebook.features) == 40
    np.testing.assert_allclose(np.linalg.norm(codebook.embeddings, axis=1), 1.0, rtol=1e-5)
    folder = save_codebook(codebook, tmp_path / "can")
    back = load_codebook(folder, weights_id="test-weights")
    np.testing.assert_array_equal(back.embeddings, codebook.embeddings)
    np.testing.assert_array_equal(back.features[7], codebook.features[7])
    np.testing.assert_allclose(back.rotations, codebook.rotations)
    np.testing.assert_array_equal(back.images[5], codebook.images[5])
    assert back.meta["mesh_hash"] == obj.mesh_hash and back.object_id == obj.name
    assert back.model.symmetry.kind == "continuous"
    assert abs(back.model.mesh.volume - obj.mesh.volume) < 1e-3 * obj.mesh.volume
    assert isinstance(back.features, np.memmap)


def test_codebook_views_cover_the_sphere(network):
    codebook = build_codebook(network, make_object("blob", 1), views=200)
    directions = codebook.rotations[:, 2]  # viewing directions in the object frame
    assert np.abs(directions.mean(axis=0)).max() < 0.05


def test_foreign_and_corrupt_codebooks_are_refused(tmp_path, network):
    folder = save_codebook(build_codebook(network, make_object("box", 3), views=10),
                           tmp_path / "box")
    with pytest.raises(ValueError, match="other-weights|made with weights"):
        load_codebook(folder, weights_id="other-weights")
    (folder / "features.npy").write_bytes(b"garbage")
    with pytest.raises(ValueError, match="features.npy"):
        load_codebook(folder)
    (folder / "meta.json").write_text(json.dumps({"format": 99}))
    with pytest.raises(ValueError, match="not an OVE6D codebook"):
        load_codebook(folder)
    with pytest.raises(FileNotFoundError):
        load_codebook(tmp_path / "nothing")


def test_every_array_is_checked_against_its_checksum(tmp_path, network):
    folder = save_codebook(build_codebook(network, make_object("box", 3), views=10),
                           tmp_path / "box")
    load_codebook(folder, full_check=True)
    features = np.load(folder / "features.npy", mmap_mode="r+")
    features[3, 0, 0, 0] += 1  # a flipped value in a memory-mapped array
    features.flush()
    del features
    load_codebook(folder)  # the quick check reads only what opening reads
    with pytest.raises(ValueError, match="features.npy: checksum mismatch"):
        load_codebook(folder, full_check=True)
    embeddings = np.load(folder / "embeddings.npy")
    embeddings[0, 0] = 0.5
    np.save(folder / "embeddings.npy", embeddings)
    with pytest.raises(ValueError, match="embeddings.npy: checksum mismatch"):
        load_codebook(folder)


def test_non_finite_arrays_are_refused_even_with_a_matching_checksum(tmp_path, network):
    codebook = build_codebook(network, make_object("box", 3), views=10)
    embeddings = codebook.embeddings.copy()
    embeddings[2] = np.nan
    folder = save_codebook(dataclasses.replace(codebook, embeddings=embeddings),
                           tmp_path / "box")
    with pytest.raises(ValueError, match="embeddings.npy: holds NaN"):
        load_codebook(folder)


@pytest.mark.parametrize("text", ["", "{}", "[1, 2]", '{"format": 3}', "{bad json"])
def test_damaged_meta_json_is_named(tmp_path, network, text):
    folder = save_codebook(build_codebook(network, make_object("box", 3), views=10),
                           tmp_path / "box")
    (folder / "meta.json").write_text(text)
    with pytest.raises(ValueError, match="meta.json: not an OVE6D codebook"):
        load_codebook(folder)


def test_truncated_arrays_and_a_changed_mesh_are_refused(tmp_path, network):
    folder = save_codebook(build_codebook(network, make_object("box", 3), views=10),
                           tmp_path / "box")
    data = (folder / "features.npy").read_bytes()
    (folder / "features.npy").write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="features.npy"):
        load_codebook(folder)
    (folder / "features.npy").write_bytes(data)
    load_codebook(folder)
    with open(folder / "mesh.ply", "a") as f:
        f.write("\n")
    with pytest.raises(ValueError, match="mesh.ply: checksum mismatch"):
        load_codebook(folder)


def test_save_refuses_an_existing_folder(tmp_path, network):
    codebook = build_codebook(network, make_object("box", 3), views=10)
    save_codebook(codebook, tmp_path / "box")
    with pytest.raises(ValueError, match="exists"):
        save_codebook(codebook, tmp_path / "box")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["box"]


def test_crop_quantisation_keeps_background_and_depth_to_half_a_step():
    crops = np.array([[[0.0, 0.45, 1.0], [1.37, 1.9, 0.0]]], dtype=np.float32)
    images = quantize_crops(crops)
    assert images.dtype == np.uint8
    np.testing.assert_array_equal(images == 0, crops == 0)
    np.testing.assert_allclose(dequantize_crops(images), crops, atol=0.5 / 127.5 + 1e-6)


def test_huge_meshes_are_rendered_decimated_and_keep_their_identity(network, monkeypatch):
    import trimesh

    from ove6d import codebook as codebook_module
    from ove6d.mesh import ObjectModel, simplified

    sphere = trimesh.creation.icosphere(subdivisions=5, radius=0.05)  # 20 480 faces
    coarse = simplified(sphere, 2000)
    assert len(coarse.faces) <= 2000 and simplified(sphere, 50_000) is sphere
    radii = np.linalg.norm(coarse.vertices, axis=1)
    assert np.abs(radii - 0.05).max() < 0.002  # within 4 % of the radius at 10 % of the faces
    monkeypatch.setattr(codebook_module, "RENDER_MAX_FACES", 2000)
    obj = ObjectModel("ball", sphere)
    book = build_codebook(network, obj, views=8)
    assert len(book.model.mesh.faces) <= 2000
    assert book.meta["mesh_hash"] == obj.mesh_hash and book.diameter_m == obj.diameter_m

import dataclasses
import json
import mmap

import numpy as np
import pytest

from ove6d.codebook import (
    CropStore,
    build_codebook,
    dequantize_crops,
    load_codebook,
    quantize_crops,
    save_codebook,
    verify_deferred,
)
from ove6d.network import build_network
from ove6d.objects.library import make_object


@pytest.fixture(scope="module")
def network():
    net = build_network("tiny")
    net.weights_id = "test-weights"
    return net


def _mapped(array: np.ndarray) -> bool:
    """Whether the array's memory is a file's map (through numpy bases and memoryviews)."""
    owner = array
    while owner is not None and not isinstance(owner, mmap.mmap):
        owner = owner.obj if isinstance(owner, memoryview) else getattr(owner, "base", None)
    return owner is not None


def test_codebook_round_trips_through_disk(tmp_path, network):
    obj = make_object("can", 3)
    codebook = build_codebook(network, obj, views=40)
    assert codebook.embeddings.shape == (40, 64)
    assert codebook.inplane_terms.dtype == np.float16 and len(codebook.inplane_terms) == 40
    assert len(codebook.crops) == 40
    np.testing.assert_allclose(np.linalg.norm(codebook.embeddings, axis=1), 1.0, rtol=1e-5)
    folder = save_codebook(codebook, tmp_path / "can")
    back = load_codebook(folder, weights_id="test-weights")
    np.testing.assert_array_equal(back.embeddings, codebook.embeddings)
    np.testing.assert_array_equal(back.inplane_terms[7], codebook.inplane_terms[7])
    np.testing.assert_allclose(back.rotations, codebook.rotations)
    np.testing.assert_array_equal(back.crops.rows([5, 0]), codebook.crops.rows([5, 0]))
    assert back.meta["mesh_hash"] == obj.mesh_hash and back.object_id == obj.name
    assert back.model.symmetry.kind == "continuous"
    assert abs(back.model.mesh.volume - obj.mesh.volume) < 1e-3 * obj.mesh.volume
    for array in (back.embeddings, back.rotations, back.inplane_terms, back.crops.data):
        assert _mapped(array)  # opening reads no array into memory
        assert not array.flags.writeable


def test_npy_files_are_mapped_as_numpy_reads_them(tmp_path):
    """The fast header pattern and numpy's readers (other header versions) agree with np.load;
    Fortran order and truncated data are refused."""
    from ove6d.codebook import _map_npy

    path = tmp_path / "a.npy"
    for array in (np.arange(12, dtype="<f4").reshape(3, 4), np.arange(5, dtype="<i8"),
                  np.zeros((0, 3)), np.float16(3.5), np.arange(7, dtype=np.uint8)):
        for version in ((1, 0), (2, 0)):
            with open(path, "wb") as f:
                np.lib.format.write_array(f, np.asarray(array), version=version)
            mapped, offset = _map_npy(path)
            expected = np.load(path, allow_pickle=False)
            assert mapped.dtype == expected.dtype and mapped.shape == expected.shape
            np.testing.assert_array_equal(mapped, expected)
            assert offset == path.stat().st_size - expected.nbytes
            assert not mapped.flags.writeable
    np.save(path, np.asfortranarray(np.ones((3, 4))))
    with pytest.raises(ValueError, match="Fortran"):
        _map_npy(path)
    np.save(path, np.ones((300, 4)))
    path.write_bytes(path.read_bytes()[:-8])
    with pytest.raises(ValueError):
        _map_npy(path)


def test_stored_inplane_terms_give_the_in_plane_head_of_the_full_feature_maps(network):
    """A codebook keeps each view's share of the in-plane head's first convolution, not its
    feature map; the head's answer must be the one it gives on the feature maps."""
    import torch

    from ove6d.network import encode

    codebook = build_codebook(network, make_object("mug", 2), views=12)
    crops = codebook.crops.rows(np.arange(12)).astype(np.float32) / 127.5
    _, features = encode(network, crops, keep_features=True)
    query = torch.from_numpy(features[3:4]).expand(12, -1, -1, -1)
    with torch.no_grad():
        full = network.inplane(query, torch.from_numpy(features))
        stored = network.inplane_from_terms(
            query[:1], torch.from_numpy(codebook.inplane_terms.astype(np.float32)))
    np.testing.assert_allclose(stored.numpy(), full.numpy(), atol=2e-3)


def test_crop_store_is_lossless_and_refuses_damaged_crops():
    rng = np.random.default_rng(0)
    images = (rng.random((6, 16, 16)) < 0.3) * rng.integers(1, 256, (6, 16, 16))
    store = CropStore.compress(images.astype(np.uint8))
    np.testing.assert_array_equal(store.rows([4, 1, 4]), images[[4, 1, 4]])
    assert store.offsets[0] == 0 and len(store) == 6
    damaged = store.data.copy()
    damaged[store.offsets[2] + 3 : store.offsets[3]] ^= 0xFF
    with pytest.raises(ValueError, match="crop 2 is damaged"):
        CropStore(damaged, store.offsets, 16).rows([2])
    bomb = CropStore.compress(np.zeros((1, 64, 64), np.uint8))  # decompresses past 16 × 16
    with pytest.raises(ValueError, match="crop 0 is damaged"):
        CropStore(bomb.data, bomb.offsets, 16).rows([0])


def test_codebook_views_cover_the_sphere(network):
    codebook = build_codebook(network, make_object("blob", 1), views=200)
    directions = codebook.rotations[:, 2]  # viewing directions in the object frame
    assert np.abs(directions.mean(axis=0)).max() < 0.05


def test_foreign_and_corrupt_codebooks_are_refused(tmp_path, network):
    folder = save_codebook(build_codebook(network, make_object("box", 3), views=10),
                           tmp_path / "box")
    with pytest.raises(ValueError, match="other-weights|made with weights"):
        load_codebook(folder, weights_id="other-weights")
    (folder / "inplane_terms.npy").write_bytes(b"garbage")
    with pytest.raises(ValueError, match="inplane_terms.npy"):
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
    terms = np.load(folder / "inplane_terms.npy", mmap_mode="r+")
    terms[3, 0, 0, 0] += 1  # a flipped value in a memory-mapped array
    terms.flush()
    del terms
    load_codebook(folder)  # the quick check reads only what opening reads
    with pytest.raises(ValueError, match="inplane_terms.npy: checksum mismatch"):
        load_codebook(folder, full_check=True)
    embeddings = np.load(folder / "embeddings.npy")
    embeddings[0, 0] = 0.5
    np.save(folder / "embeddings.npy", embeddings)
    with pytest.raises(ValueError, match="embeddings.npy: checksum mismatch"):
        load_codebook(folder)


def test_deferred_checks_open_a_changed_codebook_and_refuse_it_on_verification(tmp_path,
                                                                              network):
    folder = save_codebook(build_codebook(network, make_object("box", 3), views=10),
                           tmp_path / "box")
    assert verify_deferred(load_codebook(folder)).unchecked is None  # nothing was deferred
    deferred = load_codebook(folder, defer_checks=True)
    assert deferred.unchecked == folder
    verified = verify_deferred(deferred)
    assert verified.unchecked is None and np.array_equal(verified.embeddings, deferred.embeddings)
    rotations = np.load(folder / "rotations.npy", mmap_mode="r+")
    rotations[4, 1, 2] += 1e-6  # a flipped value in a memory-mapped array
    rotations.flush()
    del rotations
    deferred = load_codebook(folder, defer_checks=True)  # opening reads no rotation
    with pytest.raises(ValueError, match="rotations.npy: checksum mismatch"):
        verify_deferred(deferred)
    with pytest.raises(ValueError, match="rotations.npy: checksum mismatch"):
        load_codebook(folder)
    with pytest.raises(ValueError, match="rotations.npy: checksum mismatch"):
        load_codebook(folder, full_check=True, defer_checks=True)  # a full check defers nothing


@pytest.mark.parametrize("defer_checks", [False, True])
def test_non_finite_arrays_are_refused_even_with_a_matching_checksum(tmp_path, network,
                                                                     defer_checks):
    codebook = build_codebook(network, make_object("box", 3), views=10)
    embeddings = codebook.embeddings.copy()
    embeddings[2] = np.inf if defer_checks else np.nan
    folder = save_codebook(dataclasses.replace(codebook, embeddings=embeddings),
                           tmp_path / "box")
    # refused at opening, or (deferred) on verification
    with pytest.raises(ValueError, match="embeddings.npy: holds NaN or inf"):
        verify_deferred(load_codebook(folder, defer_checks=defer_checks))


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
    for name in ("inplane_terms.npy", "images.npy"):
        data = (folder / name).read_bytes()
        (folder / name).write_bytes(data[: len(data) // 2])
        with pytest.raises(ValueError, match=name):
            load_codebook(folder)
        (folder / name).write_bytes(data)
    load_codebook(folder)
    vertices = np.load(folder / "mesh_vertices.npy", mmap_mode="r+")
    vertices[0, 0] += 1e-3  # a moved vertex
    vertices.flush()
    del vertices
    with pytest.raises(ValueError, match="mesh_vertices.npy: checksum mismatch"):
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


@pytest.mark.parametrize("header", [{"descr": "|O", "fortran_order": False, "shape": (10, 64)},
                                    {"descr": "<f4", "fortran_order": True, "shape": (10, 64)}])
def test_arrays_holding_objects_or_in_fortran_order_are_refused(tmp_path, network, header):
    folder = save_codebook(build_codebook(network, make_object("box", 3), views=10),
                           tmp_path / "box")
    with open(folder / "embeddings.npy", "wb") as f:  # a header only: nothing is pickled
        np.lib.format.write_array_header_1_0(f, header)
        f.write(bytes(10 * 64 * 8))
    with pytest.raises(ValueError, match="embeddings.npy: unreadable codebook array"):
        load_codebook(folder)

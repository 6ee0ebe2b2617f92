import json

import numpy as np
import pytest

from ove6d.codebook import (
    CodebookDatabase,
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


def test_database_add_remove_leaves_others_intact(tmp_path, network):
    db = CodebookDatabase(tmp_path / "db")
    db.add(network, make_object("can", 3), views=12)
    db.add(network, make_object("mug", 3), views=12)
    before = np.array(db.open("mug-00003").embeddings)
    db.add(network, make_object("box", 3), views=12)
    db.remove("can-00003")
    assert [m["object_id"] for m in db.list()] == ["box-00003", "mug-00003"]
    np.testing.assert_array_equal(db.open("mug-00003").embeddings, before)
    with pytest.raises(ValueError, match="already"):
        db.add(network, make_object("box", 3), views=12)
    with pytest.raises(ValueError, match="unknown object id"):
        db.open("can-00003")
    with pytest.raises(ValueError, match="unknown object id"):
        db.remove("can-00003")
    assert not list((tmp_path / "db").glob(".*"))  # no temporary folders left behind


def test_crop_quantisation_keeps_background_and_depth_to_half_a_step():
    crops = np.array([[[0.0, 0.45, 1.0], [1.37, 1.9, 0.0]]], dtype=np.float32)
    images = quantize_crops(crops)
    assert images.dtype == np.uint8
    np.testing.assert_array_equal(images == 0, crops == 0)
    np.testing.assert_allclose(dequantize_crops(images), crops, atol=0.5 / 127.5 + 1e-6)


def test_ensure_builds_once_and_rebuilds_for_other_weights(tmp_path, network):
    db = CodebookDatabase(tmp_path / "db")
    obj = make_object("jar", 3)
    assert db.ensure(network, obj, views=12)
    assert not db.ensure(network, obj, views=12)
    assert db.ensure(network, obj, views=16)  # other N
    other = build_network("tiny")
    other.weights_id = "other-weights"
    assert db.ensure(other, obj, views=16)
    assert db.open(obj.name, "other-weights").meta["views"] == 16

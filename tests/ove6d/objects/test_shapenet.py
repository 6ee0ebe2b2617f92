import numpy as np
import pytest
import trimesh

from ove6d.objects.shapenet import ShapeNetCore


def _tree(root):
    for synset, models in {"02876657": ["a1", "b2", "c3"], "03797390": ["d4"]}.items():
        for model in models:
            folder = root / synset / model / "models"
            folder.mkdir(parents=True)
            tall_in_y = trimesh.creation.box(extents=[0.2, 0.8, 0.3])  # ShapeNet is y-up
            tall_in_y.export(folder / "model_normalized.obj")
    (root / "02876657" / "broken").mkdir()  # a model folder without a mesh is skipped
    return root


def test_indexes_models_and_filters_synsets(tmp_path):
    core = ShapeNetCore(_tree(tmp_path))
    assert len(core) == 4
    assert [e.model_id for e in core.entries[:3]] == ["a1", "b2", "c3"]
    assert len(ShapeNetCore(tmp_path, synsets=["03797390"])) == 1
    splits = [set(e.model_id for e in core.split(s)) for s in ("train", "val", "test")]
    assert sum(len(s) for s in splits) == 4 and not (splits[0] & splits[1])


def test_loads_z_up_at_a_physical_size(tmp_path):
    core = ShapeNetCore(_tree(tmp_path), size_range_m=(0.1, 0.2))
    obj = core.load(core.entries[0])
    assert np.argmax(obj.extents_m) == 2  # the tall y axis now points up (z)
    assert 0.1 <= obj.extents_m.max() <= 0.2
    assert obj.name == "shapenet-02876657-a1" and obj.collision_parts == []
    again = core.load(core.entries[0])
    np.testing.assert_array_equal(obj.mesh.vertices, again.mesh.vertices)


def test_missing_or_empty_root(tmp_path):
    with pytest.raises(FileNotFoundError, match="not a folder"):
        ShapeNetCore(tmp_path / "nope")
    with pytest.raises(FileNotFoundError, match="no ShapeNetCore"):
        ShapeNetCore(tmp_path)
    with pytest.raises(ValueError, match="splits"):
        ShapeNetCore(_tree(tmp_path)).split("heldout")

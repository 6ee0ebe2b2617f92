import json

import numpy as np
import pytest

from envs.clutter_triplets import ClutterTripletConfig
from ove6d.apps.cli import main
from ove6d.apps.datagen import DatagenConfig, generate
from ove6d.training.datagen import load_shard, shard_paths
from ove6d.training.triplets import TripletConfig

SMALL = TripletConfig(objects_per_batch=2, views_per_object=4)


def test_mixed_source_alternates_views_and_clutter_shards(tmp_path):
    config = DatagenConfig(out_dir=str(tmp_path), batches=2, input_size=32, per_family=1,
                           source="mixed", scenes=ClutterTripletConfig(clutter="light", cameras=3))
    generate(config, SMALL)
    meta = json.loads((tmp_path / "dataset.json").read_text())
    assert meta["sources"] == ["TripletSampler", "ClutterTripletSampler"]
    assert meta["datagen"]["scenes"]["clutter"] == "light"
    views, clutter = (load_shard(p) for p in shard_paths(tmp_path, 32))
    assert len(views["anchors"]) == 8  # 2 objects × 4 views, always
    assert 4 <= len(clutter["anchors"]) <= 8  # each object of a scene seen 2-4 times
    n = len(clutter["anchors"])
    assert clutter["ignore"].shape == (n, n) and clutter["object_index"].max() < 10
    # The clutter shard's queries are occluded crops, not the anchors' clean views.
    assert not np.array_equal(clutter["queries"] > 0, clutter["anchors"] > 0)


def test_bad_source_is_refused():
    with pytest.raises(ValueError, match="source"):
        DatagenConfig(source="photos")
    with pytest.raises(SystemExit) as info:
        main(["datagen", "--source", "photos"])
    assert info.value.code == 2


def test_shards_written_by_ray_tasks_are_the_serial_shards(tmp_path, ray_workers):
    config = DatagenConfig(out_dir=str(tmp_path / "serial"), batches=3, input_size=32,
                           per_family=1)
    generate(config, SMALL)
    generate(DatagenConfig(out_dir=str(tmp_path / "ray"), batches=3, input_size=32,
                           per_family=1, parallel=ray_workers), SMALL)
    serial, remote = (shard_paths(tmp_path / run, 32) for run in ("serial", "ray"))
    assert [p.name for p in serial] == [p.name for p in remote] and len(serial) == 3
    for a, b in zip(serial, remote):
        for key, value in load_shard(a).items():
            np.testing.assert_array_equal(load_shard(b)[key], value, err_msg=f"{a.name} {key}")

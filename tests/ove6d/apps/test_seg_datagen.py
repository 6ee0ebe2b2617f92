import json

import numpy as np
import pytest

from ove6d.apps.seg_datagen import SegDatagenConfig, generate
from ove6d.segmentation.shards import load_shard, shard_paths


def test_a_shard_holds_noisy_views_of_a_settled_scene_and_a_rerun_keeps_it(tmp_path):
    config = SegDatagenConfig(out_dir=str(tmp_path / "data"), batches=1, cameras=2,
                              per_family=1, families="tabletop", clutters=("light",),
                              noise=("kinect",))
    out = generate(config)
    (path,) = shard_paths(out, 160)
    arrays = load_shard(path)
    assert arrays["depth_m"].shape == (2, 120, 160) and arrays["labels"].dtype == np.uint8
    for depth, labels, K in zip(arrays["depth_m"], arrays["labels"], arrays["K"]):
        assert labels.max() >= 3  # a light scene holds 6-10 objects, most in view
        on_objects = depth[labels > 0]
        assert np.all((on_objects == 0) | ((on_objects > 0.2) & (on_objects < 2.0)))
        assert K[0, 0] == pytest.approx(K[1, 1], rel=0.01) and 0.8 * 143 < K[0, 0] < 1.25 * 144
    meta = json.loads((out / "dataset.json").read_text())
    assert meta["datagen"]["width_px"] == 160 and len(meta["objects"]) == 10
    before = path.stat().st_mtime_ns
    generate(config)
    assert path.stat().st_mtime_ns == before


def test_settings_are_checked():
    with pytest.raises(ValueError, match="batches"):
        SegDatagenConfig(batches=0)
    with pytest.raises(ValueError, match="clutters"):
        SegDatagenConfig(clutters=())
